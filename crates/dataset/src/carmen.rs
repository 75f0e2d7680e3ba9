//! Importer for CARMEN text logs (raw or corrected), with an optional reference trajectory
//! from a corrected log of the same run.
//!
//! Messages read: `FLASER n r… x y θ odom_x odom_y odom_θ ipc host logger` and
//! `ROBOTLASER1 … n r… n_rem rem… laser_x laser_y laser_θ robot_x robot_y robot_θ tv rv fsd ssd
//! turn_axis ipc host logger`; `PARAM robot_frontlaser_offset` and `laser_front_laser_type`.
//! Every other message (`ODOM`, `NEFF`, `RAWLASER*`, …) is counted and skipped.
//! FLASER lines give no angles: the CARMEN convention is used, beam 0 at −90° (robot's right),
//! counter-clockwise, resolution 180°/(n−1) for n = 181, 361 and 180°/n for n = 180, 360.
//! A reading at or above the sensor's maximum (81.83/81.91 m in these logs, 50 m in ACES)
//! means "no return": [`LaserSensor::max_range`] is set to it, so that
//! [`LaserSensor::is_valid_range`] drops those beams.
//!
//! One step per laser scan. The odometric location is the log's odometry pose; the true
//! (reference) location comes from [`CarmenReference`].
//!
//! This parser is local to the dataset crate: `cps-laser` has no CARMEN reader (yet).

use std::path::{Path, PathBuf};

use cps_spmodel::{Location, normalize_angle};
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::error::{DatasetError, Result};
use crate::io::{parse_f64, parse_usize, read_text};
use crate::manifest::{Frames, GroundTruth, LaserSensor, Manifest, Source, SourceKind};
use crate::scan::ScanRecord;
use crate::trajectory::Step;

/// Where the reference (true) locations of a CARMEN import come from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum CarmenReference {
    /// No reference: true locations are left empty.
    None,
    /// The log is itself a corrected log: its poses are the reference, and the odometric
    /// locations equal them (such logs hold no raw odometry).
    LogPoses,
    /// A join table `raw_scan_index logger_t ipc_t x y θ` (`#` comments), e.g.
    /// `csail-reference-poses.txt`: the pose of the scan with that 0-based index.
    JoinTable(PathBuf),
    /// A corrected log of the same run: each of its scans is matched, in order, to the raw
    /// scan with identical ranges, and lends it its pose.
    CorrectedLog(PathBuf),
}

/// Options of [`import_carmen`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarmenOptions {
    /// Dataset name written to the manifest; empty → the log's file stem.
    pub name: String,
    /// Angle of FLASER beam 0 in the laser frame (rad). Default −π/2 (CARMEN's).
    pub first_angle: f64,
    /// "No return" threshold (m): readings `≥ max_range` are invalid. `None` → the largest
    /// reading of the imported scans (the sensor's no-return value) or ROBOTLASER1's field.
    pub max_range: Option<f64>,
    /// σ of a range (m) written to the manifest. Default 0.01 m (SICK LMS class).
    pub range_sigma: f64,
    /// Keep only the scans that have a reference pose.
    pub only_reference_steps: bool,
    /// Import at most this many scans (counted after `only_reference_steps`).
    pub max_scans: Option<usize>,
}

impl Default for CarmenOptions {
    fn default() -> Self {
        CarmenOptions {
            name: String::new(),
            first_angle: -std::f64::consts::FRAC_PI_2,
            max_range: None,
            range_sigma: 0.01,
            only_reference_steps: false,
            max_scans: None,
        }
    }
}

/// Counts of what the importer read and skipped.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CarmenStats {
    /// Laser scans in the log.
    pub scans_in_log: usize,
    /// Steps written.
    pub steps: usize,
    /// Steps with a reference pose.
    pub steps_with_reference: usize,
    /// Reference poses (join rows or corrected scans) that matched no scan.
    pub unmatched_references: usize,
    /// Other messages skipped (`ODOM`, `NEFF`, `RAWLASER*`, …).
    pub skipped_messages: usize,
    /// The no-return threshold used (m).
    pub max_range: f64,
}

/// One laser message of a log.
#[derive(Debug, Clone)]
struct RawScan {
    line: usize,
    ranges: Vec<f64>,
    /// Pose the logger attached (corrected logs: the corrected pose).
    pose: Location,
    /// Odometry pose.
    odom: Location,
    ipc: f64,
    /// The ipc time as printed had full precision (not `%g`-rounded).
    ipc_precise: bool,
    logger: f64,
    /// ROBOTLASER1 geometry: (start angle, resolution, max range, laser offset in R).
    geometry: Option<(f64, f64, f64, Location)>,
}

#[derive(Debug, Default)]
struct Log {
    scans: Vec<RawScan>,
    front_offset: f64,
    laser_type: Option<String>,
    skipped: usize,
}

fn loc(path: &Path, line: usize, f: &[&str], names: [&str; 3]) -> Result<Location> {
    Ok(Location::new(
        parse_f64(path, line, names[0], f[0])?,
        parse_f64(path, line, names[1], f[1])?,
        parse_f64(path, line, names[2], f[2])?,
    ))
}

fn need(path: &Path, line: usize, f: &[&str], n: usize, what: &str) -> Result<()> {
    if f.len() < n {
        return Err(DatasetError::parse(
            path,
            line,
            format!("truncated {what}: {} fields, at least {n} needed", f.len()),
        ));
    }
    Ok(())
}

fn parse_log(path: &Path, text: &str) -> Result<Log> {
    let mut log = Log::default();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let f: Vec<&str> = raw.split_whitespace().collect();
        let Some(&kind) = f.first() else { continue };
        if kind.starts_with('#') {
            continue;
        }
        match kind {
            "FLASER" => {
                need(path, line, &f, 2, "FLASER")?;
                let n = parse_usize(path, line, "num_readings", f[1])?;
                need(path, line, &f, 2 + n + 9, "FLASER")?;
                let mut ranges = Vec::with_capacity(n);
                for (j, s) in f[2..2 + n].iter().enumerate() {
                    ranges.push(parse_f64(path, line, &format!("range {j}"), s)?);
                }
                let p = 2 + n;
                let ipc_s = f[p + 6];
                log.scans.push(RawScan {
                    line,
                    ranges,
                    pose: loc(path, line, &f[p..p + 3], ["x", "y", "theta"])?,
                    odom: loc(
                        path,
                        line,
                        &f[p + 3..p + 6],
                        ["odom_x", "odom_y", "odom_theta"],
                    )?,
                    ipc: parse_f64(path, line, "ipc_timestamp", ipc_s)?,
                    ipc_precise: !ipc_s.contains(['e', 'E']),
                    logger: parse_f64(path, line, "logger_timestamp", f[p + 8])?,
                    geometry: None,
                });
            }
            "ROBOTLASER1" => {
                need(path, line, &f, 9, "ROBOTLASER1")?;
                let start = parse_f64(path, line, "start_angle", f[2])?;
                let res = parse_f64(path, line, "angular_res", f[4])?;
                let maxr = parse_f64(path, line, "max_range", f[5])?;
                let n = parse_usize(path, line, "num_readings", f[8])?;
                need(path, line, &f, 9 + n + 1, "ROBOTLASER1")?;
                let mut ranges = Vec::with_capacity(n);
                for (j, s) in f[9..9 + n].iter().enumerate() {
                    ranges.push(parse_f64(path, line, &format!("range {j}"), s)?);
                }
                let nrem = parse_usize(path, line, "num_remissions", f[9 + n])?;
                let p = 9 + n + 1 + nrem;
                need(path, line, &f, p + 14, "ROBOTLASER1")?;
                let laser = loc(
                    path,
                    line,
                    &f[p..p + 3],
                    ["laser_x", "laser_y", "laser_theta"],
                )?;
                let robot = loc(
                    path,
                    line,
                    &f[p + 3..p + 6],
                    ["robot_x", "robot_y", "robot_theta"],
                )?;
                let ipc_s = f[p + 11];
                log.scans.push(RawScan {
                    line,
                    ranges,
                    pose: robot,
                    odom: robot,
                    ipc: parse_f64(path, line, "ipc_timestamp", ipc_s)?,
                    ipc_precise: !ipc_s.contains(['e', 'E']),
                    logger: parse_f64(path, line, "logger_timestamp", f[p + 13])?,
                    geometry: Some((start, res, maxr, robot.relative(&laser))),
                });
            }
            "PARAM" if f.len() >= 3 => {
                match f[1] {
                    "robot_frontlaser_offset" => {
                        log.front_offset = parse_f64(path, line, "robot_frontlaser_offset", f[2])?;
                    }
                    "laser_front_laser_type" => log.laser_type = Some(f[2].to_owned()),
                    _ => {}
                }
                log.skipped += 1;
            }
            _ => log.skipped += 1,
        }
    }
    Ok(log)
}

/// Angular resolution of an n-beam FLASER scan over 180° (CARMEN's convention).
fn flaser_increment(n: usize) -> f64 {
    let pi = std::f64::consts::PI;
    match n {
        181 | 361 => pi / (n - 1) as f64,
        180 | 360 => pi / n as f64,
        n if n > 1 => pi / (n - 1) as f64,
        _ => pi,
    }
}

/// Reference poses per scan index.
fn reference_poses(
    log_path: &Path,
    log: &Log,
    reference: &CarmenReference,
    stats: &mut CarmenStats,
) -> Result<Vec<Option<Location>>> {
    let n = log.scans.len();
    let mut out = vec![None; n];
    match reference {
        CarmenReference::None => {}
        CarmenReference::LogPoses => {
            for (o, s) in out.iter_mut().zip(&log.scans) {
                *o = Some(s.pose);
            }
        }
        CarmenReference::JoinTable(p) => {
            let text = read_text(p)?;
            for (i, raw) in text.lines().enumerate() {
                let line = i + 1;
                let t = raw.trim();
                if t.is_empty() || t.starts_with('#') {
                    continue;
                }
                let f: Vec<&str> = t.split_whitespace().collect();
                if f.len() != 6 {
                    return Err(DatasetError::parse(
                        p,
                        line,
                        format!("expected 6 fields, found {}", f.len()),
                    ));
                }
                let k = parse_usize(p, line, "raw_scan_index", f[0])?;
                let x = loc(p, line, &f[3..6], ["x", "y", "theta"])?;
                match out.get_mut(k) {
                    Some(o) => {
                        if let Some(s) = log.scans.get(k) {
                            let lt = parse_f64(p, line, "raw_logger_timestamp", f[1])?;
                            if (lt - s.logger).abs() > 1e-3 {
                                return Err(DatasetError::invalid(
                                    p,
                                    format!("line {line}"),
                                    format!(
                                        "scan {k} has logger time {} in {}, {lt} here: not the \
                                         same log",
                                        s.logger,
                                        log_path.display()
                                    ),
                                ));
                            }
                        }
                        *o = Some(x);
                    }
                    None => stats.unmatched_references += 1,
                }
            }
        }
        CarmenReference::CorrectedLog(p) => {
            let corrected = parse_log(p, &read_text(p)?)?;
            let mut next = 0;
            for c in &corrected.scans {
                let found = log.scans[next..].iter().position(|s| {
                    s.ranges.len() == c.ranges.len()
                        && s.ranges
                            .iter()
                            .zip(&c.ranges)
                            .all(|(a, b)| a.to_bits() == b.to_bits())
                });
                match found {
                    Some(j) => {
                        out[next + j] = Some(c.pose);
                        next += j + 1;
                    }
                    None => stats.unmatched_references += 1,
                }
            }
        }
    }
    Ok(out)
}

/// Imports a CARMEN log (plain or `.gz`) as a dataset with a laser and a trajectory.
///
/// # Errors
/// Missing files, parse errors naming file and line, scans with differing beam counts,
/// a log without scans, a join table from another log (logger times differ).
pub fn import_carmen(
    log_path: &Path,
    reference: &CarmenReference,
    options: &CarmenOptions,
) -> Result<(Dataset, CarmenStats)> {
    let log = parse_log(log_path, &read_text(log_path)?)?;
    let mut stats = CarmenStats {
        scans_in_log: log.scans.len(),
        skipped_messages: log.skipped,
        ..CarmenStats::default()
    };
    let refs = reference_poses(log_path, &log, reference, &mut stats)?;
    let mut keep: Vec<usize> = (0..log.scans.len())
        .filter(|&k| !options.only_reference_steps || refs[k].is_some())
        .collect();
    if let Some(m) = options.max_scans {
        keep.truncate(m);
    }
    let Some(&k0) = keep.first() else {
        return Err(DatasetError::invalid(
            log_path,
            "scans",
            "no laser scans to import",
        ));
    };
    let s0 = &log.scans[k0];
    let beams = s0.ranges.len();
    for &k in &keep {
        let s = &log.scans[k];
        if s.ranges.len() != beams {
            return Err(DatasetError::invalid(
                log_path,
                format!("line {}", s.line),
                format!("{} beams, but the first scan has {beams}", s.ranges.len()),
            ));
        }
    }
    let (first_angle, increment, geometry_max, x_rs) = match s0.geometry {
        Some((start, res, maxr, x_rs)) => (start, res, Some(maxr), x_rs),
        None => (
            options.first_angle,
            flaser_increment(beams),
            None,
            Location::new(log.front_offset, 0.0, 0.0),
        ),
    };
    let max_seen = keep
        .iter()
        .flat_map(|&k| log.scans[k].ranges.iter().copied())
        .fold(0.0f64, f64::max);
    let max_range = options.max_range.or(geometry_max).unwrap_or(max_seen);
    stats.max_range = max_range;

    let name = if options.name.is_empty() {
        log_path
            .file_name()
            .map(|f| f.to_string_lossy())
            .map(|f| f.split('.').next().unwrap_or("carmen").to_owned())
            .unwrap_or_else(|| "carmen".to_owned())
    } else {
        options.name.clone()
    };
    let mut inputs = vec![file_name(log_path)];
    match reference {
        CarmenReference::JoinTable(p) | CarmenReference::CorrectedLog(p) => {
            inputs.push(file_name(p));
        }
        _ => {}
    }
    let mut m = Manifest::new(
        name,
        Source {
            kind: SourceKind::Carmen,
            origin: "CARMEN log".to_owned(),
            seed: None,
            inputs,
        },
    );
    m.time_origin = s0.ipc_precise.then_some(s0.ipc);
    let corrected_only = *reference == CarmenReference::LogPoses;
    m.frames = Frames {
        world: "W: the corrected (SLAM) map frame of the reference poses".to_owned(),
        odometry: if corrected_only {
            "O = W: the log holds corrected poses only; odometric = reference (not raw)".to_owned()
        } else {
            "O: the log's raw odometry frame (not aligned with W: compare relative motions)"
                .to_owned()
        },
        robot: "R: the robot's centre, x forward, y left".to_owned(),
    };
    if *reference != CarmenReference::None {
        m.ground_truth = Some(GroundTruth {
            source: "corrected (scan-matched / GMapping) poses: a reference, not truth; \
                     σ unknown (0 here)"
                .to_owned(),
            sigma_xy: 0.0,
            sigma_phi: 0.0,
        });
    }
    m.laser = Some(LaserSensor {
        model: log
            .laser_type
            .as_ref()
            .map_or_else(|| "CARMEN front laser".to_owned(), |t| format!("SICK {t}")),
        x_rs,
        height: 0.0,
        beams,
        first_angle,
        angle_increment: increment,
        min_range: 0.0,
        max_range,
        range_sigma: options.range_sigma,
        angle_sigma: 0.0,
    });
    let mut ds = Dataset::new(m);
    let t0 = s0.logger;
    for &k in &keep {
        let s = &log.scans[k];
        let time = s.logger - t0;
        if ds.trajectory.last().is_some_and(|last| time < last.time) {
            return Err(DatasetError::invalid(
                log_path,
                format!("line {}", s.line),
                format!("logger time {} goes backwards", s.logger),
            ));
        }
        let truth = refs[k].map(|x| Location::new(x.x, x.y, normalize_angle(x.phi)));
        let odometry = if corrected_only {
            truth.unwrap_or(s.odom)
        } else {
            Location::new(s.odom.x, s.odom.y, normalize_angle(s.odom.phi))
        };
        let step = ds.push_step(Step {
            time,
            nominal: None,
            odometry,
            truth,
        });
        ds.scans.push(ScanRecord {
            step,
            time,
            ranges: s.ranges.clone(),
            intensities: None,
        });
    }
    stats.steps = ds.steps();
    stats.steps_with_reference = ds.trajectory.iter().filter(|s| s.truth.is_some()).count();
    ds.manifest.description = format!(
        "CARMEN log {}: {} of {} scans imported, {} with a reference pose; {} other messages \
         skipped; no-return threshold {} m",
        file_name(log_path),
        stats.steps,
        stats.scans_in_log,
        stats.steps_with_reference,
        stats.skipped_messages,
        max_range
    );
    ds.validate()?;
    Ok((ds, stats))
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map_or_else(String::new, |f| f.to_string_lossy().into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robotlaser1_lines_are_read() {
        // 3 beams from −0.1 rad at 0.1 rad, 2 remissions, laser 0.2 m ahead of the robot.
        let line = "ROBOTLASER1 0 -0.1 0.2 0.1 30.0 0.01 0 3 1.0 2.0 30.0 2 5 6 \
                    1.2 2.0 0.0 1.0 2.0 0.0 0.1 0.0 0.5 0.5 0.0 1134864642.5 host 12.5";
        let log = parse_log(Path::new("x.log"), line).unwrap();
        let s = &log.scans[0];
        assert_eq!(s.ranges, vec![1.0, 2.0, 30.0]);
        assert!((s.logger - 12.5).abs() < 1e-12);
        let (start, res, maxr, x_rs) = s.geometry.unwrap();
        assert!((start + 0.1).abs() < 1e-12 && (res - 0.1).abs() < 1e-12);
        assert!((maxr - 30.0).abs() < 1e-12);
        assert!(x_rs.distance(&Location::new(0.2, 0.0, 0.0)) < 1e-12);
    }

    #[test]
    fn flaser_resolution_follows_carmen() {
        let pi = std::f64::consts::PI;
        assert!((flaser_increment(361) - pi / 360.0).abs() < 1e-15);
        assert!((flaser_increment(181) - pi / 180.0).abs() < 1e-15);
        assert!((flaser_increment(180) - pi / 180.0).abs() < 1e-15);
        assert!((flaser_increment(360) - pi / 360.0).abs() < 1e-15);
    }

    #[test]
    fn truncated_lines_name_the_line() {
        let text = "# c\nPARAM robot_frontlaser_offset 0.1\nFLASER 3 1.0 2.0\n";
        let e = parse_log(Path::new("x.log"), text).unwrap_err();
        assert!(
            e.to_string().starts_with("x.log:3: truncated FLASER"),
            "{e}"
        );
    }
}
