//! The trinocular rig and the laser–camera calibration.
//!
//! # Camera locations in the robot frame (paper §2, Fig. 1)
//!
//! Each camera is calibrated from a pattern whose pose in the robot frame R was measured.
//! The pattern stands vertical; its placement is the planar location `x_RP = (x, y, φ)` of
//! its origin (corner 0) projected on the floor plane, with φ the heading of the board's
//! normal pointing *into* the board (away from the camera), and the height `z` of corner 0.
//! The pattern's 3D axes in R are then `x_P = (sin φ, −cos φ, 0)` (to the camera's right),
//! `y_P = (0, 0, −1)` (down), `z_P = (cos φ, sin φ, 0)`.
//!
//! The calibrated camera maps pattern points with `p_c = R p_w + T` (Tsai): its centre is
//! `c = −Rᵀ T` and its optical axis `a = Rᵀ e₃` in the pattern frame. In the pattern's
//! planar frame (x along `z_P`, y along −`x_P`) the camera's planar location is
//!
//! ```text
//! x_PC = ( c_z, −c_x, atan2(−a_x, a_z) ),      x_RC = x_RP ⊕ x_PC
//! ```
//!
//! with the 2D SPmodel convention of the camera frame: x forward along the optical axis, y to
//! the left, φ counter-clockwise. Its covariance combines the pattern placement's and the
//! camera pose's: the extrinsic pose is re-estimated from the detected corners by
//! Gauss–Newton (intrinsics fixed) with `C_pose = σ² (JᵀJ)⁻¹` (σ the corner noise) and
//! mapped to `x_PC` by a numerical Jacobian; then through `J1⊕`, `J2⊕`. The result is an
//! SPmodel [`UncertainLocation`] of kind Robot, whose perturbation is expressed in the
//! camera's own frame (`x_RC = x̂_RC ⊕ p`).
//!
//! Relative locations between cameras `x_CiCj = ⊖x_RCi ⊕ x_RCj` come from
//! [`UncertainLocation::relative_to`] (the cameras are taken as independent).
//!
//! # Laser–camera calibration (paper §2, Fig. 2)
//!
//! A vertical edge is seen by the camera as a bearing θᵢ (σθ) in the camera's planar frame
//! and by the laser as a point pᵢ (covariance Cᵢ) in the laser frame. With the laser's
//! location relative to the camera `x_CL = (x, y, φ)` the point in the camera frame is
//! `qᵢ = x_CL ⊕ pᵢ`, and the point must lie on the ray (the SPmodel ray–point pairing,
//! binding `[0 1 0]`):
//!
//! ```text
//! fᵢ(x_CL) = −sin θᵢ · qᵢ,ₓ + cos θᵢ · qᵢ,ᵧ = 0,      var fᵢ = ρᵢ² σθ² + gᵢ Cᵢ gᵢᵀ
//! ```
//!
//! with ρᵢ = cos θᵢ qᵢ,ₓ + sin θᵢ qᵢ,ᵧ the range along the ray and gᵢ = (−sin θᵢ, cos θᵢ) R(φ).
//! The weighted least-squares estimate is started by a scan over φ (for a fixed φ the
//! problem is linear in x, y) and refined by Gauss–Newton; its covariance is
//! `(Σ Jᵢᵀ Jᵢ / var fᵢ)⁻¹`, mapped to the SPmodel perturbation of `x_CL`. The solver is
//! written here (3 parameters, closed-form Jacobians, no starting guess needed) rather than
//! with `levenberg-marquardt`, whose set-up would be longer than the solver.

use cps_spmodel::{EntityKind, Location, UncertainLocation, j2_compose, normalize_angle};
use nalgebra::{DMatrix, Matrix2, Matrix3, Matrix6, Point3, Rotation3, Vector2, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::target::TargetDetection;
use crate::{Result, VisionError};

/// Where a vertical calibration pattern stood in the robot frame (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PatternPlacement {
    /// Planar location of the pattern's corner 0 on the floor, heading of the normal into
    /// the board (robot frame; mm and rad).
    pub x_rp: Location,
    /// Height of corner 0 in the robot frame (mm); it does not enter the planar location.
    pub z: f64,
    /// Covariance of the additive error of `(x, y, φ)` of the placement (mm², rad²).
    pub cov: Matrix3<f64>,
}

impl PatternPlacement {
    /// The pattern's 3D pose in the robot frame: rotation (columns `x_P`, `y_P`, `z_P`) and the
    /// position of corner 0.
    pub fn pose_in_robot(&self) -> (Matrix3<f64>, Vector3<f64>) {
        let (s, c) = self.x_rp.phi.sin_cos();
        let r = Matrix3::new(s, 0.0, c, -c, 0.0, s, 0.0, -1.0, 0.0);
        (r, Vector3::new(self.x_rp.x, self.x_rp.y, self.z))
    }

    /// The transform from this pattern's frame to a common frame whose pattern is `base`:
    /// `(R, t)` with `p_base = R p_self + t` (both in 3D pattern coordinates). Used by the
    /// three-position procedure to express all corners in one frame.
    pub fn to_frame_of(&self, base: &PatternPlacement) -> (Matrix3<f64>, Vector3<f64>) {
        let (ra, ta) = self.pose_in_robot();
        let (rb, tb) = base.pose_in_robot();
        (rb.transpose() * ra, rb.transpose() * (ta - tb))
    }
}

/// The planar location `x_PC` of a camera in the pattern's planar frame (module docs).
pub fn camera_location_in_pattern(r: &Matrix3<f64>, t: &Vector3<f64>) -> Location {
    let c = -(r.transpose() * t);
    let a = r.transpose() * Vector3::z();
    Location::new(c.z, -c.x, (-a.x).atan2(a.z))
}

/// Maps the covariance of the additive error of a location to the covariance of its
/// SPmodel perturbation (`x = x̂ ⊕ p`, so `p ≈ J2⊕{x̂, 0}⁻¹ δ`).
pub fn additive_to_perturbation(x: &Location, cov_add: &Matrix3<f64>) -> Matrix3<f64> {
    let j = j2_compose(x, &Location::new(0.0, 0.0, 0.0)).transpose(); // inverse of a rotation
    let c = j * cov_add * j.transpose();
    0.5 * (c + c.transpose())
}

fn to_dmatrix(m: &Matrix3<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(3, 3, |i, j| m[(i, j)])
}

/// Reprojection residuals of a detection for a camera with its pose perturbed by
/// `(ω, δ)`: `R' = exp([ω]×) R`, `T' = T + δ`.
fn residuals(
    cam: &Camera,
    det: &TargetDetection,
    d: &Vector6<f64>,
    out: &mut Vec<f64>,
) -> Result<()> {
    let rot = Rotation3::new(Vector3::new(d[0], d[1], d[2]));
    let mut c = cam.clone();
    c.r = rot.matrix() * cam.r;
    c.t = cam.t + Vector3::new(d[3], d[4], d[5]);
    out.clear();
    for (p, w) in det.image_points.iter().zip(&det.world_points) {
        let q = c.project(w)?;
        out.push(q.x - p.x);
        out.push(q.y - p.y);
    }
    Ok(())
}

fn pose_jacobian(cam: &Camera, det: &TargetDetection) -> Result<(DMatrix<f64>, Vec<f64>)> {
    let n = 2 * det.image_points.len();
    let mut r0 = Vec::with_capacity(n);
    residuals(cam, det, &Vector6::zeros(), &mut r0)?;
    let mut j = DMatrix::zeros(n, 6);
    let mut rp = Vec::with_capacity(n);
    let mut rm = Vec::with_capacity(n);
    for k in 0..6 {
        let h = if k < 3 { 1e-6 } else { 1e-4 };
        let mut d = Vector6::zeros();
        d[k] = h;
        residuals(cam, det, &d, &mut rp)?;
        d[k] = -h;
        residuals(cam, det, &d, &mut rm)?;
        for i in 0..n {
            j[(i, k)] = (rp[i] - rm[i]) / (2.0 * h);
        }
    }
    Ok((j, r0))
}

/// Re-estimates a camera's pose (R, T) relative to a detected target by Gauss–Newton on the
/// reprojection error, intrinsics fixed, starting from the camera's own pose. Returns the
/// refined camera and the 6 × 6 covariance of its pose perturbation `(ω, δ)` for corner
/// noise `sigma_px` (pixels; if `None`, σ is estimated from the residuals).
///
/// # Errors
/// [`VisionError::TooFewObservations`] for fewer than 4 corners,
/// [`VisionError::Degenerate`] when the normal equations are singular, and the camera
/// model's projection errors.
pub fn refine_pose(
    camera: &Camera,
    det: &TargetDetection,
    sigma_px: Option<f64>,
) -> Result<(Camera, Matrix6<f64>)> {
    let n = det.image_points.len().min(det.world_points.len());
    if n < 4 {
        return Err(VisionError::TooFewObservations {
            what: "target corners for a camera pose",
            found: n,
            needed: 4,
        });
    }
    for (i, p) in det.image_points.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Err(VisionError::NonFiniteInput {
                what: "image point",
                index: i,
            });
        }
    }
    let mut cam = camera.clone();
    let mut jtj = Matrix6::zeros();
    let mut res = Vec::new();
    for _ in 0..20 {
        let (j, r) = pose_jacobian(&cam, det)?;
        let jt = j.transpose();
        let a = &jt * &j;
        let b = &jt * nalgebra::DVector::from_vec(r.clone());
        jtj = Matrix6::from_fn(|i, k| a[(i, k)]);
        let g = Vector6::from_fn(|i, _| b[i]);
        let Some(step) = jtj.cholesky().map(|c| c.solve(&(-g))) else {
            return Err(VisionError::Degenerate {
                reason: "camera pose normal equations are singular".into(),
            });
        };
        let rot = Rotation3::new(Vector3::new(step[0], step[1], step[2]));
        cam.r = rot.matrix() * cam.r;
        cam.t += Vector3::new(step[3], step[4], step[5]);
        res = r;
        if step.norm() < 1e-10 {
            break;
        }
    }
    residuals(&cam, det, &Vector6::zeros(), &mut res)?;
    let dof = (res.len() as f64 - 6.0).max(1.0);
    let s2 = match sigma_px {
        Some(s) => s * s,
        None => res.iter().map(|v| v * v).sum::<f64>() / dof,
    };
    let Some(inv) = jtj.try_inverse() else {
        return Err(VisionError::Degenerate {
            reason: "camera pose normal equations are singular".into(),
        });
    };
    Ok((cam, inv * s2))
}

/// The uncertain planar location `x_RC` of a calibrated camera in the robot frame, from a
/// detection of a pattern at a measured placement (module docs). `camera`'s pose (R, T) is
/// relative to the pattern of `det` and is refined first ([`refine_pose`]).
///
/// # Errors
/// As [`refine_pose`]; [`VisionError::SpModel`] if the covariance is invalid.
pub fn camera_in_robot(
    camera: &Camera,
    det: &TargetDetection,
    placement: &PatternPlacement,
    sigma_px: Option<f64>,
) -> Result<(Camera, UncertainLocation)> {
    let (cam, cpose) = refine_pose(camera, det, sigma_px)?;
    let x_pc = camera_location_in_pattern(&cam.r, &cam.t);
    // Jacobian of x_PC with respect to the pose perturbation (numerical).
    let f = |d: &Vector6<f64>| {
        let rot = Rotation3::new(Vector3::new(d[0], d[1], d[2]));
        let l = camera_location_in_pattern(
            &(rot.matrix() * cam.r),
            &(cam.t + Vector3::new(d[3], d[4], d[5])),
        );
        Vector3::new(l.x, l.y, l.phi)
    };
    let mut jp = nalgebra::Matrix3x6::zeros();
    for k in 0..6 {
        let h = if k < 3 { 1e-6 } else { 1e-4 };
        let mut d = Vector6::zeros();
        d[k] = h;
        let a = f(&d);
        d[k] = -h;
        let b = f(&d);
        let mut diff = a - b;
        diff[2] = normalize_angle(diff[2]);
        jp.set_column(k, &(diff / (2.0 * h)));
    }
    let c_pc = jp * cpose * jp.transpose(); // additive, in the pattern's planar frame
    let x_rc = placement.x_rp.compose(&x_pc);
    let j1 = cps_spmodel::j1_compose(&placement.x_rp, &x_pc);
    let j2 = cps_spmodel::j2_compose(&placement.x_rp, &x_pc);
    let c_add = j1 * placement.cov * j1.transpose() + j2 * c_pc * j2.transpose();
    let c = additive_to_perturbation(&x_rc, &c_add);
    let ul = UncertainLocation::centered(x_rc, EntityKind::Robot, to_dmatrix(&c))?;
    Ok((cam, ul))
}

/// The uncertain planar location `x_RC` of a camera in the robot frame from a Tsai
/// calibration's own estimate and covariance: the view's pose (Willson's angles `Rx`, `Ry`,
/// `Rz` and `Tx`, `Ty`, `Tz`, named with `suffix`, e.g. `""` for a single view or `"[2]"`)
/// is relative to the pattern at `placement`. Unlike [`camera_in_robot`], the pose
/// covariance is the calibration's marginal one, so it includes the uncertainty of the
/// intrinsics (f, Cx, Cy, …) that the pose shares with them.
///
/// # Errors
/// [`VisionError::Degenerate`] when the uncertainty lacks one of the pose parameters;
/// [`VisionError::SpModel`] if the covariance is invalid.
pub fn camera_in_robot_from_calibration(
    camera: &Camera,
    uncertainty: &crate::calib::ParameterUncertainty,
    suffix: &str,
    placement: &PatternPlacement,
) -> Result<UncertainLocation> {
    let names = ["Rx", "Ry", "Rz", "Tx", "Ty", "Tz"];
    let mut idx = [0usize; 6];
    for (k, n) in names.iter().enumerate() {
        let full = format!("{n}{suffix}");
        idx[k] = uncertainty
            .names
            .iter()
            .position(|m| *m == full)
            .ok_or_else(|| VisionError::Degenerate {
                reason: format!("calibration uncertainty has no parameter {full}"),
            })?;
    }
    let cpose = Matrix6::from_fn(|i, j| uncertainty.covariance[(idx[i], idx[j])]);
    let rpy = camera.rpy();
    let p0 = Vector6::new(rpy[0], rpy[1], rpy[2], camera.t.x, camera.t.y, camera.t.z);
    let f = |p: &Vector6<f64>| {
        let r = crate::camera::rotation_from_rpy(p[0], p[1], p[2]);
        let l = camera_location_in_pattern(&r, &Vector3::new(p[3], p[4], p[5]));
        Vector3::new(l.x, l.y, l.phi)
    };
    let mut jp = nalgebra::Matrix3x6::zeros();
    for k in 0..6 {
        let h = if k < 3 { 1e-7 } else { 1e-5 };
        let mut a = p0;
        let mut b = p0;
        a[k] += h;
        b[k] -= h;
        let mut diff = f(&a) - f(&b);
        diff[2] = normalize_angle(diff[2]);
        jp.set_column(k, &(diff / (2.0 * h)));
    }
    let x_pc = camera_location_in_pattern(&camera.r, &camera.t);
    let c_pc = jp * cpose * jp.transpose();
    let x_rc = placement.x_rp.compose(&x_pc);
    let j1 = cps_spmodel::j1_compose(&placement.x_rp, &x_pc);
    let j2 = cps_spmodel::j2_compose(&placement.x_rp, &x_pc);
    let c_add = j1 * placement.cov * j1.transpose() + j2 * c_pc * j2.transpose();
    let c = additive_to_perturbation(&x_rc, &c_add);
    Ok(UncertainLocation::centered(
        x_rc,
        EntityKind::Robot,
        to_dmatrix(&c),
    )?)
}

/// One calibrated camera of the rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigCamera {
    /// A name (`left`, `center`, `right`).
    pub name: String,
    /// The calibrated camera (intrinsics; its R, T are those of its calibration).
    pub camera: Camera,
    /// Its planar location in the robot frame, with covariance (kind Robot).
    pub x_rc: UncertainLocation,
}

/// The trinocular rig: three calibrated cameras with their locations on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrinocularRig {
    /// The cameras, conventionally left, centre, right.
    pub cameras: Vec<RigCamera>,
}

impl TrinocularRig {
    /// A rig of exactly three cameras.
    ///
    /// # Errors
    /// [`VisionError::TooFewObservations`] unless three cameras are given;
    /// [`VisionError::Degenerate`] if a camera's location is not of kind Robot.
    pub fn new(cameras: Vec<RigCamera>) -> Result<Self> {
        if cameras.len() != 3 {
            return Err(VisionError::TooFewObservations {
                what: "cameras of a trinocular rig (exactly 3)",
                found: cameras.len(),
                needed: 3,
            });
        }
        for c in &cameras {
            if c.x_rc.kind != EntityKind::Robot {
                return Err(VisionError::Degenerate {
                    reason: format!(
                        "camera {} location is not a full (robot-kind) location",
                        c.name
                    ),
                });
            }
        }
        Ok(Self { cameras })
    }

    /// The location of camera `j` relative to camera `i`, `x_CiCj = ⊖x_RCi ⊕ x_RCj`, with
    /// covariance (cameras independent).
    ///
    /// # Errors
    /// [`VisionError::TooFewObservations`] for an index out of range.
    pub fn relative(&self, i: usize, j: usize) -> Result<UncertainLocation> {
        let n = self.cameras.len();
        if i >= n || j >= n {
            return Err(VisionError::TooFewObservations {
                what: "cameras in the rig (index out of range)",
                found: n,
                needed: i.max(j) + 1,
            });
        }
        Ok(self.cameras[i]
            .x_rc
            .relative_to(&self.cameras[j].x_rc, None)?)
    }
}

/// One sighting of the laser–camera calibration target's vertical edge.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EdgeSighting {
    /// Bearing of the edge in the camera's planar frame (rad, counter-clockwise, 0 along the
    /// optical axis).
    pub bearing: f64,
    /// Its standard deviation (rad, > 0).
    pub sigma_bearing: f64,
    /// The edge (corner or segment end point) in the laser frame (mm).
    pub point_l: Vector2<f64>,
    /// Its covariance (mm²).
    pub cov_l: Matrix2<f64>,
}

/// Result of [`calibrate_laser_camera`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaserCameraCalibration {
    /// The laser's location relative to the camera, `x_CL`, with covariance (kind Robot).
    pub x_cl: UncertainLocation,
    /// Normalised residuals fᵢ / σ(fᵢ) at the solution.
    pub residuals: Vec<f64>,
    /// χ² of the fit, Σ (fᵢ / σᵢ)², with `n − 3` degrees of freedom.
    pub chi2: f64,
}

/// The laser–camera constraint of one sighting at `x = (x, y, φ)` of `x_CL` (module docs):
/// its value fᵢ, its variance ρᵢ²σθ² + gᵢCᵢgᵢᵀ and its analytic gradient ∂fᵢ/∂x.
pub fn laser_camera_constraint(s: &EdgeSighting, x: &Vector3<f64>) -> (f64, f64, Vector3<f64>) {
    sighting_terms(s, x)
}

fn sighting_terms(s: &EdgeSighting, x: &Vector3<f64>) -> (f64, f64, Vector3<f64>) {
    let (st, ct) = s.bearing.sin_cos();
    let (sp, cp) = x[2].sin_cos();
    let (px, py) = (s.point_l.x, s.point_l.y);
    let qx = x[0] + cp * px - sp * py;
    let qy = x[1] + sp * px + cp * py;
    let f = -st * qx + ct * qy;
    let rho = ct * qx + st * qy;
    // ∂q/∂φ = (−sφ px − cφ py, cφ px − sφ py)
    let dqx = -sp * px - cp * py;
    let dqy = cp * px - sp * py;
    let jac = Vector3::new(-st, ct, -st * dqx + ct * dqy);
    let g = Vector2::new(-st, ct).transpose() * Matrix2::new(cp, -sp, sp, cp);
    let var = rho * rho * s.sigma_bearing * s.sigma_bearing + (g * s.cov_l * g.transpose())[(0, 0)];
    (f, var, jac)
}

/// Estimates the laser's location relative to the camera, `x_CL`, from sightings of a
/// vertical edge by both sensors (module docs), by weighted least squares with covariance.
///
/// # Errors
/// [`VisionError::TooFewObservations`] for fewer than 3 sightings;
/// [`VisionError::NonFiniteInput`] for NaN inputs or a non-positive σ;
/// [`VisionError::Degenerate`] when the sightings do not determine `x_CL` (e.g. all edges
/// on one ray); [`VisionError::SpModel`] if the covariance is invalid.
///
/// # Example
/// ```
/// use cps_vision::rig::{EdgeSighting, calibrate_laser_camera};
/// use cps_spmodel::Location;
/// use nalgebra::{Matrix2, Vector2};
/// let x_cl = Location::new(-120.0, 10.0, 0.05); // laser 12 cm behind the camera
/// let sightings: Vec<EdgeSighting> = [(2000.0, 300.0), (2500.0, -600.0), (1500.0, -100.0), (3000.0, 900.0)]
///     .iter()
///     .map(|&(x, y)| {
///         let p_c: Vector2<f64> = Vector2::new(x, y);
///         EdgeSighting {
///             bearing: p_c.y.atan2(p_c.x),
///             sigma_bearing: 1e-3,
///             point_l: x_cl.inverse_transform_point(&p_c),
///             cov_l: Matrix2::identity() * 25.0,
///         }
///     })
///     .collect();
/// let cal = calibrate_laser_camera(&sightings).unwrap();
/// assert!((cal.x_cl.loc.x - x_cl.x).abs() < 1e-6);
/// ```
pub fn calibrate_laser_camera(sightings: &[EdgeSighting]) -> Result<LaserCameraCalibration> {
    if sightings.len() < 3 {
        return Err(VisionError::TooFewObservations {
            what: "edge sightings for the laser-camera calibration",
            found: sightings.len(),
            needed: 3,
        });
    }
    for (i, s) in sightings.iter().enumerate() {
        let ok = s.bearing.is_finite()
            && s.sigma_bearing.is_finite()
            && s.sigma_bearing > 0.0
            && s.point_l.iter().all(|v| v.is_finite())
            && s.cov_l.iter().all(|v| v.is_finite());
        if !ok {
            return Err(VisionError::NonFiniteInput {
                what: "edge sighting",
                index: i,
            });
        }
    }
    // Scan φ: for fixed φ, f is linear in (x, y): f = −sθ x + cθ y + (−sθ, cθ) R(φ) p.
    let mut best = (f64::INFINITY, Vector3::zeros());
    for k in 0..720 {
        let phi = -std::f64::consts::PI + k as f64 * std::f64::consts::PI / 360.0;
        let (sp, cp) = phi.sin_cos();
        let mut a = Matrix2::zeros();
        let mut b = Vector2::zeros();
        let mut rows = Vec::with_capacity(sightings.len());
        for s in sightings {
            let (st, ct) = s.bearing.sin_cos();
            let h = Vector2::new(-st, ct);
            let rp = Vector2::new(
                cp * s.point_l.x - sp * s.point_l.y,
                sp * s.point_l.x + cp * s.point_l.y,
            );
            let c0 = h.dot(&rp);
            a += h * h.transpose();
            b -= h * c0;
            rows.push((h, c0));
        }
        let Some(xy) = a.try_inverse().map(|inv| inv * b) else {
            continue;
        };
        let cost: f64 = rows.iter().map(|(h, c0)| (h.dot(&xy) + c0).powi(2)).sum();
        // The point must be in front of the camera along its ray.
        let x = Vector3::new(xy.x, xy.y, phi);
        let in_front = sightings.iter().all(|s| {
            let (st, ct) = s.bearing.sin_cos();
            let q = Vector2::new(
                x[0] + cp * s.point_l.x - sp * s.point_l.y,
                x[1] + sp * s.point_l.x + cp * s.point_l.y,
            );
            ct * q.x + st * q.y > 0.0
        });
        if in_front && cost < best.0 {
            best = (cost, x);
        }
    }
    if !best.0.is_finite() {
        return Err(VisionError::Degenerate {
            reason: "no laser-camera location puts every edge in front of the camera on its ray"
                .into(),
        });
    }
    // Weighted Gauss–Newton.
    let mut x = best.1;
    let mut info = Matrix3::zeros();
    for _ in 0..50 {
        let mut a = Matrix3::zeros();
        let mut g = Vector3::zeros();
        for s in sightings {
            let (f, var, j) = sighting_terms(s, &x);
            a += j * j.transpose() / var;
            g += j * f / var;
        }
        info = a;
        let Some(step) = a.cholesky().map(|c| c.solve(&(-g))) else {
            return Err(VisionError::Degenerate {
                reason: "laser-camera normal equations are singular (edges on one ray?)".into(),
            });
        };
        x += step;
        x[2] = normalize_angle(x[2]);
        if step.norm() < 1e-12 * (1.0 + x.norm()) {
            break;
        }
    }
    let eig = info.symmetric_eigen();
    let (lmin, lmax) = eig
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    if lmin.is_nan() || lmin <= 1e-12 * lmax {
        return Err(VisionError::Degenerate {
            reason: "laser-camera normal equations are singular (edges on one ray?)".into(),
        });
    }
    let Some(cov_add) = info.try_inverse() else {
        return Err(VisionError::Degenerate {
            reason: "laser-camera information matrix is singular".into(),
        });
    };
    let loc = Location::new(x[0], x[1], x[2]);
    let mut residuals = Vec::with_capacity(sightings.len());
    for s in sightings {
        let (f, var, _) = sighting_terms(s, &x);
        residuals.push(f / var.sqrt());
    }
    let chi2 = residuals.iter().map(|r| r * r).sum();
    let c = additive_to_perturbation(&loc, &cov_add);
    Ok(LaserCameraCalibration {
        x_cl: UncertainLocation::centered(loc, EntityKind::Robot, to_dmatrix(&c))?,
        residuals,
        chi2,
    })
}

/// Convenience: the 3D point of a pattern corner in the robot frame for a placement
/// (module docs), e.g. to simulate what a camera on the robot sees.
pub fn pattern_point_in_robot(placement: &PatternPlacement, p_w: &Point3<f64>) -> Point3<f64> {
    let (r, t) = placement.pose_in_robot();
    Point3::from(r * p_w.coords + t)
}
