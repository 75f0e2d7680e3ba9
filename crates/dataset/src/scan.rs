//! `laser.jsonl`: one laser scan per step, one JSON object per line.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};
use crate::manifest::LaserSensor;

/// One laser scan (a line of `laser.jsonl`). Beam geometry, range limits and noise are in
/// the manifest's [`crate::LaserSensor`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanRecord {
    /// Step index (0-based); line `step + 1` of the file.
    pub step: usize,
    /// Acquisition time (s, relative to the manifest's `time_origin`).
    pub time: f64,
    /// Ranges (m), one per beam, in beam order. A value `≥ max_range` or `≤ 0` is "no
    /// return".
    pub ranges: Vec<f64>,
    /// Reflectance / remission per beam (sensor units), when recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intensities: Option<Vec<f64>>,
}

impl ScanRecord {
    /// The scan as a `cps-laser` [`cps_laser::Scan`] with the sensor's beam geometry, range
    /// limits, location on the robot and noise model (ranges are copied).
    pub fn to_scan(&self, sensor: &LaserSensor) -> cps_laser::Scan {
        cps_laser::Scan {
            angles: cps_laser::BeamAngles::Uniform {
                start: sensor.first_angle,
                increment: sensor.angle_increment,
            },
            ranges: self.ranges.clone(),
            min_range: sensor.min_range,
            max_range: sensor.max_range,
            x_rs: sensor.x_rs,
            noise: sensor.noise(),
        }
    }
}

/// Formats scans as JSON lines.
///
/// # Errors
/// [`DatasetError::NonFinite`] (JSON has no NaN/∞), naming the scan.
pub fn format_scans(path: &Path, scans: &[ScanRecord]) -> Result<String> {
    let mut out =
        String::with_capacity(scans.len() * scans.first().map_or(0, |s| s.ranges.len() * 7 + 40));
    for (i, s) in scans.iter().enumerate() {
        let line = serde_json::to_string(s)
            .map_err(|e| DatasetError::invalid(path, format!("line {}", i + 1), e.to_string()))?;
        out.push_str(&line);
        out.push('\n');
    }
    Ok(out)
}

/// Parses `laser.jsonl` (`path` is used in errors only).
///
/// # Errors
/// [`DatasetError::Parse`] naming the line (also for a last line without a line end).
pub fn parse_scans(path: &Path, text: &str) -> Result<Vec<ScanRecord>> {
    crate::io::check_complete(path, text)?;
    let mut scans = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        if raw.trim().is_empty() {
            continue;
        }
        let s: ScanRecord = serde_json::from_str(raw)
            .map_err(|e| DatasetError::parse(path, i + 1, e.to_string()))?;
        scans.push(s);
    }
    Ok(scans)
}
