//! The crate's error type.

use thiserror::Error;

/// Errors of `cps-laser`. Bad input is reported with the offending value, never a panic.
#[derive(Debug, Error)]
pub enum LaserError {
    /// Explicit beam angles and ranges differ in length.
    #[error("scan has {angles} beam angles but {ranges} ranges")]
    LengthMismatch {
        /// Number of explicit beam angles.
        angles: usize,
        /// Number of ranges.
        ranges: usize,
    },
    /// Beam angles that are not finite or not strictly increasing.
    #[error("invalid beam angle at beam {index}: {reason}")]
    InvalidAngles {
        /// The first offending beam.
        index: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// A scan parameter (range limits, noise, sensor location) out of its domain.
    #[error("invalid scan parameter {name} = {value}")]
    InvalidScanParameter {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A segmentation option out of its documented range.
    #[error("invalid segmentation option {name} = {value}")]
    InvalidOption {
        /// The option's field name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A log line with fewer fields than its message type needs.
    #[error("line {line}: {message} message truncated: needs {expected} fields, found {found}")]
    Truncated {
        /// 1-based line number in the log.
        line: usize,
        /// Message type (`FLASER`, `ODOM`, ...).
        message: String,
        /// Fields needed.
        expected: usize,
        /// Fields found.
        found: usize,
    },
    /// A log field that does not parse as the number it must be.
    #[error("line {line}: {message} field {field}: cannot parse {token:?}")]
    BadField {
        /// 1-based line number in the log.
        line: usize,
        /// Message type.
        message: String,
        /// 0-based field index (the message name is field 0).
        field: usize,
        /// The offending token.
        token: String,
    },
    /// Reading the log failed (file missing, broken gzip stream, invalid UTF-8).
    #[error("reading {what} (at line {line}): {source}")]
    Io {
        /// File name or "stream".
        what: String,
        /// Line reached when it failed (0 before the first line).
        line: usize,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Scan matching found no usable alignment (too few correspondences, singular
    /// information).
    #[error("scan matching failed: {reason}")]
    ScanMatch {
        /// Why.
        reason: String,
    },
    /// An SPmodel construction failed (should not happen for finite data).
    #[error(transparent)]
    Sp(#[from] cps_spmodel::SpError),
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, LaserError>;
