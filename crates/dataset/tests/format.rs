//! Round trip and validation of dataset format v1 through the public API.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::fs;
use std::path::Path;

use cps_dataset::*;
use cps_spmodel::Location;
use proptest::prelude::*;

fn camera(name: &str) -> CameraSensor {
    CameraSensor {
        name: name.to_owned(),
        width: 512,
        height: 512,
        pixel_format: "gray8".to_owned(),
        model: TsaiCamera {
            rotation: [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]],
            translation: [0.1, 1.2, -0.05],
            f: 6.1,
            kappa1: 2.5e-3,
            cx: 256.3,
            cy: 255.1,
            sx: 1.0021,
            dx: 0.0116,
            dy: 0.0116,
        },
        pixel_sigma: 0.5,
    }
}

/// A dataset using every part of the format.
fn full_dataset(steps: usize) -> Dataset {
    let mut m = Manifest::new(
        "full",
        Source {
            kind: SourceKind::Simulated,
            origin: "test".to_owned(),
            seed: Some(42),
            inputs: vec!["data/scenarios/cps-lab.toml".to_owned()],
        },
    );
    m.description = "every file".to_owned();
    m.time_origin = Some(1_248_444_175.103);
    m.odometry = Some(OdometryNoise {
        translation_per_metre: 0.02,
        translation_floor: 0.001,
        translation_per_radian: 0.002,
        rotation_per_radian: 0.03,
        rotation_per_metre: 0.01,
        rotation_floor: 0.0005,
    });
    m.ground_truth = Some(GroundTruth {
        source: "exact".to_owned(),
        sigma_xy: 0.0,
        sigma_phi: 0.0,
    });
    m.laser = Some(LaserSensor {
        model: "SICK LMS-200".to_owned(),
        x_rs: Location::new(0.2, 0.0, 0.0),
        height: 0.4,
        beams: 361,
        first_angle: -std::f64::consts::FRAC_PI_2,
        angle_increment: std::f64::consts::PI / 360.0,
        min_range: 0.05,
        max_range: 30.0,
        range_sigma: 0.01,
        angle_sigma: 0.0005,
    });
    m.cameras = vec![camera("left"), camera("central"), camera("right")];
    m.landmark_sensor = Some(RangeBearingSensor {
        model: "test".to_owned(),
        x_rs: Location::identity(),
        range_sigma: 0.05,
        bearing_sigma: 0.02,
    });
    let mut ds = Dataset::new(m);
    ds.map.vertical_edges = (0..10)
        .map(|i| VerticalEdge {
            id: i,
            kind: [
                EdgeKind::ConcaveCorner,
                EdgeKind::ConvexCorner,
                EdgeKind::DoorFrame,
                EdgeKind::Landmark,
            ][i as usize % 4],
            position: [f64::from(i) * 0.731, -1.0 / (f64::from(i) + 3.0)],
            covariance: [[1e-6, 2e-7], [2e-7, 1.5e-6]],
            true_position: (i % 2 == 0).then_some([f64::from(i) * 0.73, 0.1]),
            barcode: (i == 3).then_some(41),
        })
        .collect();
    ds.map.walls = (0..4)
        .map(|i| Wall {
            id: i,
            start: [0.0, f64::from(i)],
            end: [5.0, f64::from(i) + 0.1],
            covariance: [[1e-6, 0.0], [0.0, 1e-8]],
        })
        .collect();
    for k in 0..steps {
        let t = k as f64 * 0.5;
        let x = Location::new(0.1 * t, 0.01 * t * t, 0.3 * t.sin());
        ds.push_step(Step {
            time: t,
            nominal: (k % 3 != 0).then_some(x),
            odometry: Location::new(x.x * 1.01, x.y, x.phi + 0.001),
            truth: (k % 5 != 1).then_some(x),
        });
        ds.scans.push(ScanRecord {
            step: k,
            time: t + 0.01,
            ranges: (0..361)
                .map(|i| 1.0 + (i as f64 * 0.37 + t).sin().abs() * 7.3)
                .collect(),
            intensities: (k == 2).then(|| vec![1.0; 361]),
        });
        for cam in ["left", "central", "right"] {
            ds.images.push(ImageRecord {
                step: k,
                camera: cam.to_owned(),
                path: ImageRecord::conventional_path(cam, k),
            });
        }
        if k % 2 == 0 {
            ds.landmarks.push(RangeBearing {
                step: k,
                time: t,
                landmark: 3,
                barcode: Some(41),
                range: 2.5,
                bearing: -0.1,
            });
            ds.landmarks.push(RangeBearing {
                step: k,
                time: t + 0.001,
                landmark: 5,
                barcode: None,
                range: 4.25,
                bearing: 1.1,
            });
        }
    }
    ds.calibration = vec![
        CalibrationImage {
            camera: "central".to_owned(),
            path: "calibration/central-0.png".to_owned(),
            pattern: CalibrationPattern::SquareGrid {
                rows: 7,
                cols: 7,
                square: 0.02,
                pitch: 0.04,
            },
            x_rp: Pose3::identity(),
            points: vec![[1.0, 0.1, 0.9], [1.0, 0.14, 0.9]],
            laser_ranges: None,
        },
        CalibrationImage {
            camera: "left".to_owned(),
            path: "calibration/left-target.png".to_owned(),
            pattern: CalibrationPattern::LaserCameraTarget {
                width: 1.0,
                height: 1.5,
                stripe_width: 0.1,
            },
            x_rp: Pose3 {
                rotation: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
                translation: [2.0, 0.0, 0.0],
            },
            points: vec![],
            laser_ranges: Some(vec![2.0; 361]),
        },
    ];
    ds
}

/// Writes `ds` and empty placeholder image files.
fn write_with_images(ds: &Dataset, dir: &Path) {
    ds.write(dir).unwrap();
    for p in ds
        .images
        .iter()
        .map(|r| &r.path)
        .chain(ds.calibration.iter().map(|c| &c.path))
    {
        write_file_atomic(&Dataset::resolve(dir, p), b"png").unwrap();
    }
}

#[test]
fn full_round_trip_is_exact() {
    let ds = full_dataset(12);
    ds.validate().unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_with_images(&ds, dir.path());
    let back = Dataset::load(dir.path()).unwrap();
    assert_eq!(back, ds);
    assert_eq!(back.landmarks_at(4).len(), 2);
    assert_eq!(back.landmarks_at(5).len(), 0);
    assert_eq!(back.images_at(7).len(), 3);
    assert_eq!(back.image(7, "right"), Some("images/right/0007.png"));
    assert_eq!(back.scan(11).unwrap().ranges.len(), 361);
}

#[test]
fn writing_is_deterministic_and_rewrites_identically() {
    let ds = full_dataset(5);
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    write_with_images(&ds, a.path());
    Dataset::load(a.path()).unwrap().write(b.path()).unwrap();
    for f in [
        MANIFEST_FILE,
        MAP_FILE,
        TRAJECTORY_FILE,
        LASER_FILE,
        IMAGES_FILE,
        CALIBRATION_FILE,
        LANDMARKS_FILE,
    ] {
        assert_eq!(
            fs::read(a.path().join(f)).unwrap(),
            fs::read(b.path().join(f)).unwrap(),
            "{f}"
        );
    }
    // No temporary files are left behind.
    let leftovers: Vec<_> = fs::read_dir(b.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn compressed_laser_round_trip() {
    let ds = full_dataset(6);
    let dir = tempfile::tempdir().unwrap();
    ds.write_with(
        dir.path(),
        &WriteOptions {
            compress_laser: true,
        },
    )
    .unwrap();
    for p in ds
        .images
        .iter()
        .map(|r| &r.path)
        .chain(ds.calibration.iter().map(|c| &c.path))
    {
        write_file_atomic(&Dataset::resolve(dir.path(), p), b"png").unwrap();
    }
    assert!(dir.path().join("laser.jsonl.gz").is_file());
    assert!(!dir.path().join("laser.jsonl").exists());
    assert_eq!(Dataset::load(dir.path()).unwrap(), ds);
}

fn written(steps: usize) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    write_with_images(&full_dataset(steps), dir.path());
    dir
}

fn edit(dir: &Path, file: &str, f: impl FnOnce(String) -> String) {
    let p = dir.join(file);
    let s = fs::read_to_string(&p).unwrap();
    fs::write(&p, f(s)).unwrap();
}

#[test]
fn missing_files_are_named() {
    for f in [
        MANIFEST_FILE,
        MAP_FILE,
        TRAJECTORY_FILE,
        LASER_FILE,
        IMAGES_FILE,
        LANDMARKS_FILE,
    ] {
        let dir = written(3);
        fs::remove_file(dir.path().join(f)).unwrap();
        match Dataset::load(dir.path()) {
            Err(DatasetError::MissingFile { path }) => assert!(path.ends_with(f), "{path:?}"),
            other => panic!("{f}: {other:?}"),
        }
    }
    let dir = written(3);
    fs::remove_file(dir.path().join("images/central/0002.png")).unwrap();
    match Dataset::load(dir.path()) {
        Err(DatasetError::MissingFile { path }) => {
            assert!(path.ends_with("images/central/0002.png"));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn unknown_version_is_refused() {
    let dir = written(3);
    edit(dir.path(), MANIFEST_FILE, |s| {
        s.replace("\"version\": 1", "\"version\": 2")
    });
    let e = Dataset::load(dir.path()).unwrap_err();
    assert!(matches!(e, DatasetError::UnknownVersion { .. }), "{e}");
    assert!(e.to_string().contains("cps-dataset/2"), "{e}");
}

#[test]
fn step_count_mismatches_are_found() {
    let dir = written(4);
    edit(dir.path(), MANIFEST_FILE, |s| {
        s.replace("\"steps\": 4", "\"steps\": 5")
    });
    match Dataset::load(dir.path()).unwrap_err() {
        DatasetError::StepCount {
            path,
            expected: 5,
            found: 4,
        } => {
            assert!(path.ends_with(TRAJECTORY_FILE));
        }
        e => panic!("{e}"),
    }
    let dir = written(4);
    edit(dir.path(), LASER_FILE, |s| {
        let mut lines: Vec<&str> = s.lines().collect();
        lines.pop();
        lines.join("\n") + "\n"
    });
    match Dataset::load(dir.path()).unwrap_err() {
        DatasetError::StepCount {
            path,
            expected: 4,
            found: 3,
        } => {
            assert!(path.ends_with(LASER_FILE));
        }
        e => panic!("{e}"),
    }
}

#[test]
fn non_finite_numbers_are_located() {
    let dir = written(4);
    // Line 4 of trajectory.csv is step 2; its odometric x becomes NaN.
    edit(dir.path(), TRAJECTORY_FILE, |s| {
        let mut lines: Vec<String> = s.lines().map(str::to_owned).collect();
        let mut f: Vec<String> = lines[3].split(',').map(str::to_owned).collect();
        f[5] = "NaN".to_owned();
        lines[3] = f.join(",");
        lines.join("\n") + "\n"
    });
    let e = Dataset::load(dir.path()).unwrap_err();
    match &e {
        DatasetError::NonFinite { path, at, field } => {
            assert!(path.ends_with(TRAJECTORY_FILE));
            assert_eq!(at, "line 4");
            assert_eq!(field, "odometry_x");
        }
        e => panic!("{e}"),
    }
    assert!(e.to_string().contains("trajectory.csv: line 4"), "{e}");

    let dir = written(4);
    edit(dir.path(), LANDMARKS_FILE, |s| s.replacen("2.5", "inf", 1));
    assert!(matches!(
        Dataset::load(dir.path()).unwrap_err(),
        DatasetError::NonFinite { ref field, .. } if field == "range"
    ));

    // In memory, before writing: JSON cannot hold NaN, so writing refuses it.
    let mut ds = full_dataset(3);
    ds.scans[1].ranges[17] = f64::NAN;
    let dir = tempfile::tempdir().unwrap();
    match ds.write(dir.path()).unwrap_err() {
        DatasetError::NonFinite { at, field, .. } => {
            assert_eq!(at, "line 2");
            assert_eq!(field, "ranges[17]");
        }
        e => panic!("{e}"),
    }
    assert!(!dir.path().join(MANIFEST_FILE).exists());
}

#[test]
fn parse_errors_name_the_line() {
    let dir = written(4);
    edit(dir.path(), LASER_FILE, |s| {
        let mut lines: Vec<String> = s.lines().map(str::to_owned).collect();
        lines[2] = lines[2].replacen(',', ";", 1);
        lines.join("\n") + "\n"
    });
    match Dataset::load(dir.path()).unwrap_err() {
        DatasetError::Parse { path, line, .. } => {
            assert!(path.ends_with(LASER_FILE));
            assert_eq!(line, 3);
        }
        e => panic!("{e}"),
    }
    let dir = written(4);
    edit(dir.path(), MAP_FILE, |s| {
        s.replacen("\"position\"", "\"posit\"", 1)
    });
    match Dataset::load(dir.path()).unwrap_err() {
        DatasetError::Parse { path, line, .. } => {
            assert!(path.ends_with(MAP_FILE));
            assert!(line > 1);
        }
        e => panic!("{e}"),
    }
    let dir = written(4);
    edit(dir.path(), TRAJECTORY_FILE, |s| {
        s.replacen("\n2,", "\n7,", 1)
    });
    match Dataset::load(dir.path()).unwrap_err() {
        DatasetError::Parse { line: 4, .. } => {}
        e => panic!("{e}"),
    }
}

#[test]
fn inconsistent_content_is_invalid() {
    let mut ds = full_dataset(3);
    ds.images[1].camera = "rear".to_owned();
    let e = ds.validate().unwrap_err();
    assert!(
        e.to_string()
            .contains("images.csv: line 3: unknown camera `rear`"),
        "{e}"
    );

    let mut ds = full_dataset(3);
    ds.landmarks[0].landmark = 99;
    assert!(
        ds.validate()
            .unwrap_err()
            .to_string()
            .contains("landmark 99")
    );

    let mut ds = full_dataset(3);
    ds.map.vertical_edges[2].covariance = [[1e-6, 0.0], [0.0, -1e-6]];
    assert!(
        ds.validate()
            .unwrap_err()
            .to_string()
            .contains("vertical_edges[2]")
    );

    let mut ds = full_dataset(3);
    ds.map.walls[1].end = ds.map.walls[1].start;
    assert!(ds.validate().unwrap_err().to_string().contains("walls[1]"));

    for f in [
        |o: &mut cps_dataset::OdometryNoise| o.translation_per_radian = -0.1,
        |o: &mut cps_dataset::OdometryNoise| o.rotation_floor = f64::NAN,
    ] {
        let mut ds = full_dataset(3);
        f(ds.manifest.odometry.as_mut().unwrap());
        let e = ds.validate().unwrap_err().to_string();
        assert!(e.contains("odometry"), "{e}");
    }

    let mut ds = full_dataset(3);
    ds.trajectory[2].time = -1.0;
    assert!(ds.validate().unwrap_err().to_string().contains("line 4"));

    let mut ds = full_dataset(3);
    ds.scans[1].ranges.pop();
    assert!(
        ds.validate()
            .unwrap_err()
            .to_string()
            .contains("360 ranges")
    );

    let mut ds = full_dataset(3);
    ds.images[0].path = "../outside.png".to_owned();
    assert!(ds.validate().is_err());

    let mut ds = full_dataset(3);
    ds.manifest.cameras[2].model.rotation[0][0] = 1.0;
    assert!(
        ds.validate()
            .unwrap_err()
            .to_string()
            .contains("cameras[2]")
    );

    let mut ds = full_dataset(3);
    ds.calibration[1].x_rp.rotation[2][2] = -1.0;
    assert!(
        ds.validate()
            .unwrap_err()
            .to_string()
            .contains("calibration.json: [1]")
    );

    let mut ds = full_dataset(3);
    ds.manifest.laser = None;
    assert!(ds.validate().unwrap_err().to_string().contains("no laser"));
}

#[test]
fn map_entities_convert_to_spmodel() {
    let ds = full_dataset(1);
    let e = ds.map.vertical_edges[4].entity().unwrap();
    assert!((e.loc.x - ds.map.vertical_edges[4].position[0]).abs() < 1e-15);
    let s = ds.map.walls[2].segment().unwrap();
    assert!((s.length() - ds.map.walls[2].length()).abs() < 1e-12);
    let (a, b) = s.endpoints();
    assert!((a.x - 0.0).abs() < 1e-12 && (b.x - 5.0).abs() < 1e-12);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Any finite numbers survive the text formats bit for bit.
    #[test]
    fn text_formats_round_trip_any_finite_number(
        xs in proptest::collection::vec(
            (any::<f64>().prop_filter("finite", |v| v.is_finite()),
             -1e6..1e6f64, -10.0..10.0f64, any::<bool>()), 1..20)
    ) {
        let steps: Vec<Step> = xs.iter().enumerate().map(|(k, &(a, b, c, t))| Step {
            time: k as f64 + c.abs(),
            nominal: t.then_some(Location::new(a, b, c)),
            odometry: Location::new(b, a, c),
            truth: (!t).then_some(Location::new(c, b, a)),
        }).collect();
        let p = Path::new("trajectory.csv");
        let back = parse_trajectory(p, &format_trajectory(&steps)).unwrap();
        prop_assert_eq!(&back, &steps);
        let ms: Vec<RangeBearing> = xs.iter().enumerate().map(|(k, &(a, b, c, t))| RangeBearing {
            step: k, time: b, landmark: k as u32, barcode: t.then_some(7), range: a, bearing: c,
        }).collect();
        let back = parse_landmarks(p, &format_landmarks(&ms)).unwrap();
        prop_assert_eq!(back, ms);
        let scans = vec![ScanRecord {
            step: 0, time: 0.0, ranges: xs.iter().map(|x| x.0).collect(), intensities: None,
        }];
        let back = parse_scans(p, &format_scans(p, &scans).unwrap()).unwrap();
        prop_assert_eq!(back, scans);
    }
}

#[test]
fn conversions_to_the_sensor_crates() {
    let ds = full_dataset(2);
    let laser = ds.manifest.laser.as_ref().unwrap();
    let scan = ds.scans[1].to_scan(laser);
    scan.validate().unwrap();
    assert_eq!(scan.len(), 361);
    assert!((scan.angle(360) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert!((scan.noise.sigma_range - 0.01).abs() < 1e-15);
    assert_eq!(scan.x_rs, laser.x_rs);

    let cam = &ds.manifest.cameras[1];
    let v = cam.vision_camera().unwrap();
    // A point 3 m ahead on the optical axis's side projects where the stored model says:
    // p_C = R p_R + T (m) → pinhole in mm → pixels (no distortion at the centre).
    let p_r = nalgebra::Point3::new(3000.0, -100.0, 1200.0);
    let px = v.project(&p_r).unwrap();
    let m = &cam.model;
    let pc: Vec<f64> = (0..3)
        .map(|i| {
            (0..3)
                .map(|j| m.rotation[i][j] * p_r[j] / 1000.0)
                .sum::<f64>()
                + m.translation[i]
        })
        .collect();
    let (xu, yu) = (m.f * pc[0] / pc[2], m.f * pc[1] / pc[2]);
    // Undistort check: distorting then undistorting returns (xu, yu).
    let d = v.pixel_to_distorted_sensor(&px);
    let r2 = d.x * d.x + d.y * d.y;
    assert!(
        (d.x * (1.0 + m.kappa1 * r2) - xu).abs() < 1e-9,
        "{} vs {xu}",
        d.x
    );
    assert!((d.y * (1.0 + m.kappa1 * r2) - yu).abs() < 1e-9);
    assert_eq!(TsaiCamera::from_vision(&v), *m);
}

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1e3..1e3f64,
        any::<f64>().prop_filter("finite", |v| v.is_finite()),
        Just(0.0),
        Just(-0.0),
        Just(f64::MIN_POSITIVE),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Random datasets (map, trajectory with missing locations, scans, landmarks) survive
    /// write → load bit for bit, and writing the loaded copy gives the same bytes.
    #[test]
    fn random_datasets_round_trip(
        edges in proptest::collection::vec((finite(), finite(), 0.0..1.0f64, -1.0..1.0f64, 0.0..1.0f64), 0..8),
        steps in proptest::collection::vec((0.0..10.0f64, finite(), finite(), -3.0..3.0f64, 0u8..4), 1..12),
        beams in 1usize..40,
        seed in any::<u64>(),
    ) {
        let mut ds = full_dataset(0);
        ds.manifest.cameras.clear();
        ds.calibration.clear();
        ds.images.clear();
        ds.landmarks.clear();
        ds.manifest.laser.as_mut().unwrap().beams = beams;
        ds.map.vertical_edges = edges.iter().enumerate().map(|(i, &(x, y, a, b, c))| {
            // L·Lᵀ is symmetric PSD.
            let (l11, l21, l22) = (a, b * a, c);
            VerticalEdge {
                id: i as u32 * 3,
                kind: EdgeKind::DoorFrame,
                position: [x, y],
                covariance: [[l11 * l11, l11 * l21], [l11 * l21, l21 * l21 + l22 * l22]],
                true_position: None,
                barcode: (i % 2 == 1).then_some(i as u32),
            }
        }).collect();
        let mut t = 0.0;
        for (k, &(dt, x, y, phi, mask)) in steps.iter().enumerate() {
            t += dt;
            let l = Location::new(x, y, phi);
            ds.push_step(Step {
                time: t,
                nominal: (mask & 1 == 1).then_some(l),
                odometry: Location::new(y, x, -phi),
                truth: (mask & 2 == 2).then_some(l),
            });
            let r = (seed.rotate_left(k as u32) % 1000) as f64 / 7.0;
            ds.scans.push(ScanRecord {
                step: k,
                time: t,
                ranges: (0..beams).map(|i| r + i as f64 / 3.0).collect(),
                intensities: None,
            });
            if let Some(e) = ds.map.vertical_edges.first() {
                ds.landmarks.push(RangeBearing {
                    step: k, time: t, landmark: e.id, barcode: None, range: x, bearing: phi,
                });
            }
        }
        let a = tempfile::tempdir().unwrap();
        ds.write(a.path()).unwrap();
        let back = Dataset::load(a.path()).unwrap();
        prop_assert_eq!(&back, &ds);
        let b = tempfile::tempdir().unwrap();
        back.write(b.path()).unwrap();
        for f in [MANIFEST_FILE, MAP_FILE, TRAJECTORY_FILE, LASER_FILE, LANDMARKS_FILE] {
            prop_assert_eq!(fs::read(a.path().join(f)).unwrap(), fs::read(b.path().join(f)).unwrap());
        }
    }
}

#[test]
fn truncated_files_are_parse_errors() {
    // A file cut in the middle of a line (e.g. a crash of a writer that was not atomic).
    let dir = written(4);
    edit(dir.path(), TRAJECTORY_FILE, |s| s[..s.len() - 9].to_owned());
    match Dataset::load(dir.path()).unwrap_err() {
        DatasetError::Parse {
            line: 5,
            path,
            message,
        } => {
            assert!(path.ends_with(TRAJECTORY_FILE));
            assert!(message.contains("truncated"), "{message}");
        }
        e => panic!("{e}"),
    }
    let dir = written(4);
    edit(dir.path(), LASER_FILE, |s| s[..s.len() - 40].to_owned());
    match Dataset::load(dir.path()).unwrap_err() {
        DatasetError::Parse { line: 4, path, .. } => assert!(path.ends_with(LASER_FILE)),
        e => panic!("{e}"),
    }
    let dir = written(4);
    edit(dir.path(), MAP_FILE, |s| s[..s.len() / 2].to_owned());
    assert!(matches!(
        Dataset::load(dir.path()).unwrap_err(),
        DatasetError::Parse { .. }
    ));
    let dir = written(4);
    edit(dir.path(), MANIFEST_FILE, |_| String::new());
    assert!(matches!(
        Dataset::load(dir.path()).unwrap_err(),
        DatasetError::Parse { .. }
    ));
}

#[test]
fn odometry_steps_compose_back_to_the_odometric_locations() {
    let ds = full_dataset(8);
    assert!(ds.odometry_step(0).is_none() && ds.odometry_step(8).is_none());
    let mut x = ds.trajectory[0].odometry;
    for k in 1..8 {
        let (u, cov) = ds.odometry_step(k).unwrap();
        x = x.compose(&u);
        assert!(x.distance(&ds.trajectory[k].odometry) < 1e-12);
        // The manifest's model (tested against sampling in tests/odometry_model.rs).
        let c = cov.unwrap();
        let want = ds.manifest.odometry.as_ref().unwrap().covariance(&u);
        assert_eq!(c, want);
        assert!(nalgebra::SymmetricEigen::new(c).eigenvalues.min() > 0.0);
    }
}
