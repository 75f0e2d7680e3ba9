//! # cps-vision
//!
//! Cameras for the CPS experiment: the Tsai camera model and calibration (module
//! [`camera`], [`calib`]), calibration targets found in images and the trinocular rig with
//! the laser–camera calibration ([`target`], [`rig`]), and vertical edges extracted from
//! images as uncertain projection rays ([`edges`]).

pub mod calib;
pub mod camera;
pub mod edges;
mod error;
pub mod rig;
pub mod target;

pub use error::VisionError;

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, VisionError>;
