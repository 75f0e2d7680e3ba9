//! Vertical edges as projection rays: SPmodel edge entities from the optical centre.
//!
//! # Frames
//!
//! The 2D camera frame C has its origin at the optical centre, **x forward** along the
//! optical axis (projected on the floor plane), **y to the left**, angles counter-clockwise
//! (the 3D Tsai camera frame has x right, y down, z forward: `x_2D = z_c`, `y_2D = −x_c`).
//! A vertical edge at undistorted column `u` lies on the vertical plane through the optical
//! centre with bearing
//!
//! ```text
//! θ = atan((u0 − u) / f)          (u0: principal point column, f: focal length in px)
//! σθ = |∂θ/∂u| σu = f σu / (f² + (u − u0)²)
//! ```
//!
//! (DESIGN.md, appendix; Castellanos et al., CPS paper §5.1). The ray is the edge entity
//! `x_CE = (0, 0, θ)` with `p_E = (dy, dφ)` and `C_E = diag(σy², σθ²)`. The ray passes
//! through the optical centre by construction, so the default `σy = 0`: its whole
//! uncertainty is the bearing, and a pairing with a map point P (`y` of P in E's frame)
//! gets the variance `σy² + d² σθ²`, d the range to P — the implicit measurement equation
//! weighs the bearing error by the range, as the paper's EIF does. A non-zero `σy` (m)
//! models uncertainty of the optical centre.
//!
//! In the robot frame R, with the camera at `x_RC` on the robot (from the rig calibration):
//! `x_RE = x_RC ⊕ x_CE`, and `p_E`, `C_E` are unchanged (they live in E's own frame). With
//! an uncertain `x_RC` the covariance grows by the reference-change term
//! ([`UncertainLocation::compose_uncertain`]).
//!
//! Rays assume a level camera (columns are verticals). For a tilted camera the detector
//! still finds the edges (through the vertical vanishing point), but the bearing of the
//! vertical plane then depends on the tilt; [`edge_ray`] uses the column at the principal
//! point's row, which is exact only for a level camera.

use cps_spmodel::{EntityKind, Location, UncertainLocation};
use nalgebra::{DMatrix, Vector3};

use super::VerticalEdge;
use crate::camera::Camera;
use crate::{Result, VisionError};

/// Bearing `θ` (rad) and its σ (rad) of a vertical edge at undistorted column `u` (px) with
/// σ `sigma_u` (px), for principal point column `u0` (px) and focal length `f` (px).
///
/// ```
/// let (t, s) = cps_vision::edges::bearing_from_column(300.0, 0.1, 320.0, 600.0);
/// assert!((t - (20.0f64 / 600.0).atan()).abs() < 1e-12);
/// assert!((s - 0.1 * 600.0 / (600.0f64.powi(2) + 400.0)).abs() < 1e-15);
/// ```
pub fn bearing_from_column(u: f64, sigma_u: f64, u0: f64, f: f64) -> (f64, f64) {
    let du = u - u0;
    ((u0 - u).atan2(f), sigma_u.abs() * f / (f * f + du * du))
}

/// The column (px) at which a vertical plane of bearing `theta` (rad) is imaged (the
/// inverse of [`bearing_from_column`]).
pub fn column_from_bearing(theta: f64, u0: f64, f: f64) -> f64 {
    u0 - f * theta.tan()
}

/// A projection ray in the 2D camera frame from a column, its σ (px), the principal point
/// column `u0` and focal length `f` (px), and the σ of the ray's offset `sigma_y` (m; 0 for
/// a ray exactly through the optical centre).
///
/// # Errors
/// [`VisionError::NonFiniteEdgeInput`] for NaN/∞ input or `f ≤ 0`.
pub fn ray_from_column(
    u: f64,
    sigma_u: f64,
    u0: f64,
    f: f64,
    sigma_y: f64,
) -> Result<UncertainLocation> {
    if !(u.is_finite()
        && sigma_u.is_finite()
        && u0.is_finite()
        && f.is_finite()
        && f > 0.0
        && sigma_y.is_finite())
    {
        return Err(VisionError::NonFiniteEdgeInput {
            what: "ray column, σ, principal point or focal length",
        });
    }
    let (theta, s) = bearing_from_column(u, sigma_u, u0, f);
    let cov = DMatrix::from_row_slice(2, 2, &[sigma_y * sigma_y, 0.0, 0.0, s * s]);
    Ok(UncertainLocation::centered(
        Location::new(0.0, 0.0, theta),
        EntityKind::Edge,
        cov,
    )?)
}

/// The projection ray of `edge` in the camera's 2D frame C (x forward, y left), with
/// `σy = 0` (see the module docs). The column is the edge's `column`, the principal point
/// and the horizontal focal length (`f sx / d'x`) are the camera's.
///
/// # Errors
/// The camera's validation errors; [`VisionError::NonFiniteEdgeInput`] for a NaN edge.
///
/// ```
/// use cps_vision::camera::{Camera, SensorConstants};
/// use cps_vision::edges::{edge_ray, EdgeOptions, EdgeDetector};
/// use nalgebra::{Matrix3, Vector3};
/// let cam = Camera::new(SensorConstants::default(), 8.0, 0.0, Matrix3::identity(), Vector3::zeros()).unwrap();
/// let mut img = image::GrayImage::from_pixel(512, 400, image::Luma([50u8]));
/// for v in 0..400 { for u in 300..512 { img.put_pixel(u, v, image::Luma([180])); } }
/// let edges = EdgeDetector::new(EdgeOptions::default()).unwrap().detect(&img, Some(&cam)).unwrap();
/// let ray = edge_ray(&edges[0], &cam).unwrap();
/// assert!(ray.loc.phi < 0.0); // right of the principal point (258): clockwise bearing
/// ```
pub fn edge_ray(edge: &VerticalEdge, camera: &Camera) -> Result<UncertainLocation> {
    camera.validate()?;
    let f = camera.focal_length_pixels().x;
    ray_from_column(edge.column, edge.sigma_column, camera.sensor.cx, f, 0.0)
}

/// The projection ray of `edge` in the robot frame R, for the camera at `x_rc` on the
/// robot (exact): `x_RE = x_RC ⊕ x_CE`, `p`, `C` unchanged.
///
/// # Errors
/// As [`edge_ray`].
pub fn edge_ray_in_robot(
    edge: &VerticalEdge,
    camera: &Camera,
    x_rc: &Location,
) -> Result<UncertainLocation> {
    Ok(edge_ray(edge, camera)?.in_reference(x_rc))
}

/// A camera-frame ray moved to the robot frame through an uncertain camera location
/// `l_rc` (kind [`EntityKind::Robot`], centred), independent of the ray.
///
/// # Errors
/// SPmodel dimension errors (`l_rc` or `ray_c` of the wrong size).
pub fn ray_in_robot_uncertain(
    ray_c: &UncertainLocation,
    l_rc: &UncertainLocation,
) -> Result<UncertainLocation> {
    Ok(l_rc.compose_uncertain(ray_c, None)?)
}

/// The vertical vanishing point of a camera in homogeneous undistorted pixel coordinates,
/// given the world's up direction `up_w` in the camera's world frame (for
/// [`VerticalReference::VanishingPoint`](super::VerticalReference::VanishingPoint)):
/// `d_c = R up_w`, `vp = (fx d_x + Cx d_z, fy d_y + Cy d_z, d_z)`.
///
/// # Errors
/// The camera's validation errors; [`VisionError::NonFiniteEdgeInput`] for a zero or
/// non-finite `up_w`.
pub fn vertical_vanishing_point(camera: &Camera, up_w: &Vector3<f64>) -> Result<[f64; 3]> {
    camera.validate()?;
    let n = up_w.norm();
    if !(n.is_finite() && n > 0.0) {
        return Err(VisionError::NonFiniteEdgeInput {
            what: "up direction",
        });
    }
    let d = camera.r * (up_w / n);
    let fp = camera.focal_length_pixels();
    let (cx, cy) = (camera.sensor.cx, camera.sensor.cy);
    Ok([fp.x * d.x + cx * d.z, fp.y * d.y + cy * d.z, d.z])
}
