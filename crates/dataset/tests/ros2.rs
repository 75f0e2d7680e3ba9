//! The ROS 2 bag importer against an independent writer (bags written by the Python library
//! rosbags from the MIT CSAIL CARMEN log, `data/ros2/make_bag.py`) and the CARMEN importer
//! on the same log, plus synthetic bags (written here with the `mcap` crate) for the
//! interpolation, the tf chain, the odometry noise fit and the bad bags.

// Exact float comparisons are the point here: bit-for-bit equal datasets.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::float_cmp)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cps_dataset::ros2::msgs::{self, types};
use cps_dataset::ros2::{Ros2ImportOptions, import_ros2, list_topics};
use cps_dataset::{CarmenImportOptions, CarmenReference, Dataset, OdometryNoise, import_carmen};
use cps_spmodel::{Location, normalize_angle};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data")
}

fn options() -> Ros2ImportOptions {
    Ros2ImportOptions {
        truth_topic: Some("/ground_truth".into()),
        // the CARMEN importer's limits, to compare the datasets
        min_range: Some(0.02),
        max_range: Some(50.0),
        ..Ros2ImportOptions::default()
    }
}

/// The IPC times of the FLASER lines of a CARMEN log (the bag's stamps).
fn ipc_times(log: &Path) -> Vec<f64> {
    let text = cps_dataset::read_text(log).unwrap();
    text.lines()
        .filter(|l| l.starts_with("FLASER "))
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let n: usize = f[1].parse().unwrap();
            f[2 + n + 6].parse().unwrap()
        })
        .collect()
}

/// The two datasets are the same: steps, times, odometry, truth, laser geometry, every
/// reading's validity and value.
fn assert_same(bag: &Dataset, carmen: &Dataset, ipc: &[f64]) {
    assert_eq!(bag.steps(), carmen.steps());
    assert_eq!(bag.scans.len(), carmen.scans.len());
    // time origin: the first stamp, exactly as the log prints it
    assert_eq!(bag.manifest.time_origin, carmen.manifest.time_origin);
    let (lb, lc) = (
        bag.manifest.laser.as_ref().unwrap(),
        carmen.manifest.laser.as_ref().unwrap(),
    );
    assert_eq!(lb.beams, lc.beams);
    assert!((lb.first_angle - lc.first_angle).abs() < 1e-7, "{lb:?}");
    assert!(
        (lb.angle_increment - lc.angle_increment).abs() < 1e-9,
        "{lb:?}"
    );
    assert_eq!((lb.min_range, lb.max_range), (lc.min_range, lc.max_range));
    assert_eq!(lb.x_rs, lc.x_rs);
    assert_eq!(lb.height, lc.height);
    let mut valid = 0;
    for k in 0..bag.steps() {
        let (a, b) = (&bag.trajectory[k], &carmen.trajectory[k]);
        // the bag's times are the IPC stamps (the log's logger times are not in it)
        assert!((a.time - (ipc[k] - ipc[0])).abs() < 1e-6, "step {k}");
        assert_eq!(
            (a.odometry.x, a.odometry.y),
            (b.odometry.x, b.odometry.y),
            "step {k}"
        );
        assert!(
            normalize_angle(a.odometry.phi - b.odometry.phi).abs() < 1e-12,
            "step {k}"
        );
        match (&a.truth, &b.truth) {
            (None, None) => {}
            (Some(x), Some(y)) => {
                assert_eq!((x.x, x.y), (y.x, y.y), "step {k}");
                assert!(normalize_angle(x.phi - y.phi).abs() < 1e-12, "step {k}");
            }
            _ => panic!("step {k}: truth {:?} vs {:?}", a.truth, b.truth),
        }
        let (sa, sb) = (&bag.scans[k], &carmen.scans[k]);
        assert_eq!(sa.ranges.len(), sb.ranges.len());
        for (i, (ra, rb)) in sa.ranges.iter().zip(&sb.ranges).enumerate() {
            let (va, vb) = (lb.is_valid_range(*ra), lc.is_valid_range(*rb));
            assert_eq!(va, vb, "step {k} beam {i}: {ra} vs {rb}");
            if va {
                // bit for bit: the float32 widened through its shortest decimal
                assert_eq!(
                    ra.to_bits(),
                    rb.to_bits(),
                    "step {k} beam {i}: {ra} vs {rb}"
                );
                valid += 1;
            }
        }
    }
    assert!(valid > bag.steps() * 300, "{valid} valid readings");
}

#[test]
fn mit_csail_bag_imports_as_the_carmen_log() {
    let log = data().join("carmen/mit-csail-first200.clf.gz");
    let (carmen, _) = import_carmen(
        &log,
        &CarmenReference::JoinTable(data().join("carmen/csail-reference-poses-first200.txt")),
        &CarmenImportOptions::default(),
    )
    .unwrap();
    let (bag, stats) =
        import_ros2(&data().join("ros2/mit-csail-first200-mcap"), &options()).unwrap();
    assert_eq!(stats.scans_in_bag, 200);
    assert_eq!(stats.steps_with_truth, 30);
    assert_eq!(stats.frames, ("base_link".to_owned(), "laser".to_owned()));
    assert!(stats.ignored_topics.is_empty());
    assert_eq!(
        bag.manifest.odometry, None,
        "the bag's covariances are zero"
    );
    assert_same(&bag, &carmen, &ipc_times(&log));
    // one .mcap file, the same as its folder
    let file = data().join("ros2/mit-csail-first200-mcap/mit-csail-first200-mcap.mcap");
    let (bag2, _) = import_ros2(&file, &options()).unwrap();
    assert_eq!(bag2.trajectory, bag.trajectory);
    assert_eq!(bag2.scans, bag.scans);
    // a written and re-read dataset is the same
    let dir = tempfile::tempdir().unwrap();
    bag.write(dir.path()).unwrap();
    let back = Dataset::load(dir.path()).unwrap();
    assert_eq!(back, bag);
}

#[test]
fn default_limits_follow_the_bag() {
    let o = Ros2ImportOptions::default();
    let (ds, stats) = import_ros2(&data().join("ros2/mit-csail-first200-mcap"), &o).unwrap();
    let l = ds.manifest.laser.as_ref().unwrap();
    // range_max 81.90 (float32) is a valid reading: the dataset's bound is just above it
    assert_eq!(l.min_range, 0.0);
    assert_eq!(l.max_range, 81.9f64.next_up());
    assert!(l.is_valid_range(81.9) && !l.is_valid_range(l.max_range));
    assert!(ds.trajectory.iter().all(|s| s.truth.is_none()));
    assert_eq!(stats.ignored_topics, vec!["/ground_truth".to_owned()]);
    // the +inf no-returns are written as max_range: invalid
    let inf = ds.scans[0]
        .ranges
        .iter()
        .filter(|r| **r == l.max_range)
        .count();
    assert!(
        inf > 0
            && inf
                == ds.scans[0]
                    .ranges
                    .iter()
                    .filter(|r| !l.is_valid_range(**r))
                    .count()
    );
}

#[test]
fn lists_topics_with_counts_and_rates() {
    let t = list_topics(&data().join("ros2/mit-csail-first200-mcap")).unwrap();
    let m: BTreeMap<&str, (&str, usize)> = t
        .iter()
        .map(|t| (t.topic.as_str(), (t.type_name.as_str(), t.count)))
        .collect();
    assert_eq!(m["/scan"], (types::LASER_SCAN, 200));
    assert_eq!(m["/odom"], (types::ODOMETRY, 200));
    assert_eq!(m["/tf"], (types::TF_MESSAGE, 200));
    assert_eq!(m["/tf_static"], (types::TF_MESSAGE, 1));
    assert_eq!(m["/ground_truth"], (types::POSE_STAMPED, 30));
    let scan = t.iter().find(|t| t.topic == "/scan").unwrap();
    let ipc = ipc_times(&data().join("carmen/mit-csail-first200.clf.gz"));
    let rate = 199.0 / (ipc[199] - ipc[0]);
    assert!(
        (scan.rate() - rate).abs() < 1e-6,
        "{} vs {rate}",
        scan.rate()
    );
}

#[cfg(feature = "sqlite")]
#[test]
fn sqlite3_bag_imports_as_the_mcap_bag() {
    let (a, _) = import_ros2(&data().join("ros2/mit-csail-first200-mcap"), &options()).unwrap();
    let (b, _) = import_ros2(&data().join("ros2/mit-csail-first200-sqlite3"), &options()).unwrap();
    assert_eq!(a.trajectory, b.trajectory);
    assert_eq!(a.scans, b.scans);
    assert_eq!(a.manifest.laser, b.manifest.laser);
}

#[cfg(not(feature = "sqlite"))]
#[test]
fn sqlite3_bag_is_refused_with_the_conversion_command() {
    let e = import_ros2(&data().join("ros2/mit-csail-first200-sqlite3"), &options()).unwrap_err();
    let s = e.to_string();
    assert!(s.contains("ros2 bag convert") && s.contains(".db3"), "{s}");
    assert!(!s.contains('\n'));
}

/// The whole log: `CPS_SHARED=<shared folder> cargo test -p cps-dataset --test ros2 -- --ignored`
/// (default `../shared` next to the repository).
#[test]
#[ignore = "needs the shared data folder"]
fn full_mit_csail_bag_imports_as_the_full_carmen_log() {
    let shared = std::env::var_os("CPS_SHARED").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared"),
        PathBuf::from,
    );
    let log = shared.join("data/laser/mit-csail/mit-csail.clf");
    let (carmen, _) = import_carmen(
        &log,
        &CarmenReference::None,
        &CarmenImportOptions::default(),
    )
    .unwrap();
    let o = Ros2ImportOptions {
        truth_topic: None,
        ..options()
    };
    let t = std::time::Instant::now();
    let (bag, stats) = import_ros2(&shared.join("data/ros2/mit-csail-mcap"), &o).unwrap();
    let secs = t.elapsed().as_secs_f64();
    eprintln!(
        "{} scans in {secs:.3} s: {:.0} scans/s",
        stats.steps,
        stats.steps as f64 / secs
    );
    assert_eq!(bag.steps(), 1988);
    assert_same(&bag, &carmen, &ipc_times(&log));
    #[cfg(feature = "sqlite")]
    {
        let (b, _) = import_ros2(&shared.join("data/ros2/mit-csail-sqlite3"), &o).unwrap();
        assert_eq!(b.trajectory, bag.trajectory);
        assert_eq!(b.scans, bag.scans);
    }
}

// ---------------------------------------------------------------- synthetic bags

/// A bag written with the `mcap` crate: (topic, type, log time ns, payload).
fn write_mcap(path: &Path, messages: &[(String, String, u64, Vec<u8>)]) {
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().profile("ros2").create(f).unwrap();
    let mut channels: BTreeMap<String, u16> = BTreeMap::new();
    for (seq, (topic, ty, t, data)) in messages.iter().enumerate() {
        let id = match channels.get(topic) {
            Some(id) => *id,
            None => {
                let s = w.add_schema(ty, "ros2msg", b"# test schema").unwrap();
                let id = w.add_channel(s, topic, "cdr", &BTreeMap::new()).unwrap();
                channels.insert(topic.clone(), id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq as u32,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&header, data).unwrap();
    }
    w.finish().unwrap();
}

fn header(ns: i64, frame: &str) -> msgs::Header {
    msgs::Header {
        stamp: msgs::Time::from_nanos(ns),
        frame_id: frame.into(),
    }
}

fn pose(x: &Location) -> msgs::Pose {
    msgs::Pose {
        position: msgs::Point {
            x: x.x,
            y: x.y,
            z: 0.0,
        },
        orientation: msgs::Quaternion::from_yaw(x.phi),
    }
}

/// The robot's path: about a circle of radius 2 m at 0.5 m/s, with wiggles (so that the
/// steps differ).
fn path(t: f64) -> Location {
    let w = 0.25;
    Location::new(
        2.0 * (w * t).sin() + 0.3 * (1.3 * t).sin(),
        -2.0 * (w * t).cos() + 0.2 * (0.9 * t).sin(),
        normalize_angle(w * t + 0.4 * (0.5 * t).sin()),
    )
}

const T0: i64 = 1_700_000_000_123_456_789;

struct Synthetic {
    messages: Vec<(String, String, u64, Vec<u8>)>,
}

impl Synthetic {
    fn push<T: serde::Serialize>(&mut self, topic: &str, ty: &str, ns: i64, m: &T) {
        self.messages
            .push((topic.into(), ty.into(), ns as u64, msgs::encode(m).unwrap()));
    }

    fn sort(&mut self) {
        self.messages.sort_by_key(|m| m.2);
    }
}

fn odom_msg(ns: i64, x: &Location, cov: [f64; 36]) -> msgs::Odometry {
    msgs::Odometry {
        header: header(ns, "odom"),
        child_frame_id: "base_footprint".into(),
        pose: msgs::PoseWithCovariance {
            pose: pose(x),
            covariance: msgs::Covariance(cov),
        },
        twist: msgs::TwistWithCovariance::default(),
    }
}

fn scan_msg(ns: i64, ranges: Vec<f32>) -> msgs::LaserScan {
    msgs::LaserScan {
        header: header(ns, "laser_upside_down"),
        angle_min: -1.0,
        angle_max: 1.0,
        angle_increment: 0.5,
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: 0.1,
        range_max: 20.0,
        ranges,
        intensities: vec![],
    }
}

fn tf(parent: &str, child: &str, x: f64, y: f64, z: f64, q: msgs::Quaternion) -> msgs::TfMessage {
    msgs::TfMessage {
        transforms: vec![msgs::TransformStamped {
            header: header(T0, parent),
            child_frame_id: child.into(),
            transform: msgs::Transform {
                translation: msgs::Point { x, y, z },
                rotation: q,
            },
        }],
    }
}

/// Odometry at 50 Hz, scans at 10 Hz between odometry stamps, truth (Odometry type) at
/// 100 Hz, a laser mounted upside down 0.2 m ahead and 0.3 m up, rotated by 0.1 rad, under
/// `base_link`, itself 0.05 m above `base_footprint` (the odometry's child).
fn synthetic(noise: Option<&OdometryNoise>) -> Synthetic {
    let mut b = Synthetic { messages: vec![] };
    let roll_pi = msgs::Quaternion {
        x: (0.05f64).cos(),
        y: (0.05f64).sin(),
        z: 0.0,
        w: 0.0,
    }; // roll π then yaw 0.1: q = (cos(0.05)·x̂ + sin(0.05)·ŷ) rotation of π
    b.push(
        "/tf_static",
        types::TF_MESSAGE,
        T0,
        &tf(
            "base_footprint",
            "base_link",
            0.0,
            0.0,
            0.05,
            msgs::Quaternion::default(),
        ),
    );
    b.push(
        "/tf_static",
        types::TF_MESSAGE,
        T0,
        &tf("base_link", "laser_upside_down", 0.2, 0.0, 0.25, roll_pi),
    );
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    // odometry at 50 Hz; with a noise model at the scans' stamps (10 Hz)
    let (n, period, offset) = if noise.is_some() {
        (96, 100_000_000, 57_000_000)
    } else {
        (501, 20_000_000, 0)
    };
    let mut prev = path(offset as f64 * 1e-9);
    for i in 0..n {
        let ns = T0 + offset + i64::from(i) * period;
        let t = (ns - T0) as f64 * 1e-9;
        let x = path(t);
        if let Some(n) = noise {
            let u = prev.inverse().compose(&x);
            let j1 = nalgebra::Matrix3::new(
                1.0,
                0.0,
                -(x.y - prev.y),
                0.0,
                1.0,
                x.x - prev.x,
                0.0,
                0.0,
                1.0,
            );
            let (s, c) = x.phi.sin_cos();
            let r = nalgebra::Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
            if i > 0 {
                cov = j1 * cov * j1.transpose() + r * n.covariance(&u) * r.transpose();
            }
        }
        let mut c36 = [0.0; 36];
        for (a, ia) in [0usize, 1, 5].iter().enumerate() {
            for (bb, ib) in [0usize, 1, 5].iter().enumerate() {
                c36[6 * ia + ib] = cov[(a, bb)];
            }
        }
        b.push("/odom", types::ODOMETRY, ns, &odom_msg(ns, &x, c36));
        prev = x;
    }
    for i in 0..1000 {
        let ns = T0 + i64::from(i) * 10_000_000 + 1_000_000;
        let t = (ns - T0) as f64 * 1e-9;
        let m = msgs::Odometry {
            header: header(ns, "world"),
            child_frame_id: "base_footprint".into(),
            ..odom_msg(
                ns,
                &Location::new(path(t).x + 10.0, path(t).y, path(t).phi),
                [0.0; 36],
            )
        };
        b.push("/truth", types::ODOMETRY, ns, &m);
    }
    for i in 0..95 {
        // between odometry stamps: 7 ms after one
        let ns = T0 + 50_000_000 + i64::from(i) * 100_000_000 + 7_000_000;
        b.push(
            "/scan",
            types::LASER_SCAN,
            ns,
            &scan_msg(ns, vec![1.0, 2.0, f32::INFINITY, 4.0, 0.05]),
        );
    }
    b.push(
        "/camera/image_raw",
        "sensor_msgs/msg/Image",
        T0,
        &msgs::Header::default(),
    );
    b.sort();
    b
}

fn synthetic_options() -> Ros2ImportOptions {
    Ros2ImportOptions {
        truth_topic: Some("/truth".into()),
        base_frame: Some("base_link".into()),
        max_odometry_gap: 0.05,
        max_truth_gap: 0.05,
        ..Ros2ImportOptions::default()
    }
}

#[test]
fn synthetic_bag_interpolates_and_follows_the_tf_chain() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("synthetic.mcap");
    write_mcap(&p, &synthetic(None).messages);
    let (ds, stats) = import_ros2(&p, &synthetic_options()).unwrap();
    assert_eq!(stats.steps, 95);
    assert_eq!(stats.steps_with_truth, 95);
    assert_eq!(stats.ignored_topics, vec!["/camera/image_raw".to_owned()]);
    assert_eq!(
        ds.manifest.time_origin,
        "1700000000.180456789".parse::<f64>().ok()
    );
    let l = ds.manifest.laser.as_ref().unwrap();
    // upside down: beams mirrored and reversed, first at −1 rad
    assert_eq!(l.beams, 5);
    assert!((l.first_angle + 1.0).abs() < 1e-12 && (l.angle_increment - 0.5).abs() < 1e-12);
    assert!((l.x_rs.x - 0.2).abs() < 1e-12 && l.x_rs.y.abs() < 1e-12);
    assert!((l.x_rs.phi - 0.1).abs() < 1e-9, "{:?}", l.x_rs);
    assert!((l.height - 0.25).abs() < 1e-12);
    // ranges reversed: [0.05 (too near), 4, inf, 2, 1]
    let r = &ds.scans[0].ranges;
    assert_eq!(r[1..], [4.0, l.max_range, 2.0, 1.0]);
    assert!(!l.is_valid_range(r[0]) && !l.is_valid_range(r[2]));
    for (k, s) in ds.trajectory.iter().enumerate() {
        let t = 0.057 + 0.1 * k as f64;
        assert!((s.time - 0.1 * k as f64).abs() < 1e-9);
        // odometry: the circle, linearly interpolated over 20 ms (chord error < 0.1 mm)
        let x = path(t);
        assert!(
            s.odometry.distance(&x) < 1e-4,
            "step {k}: {:?} vs {x:?}",
            s.odometry
        );
        assert!(normalize_angle(s.odometry.phi - x.phi).abs() < 1e-4);
        let g = s.truth.unwrap();
        assert!((g.x - x.x - 10.0).abs() < 1e-4 && (g.y - x.y).abs() < 1e-4);
    }
    // a scan before the odometry starts and one in a gap are skipped
    let mut b = synthetic(None);
    b.push(
        "/scan",
        types::LASER_SCAN,
        T0 - 1,
        &scan_msg(T0 - 1, vec![1.0; 5]),
    );
    b.messages
        .retain(|m| !(m.0 == "/odom" && [28, 29].contains(&((m.2 as i64 - T0) / 20_000_000))));
    b.sort();
    write_mcap(&p, &b.messages);
    let (_, stats) = import_ros2(&p, &synthetic_options()).unwrap();
    assert_eq!(
        (stats.steps, stats.scans_without_odometry),
        (94, 2),
        "{stats:?}"
    );
}

#[test]
fn odometry_noise_is_fitted_to_the_pose_covariances() {
    let noise = OdometryNoise {
        translation_per_metre: 0.05,
        translation_floor: 0.001,
        translation_per_radian: 0.0,
        rotation_per_radian: 0.03,
        rotation_per_metre: 0.02,
        rotation_floor: 0.002,
    };
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("noise.mcap");
    write_mcap(&p, &synthetic(Some(&noise)).messages);
    let o = Ros2ImportOptions {
        base_frame: None,
        ..synthetic_options()
    };
    let (ds, stats) = import_ros2(&p, &o).unwrap();
    let fit = ds.manifest.odometry.clone().expect("a fitted model");
    assert!(stats.odometry_noise.unwrap().contains("pose covariance"));
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-3 * b + 1e-6;
    for (a, b) in [
        (fit.translation_per_metre, noise.translation_per_metre),
        (fit.translation_floor, noise.translation_floor),
        (fit.translation_per_radian, noise.translation_per_radian),
        (fit.rotation_per_radian, noise.rotation_per_radian),
        (fit.rotation_per_metre, noise.rotation_per_metre),
        (fit.rotation_floor, noise.rotation_floor),
    ] {
        assert!(close(a, b), "{fit:?}");
    }
    // base_footprint is the robot frame: the laser 0.05 + 0.25 m above it
    assert!((ds.manifest.laser.as_ref().unwrap().height - 0.3).abs() < 1e-12);
}

// ---------------------------------------------------------------- bad bags

fn import_err(messages: &[(String, String, u64, Vec<u8>)], o: &Ros2ImportOptions) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.mcap");
    write_mcap(&p, messages);
    let e = import_ros2(&p, o).unwrap_err().to_string();
    assert!(!e.contains('\n'), "{e}");
    assert!(e.contains("bad.mcap"), "{e}");
    e
}

#[test]
fn bad_bags_give_one_clear_line() {
    let o = synthetic_options();
    // an unknown message type on the scan topic
    let mut b = synthetic(None);
    for m in &mut b.messages {
        if m.0 == "/scan" {
            m.1 = "sensor_msgs/msg/PointCloud2".into();
        }
    }
    let e = import_err(&b.messages, &o);
    assert!(
        e.contains("PointCloud2") && e.contains("expected sensor_msgs/msg/LaserScan"),
        "{e}"
    );
    // a payload that does not decode as its type
    let mut b = synthetic(None);
    let k = b.messages.iter().position(|m| m.0 == "/odom").unwrap();
    b.messages[k].3.truncate(40);
    let e = import_err(&b.messages, &o);
    assert!(
        e.contains("does not decode as nav_msgs/msg/Odometry"),
        "{e}"
    );
    // missing tf
    let mut b = synthetic(None);
    b.messages.retain(|m| m.0 != "/tf_static");
    let e = import_err(&b.messages, &o);
    assert!(
        e.contains("missing tf") && e.contains("laser_upside_down"),
        "{e}"
    );
    // non-monotonic stamps: a scan stamped before the previous one
    let mut b = synthetic(None);
    let k = b.messages.iter().rposition(|m| m.0 == "/scan").unwrap();
    let ns = b.messages[k].2 as i64;
    b.messages[k].3 = msgs::encode(&scan_msg(ns - 200_000_000, vec![1.0; 5])).unwrap();
    let e = import_err(&b.messages, &o);
    assert!(
        e.contains("non-monotonic") && e.contains("/scan message 94"),
        "{e}"
    );
    // no messages on the scan topic
    let e = import_err(
        &synthetic(None).messages,
        &Ros2ImportOptions {
            scan_topic: "/base_scan".into(),
            ..synthetic_options()
        },
    );
    assert!(e.contains("/base_scan") && e.contains("/scan (95)"), "{e}");
    // a tilted laser
    let mut b = synthetic(None);
    b.messages.retain(|m| m.0 != "/tf_static");
    let q = msgs::Quaternion {
        x: 0.0,
        y: (0.1f64).sin(),
        z: 0.0,
        w: (0.1f64).cos(),
    };
    b.push(
        "/tf_static",
        types::TF_MESSAGE,
        T0,
        &tf(
            "base_footprint",
            "base_link",
            0.0,
            0.0,
            0.0,
            msgs::Quaternion::default(),
        ),
    );
    b.push(
        "/tf_static",
        types::TF_MESSAGE,
        T0,
        &tf("base_link", "laser_upside_down", 0.0, 0.0, 0.0, q),
    );
    let e = import_err(&b.messages, &o);
    assert!(e.contains("tilted"), "{e}");
}

#[test]
fn truncated_and_foreign_files_are_refused() {
    let src = data().join("ros2/mit-csail-first200-mcap/mit-csail-first200-mcap.mcap");
    let bytes = std::fs::read(&src).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for cut in [bytes.len() / 2, bytes.len() - 10, 30, 5] {
        let p = dir.path().join("cut.mcap");
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let e = import_ros2(&p, &options()).unwrap_err().to_string();
        assert!(e.contains("cut.mcap") && !e.contains('\n'), "{e}");
        assert!(
            e.contains("cut short") || e.contains("not a valid MCAP"),
            "cut {cut}: {e}"
        );
        assert!(list_topics(&p).is_err());
    }
    let p = dir.path().join("scan.txt");
    std::fs::write(&p, "FLASER").unwrap();
    assert!(
        import_ros2(&p, &options())
            .unwrap_err()
            .to_string()
            .contains("not a ROS 2 bag")
    );
    let e = import_ros2(dir.path(), &options()).unwrap_err().to_string();
    assert!(e.contains("metadata.yaml"), "{e}");
    let e = import_ros2(&dir.path().join("nothing"), &options())
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing"), "{e}");
}
