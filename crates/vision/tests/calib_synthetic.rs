//! Synthetic and real-data tests of the Tsai calibration: noise-free recovery, degenerate
//! data as typed errors, honest standard deviations (NEES over seeded trials), the
//! multi-view planar calibration, and the real stereo-cube points.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_vision::VisionError;
use cps_vision::calib::{
    CalibrationPoints, FullOptions, MultiViewOptions, WillsonLmSettings, calibrate_coplanar,
    calibrate_coplanar_full, calibrate_noncoplanar, calibrate_noncoplanar_full,
    calibrate_noncoplanar_with, calibrate_planar_views,
};
use cps_vision::camera::{Camera, SensorConstants};
use nalgebra::{DMatrix, DVector, Point2, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn sensor() -> SensorConstants {
    SensorConstants::photometrics_star_i()
}

fn true_ncc() -> Camera {
    let mut s = sensor();
    s.cx = 262.0;
    s.cy = 212.0;
    s.sx = 1.002;
    Camera::from_rpy(
        s,
        70.0,
        -6e-4,
        [30f64.to_radians(), 1f64.to_radians(), 2f64.to_radians()],
        Vector3::new(-100.0, -85.0, 2000.0),
    )
    .unwrap()
}

fn true_cc() -> Camera {
    let mut s = sensor();
    s.cx = 262.0;
    s.cy = 212.0;
    Camera::from_rpy(
        s,
        270.0,
        -6e-4,
        [20f64.to_radians(), 5f64.to_radians(), 88f64.to_radians()],
        Vector3::new(150.0, -75.0, 6600.0),
    )
    .unwrap()
}

fn grid(nz: usize) -> Vec<Point3<f64>> {
    let mut w = Vec::new();
    for z in 0..nz {
        for x in 0..10 {
            for y in 0..10 {
                w.push(Point3::new(
                    10.0 + 20.0 * x as f64,
                    10.0 + 20.0 * y as f64,
                    20.0 * z as f64,
                ));
            }
        }
    }
    w
}

fn observe(
    cam: &Camera,
    world: &[Point3<f64>],
    noise_px: f64,
    rng: &mut ChaCha8Rng,
) -> CalibrationPoints {
    let n = Normal::new(0.0, noise_px.max(1e-300)).unwrap();
    let image = world
        .iter()
        .map(|p| {
            let q = cam.project(p).unwrap();
            if noise_px > 0.0 {
                Point2::new(q.x + n.sample(rng), q.y + n.sample(rng))
            } else {
                q
            }
        })
        .collect();
    CalibrationPoints::new(world.to_vec(), image).unwrap()
}

fn assert_camera_close(est: &Camera, truth: &Camera, rel: f64, what: &str) {
    let r = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
    let checks = [
        ("f", est.f, truth.f),
        ("Cx", est.sensor.cx, truth.sensor.cx),
        ("Cy", est.sensor.cy, truth.sensor.cy),
        ("sx", est.sensor.sx, truth.sensor.sx),
        ("Tx", est.t.x, truth.t.x),
        ("Ty", est.t.y, truth.t.y),
        ("Tz", est.t.z, truth.t.z),
    ];
    for (name, a, b) in checks {
        assert!(r(a, b) <= rel, "{what}: {name} {a} vs {b}");
    }
    assert!(
        (est.kappa1 - truth.kappa1).abs() <= rel * truth.kappa1.abs(),
        "{what}: kappa1 {} vs {}",
        est.kappa1,
        truth.kappa1
    );
    assert!((est.r - truth.r).norm() <= rel, "{what}: R");
}

#[test]
fn noise_free_full_optimisation_recovers_every_parameter() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let truth = true_ncc();
    let pts = observe(&truth, &grid(3), 0.0, &mut rng);
    let cal = calibrate_noncoplanar_full(&sensor(), &pts, &FullOptions::default()).unwrap();
    assert_camera_close(&cal.camera, &truth, 1e-6, "non-coplanar full");
    assert!(cal.report.distorted.max < 1e-6);

    let truth = true_cc();
    let pts = observe(&truth, &grid(1), 0.0, &mut rng);
    let cal = calibrate_coplanar_full(&sensor(), &pts, &FullOptions::default()).unwrap();
    assert_camera_close(&cal.camera, &truth, 1e-6, "coplanar full");
}

#[test]
fn noise_free_basic_with_true_centre_recovers_every_parameter() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut truth = true_ncc();
    truth.sensor.cx = 258.0;
    truth.sensor.cy = 204.0;
    let pts = observe(&truth, &grid(3), 0.0, &mut rng);
    // Tsai's Tx = U4 Ty / sx (Willson omits the division by sx)
    let settings = WillsonLmSettings {
        willson_tx: false,
        ftol: 1e-15,
        xtol: 1e-15,
        ..WillsonLmSettings::default()
    };
    let cal = calibrate_noncoplanar_with(&sensor(), &pts, &settings).unwrap();
    assert_camera_close(&cal.camera, &truth, 1e-6, "non-coplanar basic");
    // Willson's own choice is off by the factor sx in Tx, hence biased
    let w = calibrate_noncoplanar(&sensor(), &pts).unwrap();
    assert!((w.camera.t.x / truth.t.x - truth.sensor.sx).abs() < 1e-3);
}

#[test]
fn degenerate_data_are_typed_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let truth = true_ncc();
    let pts = observe(&truth, &grid(3), 0.0, &mut rng);
    // too few points
    let few = CalibrationPoints::new(pts.world[..6].to_vec(), pts.image[..6].to_vec()).unwrap();
    assert!(matches!(
        calibrate_noncoplanar(&sensor(), &few),
        Err(VisionError::TooFewPoints {
            needed: 7,
            got: 6,
            ..
        })
    ));
    // NaN and mismatched lengths
    let mut img = pts.image.clone();
    img[5].x = f64::NAN;
    assert!(matches!(
        CalibrationPoints::new(pts.world.clone(), img),
        Err(VisionError::NonFinitePoint { index: 5, .. })
    ));
    assert!(matches!(
        CalibrationPoints::new(pts.world.clone(), pts.image[..10].to_vec()),
        Err(VisionError::PointCountMismatch { .. })
    ));
    // coplanar data given to the non-coplanar method
    let plane = observe(&truth, &grid(1), 0.0, &mut rng);
    assert!(matches!(
        calibrate_noncoplanar(&sensor(), &plane),
        Err(VisionError::DegenerateCalibration { .. })
    ));
    // non-coplanar data given to the coplanar method
    assert!(matches!(
        calibrate_coplanar(&sensor(), &pts),
        Err(VisionError::NotCoplanar { .. })
    ));
    // collinear points
    let line: Vec<_> = (0..20)
        .map(|i| Point3::new(10.0 * i as f64 + 5.0, 7.0, 0.0))
        .collect();
    let line_pts = observe(&true_cc(), &line, 0.0, &mut rng);
    assert!(matches!(
        calibrate_coplanar(&sensor(), &line_pts),
        Err(VisionError::DegenerateCalibration { .. })
    ));
    // a plane seen head-on
    let mut s = sensor();
    s.cx = 258.0;
    let head_on = Camera::from_rpy(
        s,
        70.0,
        -6e-4,
        [0.0, 0.0, 0.3],
        Vector3::new(-100.0, -80.0, 2000.0),
    )
    .unwrap();
    let hp = observe(&head_on, &grid(1), 0.0, &mut rng);
    assert!(matches!(
        calibrate_coplanar(&sensor(), &hp),
        Err(VisionError::DegenerateCalibration { .. })
    ));
    // Ty = 0: the world origin on the camera's y_c = 0 plane
    let mut s = sensor();
    s.cx = 258.0;
    let ty0 = Camera::from_rpy(
        s,
        70.0,
        -6e-4,
        [0.5, 0.02, 0.03],
        Vector3::new(-100.0, 0.0, 2000.0),
    )
    .unwrap();
    let tp = observe(&ty0, &grid(3), 0.0, &mut rng);
    let r = calibrate_noncoplanar(&sensor(), &tp);
    assert!(
        matches!(r, Err(VisionError::DegenerateCalibration { .. })),
        "{r:?}"
    );
    // invalid sensor
    let mut bad = sensor();
    bad.dx = f64::NAN;
    assert!(calibrate_noncoplanar(&bad, &pts).is_err());
}

#[test]
fn reported_standard_deviations_are_consistent_with_errors() {
    // 40 seeded trials, 0.2 px noise: NEES of all 11 parameters against the reported
    // covariance; N·mean NEES ~ χ²(440), 99.9 % band of the mean ≈ [8.8, 13.4]
    let truth = true_ncc();
    let world = grid(3);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let trials = 40;
    let mut sum = 0.0;
    let mut sum_f = 0.0;
    for _ in 0..trials {
        let pts = observe(&truth, &world, 0.2, &mut rng);
        let cal = calibrate_noncoplanar_full(&sensor(), &pts, &FullOptions::default()).unwrap();
        let u = cal.uncertainty.unwrap();
        let rpy = truth.rpy();
        let true_vals: Vec<f64> = u
            .names
            .iter()
            .map(|n| match n.as_str() {
                "f" => truth.f,
                "kappa1" => truth.kappa1,
                "Cx" => truth.sensor.cx,
                "Cy" => truth.sensor.cy,
                "sx" => truth.sensor.sx,
                "Rx" => rpy[0],
                "Ry" => rpy[1],
                "Rz" => rpy[2],
                "Tx" => truth.t.x,
                "Ty" => truth.t.y,
                "Tz" => truth.t.z,
                other => panic!("{other}"),
            })
            .collect();
        let e = DVector::from_iterator(
            true_vals.len(),
            u.values.iter().zip(&true_vals).map(|(a, b)| a - b),
        );
        let c: DMatrix<f64> = u.covariance.clone();
        let nees = (e.transpose() * c.clone().cholesky().unwrap().solve(&e))[(0, 0)];
        sum += nees;
        let zf = (u.values[0] - truth.f) / u.std[0];
        sum_f += zf * zf;
    }
    let mean = sum / trials as f64;
    let mean_f = sum_f / trials as f64;
    println!("mean NEES {mean:.3} (11 parameters), mean z² of f {mean_f:.3}");
    assert!((8.8..13.4).contains(&mean), "mean NEES {mean}");
    // one parameter: N·z̄² ~ χ²(40), 99.9 % band of the mean ≈ [0.43, 1.84]
    assert!((0.43..1.84).contains(&mean_f), "mean z² of f {mean_f}");
}

/// A 9×6 chessboard with 25 mm squares (z = 0) seen by a small camera from several poses.
fn chessboard_views(noise_px: f64, seed: u64) -> (Camera, Vec<CalibrationPoints>) {
    let mut s = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
    s.cx = 324.0;
    s.cy = 236.5;
    let intr = Camera::from_rpy(
        s,
        4.0,
        -4e-3,
        [0.0, 0.0, 0.0],
        Vector3::new(0.0, 0.0, 500.0),
    )
    .unwrap();
    let board: Vec<Point3<f64>> = (0..6)
        .flat_map(|r| (0..9).map(move |c| Point3::new(25.0 * c as f64, 25.0 * r as f64, 0.0)))
        .collect();
    let poses = [
        ([0.5, 0.1, 0.05], [-100.0, -60.0, 420.0]),
        ([-0.45, 0.2, -0.1], [-90.0, -70.0, 450.0]),
        ([0.3, -0.5, 0.2], [-110.0, -50.0, 480.0]),
        ([-0.2, 0.45, 1.2], [-20.0, -110.0, 430.0]),
        ([0.6, 0.3, -0.4], [-120.0, -40.0, 500.0]),
        ([0.1, -0.6, -1.4], [-60.0, 60.0, 470.0]),
        // seen head-on and nearly so (2°): no f, Tz of their own in Tsai's method
        ([0.0, 0.0, 0.2], [-100.0, -60.0, 450.0]),
        ([0.03, -0.02, -0.1], [-90.0, -70.0, 430.0]),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut views = Vec::new();
    for (rpy, t) in poses {
        let cam =
            Camera::from_rpy(intr.sensor, intr.f, intr.kappa1, rpy, Vector3::from(t)).unwrap();
        views.push(observe(&cam, &board, noise_px, &mut rng));
    }
    (intr, views)
}

#[test]
fn multi_view_planar_calibration() {
    let start = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
    let (intr, views) = chessboard_views(0.0, 5);
    let cal = calibrate_planar_views(&start, &views, &MultiViewOptions::default()).unwrap();
    let c = &cal.cameras[0];
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(rel(c.f, intr.f) < 1e-6, "f {}", c.f);
    assert!(rel(c.kappa1, intr.kappa1) < 1e-6, "kappa1 {}", c.kappa1);
    assert!(
        rel(c.sensor.cx, intr.sensor.cx) < 1e-6,
        "Cx {}",
        c.sensor.cx
    );
    assert!(
        rel(c.sensor.cy, intr.sensor.cy) < 1e-6,
        "Cy {}",
        c.sensor.cy
    );
    assert!(cal.rms_px < 1e-6);
    assert!(cal.outlier_views.is_empty());

    // noisy views, one of them corrupted: it is flagged
    let (_, mut views) = chessboard_views(0.1, 6);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let n = Normal::new(0.0, 2.0).unwrap();
    for p in &mut views[2].image {
        p.x += n.sample(&mut rng);
        p.y += n.sample(&mut rng);
    }
    let cal = calibrate_planar_views(&start, &views, &MultiViewOptions::default()).unwrap();
    assert_eq!(cal.outlier_views, vec![2]);
    let u = cal.uncertainty.unwrap();
    assert!(u.std_of("f").unwrap() > 0.0);
    assert!(u.std_of("Tz[7]").unwrap() > 0.0);
    assert!(matches!(
        calibrate_planar_views(&start, &[], &MultiViewOptions::default()),
        Err(VisionError::TooFewPoints { .. })
    ));
}

#[test]
fn real_stereo_cube_points() {
    // bailus/tsai-calibration: a three-face cube seen by a stereo camera; 26 points
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/calibration/tsai/bailus-stereo-cube/points.csv"
    ))
    .unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .collect();
    let s = SensorConstants::new(3000.0, 3000.0, 1.096e-3, 1.096e-3, 1500.0, 1500.0, 1.0).unwrap();
    let world: Vec<_> = rows.iter().map(|r| Point3::new(r[0], r[1], r[2])).collect();
    let mut centres = Vec::new();
    for (u, v) in [(3, 4), (5, 6)] {
        // the file's v axis points up (its own fit reports f < 0): Tsai's rows grow down
        let image = rows
            .iter()
            .map(|r| Point2::new(r[u], 3000.0 - r[v]))
            .collect();
        let pts = CalibrationPoints::new(world.clone(), image).unwrap();
        let cal = calibrate_noncoplanar_full(&s, &pts, &FullOptions::default()).unwrap();
        println!(
            "f {:.4} mm kappa1 {:.4e} C ({:.1}, {:.1}) sx {:.5}; mean error {:.3} px, max {:.3}",
            cal.camera.f,
            cal.camera.kappa1,
            cal.camera.sensor.cx,
            cal.camera.sensor.cy,
            cal.camera.sensor.sx,
            cal.report.distorted.mean,
            cal.report.distorted.max
        );
        // that project's own fit: mean 2.51 px (left), 3.58 px (right)
        assert!(cal.report.distorted.mean < 2.51);
        centres.push(cal.camera.center_in_world());
    }
    let baseline = (centres[0] - centres[1]).norm();
    let distance = centres[0].coords.norm();
    println!("baseline {baseline:.2} mm (reference 33 mm), distance {distance:.1} mm (233)");
    // 26 points barely determine Cx, Cy (11 parameters), which moves the optical
    // centres: the baseline comes out at 22.7 mm (that project: 32.5 mm); only a loose
    // check here
    assert!((15.0..45.0).contains(&baseline), "baseline {baseline}");
    assert!((200.0..300.0).contains(&distance), "distance {distance}");
}

/// A close, strongly tilted plane with strong distortion: Tsai's linear f, Tz are poor and
/// his sign test picks the mirrored rotation (the basic method runs off to f ≈ 1e7 mm);
/// the full optimisation, started from both rotation solutions, still finds the truth.
#[test]
fn close_tilted_plane_full_optimisation_recovers_truth() {
    let mut s = sensor();
    s.cx = 262.0;
    s.cy = 212.0;
    let truth = Camera::from_rpy(
        s,
        70.0,
        -6e-4,
        [35f64.to_radians(), 5f64.to_radians(), 88f64.to_radians()],
        Vector3::new(-80.0, -90.0, 1500.0),
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let pts = observe(&truth, &grid(1), 0.0, &mut rng);
    let basic = calibrate_coplanar(&sensor(), &pts).unwrap();
    assert!(basic.camera.f > 1e4, "basic f {}", basic.camera.f);
    let cal = calibrate_coplanar_full(&sensor(), &pts, &FullOptions::default()).unwrap();
    assert_camera_close(&cal.camera, &truth, 1e-6, "close tilted plane");
}
