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
