//! The crate's error type.

use std::path::PathBuf;

use thiserror::Error;

/// Errors of the simulator. Bad scenarios are reported with the offending element.
#[derive(Debug, Error)]
pub enum SimError {
    /// The scenario file could not be read.
    #[error("cannot read scenario {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The scenario text is not valid TOML for a [`crate::Scenario`] (the message of the
    /// TOML parser names line and column).
    #[error("cannot parse scenario {path}: {message}")]
    Parse {
        /// The file (or `<string>` when parsed from memory).
        path: PathBuf,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A parameter of the scenario is out of its range or not finite.
    #[error("invalid scenario parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Dotted name of the parameter (e.g. `laser.beams`).
        name: String,
        /// The offending value, as text.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A rectangle of the world description is empty, inverted or non-finite.
    #[error("invalid rectangle {index} in world.{list}: {rect:?}")]
    InvalidRectangle {
        /// Which list (`free`, `solid`, `opening`, `door`).
        list: &'static str,
        /// Index in that list.
        index: usize,
        /// The rectangle `[x0, y0, x1, y1]`.
        rect: [f64; 4],
    },
    /// The world has no free space, or no walls.
    #[error("the world is degenerate: {0}")]
    DegenerateWorld(String),
    /// A trajectory waypoint (or the straight path between two of them) is not in free space
    /// with the required clearance.
    #[error("trajectory waypoint {index} at ({x:.3}, {y:.3}) m: {reason}")]
    BadWaypoint {
        /// Index of the waypoint (0 is the start).
        index: usize,
        /// x (m).
        x: f64,
        /// y (m).
        y: f64,
        /// What is wrong.
        reason: String,
    },
    /// The camera model rejected a configuration or a projection.
    #[error("camera {camera}: {message}")]
    Camera {
        /// Camera name.
        camera: String,
        /// What failed.
        message: String,
    },
    /// Writing the dataset failed.
    #[error("cannot write dataset: {0}")]
    Dataset(String),
    /// Writing an output file (e.g. the map picture) failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, SimError>;
