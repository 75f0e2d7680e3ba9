//! A streaming reader of CARMEN text logs (Montemerlo, Roy & Thrun 2003; the format of
//! Radish and of the Kümmerle et al. 2009 SLAM benchmark).
//!
//! One message per line, whitespace-separated; `#` starts a comment. Read here:
//!
//! ```text
//! FLASER n r₁…rₙ x y θ odom_x odom_y odom_θ [ipc_timestamp hostname logger_timestamp]
//! ROBOTLASER1 type start fov res max_range accuracy remission_mode n r₁…rₙ n_rem rem…
//!             laser_x laser_y laser_θ robot_x robot_y robot_θ tv rv fwd_safety side_safety
//!             turn_axis [ipc_timestamp hostname logger_timestamp]
//! RAWLASER1..4 type start fov res max_range accuracy remission_mode n r… n_rem rem…
//!             [ipc_timestamp hostname logger_timestamp]
//! ODOM x y θ tv rv accel [ipc_timestamp hostname logger_timestamp]
//! PARAM name value [ipc_timestamp hostname logger_timestamp]
//! ```
//!
//! Other messages (NEFF, SYNC, TRUEPOS, RLASER, …) are skipped. FLASER carries no angles: by
//! convention it spans [`CarmenOptions::flaser_fov`] (180°) counter-clockwise from −fov/2,
//! with resolution fov/(n−1) for n = 181 or 361 and fov/n for n = 180 or 360 (the CARMEN
//! default, first beam at −90°).
//!
//! **Maximum range and "no return".** A scanner reports "no return" with a code at or above
//! its maximum range (a SICK LMS in cm mode 81.83 or 81.91 m, an 8 m scanner 8.000 m); such
//! readings, like zero and negative ones, are dropped before segmentation and counted
//! ([`crate::DropCounts`]). The maximum range of a scan is, first match wins:
//!
//! 1. [`CarmenOptions::max_range`] (a user's override, e.g. `cps segment --max-range`);
//! 2. for ROBOTLASER1 / RAWLASER, the message's own `max_range` field;
//! 3. for FLASER, the latest `PARAM laser_front_laser_max` (or `…_max_range`) before the
//!    scan, else `PARAM robot_front_laser_max`;
//! 4. [`CarmenOptions::flaser_max_range`] (default 50 m, below the SICK cm-mode codes).
//!
//! `PARAM laser_front_laser_resolution` (degrees) and `laser_front_laser_fov` (degrees, or
//! radians when ≤ 2π) set the FLASER beam spacing and field of view when they are consistent
//! with the beam count; `laser_front_laser_type` is kept ([`FrontLaserParams`]).
//! `PARAM robot_frontlaser_offset` (m, forward) sets the sensor location of the FLASER scans
//! that follow it.
//!
//! Written by hand because no maintained Rust crate reads CARMEN logs; gzip input is decoded
//! with `flate2`.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use cps_spmodel::Location;
use flate2::read::MultiGzDecoder;
use serde::{Deserialize, Serialize};

use crate::scan::{BeamAngles, NoiseModel, Scan};
use crate::{LaserError, Result};

/// How to turn CARMEN laser messages into [`Scan`]s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarmenOptions {
    /// Field of view of FLASER scans (rad, > 0). Default π.
    pub flaser_fov: f64,
    /// Maximum range of FLASER scans when the log states none (m, > `min_range`): readings
    /// at or beyond it are "no return". Default 50.0.
    pub flaser_max_range: f64,
    /// Maximum range of every scan, overriding the log's PARAM lines and ROBOTLASER1's own
    /// field (m, > `min_range`, finite). Default `None` (use the log's).
    pub max_range: Option<f64>,
    /// Minimum valid range of every scan (m). Default 0.02.
    pub min_range: f64,
    /// Noise model given to every scan. Default: [`NoiseModel::default`].
    pub noise: NoiseModel,
}

impl Default for CarmenOptions {
    fn default() -> Self {
        Self {
            flaser_fov: std::f64::consts::PI,
            flaser_max_range: 50.0,
            max_range: None,
            min_range: 0.02,
            noise: NoiseModel::default(),
        }
    }
}

impl CarmenOptions {
    /// Checks the options against their documented ranges.
    ///
    /// # Errors
    /// [`LaserError::InvalidScanParameter`] naming the first offending field.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |name: &'static str, value: f64| Err(LaserError::InvalidScanParameter { name, value });
        if !(self.min_range.is_finite() && self.min_range >= 0.0) {
            return bad("min_range", self.min_range);
        }
        if !(self.flaser_fov.is_finite() && self.flaser_fov > 0.0) {
            return bad("flaser_fov", self.flaser_fov);
        }
        if !(self.flaser_max_range.is_finite() && self.flaser_max_range > self.min_range) {
            return bad("flaser_max_range", self.flaser_max_range);
        }
        if let Some(m) = self.max_range
            && !(m.is_finite() && m > self.min_range)
        {
            return bad("max_range", m);
        }
        Ok(())
    }
}

/// What the log's `PARAM` lines said about the front laser (the FLASER scanner) so far.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FrontLaserParams {
    /// `laser_front_laser_max` / `laser_front_laser_max_range` (m).
    pub laser_max: Option<f64>,
    /// `robot_front_laser_max` (m).
    pub robot_max: Option<f64>,
    /// `laser_front_laser_resolution` (rad; the log gives degrees).
    pub resolution: Option<f64>,
    /// `laser_front_laser_fov` (rad; the log gives degrees, or radians when ≤ 2π).
    pub fov: Option<f64>,
    /// `laser_front_laser_type` (e.g. `LMS`, `PLS`).
    pub scanner_type: Option<String>,
}

/// Which laser message a scan came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LaserMessage {
    /// `FLASER` (front laser, old format).
    Flaser,
    /// `ROBOTLASER1`.
    RobotLaser1,
    /// `RAWLASER1`…`RAWLASER4` (the number).
    RawLaser(u8),
}

/// A laser scan with what the log attached to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaserRecord {
    /// 1-based line number in the log.
    pub line: usize,
    /// The message type.
    pub message: LaserMessage,
    /// The scan (angles, ranges, range limits, sensor on the robot, noise).
    pub scan: Scan,
    /// Robot pose the logger attached (FLASER `x y θ`, ROBOTLASER1 `robot_*`); in a
    /// corrected log this is the corrected pose. None for RAWLASER.
    pub x_wr: Option<Location>,
    /// Odometry pose (FLASER `odom_*`). None for other messages.
    pub odometry: Option<Location>,
    /// IPC timestamp (s; NaN if absent).
    pub ipc_timestamp: f64,
    /// Logger timestamp (s since the log started; NaN if absent).
    pub logger_timestamp: f64,
}

/// An `ODOM` message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OdomRecord {
    /// 1-based line number in the log.
    pub line: usize,
    /// Odometry pose (m, m, rad).
    pub odometry: Location,
    /// Translational velocity (m/s).
    pub tv: f64,
    /// Rotational velocity (rad/s).
    pub rv: f64,
    /// Acceleration (m/s²).
    pub accel: f64,
    /// IPC timestamp (s; NaN if absent).
    pub ipc_timestamp: f64,
    /// Logger timestamp (s; NaN if absent).
    pub logger_timestamp: f64,
}

/// One message of a CARMEN log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CarmenRecord {
    /// A laser scan.
    Laser(LaserRecord),
    /// Odometry.
    Odom(OdomRecord),
    /// A configuration parameter.
    Param {
        /// 1-based line number.
        line: usize,
        /// Parameter name.
        name: String,
        /// Its value, as written.
        value: String,
    },
}

/// A streaming CARMEN log reader: an iterator of records, one line at a time.
///
/// ```
/// use cps_laser::carmen::{CarmenReader, CarmenRecord};
/// let log = "# a comment\nPARAM robot_frontlaser_offset 0.1 nohost 0\n\
///            FLASER 3 1.0 81.91 1.2 0 0 0 0 0 0 100.5 host 0.5\nODOM 1 2 0.5 0 0 0 100.6 host 0.6\n";
/// let recs: Vec<_> = CarmenReader::new(log.as_bytes()).collect::<Result<_, _>>().unwrap();
/// assert_eq!(recs.len(), 3);
/// let CarmenRecord::Laser(l) = &recs[1] else { panic!() };
/// assert_eq!(l.scan.valid_count(), 2); // 81.91 = no return
/// assert!((l.scan.x_rs.x - 0.1).abs() < 1e-12);
/// ```
pub struct CarmenReader<R> {
    reader: R,
    what: String,
    line: usize,
    buf: String,
    options: CarmenOptions,
    frontlaser_offset: f64,
    front: FrontLaserParams,
    failed: bool,
}

impl CarmenReader<BufReader<Box<dyn Read + Send>>> {
    /// Opens a log file; gzip input (by its magic bytes) is decoded on the fly.
    ///
    /// # Errors
    /// [`LaserError::Io`] if the file cannot be opened.
    pub fn open(path: impl AsRef<Path>, options: CarmenOptions) -> Result<Self> {
        let path = path.as_ref();
        let what = path.display().to_string();
        let io = |source| LaserError::Io {
            what: what.clone(),
            line: 0,
            source,
        };
        let mut f = BufReader::new(File::open(path).map_err(io)?);
        let gz = f.fill_buf().map_err(io)?.starts_with(&[0x1f, 0x8b]);
        let inner: Box<dyn Read + Send> = if gz {
            Box::new(MultiGzDecoder::new(f))
        } else {
            Box::new(f)
        };
        let mut r = CarmenReader::with_options(BufReader::new(inner), options);
        r.what = what;
        Ok(r)
    }
}

impl<R: BufRead> CarmenReader<R> {
    /// A reader over any buffered text source, with default options.
    pub fn new(reader: R) -> Self {
        Self::with_options(reader, CarmenOptions::default())
    }

    /// A reader with options.
    pub fn with_options(reader: R, options: CarmenOptions) -> Self {
        CarmenReader {
            reader,
            what: "stream".to_string(),
            line: 0,
            buf: String::new(),
            options,
            frontlaser_offset: 0.0,
            front: FrontLaserParams::default(),
            failed: false,
        }
    }

    /// What the `PARAM` lines read so far said about the front laser.
    pub fn front_laser(&self) -> &FrontLaserParams {
        &self.front
    }

    /// The maximum range of the next FLASER scan (see the module docs).
    pub fn flaser_max_range(&self) -> f64 {
        self.options
            .max_range
            .or(self.front.laser_max)
            .or(self.front.robot_max)
            .unwrap_or(self.options.flaser_max_range)
    }

    /// Only the laser records (other records are consumed and dropped).
    pub fn lasers(self) -> impl Iterator<Item = Result<LaserRecord>> {
        self.filter_map(|r| match r {
            Ok(CarmenRecord::Laser(l)) => Some(Ok(l)),
            Ok(_) => None,
            Err(e) => Some(Err(e)),
        })
    }

    /// Only the laser records, each with the odometry of the latest `ODOM` line before it
    /// filled in when its own message carries none (ROBOTLASER1, RAWLASER; FLASER keeps its
    /// own odometry triple).
    pub fn lasers_with_odometry(self) -> impl Iterator<Item = Result<LaserRecord>> {
        let mut last: Option<Location> = None;
        self.filter_map(move |r| match r {
            Ok(CarmenRecord::Laser(mut l)) => {
                if l.odometry.is_none() {
                    l.odometry = last;
                }
                Some(Ok(l))
            }
            Ok(CarmenRecord::Odom(o)) => {
                last = Some(o.odometry);
                None
            }
            Ok(CarmenRecord::Param { .. }) => None,
            Err(e) => Some(Err(e)),
        })
    }

    fn parse_line(&mut self) -> Result<Option<CarmenRecord>> {
        let line = self.line;
        let text = self.buf.trim();
        if text.is_empty() || text.starts_with('#') {
            return Ok(None);
        }
        let toks: Vec<&str> = text.split_ascii_whitespace().collect();
        let name = toks[0];
        let p = Fields {
            toks: &toks,
            line,
            name,
        };
        match name {
            "FLASER" => {
                let n = p.count(1)?;
                p.need(2 + n + 6)?;
                let ranges = p.floats(2, n)?;
                let x_wr = p.pose(2 + n)?;
                let odo = p.pose(2 + n + 3)?;
                let (ipc, logger) = p.timestamps(2 + n + 6);
                let fov = self.front.fov.unwrap_or(self.options.flaser_fov);
                let conventional = if n == 180 || n == 360 {
                    fov / n as f64
                } else {
                    fov / (n.max(2) - 1) as f64
                };
                // The logged resolution, when the beams fit into the field of view with it.
                let inc = match self.front.resolution {
                    Some(r) if (n.max(2) - 1) as f64 * r <= fov * (1.0 + 1e-6) + 1e-9 => r,
                    _ => conventional,
                };
                let scan = Scan {
                    angles: BeamAngles::Uniform {
                        start: -0.5 * fov,
                        increment: inc,
                    },
                    ranges,
                    min_range: self.options.min_range,
                    max_range: self.flaser_max_range(),
                    x_rs: Location::new(self.frontlaser_offset, 0.0, 0.0),
                    noise: self.options.noise,
                };
                Ok(Some(CarmenRecord::Laser(LaserRecord {
                    line,
                    message: LaserMessage::Flaser,
                    scan,
                    x_wr: Some(x_wr),
                    odometry: Some(odo),
                    ipc_timestamp: ipc,
                    logger_timestamp: logger,
                })))
            }
            "ROBOTLASER1" => {
                let (scan, next) = self.laser_body(&p)?;
                p.need(next + 11)?;
                let x_wl = p.pose(next)?;
                let x_wr = p.pose(next + 3)?;
                let mut scan = scan;
                scan.x_rs = x_wr.relative(&x_wl);
                let (ipc, logger) = p.timestamps(next + 11);
                Ok(Some(CarmenRecord::Laser(LaserRecord {
                    line,
                    message: LaserMessage::RobotLaser1,
                    scan,
                    x_wr: Some(x_wr),
                    odometry: None,
                    ipc_timestamp: ipc,
                    logger_timestamp: logger,
                })))
            }
            "RAWLASER1" | "RAWLASER2" | "RAWLASER3" | "RAWLASER4" => {
                let k = name.as_bytes()[8] - b'0';
                let (scan, next) = self.laser_body(&p)?;
                let (ipc, logger) = p.timestamps(next);
                Ok(Some(CarmenRecord::Laser(LaserRecord {
                    line,
                    message: LaserMessage::RawLaser(k),
                    scan,
                    x_wr: None,
                    odometry: None,
                    ipc_timestamp: ipc,
                    logger_timestamp: logger,
                })))
            }
            "ODOM" => {
                p.need(7)?;
                let odometry = p.pose(1)?;
                let (ipc, logger) = p.timestamps(7);
                Ok(Some(CarmenRecord::Odom(OdomRecord {
                    line,
                    odometry,
                    tv: p.float(4)?,
                    rv: p.float(5)?,
                    accel: p.float(6)?,
                    ipc_timestamp: ipc,
                    logger_timestamp: logger,
                })))
            }
            "PARAM" => {
                p.need(3)?;
                let (pname, value) = (toks[1].to_string(), toks[2].to_string());
                let positive = |p: &Fields<'_>| -> Result<f64> {
                    let v = p.finite(2)?;
                    if v > 0.0 { Ok(v) } else { Err(p.bad(2)) }
                };
                match pname.as_str() {
                    "robot_frontlaser_offset" => self.frontlaser_offset = p.finite(2)?,
                    "laser_front_laser_max" | "laser_front_laser_max_range" => {
                        self.front.laser_max = Some(positive(&p)?);
                    }
                    "robot_front_laser_max" => self.front.robot_max = Some(positive(&p)?),
                    "laser_front_laser_resolution" => {
                        self.front.resolution = Some(positive(&p)?.to_radians());
                    }
                    "laser_front_laser_fov" => {
                        let v = positive(&p)?;
                        let tau = std::f64::consts::TAU;
                        self.front.fov = Some(if v <= tau + 1e-6 { v } else { v.to_radians() });
                    }
                    "laser_front_laser_type" => self.front.scanner_type = Some(value.clone()),
                    _ => {}
                }
                Ok(Some(CarmenRecord::Param {
                    line,
                    name: pname,
                    value,
                }))
            }
            _ => Ok(None),
        }
    }

    /// The common body of ROBOTLASER1 / RAWLASER: the scan and the index of the field after
    /// the remissions.
    fn laser_body(&self, p: &Fields<'_>) -> Result<(Scan, usize)> {
        p.need(9)?;
        let start = p.float(2)?;
        let _fov = p.float(3)?;
        let res = p.float(4)?;
        let max_range = p.float(5)?;
        let n = p.count(8)?;
        p.need(9 + n + 1)?;
        let mut ranges = p.floats(9, n)?;
        let n_rem = p.count(9 + n)?;
        p.need(10 + n + n_rem)?;
        let (mut start, mut res) = (start, res);
        if res < 0.0 {
            // Clockwise scan: reverse it so that bearings increase.
            start += (n.max(1) - 1) as f64 * res;
            res = -res;
            ranges.reverse();
        }
        if !(res > 0.0 && res.is_finite() && start.is_finite()) {
            return Err(p.bad(4));
        }
        let scan = Scan {
            angles: BeamAngles::Uniform {
                start,
                increment: res,
            },
            ranges,
            min_range: self.options.min_range,
            max_range: match self.options.max_range {
                Some(m) => m,
                None if max_range.is_finite() && max_range > self.options.min_range => max_range,
                None => self.options.flaser_max_range,
            },
            x_rs: Location::identity(),
            noise: self.options.noise,
        };
        Ok((scan, 10 + n + n_rem))
    }
}

/// Token access with typed errors.
struct Fields<'a> {
    toks: &'a [&'a str],
    line: usize,
    name: &'a str,
}

impl Fields<'_> {
    fn need(&self, n: usize) -> Result<()> {
        if self.toks.len() < n {
            return Err(LaserError::Truncated {
                line: self.line,
                message: self.name.to_string(),
                expected: n,
                found: self.toks.len(),
            });
        }
        Ok(())
    }
    fn bad(&self, i: usize) -> LaserError {
        LaserError::BadField {
            line: self.line,
            message: self.name.to_string(),
            field: i,
            token: self.toks.get(i).copied().unwrap_or("").to_string(),
        }
    }
    fn float(&self, i: usize) -> Result<f64> {
        self.need(i + 1)?;
        self.toks[i].parse::<f64>().map_err(|_| self.bad(i))
    }
    fn finite(&self, i: usize) -> Result<f64> {
        let v = self.float(i)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.bad(i))
        }
    }
    fn count(&self, i: usize) -> Result<usize> {
        self.need(i + 1)?;
        let n = self.toks[i].parse::<usize>().map_err(|_| self.bad(i))?;
        // No real scanner has this many beams; guards against garbage counts.
        if n > 100_000 {
            return Err(self.bad(i));
        }
        Ok(n)
    }
    fn floats(&self, from: usize, n: usize) -> Result<Vec<f64>> {
        self.need(from + n)?;
        (from..from + n)
            .map(|i| self.toks[i].parse::<f64>().map_err(|_| self.bad(i)))
            .collect()
    }
    fn pose(&self, i: usize) -> Result<Location> {
        Ok(Location::new(
            self.finite(i)?,
            self.finite(i + 1)?,
            self.finite(i + 2)?,
        ))
    }
    /// `ipc_timestamp hostname logger_timestamp` at `i` if present (NaN otherwise).
    fn timestamps(&self, i: usize) -> (f64, f64) {
        let get = |k: usize| {
            self.toks
                .get(k)
                .and_then(|t| t.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        (get(i), get(i + 2))
    }
}

impl<R: BufRead> Iterator for CarmenReader<R> {
    type Item = Result<CarmenRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            self.buf.clear();
            match self.reader.read_line(&mut self.buf) {
                Ok(0) => return None,
                Ok(_) => {
                    self.line += 1;
                    match self.parse_line() {
                        Ok(Some(r)) => return Some(Ok(r)),
                        Ok(None) => continue,
                        Err(e) => return Some(Err(e)),
                    }
                }
                Err(source) => {
                    // An I/O error (broken gzip, invalid UTF-8) ends the stream.
                    self.failed = true;
                    return Some(Err(LaserError::Io {
                        what: self.what.clone(),
                        line: self.line + 1,
                        source,
                    }));
                }
            }
        }
    }
}

/// All laser records of a log file (plain or gzip).
///
/// # Errors
/// The first I/O error or malformed line.
pub fn read_scans(path: impl AsRef<Path>, options: CarmenOptions) -> Result<Vec<LaserRecord>> {
    CarmenReader::open(path, options)?.lasers().collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use approx::assert_relative_eq;

    fn read(s: &str) -> Vec<Result<CarmenRecord>> {
        CarmenReader::new(s.as_bytes()).collect()
    }

    #[test]
    fn flaser_resolution_conventions() {
        for (n, inc) in [(181usize, 1.0f64), (180, 1.0), (361, 0.5), (360, 0.5)] {
            let ranges = vec!["1.0"; n].join(" ");
            let log = format!("FLASER {n} {ranges} 1 2 0.5 1 2 0.5 10.0 h 0.1\n");
            let r = read(&log);
            let CarmenRecord::Laser(l) = r[0].as_ref().unwrap() else {
                panic!()
            };
            let BeamAngles::Uniform { start, increment } = l.scan.angles else {
                panic!()
            };
            assert_relative_eq!(start, -std::f64::consts::FRAC_PI_2);
            assert_relative_eq!(increment, inc.to_radians(), epsilon = 1e-12);
            assert_relative_eq!(l.logger_timestamp, 0.1);
            assert_relative_eq!(l.x_wr.unwrap().phi, 0.5);
        }
    }

    #[test]
    fn robotlaser_and_rawlaser() {
        let log = "ROBOTLASER1 0 -1.5 3.0 0.5 20.0 0.01 0 3 1.0 2.0 20.0 0 \
                   1.1 2.0 0.2 1.0 2.0 0.2 0.3 0.1 0 0 0 55.0 host 5.0\n\
                   RAWLASER2 0 1.0 -1.0 -0.5 20.0 0.01 0 3 1.0 2.0 3.0 1 0.7 56.0 host 6.0\n";
        let r = read(log);
        let CarmenRecord::Laser(a) = r[0].as_ref().unwrap() else {
            panic!()
        };
        assert_eq!(a.message, LaserMessage::RobotLaser1);
        // Laser 0.1 m from the robot along the world x axis, robot heading 0.2 rad.
        assert_relative_eq!(a.scan.x_rs.x, 0.1 * 0.2f64.cos(), epsilon = 1e-12);
        assert_relative_eq!(a.scan.x_rs.y, -0.1 * 0.2f64.sin(), epsilon = 1e-12);
        assert_eq!(a.scan.valid_count(), 2);
        assert_relative_eq!(a.logger_timestamp, 5.0);
        let CarmenRecord::Laser(b) = r[1].as_ref().unwrap() else {
            panic!()
        };
        assert_eq!(b.message, LaserMessage::RawLaser(2));
        // Clockwise scan reversed: bearings 0.0, 0.5, 1.0 with ranges 3, 2, 1.
        let BeamAngles::Uniform { start, increment } = b.scan.angles else {
            panic!()
        };
        assert_relative_eq!(start, 0.0, epsilon = 1e-12);
        assert_relative_eq!(increment, 0.5);
        assert_eq!(b.scan.ranges, vec![3.0, 2.0, 1.0]);
    }

    #[test]
    fn malformed_lines_are_typed_errors_with_line_numbers() {
        let r = read("# c\nFLASER 5 1 2 3\n");
        assert!(matches!(r[0], Err(LaserError::Truncated { line: 2, .. })));
        let r = read("\nODOM 1 x 0 0 0 0 1 h 1\n");
        assert!(matches!(
            r[0],
            Err(LaserError::BadField {
                line: 2,
                field: 2,
                ..
            })
        ));
        let r = read("FLASER -3 1 2\n");
        assert!(matches!(
            r[0],
            Err(LaserError::BadField {
                line: 1,
                field: 1,
                ..
            })
        ));
        let r = read("FLASER 99999999999 1\n");
        assert!(matches!(r[0], Err(LaserError::BadField { .. })));
        let r = read("ROBOTLASER1 0 0 3 0.5 20 0.01 0 2 1 1 5\n");
        assert!(matches!(r[0], Err(LaserError::Truncated { .. })));
        // Reading goes on after a bad line.
        let r = read("ODOM 1 2\nODOM 1 2 3 0 0 0\nNEFF 3\n");
        assert!(r[0].is_err() && r[1].is_ok() && r.len() == 2);
    }

    #[test]
    fn odometry_is_attached_to_lasers_without_it() {
        let log = "ODOM 1 2 0.5 0 0 0 1 h 1\nRAWLASER1 0 0 1 0.5 20 0 0 2 1 1 0 2 h 2\n\
                   ODOM 3 4 0.1 0 0 0 3 h 3\nRAWLASER1 0 0 1 0.5 20 0 0 2 1 1 0 4 h 4\n";
        let l: Vec<_> = CarmenReader::new(log.as_bytes())
            .lasers_with_odometry()
            .collect::<Result<_>>()
            .unwrap();
        assert_eq!(l.len(), 2);
        assert_relative_eq!(l[0].odometry.unwrap().x, 1.0);
        assert_relative_eq!(l[1].odometry.unwrap().y, 4.0);
    }

    #[test]
    fn max_range_from_params_robotlaser_and_override() {
        let log = "FLASER 3 1.0 8.0 49.0 0 0 0 0 0 0\n\
                   PARAM robot_front_laser_max 50 h 0\n\
                   PARAM laser_front_laser_max 8.0 h 0\n\
                   PARAM laser_front_laser_resolution 1.0 h 0\n\
                   PARAM laser_front_laser_fov 180 h 0\n\
                   PARAM laser_front_laser_type LMS h 0\n\
                   FLASER 3 1.0 8.0 7.99 0 0 0 0 0 0\n\
                   ROBOTLASER1 0 -1.5 3.0 0.5 20.0 0.01 0 3 1.0 25.0 20.0 0 \
                   0 0 0 0 0 0 0 0 0 0 0\n";
        let lasers = |o: CarmenOptions| -> Vec<LaserRecord> {
            CarmenReader::with_options(log.as_bytes(), o)
                .lasers()
                .collect::<Result<_>>()
                .unwrap()
        };
        let l = lasers(CarmenOptions::default());
        // Before the PARAM lines: the default 50 m.
        assert_relative_eq!(l[0].scan.max_range, 50.0);
        assert_eq!(l[0].scan.valid_count(), 3);
        // laser_front_laser_max wins over robot_front_laser_max; 8.000 is "no return".
        assert_relative_eq!(l[1].scan.max_range, 8.0);
        assert_eq!(l[1].scan.valid_count(), 2);
        let BeamAngles::Uniform { start, increment } = l[1].scan.angles else {
            panic!()
        };
        assert_relative_eq!(increment, 1f64.to_radians(), epsilon = 1e-12);
        assert_relative_eq!(start, -std::f64::consts::FRAC_PI_2, epsilon = 1e-12);
        // ROBOTLASER1 states its own (20 m): 25 and 20 are no returns.
        assert_relative_eq!(l[2].scan.max_range, 20.0);
        assert_eq!(l[2].scan.valid_count(), 1);
        // The override wins everywhere.
        let l = lasers(CarmenOptions {
            max_range: Some(30.0),
            ..Default::default()
        });
        assert!(l.iter().all(|r| (r.scan.max_range - 30.0).abs() < 1e-12));
        assert_eq!(l[2].scan.valid_count(), 3);
        let mut r = CarmenReader::new(log.as_bytes());
        for _ in r.by_ref() {}
        assert_eq!(r.front_laser().scanner_type.as_deref(), Some("LMS"));
        assert_relative_eq!(r.front_laser().fov.unwrap(), std::f64::consts::PI);
        // A bad value is an error naming the line and field.
        let e = read("PARAM laser_front_laser_max -8 h 0\n");
        assert!(matches!(
            e[0],
            Err(LaserError::BadField {
                line: 1,
                field: 2,
                ..
            })
        ));
        assert!(
            CarmenOptions {
                max_range: Some(0.0),
                ..Default::default()
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn broken_gzip_is_an_io_error() {
        let mut bytes = vec![0x1f, 0x8b, 8, 0, 0, 0, 0, 0, 0, 3];
        bytes.extend_from_slice(&[1, 2, 3, 4, 5]);
        let r: Vec<_> =
            CarmenReader::new(BufReader::new(MultiGzDecoder::new(&bytes[..]))).collect();
        assert!(matches!(r.last(), Some(Err(LaserError::Io { .. }))));
    }
}
