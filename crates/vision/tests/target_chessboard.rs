//! The chessboard detector on OpenCV's 13 left-camera sample images
//! (`data/calibration/opencv-chessboard`): detection, golden corners, repeatability, bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_vision::VisionError;
use cps_vision::target::{
    ChessboardOptions, ChessboardTarget, SubPixOptions, detect_chessboard, gray_to_f32_image,
    load_gray, refine_corner,
};
use image::{GrayImage, Luma};
use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const DIR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../data/calibration/opencv-chessboard"
);
const NAMES: [&str; 13] = [
    "left01", "left02", "left03", "left04", "left05", "left06", "left07", "left08", "left09",
    "left11", "left12", "left13", "left14",
];

fn board() -> ChessboardTarget {
    ChessboardTarget::new(9, 6, 1.0).unwrap()
}

fn image(name: &str) -> GrayImage {
    load_gray(format!("{DIR}/{name}.jpg")).unwrap()
}

fn rms(a: &[Point2<f64>], b: &[Point2<f64>]) -> f64 {
    assert_eq!(a.len(), b.len());
    (a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm_squared())
        .sum::<f64>()
        / a.len() as f64)
        .sqrt()
}

/// All 13 views are found, and the corners match the golden file (regenerate with
/// `REGENERATE=1`) to 0.02 px (the refinement stops at steps below 0.01 px, so a changed
/// starting point moves the result by up to about that much).
#[test]
fn all_13_found_and_golden() {
    let opts = ChessboardOptions::default();
    let mut all = Vec::new();
    for n in NAMES {
        let d =
            detect_chessboard(&image(n), &board(), &opts).unwrap_or_else(|e| panic!("{n}: {e}"));
        assert_eq!(d.image_points.len(), 54);
        assert_eq!(d.world_points.len(), 54);
        // Right-handed ordering: col direction × row direction > 0 in the image (y down).
        let v1 = d.image_points[1] - d.image_points[0];
        let v2 = d.image_points[9] - d.image_points[0];
        assert!(v1.x * v2.y - v1.y * v2.x > 0.0, "{n}: mirrored ordering");
        all.push(
            d.image_points
                .iter()
                .map(|p| [p.x, p.y])
                .collect::<Vec<_>>(),
        );
    }
    let golden = format!("{DIR}/corners.golden.json");
    if std::env::var("REGENERATE").is_ok() {
        std::fs::write(&golden, serde_json::to_string_pretty(&all).unwrap()).unwrap();
    }
    let want: Vec<Vec<[f64; 2]>> =
        serde_json::from_str(&std::fs::read_to_string(&golden).unwrap()).unwrap();
    assert_eq!(want.len(), all.len());
    for (k, (w, g)) in want.iter().zip(&all).enumerate() {
        for (a, b) in w.iter().zip(g) {
            assert!(
                (a[0] - b[0]).abs() < 0.02 && (a[1] - b[1]).abs() < 0.02,
                "{}: {a:?} vs {b:?}",
                NAMES[k]
            );
        }
    }
}

/// Re-detection is repeatable: with Gaussian noise of σ = 2 grey levels added, and from
/// starting points moved by up to 1 px, the corners stay within 0.05 px RMS.
#[test]
fn repeatable_under_redetection() {
    let opts = ChessboardOptions::default();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let noise = Normal::new(0.0, 2.0).unwrap();
    let mut worst_noise = 0.0f64;
    let mut worst_start = 0.0f64;
    for n in ["left01", "left02", "left07", "left13"] {
        let img = image(n);
        let d0 = detect_chessboard(&img, &board(), &opts).unwrap();
        let mut noisy = img.clone();
        for p in noisy.pixels_mut() {
            p[0] = (p[0] as f64 + noise.sample(&mut rng))
                .round()
                .clamp(0.0, 255.0) as u8;
        }
        let d1 = detect_chessboard(&noisy, &board(), &opts).unwrap();
        worst_noise = worst_noise.max(rms(&d0.image_points, &d1.image_points));
        let f = gray_to_f32_image(&img);
        let mut scratch = Vec::new();
        let moved: Vec<Point2<f64>> = d0
            .image_points
            .iter()
            .map(|p| {
                let s = Point2::new(
                    p.x + rand::Rng::random_range(&mut rng, -1.0..1.0),
                    p.y + rand::Rng::random_range(&mut rng, -1.0..1.0),
                );
                let so = SubPixOptions {
                    epsilon: 0.001,
                    ..SubPixOptions::default()
                };
                refine_corner(&f, s, &so, &mut scratch)
            })
            .collect();
        worst_start = worst_start.max(rms(&d0.image_points, &moved));
    }
    eprintln!(
        "re-detection RMS: noise σ=2 → {worst_noise:.4} px, moved start → {worst_start:.4} px"
    );
    assert!(worst_noise < 0.05, "{worst_noise}");
    assert!(worst_start < 0.05, "{worst_start}");
}

fn expect_not_found(
    r: Result<cps_vision::target::TargetDetection, VisionError>,
    what: &str,
) -> String {
    match r {
        Err(VisionError::TargetNotFound { reason, .. }) => {
            eprintln!("{what}: {reason}");
            reason
        }
        other => panic!("{what}: expected TargetNotFound, got {other:?}"),
    }
}

#[test]
fn no_target_is_an_error_with_a_reason() {
    let opts = ChessboardOptions::default();
    let blank = GrayImage::from_pixel(640, 480, Luma([128]));
    expect_not_found(detect_chessboard(&blank, &board(), &opts), "blank");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let noise = GrayImage::from_fn(640, 480, |_, _| Luma([rand::Rng::random::<u8>(&mut rng)]));
    expect_not_found(detect_chessboard(&noise, &board(), &opts), "noise");
}

#[test]
fn partly_visible_target_is_an_error() {
    let img = image("left01");
    // Blank out the right part of the board (corner columns beyond x = 400).
    let mut cut = img.clone();
    for (x, _, p) in cut.enumerate_pixels_mut() {
        if x > 400 {
            p[0] = 200;
        }
    }
    let r = expect_not_found(
        detect_chessboard(&cut, &board(), &ChessboardOptions::default()),
        "partial",
    );
    assert!(r.contains("partial"), "{r}");
}

#[test]
fn wrong_grid_size_is_an_error() {
    let img = image("left01");
    for (c, r) in [(8, 6), (10, 6), (9, 7)] {
        let t = ChessboardTarget::new(c, r, 1.0).unwrap();
        let reason = expect_not_found(
            detect_chessboard(&img, &t, &ChessboardOptions::default()),
            "wrong size",
        );
        assert!(reason.contains("9x6"), "{reason}");
    }
}

#[test]
fn tiny_images_and_non_images_are_typed_errors() {
    let opts = ChessboardOptions::default();
    for (w, h) in [(0, 0), (1, 1), (5, 400)] {
        let img = GrayImage::new(w, h);
        assert!(matches!(
            detect_chessboard(&img, &board(), &opts),
            Err(VisionError::TargetImageTooSmall { .. })
        ));
    }
    let path = std::env::temp_dir().join(format!(
        "cps-target-not-an-image-{}.png",
        std::process::id()
    ));
    std::fs::write(&path, b"this is not a PNG file").unwrap();
    let e = load_gray(&path).unwrap_err();
    std::fs::remove_file(&path).ok();
    assert!(matches!(e, VisionError::ImageRead { .. }), "{e:?}");
    let e = load_gray(format!("{DIR}/missing.jpg")).unwrap_err();
    assert!(matches!(e, VisionError::ImageRead { .. }), "{e:?}");
    assert!(matches!(
        ChessboardTarget::new(2, 6, 1.0),
        Err(VisionError::InvalidTarget { .. })
    ));
    assert!(matches!(
        ChessboardTarget::new(9, 6, f64::NAN),
        Err(VisionError::InvalidTarget { .. })
    ));
}

fn calibrate_13(adaptive_window: bool) -> cps_vision::target::ImageCalibration {
    use cps_vision::camera::SensorConstants;
    use cps_vision::target::{CalibrationTarget, ImageCalibrationOptions, calibrate};
    let images: Vec<GrayImage> = NAMES.iter().map(|n| image(n)).collect();
    let target = CalibrationTarget::Chessboard(ChessboardTarget::new(9, 6, 25.0).unwrap());
    // Pixel size 6 µm (unknown for this camera; it only scales f in mm).
    let sensor = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
    let mut opts = ImageCalibrationOptions::default();
    opts.chessboard.adaptive_window = adaptive_window;
    let cal = calibrate(&images, &target, &sensor, &opts).unwrap();
    let c = &cal.calibration.cameras[0];
    let u = cal.calibration.uncertainty.as_ref().unwrap();
    eprintln!(
        "adaptive window {adaptive_window}: RMS {:.4} px; f = {:.4} mm = {:.2} px (σ {:.2} px); kappa1 = {:.4e}; \
         centre ({:.2}, {:.2}) (σ {:.2}, {:.2}); outlier images {:?}",
        cal.calibration.rms_px,
        c.f,
        c.f / 0.006,
        u.std_of("f").unwrap() / 0.006,
        c.kappa1,
        c.sensor.cx,
        c.sensor.cy,
        u.std_of("Cx").unwrap(),
        u.std_of("Cy").unwrap(),
        cal.outlier_images
    );
    let per: Vec<String> = cal
        .view_rms_px
        .iter()
        .enumerate()
        .map(|(k, r)| format!("{} {:.2}", NAMES[cal.used[k]], r))
        .collect();
    eprintln!("  per view: {}", per.join(", "));
    assert_eq!(cal.used.len(), 13);
    // OpenCV: f = 536.07 px (σ 0.93), centre (342.37, 235.53) (σ 0.97, 1.07).
    assert!((c.f / 0.006 - 536.07).abs() < 0.01 * 536.07);
    assert!((c.sensor.cx - 342.37).abs() < 5.0 && (c.sensor.cy - 235.53).abs() < 5.0);
    cal
}

/// Calibrating from the 13 views with Tsai's model (single κ1): the RMS is not worse than
/// OpenCV's 0.408 px (5 distortion terms) by more than 10 %, f within 1 % of OpenCV's and
/// the centre within 5 px. (Measured: 0.217 px; left02 fits at 0.19 px here, where
/// OpenCV's corners give 1.22 px; see docs/targets.md.)
#[test]
fn calibration_13_views() {
    let cal = calibrate_13(true);
    let rms = cal.calibration.rms_px;
    assert!(rms < 0.408 * 1.1, "RMS {rms}");
    assert!(cal.view_rms_px.iter().all(|&r| r < 0.4));
    // OpenCV's fixed window gives the same corners on these images (squares > 20 px).
    let fixed = calibrate_13(false);
    assert!((fixed.calibration.rms_px - rms).abs() < 0.01);
}

/// The outlier-view flag: left02's corners degraded by 1 px noise make it the flagged view.
#[test]
fn degraded_view_is_flagged() {
    use cps_vision::calib::{CalibrationPoints, MultiViewOptions, calibrate_planar_views};
    use cps_vision::camera::SensorConstants;
    let target = ChessboardTarget::new(9, 6, 25.0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let views: Vec<CalibrationPoints> = NAMES
        .iter()
        .map(|n| {
            let d = detect_chessboard(&image(n), &target, &ChessboardOptions::default()).unwrap();
            let img = if *n == "left02" {
                d.image_points
                    .iter()
                    .map(|p| {
                        Point2::new(p.x + noise.sample(&mut rng), p.y + noise.sample(&mut rng))
                    })
                    .collect()
            } else {
                d.image_points
            };
            CalibrationPoints::new(d.world_points, img).unwrap()
        })
        .collect();
    let sensor = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
    let cal = calibrate_planar_views(&sensor, &views, &MultiViewOptions::default()).unwrap();
    eprintln!(
        "degraded left02: RMS {:.3}, outliers {:?}",
        cal.rms_px, cal.outlier_views
    );
    assert_eq!(cal.outlier_views, vec![1]);
}
