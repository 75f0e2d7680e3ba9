//! Real data: OpenCV's 13 left-camera chessboard images (9×6 inner corners), through the
//! multi-view planar Tsai calibration from the detector's golden corners
//! (data/calibration/opencv-chessboard/corners.golden.json), compared with OpenCV's
//! `calibrateCamera` (README there: fx = 536.07, fy = 536.01, cx = 342.37, cy = 235.53,
//! RMS 0.408 px with five distortion coefficients, on OpenCV's own corners).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_vision::calib::{CalibrationPoints, MultiViewOptions, calibrate_planar_views};
use cps_vision::camera::SensorConstants;
use nalgebra::{Point2, Point3};

#[test]
fn opencv_chessboard_views() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/calibration/opencv-chessboard/corners.golden.json"
    ))
    .unwrap();
    let corners: Vec<Vec<[f64; 2]>> = serde_json::from_str(&text).unwrap();
    assert_eq!(corners.len(), 13);
    // board frame: 9 corners along x per row, rows along y; 25 mm squares (unit arbitrary)
    let board: Vec<Point3<f64>> = (0..6)
        .flat_map(|r| (0..9).map(move |c| Point3::new(25.0 * c as f64, 25.0 * r as f64, 0.0)))
        .collect();
    let views: Vec<CalibrationPoints> = corners
        .iter()
        .map(|v| {
            assert_eq!(v.len(), 54);
            let image = v.iter().map(|p| Point2::new(p[0], p[1])).collect();
            CalibrationPoints::new(board.clone(), image).unwrap()
        })
        .collect();
    // nominal 6 µm pixels: only f/d'x matters; start at the image centre
    let sensor = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
    for fit_sx in [false, true] {
        let mut opts = MultiViewOptions::default();
        opts.full.fit_sx = fit_sx;
        let cal = calibrate_planar_views(&sensor, &views, &opts).unwrap();
        let c = &cal.cameras[0];
        let fp = c.focal_length_pixels();
        let per_view: Vec<String> = cal
            .reports
            .iter()
            .map(|r| format!("{:.2}", r.distorted.rms))
            .collect();
        let u = cal.uncertainty.as_ref().unwrap();
        println!(
            "fit_sx {fit_sx}: fx {:.2} fy {:.2} px, C ({:.2}, {:.2}), kappa1 {:.4e} /mm², sx {:.5}; \
             RMS {:.3} px; per view {per_view:?}; outliers {:?}; std f {:.4} mm, Cx {:.2} Cy {:.2} px",
            fp.x,
            fp.y,
            c.sensor.cx,
            c.sensor.cy,
            c.kappa1,
            c.sensor.sx,
            cal.rms_px,
            cal.outlier_views,
            u.std_of("f").unwrap(),
            u.std_of("Cx").unwrap(),
            u.std_of("Cy").unwrap(),
        );
        // one radial coefficient against OpenCV's five: f within 2 %, centre within 10 px
        assert!((fp.y - 536.0).abs() < 0.02 * 536.0, "fy {}", fp.y);
        assert!((c.sensor.cx - 342.4).abs() < 10.0, "cx {}", c.sensor.cx);
        assert!((c.sensor.cy - 235.5).abs() < 10.0, "cy {}", c.sensor.cy);
        assert!(cal.rms_px < 0.6, "RMS {}", cal.rms_px);
        // with the detector's corners no view stands out (OpenCV's own corners make left02
        // an outlier at 1.22 px)
        assert!(cal.outlier_views.is_empty(), "{:?}", cal.outlier_views);
    }
}

fn opencv_views() -> Vec<CalibrationPoints> {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/calibration/opencv-chessboard/corners.golden.json"
    ))
    .unwrap();
    let corners: Vec<Vec<[f64; 2]>> = serde_json::from_str(&text).unwrap();
    let board: Vec<Point3<f64>> = (0..6)
        .flat_map(|r| (0..9).map(move |c| Point3::new(25.0 * c as f64, 25.0 * r as f64, 0.0)))
        .collect();
    corners
        .iter()
        .map(|v| {
            let image = v.iter().map(|p| Point2::new(p[0], p[1])).collect();
            CalibrationPoints::new(board.clone(), image).unwrap()
        })
        .collect()
}

/// The report covers every view: the overall RMS and maximum against an independent
/// recomputation (projection of every corner with each view's camera), per-view figures,
/// the outlier rule, parameter σ and correlated pairs.
#[test]
fn report_covers_every_view() {
    let views = opencv_views();
    let sensor = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
    let cal = calibrate_planar_views(&sensor, &views, &MultiViewOptions::default()).unwrap();
    let (mut sse, mut n, mut max) = (0.0, 0usize, 0.0f64);
    for (k, (cam, view)) in cal.cameras.iter().zip(&views).enumerate() {
        let mut vs = 0.0;
        let mut vmax = 0.0f64;
        for (p, q) in view.world.iter().zip(&view.image) {
            let e = (cam.project(p).unwrap() - q).norm();
            vs += e * e;
            vmax = vmax.max(e);
        }
        let vrms = (vs / view.len() as f64).sqrt();
        assert!((vrms - cal.views[k].rms_px).abs() < 1e-9, "view {k}");
        assert!((vmax - cal.views[k].max_px).abs() < 1e-9, "view {k}");
        assert_eq!(cal.views[k].points, 54);
        sse += vs;
        n += view.len();
        max = max.max(vmax);
    }
    let rms = (sse / n as f64).sqrt();
    assert!(
        (cal.rms_px - rms).abs() <= 0.01 * rms,
        "{} vs {rms}",
        cal.rms_px
    );
    assert!((cal.report.distorted.rms - rms).abs() <= 0.01 * rms);
    assert!((cal.max_px - max).abs() < 1e-9);
    assert_eq!(cal.report.points.len(), 13 * 54);
    // OpenCV's calibrateCamera on its own corners: 0.408 px (goal: within 10 % or lower)
    assert!(cal.rms_px < 1.1 * 0.408, "RMS {}", cal.rms_px);
    let rule = cal.outlier_rule;
    assert!(rule.threshold_px > rule.median_px && rule.sigma_px > 0.0);
    assert!(cal.views.iter().all(|v| !v.outlier));
    // f and the Tz of the views are strongly correlated (the classic pair); every listed
    // pair is at or above the threshold, strongest first
    assert!(!cal.correlated.is_empty());
    assert!(cal.correlated.iter().all(|p| p.rho.abs() >= 0.95));
    assert!(
        cal.correlated
            .windows(2)
            .all(|w| w[0].rho.abs() >= w[1].rho.abs())
    );
    println!(
        "RMS {:.4} px (max {:.3}), rule {:?}, {} correlated pairs, first {:?}, starts {:?}",
        cal.rms_px,
        cal.max_px,
        cal.outlier_rule,
        cal.correlated.len(),
        cal.correlated.first(),
        cal.start_check
    );
}

/// The Schur-complement solver gives the dense solver's results.
#[test]
fn schur_solver_matches_the_dense_one() {
    use cps_vision::calib::MultiViewSolver;
    let views = opencv_views();
    let sensor = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
    for fit_sx in [false, true] {
        let mut schur = MultiViewOptions::default();
        schur.full.fit_sx = fit_sx;
        let dense = MultiViewOptions {
            solver: MultiViewSolver::Dense,
            ..schur
        };
        let a = calibrate_planar_views(&sensor, &views, &schur).unwrap();
        let b = calibrate_planar_views(&sensor, &views, &dense).unwrap();
        let (ca, cb) = (&a.cameras[0], &b.cameras[0]);
        let rel = |x: f64, y: f64| (x - y).abs() / y.abs().max(1e-12);
        assert!(rel(ca.f, cb.f) < 1e-6, "f {} vs {}", ca.f, cb.f);
        assert!(rel(ca.kappa1, cb.kappa1) < 1e-5, "kappa1");
        assert!((ca.sensor.cx - cb.sensor.cx).abs() < 1e-4);
        assert!((ca.sensor.cy - cb.sensor.cy).abs() < 1e-4);
        assert!((ca.sensor.sx - cb.sensor.sx).abs() < 1e-8);
        assert!(
            rel(a.rms_px, b.rms_px) < 1e-8,
            "{} vs {}",
            a.rms_px,
            b.rms_px
        );
        for (x, y) in a.cameras.iter().zip(&b.cameras) {
            assert!((x.t - y.t).norm() < 1e-3);
            assert!((x.r - y.r).norm() < 1e-7);
        }
        let (ua, ub) = (a.uncertainty.unwrap(), b.uncertainty.unwrap());
        for (sa, sb) in ua.std.iter().zip(&ub.std) {
            // The two solvers stop at slightly different iterates, and the σ of weakly
            // determined parameters follow: measured 0.7 % to 19 % apart (the latter in the
            // workspace build, whose dependency features differ). Only their order of
            // magnitude is compared here; the estimates themselves agree to the bounds above.
            assert!(
                sa.is_finite() && *sa > 0.0 && rel(*sa, *sb) < 0.5,
                "σ {sa} vs {sb}"
            );
        }
    }
}

/// A wildly wrong given centre: Zhang's homography start does not use it, so the result is
/// the one from the right centre, and the start check records both starts.
#[test]
fn a_bad_given_centre_does_not_change_the_result() {
    let views = opencv_views();
    let good = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
    let mut bad = good;
    bad.cx = -5.0;
    bad.cy = 600.0;
    let a = calibrate_planar_views(&good, &views, &MultiViewOptions::default()).unwrap();
    let b = calibrate_planar_views(&bad, &views, &MultiViewOptions::default()).unwrap();
    println!("bad start: {:?}", b.start_check);
    assert!((a.cameras[0].f - b.cameras[0].f).abs() < 1e-6 * a.cameras[0].f);
    assert!((a.cameras[0].sensor.cy - b.cameras[0].sensor.cy).abs() < 1e-3);
    assert!((a.rms_px - b.rms_px).abs() < 1e-6);
    assert_eq!(b.start_check.starts.len(), 2);
    assert!(b.start_check.starts.iter().any(|s| s.kept));
    if b.start_check.depends_on_start {
        assert!(
            b.start_check
                .warning()
                .unwrap()
                .contains("depends on its start")
        );
    }
}
