//! Calibrates Willson's six reference sets (data/calibration/tsai/willson-generated) with
//! the basic and full-optimisation methods and prints our results next to Willson's dumps.
//!
//! `cargo run -p cps-vision --example calib_willson`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_vision::calib::{
    FullOptions, calibrate_coplanar, calibrate_coplanar_full, calibrate_noncoplanar,
    calibrate_noncoplanar_full, error_report, read_willson_camera, read_willson_points,
};
use cps_vision::camera::{Camera, SensorConstants};

const DIR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../data/calibration/tsai/willson-generated"
);

fn line(who: &str, cam: &Camera, sse: f64, mean: f64) {
    let rpy = cam.rpy();
    println!(
        "  {who:8} f {:11.6} k1 {:13.6e} T ({:10.4}, {:9.4}, {:10.4}) R ({:9.6}, {:8.6}, {:9.6}) deg sx {:.6} C ({:.3}, {:.3})  dist. err mean {:.6} sse {:.6}",
        cam.f,
        cam.kappa1,
        cam.t.x,
        cam.t.y,
        cam.t.z,
        rpy[0].to_degrees(),
        rpy[1].to_degrees(),
        rpy[2].to_degrees(),
        cam.sensor.sx,
        cam.sensor.cx,
        cam.sensor.cy,
        mean,
        sse
    );
}

fn main() {
    let sensor = SensorConstants::photometrics_star_i();
    for set in [
        "cc_default",
        "cc_noisefree",
        "cc_noisefree_centered",
        "ncc_default",
        "ncc_noisefree",
        "ncc_noisefree_centered",
    ] {
        let pts = read_willson_points(format!("{DIR}/{set}/{set}_cd.dat")).unwrap();
        let coplanar = set.starts_with("cc");
        let (basic_prog, fo_prog) = if coplanar {
            ("ccal", "ccal_fo")
        } else {
            ("nccal", "nccal_fo")
        };
        let basic = if coplanar {
            calibrate_coplanar(&sensor, &pts)
        } else {
            calibrate_noncoplanar(&sensor, &pts)
        }
        .unwrap();
        let full = if coplanar {
            calibrate_coplanar_full(&sensor, &pts, &FullOptions::default())
        } else {
            calibrate_noncoplanar_full(&sensor, &pts, &FullOptions::default())
        }
        .unwrap();
        println!("{set} ({} points)", pts.len());
        for (prog, ours) in [(basic_prog, &basic), (fo_prog, &full)] {
            let w = read_willson_camera(format!("{DIR}/{set}/{set}_{prog}_cpcc.dat")).unwrap();
            let wr = error_report(&w, &pts).unwrap();
            line(prog, &w, wr.distorted.sse, wr.distorted.mean);
            line(
                "ours",
                &ours.camera,
                ours.report.distorted.sse,
                ours.report.distorted.mean,
            );
        }
    }
}
