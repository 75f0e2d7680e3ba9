//! The CARMEN importer on the data/carmen subset (MIT CSAIL: first 200 raw scans, the
//! matching 30 corrected scans, and the join table).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use cps_dataset::*;
use cps_spmodel::{Location, normalize_angle};

fn data(f: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/carmen")).join(f)
}
const RAW: &str = "mit-csail-first200.clf.gz";
const CORRECTED: &str = "csail-corrected-first30.log.gz";
const JOIN: &str = "csail-reference-poses-first200.txt";

fn raw_with(reference: CarmenReference, options: &CarmenImportOptions) -> (Dataset, CarmenStats) {
    import_carmen(&data(RAW), &reference, options).unwrap()
}

#[test]
fn raw_log_with_join_table() {
    let (ds, st) = raw_with(
        CarmenReference::JoinTable(data(JOIN)),
        &CarmenImportOptions::default(),
    );
    assert_eq!(st.scans_in_log, 200);
    assert_eq!(ds.steps(), 200);
    assert_eq!(st.steps_with_reference, 30);
    assert_eq!(st.unmatched_references, 0);
    let laser = ds.manifest.laser.as_ref().unwrap();
    assert_eq!(laser.beams, 361);
    assert!((laser.angle_increment - std::f64::consts::PI / 360.0).abs() < 1e-15);
    assert!((laser.first_angle + std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    assert!((laser.max_range - 50.0).abs() < 1e-12);
    assert!(!laser.is_valid_range(81.91) && laser.is_valid_range(1.4));
    assert!((laser.min_range - 0.02).abs() < 1e-12);
    // Join row `61 13.121886 1134864642.914187 0.154 0.068 0.562729`.
    let s = ds.trajectory[61];
    assert!(
        s.truth
            .unwrap()
            .distance(&Location::new(0.154, 0.068, 0.562729))
            < 1e-12
    );
    assert!(ds.trajectory[60].truth.is_none());
    assert!((s.time - (13.121886 - 0.086)).abs() < 0.01, "{}", s.time);
    assert_eq!(
        ds.manifest.time_origin.map(f64::floor),
        Some(1_134_864_629.0)
    );
    assert_eq!(ds.scans[0].ranges[0].to_bits(), 1.40f64.to_bits());
}

#[test]
fn corrected_log_matching_equals_the_join_table() {
    let o = CarmenImportOptions::default();
    let (a, _) = raw_with(CarmenReference::JoinTable(data(JOIN)), &o);
    let (b, st) = raw_with(CarmenReference::CorrectedLog(data(CORRECTED)), &o);
    assert_eq!(st.unmatched_references, 0);
    assert_eq!(st.steps_with_reference, 30);
    for (x, y) in a.trajectory.iter().zip(&b.trajectory) {
        assert_eq!(x.truth, y.truth);
        assert_eq!(x.odometry, y.odometry);
    }
}

#[test]
fn odometry_and_reference_agree_on_relative_motion() {
    // The Kümmerle relative-pose metric between consecutive reference scans. Over the whole
    // log the odometry scores 0.074 m and 5.1° (data README); over these first 30 reference
    // scans, with sharp turns, 0.10 m and 0.18 rad (checked by an independent script).
    let (ds, _) = raw_with(
        CarmenReference::JoinTable(data(JOIN)),
        &CarmenImportOptions {
            only_reference_steps: true,
            ..CarmenImportOptions::default()
        },
    );
    assert_eq!(ds.steps(), 30);
    let (mut et, mut er, mut path) = (0.0, 0.0, 0.0);
    for w in ds.trajectory.windows(2) {
        let d_ref = w[0].truth.unwrap().relative(&w[1].truth.unwrap());
        let d_odo = w[0].odometry.relative(&w[1].odometry);
        et += (d_ref.x - d_odo.x).hypot(d_ref.y - d_odo.y);
        er += normalize_angle(d_ref.phi - d_odo.phi).abs();
        path += d_ref.x.hypot(d_ref.y);
    }
    let n = (ds.steps() - 1) as f64;
    assert!(path > 10.0, "{path}");
    assert!(et / n < 0.15, "mean translational error {}", et / n);
    eprintln!("relative-motion error: {:.3} m, {:.3} rad", et / n, er / n);
    assert!(er / n < 0.25, "mean rotational error {}", er / n);
}

#[test]
fn corrected_log_alone() {
    let (ds, st) = import_carmen(
        &data(CORRECTED),
        &CarmenReference::LogPoses,
        &CarmenImportOptions::default(),
    )
    .unwrap();
    assert_eq!(ds.steps(), 30);
    assert_eq!(st.scans_in_log, 30);
    assert!(ds.trajectory.iter().all(|s| Some(s.odometry) == s.truth));
    // Rounded %g timestamps: no absolute time origin.
    assert_eq!(ds.manifest.time_origin, None);
}

#[test]
fn round_trip_and_limits() {
    let (ds, _) = raw_with(
        CarmenReference::JoinTable(data(JOIN)),
        &CarmenImportOptions {
            max_scans: Some(80),
            name: "csail-80".to_owned(),
            ..CarmenImportOptions::default()
        },
    );
    assert_eq!(ds.steps(), 80);
    assert_eq!(ds.manifest.name, "csail-80");
    let dir = tempfile::tempdir().unwrap();
    ds.write_with(
        dir.path(),
        &WriteOptions {
            compress_laser: true,
        },
    )
    .unwrap();
    assert_eq!(Dataset::load(dir.path()).unwrap(), ds);
}

#[test]
fn wrong_inputs_are_refused() {
    // A join table of another log: logger times do not match.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("join.txt");
    std::fs::write(&bad, "# x\n3 99.0 1.0 0 0 0\n").unwrap();
    let e = import_carmen(
        &data(RAW),
        &CarmenReference::JoinTable(bad),
        &CarmenImportOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("join.txt: line 2"), "{e}");
    let e = import_carmen(
        &data("nope.clf"),
        &CarmenReference::None,
        &CarmenImportOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(e, DatasetError::MissingFile { .. }));
}

#[test]
fn intel_corrected_subset_of_cps_laser() {
    // The laser crate's subset (data/laser/): 200 FLASER scans of 180 beams at 1°.
    let log = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/laser/intel-corrected-first200.log.gz"
    ));
    let (ds, st) = import_carmen(
        &log,
        &CarmenReference::LogPoses,
        &CarmenImportOptions::default(),
    )
    .unwrap();
    assert_eq!(st.steps, 200);
    assert_eq!(st.steps_with_reference, 200);
    let laser = ds.manifest.laser.as_ref().unwrap();
    assert_eq!(laser.beams, 180);
    assert!((laser.angle_increment - std::f64::consts::PI / 180.0).abs() < 1e-15);
    // Intel's logger times are fine (32.9 s at the first scan → time 0).
    assert!(ds.trajectory[0].time.abs() < 1e-12);
    assert!(ds.trajectory[199].time > 10.0);
    // 81.83 = no return.
    let invalid = ds
        .scans
        .iter()
        .flat_map(|s| &s.ranges)
        .filter(|r| !laser.is_valid_range(**r));
    assert!(invalid.count() > 0);
}
