//! The crate's error type: every variant names the file (and the line or item) at fault.

use std::path::PathBuf;

use thiserror::Error;

/// Errors of reading, writing, validating and importing datasets.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// The file system refused an operation on `path`.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file the manifest requires (or the manifest itself) does not exist.
    #[error("{}: missing file", path.display())]
    MissingFile {
        /// The missing file.
        path: PathBuf,
    },
    /// The manifest announces a format or version this reader does not know.
    #[error("{}: unknown dataset format {found:?} (this reader reads {expected:?})", path.display())]
    UnknownVersion {
        /// The manifest.
        path: PathBuf,
        /// What the manifest says (`format/version`).
        found: String,
        /// What this reader understands.
        expected: String,
    },
    /// A file could not be parsed at `line` (1-based; 0 when the position is unknown).
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 if unknown).
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// A number is NaN or ±∞.
    #[error("{}: {at}: non-finite value in `{field}`", path.display())]
    NonFinite {
        /// The file (or the in-memory part, e.g. `trajectory.csv` before writing).
        path: PathBuf,
        /// Where in the file: `line 12` or `vertical_edges[3]`.
        at: String,
        /// The field holding the value.
        field: String,
    },
    /// A per-step file has a number of records that differs from the manifest's step count.
    #[error("{}: {found} records, but the manifest says {expected} steps", path.display())]
    StepCount {
        /// The file.
        path: PathBuf,
        /// The manifest's step count.
        expected: usize,
        /// The number of records found.
        found: usize,
    },
    /// A value is well-formed but inconsistent (unknown camera, step out of range, bad
    /// covariance, decreasing time, ...).
    #[error("{}: {at}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Where in the file: `line 12` or `map.vertical_edges[3]`.
        at: String,
        /// What was wrong.
        message: String,
    },
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        let path = path.into();
        if source.kind() == std::io::ErrorKind::NotFound {
            DatasetError::MissingFile { path }
        } else {
            DatasetError::Io { path, source }
        }
    }

    pub(crate) fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        DatasetError::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }

    pub(crate) fn invalid(
        path: impl Into<PathBuf>,
        at: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        DatasetError::Invalid {
            path: path.into(),
            at: at.into(),
            message: message.into(),
        }
    }

    pub(crate) fn non_finite(
        path: impl Into<PathBuf>,
        at: impl Into<String>,
        field: impl Into<String>,
    ) -> Self {
        DatasetError::NonFinite {
            path: path.into(),
            at: at.into(),
            field: field.into(),
        }
    }

    pub(crate) fn json(path: impl Into<PathBuf>, e: &serde_json::Error) -> Self {
        DatasetError::Parse {
            path: path.into(),
            line: e.line(),
            message: e.to_string(),
        }
    }
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, DatasetError>;
