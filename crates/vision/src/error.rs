//! The crate's error type. Each part of the crate adds its variants in its own section.

use thiserror::Error;

/// Errors of cps-vision.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum VisionError {
    // ---- camera model and Tsai calibration (camera.rs, calib/) ----
    /// A camera parameter is NaN or infinite.
    #[error("non-finite camera parameter {name}")]
    NonFiniteParameter {
        /// The parameter's name.
        name: &'static str,
    },

    // ---- calibration targets, rig, laser–camera calibration (target/, rig.rs) ----

    // ---- vertical edges and rays (edges/) ----

    // ---- shared ----
    /// An error of the SPmodel layer (invalid covariance, …).
    #[error(transparent)]
    SpModel(#[from] cps_spmodel::SpError),
}
