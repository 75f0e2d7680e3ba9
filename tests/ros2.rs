//! `cps import ros2` and the MCAP export of runs (`--mcap`), end to end with the built
//! binary: the MIT CSAIL bag of `data/ros2/` (written by rosbags), bad bags, and a laser
//! run's recording read back with the mcap crate.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cps_dataset::Dataset;
use cps_dataset::ros2::msgs::{self, types};

const BIN: &str = env!("CARGO_BIN_EXE_cps");

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data")
}

fn mit_bag() -> PathBuf {
    data().join("ros2/mit-csail-first200-mcap")
}

fn cps(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn import_ros2_lists_and_imports_the_mit_bag() {
    let o = cps(&["import", "ros2", "--bag", s(&mit_bag()), "--list"]);
    assert!(o.status.success(), "{o:?}");
    let out = String::from_utf8_lossy(&o.stdout);
    for t in [
        "/scan",
        "sensor_msgs/msg/LaserScan",
        "/tf_static",
        "/ground_truth",
    ] {
        assert!(out.contains(t), "{out}");
    }
    assert!(
        out.lines()
            .any(|l| l.starts_with("/scan") && l.contains(" 200 ")),
        "{out}"
    );
    let dir = tempfile::tempdir().unwrap();
    let ds_dir = dir.path().join("ds");
    let o = cps(&[
        "import",
        "ros2",
        "--bag",
        s(&mit_bag()),
        "--truth-topic",
        "/ground_truth",
        "--out",
        s(&ds_dir),
    ]);
    assert!(o.status.success(), "{o:?}");
    let ds = Dataset::load(&ds_dir).unwrap();
    assert_eq!(ds.steps(), 200);
    assert_eq!(
        ds.trajectory.iter().filter(|s| s.truth.is_some()).count(),
        30
    );
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ds_dir.join("import.json")).unwrap())
            .unwrap();
    assert_eq!(record["importer"], "ros2");
    assert_eq!(record["stats"]["scans_in_bag"], 200);
}

/// A bag of `(topic, type, stamp ns, payload)` written with the mcap crate.
fn write_bag(path: &Path, messages: &[(&str, &str, i64, Vec<u8>)]) {
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().profile("ros2").create(f).unwrap();
    let mut ids: BTreeMap<String, u16> = BTreeMap::new();
    for (i, (topic, ty, ns, data)) in messages.iter().enumerate() {
        let id = match ids.get(*topic) {
            Some(id) => *id,
            None => {
                let sch = w.add_schema(ty, "ros2msg", b"").unwrap();
                let id = w.add_channel(sch, topic, "cdr", &BTreeMap::new()).unwrap();
                ids.insert((*topic).to_owned(), id);
                id
            }
        };
        let h = mcap::records::MessageHeader {
            channel_id: id,
            sequence: i as u32,
            log_time: *ns as u64,
            publish_time: *ns as u64,
        };
        w.write_to_known_channel(&h, data).unwrap();
    }
    w.finish().unwrap();
}

fn header(ns: i64, frame: &str) -> msgs::Header {
    msgs::Header {
        stamp: msgs::Time::from_nanos(ns),
        frame_id: frame.into(),
    }
}

/// A small good bag: 20 scans and odometry at 10 Hz, the laser 0.1 m ahead; `edit` changes it.
fn small_bag(
    edit: impl Fn(&mut Vec<(&'static str, &'static str, i64, Vec<u8>)>),
) -> Vec<(&'static str, &'static str, i64, Vec<u8>)> {
    let t0 = 1_600_000_000_000_000_000i64;
    let mut m = Vec::new();
    let tf = msgs::TfMessage {
        transforms: vec![msgs::TransformStamped {
            header: header(t0, "base_link"),
            child_frame_id: "laser".into(),
            transform: msgs::Transform {
                translation: msgs::Point {
                    x: 0.1,
                    y: 0.0,
                    z: 0.2,
                },
                rotation: msgs::Quaternion::default(),
            },
        }],
    };
    m.push((
        "/tf_static",
        types::TF_MESSAGE,
        t0,
        msgs::encode(&tf).unwrap(),
    ));
    for k in 0..20i64 {
        let ns = t0 + k * 100_000_000;
        let odom = msgs::Odometry {
            header: header(ns, "odom"),
            child_frame_id: "base_link".into(),
            pose: msgs::PoseWithCovariance {
                pose: msgs::Pose {
                    position: msgs::Point {
                        x: 0.05 * k as f64,
                        y: 0.0,
                        z: 0.0,
                    },
                    orientation: msgs::Quaternion::default(),
                },
                covariance: msgs::Covariance::default(),
            },
            twist: msgs::TwistWithCovariance::default(),
        };
        m.push(("/odom", types::ODOMETRY, ns, msgs::encode(&odom).unwrap()));
        let scan = msgs::LaserScan {
            header: header(ns, "laser"),
            angle_min: -1.5,
            angle_max: 1.5,
            angle_increment: 0.5,
            range_min: 0.1,
            range_max: 10.0,
            ranges: vec![2.0; 7],
            ..msgs::LaserScan::default()
        };
        m.push(("/scan", types::LASER_SCAN, ns, msgs::encode(&scan).unwrap()));
    }
    edit(&mut m);
    m
}

#[test]
fn bad_bags_exit_2_with_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let mut cases: Vec<(String, PathBuf, &str)> = Vec::new();
    let mut bag = |name: &str, m: Vec<(&str, &str, i64, Vec<u8>)>, want: &'static str| {
        let p = dir.path().join(format!("{name}.mcap"));
        write_bag(&p, &m);
        cases.push((name.to_owned(), p, want));
    };
    // the good bag imports
    bag("good", small_bag(|_| {}), "");
    bag(
        "unknown-type",
        small_bag(|m| {
            for x in m.iter_mut().filter(|x| x.0 == "/scan") {
                x.1 = "sensor_msgs/msg/MultiEchoLaserScan";
            }
        }),
        "expected sensor_msgs/msg/LaserScan",
    );
    bag(
        "missing-tf",
        small_bag(|m| m.retain(|x| x.0 != "/tf_static")),
        "missing tf",
    );
    bag(
        "non-monotonic",
        small_bag(|m| {
            let k = m.iter().rposition(|x| x.0 == "/odom").unwrap();
            let mut o: msgs::Odometry = msgs::decode(&m[k].3).unwrap();
            o.header.stamp = msgs::Time::from_nanos(o.header.stamp.nanos() - 500_000_000);
            m[k].3 = msgs::encode(&o).unwrap();
        }),
        "non-monotonic",
    );
    bag(
        "undecodable",
        small_bag(|m| {
            let k = m.iter().position(|x| x.0 == "/scan").unwrap();
            m[k].3.truncate(30);
        }),
        "does not decode",
    );
    // a truncated file
    let good = std::fs::read(&cases[0].1).unwrap();
    let cut = dir.path().join("truncated.mcap");
    std::fs::write(&cut, &good[..good.len() * 2 / 3]).unwrap();
    cases.push(("truncated".into(), cut, "cut short"));
    #[cfg(not(feature = "sqlite"))]
    cases.push((
        "sqlite3".into(),
        data().join("ros2/mit-csail-first200-sqlite3"),
        "ros2 bag convert",
    ));
    for (name, path, want) in &cases {
        let out = dir.path().join(format!("out-{name}"));
        let o = cps(&["import", "ros2", "--bag", s(path), "--out", s(&out)]);
        if want.is_empty() {
            assert!(o.status.success(), "{name}: {o:?}");
            continue;
        }
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {stderr}");
        let lines: Vec<&str> = stderr.trim_end().lines().collect();
        assert_eq!(lines.len(), 1, "{name}: {stderr}");
        assert!(lines[0].contains(want), "{name}: {stderr}");
        let file = path.file_name().unwrap().to_str().unwrap();
        assert!(lines[0].contains(file), "{name}: {stderr}");
        assert!(!out.exists(), "{name}: output written");
    }
}

#[cfg(feature = "mcap-export")]
/// Messages per topic a run of `n` steps records (see `cps::export::mcap`).
fn expected_counts(ds: &Dataset) -> BTreeMap<String, usize> {
    let n = ds.steps();
    let stride = cps::export::stride(n);
    let snap = |k: usize| k.is_multiple_of(stride) || k + 1 == n;
    let snaps = (0..n).filter(|&k| snap(k)).count();
    let first_truth = ds.trajectory.iter().position(|s| s.truth.is_some());
    let truth_paths = (0..n)
        .filter(|&k| snap(k) && first_truth.is_some_and(|f| k >= f))
        .count();
    let truths = ds.trajectory.iter().filter(|s| s.truth.is_some()).count();
    let mut m = BTreeMap::new();
    for (t, c) in [
        ("/tf", n),
        ("/laser_ekf/pose", n),
        ("/laser_ekf/path", snaps),
        ("/laser_ekf/ellipse", n),
        ("/laser_ekf/scan", ds.scans.len()),
        ("/laser_ekf/map", snaps),
        ("/odometry/pose", n),
        ("/odometry/path", snaps),
        ("/truth/pose", truths),
        ("/truth/path", truth_paths),
    ] {
        if c > 0 {
            m.insert(t.to_owned(), c);
        }
    }
    m
}

#[cfg(feature = "mcap-export")]
#[test]
fn laser_run_is_recorded_as_a_valid_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let ds_dir = dir.path().join("ds");
    let o = cps(&[
        "import",
        "ros2",
        "--bag",
        s(&mit_bag()),
        "--truth-topic",
        "/ground_truth",
        "--min-range",
        "0.02",
        "--max-range",
        "50",
        "--out",
        s(&ds_dir),
    ]);
    assert!(o.status.success(), "{o:?}");
    let rec = dir.path().join("run.mcap");
    let o = cps(&[
        "laser-ekf",
        "--dataset",
        s(&ds_dir),
        "--mcap",
        s(&rec),
        "--out",
        s(&dir.path().join("out")),
    ]);
    assert!(o.status.success(), "{o:?}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("recording"));
    let channels = cps::export::mcap::read_back(&rec).unwrap();
    let ds = Dataset::load(&ds_dir).unwrap();
    let counts: BTreeMap<String, usize> = channels
        .iter()
        .map(|(t, c)| (t.clone(), c.messages))
        .collect();
    assert_eq!(counts, expected_counts(&ds));
    assert_eq!(channels["/laser_ekf/scan"].schema, "foxglove.LaserScan");
    assert_eq!(channels["/tf"].schema, "foxglove.FrameTransforms");
    assert_eq!(channels["/laser_ekf/map"].schema, "foxglove.SceneUpdate");
    // a directory is not a recording: exit 2 before the run
    let o = cps(&[
        "laser-ekf",
        "--dataset",
        s(&ds_dir),
        "--mcap",
        s(dir.path()),
        "--out",
        s(&dir.path().join("out2")),
    ]);
    assert_eq!(o.status.code(), Some(2), "{o:?}");
}

#[cfg(feature = "mcap-export")]
#[test]
fn run_all_records_both_experiments() {
    let (dir, ds) = super::e2e::dataset();
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("run.mcap");
    let o = cps(&[
        "run-all",
        "--dataset",
        s(dir),
        "--mcap",
        s(&rec),
        "--out",
        s(&tmp.path().join("out")),
    ]);
    assert!(o.status.success(), "{o:?}");
    let channels = cps::export::mcap::read_back(&rec).unwrap();
    let mut want = expected_counts(ds);
    let n = ds.steps();
    let snaps = want["/laser_ekf/path"];
    for (t, c) in [
        ("/monocular_eif/pose", n),
        ("/monocular_eif/path", snaps),
        ("/monocular_eif/ellipse", n),
        ("/monocular_eif/rays", n),
        ("/map/prior", 1),
    ] {
        want.insert(t.to_owned(), c);
    }
    let counts: BTreeMap<String, usize> = channels
        .iter()
        .map(|(t, c)| (t.clone(), c.messages))
        .collect();
    assert_eq!(counts, want);
    assert_eq!(
        channels["/monocular_eif/rays"].schema,
        "foxglove.SceneUpdate"
    );
}
