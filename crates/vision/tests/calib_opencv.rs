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
