//! Vertical edges from images as uncertain projection rays (CPS paper §5.1: the monocular
//! experiment localizes the robot from the vertical edges — door frames, wall corners —
//! seen by the central camera; the trinocular rig triangulates them). Long form, with the
//! measured figures: `docs/edges.md` of the workspace.
//!
//! # Method
//!
//! **Pixel space** (one pass over the image, two row buffers, no allocation per pixel):
//!
//! 1. *Row gradient*: binomial smoothing of radius R along the column (`[1 4 6 4 1]` for
//!    R = 2) and a central difference along the row, in 16-bit integers:
//!    `g(r, c) = Σₖ wₖ (I(r+k, c+1) − I(r+k, c−1))`. Smoothing along the edge lowers the
//!    noise without blurring a vertical edge; it is a separable Sobel-type kernel tuned to
//!    verticals, which is why it is written here instead of calling imageproc's
//!    `horizontal_sobel` (3 × 3 only, i16 output image allocated per call, two passes): the
//!    fused loop over a reused row buffer is what keeps a 640 × 480 image well under a
//!    millisecond.
//! 2. *Non-maximum suppression along the row* with the low hysteresis threshold; sub-pixel
//!    peak by the parabola through the three samples, `δ = (g₋ − g₊) / (2 (g₋ − 2g₀ + g₊))`
//!    (exact for an area-sampled step: the central differences of such a step are
//!    `C (½ − t, 1, ½ + t)` for a step at offset t); a point is kept only if its Sobel
//!    gradient is within `max_pixel_angle_deg` of the row (rejects slanted and horizontal
//!    structure early).
//! 3. *Linking* row by row into chains of one polarity: a point joins the active chain
//!    whose predicted column (last column + chain slope × rows) is within
//!    `link_tolerance`; chains survive `max_gap` empty rows. Bending by radial distortion
//!    (a pixel or two over the image height) is followed by construction.
//!
//! **Undistorted space**:
//!
//! 4. Chain points are undistorted with the camera model ([`Camera::undistort_pixel`],
//!    Tsai's closed form); chains that still bend are split where they leave their chord
//!    by more than `split_tolerance` (Douglas–Peucker).
//! 5. Collinear pieces of one polarity separated by up to `merge_gap` rows are merged.
//! 6. Least-squares line `u = a + b (v − v̄)`; kept if a point reached the high hysteresis
//!    threshold, the line is at least `min_length` long and within `max_angle_deg` of the
//!    image of the vertical (the columns for a level camera, the direction to the vertical
//!    vanishing point otherwise, given or estimated: [`VerticalReference`]).
//!
//! **Uncertainty of the column.** For a level camera the column is the mean column `ū` of
//! the n points, with `σ² = k s² / n + σ_floor²`: s² is the residual variance of the free
//! line fit, `k = (Σw)² / Σw²` (2.67, 3.66, 4.43 for R = 1, 2, 3) counts the rows over which
//! the smoothing correlates the point errors, and `σ_floor` the part that does not average
//! out. The Monte Carlo test checks this σ against the errors (NEES).
//!
//! **Rays** ([`edge_ray`], module docs of [`ray`]): `θ = atan((u0 − u)/f)`,
//! `σθ = f σu / (f² + (u − u0)²)`, the SPmodel edge `x_CE = (0, 0, θ)`, `p = (dy, dφ)`,
//! `C = diag(0, σθ²)`; in the robot frame `x_RE = x_RC ⊕ x_CE`.
//!
//! **Trinocular** ([`match_trinocular`], [`triangulate`]): rays of the three cameras that
//! meet at one point (χ² test) are matched and triangulated to a point with covariance.
//!
//! # Example: from an image file to rays
//!
//! ```
//! use cps_spmodel::Location;
//! use cps_vision::camera::{Camera, SensorConstants};
//! use cps_vision::edges::{detect_vertical_edges, edge_ray_in_robot, to_gray, EdgeOptions};
//! use nalgebra::{Matrix3, Vector3};
//!
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/images/york_P1020829_indoor.jpg");
//! let image = image::open(path).unwrap();
//! let gray = to_gray(&image).unwrap();
//! // A level camera: 640 × 480, principal point at the centre, f = 8 mm (≈ 348 px).
//! let sensor = SensorConstants { cx: 319.5, cy: 239.5, ..SensorConstants::default() };
//! let camera = Camera::new(sensor, 8.0, 0.0, Matrix3::identity(), Vector3::zeros()).unwrap();
//! let edges = detect_vertical_edges(&gray, Some(&camera), &EdgeOptions::default()).unwrap();
//! assert!(edges.len() > 20);
//! // The camera 20 cm ahead of the robot's origin, looking forward.
//! let x_rc = Location::new(0.2, 0.0, 0.0);
//! for e in &edges {
//!     let ray = edge_ray_in_robot(e, &camera, &x_rc).unwrap();
//!     assert!(ray.loc.phi.abs() < 1.0 && ray.cov[(1, 1)] > 0.0);
//! }
//! ```

mod detect;
mod input;
mod options;
pub mod ray;
pub mod trinocular;

use image::GrayImage;

pub use detect::{EdgeDetector, MIN_IMAGE_SIDE};
pub use input::to_gray;
pub use options::{EdgeOptions, Polarity, VerticalEdge, VerticalReference};
pub use ray::{
    bearing_from_column, column_from_bearing, edge_ray, edge_ray_in_robot, edge_ray_tilted,
    ray_from_column, ray_in_robot_uncertain, vertical_vanishing_point,
};
pub use trinocular::{
    RigView, Triangulation, TrinocularEdge, TrinocularOptions, match_trinocular, triangulate,
};

use crate::Result;
use crate::camera::Camera;

/// Vertical edges of a grey image: the one-call entry point (builds an [`EdgeDetector`];
/// keep one detector to reuse its buffers over a sequence of images).
///
/// `camera`: undistorts the edge points and gives the principal point; `None` uses pixel
/// coordinates as they are. A blank image gives an empty list (no edge is not an error).
///
/// # Errors
/// [`VisionError::InvalidEdgeOption`](crate::VisionError::InvalidEdgeOption),
/// [`VisionError::ImageTooSmall`](crate::VisionError::ImageTooSmall), the camera's
/// validation errors (NaN parameters).
pub fn detect_vertical_edges(
    image: &GrayImage,
    camera: Option<&Camera>,
    options: &EdgeOptions,
) -> Result<Vec<VerticalEdge>> {
    EdgeDetector::new(options.clone())?.detect(image, camera)
}
