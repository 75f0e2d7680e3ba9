//! Importer for CARMEN text logs (raw or corrected), with an optional reference trajectory
//! from a corrected log of the same run.
//!
//! The log is read with `cps-laser`'s CARMEN reader ([`cps_laser::carmen::CarmenReader`]):
//! `FLASER` and `ROBOTLASER1` scans become steps (`RAWLASER*` scans carry no pose and are
//! skipped); `ODOM`, `PARAM` and unknown messages are not used. FLASER lines give no angles:
//! the CARMEN convention is used, beam 0 at −fov/2 (robot's right), counter-clockwise,
//! resolution fov/(n−1) for n = 181, 361 and fov/n for n = 180, 360 (or the log's
//! `PARAM laser_front_laser_resolution` / `laser_front_laser_fov`). A reading at or above the
//! maximum range is "no return" (81.83/81.91 m in these logs, 50 m in ACES, 8.000 m on an 8 m
//! scanner), so that [`LaserSensor::is_valid_range`] drops it. The maximum range is
//! ROBOTLASER1's own field; for FLASER the log's `PARAM laser_front_laser_max` (or
//! `robot_front_laser_max`), else [`CarmenImportOptions::max_range`] (see
//! [`cps_laser::carmen`]).
//!
//! One step per laser scan. The odometric location is the log's odometry pose; the true
//! (reference) location comes from [`CarmenReference`].
//!
//! Real logs are messy; the importer keeps going where it can and counts what it did in
//! [`CarmenStats`]:
//! - a log with both FLASER and ROBOTLASER1 keeps the more frequent kind;
//! - one laser per dataset: scans whose beam count or geometry differs from that of the most
//!   frequent beam count are skipped (`inconsistent_scans_skipped`); ROBOTLASER1's laser
//!   offset, derived from two printed poses, may jitter by < 1 cm / 0.01 rad;
//! - times are the logger timestamps (else the IPC timestamps, else the scan index) relative
//!   to the first imported scan; a time earlier than the previous scan's is held at the
//!   previous one (`times_held`);
//! - the manifest's `time_origin` is the first scan's IPC (Unix) time unless the log printed
//!   it rounded (`1.13486e+09` in corrected logs).

use std::path::{Path, PathBuf};

use cps_laser::LaserError;
use cps_laser::carmen::{CarmenOptions, CarmenReader, LaserMessage};
use cps_laser::scan::BeamAngles;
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
    /// `csail-reference-poses.txt`: the pose of the scan with that 0-based index (counted
    /// over the log's FLASER/ROBOTLASER1 scans).
    JoinTable(PathBuf),
    /// A corrected log of the same run: each of its scans is matched, in order, to the raw
    /// scan with identical ranges, and lends it its pose.
    CorrectedLog(PathBuf),
}

/// Options of [`import_carmen`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarmenImportOptions {
    /// Dataset name written to the manifest; empty → the log's file name up to its first dot.
    pub name: String,
    /// Field of view of FLASER scans (rad, > 0). Default π.
    pub flaser_fov: f64,
    /// "No return" threshold of FLASER scans when the log's PARAM lines state none (m):
    /// readings `≥ max_range` are invalid. Default 50 m (as `cps-laser`), below the logs'
    /// no-return values 81.83/81.91 m.
    pub max_range: f64,
    /// Minimum valid range (m). Default 0.02 m.
    pub min_range: f64,
    /// σ of a range (m) written to the manifest. Default 0.01 m (SICK LMS class).
    pub range_sigma: f64,
    /// σ of a beam's bearing (rad) written to the manifest. Default 0.0005 rad.
    pub angle_sigma: f64,
    /// Keep only the scans that have a reference pose.
    pub only_reference_steps: bool,
    /// Import at most this many scans (counted after `only_reference_steps`).
    pub max_scans: Option<usize>,
}

impl Default for CarmenImportOptions {
    fn default() -> Self {
        CarmenImportOptions {
            name: String::new(),
            flaser_fov: std::f64::consts::PI,
            max_range: 50.0,
            min_range: 0.02,
            range_sigma: 0.01,
            angle_sigma: 0.0005,
            only_reference_steps: false,
            max_scans: None,
        }
    }
}

/// Counts of what the importer read and skipped.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CarmenStats {
    /// Laser scans with a pose in the log (FLASER, ROBOTLASER1).
    pub scans_in_log: usize,
    /// RAWLASER scans skipped (no pose).
    pub raw_laser_skipped: usize,
    /// Scans of the less frequent of FLASER / ROBOTLASER1 skipped, in a log with both.
    pub other_laser_skipped: usize,
    /// Steps written.
    pub steps: usize,
    /// Steps with a reference pose.
    pub steps_with_reference: usize,
    /// Reference poses (join rows or corrected scans) that matched no scan.
    pub unmatched_references: usize,
    /// Scans skipped because their beam count or geometry differs from the dataset's laser
    /// (the most frequent beam count; the first such scan's geometry).
    pub inconsistent_scans_skipped: usize,
    /// Scans whose time was earlier than the previous scan's: their time is set to the
    /// previous one (the scan order is kept).
    pub times_held: usize,
}

/// One laser scan of a log, as the importer needs it.
#[derive(Debug, Clone)]
struct RawScan {
    line: usize,
    ranges: Vec<f64>,
    /// Pose the logger attached (corrected logs: the corrected pose).
    pose: Location,
    /// Odometry pose (ROBOTLASER1: the robot pose).
    odom: Location,
    ipc: f64,
    logger: f64,
    /// Beam geometry: (first angle, increment, min range, max range, laser in R).
    geometry: (f64, f64, f64, f64, Location),
    /// ROBOTLASER1 (else FLASER).
    robot_laser: bool,
}

#[derive(Debug, Default)]
struct Log {
    scans: Vec<RawScan>,
    raw_laser_skipped: usize,
    other_laser_skipped: usize,
}

/// Whether two scans' geometries agree up to the printing precision of the logs (ROBOTLASER1
/// prints the laser and robot poses separately, so the derived offset jitters slightly).
fn same_geometry(a: &(f64, f64, f64, f64, Location), b: &(f64, f64, f64, f64, Location)) -> bool {
    (a.0 - b.0).abs() < 1e-6
        && (a.1 - b.1).abs() < 1e-9
        && (a.2 - b.2).abs() < 1e-6
        && (a.3 - b.3).abs() < 1e-6
        && (a.4.x - b.4.x).hypot(a.4.y - b.4.y) < 0.01
        && normalize_angle(a.4.phi - b.4.phi).abs() < 0.01
}

fn laser_error(path: &Path, e: &LaserError) -> DatasetError {
    let line = match e {
        LaserError::Truncated { line, .. }
        | LaserError::BadField { line, .. }
        | LaserError::Io { line, .. } => *line,
        _ => 0,
    };
    DatasetError::parse(path, line, e.to_string())
}

fn parse_log(path: &Path, text: &str, options: &CarmenImportOptions) -> Result<Log> {
    let opts = CarmenOptions {
        flaser_fov: options.flaser_fov,
        flaser_max_range: options.max_range,
        min_range: options.min_range,
        ..CarmenOptions::default()
    };
    let mut log = Log::default();
    for rec in CarmenReader::with_options(text.as_bytes(), opts).lasers() {
        let rec = rec.map_err(|e| laser_error(path, &e))?;
        let Some(pose) = rec.x_wr else {
            log.raw_laser_skipped += 1;
            continue;
        };
        let (start, inc) = match &rec.scan.angles {
            BeamAngles::Uniform { start, increment } => (*start, *increment),
            BeamAngles::Explicit(a) => {
                let inc = if a.len() > 1 {
                    (a[a.len() - 1] - a[0]) / (a.len() - 1) as f64
                } else {
                    0.0
                };
                (a.first().copied().unwrap_or(0.0), inc)
            }
        };
        log.scans.push(RawScan {
            line: rec.line,
            ranges: rec.scan.ranges,
            pose,
            odom: rec.odometry.unwrap_or(pose),
            ipc: rec.ipc_timestamp,
            logger: rec.logger_timestamp,
            geometry: (
                start,
                inc,
                rec.scan.min_range,
                rec.scan.max_range,
                rec.scan.x_rs,
            ),
            robot_laser: rec.message == LaserMessage::RobotLaser1,
        });
    }
    // A log with both FLASER and ROBOTLASER1 (the same laser, twice): keep the more frequent.
    let n_robot = log.scans.iter().filter(|s| s.robot_laser).count();
    let keep_robot = 2 * n_robot > log.scans.len();
    let before = log.scans.len();
    log.scans.retain(|s| s.robot_laser == keep_robot);
    log.other_laser_skipped = before - log.scans.len();
    Ok(log)
}

fn loc(path: &Path, line: usize, f: &[&str], names: [&str; 3]) -> Result<Location> {
    Ok(Location::new(
        parse_f64(path, line, names[0], f[0])?,
        parse_f64(path, line, names[1], f[1])?,
        parse_f64(path, line, names[2], f[2])?,
    ))
}

/// Reference poses per scan index.
fn reference_poses(
    log_path: &Path,
    log: &Log,
    reference: &CarmenReference,
    options: &CarmenImportOptions,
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
            let corrected = parse_log(p, &read_text(p)?, options)?;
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
/// # Example
/// ```
/// use cps_dataset::{CarmenImportOptions, CarmenReference, import_carmen};
/// let data = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/carmen"));
/// let reference = CarmenReference::JoinTable(data.join("csail-reference-poses-first200.txt"));
/// let (ds, stats) = import_carmen(
///     &data.join("mit-csail-first200.clf.gz"),
///     &reference,
///     &CarmenImportOptions::default(),
/// )?;
/// assert_eq!((ds.steps(), stats.steps_with_reference), (200, 30));
/// assert_eq!(ds.manifest.laser.as_ref().map(|l| l.beams), Some(361));
/// # Ok::<(), cps_dataset::DatasetError>(())
/// ```
///
/// # Errors
/// Missing files, parse errors naming file and line, a log without scans, a join table
/// from another log (logger times differ).
pub fn import_carmen(
    log_path: &Path,
    reference: &CarmenReference,
    options: &CarmenImportOptions,
) -> Result<(Dataset, CarmenStats)> {
    let log = parse_log(log_path, &read_text(log_path)?, options)?;
    let mut stats = CarmenStats {
        scans_in_log: log.scans.len(),
        raw_laser_skipped: log.raw_laser_skipped,
        other_laser_skipped: log.other_laser_skipped,
        ..CarmenStats::default()
    };
    let refs = reference_poses(log_path, &log, reference, options, &mut stats)?;
    let mut keep: Vec<usize> = (0..log.scans.len())
        .filter(|&k| !options.only_reference_steps || refs[k].is_some())
        .collect();
    if let Some(m) = options.max_scans {
        keep.truncate(m);
    }
    // One laser per dataset: the geometry of the most frequent beam count (first scan of
    // it) wins; scans that differ (other beam count, another sensor offset, ...) are skipped.
    let mut counts: std::collections::BTreeMap<usize, usize> = std::collections::BTreeMap::new();
    for &k in &keep {
        *counts.entry(log.scans[k].ranges.len()).or_default() += 1;
    }
    let Some(beams) = counts
        .iter()
        .max_by_key(|(n, c)| (**c, std::cmp::Reverse(**n)))
        .map(|(n, _)| *n)
    else {
        return Err(DatasetError::invalid(
            log_path,
            "scans",
            "no laser scans to import",
        ));
    };
    let Some(&k0) = keep.iter().find(|&&k| log.scans[k].ranges.len() == beams) else {
        return Err(DatasetError::invalid(
            log_path,
            "scans",
            "no laser scans to import",
        ));
    };
    let s0 = &log.scans[k0];
    let before = keep.len();
    keep.retain(|&k| {
        let s = &log.scans[k];
        s.ranges.len() == beams && same_geometry(&s.geometry, &s0.geometry)
    });
    stats.inconsistent_scans_skipped = before - keep.len();
    let (first_angle, increment, min_range, max_range, x_rs) = s0.geometry;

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
    // `%g`-printed IPC times are multiples of 10⁴ s: not a usable origin.
    m.time_origin = (s0.ipc.is_finite() && s0.ipc % 1e4 != 0.0).then_some(s0.ipc);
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
        model: "CARMEN front laser (SICK LMS class)".to_owned(),
        x_rs,
        height: 0.0,
        beams,
        first_angle,
        angle_increment: increment,
        min_range,
        max_range,
        range_sigma: options.range_sigma,
        angle_sigma: options.angle_sigma,
    });
    let mut ds = Dataset::new(m);
    // Logger times when the log has them, else IPC times, else the scan index.
    let clock = |k: usize| {
        let s = &log.scans[k];
        if s0.logger.is_finite() {
            s.logger
        } else if s0.ipc.is_finite() {
            s.ipc
        } else {
            k as f64
        }
    };
    let t0 = clock(k0);
    for &k in &keep {
        let s = &log.scans[k];
        let time = clock(k) - t0;
        if !time.is_finite() {
            return Err(DatasetError::invalid(
                log_path,
                format!("line {}", s.line),
                "scan without a timestamp",
            ));
        }
        // Logs occasionally step back in time (4 times by up to 0.9 s in Intel): keep the
        // scan order, hold the time.
        let time = match ds.trajectory.last() {
            Some(last) if time < last.time => {
                stats.times_held += 1;
                last.time
            }
            _ => time,
        };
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
        "CARMEN log {}: {} of {} scans imported, {} with a reference pose; {} RAWLASER \
         scans skipped; {} scans of another geometry skipped; {} backward time steps held; \
         no-return threshold {} m",
        file_name(log_path),
        stats.steps,
        stats.scans_in_log,
        stats.steps_with_reference,
        stats.raw_laser_skipped,
        stats.inconsistent_scans_skipped,
        stats.times_held,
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

    fn log(text: &str) -> Result<Log> {
        parse_log(Path::new("x.log"), text, &CarmenImportOptions::default())
    }

    #[test]
    fn robotlaser1_lines_are_read() {
        // 3 beams from −0.1 rad at 0.1 rad, 2 remissions, laser 0.2 m ahead of the robot.
        let line = "ROBOTLASER1 0 -0.1 0.2 0.1 30.0 0.01 0 3 1.0 2.0 30.0 2 5 6 \
                    1.2 2.0 0.0 1.0 2.0 0.0 0.1 0.0 0.5 0.5 0.0 1134864642.5 host 12.5";
        let log = log(line).unwrap();
        let s = &log.scans[0];
        assert_eq!(s.ranges, vec![1.0, 2.0, 30.0]);
        assert!((s.logger - 12.5).abs() < 1e-12);
        let (start, res, _, maxr, x_rs) = s.geometry;
        assert!((start + 0.1).abs() < 1e-12 && (res - 0.1).abs() < 1e-12);
        assert!((maxr - 30.0).abs() < 1e-12);
        assert!(x_rs.distance(&Location::new(0.2, 0.0, 0.0)) < 1e-12);
    }

    #[test]
    fn flaser_geometry_follows_carmen() {
        let pi = std::f64::consts::PI;
        let text = "PARAM robot_frontlaser_offset 0.25\n\
                    FLASER 361 "
            .to_owned()
            + &"1.0 ".repeat(361)
            + "0 0 0 0 0 0 1.5 h 0.5\nRAWLASER1 0 -1.5 3.0 1.0 30 0.01 0 3 1 2 3 0 2.0 h 1.0\n";
        let log = log(&text).unwrap();
        assert_eq!(log.scans.len(), 1);
        assert_eq!(log.raw_laser_skipped, 1);
        let (start, inc, _, maxr, x_rs) = log.scans[0].geometry;
        assert!((start + pi / 2.0).abs() < 1e-15 && (inc - pi / 360.0).abs() < 1e-15);
        assert!((maxr - 50.0).abs() < 1e-15);
        assert!((x_rs.x - 0.25).abs() < 1e-15);
    }

    #[test]
    fn flaser_max_range_from_the_logs_param_lines() {
        // An 8 m scanner whose no-return code is 8.000: the PARAM line makes it invalid.
        let text =
            "PARAM laser_front_laser_max 8.0 h 0\nFLASER 3 1.0 8.0 2.0 0 0 0 0 0 0 1.5 h 0.5\n";
        let log = log(text).unwrap();
        let (_, _, _, maxr, _) = log.scans[0].geometry;
        assert!((maxr - 8.0).abs() < 1e-15);
    }

    #[test]
    fn mixed_laser_messages_keep_the_majority_and_tolerate_pose_jitter() {
        let rl = |x: f64, t: f64| {
            format!(
                "ROBOTLASER1 0 -1.5707963 3.1415927 0.0174533 81.9 0.01 0 3 1.0 2.0 3.0 0 \
                 {} 0.0 0.0 {x} 0.0 0.0 0 0 0.5 0.5 0.0 {} host {t}\n",
                x + 0.1 + 0.0004 * t,
                1e9 + t
            )
        };
        let text = rl(0.0, 1.0)
            + &rl(0.5, 2.0)
            + "FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 1e9 h 2.5\n"
            + &rl(1.0, 3.0);
        let l = log(&text).unwrap();
        assert_eq!(l.scans.len(), 3);
        assert_eq!(l.other_laser_skipped, 1);
        assert!(same_geometry(&l.scans[0].geometry, &l.scans[2].geometry));
    }

    #[test]
    fn backward_times_are_held() {
        let dir = std::env::temp_dir().join(format!("cps-dataset-carmen-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("back.log");
        let fl = |x: f64, t: f64| format!("FLASER 2 1.0 2.0 {x} 0 0 {x} 0 0 {} h {t}\n", 1e9 + t);
        std::fs::write(
            &p,
            fl(0.0, 1.0) + &fl(0.1, 2.0) + &fl(0.2, 1.5) + &fl(0.3, 3.0),
        )
        .unwrap();
        let (ds, st) =
            import_carmen(&p, &CarmenReference::None, &CarmenImportOptions::default()).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(st.times_held, 1);
        let t: Vec<f64> = ds.trajectory.iter().map(|s| s.time).collect();
        assert_eq!(t, vec![0.0, 1.0, 1.0, 2.0]);
        assert_eq!(ds.manifest.time_origin, Some(1e9 + 1.0));
    }

    #[test]
    fn scans_of_another_laser_are_skipped() {
        let dir = std::env::temp_dir().join(format!("cps-dataset-carmen2-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("mixed.log");
        let three = |t: f64| format!("FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 {} h {t}\n", 1e9 + t);
        let text = "FLASER 2 1.0 2.0 0 0 0 0 0 0 1e9 h 0.5\n".to_owned()
            + &three(1.0)
            + "PARAM robot_frontlaser_offset 0.3\n"
            + &three(2.0)
            + "PARAM robot_frontlaser_offset 0.0\n"
            + &three(3.0);
        std::fs::write(&p, text).unwrap();
        let (ds, st) =
            import_carmen(&p, &CarmenReference::None, &CarmenImportOptions::default()).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(st.scans_in_log, 4);
        assert_eq!(st.inconsistent_scans_skipped, 2, "{st:?}");
        assert_eq!(ds.steps(), 2);
        assert_eq!(ds.manifest.laser.as_ref().unwrap().beams, 3);
    }

    #[test]
    fn truncated_lines_name_the_line() {
        let e = log("# c\nPARAM robot_frontlaser_offset 0.1\nFLASER 3 1.0 2.0\n").unwrap_err();
        assert!(matches!(e, DatasetError::Parse { line: 3, .. }), "{e}");
        assert!(e.to_string().starts_with("x.log:3:"), "{e}");
    }
}
