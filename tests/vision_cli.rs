//! `cps calibrate` and `cps edges` (issue 23): the calibration report covers every view
//! (the overall RMS against an independent recomputation), a bad start is not silent,
//! negative values after their flag, error wording, and `--vertical` for tilted cameras.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::{Command, Output};

use cps::vision::camera::Camera;
use nalgebra::{Matrix3, Point2, Point3, Vector3};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_cps");

fn data(rel: &str) -> String {
    format!("{}/data/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn run(args: &[&str], out: &Path) -> Output {
    Command::new(BIN)
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn run_ok(args: &[&str], out: &Path) -> (String, String) {
    let o = run(args, out);
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(o.status.success(), "cps {args:?} failed: {stderr}");
    (stdout, stderr)
}

/// Runs a command that must fail with exit 2 and one stderr line; returns that line.
fn run_bad(args: &[&str], out: &Path) -> String {
    let o = run(args, out);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "cps {args:?}: {stderr}");
    let lines: Vec<&str> = stderr.trim_end().lines().collect();
    assert_eq!(lines.len(), 1, "cps {args:?}: {stderr}");
    lines[0].to_owned()
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

const CHESSBOARD: [&str; 13] = [
    "left01", "left02", "left03", "left04", "left05", "left06", "left07", "left08", "left09",
    "left11", "left12", "left13", "left14",
];

fn chessboard_images() -> Vec<String> {
    CHESSBOARD
        .iter()
        .map(|n| data(&format!("calibration/opencv-chessboard/{n}.jpg")))
        .collect()
}

#[test]
fn image_calibration_report_covers_every_view() {
    let t = tempfile::tempdir().unwrap();
    let imgs = chessboard_images();
    let mut args: Vec<&str> = vec!["calibrate"];
    args.extend(imgs.iter().map(String::as_str));
    args.extend(["--chessboard", "9x6", "--square", "25"]);
    let (stdout, _) = run_ok(&args, t.path());
    let j = json(&t.path().join("calibration.json"));
    let c = &j["cameras"][0];
    assert_eq!(c["points"], 13 * 54);
    let views = c["views"].as_array().unwrap();
    assert_eq!(views.len(), 13);
    let reported = f(&c["report"]["distorted"]["rms"]);
    // Independent recomputation: the detector's corners (golden file of the same images)
    // projected with the written intrinsics and each view's pose.
    let golden: Vec<Vec<[f64; 2]>> = serde_json::from_str(
        &std::fs::read_to_string(data("calibration/opencv-chessboard/corners.golden.json"))
            .unwrap(),
    )
    .unwrap();
    let mut cam: Camera = serde_json::from_value(c["camera"].clone()).unwrap();
    let (mut sse, mut n, mut max_view_rms) = (0.0, 0usize, 0.0f64);
    for (v, corners) in views.iter().zip(&golden) {
        let r: Vec<Vec<f64>> = serde_json::from_value(v["r"].clone()).unwrap();
        let tv: Vec<f64> = serde_json::from_value(v["t"].clone()).unwrap();
        cam.r = Matrix3::from_fn(|i, k| r[i][k]);
        cam.t = Vector3::new(tv[0], tv[1], tv[2]);
        let mut view_sse = 0.0;
        for (k, q) in corners.iter().enumerate() {
            let p = Point3::new(25.0 * (k % 9) as f64, 25.0 * (k / 9) as f64, 0.0);
            let e = (cam.project(&p).unwrap() - Point2::new(q[0], q[1])).norm_squared();
            view_sse += e;
        }
        let view_rms = (view_sse / corners.len() as f64).sqrt();
        assert!(
            (view_rms - f(&v["rms_px"])).abs() <= 0.01 * view_rms,
            "view {}: {view_rms} vs {}",
            v["image"],
            v["rms_px"]
        );
        assert!(f(&v["max_px"]) >= f(&v["rms_px"]));
        max_view_rms = max_view_rms.max(view_rms);
        sse += view_sse;
        n += corners.len();
    }
    let overall = (sse / n as f64).sqrt();
    assert!(
        (overall - reported).abs() <= 0.01 * overall,
        "overall RMS {reported} reported, {overall} recomputed"
    );
    // OpenCV's calibrateCamera on its own corners: 0.408 px; goal: within 10 % or lower
    assert!(reported < 1.1 * 0.408, "RMS {reported}");
    assert!(f(&c["report"]["distorted"]["max"]) >= max_view_rms);
    // the rule and its figures, σ of the intrinsics, strongly correlated pairs
    let rule = &c["outlier_rule"];
    assert!(f(&rule["threshold_px"]) > f(&rule["median_px"]));
    assert!(c["uncertainty"]["std"].as_array().unwrap().len() == 4 + 6 * 13);
    assert!(c["correlated"].is_array());
    assert_eq!(c["start_check"]["starts"].as_array().unwrap().len(), 2);
    // stdout: the overall figure and one row per view
    assert!(stdout.contains("overall RMS"), "{stdout}");
    assert!(stdout.contains("left14.jpg"), "{stdout}");
    assert!(stdout.contains("σ: f "), "{stdout}");
}

#[test]
fn a_bad_start_is_reported_and_negative_values_follow_their_flag() {
    let t = tempfile::tempdir().unwrap();
    let pts = data("calibration/tsai/willson-generated/cc_default/cc_default_cd.dat");
    // the reference fit
    run_ok(&["calibrate", "--points", &pts], &t.path().join("good"));
    let good = json(&t.path().join("good/calibration.json"));
    let good_rms = f(&good["cameras"][0]["report"]["distorted"]["rms"]);
    // `--cx -5` (space-separated negative value) is accepted and ends at the same fit
    run_ok(
        &["calibrate", "--points", &pts, "--cx", "-5"],
        &t.path().join("m5"),
    );
    let m5 = json(&t.path().join("m5/calibration.json"));
    let rms5 = f(&m5["cameras"][0]["report"]["distorted"]["rms"]);
    assert!(
        (rms5 - good_rms).abs() < 1e-3 * good_rms,
        "{rms5} vs {good_rms}"
    );
    // from Cx = −1000 Tsai's start runs off (f ≈ 1e15 mm, RMS 0.18 px): the start from the
    // image points' centre is kept, and the dependence is reported
    let (_, stderr) = run_ok(
        &["calibrate", "--points", &pts, "--cx", "-1000"],
        &t.path().join("bad"),
    );
    let bad = json(&t.path().join("bad/calibration.json"));
    let c = &bad["cameras"][0];
    let rms = f(&c["report"]["distorted"]["rms"]);
    assert!(
        (rms - good_rms).abs() < 1e-3 * good_rms,
        "RMS {rms} vs {good_rms}"
    );
    assert!(
        (f(&c["camera"]["sensor"]["cy"]) - f(&good["cameras"][0]["camera"]["sensor"]["cy"])).abs()
            < 0.1
    );
    assert_eq!(c["start_check"]["depends_on_start"], true);
    assert!(
        stderr.contains("warning: the calibration depends on its start"),
        "{stderr}"
    );
    assert!(c["warnings"].as_array().unwrap().len() == 1);
    // a negative scale factor is bad input, named as such
    let line = run_bad(
        &["calibrate", "--points", &pts, "--sx", "-1"],
        &t.path().join("sx"),
    );
    assert!(line.contains("sx"), "{line}");
    assert!(!line.contains("unexpected argument"), "{line}");
}

#[test]
fn wording_of_point_file_and_skip_failed_errors() {
    let t = tempfile::tempdir().unwrap();
    // non-coplanar points given to the coplanar method: no "view" in point-file mode
    let pts = data("calibration/tsai/willson-generated/ncc_default/ncc_default_cd.dat");
    let line = run_bad(
        &["calibrate", "--points", &pts, "--method", "coplanar"],
        &t.path().join("a"),
    );
    assert!(line.contains("ncc_default_cd.dat"), "{line}");
    assert!(line.contains("z_w"), "{line}");
    assert!(!line.contains("view"), "{line}");
    // --skip-failed, no image shows the target: no single file is blamed
    let imgs = chessboard_images();
    let line = run_bad(
        &[
            "calibrate",
            &imgs[0],
            &imgs[1],
            "--chessboard",
            "7x4",
            "--square",
            "25",
            "--skip-failed",
        ],
        &t.path().join("b"),
    );
    assert!(line.contains("none of the 2 images"), "{line}");
    assert!(!line.contains("0 given"), "{line}");
}

#[test]
fn edges_vertical_modes() {
    let t = tempfile::tempdir().unwrap();
    let rolled = data("images/hypersim_ai_001_001_indoor.jpg");
    // level (default) on a rolled camera: few edges and a warning
    let (_, stderr) = run_ok(&["edges", &rolled], &t.path().join("level"));
    let level = json(&t.path().join("level/edges.json"));
    let n_level = level["images"][0]["edges"].as_array().unwrap().len();
    assert!(stderr.contains("tilted or rolled"), "{stderr}");
    assert_eq!(level["vertical"], "level");
    // auto: the vanishing point estimated, many converging edges
    run_ok(
        &["edges", &rolled, "--vertical", "auto"],
        &t.path().join("auto"),
    );
    let auto = json(&t.path().join("auto/edges.json"));
    let img = &auto["images"][0];
    let n_auto = img["edges"].as_array().unwrap().len();
    assert!(
        n_auto > 50 && n_auto > 10 * n_level.max(1),
        "{n_auto} vs {n_level}"
    );
    let vp: Vec<f64> = serde_json::from_value(img["vanishing_point"].clone()).unwrap();
    assert_eq!(vp.len(), 3);
    // a given vanishing point (negative components after the flag)
    let s = format!("{},{},{}", vp[0], vp[1], vp[2]);
    run_ok(
        &["edges", &rolled, "--vertical", &s],
        &t.path().join("given"),
    );
    let given = json(&t.path().join("given/edges.json"));
    let n_given = given["images"][0]["edges"].as_array().unwrap().len();
    assert!(
        n_given.abs_diff(n_auto) <= n_auto / 10,
        "{n_given} vs {n_auto}"
    );
    // bad values
    let line = run_bad(
        &["edges", &rolled, "--vertical", "sideways"],
        &t.path().join("bad"),
    );
    assert!(line.contains("--vertical"), "{line}");
    let line = run_bad(
        &["edges", &rolled, "--vertical", "camera"],
        &t.path().join("bad2"),
    );
    assert!(line.contains("--camera"), "{line}");
}

#[test]
fn edges_help_states_the_level_assumption() {
    let o = Command::new(BIN)
        .args(["edges", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(help.contains("ASSUMES A LEVEL CAMERA"), "{help}");
    assert!(help.contains("--vertical"), "{help}");
}
