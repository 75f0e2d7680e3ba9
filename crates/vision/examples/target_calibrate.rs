//! From image files to a calibrated camera: detect a chessboard in every image, calibrate
//! with the multi-view Tsai method, print the camera, the per-view errors and the outlier
//! views.
//!
//! ```text
//! cargo run -p cps-vision --example target_calibrate -- [COLS ROWS SQUARE_MM PIXEL_MM IMAGE...]
//! ```
//!
//! Without arguments it calibrates from OpenCV's 13 sample images in
//! `data/calibration/opencv-chessboard` (9 × 6 inner corners).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_vision::camera::SensorConstants;
use cps_vision::target::{
    CalibrationTarget, ChessboardTarget, ImageCalibrationOptions, calibrate, load_gray,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (cols, rows, square, pixel, files) = if args.len() >= 5 {
        (
            args[0].parse()?,
            args[1].parse()?,
            args[2].parse()?,
            args[3].parse()?,
            args[4..].to_vec(),
        )
    } else {
        let dir = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/calibration/opencv-chessboard"
        );
        let mut files: Vec<String> = std::fs::read_dir(dir)?
            .filter_map(|e| e.ok())
            .map(|e| e.path().display().to_string())
            .filter(|p| p.ends_with(".jpg"))
            .collect();
        files.sort();
        (9, 6, 25.0, 0.006, files)
    };
    let images = files.iter().map(load_gray).collect::<Result<Vec<_>, _>>()?;
    let (w, h) = images[0].dimensions();
    let sensor = SensorConstants::new(
        w as f64,
        w as f64,
        pixel,
        pixel,
        w as f64 / 2.0,
        h as f64 / 2.0,
        1.0,
    )?;
    let target = CalibrationTarget::Chessboard(ChessboardTarget::new(cols, rows, square)?);
    let opts = ImageCalibrationOptions {
        skip_failed: true,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let cal = calibrate(&images, &target, &sensor, &opts)?;
    let c = &cal.calibration.cameras[0];
    println!(
        "{} images, {} used, in {:?}",
        images.len(),
        cal.used.len(),
        t.elapsed()
    );
    for (k, reason) in &cal.rejected {
        println!("  rejected {}: {reason}", files[*k]);
    }
    println!(
        "f = {:.4} mm ({:.2} px), kappa1 = {:.4e} 1/mm², centre = ({:.2}, {:.2}) px",
        c.f,
        c.f / pixel,
        c.kappa1,
        c.sensor.cx,
        c.sensor.cy
    );
    if let Some(u) = &cal.calibration.uncertainty {
        for n in ["f", "kappa1", "Cx", "Cy"] {
            if let Some(s) = u.std_of(n) {
                println!("  σ {n} = {s:.3e}");
            }
        }
    }
    println!("RMS reprojection error {:.4} px", cal.calibration.rms_px);
    for (k, rms) in cal.view_rms_px.iter().enumerate() {
        let i = cal.used[k];
        let flag = if cal.outlier_images.contains(&i) {
            "  <- outlier view"
        } else {
            ""
        };
        println!("  {}: {rms:.3} px{flag}", files[i]);
    }
    Ok(())
}
