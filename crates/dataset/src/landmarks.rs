//! `landmarks.csv`: range–bearing measurements of identified landmarks.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};
use crate::io::{parse_f64, parse_usize};

/// The CSV header of `landmarks.csv`.
pub const LANDMARKS_HEADER: &str = "step,time,landmark,barcode,range,bearing";

/// One range–bearing measurement of a landmark.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeBearing {
    /// Step index the measurement belongs to.
    pub step: usize,
    /// Measurement time (s, relative to `time_origin`); may differ slightly from the step's.
    pub time: f64,
    /// Identifier of the map's vertical edge (kind landmark) observed.
    pub landmark: u32,
    /// The raw barcode read, when the sensor reads barcodes.
    pub barcode: Option<u32>,
    /// Range from the sensor (m).
    pub range: f64,
    /// Bearing in the sensor frame (rad, counter-clockwise from its x axis).
    pub bearing: f64,
}

/// Formats measurements as `landmarks.csv`.
pub fn format_landmarks(ms: &[RangeBearing]) -> String {
    let mut out = String::with_capacity(48 + ms.len() * 48);
    out.push_str(LANDMARKS_HEADER);
    out.push('\n');
    for m in ms {
        let _ = write!(out, "{},{},{},", m.step, m.time, m.landmark);
        if let Some(b) = m.barcode {
            let _ = write!(out, "{b}");
        }
        let _ = writeln!(out, ",{},{}", m.range, m.bearing);
    }
    out
}

/// Parses `landmarks.csv` (`path` is used in errors only).
///
/// # Errors
/// [`DatasetError::Parse`] / [`DatasetError::NonFinite`] naming the line.
pub fn parse_landmarks(path: &Path, text: &str) -> Result<Vec<RangeBearing>> {
    crate::io::check_complete(path, text)?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == LANDMARKS_HEADER => {}
        _ => {
            return Err(DatasetError::parse(
                path,
                1,
                format!("expected the header `{LANDMARKS_HEADER}`"),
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
        if f.len() != 6 {
            return Err(DatasetError::parse(
                path,
                line,
                format!("expected 6 comma-separated fields, found {}", f.len()),
            ));
        }
        let landmark = parse_usize(path, line, "landmark", f[2])?;
        let landmark = u32::try_from(landmark)
            .map_err(|_| DatasetError::parse(path, line, "landmark id too large"))?;
        let barcode = if f[3].trim().is_empty() {
            None
        } else {
            let b = parse_usize(path, line, "barcode", f[3])?;
            Some(
                u32::try_from(b)
                    .map_err(|_| DatasetError::parse(path, line, "barcode too large"))?,
            )
        };
        out.push(RangeBearing {
            step: parse_usize(path, line, "step", f[0])?,
            time: parse_f64(path, line, "time", f[1])?,
            landmark,
            barcode,
            range: parse_f64(path, line, "range", f[4])?,
            bearing: parse_f64(path, line, "bearing", f[5])?,
        });
    }
    Ok(out)
}
