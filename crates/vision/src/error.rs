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
    /// A camera or sensor parameter is outside its valid range (f ≤ 0, dx ≤ 0, sx ≤ 0, a
    /// rotation that is not orthonormal, …).
    #[error("camera parameter {name} = {value} is out of range")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A point is not in front of the camera (`z_c ≤ 0` in the camera frame, mm).
    #[error("point at z_c = {zc} mm is not in front of the camera")]
    BehindCamera {
        /// The point's depth in the camera frame \[mm\].
        zc: f64,
    },
    /// An undistorted sensor radius lies beyond the fold of a negative κ1: no distorted
    /// point maps onto it (radii in mm on the sensor).
    #[error("undistorted radius {ru} mm is beyond the distortion fold at {max} mm")]
    BeyondDistortionFold {
        /// The undistorted radius \[mm\].
        ru: f64,
        /// The largest undistorted radius the model reaches \[mm\].
        max: f64,
    },
    /// A calibration point (world or image coordinate) is NaN or infinite.
    #[error("non-finite calibration point at index {index}{}", of_view(*.view))]
    NonFinitePoint {
        /// Index of the view (`None` for single-view data).
        view: Option<usize>,
        /// Index of the point in its view.
        index: usize,
    },
    /// The world and image point lists of a view differ in length.
    #[error("{}{world} world points but {image} image points", view_prefix(*.view))]
    PointCountMismatch {
        /// Index of the view (`None` for single-view data).
        view: Option<usize>,
        /// Number of world points.
        world: usize,
        /// Number of image points.
        image: usize,
    },
    /// Fewer calibration points (or views) than the method needs.
    #[error("{method} needs at least {needed} points, got {got}")]
    TooFewPoints {
        /// The calibration method.
        method: &'static str,
        /// The minimum.
        needed: usize,
        /// How many were given.
        got: usize,
    },
    /// Coplanar calibration was given a point off the `z_w = 0` plane.
    #[error("coplanar calibration: point {index}{} has z_w = {z} mm, not 0", of_view(*.view))]
    NotCoplanar {
        /// Index of the view (`None` for single-view data).
        view: Option<usize>,
        /// Index of the point.
        index: usize,
        /// Its `z_w` \[mm\].
        z: f64,
    },
    /// The calibration data do not determine the camera (Ty ≈ 0, plane seen head-on,
    /// collinear points, rank-deficient linear system, handedness problem, …).
    #[error("degenerate calibration data: {reason}")]
    DegenerateCalibration {
        /// Why the estimate is undetermined.
        reason: String,
    },
    /// A nonlinear refinement did not converge; the best estimate is kept.
    #[error("{stage}: the optimisation did not converge ({reason})")]
    NoConvergence {
        /// The calibration stage.
        stage: &'static str,
        /// What the solver reported.
        reason: String,
        /// The best camera found.
        best: Box<crate::camera::Camera>,
    },
    /// A Willson-format calibration file could not be read.
    #[error("cannot read calibration file {file}: {source}")]
    CalibrationIo {
        /// The file.
        file: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A line of a Willson-format calibration file is malformed.
    #[error("{file}:{line}: {message}")]
    CalibrationParse {
        /// The file (or `<string>`).
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },

    // ---- calibration targets, rig, laser–camera calibration (target/, rig.rs) ----
    /// An image is empty or too small for the target detector (its size is given).
    #[error("image of {width}x{height} px too small for target detection (min {min}x{min})")]
    TargetImageTooSmall {
        /// Image width in pixels.
        width: u32,
        /// Image height in pixels.
        height: u32,
        /// Minimum side in pixels.
        min: u32,
    },
    /// An image file could not be read or decoded (not an image, truncated, …).
    #[error("cannot read image {path}: {reason}")]
    ImageRead {
        /// The file.
        path: String,
        /// What the decoder said.
        reason: String,
    },
    /// A target description is invalid (zero rows, non-positive square size, …).
    #[error("invalid target description: {reason}")]
    InvalidTarget {
        /// What is wrong.
        reason: String,
    },
    /// The target was not found in an image; `reason` says what was seen instead
    /// (no corner candidates, a partial grid of a given size, a grid of the wrong size, …).
    #[error("target not found in image {image}: {reason}")]
    TargetNotFound {
        /// Index (or name) of the image in the input list; `?` when unknown.
        image: String,
        /// Why the detection failed.
        reason: String,
    },
    /// Calibration from images with failed detections skipped: the target was found in
    /// none of them.
    #[error("the target was found in none of the {images} images; first: {reason}")]
    TargetFoundNowhere {
        /// Number of images given.
        images: usize,
        /// Why the detection failed in the first image.
        reason: String,
    },
    /// Too few observations (views, correspondences, edge sightings) for an estimate.
    #[error("{what}: {found} given, at least {needed} needed")]
    TooFewObservations {
        /// What was counted.
        what: &'static str,
        /// How many were given.
        found: usize,
        /// How many are needed.
        needed: usize,
    },
    /// An input value is NaN or infinite.
    #[error("non-finite input {what} at index {index}")]
    NonFiniteInput {
        /// The kind of input.
        what: &'static str,
        /// Index of the offending item.
        index: usize,
    },
    /// The data do not determine the estimate (singular normal equations: all
    /// observations in one direction, coincident points, …).
    #[error("degenerate configuration: {reason}")]
    Degenerate {
        /// Why the estimate is undetermined.
        reason: String,
    },

    // ---- vertical edges and rays (edges/) ----
    /// The image is smaller than the detector's minimum side (px).
    #[error("image {width}x{height} is too small for edge detection (minimum side {min} px)")]
    ImageTooSmall {
        /// Image width (px).
        width: u32,
        /// Image height (px).
        height: u32,
        /// Minimum accepted side (px).
        min: u32,
    },
    /// An image type the edge detector does not accept (it takes 8/16-bit grey or colour).
    #[error("unsupported image type {color} for edge detection")]
    UnsupportedImage {
        /// The image's colour type, as `image` names it.
        color: String,
    },
    /// An edge-detector or triangulation option is outside its documented range.
    #[error("edge option {name} = {value} is out of range")]
    InvalidEdgeOption {
        /// The option's name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A value feeding the edge / ray computations is NaN or infinite.
    #[error("non-finite value in {what}")]
    NonFiniteEdgeInput {
        /// What held it.
        what: &'static str,
    },
    /// Rays that cannot be triangulated (parallel or fewer than two).
    #[error("degenerate triangulation: {reason}")]
    DegenerateTriangulation {
        /// Why.
        reason: &'static str,
    },

    // ---- shared ----
    /// An error of the SPmodel layer (invalid covariance, …).
    #[error(transparent)]
    SpModel(#[from] cps_spmodel::SpError),
}

/// " of view v" for a view index, nothing for single-view data.
fn of_view(view: Option<usize>) -> String {
    view.map(|v| format!(" of view {v}")).unwrap_or_default()
}

/// "view v: " for a view index, nothing for single-view data.
fn view_prefix(view: Option<usize>) -> String {
    view.map(|v| format!("view {v}: ")).unwrap_or_default()
}
