//! Targets rendered with a known camera (the crate's small renderer, supersampled, with
//! distortion and lens blur): detected corners against the true projections.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_vision::VisionError;
use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::target::{
    ChessboardOptions, ChessboardTarget, RenderOptions, SquareGridOptions, SquareGridTarget,
    TargetDetection, detect_chessboard, detect_square_grid, render_target,
};
use nalgebra::Vector3;

fn sensor() -> SensorConstants {
    SensorConstants::new(640.0, 640.0, 0.01, 0.01, 320.0, 240.0, 1.0).unwrap()
}

/// A camera 600 mm in front of the board centre (cx, cy), turned by `rpy`.
fn camera(rpy: [f64; 3], board_center: (f64, f64), dist: f64, kappa1: f64) -> Camera {
    let r = cps_vision::camera::rotation_from_rpy(rpy[0], rpy[1], rpy[2]);
    let c = Vector3::new(board_center.0, board_center.1, 0.0);
    // p_c = R (p_w − c) + (0, 0, dist): the board centre on the optical axis.
    let t = Vector3::new(0.0, 0.0, dist) - r * c;
    Camera::new(sensor(), 8.0, kappa1, r, t).unwrap()
}

fn errors(cam: &Camera, d: &TargetDetection) -> (f64, f64) {
    let mut s = 0.0;
    let mut m = 0.0f64;
    for (p, w) in d.image_points.iter().zip(&d.world_points) {
        let q = cam.project(w).unwrap();
        let e = (p - q).norm();
        s += e * e;
        m = m.max(e);
    }
    ((s / d.image_points.len() as f64).sqrt(), m)
}

const VIEWS: [[f64; 3]; 5] = [
    [0.0, 0.0, 0.0],
    [0.35, 0.0, 0.1],
    [0.0, -0.4, -0.2],
    [-0.3, 0.3, 0.3],
    [0.2, 0.25, 2.0],
];

#[test]
fn chessboard_corners_within_0_1_px() {
    let target = ChessboardTarget::new(9, 6, 30.0).unwrap();
    let mut worst: f64 = 0.0;
    for (k, rpy) in VIEWS.iter().enumerate() {
        let cam = camera(*rpy, (120.0, 75.0), 650.0, 2e-3);
        let img = render_target(&cam, &target, 640, 480, &RenderOptions::default());
        let d = detect_chessboard(&img, &target, &ChessboardOptions::default())
            .unwrap_or_else(|e| panic!("view {k}: {e}"));
        let (rms, max) = errors(&cam, &d);
        eprintln!("chessboard view {k}: RMS {rms:.4} px, max {max:.4} px");
        worst = worst.max(rms);
    }
    assert!(worst < 0.1, "{worst}");
}

#[test]
fn square_grid_corners_within_0_1_px() {
    let target = SquareGridTarget::cps_default();
    let (x0, y0, x1, y1) = target.extent();
    let c = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let mut worst: f64 = 0.0;
    // The square grid is symmetric: its order assumes a camera upright within ±90°.
    let mut views = VIEWS;
    views[4][2] = 0.7;
    for (k, rpy) in views.iter().enumerate() {
        let cam = camera(*rpy, c, 700.0, 2e-3);
        let img = render_target(&cam, &target, 640, 480, &RenderOptions::default());
        let d = detect_square_grid(&img, &target, &SquareGridOptions::default())
            .unwrap_or_else(|e| panic!("view {k}: {e}"));
        assert_eq!(d.image_points.len(), target.corner_count());
        let (rms, max) = errors(&cam, &d);
        eprintln!("square grid view {k}: RMS {rms:.4} px, max {max:.4} px");
        worst = worst.max(rms);
    }
    assert!(worst < 0.1, "{worst}");
}

#[test]
fn square_grid_bad_input() {
    let target = SquareGridTarget::cps_default();
    let (x0, y0, x1, y1) = target.extent();
    // Board centre shifted so that part of the pattern leaves the image.
    let cam = camera(
        [0.0, 0.0, 0.0],
        (0.5 * (x0 + x1) + 150.0, 0.5 * (y0 + y1)),
        700.0,
        0.0,
    );
    let img = render_target(&cam, &target, 640, 480, &RenderOptions::default());
    let e = detect_square_grid(&img, &target, &SquareGridOptions::default()).unwrap_err();
    eprintln!("partial: {e}");
    assert!(matches!(e, VisionError::TargetNotFound { .. }));
    // Wrong grid size.
    let cam = camera(
        [0.0, 0.0, 0.0],
        (0.5 * (x0 + x1), 0.5 * (y0 + y1)),
        700.0,
        0.0,
    );
    let img = render_target(&cam, &target, 640, 480, &RenderOptions::default());
    let wrong = SquareGridTarget::new(6, 5, 25.0, 25.0, 30.0).unwrap();
    let e = detect_square_grid(&img, &wrong, &SquareGridOptions::default()).unwrap_err();
    eprintln!("wrong size: {e}");
    assert!(matches!(e, VisionError::TargetNotFound { .. }));
    // No target.
    let blank = image::GrayImage::from_pixel(640, 480, image::Luma([200]));
    let e = detect_square_grid(&blank, &target, &SquareGridOptions::default()).unwrap_err();
    eprintln!("blank: {e}");
    assert!(matches!(e, VisionError::TargetNotFound { .. }));
    for (w, h) in [(0, 0), (1, 1)] {
        let e = detect_square_grid(
            &image::GrayImage::new(w, h),
            &target,
            &SquareGridOptions::default(),
        );
        assert!(matches!(e, Err(VisionError::TargetImageTooSmall { .. })));
    }
    assert!(matches!(
        SquareGridTarget::new(1, 5, 25.0, 25.0, 30.0),
        Err(VisionError::InvalidTarget { .. })
    ));
    assert!(matches!(
        SquareGridTarget::new(7, 5, 25.0, -1.0, 30.0),
        Err(VisionError::InvalidTarget { .. })
    ));
}

/// Multi-view calibration from rendered chessboard images with a known camera: the
/// estimated f, κ1, Cx, Cy lie within 3 stated standard deviations of the truth.
#[test]
fn calibration_from_rendered_views_within_stated_sigma() {
    use cps_vision::target::{CalibrationTarget, ImageCalibrationOptions, calibrate};
    let target = ChessboardTarget::new(9, 6, 30.0).unwrap();
    let mut truth_sensor = sensor();
    truth_sensor.cx = 326.0;
    truth_sensor.cy = 236.0;
    let views = [
        [0.3, 0.2, 0.1],
        [-0.35, 0.25, -0.2],
        [0.25, -0.4, 0.3],
        [-0.2, -0.3, 1.5],
        [0.4, 0.1, -1.2],
        [0.1, 0.45, 0.6],
    ];
    let images: Vec<_> = views
        .iter()
        .map(|rpy| {
            let mut cam = camera(*rpy, (120.0, 75.0), 650.0, 2e-3);
            cam.sensor = truth_sensor;
            render_target(&cam, &target, 640, 480, &RenderOptions::default())
        })
        .collect();
    let cal = calibrate(
        &images,
        &CalibrationTarget::Chessboard(target),
        &sensor(),
        &ImageCalibrationOptions::default(),
    )
    .unwrap();
    let c = &cal.calibration.cameras[0];
    let u = cal.calibration.uncertainty.as_ref().unwrap();
    let checks = [
        ("f", c.f, 8.0),
        ("kappa1", c.kappa1, 2e-3),
        ("Cx", c.sensor.cx, 326.0),
        ("Cy", c.sensor.cy, 236.0),
    ];
    eprintln!("rendered multi-view: RMS {:.4} px", cal.calibration.rms_px);
    for (name, est, truth) in checks {
        let sd = u.std_of(name).unwrap();
        eprintln!(
            "  {name}: {est:.6} (truth {truth}, σ {sd:.2e}, {:.2} σ)",
            (est - truth) / sd
        );
        assert!(
            (est - truth).abs() < 3.0 * sd,
            "{name}: {est} vs {truth} (σ {sd})"
        );
    }
    assert!(cal.calibration.rms_px < 0.1);
}

/// The paper's three-position procedure on rendered square-grid images: the pattern moved
/// by known amounts along its normal, all corners in one frame, non-coplanar Tsai; the
/// camera parameters and the camera's location on the robot within 3 stated σ.
#[test]
fn three_position_procedure() {
    use cps_spmodel::Location;
    use cps_vision::rig::PatternPlacement;
    use cps_vision::target::{
        CalibrationTarget, ImageCalibrationOptions, calibrate_three_positions,
    };
    use nalgebra::Matrix3;
    let target = SquareGridTarget::cps_default();
    // Camera on the robot: planar location x_rc, height 500 mm, axis horizontal.
    let x_rc = Location::new(200.0, 50.0, 0.1);
    let h = 500.0;
    let (s, c) = x_rc.phi.sin_cos();
    let r_cr = Matrix3::new(s, -c, 0.0, 0.0, 0.0, -1.0, c, s, 0.0);
    let c_r = Vector3::new(x_rc.x, x_rc.y, h);
    let mut truth_sensor = sensor();
    truth_sensor.cx = 324.0;
    truth_sensor.cy = 238.0;
    let (_, _, x1, y1) = target.extent();
    let placements: Vec<PatternPlacement> = [700.0, 800.0, 900.0]
        .iter()
        .map(|&d| {
            // Pattern centred on the axis at distance d, slightly turned.
            let ahead = x_rc.compose(&Location::new(d, 0.5 * x1 - 15.0, 0.0));
            PatternPlacement {
                x_rp: Location::new(ahead.x, ahead.y, x_rc.phi + 0.15),
                z: h + 0.5 * y1 - 15.0,
                cov: Matrix3::zeros(),
            }
        })
        .collect();
    let images: Vec<_> = placements
        .iter()
        .map(|p| {
            let (r_rp, t_rp) = p.pose_in_robot();
            let cam =
                Camera::new(truth_sensor, 8.0, 2e-3, r_cr * r_rp, r_cr * (t_rp - c_r)).unwrap();
            render_target(&cam, &target, 640, 480, &RenderOptions::default())
        })
        .collect();
    let out = calibrate_three_positions(
        &images,
        &CalibrationTarget::SquareGrid(target),
        &placements,
        &sensor(),
        &ImageCalibrationOptions::default(),
    )
    .unwrap();
    let cam = &out.calibration.camera;
    let u = out.calibration.uncertainty.as_ref().unwrap();
    eprintln!(
        "three positions: RMS {:.4} px, f {:.5} (σ {:.1e}), κ1 {:.3e}, centre ({:.2}, {:.2})",
        out.calibration.report.distorted.rms,
        cam.f,
        u.std_of("f").unwrap(),
        cam.kappa1,
        cam.sensor.cx,
        cam.sensor.cy
    );
    for (name, est, truth) in [
        ("f", cam.f, 8.0),
        ("kappa1", cam.kappa1, 2e-3),
        ("Cx", cam.sensor.cx, 324.0),
        ("Cy", cam.sensor.cy, 238.0),
    ] {
        let sd = u.std_of(name).unwrap();
        assert!(
            (est - truth).abs() < 3.0 * sd,
            "{name}: {est} vs {truth} (σ {sd})"
        );
    }
    let e = out.x_rc.loc.relative(&x_rc).to_vector();
    let cov = Matrix3::from_fn(|i, j| out.x_rc.cov[(i, j)]);
    let nees = (e.transpose() * cov.try_inverse().unwrap() * e)[(0, 0)];
    eprintln!(
        "  x_rc {:?} (truth {:?}), NEES {nees:.2}",
        out.x_rc.loc, x_rc
    );
    // χ²(3) 99.9 % quantile.
    assert!(nees < 16.27, "{nees}");
}
