//! The file-facing subcommands on good input (the binary, small data of `data/`): outputs
//! exist, parse, and hold sane values.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_cps");

fn data(rel: &str) -> String {
    format!("{}/data/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn run_ok(args: &[&str], out: &Path) -> String {
    let o = Command::new(BIN)
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "cps {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!stdout.trim().is_empty(), "no summary table");
    stdout
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

#[test]
fn segment_carmen_log() {
    let t = tempfile::tempdir().unwrap();
    let log = data("carmen/mit-csail-first200.clf.gz");
    run_ok(
        &["segment", "--carmen", &log, "--max-scans", "10"],
        t.path(),
    );
    let j = json(&t.path().join("segments.json"));
    assert_eq!(j["format"], "cps-segments/2");
    let scans = j["scans"].as_array().unwrap();
    assert_eq!(scans.len(), 10);
    let total: usize = scans
        .iter()
        .map(|s| s["segments"].as_array().unwrap().len())
        .sum();
    assert!(total >= 20, "{total} segments in 10 scans");
    for s in scans {
        assert_eq!(s["beams"], 361);
        for seg in s["segments"].as_array().unwrap() {
            let len = f(&seg["length"]);
            assert!(len > 0.0 && len < 60.0, "length {len}");
            assert!(f(&seg["rho"]) >= 0.0);
            let c = seg["cov_rho_alpha"].as_array().unwrap();
            assert!(f(&c[0]) > 0.0 && f(&c[3]) > 0.0);
            // endpoints at the length apart
            let (a, b) = (&seg["start"], &seg["end"]);
            let d = (f(&a[0]) - f(&b[0])).hypot(f(&a[1]) - f(&b[1]));
            assert!((d - len).abs() < 1e-6);
        }
    }
}

#[test]
fn segment_simulated_dataset_finds_walls_and_corners() {
    let t = tempfile::tempdir().unwrap();
    let ds = t.path().join("ds");
    run_ok(&["simulate", "--laser-only"], &ds);
    let out = t.path().join("seg");
    run_ok(&["segment", "--dataset", ds.to_str().unwrap()], &out);
    let j = json(&out.join("segments.json"));
    let scans = j["scans"].as_array().unwrap();
    assert_eq!(scans.len(), 82);
    let corners: usize = scans
        .iter()
        .map(|s| s["corners"].as_array().unwrap().len())
        .sum();
    let segs: usize = scans
        .iter()
        .map(|s| s["segments"].as_array().unwrap().len())
        .sum();
    assert!(segs >= 2 * scans.len(), "{segs} segments");
    assert!(corners >= scans.len() / 2, "{corners} corners");
}

#[test]
fn calibrate_willson_noise_free_points() {
    let t = tempfile::tempdir().unwrap();
    let pts = data("calibration/tsai/willson-generated/cc_noisefree/cc_noisefree_cd.dat");
    run_ok(&["calibrate", "--points", &pts], t.path());
    let j = json(&t.path().join("calibration.json"));
    let c = &j["cameras"][0];
    assert_eq!(c["method"], "CoplanarFull");
    // the generator's true model: f = 270 mm, κ1 = −6e−4, Tz = 6600 mm
    assert!(
        (f(&c["camera"]["f"]) - 270.0).abs() < 0.01,
        "f {}",
        c["camera"]["f"]
    );
    assert!((f(&c["camera"]["kappa1"]) + 6e-4).abs() < 1e-6);
    assert!((f(&c["camera"]["t"][2]) - 6600.0).abs() < 0.5);
    assert!(f(&c["report"]["distorted"]["rms"]) < 1e-3);
    // the camera file and Willson's dump are there
    let cam = json(&t.path().join("camera.json"));
    assert!((f(&cam["f"]) - 270.0).abs() < 0.01);
    assert!(t.path().join("camera.cpcc.dat").is_file());
}

#[test]
fn calibrate_chessboard_images_then_edges_with_that_camera() {
    let t = tempfile::tempdir().unwrap();
    let imgs: Vec<String> = ["left01", "left02", "left03", "left04", "left05", "left06"]
        .iter()
        .map(|n| data(&format!("calibration/opencv-chessboard/{n}.jpg")))
        .collect();
    let mut args: Vec<&str> = vec!["calibrate"];
    args.extend(imgs.iter().map(String::as_str));
    args.extend(["--chessboard", "9x6", "--square", "25"]);
    let cal = t.path().join("cal");
    run_ok(&args, &cal);
    let j = json(&cal.join("calibration.json"));
    let c = &j["cameras"][0];
    let fx = f(&c["focal_px"][0]);
    // OpenCV's own calibration of these images: fx ≈ 536 px
    assert!((fx - 536.0).abs() < 15.0, "fx {fx}");
    assert!(f(&c["report"]["distorted"]["rms"]) < 0.5);
    assert_eq!(c["images"].as_array().unwrap().len(), 6);

    // edges of a 640 × 480 image with the calibrated camera
    let out = t.path().join("edges");
    let cam = cal.join("camera.json");
    let york = data("images/york_P1020829_indoor.jpg");
    run_ok(&["edges", &york, "--camera", cam.to_str().unwrap()], &out);
    let e = json(&out.join("edges.json"));
    assert_eq!(e["undistorted"], true);
    let edges = e["images"][0]["edges"].as_array().unwrap();
    assert!(edges.len() > 20, "{} edges", edges.len());
    for edge in edges {
        let th = f(&edge["ray"]["theta"]);
        let s = f(&edge["ray"]["sigma_theta"]);
        assert!(th.abs() < 1.0 && s > 0.0 && s < 0.01, "θ {th} σ {s}");
        let col = f(&edge["column"]);
        assert!((-50.0..690.0).contains(&col));
    }
}

#[test]
fn edges_without_camera_have_no_rays() {
    let t = tempfile::tempdir().unwrap();
    let imgs = [
        data("images/york_P1020829_indoor.jpg"),
        data("images/deeplsd_example_facades.jpg"),
    ];
    let stdout = run_ok(&["edges", &imgs[0], &imgs[1]], t.path());
    assert!(stdout.contains("york_P1020829_indoor.jpg"));
    let e = json(&t.path().join("edges.json"));
    let images = e["images"].as_array().unwrap();
    assert_eq!(images.len(), 2);
    assert_eq!(images[0]["width"], 640);
    let edges = images[0]["edges"].as_array().unwrap();
    assert!(edges.len() > 20);
    assert!(edges.iter().all(|x| x.get("ray").is_none()));
    assert!(
        edges
            .iter()
            .all(|x| f(&x["sigma_column"]) > 0.0 && f(&x["length"]) >= 30.0)
    );
}

#[test]
fn import_carmen_with_join_table_and_mrclam_window() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("carmen");
    run_ok(
        &[
            "import",
            "carmen",
            "--log",
            &data("carmen/mit-csail-first200.clf.gz"),
            "--reference",
            &data("carmen/csail-reference-poses-first200.txt"),
        ],
        &out,
    );
    let j = json(&out.join("import.json"));
    assert_eq!(j["steps"], 200);
    assert_eq!(j["steps_with_truth"], 30);
    assert!(out.join("manifest.json").is_file() && out.join("laser.jsonl").is_file());
    // the imported dataset is segmentable
    let seg = t.path().join("seg");
    run_ok(
        &[
            "segment",
            "--dataset",
            out.to_str().unwrap(),
            "--max-scans",
            "5",
        ],
        &seg,
    );
    assert_eq!(
        json(&seg.join("segments.json"))["scans"]
            .as_array()
            .unwrap()
            .len(),
        5
    );

    let mr = t.path().join("mrclam");
    run_ok(
        &[
            "import",
            "mrclam",
            "--dir",
            &data("mrclam"),
            "--robot",
            "3",
            "--duration",
            "30",
        ],
        &mr,
    );
    let j = json(&mr.join("import.json"));
    assert!(j["steps"].as_u64().unwrap() > 50);
    assert!(j["stats"]["landmark_measurements"].as_u64().unwrap() > 20);
}

#[test]
fn calibrate_simulated_dataset_recovers_the_true_cameras() {
    let t = tempfile::tempdir().unwrap();
    let ds = t.path().join("ds");
    // calibration images only (no per-step images: the expensive part)
    let scenario = cps::sim::Scenario::cps_lab().unwrap();
    let opts = cps::sim::SimOptions {
        laser: false,
        images: false,
        calibration: true,
    };
    let exp = cps::sim::simulate_with(&scenario, 1, &opts).unwrap();
    cps::sim::write_dataset(&exp, &ds).unwrap();
    let out = t.path().join("cal");
    run_ok(&["calibrate", "--dataset", ds.to_str().unwrap()], &out);
    let j = json(&out.join("calibration.json"));
    assert_eq!(j["mode"], "dataset");
    let cams = j["cameras"].as_array().unwrap();
    assert_eq!(cams.len(), 3);
    for c in cams {
        let v = &c["versus_manifest"];
        let name = c["name"].as_str().unwrap();
        assert!(f(&v["f"]).abs() < 0.02, "{name}: Δf {}", v["f"]);
        assert!(f(&v["center"][0]).abs() < 1.0 && f(&v["center"][1]).abs() < 1.0);
        for k in 0..3 {
            assert!(
                f(&v["translation"][k]).abs() < 2.0,
                "{name}: ΔT {}",
                v["translation"]
            );
        }
        assert!(f(&v["rotation"]).abs() < 1e-3);
        assert!(f(&c["report"]["distorted"]["rms"]) < 0.5);
        assert!(out.join(format!("camera-{name}.json")).is_file());
    }
}

#[test]
fn segment_max_range_override_and_pretty_output() {
    let t = tempfile::tempdir().unwrap();
    let log = data("laser/mit-csail-first300.clf.gz");
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    run_ok(&["segment", "--carmen", &log, "--max-scans", "5"], &a);
    run_ok(
        &[
            "segment",
            "--carmen",
            &log,
            "--max-scans",
            "5",
            "--max-range",
            "3",
            "--pretty",
        ],
        &b,
    );
    let (ta, tb) = (
        std::fs::read_to_string(a.join("segments.json")).unwrap(),
        std::fs::read_to_string(b.join("segments.json")).unwrap(),
    );
    // Compact by default, indented with --pretty.
    assert_eq!(ta.trim_end().lines().count(), 1);
    assert!(tb.lines().count() > 100);
    let (ja, jb): (Value, Value) = (
        serde_json::from_str(&ta).unwrap(),
        serde_json::from_str(&tb).unwrap(),
    );
    for (sa, sb) in ja["scans"]
        .as_array()
        .unwrap()
        .iter()
        .zip(jb["scans"].as_array().unwrap())
    {
        // Readings of 3 m or more are no returns with --max-range 3.
        assert!(sb["no_return"].as_u64().unwrap() > sa["no_return"].as_u64().unwrap());
        for seg in sb["segments"].as_array().unwrap() {
            let s = seg["support"].as_array().unwrap();
            assert!(
                s[0].as_u64().unwrap() <= s[1].as_u64().unwrap() && s[1].as_u64().unwrap() < 361
            );
        }
    }
}
