//! Willson's reference sets (data/calibration/tsai/willson-generated): the basic methods
//! reproduce every number `ccal` / `nccal` print, to the last digit; the full optimisation is no worse than
//! `ccal_fo` / `nccal_fo` and reaches the true parameters on noise-free data.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_vision::calib::{
    Calibration, ErrorReport, FullOptions, calibrate_coplanar, calibrate_coplanar_full,
    calibrate_noncoplanar, calibrate_noncoplanar_full, read_willson_camera, read_willson_points,
};
use cps_vision::camera::{Camera, SensorConstants};

const DIR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../data/calibration/tsai/willson-generated"
);

/// A number as printed, with the size of its last printed digit.
#[derive(Debug, Clone, Copy)]
struct Printed {
    value: f64,
    ulp: f64,
}

fn printed(tok: &str) -> Printed {
    let tok = tok.trim_end_matches(',');
    let value: f64 = tok.parse().unwrap();
    let (mantissa, exp) = match tok.find(['e', 'E']) {
        Some(i) => (&tok[..i], tok[i + 1..].parse::<i32>().unwrap()),
        None => (tok, 0),
    };
    let decimals = mantissa.find('.').map_or(0, |i| mantissa.len() - i - 1);
    Printed {
        value,
        ulp: 10f64.powi(exp - decimals as i32),
    }
}

/// Willson's printout of a calibration.
#[derive(Debug, Default)]
struct Printout {
    values: std::collections::BTreeMap<String, Printed>,
}

impl Printout {
    fn read(path: &str) -> Self {
        let text = std::fs::read_to_string(path).unwrap();
        let mut values = std::collections::BTreeMap::new();
        let mut section = String::new();
        for line in text.lines() {
            let t = line.trim();
            if t.ends_with("error:") {
                section = t.trim_end_matches(':').to_string();
                continue;
            }
            if let Some(rest) = t.strip_prefix("normalized calibration error:") {
                values.insert("nce".into(), printed(rest.trim()));
                continue;
            }
            if t.contains(" / ") {
                continue; // "Tz / f = ..."
            }
            // "name = value[,]  name = value ..." forms
            let toks: Vec<&str> = t.split_whitespace().collect();
            for i in 0..toks.len().saturating_sub(2) {
                if toks[i + 1] == "=" {
                    let key = if section.is_empty() {
                        toks[i].to_string()
                    } else {
                        format!("{section}.{}", toks[i])
                    };
                    values.entry(key).or_insert_with(|| printed(toks[i + 2]));
                }
            }
        }
        Self { values }
    }

    fn get(&self, k: &str) -> Printed {
        *self.values.get(k).unwrap_or_else(|| panic!("{k} missing"))
    }
}

/// The values Willson prints, computed from our result.
fn ours(cam: &Camera, rep: &ErrorReport) -> Vec<(&'static str, f64)> {
    let rpy = cam.rpy();
    let mut v = vec![
        ("f", cam.f),
        ("kappa1", cam.kappa1),
        ("Tx", cam.t.x),
        ("Ty", cam.t.y),
        ("Tz", cam.t.z),
        ("Rx", rpy[0].to_degrees()),
        ("Ry", rpy[1].to_degrees()),
        ("Rz", rpy[2].to_degrees()),
        ("sx", cam.sensor.sx),
        ("Cx", cam.sensor.cx),
        ("Cy", cam.sensor.cy),
        ("nce", rep.normalized_calibration_error),
    ];
    v.extend([
        ("distorted image plane error.mean", rep.distorted.mean),
        ("distorted image plane error.stddev", rep.distorted.stddev),
        ("distorted image plane error.max", rep.distorted.max),
        ("distorted image plane error.sse", rep.distorted.sse),
        ("undistorted image plane error.mean", rep.undistorted.mean),
        (
            "undistorted image plane error.stddev",
            rep.undistorted.stddev,
        ),
        ("undistorted image plane error.max", rep.undistorted.max),
        ("undistorted image plane error.sse", rep.undistorted.sse),
        ("object space error.mean", rep.object_space.mean),
        ("object space error.stddev", rep.object_space.stddev),
        ("object space error.max", rep.object_space.max),
        ("object space error.sse", rep.object_space.sse),
    ]);
    v
}

fn points(set: &str) -> cps_vision::calib::CalibrationPoints {
    read_willson_points(format!("{DIR}/{set}/{set}_cd.dat")).unwrap()
}

/// Every value Willson prints — parameters and error statistics — must round to the
/// printed digits: within half a unit of the last printed place (the largest difference
/// measured is 0.495 units, Tx of `ncc_default`).
fn check_basic(set: &str, prog: &str, cal: &Calibration) {
    let p = Printout::read(&format!("{DIR}/{set}/{set}_{prog}.txt"));
    for (k, v) in ours(&cal.camera, &cal.report) {
        let w = p.get(k);
        let units = (v - w.value).abs() / w.ulp;
        println!(
            "{set} {prog} {k:40} ours {v:.10e} Willson {:.9e}  diff {units:.3} printed units",
            w.value
        );
        assert!(
            units < 0.5,
            "{set} {prog} {k}: ours {v} vs {} ({units} units)",
            w.value
        );
    }
}

#[test]
fn basic_methods_reproduce_willson_printouts() {
    let sensor = SensorConstants::photometrics_star_i();
    for set in ["cc_default", "cc_noisefree", "cc_noisefree_centered"] {
        let cal = calibrate_coplanar(&sensor, &points(set)).unwrap();
        check_basic(set, "ccal", &cal);
    }
    for set in ["ncc_default", "ncc_noisefree", "ncc_noisefree_centered"] {
        let cal = calibrate_noncoplanar(&sensor, &points(set)).unwrap();
        check_basic(set, "nccal", &cal);
    }
}

#[test]
fn willson_camera_dumps_match_printouts() {
    for (set, prog) in [("cc_default", "ccal_fo"), ("ncc_default", "nccal_fo")] {
        let cam = read_willson_camera(format!("{DIR}/{set}/{set}_{prog}_cpcc.dat")).unwrap();
        let p = Printout::read(&format!("{DIR}/{set}/{set}_{prog}.txt"));
        assert!((cam.f - p.get("f").value).abs() <= p.get("f").ulp);
        assert!((cam.sensor.cx - p.get("Cx").value).abs() <= p.get("Cx").ulp);
        // the error report of Willson's own camera reproduces his printed statistics
        let rep = cps_vision::calib::error_report(&cam, &points(set)).unwrap();
        for (k, v) in ours(&cam, &rep) {
            let w = p.get(k);
            let units = (v - w.value).abs() / w.ulp;
            assert!(units <= 1.0, "{set} {prog} {k}: ours {v} vs {}", w.value);
        }
    }
}

/// True parameters (generator printouts).
fn truth(set: &str) -> (f64, f64, [f64; 3], [f64; 3], f64, f64) {
    let (cx, cy) = if set.ends_with("centered") {
        (258.0, 204.0)
    } else {
        (262.0, 212.0)
    };
    if set.starts_with("cc") {
        (
            270.0,
            -6e-4,
            [150.0, -75.0, 6600.0],
            [20.0, 5.0, 88.0],
            cx,
            cy,
        )
    } else {
        (
            70.0,
            -6e-4,
            [-100.0, -85.0, 2000.0],
            [30.0, 1.0, 2.0],
            cx,
            cy,
        )
    }
}

#[test]
fn full_optimisation_beats_willson_and_recovers_truth() {
    let sensor = SensorConstants::photometrics_star_i();
    let opts = FullOptions::default();
    for set in [
        "cc_default",
        "cc_noisefree",
        "cc_noisefree_centered",
        "ncc_default",
        "ncc_noisefree",
        "ncc_noisefree_centered",
    ] {
        let coplanar = set.starts_with("cc");
        let pts = points(set);
        let (cal, prog) = if coplanar {
            (
                calibrate_coplanar_full(&sensor, &pts, &opts).unwrap(),
                "ccal_fo",
            )
        } else {
            (
                calibrate_noncoplanar_full(&sensor, &pts, &opts).unwrap(),
                "nccal_fo",
            )
        };
        let p = Printout::read(&format!("{DIR}/{set}/{set}_{prog}.txt"));
        let w_sse = p.get("distorted image plane error.sse");
        let w_mean = p.get("distorted image plane error.mean");
        println!(
            "{set}: sse ours {:.6e} Willson {:.6e}; mean ours {:.6e} Willson {:.6e}; f {:.9} Cx {:.6} Cy {:.6} sx {:.8}",
            cal.report.distorted.sse,
            w_sse.value,
            cal.report.distorted.mean,
            w_mean.value,
            cal.camera.f,
            cal.camera.sensor.cx,
            cal.camera.sensor.cy,
            cal.camera.sensor.sx
        );
        assert!(
            cal.report.distorted.sse <= w_sse.value + w_sse.ulp,
            "{set}: sse"
        );
        if set.contains("noisefree") {
            let (f, k, t, r, cx, cy) = truth(set);
            let cam = &cal.camera;
            let rpy = cam.rpy();
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
            assert!(rel(cam.f, f) < 1e-6, "{set} f {}", cam.f);
            assert!(rel(cam.kappa1, k) < 1e-6, "{set} kappa1 {}", cam.kappa1);
            for i in 0..3 {
                assert!(rel(cam.t[i], t[i]) < 1e-6, "{set} T{i} {}", cam.t[i]);
                assert!(
                    rel(rpy[i].to_degrees(), r[i]) < 1e-6,
                    "{set} R{i} {}",
                    rpy[i]
                );
            }
            assert!(rel(cam.sensor.cx, cx) < 1e-6, "{set} Cx {}", cam.sensor.cx);
            assert!(rel(cam.sensor.cy, cy) < 1e-6, "{set} Cy {}", cam.sensor.cy);
            assert!(rel(cam.sensor.sx, 1.0) < 1e-6, "{set} sx {}", cam.sensor.sx);
        }
    }
}

/// Against the full-precision dumps (`*_cpcc.dat`, 11 significant digits).
#[test]
fn basic_methods_match_willson_dumps() {
    let sensor = SensorConstants::photometrics_star_i();
    let mut worst = [0.0f64; 4]; // f, Tz, kappa1, (R, Tx, Ty)
    for set in [
        "cc_default",
        "cc_noisefree",
        "cc_noisefree_centered",
        "ncc_default",
        "ncc_noisefree",
        "ncc_noisefree_centered",
    ] {
        let (cal, prog) = if set.starts_with("cc") {
            (calibrate_coplanar(&sensor, &points(set)).unwrap(), "ccal")
        } else {
            (
                calibrate_noncoplanar(&sensor, &points(set)).unwrap(),
                "nccal",
            )
        };
        let w = read_willson_camera(format!("{DIR}/{set}/{set}_{prog}_cpcc.dat")).unwrap();
        let c = &cal.camera;
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
        worst[0] = worst[0].max(rel(c.f, w.f));
        worst[1] = worst[1].max(rel(c.t.z, w.t.z));
        worst[2] = worst[2].max(rel(c.kappa1, w.kappa1));
        worst[3] = worst[3]
            .max((c.r - w.r).norm())
            .max(rel(c.t.x, w.t.x))
            .max(rel(c.t.y, w.t.y));
        assert!((c.sensor.sx - w.sensor.sx).abs() < 1e-9, "{set} sx");
    }
    println!(
        "largest relative differences: f {:.1e}, Tz {:.1e}, kappa1 {:.1e}, R/Tx/Ty {:.1e}",
        worst[0], worst[1], worst[2], worst[3]
    );
    // measured: f 1.7e-11, Tz 1.1e-11, kappa1 9.2e-12, R/Tx/Ty 7.1e-11
    assert!(worst.iter().all(|w| *w < 1e-9), "{worst:?}");
}
