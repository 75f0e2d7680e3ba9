//! The MRCLAM importer on the data/mrclam subset (robot 3, 200 s).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use cps_dataset::*;
use cps_spmodel::normalize_angle;

fn data() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/mrclam"))
}

fn import() -> (Dataset, MrclamStats) {
    import_mrclam(&data(), &MrclamOptions::default()).unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn imports_the_subset() {
    let (ds, stats) = import();
    // 1,270 lines − 4 header lines = 1,266 measurements: 968 of landmarks, 298 of robots.
    assert_eq!(stats.landmark_measurements, 968);
    assert_eq!(stats.robot_measurements, 298);
    assert_eq!(stats.unknown_barcodes, 0);
    assert_eq!(ds.landmarks.len(), 968);
    assert_eq!(ds.map.vertical_edges.len(), 15);
    assert!(
        ds.map
            .vertical_edges
            .iter()
            .all(|e| e.kind == EdgeKind::Landmark)
    );
    // Subject 6's barcode is 63 (Barcodes.dat).
    assert_eq!(ds.map.edge(6).unwrap().barcode, Some(63));
    assert!(ds.landmarks.iter().all(|m| (6..=20).contains(&m.landmark)));
    assert_eq!(ds.manifest.time_origin, Some(1_248_444_175.103));
    let last = ds.trajectory.last().unwrap().time;
    assert!((last - 200.0).abs() < 0.05, "{last}");
    for w in ds.trajectory.windows(2) {
        let dt = w[1].time - w[0].time;
        assert!(dt > 0.0 && dt <= 0.5 + 1e-9, "{dt}");
    }
    // Every measurement sits on a step with exactly its time.
    for m in &ds.landmarks {
        assert_eq!(m.time.to_bits(), ds.trajectory[m.step].time.to_bits());
    }
    assert!(
        ds.trajectory
            .iter()
            .all(|s| s.truth.is_some() && s.nominal.is_none())
    );
    // Odometry starts at the truth.
    let s0 = ds.trajectory[0];
    assert!(s0.odometry.distance(&s0.truth.unwrap()) < 1e-12);
    // The robot sits still until the odometry starts (12.8 s in), then drives.
    let moved = ds
        .trajectory
        .iter()
        .position(|s| s.odometry.distance(&s0.odometry) > 1e-6);
    assert!(moved.is_some_and(|k| ds.trajectory[k].time > 12.0));
}

#[test]
fn measurements_agree_with_vicon_bearing_counter_clockwise() {
    let (ds, _) = import();
    let (mut dr, mut db, mut dbw) = (Vec::new(), Vec::new(), Vec::new());
    for m in &ds.landmarks {
        let x = ds.trajectory[m.step].truth.unwrap();
        let q = x.inverse_transform_point(&ds.map.edge(m.landmark).unwrap().point());
        dr.push((m.range - q.norm()).abs());
        db.push(normalize_angle(m.bearing - q.y.atan2(q.x)).abs());
        dbw.push(normalize_angle(-m.bearing - q.y.atan2(q.x)).abs());
    }
    // Measured: median |range residual| ≈ 0.05 m, |bearing residual| ≈ 0.003 rad.
    assert!(median(dr) < 0.1);
    assert!(median(db) < 0.01);
    assert!(median(dbw) > 0.1, "clockwise bearings would fit much worse");
}

#[test]
fn odometry_increments_follow_vicon() {
    let (ds, _) = import();
    // Per-step relative motion, odometry vs truth, over the first 60 s.
    let mut et = Vec::new();
    let mut dist = 0.0;
    for w in ds.trajectory.windows(2).filter(|w| w[1].time < 60.0) {
        let uo = w[0].odometry.relative(&w[1].odometry);
        let ut = w[0].truth.unwrap().relative(&w[1].truth.unwrap());
        et.push((uo.x - ut.x).hypot(uo.y - ut.y));
        dist += ut.x.hypot(ut.y);
    }
    let mean = et.iter().sum::<f64>() / et.len() as f64;
    // The robot drives ≈ 0.1 m/s; per step (≤ 0.5 s) the odometry is off by ≈ 1 cm.
    assert!(dist > 2.0, "{dist}");
    assert!(mean < 0.02, "{mean}");
}

#[test]
fn window_and_round_trip() {
    let (ds, _) = import_mrclam(
        &data(),
        &MrclamOptions {
            start: 20.0,
            duration: Some(30.0),
            max_step_period: 0.2,
            ..MrclamOptions::default()
        },
    )
    .unwrap();
    assert!((ds.trajectory.last().unwrap().time - 30.0).abs() < 1e-6);
    let summary = ds.summary();
    assert!(summary.contains("over 30.0 s"), "{summary}");
    assert!(
        summary.contains("map: 15 vertical edges, 0 walls"),
        "{summary}"
    );
    assert!(
        ds.trajectory
            .windows(2)
            .all(|w| w[1].time - w[0].time <= 0.2 + 1e-9)
    );
    let dir = tempfile::tempdir().unwrap();
    ds.write(dir.path()).unwrap();
    assert_eq!(Dataset::load(dir.path()).unwrap(), ds);
}

fn copy_dir(from: &Path, to: &Path) {
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

#[test]
fn bad_input_is_reported_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    copy_dir(&data(), dir.path());
    std::fs::remove_file(dir.path().join("Robot3_Odometry.dat.gz")).unwrap();
    match import_mrclam(dir.path(), &MrclamOptions::default()).unwrap_err() {
        DatasetError::MissingFile { path } => assert!(path.ends_with("Robot3_Odometry.dat")),
        e => panic!("{e}"),
    }
    let dir = tempfile::tempdir().unwrap();
    copy_dir(&data(), dir.path());
    let lm = dir.path().join("Landmark_Groundtruth.dat");
    let text = std::fs::read_to_string(&lm)
        .unwrap()
        .replacen("0.68214396", "nan", 1);
    std::fs::write(&lm, text).unwrap();
    let e = import_mrclam(dir.path(), &MrclamOptions::default()).unwrap_err();
    assert!(
        e.to_string().contains("Landmark_Groundtruth.dat: line 6"),
        "{e}"
    );
    let text = std::fs::read_to_string(&lm)
        .unwrap()
        .replacen("nan", "0.68 0.1", 1);
    std::fs::write(&lm, text).unwrap();
    let e = import_mrclam(dir.path(), &MrclamOptions::default()).unwrap_err();
    assert!(
        e.to_string()
            .contains("Landmark_Groundtruth.dat:6: expected 5 fields"),
        "{e}"
    );
    assert!(
        import_mrclam(
            &data(),
            &MrclamOptions {
                robot: 9,
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        import_mrclam(
            &data(),
            &MrclamOptions {
                start: 500.0,
                ..Default::default()
            }
        )
        .is_err()
    );
}
