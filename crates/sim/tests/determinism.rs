//! Same scenario and seed → identical bytes, whatever the thread count; the written dataset
//! reads back.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use cps_dataset::Dataset;
use cps_sim::{SimOptions, dataset_digest, simulate, simulate_with, write_dataset};

#[test]
fn same_seed_same_bytes_for_any_thread_count() {
    let sc = common::small_lab(2);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| simulate(&sc, 17).unwrap())
    };
    let a = run(1);
    let b = run(3);
    assert!(!a.images.is_empty() && !a.calibration.is_empty());
    assert_eq!(a.digest(), b.digest());
    let dir_a = tempfile::tempdir().unwrap();
    let dir_b = tempfile::tempdir().unwrap();
    write_dataset(&a, dir_a.path()).unwrap();
    write_dataset(&b, dir_b.path()).unwrap();
    let (da, db) = (
        dataset_digest(dir_a.path()).unwrap(),
        dataset_digest(dir_b.path()).unwrap(),
    );
    assert_eq!(da, db);
    let c = simulate_with(&sc, 18, &SimOptions::default()).unwrap();
    assert_ne!(
        a.digest(),
        c.digest(),
        "another seed gives another experiment"
    );
}

#[test]
fn written_dataset_reads_back() {
    let sc = common::small_lab(2);
    let exp = simulate(&sc, 5).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let written = write_dataset(&exp, dir.path()).unwrap();
    let back = Dataset::load(dir.path()).unwrap();
    assert_eq!(back, written);
    back.check_files(dir.path()).unwrap();
    assert_eq!(back.steps(), exp.steps());
    assert_eq!(back.scans.len(), exp.steps());
    assert_eq!(back.manifest.cameras.len(), 3);
    assert_eq!(back.images.len(), 3 * exp.steps());
    assert_eq!(back.calibration.len(), 3 * 4);
    assert_eq!(back.map.vertical_edges.len(), exp.world.edges.len());
    // pixels and ranges survive
    let img = image::open(Dataset::resolve(dir.path(), &back.images[4].path))
        .unwrap()
        .to_luma8();
    assert_eq!(img.as_raw(), exp.images[1][1].as_raw());
    for (s, r) in exp.scans.iter().zip(&back.scans) {
        assert_eq!(s.ranges, r.ranges);
    }
    for (s, t) in exp.trajectory.steps.iter().zip(&back.trajectory) {
        assert_eq!(Some(s.truth), t.truth);
        assert_eq!(s.odometry, t.odometry);
    }
}

#[test]
fn laser_only_dataset_has_no_cameras() {
    let sc = common::small_lab(3);
    let exp = cps_sim::simulate_laser_only(&sc, 2).unwrap();
    assert!(exp.images.is_empty() && exp.calibration.is_empty());
    let dir = tempfile::tempdir().unwrap();
    let ds = write_dataset(&exp, dir.path()).unwrap();
    assert!(ds.manifest.cameras.is_empty());
    assert!(ds.manifest.laser.is_some());
    Dataset::load(dir.path()).unwrap();
}

#[test]
fn rendering_one_camera_gives_that_cameras_images_of_the_full_simulation() {
    let sc = common::small_lab(2);
    let opts = SimOptions {
        laser: true,
        images: true,
        calibration: false,
    };
    let full = simulate_with(&sc, 21, &opts).unwrap();
    let n_cam = full.cameras.len();
    assert!(n_cam >= 2);
    let c = n_cam / 2;
    let one = cps_sim::simulate_cameras(&sc, 21, &opts, Some(&[c])).unwrap();
    assert_eq!(one.images.len(), full.images.len());
    for (a, b) in one.images.iter().zip(&full.images) {
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            if k == c {
                assert_eq!(x.as_raw(), y.as_raw());
            } else {
                assert_eq!((x.width(), x.height()), (0, 0));
            }
        }
    }
    assert_eq!(one.scans.len(), full.scans.len());
    for (a, b) in one.scans.iter().zip(&full.scans) {
        assert_eq!(a.ranges, b.ranges);
    }
}
