//! The dataset directory: loading, validating and writing it.

use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::camera::{CalibrationImage, CameraSensor, ImageRecord};
use crate::error::{DatasetError, Result};
use crate::io::{check_finite, parse_usize, read_text, read_text_or_gz, write_file_atomic};
use crate::landmarks::{RangeBearing, format_landmarks, parse_landmarks};
use crate::manifest::{FORMAT_NAME, FORMAT_VERSION, Manifest, Units};
use crate::map::Map;
use crate::scan::{ScanRecord, format_scans, parse_scans};
use crate::trajectory::{Step, format_trajectory, parse_trajectory};

/// File name of the manifest.
pub const MANIFEST_FILE: &str = "manifest.json";
/// File name of the a priori map.
pub const MAP_FILE: &str = "map.json";
/// File name of the trajectory.
pub const TRAJECTORY_FILE: &str = "trajectory.csv";
/// File name of the laser scans (`laser.jsonl.gz` is read when this one is absent).
pub const LASER_FILE: &str = "laser.jsonl";
/// File name of the image index.
pub const IMAGES_FILE: &str = "images.csv";
/// File name of the calibration images' index.
pub const CALIBRATION_FILE: &str = "calibration.json";
/// File name of the landmark measurements.
pub const LANDMARKS_FILE: &str = "landmarks.csv";
/// The CSV header of `images.csv`.
pub const IMAGES_HEADER: &str = "step,camera,path";

/// Options of [`Dataset::write_with`].
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct WriteOptions {
    /// Write the scans gzip-compressed as `laser.jsonl.gz` (about 4× smaller).
    pub compress_laser: bool,
}

/// A dataset in memory: everything but the image pixels (images are files referenced by
/// relative paths; see [`Dataset::resolve`]).
///
/// # Example
/// ```
/// use cps_dataset::{Dataset, Manifest, Source, SourceKind, Step};
/// use cps_spmodel::Location;
/// let mut ds = Dataset::new(Manifest::new(
///     "tiny",
///     Source { kind: SourceKind::Other, origin: "doc example".into(), seed: None, inputs: vec![] },
/// ));
/// ds.push_step(Step { time: 0.0, nominal: None, odometry: Location::identity(), truth: None });
/// let dir = tempfile::tempdir().unwrap();
/// ds.write(dir.path()).unwrap();
/// let back = Dataset::load(dir.path()).unwrap();
/// assert_eq!(back, ds);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    /// `manifest.json`.
    pub manifest: Manifest,
    /// `map.json` (empty when the data come without an a priori map).
    pub map: Map,
    /// `trajectory.csv`: one entry per step.
    pub trajectory: Vec<Step>,
    /// `laser.jsonl`: one scan per step when the manifest has a laser, else empty.
    pub scans: Vec<ScanRecord>,
    /// `images.csv`: images per step and camera, sorted by step.
    pub images: Vec<ImageRecord>,
    /// `calibration.json`: calibration images.
    pub calibration: Vec<CalibrationImage>,
    /// `landmarks.csv`: range–bearing measurements, sorted by step.
    pub landmarks: Vec<RangeBearing>,
}

impl Dataset {
    /// An empty dataset with the given manifest.
    pub fn new(manifest: Manifest) -> Self {
        Dataset {
            manifest,
            map: Map::default(),
            trajectory: Vec::new(),
            scans: Vec::new(),
            images: Vec::new(),
            calibration: Vec::new(),
            landmarks: Vec::new(),
        }
    }

    /// Appends a step and keeps `manifest.steps` in sync; returns its index.
    pub fn push_step(&mut self, step: Step) -> usize {
        self.trajectory.push(step);
        self.manifest.steps = self.trajectory.len();
        self.trajectory.len() - 1
    }

    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.trajectory.len()
    }

    /// The odometry of step `k ≥ 1`: the relative motion `u_k = ⊖x_{k−1} ⊕ x_k` between the
    /// odometric locations (in the robot frame at step k−1) and its covariance from the
    /// manifest's [`crate::OdometryNoise`] (`None` when the manifest has no error model).
    /// `None` for `k = 0` or beyond the last step.
    pub fn odometry_step(
        &self,
        k: usize,
    ) -> Option<(cps_spmodel::Location, Option<nalgebra::Matrix3<f64>>)> {
        if k == 0 {
            return None;
        }
        let (a, b) = (self.trajectory.get(k - 1)?, self.trajectory.get(k)?);
        let u = a.odometry.relative(&b.odometry);
        let cov = self.manifest.odometry.as_ref().map(|o| o.covariance(&u));
        Some((u, cov))
    }

    /// A few lines for humans: name, source, steps and duration, sensors, map, ground truth.
    pub fn summary(&self) -> String {
        let m = &self.manifest;
        let duration = match (self.trajectory.first(), self.trajectory.last()) {
            (Some(a), Some(b)) => b.time - a.time,
            _ => 0.0,
        };
        // Along the steps that have a true location.
        let truths: Vec<_> = self.trajectory.iter().filter_map(|s| s.truth).collect();
        let path = truths
            .windows(2)
            .fold(0.0, |acc, w| acc + w[0].distance(&w[1]));
        let with_truth = self.trajectory.iter().filter(|s| s.truth.is_some()).count();
        let mut out = format!(
            "{} ({:?}, {}): {} steps over {:.1} s\n",
            m.name,
            m.source.kind,
            m.source.origin,
            self.steps(),
            duration
        );
        if let Some(l) = &m.laser {
            out += &format!(
                "laser: {}, {} beams from {:.1}° by {:.2}°, range [{}, {}) m, σ {} m\n",
                l.model,
                l.beams,
                l.first_angle.to_degrees(),
                l.angle_increment.to_degrees(),
                l.min_range,
                l.max_range,
                l.range_sigma
            );
        }
        for c in &m.cameras {
            let n = self.images.iter().filter(|r| r.camera == c.name).count();
            out += &format!(
                "camera {}: {}×{} px, f {} mm, κ1 {:e}; {n} images\n",
                c.name, c.width, c.height, c.model.f, c.model.kappa1
            );
        }
        if !self.calibration.is_empty() {
            out += &format!("calibration images: {}\n", self.calibration.len());
        }
        if m.landmark_sensor.is_some() {
            out += &format!("landmark measurements: {}\n", self.landmarks.len());
        }
        out += &format!(
            "map: {} vertical edges, {} walls\n",
            self.map.vertical_edges.len(),
            self.map.walls.len()
        );
        out += &format!(
            "true locations: {with_truth} of {} steps ({}), true path {path:.1} m",
            self.steps(),
            m.ground_truth
                .as_ref()
                .map_or("none", |g| g.source.as_str())
        );
        out
    }

    /// The scan of step `k`, if the dataset has a laser.
    pub fn scan(&self, k: usize) -> Option<&ScanRecord> {
        self.scans.get(k)
    }

    /// The landmark measurements of step `k` (rows sorted by step, as validation demands).
    pub fn landmarks_at(&self, k: usize) -> &[RangeBearing] {
        let a = self.landmarks.partition_point(|m| m.step < k);
        let b = self.landmarks.partition_point(|m| m.step <= k);
        self.landmarks.get(a..b).unwrap_or(&[])
    }

    /// The images of step `k` (any camera).
    pub fn images_at(&self, k: usize) -> &[ImageRecord] {
        let a = self.images.partition_point(|m| m.step < k);
        let b = self.images.partition_point(|m| m.step <= k);
        self.images.get(a..b).unwrap_or(&[])
    }

    /// The relative path of camera `camera`'s image at step `k`.
    pub fn image(&self, k: usize, camera: &str) -> Option<&str> {
        self.images_at(k)
            .iter()
            .find(|r| r.camera == camera)
            .map(|r| r.path.as_str())
    }

    /// A file path of the dataset (`rel`, with `/` separators) under its directory `dir`.
    pub fn resolve(dir: &Path, rel: &str) -> PathBuf {
        rel.split('/').fold(dir.to_path_buf(), |p, c| p.join(c))
    }

    /// Reads and validates the dataset in directory `dir`, including that every referenced
    /// image file exists.
    ///
    /// # Errors
    /// [`DatasetError::MissingFile`] for a missing file, [`DatasetError::UnknownVersion`],
    /// [`DatasetError::Parse`] / [`DatasetError::NonFinite`] naming file and line,
    /// [`DatasetError::StepCount`] when a per-step file does not match the manifest, and
    /// [`DatasetError::Invalid`] for inconsistent content.
    pub fn load(dir: &Path) -> Result<Dataset> {
        let mpath = dir.join(MANIFEST_FILE);
        let text = read_text(&mpath)?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| DatasetError::json(&mpath, &e))?;
        let format = value.get("format").and_then(|v| v.as_str()).unwrap_or("");
        let version = value.get("version").and_then(|v| v.as_u64());
        if format != FORMAT_NAME || version != Some(u64::from(FORMAT_VERSION)) {
            return Err(DatasetError::UnknownVersion {
                path: mpath,
                found: format!(
                    "{format}/{}",
                    version.map_or_else(|| "?".to_owned(), |v| v.to_string())
                ),
                expected: format!("{FORMAT_NAME}/{FORMAT_VERSION}"),
            });
        }
        let manifest: Manifest =
            serde_json::from_str(&text).map_err(|e| DatasetError::json(&mpath, &e))?;

        let map_path = dir.join(MAP_FILE);
        let map: Map = serde_json::from_str(&read_text(&map_path)?)
            .map_err(|e| DatasetError::json(&map_path, &e))?;

        let tpath = dir.join(TRAJECTORY_FILE);
        let trajectory = parse_trajectory(&tpath, &read_text(&tpath)?)?;

        let scans = if manifest.laser.is_some() {
            let (text, path) = read_text_or_gz(&dir.join(LASER_FILE))?;
            parse_scans(&path, &text)?
        } else {
            Vec::new()
        };

        let (images, calibration) = if manifest.cameras.is_empty() {
            (Vec::new(), Vec::new())
        } else {
            let ipath = dir.join(IMAGES_FILE);
            let images = parse_images(&ipath, &read_text(&ipath)?)?;
            let cpath = dir.join(CALIBRATION_FILE);
            let calibration = if cpath.exists() {
                serde_json::from_str(&read_text(&cpath)?)
                    .map_err(|e| DatasetError::json(&cpath, &e))?
            } else {
                Vec::new()
            };
            (images, calibration)
        };

        let landmarks = if manifest.landmark_sensor.is_some() {
            let lpath = dir.join(LANDMARKS_FILE);
            parse_landmarks(&lpath, &read_text(&lpath)?)?
        } else {
            Vec::new()
        };

        let ds = Dataset {
            manifest,
            map,
            trajectory,
            scans,
            images,
            calibration,
            landmarks,
        };
        ds.validate_at(dir)?;
        ds.check_files(dir)?;
        Ok(ds)
    }

    /// Validates the dataset in memory (errors name the files as they would be written).
    ///
    /// # Errors
    /// As [`Dataset::load`], except for missing image files.
    pub fn validate(&self) -> Result<()> {
        self.validate_at(Path::new(""))
    }

    /// Checks that every image and calibration image referenced exists under `dir`.
    ///
    /// # Errors
    /// [`DatasetError::MissingFile`] naming the first missing file.
    pub fn check_files(&self, dir: &Path) -> Result<()> {
        for p in self
            .images
            .iter()
            .map(|r| &r.path)
            .chain(self.calibration.iter().map(|c| &c.path))
        {
            let f = Self::resolve(dir, p);
            if !f.is_file() {
                return Err(DatasetError::MissingFile { path: f });
            }
        }
        Ok(())
    }

    /// Writes the dataset into `dir` (created if needed), each file atomically; the
    /// manifest goes last, so a directory with a manifest is complete. Image files are not
    /// written here: the producer writes them (e.g. with [`crate::write_file_atomic`]) to the
    /// paths it lists.
    ///
    /// # Errors
    /// Validation errors (see [`Dataset::validate`]) and [`DatasetError::Io`].
    pub fn write(&self, dir: &Path) -> Result<()> {
        self.write_with(dir, &WriteOptions::default())
    }

    /// [`Dataset::write`] with options.
    ///
    /// # Errors
    /// As [`Dataset::write`].
    pub fn write_with(&self, dir: &Path, options: &WriteOptions) -> Result<()> {
        self.validate_at(dir)?;
        std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
        let map_path = dir.join(MAP_FILE);
        write_file_atomic(&map_path, &to_json(&map_path, &self.map)?)?;
        write_file_atomic(
            &dir.join(TRAJECTORY_FILE),
            format_trajectory(&self.trajectory).as_bytes(),
        )?;
        if self.manifest.laser.is_some() {
            let path = dir.join(LASER_FILE);
            let text = format_scans(&path, &self.scans)?;
            if options.compress_laser {
                use std::io::Write as _;
                let mut enc =
                    flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
                let bytes = enc
                    .write_all(text.as_bytes())
                    .and_then(|()| enc.finish())
                    .map_err(|e| DatasetError::io(&path, e))?;
                let gz = dir.join(format!("{LASER_FILE}.gz"));
                write_file_atomic(&gz, &bytes)?;
                remove_if_exists(&path)?;
            } else {
                write_file_atomic(&path, text.as_bytes())?;
                remove_if_exists(&dir.join(format!("{LASER_FILE}.gz")))?;
            }
        }
        if !self.manifest.cameras.is_empty() {
            write_file_atomic(
                &dir.join(IMAGES_FILE),
                format_images(&self.images).as_bytes(),
            )?;
            let cpath = dir.join(CALIBRATION_FILE);
            write_file_atomic(&cpath, &to_json(&cpath, &self.calibration)?)?;
        }
        if self.manifest.landmark_sensor.is_some() {
            write_file_atomic(
                &dir.join(LANDMARKS_FILE),
                format_landmarks(&self.landmarks).as_bytes(),
            )?;
        }
        let mpath = dir.join(MANIFEST_FILE);
        write_file_atomic(&mpath, &to_json(&mpath, &self.manifest)?)?;
        Ok(())
    }

    fn validate_at(&self, dir: &Path) -> Result<()> {
        let m = &self.manifest;
        let mpath = dir.join(MANIFEST_FILE);
        if m.format != FORMAT_NAME || m.version != FORMAT_VERSION {
            return Err(DatasetError::UnknownVersion {
                path: mpath,
                found: format!("{}/{}", m.format, m.version),
                expected: format!("{FORMAT_NAME}/{FORMAT_VERSION}"),
            });
        }
        if m.units != Units::default() {
            return Err(DatasetError::invalid(
                &mpath,
                "units",
                "format v1 requires units m, rad, s",
            ));
        }
        validate_manifest(&mpath, m)?;
        validate_map(&dir.join(MAP_FILE), &self.map)?;

        let tpath = dir.join(TRAJECTORY_FILE);
        if self.trajectory.len() != m.steps {
            return Err(DatasetError::StepCount {
                path: tpath,
                expected: m.steps,
                found: self.trajectory.len(),
            });
        }
        let mut last_time = f64::NEG_INFINITY;
        for (k, s) in self.trajectory.iter().enumerate() {
            let at = format!("line {}", k + 2);
            check_finite(&tpath, &at, "time", s.time)?;
            for (name, l) in [
                ("nominal", s.nominal.as_ref()),
                ("odometry", Some(&s.odometry)),
                ("true", s.truth.as_ref()),
            ] {
                if let Some(l) = l {
                    check_finite(&tpath, &at, &format!("{name}_x"), l.x)?;
                    check_finite(&tpath, &at, &format!("{name}_y"), l.y)?;
                    check_finite(&tpath, &at, &format!("{name}_phi"), l.phi)?;
                }
            }
            if s.time < last_time {
                return Err(DatasetError::invalid(
                    &tpath,
                    at,
                    format!("time {} is before the previous step's {last_time}", s.time),
                ));
            }
            last_time = s.time;
        }

        let lpath = dir.join(LASER_FILE);
        match &m.laser {
            Some(laser) => {
                if self.scans.len() != m.steps {
                    return Err(DatasetError::StepCount {
                        path: lpath,
                        expected: m.steps,
                        found: self.scans.len(),
                    });
                }
                for (k, s) in self.scans.iter().enumerate() {
                    let at = format!("line {}", k + 1);
                    if s.step != k {
                        return Err(DatasetError::invalid(
                            &lpath,
                            at,
                            format!("scan of step {} where step {k} was expected", s.step),
                        ));
                    }
                    check_finite(&lpath, &at, "time", s.time)?;
                    if s.ranges.len() != laser.beams {
                        return Err(DatasetError::invalid(
                            &lpath,
                            at,
                            format!(
                                "{} ranges, but the laser has {} beams",
                                s.ranges.len(),
                                laser.beams
                            ),
                        ));
                    }
                    if let Some(i) = s.ranges.iter().position(|r| !r.is_finite()) {
                        return Err(DatasetError::non_finite(&lpath, at, format!("ranges[{i}]")));
                    }
                    if let Some(int) = &s.intensities {
                        if int.len() != laser.beams {
                            return Err(DatasetError::invalid(
                                &lpath,
                                at,
                                format!("{} intensities for {} beams", int.len(), laser.beams),
                            ));
                        }
                        if let Some(i) = int.iter().position(|r| !r.is_finite()) {
                            return Err(DatasetError::non_finite(
                                &lpath,
                                at,
                                format!("intensities[{i}]"),
                            ));
                        }
                    }
                }
            }
            None => {
                if !self.scans.is_empty() {
                    return Err(DatasetError::invalid(
                        &mpath,
                        "laser",
                        format!("{} scans but no laser in the manifest", self.scans.len()),
                    ));
                }
            }
        }

        let ipath = dir.join(IMAGES_FILE);
        let cameras: HashMap<&str, &CameraSensor> =
            m.cameras.iter().map(|c| (c.name.as_str(), c)).collect();
        let mut seen = HashSet::new();
        let mut last_step = 0;
        for (i, r) in self.images.iter().enumerate() {
            let at = format!("line {}", i + 2);
            if r.step >= m.steps {
                return Err(DatasetError::invalid(
                    &ipath,
                    at,
                    format!("step {} out of range (0..{})", r.step, m.steps),
                ));
            }
            if r.step < last_step {
                return Err(DatasetError::invalid(&ipath, at, "rows not sorted by step"));
            }
            last_step = r.step;
            if !cameras.contains_key(r.camera.as_str()) {
                return Err(DatasetError::invalid(
                    &ipath,
                    at,
                    format!("unknown camera `{}`", r.camera),
                ));
            }
            check_rel_path(&ipath, &at, &r.path)?;
            if !seen.insert((r.step, r.camera.as_str())) {
                return Err(DatasetError::invalid(
                    &ipath,
                    at,
                    format!("second image of camera `{}` at step {}", r.camera, r.step),
                ));
            }
        }

        let cpath = dir.join(CALIBRATION_FILE);
        for (i, c) in self.calibration.iter().enumerate() {
            let at = format!("[{i}]");
            if !cameras.contains_key(c.camera.as_str()) {
                return Err(DatasetError::invalid(
                    &cpath,
                    at,
                    format!("unknown camera `{}`", c.camera),
                ));
            }
            check_rel_path(&cpath, &at, &c.path)?;
            let mut nums: Vec<f64> = c.x_rp.rotation.iter().flatten().copied().collect();
            nums.extend(c.x_rp.translation);
            nums.extend(c.points.iter().flatten());
            if let Some(r) = &c.laser_ranges {
                nums.extend(r);
            }
            if nums.iter().any(|v| !v.is_finite()) {
                return Err(DatasetError::non_finite(
                    &cpath,
                    at,
                    "pose, points or ranges",
                ));
            }
            if !is_rotation(&c.x_rp.rotation) {
                return Err(DatasetError::invalid(
                    &cpath,
                    at,
                    "x_rp.rotation is not a rotation",
                ));
            }
        }

        let lmpath = dir.join(LANDMARKS_FILE);
        if m.landmark_sensor.is_none() && !self.landmarks.is_empty() {
            return Err(DatasetError::invalid(
                &mpath,
                "landmark_sensor",
                "landmark measurements but no landmark sensor in the manifest",
            ));
        }
        let ids: HashSet<u32> = self.map.vertical_edges.iter().map(|e| e.id).collect();
        let mut last_step = 0;
        for (i, r) in self.landmarks.iter().enumerate() {
            let at = format!("line {}", i + 2);
            check_finite(&lmpath, &at, "time", r.time)?;
            check_finite(&lmpath, &at, "range", r.range)?;
            check_finite(&lmpath, &at, "bearing", r.bearing)?;
            if r.step >= m.steps {
                return Err(DatasetError::invalid(
                    &lmpath,
                    at,
                    format!("step {} out of range (0..{})", r.step, m.steps),
                ));
            }
            if r.step < last_step {
                return Err(DatasetError::invalid(
                    &lmpath,
                    at,
                    "rows not sorted by step",
                ));
            }
            last_step = r.step;
            if !ids.contains(&r.landmark) {
                return Err(DatasetError::invalid(
                    &lmpath,
                    at,
                    format!("landmark {} is not in map.json", r.landmark),
                ));
            }
        }
        Ok(())
    }
}

fn remove_if_exists(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(DatasetError::Io {
            path: path.to_path_buf(),
            source: e,
        }),
    }
}

fn to_json<T: Serialize>(path: &Path, v: &T) -> Result<Vec<u8>> {
    let mut bytes = serde_json::to_vec_pretty(v)
        .map_err(|e| DatasetError::invalid(path, "serialising", e.to_string()))?;
    bytes.push(b'\n');
    Ok(bytes)
}

fn check_rel_path(path: &Path, at: &str, rel: &str) -> Result<()> {
    if rel.is_empty()
        || rel.starts_with('/')
        || rel.contains('\\')
        || rel.contains(',')
        || rel.split('/').any(|c| c == ".." || c.is_empty())
    {
        return Err(DatasetError::invalid(
            path,
            at,
            format!(
                "`{rel}` is not a relative path inside the dataset (use `/`, no `..`, no commas)"
            ),
        ));
    }
    Ok(())
}

fn validate_manifest(path: &Path, m: &Manifest) -> Result<()> {
    if let Some(t) = m.time_origin {
        check_finite(path, "time_origin", "time_origin", t)?;
    }
    if let Some(o) = &m.odometry {
        for (f, v) in [
            ("odometry.translation_per_metre", o.translation_per_metre),
            ("odometry.translation_floor", o.translation_floor),
            ("odometry.translation_per_radian", o.translation_per_radian),
            ("odometry.rotation_per_radian", o.rotation_per_radian),
            ("odometry.rotation_per_metre", o.rotation_per_metre),
            ("odometry.rotation_floor", o.rotation_floor),
        ] {
            check_finite(path, "odometry", f, v)?;
            if v < 0.0 {
                return Err(DatasetError::invalid(path, f, "must be ≥ 0"));
            }
        }
    }
    if let Some(g) = &m.ground_truth {
        check_finite(path, "ground_truth", "sigma_xy", g.sigma_xy)?;
        check_finite(path, "ground_truth", "sigma_phi", g.sigma_phi)?;
    }
    if let Some(l) = &m.laser {
        for (f, v) in [
            ("x_rs.x", l.x_rs.x),
            ("x_rs.y", l.x_rs.y),
            ("x_rs.phi", l.x_rs.phi),
            ("height", l.height),
            ("first_angle", l.first_angle),
            ("angle_increment", l.angle_increment),
            ("min_range", l.min_range),
            ("max_range", l.max_range),
            ("range_sigma", l.range_sigma),
            ("angle_sigma", l.angle_sigma),
        ] {
            check_finite(path, "laser", f, v)?;
        }
        if l.beams == 0 {
            return Err(DatasetError::invalid(
                path,
                "laser.beams",
                "a laser needs ≥ 1 beam",
            ));
        }
        if l.angle_increment == 0.0 && l.beams > 1 {
            return Err(DatasetError::invalid(
                path,
                "laser.angle_increment",
                "must not be 0",
            ));
        }
        if l.max_range <= l.min_range || l.range_sigma < 0.0 || l.angle_sigma < 0.0 {
            return Err(DatasetError::invalid(
                path,
                "laser",
                "needs max_range > min_range and σ ≥ 0",
            ));
        }
    }
    let mut names = HashSet::new();
    for (i, c) in m.cameras.iter().enumerate() {
        let at = format!("cameras[{i}]");
        if c.name.is_empty() || c.name.contains([',', '/', '\\']) || !names.insert(&c.name) {
            return Err(DatasetError::invalid(
                path,
                at,
                format!("camera name `{}` empty, repeated or with , / \\", c.name),
            ));
        }
        if c.width == 0 || c.height == 0 {
            return Err(DatasetError::invalid(
                path,
                at,
                "image size must be positive",
            ));
        }
        let md = &c.model;
        let mut nums: Vec<f64> = md.rotation.iter().flatten().copied().collect();
        nums.extend(md.translation);
        nums.extend([
            md.f,
            md.kappa1,
            md.cx,
            md.cy,
            md.sx,
            md.dx,
            md.dy,
            c.pixel_sigma,
        ]);
        if nums.iter().any(|v| !v.is_finite()) {
            return Err(DatasetError::non_finite(path, at, "model"));
        }
        if !is_rotation(&md.rotation) || md.f <= 0.0 || md.dx <= 0.0 || md.dy <= 0.0 || md.sx <= 0.0
        {
            return Err(DatasetError::invalid(
                path,
                at,
                "camera model needs a rotation matrix and f, dx, dy, sx > 0",
            ));
        }
    }
    if let Some(s) = &m.landmark_sensor {
        for (f, v) in [
            ("x_rs.x", s.x_rs.x),
            ("x_rs.y", s.x_rs.y),
            ("x_rs.phi", s.x_rs.phi),
            ("range_sigma", s.range_sigma),
            ("bearing_sigma", s.bearing_sigma),
        ] {
            check_finite(path, "landmark_sensor", f, v)?;
        }
    }
    Ok(())
}

fn validate_map(path: &Path, map: &Map) -> Result<()> {
    let mut ids = HashSet::new();
    for (i, e) in map.vertical_edges.iter().enumerate() {
        let at = format!("vertical_edges[{i}] (id {})", e.id);
        if !ids.insert(e.id) {
            return Err(DatasetError::invalid(path, at, "repeated id"));
        }
        let mut nums: Vec<f64> = e.position.to_vec();
        nums.extend(e.covariance.iter().flatten());
        nums.extend(e.true_position.iter().flatten());
        if nums.iter().any(|v| !v.is_finite()) {
            return Err(DatasetError::non_finite(path, at, "position or covariance"));
        }
        check_cov2(path, &at, &e.covariance)?;
    }
    let mut ids = HashSet::new();
    for (i, w) in map.walls.iter().enumerate() {
        let at = format!("walls[{i}] (id {})", w.id);
        if !ids.insert(w.id) {
            return Err(DatasetError::invalid(path, at, "repeated id"));
        }
        let mut nums: Vec<f64> = w.start.to_vec();
        nums.extend(w.end);
        nums.extend(w.covariance.iter().flatten());
        if nums.iter().any(|v| !v.is_finite()) {
            return Err(DatasetError::non_finite(
                path,
                at,
                "endpoints or covariance",
            ));
        }
        if w.length() <= 0.0 {
            return Err(DatasetError::invalid(path, at, "coincident endpoints"));
        }
        check_cov2(path, &at, &w.covariance)?;
    }
    Ok(())
}

/// Whether `r` is a rotation: `‖RᵀR − I‖∞ ≤ 1e-6` and `det R > 0`.
fn is_rotation(r: &[[f64; 3]; 3]) -> bool {
    let m = nalgebra::Matrix3::from_fn(|i, j| r[i][j]);
    let e = m.transpose() * m - nalgebra::Matrix3::identity();
    e.amax() <= 1e-6 && m.determinant() > 0.0
}

fn check_cov2(path: &Path, at: &str, c: &[[f64; 2]; 2]) -> Result<()> {
    let scale = c[0][0].abs().max(c[1][1].abs()).max(f64::MIN_POSITIVE);
    let sym = (c[0][1] - c[1][0]).abs() <= 1e-9 * scale;
    let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
    if !sym || c[0][0] < 0.0 || c[1][1] < 0.0 || det < -1e-12 * scale * scale {
        return Err(DatasetError::invalid(
            path,
            at,
            format!("covariance {c:?} is not symmetric positive semi-definite"),
        ));
    }
    Ok(())
}

/// Formats the image index as `images.csv`.
pub fn format_images(images: &[ImageRecord]) -> String {
    let mut out = String::with_capacity(32 + images.len() * 40);
    out.push_str(IMAGES_HEADER);
    out.push('\n');
    for r in images {
        let _ = writeln!(out, "{},{},{}", r.step, r.camera, r.path);
    }
    out
}

/// Parses `images.csv` (`path` is used in errors only).
///
/// # Errors
/// [`DatasetError::Parse`] naming the line (also for a last line without a line end).
pub fn parse_images(path: &Path, text: &str) -> Result<Vec<ImageRecord>> {
    crate::io::check_complete(path, text)?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == IMAGES_HEADER => {}
        _ => {
            return Err(DatasetError::parse(
                path,
                1,
                format!("expected the header `{IMAGES_HEADER}`"),
            ));
        }
    }
    let mut out = Vec::new();
    for (i, raw) in lines {
        let line = i + 1;
        let raw = raw.trim_end_matches('\r');
        if raw.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = raw.split(',').collect();
        if f.len() != 3 {
            return Err(DatasetError::parse(
                path,
                line,
                format!("expected 3 comma-separated fields, found {}", f.len()),
            ));
        }
        out.push(ImageRecord {
            step: parse_usize(path, line, "step", f[0])?,
            camera: f[1].trim().to_owned(),
            path: f[2].trim().to_owned(),
        });
    }
    Ok(out)
}
