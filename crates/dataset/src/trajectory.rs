//! `trajectory.csv`: per step the time, nominal, odometric and true locations.

use std::fmt::Write as _;
use std::path::Path;

use cps_spmodel::Location;
use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};
use crate::io::{parse_f64, parse_usize};

/// The CSV header of `trajectory.csv`.
pub const TRAJECTORY_HEADER: &str = "step,time,nominal_x,nominal_y,nominal_phi,odometry_x,odometry_y,odometry_phi,true_x,true_y,true_phi";

/// One step of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Time of the step (s, relative to the manifest's `time_origin`).
    pub time: f64,
    /// Nominal location `x_wr` the robot was commanded to (W), when the data have one.
    pub nominal: Option<Location>,
    /// Odometric location (in the odometry frame O, see the manifest's `frames`).
    pub odometry: Location,
    /// True (or reference) location `x_wr` in W, when known at this step.
    pub truth: Option<Location>,
}

fn push_loc(out: &mut String, l: Option<&Location>) {
    match l {
        Some(l) => {
            let _ = write!(out, ",{},{},{}", l.x, l.y, l.phi);
        }
        None => out.push_str(",,,"),
    }
}

/// Formats the steps as `trajectory.csv` (header line, then one line per step; an unknown
/// location leaves its three fields empty). Numbers use Rust's shortest round-trip format.
pub fn format_trajectory(steps: &[Step]) -> String {
    let mut out = String::with_capacity(64 + steps.len() * 120);
    out.push_str(TRAJECTORY_HEADER);
    out.push('\n');
    for (i, s) in steps.iter().enumerate() {
        let _ = write!(out, "{i},{}", s.time);
        push_loc(&mut out, s.nominal.as_ref());
        push_loc(&mut out, Some(&s.odometry));
        push_loc(&mut out, s.truth.as_ref());
        out.push('\n');
    }
    out
}

fn parse_loc(path: &Path, line: usize, name: &str, f: &[&str]) -> Result<Option<Location>> {
    let empty = f.iter().filter(|s| s.trim().is_empty()).count();
    if empty == 3 {
        return Ok(None);
    }
    if empty != 0 {
        return Err(DatasetError::parse(
            path,
            line,
            format!("`{name}` has {empty} of its 3 fields empty (all or none)"),
        ));
    }
    Ok(Some(Location {
        x: parse_f64(path, line, &format!("{name}_x"), f[0])?,
        y: parse_f64(path, line, &format!("{name}_y"), f[1])?,
        phi: parse_f64(path, line, &format!("{name}_phi"), f[2])?,
    }))
}

/// Parses `trajectory.csv` (`path` is used in errors only).
///
/// # Errors
/// [`DatasetError::Parse`] naming the line for a wrong header, a wrong number of fields, a
/// step index out of order, a bad number or a last line without a line end (a cut file);
/// [`DatasetError::NonFinite`] for NaN/∞.
pub fn parse_trajectory(path: &Path, text: &str) -> Result<Vec<Step>> {
    crate::io::check_complete(path, text)?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == TRAJECTORY_HEADER => {}
        Some((_, h)) => {
            return Err(DatasetError::parse(
                path,
                1,
                format!(
                    "expected the header `{TRAJECTORY_HEADER}`, found `{}`",
                    h.trim()
                ),
            ));
        }
        None => return Err(DatasetError::parse(path, 1, "empty file (no header)")),
    }
    let mut steps = Vec::new();
    for (i, raw) in lines {
        let line = i + 1;
        let raw = raw.trim_end_matches('\r');
        if raw.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = raw.split(',').collect();
        if f.len() != 11 {
            return Err(DatasetError::parse(
                path,
                line,
                format!("expected 11 comma-separated fields, found {}", f.len()),
            ));
        }
        let step = parse_usize(path, line, "step", f[0])?;
        if step != steps.len() {
            return Err(DatasetError::parse(
                path,
                line,
                format!("step {step} out of order (expected {})", steps.len()),
            ));
        }
        let time = parse_f64(path, line, "time", f[1])?;
        let nominal = parse_loc(path, line, "nominal", &f[2..5])?;
        let odometry = parse_loc(path, line, "odometry", &f[5..8])?
            .ok_or_else(|| DatasetError::parse(path, line, "the odometric location is required"))?;
        let truth = parse_loc(path, line, "true", &f[8..11])?;
        steps.push(Step {
            time,
            nominal,
            odometry,
            truth,
        });
    }
    Ok(steps)
}
