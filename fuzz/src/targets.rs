//! The fuzz targets. Each must not panic on any input; the `assert!`s are the invariants
//! checked on what parsed (a failed one is a crash, like a panic inside a reader).

use std::io::Cursor;
use std::path::Path;

use cps_dataset as d;
use cps_spmodel::Location;

use crate::{MAX_INPUT, scratch, split_sections};

fn finite_loc(l: &Location) -> bool {
    l.x.is_finite() && l.y.is_finite() && l.phi.is_finite()
}

fn utf8(data: &[u8]) -> Option<&str> {
    std::str::from_utf8(data).ok()
}

/// A dataset that validated must survive `write` → `load` unchanged (in a scratch dir).
fn check_write_load(ds: &d::Dataset, what: &str) {
    let dir = scratch(what);
    let _ = std::fs::remove_dir_all(&dir);
    ds.write(&dir)
        .unwrap_or_else(|e| panic!("{what}: a validated dataset failed to write: {e}"));
    let back = d::Dataset::load(&dir)
        .unwrap_or_else(|e| panic!("{what}: a written dataset failed to load: {e}"));
    assert_eq!(&back, ds, "{what}: write → load changed the dataset");
}

// ---------------------------------------------------------------------------------------
// CARMEN
// ---------------------------------------------------------------------------------------

/// CARMEN log reader (`cps_laser::carmen`): every record, then `lasers_with_odometry`,
/// then `cps_dataset::import_carmen` (CARMEN → dataset) through a scratch file.
///
/// Invariants: line numbers increase; poses are finite; FLASER/ROBOTLASER1/RAWLASER beam
/// increments are positive and finite; `lasers_with_odometry` yields as many records as
/// `lasers`; the imported dataset passes `validate`, its trajectory is finite and it has
/// one scan per step.
pub fn carmen(data: &[u8]) {
    use cps_laser::BeamAngles;
    use cps_laser::carmen::{CarmenOptions, CarmenReader, CarmenRecord};
    let opts = CarmenOptions::default();
    let mut last_line = 0;
    let mut lasers = 0usize;
    for rec in CarmenReader::with_options(Cursor::new(data), opts.clone()).take(10_000) {
        let Ok(rec) = rec else { continue };
        let line = match &rec {
            CarmenRecord::Laser(l) => {
                lasers += 1;
                assert!(l.x_wr.as_ref().is_none_or(finite_loc), "non-finite x_wr");
                assert!(
                    l.odometry.as_ref().is_none_or(finite_loc),
                    "non-finite odom"
                );
                assert!(finite_loc(&l.scan.x_rs), "non-finite x_rs");
                if let BeamAngles::Uniform { start, increment } = l.scan.angles {
                    assert!(start.is_finite(), "beam start {start}");
                    assert!(
                        increment.is_finite() && increment > 0.0,
                        "increment {increment}"
                    );
                }
                l.line
            }
            CarmenRecord::Odom(o) => {
                assert!(finite_loc(&o.odometry), "non-finite ODOM pose");
                o.line
            }
            CarmenRecord::Param { line, .. } => *line,
        };
        assert!(line > last_line, "line numbers {last_line} then {line}");
        last_line = line;
    }
    let mut with_odo = 0usize;
    let mut errors = 0usize;
    for rec in CarmenReader::with_options(Cursor::new(data), opts.clone())
        .lasers_with_odometry()
        .take(10_000)
    {
        match rec {
            Ok(_) => with_odo += 1,
            Err(_) => errors += 1,
        }
    }
    if errors == 0 && lasers < 10_000 {
        assert_eq!(with_odo, lasers, "lasers_with_odometry lost records");
    }
    // The dataset importer through a file.
    let dir = scratch("carmen");
    let log = dir.join("log.clf");
    std::fs::write(&log, data).unwrap();
    let iopts = d::CarmenImportOptions {
        max_scans: Some(500),
        ..Default::default()
    };
    if let Ok((ds, _)) = d::import_carmen(&log, &d::CarmenReference::LogPoses, &iopts) {
        if let Err(e) = ds.validate() {
            panic!("import_carmen made an invalid dataset: {e}");
        }
        assert_eq!(ds.scans.len(), ds.steps(), "one scan per step");
        for s in &ds.trajectory {
            assert!(s.time.is_finite() && finite_loc(&s.odometry));
        }
    }
}

// ---------------------------------------------------------------------------------------
// MRCLAM
// ---------------------------------------------------------------------------------------

/// The files of an MRCLAM input, in section order.
pub const MRCLAM_FILES: [&str; 5] = [
    "Barcodes.dat",
    "Landmark_Groundtruth.dat",
    "Robot3_Groundtruth.dat",
    "Robot3_Measurement.dat",
    "Robot3_Odometry.dat",
];

/// MRCLAM importer `cps_dataset::import_mrclam` on a scratch directory holding the five
/// files of robot 3 (input: the files joined by `\n=====\n`, see [`MRCLAM_FILES`]).
///
/// Invariants: the imported dataset passes `validate`, has a finite trajectory, every
/// landmark reading refers to a step and a map edge, and survives `write` → `load`.
pub fn mrclam(data: &[u8]) {
    let dir = scratch("mrclam");
    let parts = split_sections(data);
    for (i, name) in MRCLAM_FILES.iter().enumerate() {
        let p = dir.join(name);
        let _ = std::fs::remove_file(&p);
        if let Some(s) = parts.get(i) {
            std::fs::write(&p, s).unwrap();
        }
    }
    let opts = d::MrclamOptions {
        duration: Some(20.0),
        ..Default::default()
    };
    if let Ok((ds, _)) = d::import_mrclam(&dir, &opts) {
        if let Err(e) = ds.validate() {
            panic!("import_mrclam made an invalid dataset: {e}");
        }
        for s in &ds.trajectory {
            assert!(s.time.is_finite() && finite_loc(&s.odometry));
            assert!(s.truth.as_ref().is_none_or(finite_loc));
        }
        for m in &ds.landmarks {
            assert!(m.step < ds.steps(), "landmark reading at step {}", m.step);
            assert!(m.range.is_finite() && m.bearing.is_finite());
            assert!(
                ds.map.edge(m.landmark).is_some(),
                "unknown landmark {}",
                m.landmark
            );
        }
        if ds.steps() <= 2_000 {
            check_write_load(&ds, "mrclam-out");
        }
    }
}

// ---------------------------------------------------------------------------------------
// Dataset files
// ---------------------------------------------------------------------------------------

/// `manifest.json` (`cps_dataset::Manifest` through serde_json, the reader's version check
/// as `Dataset::load` does it, then the sensors' conversions).
///
/// Invariants: a parsed manifest serialises and parses back to the same value; laser beam
/// angles are finite where the sensor's are; a camera that converts has a valid model; an
/// empty dataset with this manifest validates or fails with an error (no panic).
pub fn dataset_manifest(data: &[u8]) {
    let Some(text) = utf8(data) else { return };
    if let Ok(v) = serde_json::from_str::<serde_json::Value>(text) {
        let _ = v.get("format").and_then(|v| v.as_str());
        let _ = v.get("version").and_then(|v| v.as_u64());
    }
    let Ok(m) = serde_json::from_str::<d::Manifest>(text) else {
        return;
    };
    let json = serde_json::to_string_pretty(&m).unwrap();
    let back: d::Manifest = serde_json::from_str(&json)
        .unwrap_or_else(|e| panic!("manifest does not parse back: {e}\n{json}"));
    assert_eq!(back, m, "manifest JSON round trip changed the value");
    if let Some(l) = &m.laser {
        let _ = l.noise();
        for i in [0, l.beams / 2, l.beams.saturating_sub(1)] {
            let a = l.beam_angle(i);
            if l.first_angle.is_finite() && l.angle_increment.abs() < 1e300 {
                assert!(a.is_finite() || l.beams > 1 << 40);
            }
        }
        let _ = l.is_valid_range(1.0);
    }
    for c in &m.cameras {
        if let Ok(cam) = c.vision_camera() {
            assert!(
                cam.validate().is_ok(),
                "vision_camera returned an invalid camera"
            );
        }
    }
    let ds = d::Dataset::new(m);
    let _ = ds.validate();
    let _ = ds.summary();
}

/// `map.json` (`cps_dataset::Map` through serde_json), then every wall as an SPmodel
/// segment and every vertical edge as a point entity.
///
/// Invariants: JSON round trip gives the same map; a segment/entity that builds has finite
/// location and covariance; `Map::edge` finds every edge id.
pub fn dataset_map(data: &[u8]) {
    let Some(text) = utf8(data) else { return };
    let Ok(m) = serde_json::from_str::<d::Map>(text) else {
        return;
    };
    let json = serde_json::to_string(&m).unwrap();
    let back: d::Map = serde_json::from_str(&json)
        .unwrap_or_else(|e| panic!("map does not parse back: {e}\n{json}"));
    assert_eq!(back, m, "map JSON round trip changed the value");
    for w in &m.walls {
        let _ = w.length();
        if let Ok(s) = w.segment() {
            assert!(finite_loc(&s.edge.loc), "segment location {:?}", s.edge.loc);
            assert!(s.edge.cov.iter().all(|v| v.is_finite()));
            assert!(s.start.is_finite() && s.end.is_finite() && s.start <= s.end);
        }
    }
    for e in &m.vertical_edges {
        assert!(m.edge(e.id).is_some());
        let _ = e.kind.is_corner();
        if let Ok(u) = e.entity() {
            assert!(finite_loc(&u.loc), "edge entity location {:?}", u.loc);
            assert!(u.cov.iter().all(|v| v.is_finite()));
        }
    }
}

/// `trajectory.csv` (`cps_dataset::parse_trajectory`).
///
/// Invariants: every value parsed is finite; `format_trajectory` of what parsed parses
/// back to the same steps, and formatting that again gives the same text.
pub fn dataset_trajectory(data: &[u8]) {
    let Some(text) = utf8(data) else { return };
    let p = Path::new("trajectory.csv");
    let Ok(steps) = d::parse_trajectory(p, text) else {
        return;
    };
    for s in &steps {
        assert!(s.time.is_finite() && finite_loc(&s.odometry));
        assert!(s.nominal.as_ref().is_none_or(finite_loc));
        assert!(s.truth.as_ref().is_none_or(finite_loc));
    }
    let out = d::format_trajectory(&steps);
    let back = d::parse_trajectory(p, &out)
        .unwrap_or_else(|e| panic!("formatted trajectory does not parse: {e}\n{out}"));
    assert_eq!(back, steps, "trajectory round trip changed the steps");
    assert_eq!(d::format_trajectory(&back), out);
}

/// `laser.jsonl`, `landmarks.csv`, `images.csv` (`parse_scans`, `parse_landmarks`,
/// `parse_images`): the first byte picks the reader (mod 3), the rest is the file.
///
/// Invariants: values finite; format → parse gives the same records.
pub fn dataset_records(data: &[u8]) {
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    let Some(text) = utf8(rest) else { return };
    let p = Path::new("records");
    match sel % 3 {
        0 => {
            let Ok(scans) = d::parse_scans(p, text) else {
                return;
            };
            for s in &scans {
                assert!(s.time.is_finite() && s.ranges.iter().all(|r| r.is_finite()));
            }
            let out = d::format_scans(p, &scans)
                .unwrap_or_else(|e| panic!("parsed scans fail to format: {e}"));
            let back = d::parse_scans(p, &out)
                .unwrap_or_else(|e| panic!("formatted scans do not parse: {e}\n{out}"));
            assert_eq!(back, scans, "laser.jsonl round trip changed the scans");
        }
        1 => {
            let Ok(ms) = d::parse_landmarks(p, text) else {
                return;
            };
            for m in &ms {
                assert!(m.time.is_finite() && m.range.is_finite() && m.bearing.is_finite());
            }
            let out = d::format_landmarks(&ms);
            let back = d::parse_landmarks(p, &out)
                .unwrap_or_else(|e| panic!("formatted landmarks do not parse: {e}\n{out}"));
            assert_eq!(back, ms, "landmarks.csv round trip changed the readings");
        }
        _ => {
            let Ok(im) = d::parse_images(p, text) else {
                return;
            };
            let out = d::format_images(&im);
            let back = d::parse_images(p, &out)
                .unwrap_or_else(|e| panic!("formatted images.csv does not parse: {e}\n{out}"));
            assert_eq!(back, im, "images.csv round trip changed the records");
        }
    }
}

/// The files of a `dataset_dir` input, in section order.
pub const DATASET_FILES: [&str; 6] = [
    d::MANIFEST_FILE,
    d::MAP_FILE,
    d::TRAJECTORY_FILE,
    d::LASER_FILE,
    d::LANDMARKS_FILE,
    d::IMAGES_FILE,
];

/// A whole dataset directory through `Dataset::load` (input: the six files joined by
/// `\n=====\n`, see [`DATASET_FILES`]), then `validate`, `summary` and the per-step
/// accessors.
///
/// Invariants: a loaded dataset validates; it survives `write` → `load` unchanged; scans
/// convert to `cps_laser::Scan`s with the manifest's beam count.
pub fn dataset_dir(data: &[u8]) {
    let parts = split_sections(data);
    let dir = scratch("dataset");
    for (i, name) in DATASET_FILES.iter().enumerate() {
        let f = dir.join(name);
        let _ = std::fs::remove_file(&f);
        if let Some(s) = parts.get(i) {
            std::fs::write(&f, s).unwrap();
        }
    }
    let Ok(ds) = d::Dataset::load(&dir) else {
        return;
    };
    if let Err(e) = ds.validate() {
        panic!("a loaded dataset does not validate: {e}");
    }
    let _ = ds.summary();
    for k in 0..ds.steps().min(50) {
        if let (Some(s), Some(l)) = (ds.scan(k), ds.manifest.laser.as_ref()) {
            let scan = s.to_scan(l);
            assert_eq!(scan.ranges.len(), s.ranges.len());
        }
        let _ = ds.landmarks_at(k);
        let _ = ds.images_at(k);
        if k > 0 {
            let _ = ds.odometry_step(k - 1);
        }
    }
    if data.len() <= MAX_INPUT {
        check_write_load(&ds, "dataset-out");
    }
}

// ---------------------------------------------------------------------------------------
// Willson calibration data
// ---------------------------------------------------------------------------------------

/// Willson-format calibration data (`cps_vision::calib`): the input as a point file
/// (`parse_willson_points`) and as a camera-model dump (`parse_willson_camera`).
///
/// Invariants: parsed points are finite and pair up one to one; a parsed camera passes
/// `validate`, and `format_willson_camera` of it parses back to a camera with the same
/// sensor constants and f (relative 1e-9) and the same rotation (1e-8), for parameters
/// of ordinary magnitude (|v| in [1e-100, 1e100] or 0: the dump keeps 11 digits).
pub fn willson(data: &[u8]) {
    use cps_vision::calib::{format_willson_camera, parse_willson_camera, parse_willson_points};
    let t = String::from_utf8_lossy(data);
    if let Ok(points) = parse_willson_points(&t, "fuzz") {
        assert_eq!(points.world.len(), points.image.len());
        assert!(!points.is_empty());
        assert!(points.world.iter().all(|p| p.iter().all(|v| v.is_finite())));
        assert!(points.image.iter().all(|p| p.iter().all(|v| v.is_finite())));
        let _ = points.is_coplanar();
        let _ = points.validate(0);
    }
    if let Ok(cam) = parse_willson_camera(&t, "fuzz") {
        assert!(cam.validate().is_ok(), "parsed camera does not validate");
        let s = &cam.sensor;
        let ordinary = |v: f64| v == 0.0 || (1e-100..=1e100).contains(&v.abs());
        let vals = [
            s.ncx, s.nfx, s.dx, s.dy, s.cx, s.cy, s.sx, cam.f, cam.kappa1, cam.t.x, cam.t.y,
            cam.t.z,
        ];
        let text = format_willson_camera(&cam);
        if vals.iter().all(|&v| ordinary(v)) && ordinary(s.dpx()) && ordinary(s.dpy()) {
            let back = parse_willson_camera(&text, "formatted")
                .unwrap_or_else(|e| panic!("formatted camera does not parse: {e}\n{text}"));
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs());
            let b = &back.sensor;
            for (name, x, y) in [
                ("ncx", s.ncx, b.ncx),
                ("nfx", s.nfx, b.nfx),
                ("dx", s.dx, b.dx),
                ("dy", s.dy, b.dy),
                ("cx", s.cx, b.cx),
                ("cy", s.cy, b.cy),
                ("sx", s.sx, b.sx),
                ("f", cam.f, back.f),
            ] {
                assert!(close(x, y), "{name}: {x} became {y}");
            }
            let dr = (cam.r - back.r).abs().max();
            assert!(dr <= 1e-8, "rotation changed by {dr}");
        }
    }
}

// ---------------------------------------------------------------------------------------
// Images
// ---------------------------------------------------------------------------------------

/// Largest image side / area decoded (bigger ones are skipped before decoding, so the
/// fuzzer does not report allocations or slow detections of huge images).
pub const MAX_SIDE: u32 = 1024;
/// Largest image area decoded (pixels).
pub const MAX_PIXELS: u64 = 256 * 256 * 2;

/// Decodes an image (PNG, JPEG, PNM, TIFF by content) after checking its header's
/// dimensions, with decoder limits as a second fence; then `cps_vision::edges::to_gray`.
pub fn decode_gray(data: &[u8]) -> Option<image::GrayImage> {
    let reader = image::ImageReader::new(Cursor::new(data))
        .with_guessed_format()
        .ok()?;
    let (w, h) = reader.into_dimensions().ok()?;
    if w > MAX_SIDE || h > MAX_SIDE || u64::from(w) * u64::from(h) > MAX_PIXELS {
        return None;
    }
    let mut reader = image::ImageReader::new(Cursor::new(data))
        .with_guessed_format()
        .ok()?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(64 << 20);
    reader.limits(limits);
    let img = reader.decode().ok()?;
    assert_eq!(
        (img.width(), img.height()),
        (w, h),
        "header and decoded sizes differ"
    );
    let gray = cps_vision::edges::to_gray(&img).ok()?;
    assert_eq!(gray.dimensions(), (w, h));
    Some(gray.into_owned())
}

/// Image decoding, then vertical-edge extraction (`detect_vertical_edges`, default
/// options, no camera).
///
/// Invariants: every number of every edge is finite; σ, length, RMS residual, contrast
/// ≥ 0; at least 2 points per edge; top above bottom; the raw endpoints lie in
/// the image (1 px slack).
pub fn image_edges(data: &[u8]) {
    use cps_vision::edges::{EdgeOptions, detect_vertical_edges};
    let Some(gray) = decode_gray(data) else {
        return;
    };
    let (w, h) = (f64::from(gray.width()), f64::from(gray.height()));
    let Ok(edges) = detect_vertical_edges(&gray, None, &EdgeOptions::default()) else {
        return;
    };
    for e in &edges {
        let nums = [
            e.column,
            e.sigma_column,
            e.reference_row,
            e.line_column,
            e.line_slope,
            e.line_row,
            e.length,
            e.contrast,
            e.rms_residual,
        ];
        assert!(
            nums.iter()
                .chain(&e.line_cov)
                .chain(&e.top)
                .chain(&e.bottom)
                .chain(&e.pixel_top)
                .chain(&e.pixel_bottom)
                .all(|v| v.is_finite()),
            "non-finite edge {e:?}"
        );
        assert!(
            e.sigma_column >= 0.0 && e.length >= 0.0 && e.rms_residual >= 0.0,
            "{e:?}"
        );
        // `contrast` is documented as > 0, but the detector clamps a point's step height
        // at 0 and a chain across a thin line (a ridge, not a step) can average exactly 0:
        // found by this target (data/fuzz-regressions/image_edges-zero-contrast.jpg), so
        // the invariant is ≥ 0 (see docs/fuzzing.md).
        assert!(e.contrast >= 0.0 && e.points >= 2, "{e:?}");
        assert!(e.line_cov[0] >= 0.0 && e.line_cov[3] >= 0.0, "{e:?}");
        assert!(e.top[1] <= e.bottom[1], "top below bottom {e:?}");
        for p in [e.pixel_top, e.pixel_bottom] {
            assert!(
                (-1.0..=w).contains(&p[0]) && (-1.0..=h).contains(&p[1]),
                "endpoint {p:?} outside the {w}×{h} image"
            );
        }
    }
}

/// Image decoding, then chessboard detection (`detect_chessboard`, default options) for a
/// 9 × 6 target (the OpenCV sample boards) and a 5 × 4 one (the rendered seeds).
///
/// Invariants: a detection has `cols × rows` image and world points, finite corners
/// inside the image (1 px slack), and the target's world points.
pub fn chessboard(data: &[u8]) {
    use cps_vision::target::{ChessboardOptions, ChessboardTarget, detect_chessboard};
    let Some(gray) = decode_gray(data) else {
        return;
    };
    let (w, h) = (f64::from(gray.width()), f64::from(gray.height()));
    for (cols, rows) in [(9, 6), (5, 4)] {
        let target = ChessboardTarget::new(cols, rows, 1.0).unwrap();
        let Ok(det) = detect_chessboard(&gray, &target, &ChessboardOptions::default()) else {
            continue;
        };
        assert_eq!((det.cols, det.rows), (cols, rows));
        assert_eq!(det.image_points.len(), cols * rows);
        assert_eq!(det.world_points.len(), cols * rows);
        for p in &det.image_points {
            assert!(
                p.x.is_finite()
                    && p.y.is_finite()
                    && (-1.0..=w).contains(&p.x)
                    && (-1.0..=h).contains(&p.y),
                "corner {p:?} outside the {w}×{h} image"
            );
        }
        let mut want = target.world_points();
        let mut got = det.world_points.clone();
        want.sort_by_key(|p| (p.x.to_bits(), p.y.to_bits(), p.z.to_bits()));
        got.sort_by_key(|p| (p.x.to_bits(), p.y.to_bits(), p.z.to_bits()));
        assert_eq!(got, want, "detection's world points are not the target's");
    }
}
