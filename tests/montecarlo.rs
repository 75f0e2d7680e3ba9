//! The Monte Carlo consistency study on a few runs: the NEES and NIS statistics exist, are
//! pooled as documented and lie near the measured values (the full study is
//! `cps montecarlo --runs 100`, docs/montecarlo.md).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps::montecarlo::{self, ExperimentConsistency};

fn check_nis(c: &ExperimentConsistency, runs: usize) {
    assert_eq!(c.runs, runs);
    assert!(c.nis_dof > 0, "{}: no update", c.experiment);
    assert!(
        c.anis_bounds.0 < 1.0 && 1.0 < c.anis_bounds.1,
        "{}: ANIS band {:?}",
        c.experiment,
        c.anis_bounds
    );
    // Measured 0.69 (laser, 4 runs) and 0.74 (monocular, 1 run), 2026-12-20.
    assert!(
        c.anis > 0.5 && c.anis < 1.05,
        "{}: ANIS per dof {}",
        c.experiment,
        c.anis
    );
    let mut pooled = 0;
    for s in &c.steps {
        assert!(s.nis_runs <= runs);
        pooled += s.nis_dof;
        if s.nis_dof > 0 {
            assert!(s.nis_per_dof.is_finite() && s.nis_per_dof >= 0.0);
            assert!(s.nis_bounds.0 < 1.0 && 1.0 < s.nis_bounds.1);
        } else {
            assert!(s.nis_per_dof.is_nan());
        }
    }
    assert_eq!(pooled, c.nis_dof);
    let shares = c.nis_steps_inside + c.nis_steps_above + c.nis_steps_below;
    assert!((shares - 1.0).abs() < 1e-9, "{shares}");
    assert_eq!(c.run_nis_per_dof.len(), runs);
}

#[test]
fn laser_only_study_reports_nis() {
    let sc = cps_sim::Scenario::cps_lab().unwrap();
    let r = montecarlo::run(&sc, 4, 1, true).unwrap();
    assert!(r.monocular_eif.is_none());
    check_nis(&r.laser_ekf, 4);
    eprintln!(
        "laser ANEES {} ANIS {}",
        r.laser_ekf.anees, r.laser_ekf.anis
    );
    // Measured 1.36 over these 4 runs (the 300-run study gives 2.98: a few runs of
    // time-correlated errors sit far from 3, docs/montecarlo.md).
    assert!(
        r.laser_ekf.anees > 0.9 && r.laser_ekf.anees < 2.0,
        "laser ANEES {}",
        r.laser_ekf.anees
    );
    assert_eq!(r.laser_ekf.runs_diverged, 0);
    let md = montecarlo::markdown(&r);
    assert!(md.contains("ANIS per dof"), "{md}");
}

#[test]
fn monocular_run_is_consistent_and_reports_nis() {
    let sc = cps_sim::Scenario::cps_lab().unwrap();
    let r = montecarlo::run(&sc, 1, 2, false).unwrap();
    let m = r.monocular_eif.as_ref().unwrap();
    check_nis(m, 1);
    assert_eq!(m.runs_diverged, 0);
    eprintln!("monocular ANEES {} ANIS {}", m.anees, m.anis);
    // Measured 3.61 on this run.
    assert!(
        m.anees > 2.4 && m.anees < 5.0,
        "monocular ANEES {}",
        m.anees
    );
    let dir = std::env::temp_dir().join(format!("cps-mc-test-{}", std::process::id()));
    montecarlo::write(&dir, &r).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("montecarlo.json")).unwrap()).unwrap();
    assert!(json["monocular_eif"]["anis"].is_number());
    assert!(json["monocular_eif"]["steps"][5]["nis_bounds"].is_array());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The 100-run study of docs/montecarlo.md and the README (seeds 1–100, both experiments),
/// asserted against its documented run-spread intervals: monocular ANEES 2.980 in
/// [2.86, 3.10], laser 2.775 in [2.42, 3.13], no run diverged or failed. Minutes in
/// release: `scripts/ignored-tests.sh` runs it with the other whole-data tests.
#[test]
#[ignore = "the 100-run study, minutes in release"]
fn study_of_100_runs_matches_the_docs() {
    let sc = cps_sim::Scenario::cps_lab().unwrap();
    let r = montecarlo::run(&sc, 100, 1, false).unwrap();
    let m = r.monocular_eif.as_ref().unwrap();
    let l = &r.laser_ekf;
    eprintln!(
        "monocular ANEES {} ANIS {}; laser ANEES {} ANIS {}",
        m.anees, m.anis, l.anees, l.anis
    );
    assert_eq!((m.runs, l.runs), (100, 100));
    assert!(
        (2.86..=3.10).contains(&m.anees),
        "monocular ANEES {}",
        m.anees
    );
    assert!((2.42..=3.13).contains(&l.anees), "laser ANEES {}", l.anees);
    assert_eq!(m.runs_diverged + l.runs_diverged, 0);
    // Documented ANIS per dof: 0.72 (monocular), 0.73 (laser).
    assert!((0.6..=0.85).contains(&m.anis), "monocular ANIS {}", m.anis);
    assert!((0.6..=0.85).contains(&l.anis), "laser ANIS {}", l.anis);
}

/// `cps montecarlo` as a separate process in `dir` with `args`; returns (status, stdout,
/// stderr).
fn cps(args: &[&str], threads: usize) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_cps"))
        .args(args)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn read(p: &std::path::Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The refusal is one line on stderr, exit 2, naming `what`.
fn refused(r: &(i32, String, String), what: &str) {
    assert_eq!(r.0, 2, "{r:?}");
    let line = r.2.trim();
    assert_eq!(line.lines().count(), 1, "{line}");
    assert!(line.contains(what), "{line:?} should name {what:?}");
}

#[test]
fn four_shards_as_processes_merge_to_the_unsharded_report() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s);
    let s = |s: &str| p(s).display().to_string();
    let study = ["montecarlo", "--laser-only", "--runs", "10", "--seed", "5"];
    let whole_dir = s("whole");
    let whole = [&study[..], &["--out", &whole_dir]].concat();
    let r = cps(&whole, 2);
    assert_eq!(r.0, 0, "{r:?}");
    // Four shards, each its own process, at once, one thread each.
    let children: Vec<_> = (1..=4)
        .map(|k| {
            std::process::Command::new(env!("CARGO_BIN_EXE_cps"))
                .args(study)
                .args(["--shard", &format!("{k}/4"), "--out", &s("parts")])
                .env("RAYON_NUM_THREADS", "1")
                .output()
                .unwrap()
        })
        .collect();
    for c in &children {
        assert!(c.status.success(), "{c:?}");
    }
    let r = cps(
        &["montecarlo", "merge", &s("parts"), "--out", &s("merged")],
        2,
    );
    assert_eq!(r.0, 0, "{r:?}");
    for f in ["montecarlo.json", "montecarlo.md", "montecarlo.svg"] {
        assert!(
            read(&p("whole").join(f)) == read(&p("merged").join(f)),
            "{f} differs between the unsharded and the merged study"
        );
    }
    // Resumable: a shard whose complete part exists is skipped.
    let r = cps(
        &[&study[..], &["--shard", "2/4", "--out", &s("parts")]].concat(),
        1,
    );
    assert_eq!(r.0, 0, "{r:?}");
    assert!(r.1.contains("skipped"), "{r:?}");

    // An incomplete set is refused; with --partial it is reported as partial.
    let part = |k: usize| p("parts").join(format!("part-{k}-of-4.jsonl"));
    let three: Vec<String> = [1, 2, 4]
        .iter()
        .map(|&k| part(k).display().to_string())
        .collect();
    let mut args: Vec<&str> = vec!["montecarlo", "merge"];
    args.extend(three.iter().map(String::as_str));
    let three_dir = s("three");
    args.extend(["--out", &three_dir]);
    refused(&cps(&args, 1), "shard(s) 3 of 4 missing");
    assert!(!p("three").exists(), "nothing written on refusal");
    args.push("--partial");
    let r = cps(&args, 1);
    assert_eq!(r.0, 0, "{r:?}");
    let json: serde_json::Value =
        serde_json::from_slice(&read(&p("three").join("montecarlo.json"))).unwrap();
    assert_eq!(
        json["partial"]["shards_merged"],
        serde_json::json!([1, 2, 4])
    );
    let runs = json["runs"].as_u64().unwrap();
    assert!((6..10).contains(&runs), "{runs}");
    assert!(
        read(&p("three").join("montecarlo.md"))
            .starts_with(b"## Monte Carlo consistency (PARTIAL)")
    );

    // A damaged part (one byte changed) is refused, naming the file.
    let mut bytes = read(&part(3));
    let at = bytes.len() / 2;
    bytes[at] = if bytes[at] == b'1' { b'2' } else { b'1' };
    std::fs::create_dir_all(p("bad")).unwrap();
    for k in [1, 2, 4] {
        std::fs::copy(part(k), p("bad").join(format!("part-{k}-of-4.jsonl"))).unwrap();
    }
    std::fs::write(p("bad").join("part-3-of-4.jsonl"), &bytes).unwrap();
    refused(
        &cps(&["montecarlo", "merge", &s("bad"), "--out", &s("x")], 1),
        "part-3-of-4.jsonl",
    );
    // A truncated part too.
    std::fs::write(p("bad").join("part-3-of-4.jsonl"), &read(&part(3))[..at]).unwrap();
    refused(
        &cps(&["montecarlo", "merge", &s("bad"), "--out", &s("x")], 1),
        "part-3-of-4.jsonl",
    );
    // A part of another study (other options) is refused.
    let r = cps(
        &[
            &study[..],
            &[
                "--set",
                "laser.alpha=0.02",
                "--shard",
                "3/4",
                "--out",
                &s("other"),
            ],
        ]
        .concat(),
        1,
    );
    assert_eq!(r.0, 0, "{r:?}");
    std::fs::copy(
        p("other").join("part-3-of-4.jsonl"),
        p("bad").join("part-3-of-4.jsonl"),
    )
    .unwrap();
    refused(
        &cps(&["montecarlo", "merge", &s("bad"), "--out", &s("x")], 1),
        "not the same study",
    );
    // … and so is running a shard over another study's complete part.
    let other = s("other");
    let more_runs = [
        "montecarlo",
        "--laser-only",
        "--runs",
        "11",
        "--seed",
        "5",
        "--shard",
        "3/4",
        "--out",
        &other,
    ];
    refused(&cps(&more_runs, 1), "another study");
    assert!(!p("x").exists(), "nothing written on refusal");
}

#[test]
fn a_sharded_sweep_merges_to_the_unsharded_sweep() {
    let tmp = tempfile::tempdir().unwrap();
    let s = |x: &str| tmp.path().join(x).display().to_string();
    let study = [
        "montecarlo",
        "--laser-only",
        "--runs",
        "3",
        "--sweep",
        "laser.alpha=0.01,0.05",
        "--sweep",
        "laser.sigma_phi_floor=0.0,0.002",
    ];
    let r = cps(&[&study[..], &["--out", &s("whole")]].concat(), 2);
    assert_eq!(r.0, 0, "{r:?}");
    for k in 1..=3 {
        let r = cps(
            &[
                &study[..],
                &["--shard", &format!("{k}/3"), "--out", &s("parts")],
            ]
            .concat(),
            1,
        );
        assert_eq!(r.0, 0, "{r:?}");
    }
    let r = cps(
        &["montecarlo", "merge", &s("parts"), "--out", &s("merged")],
        1,
    );
    assert_eq!(r.0, 0, "{r:?}");
    let md = read(&tmp.path().join("whole/sweep.md"));
    assert!(md == read(&tmp.path().join("merged/sweep.md")));
    assert!(
        read(&tmp.path().join("whole/sweep.json")) == read(&tmp.path().join("merged/sweep.json"))
    );
    let md = String::from_utf8(md).unwrap();
    // Four configurations, the first axis varying slowest.
    assert!(
        md.contains("| 4 | `laser.alpha=0.05` `laser.sigma_phi_floor=0.002` | laser_ekf | 3 |"),
        "{md}"
    );
    assert!(tmp.path().join("whole/sweep.svg").exists());
    assert!(tmp.path().join("merged/config-04/montecarlo.json").exists());
    refused(
        &cps(
            &[
                "montecarlo",
                "--laser-only",
                "--runs",
                "2",
                "--sweep",
                "laser.nope=1,2",
                "--out",
                &s("y"),
            ],
            1,
        ),
        "laser.nope",
    );
}
