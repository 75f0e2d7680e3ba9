//! Bad input for every `cps` subcommand (issue 10 item 8, issue 12 item 2), table-driven:
//! each case runs the built binary and must end with exit status 2, exactly one line on
//! stderr that names the offending file, and no file left in `--out`.
//!
//! Inputs are small and made in a temporary directory: a laser-only dataset from
//! `cps simulate --laser-only` (< 1 s), a hand-written CARMEN log, a Willson point file,
//! PNG images and a camera JSON, each then corrupted one way.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use cps::vision::camera::{Camera, SensorConstants};
use nalgebra::{Matrix3, Vector3};

const BIN: &str = env!("CARGO_BIN_EXE_cps");

/// One bad-input case.
struct Case {
    /// Subcommand and what is wrong.
    name: String,
    /// Arguments (without `--out`).
    args: Vec<String>,
    /// Text the one stderr line must contain (the offending file's name).
    mention: String,
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn write(p: &Path, bytes: impl AsRef<[u8]>) -> PathBuf {
    std::fs::write(p, bytes).unwrap();
    p.to_path_buf()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// Runs a case; `Err` describes how it failed.
fn check(case: &Case, out: &Path) -> Result<(), String> {
    let mut args = case.args.clone();
    args.push("--out".into());
    args.push(s(out));
    let o = Command::new(BIN)
        .args(&args)
        .env("CPS_CACHE", out.with_extension("cache"))
        .output()
        .map_err(|e| e.to_string())?;
    let stderr = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = stderr.trim_end().lines().collect();
    let mut problems = Vec::new();
    if o.status.code() != Some(2) {
        problems.push(format!("exit status {:?}", o.status.code()));
    }
    if lines.len() != 1 {
        problems.push(format!("{} stderr lines", lines.len()));
    }
    if !stderr.contains(&case.mention) {
        problems.push(format!("stderr does not name {:?}", case.mention));
    }
    if stderr.contains("panicked") || stderr.contains("RUST_BACKTRACE") {
        problems.push("panic".into());
    }
    if out.exists() {
        let n = walk(out);
        if n > 0 {
            problems.push(format!("{n} file(s) left in --out"));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{} [stderr: {}]",
            problems.join(", "),
            stderr.trim_end()
        ))
    }
}

fn walk(p: &Path) -> usize {
    std::fs::read_dir(p)
        .map(|rd| {
            rd.flatten()
                .map(|e| {
                    if e.path().is_dir() {
                        walk(&e.path())
                    } else {
                        1
                    }
                })
                .sum()
        })
        .unwrap_or(0)
}

/// A FLASER line with `n` beams of `range` (as text) and pose/time fields.
fn flaser(n: usize, range: &str, t: f64) -> String {
    let ranges = vec![range; n].join(" ");
    format!("FLASER {n} {ranges} 1.0 2.0 0.1 1.0 2.0 0.1 {t} host {t}\n")
}

fn carmen_log(bad: Option<&str>) -> String {
    let mut s = String::from("# a small CARMEN log\n");
    for k in 0..5 {
        let r = if k == 3 { bad.unwrap_or("2.5") } else { "2.5" };
        let mut line = flaser(181, "2.0", k as f64);
        if k == 3 {
            line = line.replacen(" 2.0 ", &format!(" {r} "), 1);
        }
        s.push_str(&line);
    }
    s
}

fn png(path: &Path, w: u32, h: u32) -> PathBuf {
    let img =
        image::GrayImage::from_fn(w, h, |x, _| image::Luma([if x < w / 2 { 40 } else { 200 }]));
    img.save(path).unwrap();
    path.to_path_buf()
}

fn camera_json() -> String {
    let sensor = SensorConstants::new(640.0, 640.0, 0.01, 0.01, 319.5, 239.5, 1.0).unwrap();
    let cam = Camera::new(sensor, 5.0, 0.0, Matrix3::identity(), Vector3::zeros()).unwrap();
    serde_json::to_string_pretty(&cam).unwrap()
}

fn willson_points() -> String {
    let mut s = String::new();
    for i in 0..12 {
        let (x, y) = (10.0 * (i % 4) as f64, 10.0 * (i / 4) as f64);
        s.push_str(&format!(
            "{x} {y} 0 {} {}\n",
            100.0 + 3.0 * x,
            100.0 + 3.0 * y
        ));
    }
    s
}

#[allow(clippy::too_many_lines)]
fn cases(tmp: &Path) -> Vec<Case> {
    let mut v = Vec::new();
    let mut add = |name: &str, args: &[&str], mention: &str| {
        v.push(Case {
            name: name.into(),
            args: args.iter().map(|a| (*a).to_owned()).collect(),
            mention: mention.into(),
        });
    };
    // ---------------------------------------------------------------- datasets
    let good = tmp.join("ds");
    let st = Command::new(BIN)
        .args(["simulate", "--laser-only", "--out", &s(&good)])
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let variant = |name: &str, file: &str, edit: &dyn Fn(&str) -> String| -> PathBuf {
        let d = tmp.join(format!("ds-{name}"));
        copy_dir(&good, &d);
        let p = d.join(file);
        let t = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, edit(&t)).unwrap();
        d
    };
    let missing_dir = tmp.join("no-such-dataset");
    let manifest_file = good.join("manifest.json");
    let empty = variant("empty", "manifest.json", &|_| String::new());
    let truncated = variant("truncated", "manifest.json", &|t| {
        t[..t.len() / 2].to_owned()
    });
    let version = variant("version", "manifest.json", &|t| {
        t.replacen("\"version\": 1", "\"version\": 99", 1)
    });
    let nan = variant("nan", "trajectory.csv", &|t| {
        let mut l: Vec<String> = t.lines().map(str::to_owned).collect();
        l[2] = l[2].replacen(",2.45,", ",NaN,", 1);
        l.join("\n") + "\n"
    });
    let inf = variant("inf", "trajectory.csv", &|t| {
        let mut l: Vec<String> = t.lines().map(str::to_owned).collect();
        l[2] = l[2].replacen(",2.45,", ",inf,", 1);
        l.join("\n") + "\n"
    });
    let huge = variant("huge", "laser.jsonl", &|t| {
        t.replacen("[2.355,", "[1e999,", 1)
    });
    let steps = variant("steps", "trajectory.csv", &|t| {
        let l: Vec<&str> = t.lines().collect();
        l[..l.len() - 1].join("\n") + "\n"
    });
    let ds_cases: Vec<(&str, PathBuf, String)> = vec![
        (
            "missing dataset",
            missing_dir.clone(),
            "no-such-dataset".into(),
        ),
        (
            "file instead of directory",
            manifest_file.clone(),
            s(&manifest_file),
        ),
        (
            "empty manifest",
            empty.clone(),
            "ds-empty/manifest.json".into(),
        ),
        (
            "truncated manifest",
            truncated.clone(),
            "ds-truncated/manifest.json".into(),
        ),
        (
            "wrong format version",
            version.clone(),
            "ds-version/manifest.json".into(),
        ),
        (
            "NaN in trajectory",
            nan.clone(),
            "ds-nan/trajectory.csv".into(),
        ),
        (
            "infinity in trajectory",
            inf.clone(),
            "ds-inf/trajectory.csv".into(),
        ),
        (
            "huge number in scans",
            huge.clone(),
            "ds-huge/laser.jsonl".into(),
        ),
        ("step counts disagree", steps.clone(), "ds-steps".into()),
    ];
    for sub in [
        vec!["segment"],
        vec!["calibrate"],
        vec!["laser-ekf"],
        vec!["monocular-eif"],
        vec!["run-all"],
    ] {
        for (what, dir, mention) in &ds_cases {
            let mut a: Vec<&str> = sub.clone();
            a.push("--dataset");
            let d = s(dir);
            a.push(&d);
            add(&format!("{} --dataset: {what}", sub[0]), &a, mention);
        }
    }
    // ---------------------------------------------------------------- CARMEN logs
    let dir_as_file = tmp.join("a-directory");
    std::fs::create_dir_all(&dir_as_file).unwrap();
    let log_missing = tmp.join("no-such.log");
    let log_empty = write(&tmp.join("empty.log"), "");
    let log_trunc = write(&tmp.join("truncated.log"), {
        let t = carmen_log(None);
        let cut = t.len() - 300;
        t[..cut].to_owned() + "\n"
    });
    let log_format = write(
        &tmp.join("not-carmen.log"),
        "hello world\nthis is not a log\n",
    );
    let log_nan = write(&tmp.join("nan.log"), carmen_log(Some("nan")));
    let log_inf = write(&tmp.join("inf.log"), carmen_log(Some("inf")));
    let log_huge = write(&tmp.join("huge.log"), carmen_log(Some("1e999")));
    let good_log = write(&tmp.join("good.log"), carmen_log(None));
    let log_cases: Vec<(&str, &PathBuf)> = vec![
        ("missing file", &log_missing),
        ("directory instead of file", &dir_as_file),
        ("empty file", &log_empty),
        ("truncated file", &log_trunc),
        ("not a CARMEN log", &log_format),
        ("NaN range", &log_nan),
        ("infinite range", &log_inf),
        ("huge range", &log_huge),
    ];
    for (what, p) in &log_cases {
        let ps = s(p);
        add(
            &format!("segment --carmen: {what}"),
            &["segment", "--carmen", &ps],
            &ps,
        );
        add(
            &format!("import carmen --log: {what}"),
            &["import", "carmen", "--log", &ps],
            &ps,
        );
    }
    let gl = s(&good_log);
    for (what, p) in [
        ("missing file", &log_missing),
        ("empty file", &log_empty),
        ("directory instead of file", &dir_as_file),
    ] {
        let ps = s(p);
        add(
            &format!("import carmen --reference: {what}"),
            &["import", "carmen", "--log", &gl, "--reference", &ps],
            &ps,
        );
    }
    for bad in ["--max-range=0", "--max-range=nan", "--max-range=0.01"] {
        add(
            &format!("segment --carmen {bad}"),
            &["segment", "--carmen", &gl, bad],
            "--max-range",
        );
    }
    // ---------------------------------------------------------------- MRCLAM
    let mr_src = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/data/mrclam"));
    let mr_variant = |name: &str, file: &str, edit: &dyn Fn(&str) -> String| -> PathBuf {
        let d = tmp.join(format!("mrclam-{name}"));
        copy_dir(mr_src, &d);
        let p = d.join(file);
        let t = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, edit(&t)).unwrap();
        d
    };
    let lm = "Landmark_Groundtruth.dat";
    let mr_cases: Vec<(&str, PathBuf, String)> = vec![
        (
            "missing directory",
            tmp.join("no-such-mrclam"),
            "no-such-mrclam".into(),
        ),
        (
            "file instead of directory",
            log_empty.clone(),
            s(&log_empty),
        ),
        (
            "empty landmark file",
            mr_variant("empty", lm, &|_| String::new()),
            lm.into(),
        ),
        (
            "truncated landmark file",
            mr_variant("trunc", lm, &|t| t[..t.len() - 20].to_owned() + "\n"),
            lm.into(),
        ),
        (
            "NaN in landmark file",
            mr_variant("nan", lm, &|t| t.replacen("0.58831396", "NaN", 1)),
            lm.into(),
        ),
        (
            "infinity in landmark file",
            mr_variant("inf", lm, &|t| t.replacen("0.58831396", "inf", 1)),
            lm.into(),
        ),
        (
            "huge number in landmark file",
            mr_variant("huge", lm, &|t| t.replacen("0.58831396", "1e999", 1)),
            lm.into(),
        ),
    ];
    for (what, d, mention) in &mr_cases {
        let ds = s(d);
        add(
            &format!("import mrclam: {what}"),
            &["import", "mrclam", "--dir", &ds, "--robot", "3"],
            mention,
        );
    }
    // ---------------------------------------------------------------- calibration points
    let pts_ok = willson_points();
    let pts = |name: &str, text: &str| write(&tmp.join(format!("{name}.dat")), text);
    let p_trunc = pts("pts-truncated", &(pts_ok.clone() + "1 2 3 4\n"));
    let p_nan = pts("pts-nan", &pts_ok.replacen("100 100", "NaN 100", 1));
    let p_inf = pts("pts-inf", &pts_ok.replacen("100 100", "inf 100", 1));
    let p_huge = pts("pts-huge", &pts_ok.replacen("100 100", "1e999 100", 1));
    let p_text = pts("pts-text", "this is not a point file\n");
    let p_few = pts("pts-few", "0 0 0 1 1\n1 0 0 2 1\n");
    let p_good = pts("pts-good", &pts_ok);
    let c_nan = write(&tmp.join("constants-nan.json"), "{\"ncx\": NaN}");
    let c_trunc = write(&tmp.join("constants-trunc.json"), "{\"ncx\": 576, \"nfx\"");
    for (what, p) in [
        ("missing file", &tmp.join("no-such-points.dat")),
        ("directory instead of file", &dir_as_file),
        ("empty file", &log_empty),
        ("truncated line", &p_trunc),
        ("NaN", &p_nan),
        ("infinity", &p_inf),
        ("huge number", &p_huge),
        ("not a point file", &p_text),
        ("too few points", &p_few),
    ] {
        let ps = s(p);
        add(
            &format!("calibrate --points: {what}"),
            &["calibrate", "--points", &ps],
            &ps,
        );
    }
    let pg = s(&p_good);
    for (what, p) in [("NaN constants", &c_nan), ("truncated constants", &c_trunc)] {
        let ps = s(p);
        add(
            &format!("calibrate --constants: {what}"),
            &["calibrate", "--points", &pg, "--constants", &ps],
            &ps,
        );
    }
    // ---------------------------------------------------------------- images
    let img_ok = png(&tmp.join("ok.png"), 640, 480);
    let img_small = png(&tmp.join("small.png"), 320, 240);
    let img_tiny = png(&tmp.join("tiny.png"), 3, 3);
    let img_text = write(&tmp.join("text.png"), "not an image at all");
    let img_trunc = {
        let b = std::fs::read(&img_ok).unwrap();
        write(&tmp.join("truncated.png"), &b[..b.len() / 3])
    };
    let img_empty = write(&tmp.join("empty.png"), "");
    let cam = write(&tmp.join("camera.json"), camera_json());
    let cam_nan = write(
        &tmp.join("camera-nan.json"),
        camera_json().replacen("5.0", "NaN", 1),
    );
    let cam_huge = write(
        &tmp.join("camera-huge.json"),
        camera_json().replacen("5.0", "1e999", 1),
    );
    let cam_neg = write(
        &tmp.join("camera-neg.json"),
        camera_json().replacen("\"f\": 5.0", "\"f\": -5.0", 1),
    );
    let cam_trunc = write(&tmp.join("camera-trunc.json"), &camera_json()[..60]);
    let image_cases: Vec<(&str, PathBuf)> = vec![
        ("missing image", tmp.join("no-such.png")),
        ("directory instead of image", dir_as_file.clone()),
        ("empty image file", img_empty.clone()),
        ("truncated PNG", img_trunc.clone()),
        ("not an image (text)", img_text.clone()),
        ("image too small", img_tiny.clone()),
    ];
    let io = s(&img_ok);
    for (what, p) in &image_cases {
        let ps = s(p);
        add(&format!("edges: {what}"), &["edges", &ps], &ps);
        add(
            &format!("calibrate images: {what}"),
            &[
                "calibrate",
                &io,
                &ps,
                "--chessboard",
                "9x6",
                "--square",
                "25",
            ],
            &ps,
        );
    }
    let cs = s(&cam);
    let sm = s(&img_small);
    add(
        "edges: wrong image size for the camera",
        &["edges", &sm, "--camera", &cs],
        &sm,
    );
    add(
        "calibrate images: images of different sizes",
        &[
            "calibrate",
            &io,
            &sm,
            "--chessboard",
            "9x6",
            "--square",
            "25",
        ],
        &sm,
    );
    add(
        "calibrate images: no target in image",
        &["calibrate", &io, "--chessboard", "9x6", "--square", "25"],
        &io,
    );
    for (what, p) in [
        ("camera file missing", tmp.join("no-such-camera.json")),
        ("camera with NaN", cam_nan),
        ("camera with huge number", cam_huge),
        ("camera with negative f", cam_neg),
        ("truncated camera", cam_trunc),
        ("camera file empty", img_empty.clone()),
    ] {
        let ps = s(&p);
        add(
            &format!("edges --camera: {what}"),
            &["edges", &io, "--camera", &ps],
            &ps,
        );
    }
    // ---------------------------------------------------------------- simulate
    let sc = |name: &str, text: &str| write(&tmp.join(format!("{name}.toml")), text);
    let lab = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/scenarios/cps-lab.toml"
    ))
    .unwrap();
    let sc_trunc = sc("sc-trunc", &lab[..lab.len() / 2]);
    let sc_huge = sc("sc-huge", "name = \"x\"\n[world]\nwall_height = 1e999\n");
    let sc_nan = sc("sc-nan", "name = \"x\"\n[world]\nwall_height = nan\n");
    let sc_text = sc("sc-text", "this is not toml at all ][");
    let scenario_cases = [
        ("missing scenario", tmp.join("no-such.toml")),
        ("directory instead of scenario", dir_as_file.clone()),
        ("empty scenario", img_empty.clone()),
        ("truncated scenario", sc_trunc),
        ("huge number", sc_huge),
        ("NaN", sc_nan),
        ("not TOML", sc_text),
    ];
    for (what, p) in &scenario_cases {
        let ps = s(p);
        add(
            &format!("simulate --scenario: {what}"),
            &["simulate", "--scenario", &ps],
            &ps,
        );
        add(
            &format!("montecarlo --scenario: {what}"),
            &[
                "montecarlo",
                "--runs",
                "1",
                "--laser-only",
                "--scenario",
                &ps,
            ],
            &ps,
        );
    }
    // ---------------------------------------------------------------- option overrides
    for (what, set) in [
        ("unknown experiment", "radar.alpha=0.1"),
        ("unknown option", "laser.no_such_option=1"),
        ("ill-typed value", "laser.alpha=\"high\""),
        ("not NAME=VALUE", "laser.alpha"),
        (
            "ill-typed nested value",
            "monocular.iterated.max_iterations=-3",
        ),
    ] {
        add(
            &format!("montecarlo --set: {what}"),
            &["montecarlo", "--runs", "1", "--laser-only", "--set", set],
            set,
        );
    }
    v
}

#[test]
fn every_subcommand_answers_bad_input_with_exit_2_and_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let cases = cases(tmp.path());
    let outs = tmp.path().join("outs");
    let mut failures = Vec::new();
    for (k, c) in cases.iter().enumerate() {
        let out = outs.join(format!("out-{k}"));
        if let Err(e) = check(c, &out) {
            failures.push(format!("{}: {e}", c.name));
        }
    }
    eprintln!("{} bad-input cases, {} failed", cases.len(), failures.len());
    for f in &failures {
        eprintln!("FAIL {f}");
    }
    // Known failures of subcommands not owned by the author of this test are listed in
    // KNOWN; everything else must pass.
    let unexpected: Vec<&String> = failures
        .iter()
        .filter(|f| !KNOWN.iter().any(|k| f.starts_with(k)))
        .collect();
    assert!(
        unexpected.is_empty(),
        "{} unexpected failures:\n{}",
        unexpected.len(),
        unexpected
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join("\n")
    );
}

/// Cases that fail in subcommands owned by others (reported to their owners); empty when
/// all pass.
const KNOWN: &[&str] = &[];
