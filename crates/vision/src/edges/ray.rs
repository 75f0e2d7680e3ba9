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
//! [`edge_ray`] assumes a level camera (columns are verticals). For a tilted or rolled
//! camera, [`edge_ray_tilted`] uses the vertical vanishing point `vp` (homogeneous
//! undistorted pixels: known from the camera's rotation through
//! [`vertical_vanishing_point`], or estimated by the detector): the up direction in the
//! camera frame is `d = K⁻¹ vp` (sign chosen so that it points to smaller rows), the edge's
//! line `l` back-projects to the plane of normal `n = Kᵀ l`, which contains `d`; its
//! horizontal direction `h = n × d` (sign towards the front) gives
//!
//! ```text
//! θ = atan2(h·left, h·fwd),  fwd = z_c − (z_c·d) d (normalised),  left = d × fwd
//! ```
//!
//! the bearing in the *levelled* camera frame (x forward along the optical axis projected
//! on the horizontal plane, y left). For `vp = (0, 1, 0)` it is `atan((u0 − u)/f)`. σθ is
//! propagated from the line's covariance (column at its centroid row and slope) by central
//! differences.

use cps_spmodel::{EntityKind, Location, UncertainLocation};
use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};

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

/// The bearing θ (rad) of the vertical plane through the line `u = a + b (v − v_line)`
/// (undistorted px) for a camera with intrinsics `k` and up direction `d` (camera frame,
/// unit, pointing to smaller rows); module docs.
fn tilted_bearing(k: &Matrix3<f64>, d: &Vector3<f64>, a: f64, b: f64, v_line: f64) -> f64 {
    // the line through (a, v_line) with direction (b, 1): l = p × q in homogeneous pixels
    let p = Vector3::new(a, v_line, 1.0);
    let q = Vector3::new(a + b, v_line + 1.0, 1.0);
    let n = k.transpose() * p.cross(&q);
    let mut h = n.cross(d);
    let z = Vector3::z();
    let fwd = (z - d * z.dot(d)).normalize();
    let left = d.cross(&fwd);
    if h.dot(&fwd) < 0.0 {
        h = -h;
    }
    h.dot(&left).atan2(h.dot(&fwd))
}

/// The projection ray of `edge` for a tilted or rolled camera whose vertical vanishing
/// point is `vp` (homogeneous undistorted pixel coordinates; `(0, 1, 0)` is level): the
/// bearing of the vertical plane through the edge in the levelled camera frame (module
/// docs), σθ from the edge's line covariance, `σy = 0`.
///
/// # Errors
/// The camera's validation errors; [`VisionError::NonFiniteEdgeInput`] for a NaN edge, a
/// zero or non-finite `vp`, or an up direction along the optical axis.
pub fn edge_ray_tilted(
    edge: &VerticalEdge,
    camera: &Camera,
    vp: &[f64; 3],
) -> Result<UncertainLocation> {
    camera.validate()?;
    let fp = camera.focal_length_pixels();
    let (cx, cy) = (camera.sensor.cx, camera.sensor.cy);
    let k = Matrix3::new(fp.x, 0.0, cx, 0.0, fp.y, cy, 0.0, 0.0, 1.0);
    let bad = VisionError::NonFiniteEdgeInput {
        what: "vanishing point or edge line",
    };
    let kinv = k.try_inverse().ok_or(VisionError::NonFiniteEdgeInput {
        what: "camera intrinsics",
    })?;
    let mut d = kinv * Vector3::from(*vp);
    let dn = d.norm();
    if !(dn.is_finite() && dn > 0.0) {
        return Err(bad);
    }
    d /= dn;
    if d.y > 0.0 {
        d = -d;
    }
    if d.z.abs() > 0.999 {
        return Err(bad);
    }
    let (a, b, v0) = (edge.line_column, edge.line_slope, edge.line_row);
    if !(a.is_finite() && b.is_finite() && v0.is_finite()) {
        return Err(bad);
    }
    let theta = tilted_bearing(&k, &d, a, b, v0);
    // σθ² = gᵀ C g, g = ∂θ/∂(a, b) by central differences
    let (ha, hb) = (1e-3, 1e-6);
    let g = Vector2::new(
        (tilted_bearing(&k, &d, a + ha, b, v0) - tilted_bearing(&k, &d, a - ha, b, v0))
            / (2.0 * ha),
        (tilted_bearing(&k, &d, a, b + hb, v0) - tilted_bearing(&k, &d, a, b - hb, v0))
            / (2.0 * hb),
    );
    let c = nalgebra::Matrix2::from_row_slice(&edge.line_cov);
    let var = (g.transpose() * c * g)[(0, 0)].max(0.0);
    if !(theta.is_finite() && var.is_finite()) {
        return Err(bad);
    }
    let cov = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, var]);
    Ok(UncertainLocation::centered(
        Location::new(0.0, 0.0, theta),
        EntityKind::Edge,
        cov,
    )?)
}
