//! Writing an [`Experiment`] as a dataset (format v1 of `cps-dataset`), and hashing it.

use std::path::Path;

use image::{GrayImage, ImageEncoder};
use rayon::prelude::*;

use cps_dataset::{
    CalibrationImage, CalibrationPattern, Dataset, GroundTruth, ImageRecord, LaserSensor, Manifest,
    OdometryNoise, ScanRecord, Source, SourceKind, Step, write_file_atomic,
};

use crate::calib::{
    CalibrationTarget, LASER_TARGET_HEIGHT, LASER_TARGET_STRIPE, LASER_TARGET_WIDTH,
};
use crate::error::{Result, SimError};
use crate::experiment::Experiment;
use crate::scenario::{OdometrySpec, Scenario};
use crate::world::{CornerShape, EdgeKind};

/// σ of a vertical edge's image column written into the manifest (px): blur and noise of
/// the default rendering give edges good to a few tenths of a pixel.
pub const PIXEL_SIGMA: f64 = 0.5;

fn ds_err(e: cps_dataset::DatasetError) -> SimError {
    SimError::Dataset(e.to_string())
}

/// The dataset's rotate–translate–rotate [`OdometryNoise`] model of the simulated odometry,
/// fitted at the scenario's step length so that each σ is the RMS error, random wheel noise
/// and the systematic scale and wheel-base errors together (the systematic part is the same
/// in every run of a scenario, so over many seeds it is one more error the model must
/// cover; a filter cannot tell it from noise).
///
/// With wheel base b, wheel noise `σ_w` (variance `σ_w²` per metre of each wheel's travel) and
/// scale errors `e_R`, `e_L`, `e_b`:
/// - the heading error of a straight step d: `σφ² = 2σ_w² d / b² + ((e_R − e_L) d / b)²`;
/// - the error of its distance: `σ_d² = σ_w² d / 2 + ((e_R + e_L) d / 2)²`;
/// - a rotation θ in place: `σθ² = σ_w² θ / b + (((e_R + e_L)/2 − e_b) θ)²`, at θ = 90°;
/// - the robot's displacement while it turns θ in place (the wheels travel `±bθ/2`, not
///   exactly opposite): `σ² = σ_w² b θ / 4 + ((e_R − e_L) b θ / 4)²` along the heading,
///   which sweeps θ; the model's isotropic form takes half of it on each axis, at θ = 90°.
///
/// The floors are small (0.5 mm, 0.01°): they only keep the covariance of a step without
/// motion positive definite.
pub fn odometry_noise(odo: &OdometrySpec, step_length: f64) -> OdometryNoise {
    let (b, sw) = (odo.wheel_base, odo.wheel_noise);
    let (er, el, eb) = (
        odo.right_scale_error,
        odo.left_scale_error,
        odo.wheel_base_error,
    );
    let d = step_length;
    let s_phi = (2.0 * sw * sw * d / (b * b) + ((er - el) * d / b).powi(2)).sqrt();
    let s_d = (sw * sw * d / 2.0 + (0.5 * (er + el) * d).powi(2)).sqrt();
    let th = std::f64::consts::FRAC_PI_2;
    let s_turn = (sw * sw * th / b + ((0.5 * (er + el) - eb) * th).powi(2)).sqrt();
    let s_shift = (sw * sw * b * th / 4.0 + ((er - el) * b * th / 4.0).powi(2)).sqrt();
    OdometryNoise {
        translation_per_metre: s_d / d,
        translation_floor: 0.0005,
        translation_per_radian: s_shift / (th * std::f64::consts::SQRT_2),
        rotation_per_radian: s_turn / th,
        rotation_per_metre: s_phi / d,
        rotation_floor: 0.01f64.to_radians(),
    }
}

/// The dataset (everything but the pixels) of an experiment, with the image paths it
/// lists.
pub fn to_dataset(exp: &Experiment) -> Dataset {
    let sc: &Scenario = &exp.scenario;
    let mut manifest = Manifest::new(
        sc.name.clone(),
        Source {
            kind: SourceKind::Simulated,
            origin: format!("cps-sim {}", env!("CARGO_PKG_VERSION")),
            seed: Some(exp.seed),
            inputs: vec![format!("scenario {}", sc.name)],
        },
    );
    manifest.description = sc.description.clone();
    manifest.odometry = Some(odometry_noise(&sc.odometry, sc.trajectory.step_length));
    manifest.ground_truth = Some(GroundTruth {
        source: "exact (simulation)".into(),
        sigma_xy: 0.0,
        sigma_phi: 0.0,
    });
    if !exp.scans.is_empty() {
        let l = &sc.laser;
        let first = exp.scans.first();
        manifest.laser = Some(LaserSensor {
            model: "SICK LMS-200 class (simulated)".into(),
            x_rs: exp.x_rl,
            height: 0.35,
            beams: l.beams,
            first_angle: first.map_or(0.0, |s| s.angle_min),
            angle_increment: first.map_or(0.0, |s| s.angle_increment),
            min_range: 0.0,
            max_range: l.max_range,
            range_sigma: l.range_sigma,
            angle_sigma: 0.0,
        });
    }
    let with_images = !exp.images.is_empty() || !exp.calibration.is_empty();
    if with_images {
        manifest.cameras = exp
            .cameras
            .iter()
            .map(|c| c.to_dataset(PIXEL_SIGMA))
            .collect();
    }
    let mut ds = Dataset::new(manifest);
    ds.map.vertical_edges = exp
        .map
        .edges
        .iter()
        .map(|e| cps_dataset::VerticalEdge {
            id: e.id as u32,
            kind: match (e.kind, e.shape) {
                (EdgeKind::DoorFrame, _) => cps_dataset::EdgeKind::DoorFrame,
                (EdgeKind::Corner, CornerShape::Convex) => cps_dataset::EdgeKind::ConvexCorner,
                (EdgeKind::Corner, _) => cps_dataset::EdgeKind::ConcaveCorner,
            },
            position: [e.measured.x, e.measured.y],
            covariance: [[e.sigma * e.sigma, 0.0], [0.0, e.sigma * e.sigma]],
            true_position: Some([e.truth.x, e.truth.y]),
            barcode: None,
        })
        .collect();
    let sigma = sc.map.edge_sigma;
    ds.map.walls = exp
        .map
        .walls
        .iter()
        .map(|w| {
            let len = (w.end - w.start).norm().max(1e-9);
            cps_dataset::Wall {
                id: w.id as u32,
                start: [w.start.x, w.start.y],
                end: [w.end.x, w.end.y],
                // endpoints measured with σ each: dy = mean of the two normal offsets,
                // dφ = their difference over the length.
                covariance: [
                    [sigma * sigma / 2.0, 0.0],
                    [0.0, 2.0 * sigma * sigma / (len * len)],
                ],
            }
        })
        .collect();
    for s in &exp.trajectory.steps {
        ds.push_step(Step {
            time: s.time,
            nominal: Some(s.nominal),
            odometry: s.odometry,
            truth: Some(s.truth),
        });
    }
    ds.scans = exp
        .scans
        .iter()
        .zip(&exp.trajectory.steps)
        .map(|(scan, s)| ScanRecord {
            step: s.index,
            time: s.time,
            ranges: scan.ranges.clone(),
            intensities: None,
        })
        .collect();
    for (k, row) in exp.images.iter().enumerate() {
        for cam in exp.cameras.iter().take(row.len()) {
            ds.images.push(ImageRecord {
                step: k,
                camera: cam.name.clone(),
                path: ImageRecord::conventional_path(&cam.name, k),
            });
        }
    }
    ds.calibration = exp
        .calibration
        .iter()
        .map(|c| {
            let (pattern, path) = match &c.target {
                CalibrationTarget::Grid { index, grid } => (
                    CalibrationPattern::SquareGrid {
                        rows: grid.squares_y,
                        cols: grid.squares_x,
                        square: grid.square_size,
                        pitch: grid.spacing,
                    },
                    format!("calibration/{}-grid-{index}.png", c.camera),
                ),
                CalibrationTarget::LaserCamera => (
                    CalibrationPattern::LaserCameraTarget {
                        width: LASER_TARGET_WIDTH,
                        height: LASER_TARGET_HEIGHT,
                        stripe_width: LASER_TARGET_STRIPE,
                    },
                    format!("calibration/{}-laser-target.png", c.camera),
                ),
            };
            CalibrationImage {
                camera: c.camera.clone(),
                path,
                pattern,
                x_rp: c.x_rp.to_dataset(),
                points: Vec::new(),
                laser_ranges: c.laser.as_ref().map(|s| s.ranges.clone()),
            }
        })
        .collect();
    ds
}

fn encode_png(img: &GrayImage) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::L8,
        )
        .map_err(|e| SimError::Dataset(format!("PNG encoding: {e}")))?;
    Ok(bytes)
}

/// Writes the experiment as a dataset directory: PNG images first, then the dataset files
/// through `cps_dataset::Dataset::write` (manifest last). Returns the dataset written.
///
/// # Errors
/// [`SimError::Dataset`] when encoding, validation or writing fails.
pub fn write_dataset(exp: &Experiment, dir: &Path) -> Result<Dataset> {
    let ds = to_dataset(exp);
    let mut files: Vec<(String, &GrayImage)> = Vec::new();
    for (k, row) in exp.images.iter().enumerate() {
        for (img, cam) in row.iter().zip(&exp.cameras) {
            files.push((ImageRecord::conventional_path(&cam.name, k), img));
        }
    }
    for (c, rec) in exp.calibration.iter().zip(&ds.calibration) {
        files.push((rec.path.clone(), &c.image));
    }
    files
        .par_iter()
        .map(|(rel, img)| {
            let bytes = encode_png(img)?;
            write_file_atomic(&Dataset::resolve(dir, rel), &bytes).map_err(ds_err)
        })
        .collect::<Result<Vec<()>>>()?;
    ds.write(dir).map_err(ds_err)?;
    Ok(ds)
}

/// SHA-256 (hex) of a dataset directory: every regular file's relative path and bytes, in
/// sorted order.
///
/// # Errors
/// [`SimError::Io`] when a file cannot be read.
pub fn dataset_digest(dir: &Path) -> Result<String> {
    use sha2::{Digest, Sha256};
    let mut files = Vec::new();
    collect_files(dir, dir, &mut files)?;
    files.sort();
    let mut h = Sha256::new();
    for rel in files {
        let path = dir.join(&rel);
        let bytes = std::fs::read(&path).map_err(|source| SimError::Io {
            path: path.clone(),
            source,
        })?;
        h.update(rel.as_bytes());
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    Ok(format!("{:x}", h.finalize()))
}

fn collect_files(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<()> {
    let io = |source| SimError::Io {
        path: dir.to_path_buf(),
        source,
    };
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let p = entry.path();
        if p.is_dir() {
            collect_files(root, &p, out)?;
        } else if let Ok(rel) = p.strip_prefix(root) {
            out.push(rel.to_string_lossy().replace('\\', "/"));
        }
    }
    Ok(())
}
