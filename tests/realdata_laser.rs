//! The laser SPmap on the real MIT CSAIL log (issue 11, part 1), on the subset in
//! `data/carmen/` (the first 200 raw scans, 30 of them with a corrected reference pose):
//! scored with the Kümmerle relative-pose metric and the ATE after rigid alignment
//! (`cps::scoring`), with goals scaled to the subset; and the report files of
//! `cps::realdata`. The whole-log figures are in docs/realdata.md; the `full_log` test below
//! reproduces them when `CPS_MIT_CSAIL_DIR` names a directory with `mit-csail.clf` and
//! `csail-reference-poses.txt` (run it in release, `--ignored`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::time::Instant;

use cps::dataset::{CarmenImportOptions, CarmenReference, Dataset, import_carmen};
use cps::experiments::laser_ekf::{self, LaserEkfOptions};
use cps::realdata::{laser_realdata_report, score_laser_run};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/carmen");

fn subset() -> Dataset {
    let data = Path::new(DATA);
    let (ds, stats) = import_carmen(
        &data.join("mit-csail-first200.clf.gz"),
        &CarmenReference::JoinTable(data.join("csail-reference-poses-first200.txt")),
        &CarmenImportOptions {
            name: "mit-csail-first200".into(),
            ..CarmenImportOptions::default()
        },
    )
    .unwrap();
    assert_eq!((ds.steps(), stats.steps_with_reference), (200, 30));
    ds
}

#[test]
fn mit_subset_beats_odometry_and_meets_the_scaled_goals() {
    let ds = subset();
    let t = Instant::now();
    let r = laser_ekf::run(&ds, &LaserEkfOptions::real_log()).unwrap();
    let seconds = t.elapsed().as_secs_f64();
    assert_eq!(r.estimates.len(), 200);
    assert!(
        r.estimates
            .iter()
            .all(|s| s.estimate.is_finite() && s.cov.iter().all(|v| v.is_finite()))
    );
    let s = score_laser_run(&ds, &r, seconds);
    println!("{}", cps::realdata::markdown(&s));
    assert_eq!(s.relative.pairs, 29);
    // Raw odometry on these pairs: ≈ 0.10 m and 10° per pair (the subset holds the log's
    // first fast turns, with its 0.1 s lag).
    assert!(s.odometry_relative.mean_translation > 0.05);
    // What the filter reaches on the subset with the scan-matched prediction (measured
    // 0.034 m / 0.59°, ATE 0.05 m; the whole log: 0.030 m / 0.40° without the bad pairs,
    // see docs/realdata.md). The goals are 0.030 m / 0.6° on the whole log; the
    // subset's pairs are shorter and hold the log's first fast turns.
    assert!(
        s.relative.mean_rotation < 0.8f64.to_radians(),
        "{:?}",
        s.relative
    );
    assert!(s.relative.mean_rotation < 0.1 * s.odometry_relative.mean_rotation);
    assert!(s.relative.mean_translation < 0.045, "{:?}", s.relative);
    assert!(s.relative.mean_translation < 0.5 * s.odometry_relative.mean_translation);
    let ate = s.ate.unwrap();
    assert!(ate.rms_position < 0.1, "{ate:?}");
    assert!(s.map_segments > 10);
}

#[test]
fn report_files_are_written() {
    let mut ds = subset();
    // Keep the test quick: the first 100 scans (16 references).
    ds.trajectory.truncate(100);
    let r = laser_ekf::run(&ds, &LaserEkfOptions::real_log()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let s = laser_realdata_report(&ds, &r, 1.0, dir.path()).unwrap();
    for f in [
        "realdata_laser.json",
        "realdata_laser_pairs.csv",
        "realdata_laser_map.svg",
        "realdata_laser_map.png",
        "realdata_laser.md",
    ] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
    let csv = std::fs::read_to_string(dir.path().join("realdata_laser_pairs.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + s.relative.pairs);
    assert!(s.bad_pairs.is_empty());
}

/// The whole MIT CSAIL log (see docs/realdata.md):
/// `CPS_MIT_CSAIL_DIR=<dir> cargo test --release --test integration realdata_laser::full_log
/// -- --ignored --nocapture`.
#[test]
#[ignore = "needs the whole MIT CSAIL log (CPS_MIT_CSAIL_DIR); run in release"]
fn full_log() {
    let dir = std::env::var("CPS_MIT_CSAIL_DIR")
        .expect("set CPS_MIT_CSAIL_DIR to the MIT CSAIL log's folder (scripts/ignored-tests.sh)");
    let dir = Path::new(&dir);
    let (ds, _) = import_carmen(
        &dir.join("mit-csail.clf"),
        &CarmenReference::JoinTable(dir.join("csail-reference-poses.txt")),
        &CarmenImportOptions::default(),
    )
    .unwrap();
    let t = Instant::now();
    let r = laser_ekf::run(&ds, &LaserEkfOptions::real_log()).unwrap();
    let seconds = t.elapsed().as_secs_f64();
    let out = std::env::var("CPS_REALDATA_OUT").unwrap_or_else(|_| "target/realdata".into());
    let s = laser_realdata_report(&ds, &r, seconds, Path::new(&out)).unwrap();
    println!("{}", cps::realdata::markdown(&s));
    println!("{}", serde_json::to_string_pretty(&s).unwrap());
    // The figures of docs/realdata.md, at twice their value: a regression that doubles an
    // error fails.
    assert_eq!(s.steps, 1988);
    assert_eq!(s.relative.pairs, 405);
    let deg = |r: f64| r.to_degrees();
    // Documented: all pairs 0.0333 m / 0.564°; without the bad pairs 0.0300 m / 0.404°.
    assert!(
        s.relative.mean_translation <= 2.0 * 0.0333,
        "{:?}",
        s.relative
    );
    assert!(
        deg(s.relative.mean_rotation) <= 2.0 * 0.564,
        "{:?}",
        s.relative
    );
    assert!(
        s.relative_clean.mean_translation <= 2.0 * 0.0300,
        "{:?}",
        s.relative_clean
    );
    assert!(
        deg(s.relative_clean.mean_rotation) <= 2.0 * 0.404,
        "{:?}",
        s.relative_clean
    );
    // Raw odometry is what it is (0.0738 m / 5.095°): the scoring itself must not change.
    assert!((s.odometry_relative.mean_translation - 0.0738).abs() < 5e-4);
    assert!((deg(s.odometry_relative.mean_rotation) - 5.095).abs() < 5e-3);
    // ATE after rigid alignment: documented 1.20 m / 9.5°.
    let ate = s.ate.as_ref().expect("ATE");
    assert!(ate.rms_position <= 2.0 * 1.20, "{ate:?}");
    assert!(deg(ate.rms_heading) <= 2.0 * 9.5, "{ate:?}");
}
