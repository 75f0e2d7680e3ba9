//! The Tsai camera model: a pinhole with one radial-distortion coefficient κ1, in the
//! parameters and units of Tsai (1987) and of R. Willson's reference implementation
//! (v3.0b3).
//!
//! # Frames and units
//!
//! * **World frame W** — the calibration target's frame (mm).
//! * **Camera frame C** — origin at the optical centre, **z forward along the optical
//!   axis**, **x to the right** (growing image column X), **y down** (growing image row
//!   Y); mm. A world point maps to the camera frame with Tsai's convention
//!
//!   `p_c = R p_w + T`        (R: 3×3 rotation, world → camera; T: world origin in C, mm)
//!
//!   so the camera centre in the world is −Rᵀ T.
//! * **Undistorted sensor plane** (Xu, Yu), mm: the ideal pinhole image,
//!   `Xu = f x_c / z_c`, `Yu = f y_c / z_c` (Tsai 1987, §II-B, step 2).
//! * **Distorted sensor plane** (Xd, Yd), mm: the real image on the sensor. Radial
//!   distortion with one coefficient (Tsai 1987, §II-B, step 3):
//!
//!   Xu = Xd (1 + κ1 r²),  Yu = Yd (1 + κ1 r²),  r² = Xd² + Yd²
//!
//!   This direction (distorted → undistorted) is closed form; the inverse solves the cubic
//!   `κ1 r_d³ + r_d − r_u = 0` for `r_d` by Newton's method (see
//!   [`Camera::undistorted_to_distorted_sensor`]).
//! * **Image (frame-buffer) coordinates** (Xf, Yf), pixels: X along columns, Y along rows
//!   (Tsai 1987, §II-B, step 4):
//!
//!   Xf = sx Xd / d'x + Cx,  Yf = Yd / d'y + Cy,  d'x = dx Ncx / Nfx,  d'y = dy.
//!
//! "Undistorted pixel coordinates" apply the same step-4 map to (Xu, Yu): they are where an
//! ideal pinhole camera with the same f, Cx, Cy, sx would image the point, which is what a
//! line or edge detector needs (straight lines stay straight there).
//!
//! Willson's rotation angles (Rx, Ry, Rz) give R = Rz(Rz)·Ry(Ry)·Rx(Rx)
//! ([`rotation_from_rpy`], [`rpy_from_rotation`]).

use nalgebra::{Matrix3, Point2, Point3, Unit, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::{Result, VisionError};

/// Newton iterations allowed when distorting (the iteration is monotone; it needs about 5
/// away from the fold of a negative κ1, and up to about 55 right at the fold).
const MAX_DISTORT_ITERATIONS: usize = 100;

/// The image-sensor constants of a camera and frame grabber, with Willson's names and
/// units (Tsai 1987, §II-B, step 4; Willson's `camera_parameters`).
///
/// Cx, Cy and sx are fixed inputs of the basic Tsai methods and estimated by the full
/// optimisation (sx only from non-coplanar data).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorConstants {
    /// Number of sensor elements in the camera's x direction \[sel\].
    pub ncx: f64,
    /// Number of pixels in a frame-grabber line (x direction) \[pix\].
    pub nfx: f64,
    /// x size of a sensor element \[mm/sel\].
    pub dx: f64,
    /// y size of a sensor element \[mm/sel\].
    pub dy: f64,
    /// Column of the image centre (principal point) \[pix\].
    pub cx: f64,
    /// Row of the image centre (principal point) \[pix\].
    pub cy: f64,
    /// Horizontal scale factor (frame-grabber timing uncertainty), dimensionless, ≈ 1.
    pub sx: f64,
}

impl SensorConstants {
    /// Builds and validates the constants.
    ///
    /// # Errors
    /// [`VisionError::NonFiniteParameter`] on NaN/∞, [`VisionError::InvalidParameter`]
    /// when a count, size or sx is not positive.
    pub fn new(ncx: f64, nfx: f64, dx: f64, dy: f64, cx: f64, cy: f64, sx: f64) -> Result<Self> {
        let s = Self {
            ncx,
            nfx,
            dx,
            dy,
            cx,
            cy,
            sx,
        };
        s.validate()?;
        Ok(s)
    }

    /// Willson's preset "Photometrics Star I" (`initialize_photometrics_parms`, with its
    /// "more realistic" centre 258, 204): Ncx = Nfx = 576, dx = dy = 0.023 mm, sx = 1.
    /// The Willson reference data sets use it.
    pub fn photometrics_star_i() -> Self {
        Self {
            ncx: 576.0,
            nfx: 576.0,
            dx: 0.023,
            dy: 0.023,
            cx: 258.0,
            cy: 204.0,
            sx: 1.0,
        }
    }

    /// Effective x size of a frame-grabber pixel d'x = dx Ncx / Nfx \[mm/pix\].
    pub fn dpx(&self) -> f64 {
        self.dx * self.ncx / self.nfx
    }

    /// Effective y size of a pixel d'y = dy \[mm/pix\].
    pub fn dpy(&self) -> f64 {
        self.dy
    }

    /// Checks every constant.
    ///
    /// # Errors
    /// [`VisionError::NonFiniteParameter`] on NaN/∞, [`VisionError::InvalidParameter`]
    /// when Ncx, Nfx, dx, dy or sx is not positive.
    pub fn validate(&self) -> Result<()> {
        let all = [
            ("Ncx", self.ncx),
            ("Nfx", self.nfx),
            ("dx", self.dx),
            ("dy", self.dy),
            ("Cx", self.cx),
            ("Cy", self.cy),
            ("sx", self.sx),
        ];
        for (name, value) in all {
            if !value.is_finite() {
                return Err(VisionError::NonFiniteParameter { name });
            }
        }
        for (name, value) in [
            ("Ncx", self.ncx),
            ("Nfx", self.nfx),
            ("dx", self.dx),
            ("dy", self.dy),
            ("sx", self.sx),
        ] {
            if value <= 0.0 {
                return Err(VisionError::InvalidParameter { name, value });
            }
        }
        Ok(())
    }

    /// Image (frame-buffer) coordinates \[pix\] → distorted sensor coordinates \[mm\]:
    /// Xd = d'x (Xf − Cx) / sx, Yd = d'y (Yf − Cy).
    pub fn pixel_to_sensor(&self, pixel: &Point2<f64>) -> Point2<f64> {
        Point2::new(
            self.dpx() * (pixel.x - self.cx) / self.sx,
            self.dpy() * (pixel.y - self.cy),
        )
    }

    /// Sensor coordinates \[mm\] → image coordinates \[pix\]:
    /// Xf = sx X / d'x + Cx, Yf = Y / d'y + Cy.
    pub fn sensor_to_pixel(&self, sensor: &Point2<f64>) -> Point2<f64> {
        Point2::new(
            self.sx * sensor.x / self.dpx() + self.cx,
            sensor.y / self.dpy() + self.cy,
        )
    }
}

impl Default for SensorConstants {
    /// [`SensorConstants::photometrics_star_i`].
    fn default() -> Self {
        Self::photometrics_star_i()
    }
}

/// Rotation from Willson's roll–pitch–yaw angles \[rad\]: R = Rz(rz)·Ry(ry)·Rx(rx)
/// (Willson's `apply_RPY_transform`).
pub fn rotation_from_rpy(rx: f64, ry: f64, rz: f64) -> Matrix3<f64> {
    let (sa, ca) = rx.sin_cos();
    let (sb, cb) = ry.sin_cos();
    let (sg, cg) = rz.sin_cos();
    Matrix3::new(
        cb * cg,
        cg * sa * sb - ca * sg,
        sa * sg + ca * cg * sb,
        cb * sg,
        sa * sb * sg + ca * cg,
        ca * sb * sg - cg * sa,
        -sb,
        cb * sa,
        ca * cb,
    )
}

/// Willson's angles (rx, ry, rz) \[rad\] of a rotation (his `solve_RPY_transform`):
/// rz = atan2(r4, r1), ry = atan2(−r7, r1 cos rz + r4 sin rz),
/// rx = atan2(r3 sin rz − r6 cos rz, r5 cos rz − r2 sin rz). ry is in [−π/2, π/2].
pub fn rpy_from_rotation(r: &Matrix3<f64>) -> [f64; 3] {
    let rz = r[(1, 0)].atan2(r[(0, 0)]);
    let (sg, cg) = rz.sin_cos();
    let ry = (-r[(2, 0)]).atan2(r[(0, 0)] * cg + r[(1, 0)] * sg);
    let rx = (r[(0, 2)] * sg - r[(1, 2)] * cg).atan2(r[(1, 1)] * cg - r[(0, 1)] * sg);
    [rx, ry, rz]
}

/// A calibrated camera in Tsai's model: sensor constants, focal length f, radial
/// distortion κ1 and the world → camera transform (R, T).
///
/// See the [module docs](self) for the frames and units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Sensor and frame-grabber constants (with the image centre Cx, Cy and sx).
    pub sensor: SensorConstants,
    /// Effective focal length \[mm\] (> 0).
    pub f: f64,
    /// Radial distortion coefficient κ1 \[1/mm²\] (on the distorted sensor radius).
    pub kappa1: f64,
    /// Rotation world → camera (`p_c = R p_w + T`).
    pub r: Matrix3<f64>,
    /// Translation world → camera \[mm\]: the world origin in the camera frame.
    pub t: Vector3<f64>,
}

impl Camera {
    /// Builds and validates a camera.
    ///
    /// # Errors
    /// As [`Camera::validate`].
    pub fn new(
        sensor: SensorConstants,
        f: f64,
        kappa1: f64,
        r: Matrix3<f64>,
        t: Vector3<f64>,
    ) -> Result<Self> {
        let c = Self {
            sensor,
            f,
            kappa1,
            r,
            t,
        };
        c.validate()?;
        Ok(c)
    }

    /// Builds a camera from Willson's angles (rx, ry, rz) \[rad\] (R = Rz·Ry·Rx).
    ///
    /// # Errors
    /// As [`Camera::validate`].
    pub fn from_rpy(
        sensor: SensorConstants,
        f: f64,
        kappa1: f64,
        rpy: [f64; 3],
        t: Vector3<f64>,
    ) -> Result<Self> {
        for (name, v) in [("Rx", rpy[0]), ("Ry", rpy[1]), ("Rz", rpy[2])] {
            if !v.is_finite() {
                return Err(VisionError::NonFiniteParameter { name });
            }
        }
        Self::new(
            sensor,
            f,
            kappa1,
            rotation_from_rpy(rpy[0], rpy[1], rpy[2]),
            t,
        )
    }

    /// Willson's angles (Rx, Ry, Rz) \[rad\] of R.
    pub fn rpy(&self) -> [f64; 3] {
        rpy_from_rotation(&self.r)
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`VisionError::NonFiniteParameter`] when any value is NaN/∞;
    /// [`VisionError::InvalidParameter`] when f ≤ 0, a sensor constant is invalid, or R is
    /// not a rotation (`‖RᵀR − I‖ > 1e-6` or `det R < 0`).
    pub fn validate(&self) -> Result<()> {
        self.sensor.validate()?;
        if !self.f.is_finite() {
            return Err(VisionError::NonFiniteParameter { name: "f" });
        }
        if !self.kappa1.is_finite() {
            return Err(VisionError::NonFiniteParameter { name: "kappa1" });
        }
        if self.r.iter().any(|v| !v.is_finite()) {
            return Err(VisionError::NonFiniteParameter { name: "R" });
        }
        if self.t.iter().any(|v| !v.is_finite()) {
            return Err(VisionError::NonFiniteParameter { name: "T" });
        }
        if self.f <= 0.0 {
            return Err(VisionError::InvalidParameter {
                name: "f",
                value: self.f,
            });
        }
        let orth = (self.r.transpose() * self.r - Matrix3::identity()).norm();
        if orth > 1e-6 {
            return Err(VisionError::InvalidParameter {
                name: "R (orthonormality)",
                value: orth,
            });
        }
        let det = self.r.determinant();
        if det < 0.0 {
            return Err(VisionError::InvalidParameter {
                name: "R (determinant)",
                value: det,
            });
        }
        Ok(())
    }

    /// The principal point (Cx, Cy) \[pix\].
    pub fn principal_point(&self) -> Point2<f64> {
        Point2::new(self.sensor.cx, self.sensor.cy)
    }

    /// The focal length in pixels along x and y: (f sx / d'x, f / d'y).
    pub fn focal_length_pixels(&self) -> Vector2<f64> {
        Vector2::new(
            self.f * self.sensor.sx / self.sensor.dpx(),
            self.f / self.sensor.dpy(),
        )
    }

    /// The camera's optical centre in the world frame, −Rᵀ T \[mm\].
    pub fn center_in_world(&self) -> Point3<f64> {
        Point3::from(-(self.r.transpose() * self.t))
    }

    /// World → camera coordinates: `p_c = R p_w + T` \[mm\].
    pub fn world_to_camera(&self, p_w: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.r * p_w.coords + self.t)
    }

    /// Camera → world coordinates: `p_w` = Rᵀ (`p_c` − T) \[mm\].
    pub fn camera_to_world(&self, p_c: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.r.transpose() * (p_c.coords - self.t))
    }

    /// Camera coordinates → undistorted sensor coordinates `(Xu, Yu) = f (x_c, y_c) / z_c`
    /// \[mm\] (Tsai 1987, §II-B step 2).
    ///
    /// # Errors
    /// [`VisionError::BehindCamera`] when `z_c` ≤ 0 (or NaN).
    pub fn camera_to_undistorted_sensor(&self, p_c: &Point3<f64>) -> Result<Point2<f64>> {
        if p_c.z.is_nan() || p_c.z <= 0.0 {
            return Err(VisionError::BehindCamera { zc: p_c.z });
        }
        Ok(Point2::new(self.f * p_c.x / p_c.z, self.f * p_c.y / p_c.z))
    }

    /// Distorted → undistorted sensor coordinates, closed form:
    /// (Xu, Yu) = (Xd, Yd)(1 + κ1 (Xd² + Yd²)) \[mm\] (Tsai 1987, §II-B step 3).
    pub fn distorted_to_undistorted_sensor(&self, d: &Point2<f64>) -> Point2<f64> {
        let factor = 1.0 + self.kappa1 * d.coords.norm_squared();
        Point2::from(d.coords * factor)
    }

    /// Undistorted → distorted sensor coordinates \[mm\], the inverse of
    /// [`Camera::distorted_to_undistorted_sensor`].
    ///
    /// Solves κ1 `r_d³` + `r_d` − `r_u` = 0 for the distorted radius by Newton's method started
    /// at `r_d` = `r_u`. On `r_d` ≥ 0 the cubic is convex (κ1 > 0) or concave (κ1 < 0) and
    /// increasing up to the fold, so the iteration is monotone and cannot jump to another
    /// root. It stops when a step changes `r_d` by less than 2 ulp (relative 4.4e-16);
    /// the result then reproduces `r_u` to about 1e-15 relative (checked by a property test).
    /// Right at the fold of a negative κ1 convergence is linear and the iteration is
    /// capped at 100 steps (relative accuracy still ≈ 1e-15 in `r_u`, ≈ 1e-8 in `r_d` there,
    /// where the map is flat). Willson solves the same cubic in closed form (Cardan).
    ///
    /// # Errors
    /// [`VisionError::BeyondDistortionFold`] when κ1 < 0 and `r_u` exceeds the largest
    /// undistorted radius the model reaches, 2/3 · 1/√(−3κ1).
    pub fn undistorted_to_distorted_sensor(&self, u: &Point2<f64>) -> Result<Point2<f64>> {
        let ru = u.coords.norm();
        let k = self.kappa1;
        if ru == 0.0 || k == 0.0 {
            return Ok(*u);
        }
        if k < 0.0 {
            let rd_fold = 1.0 / (-3.0 * k).sqrt();
            let ru_max = 2.0 / 3.0 * rd_fold;
            if ru > ru_max {
                return Err(VisionError::BeyondDistortionFold { ru, max: ru_max });
            }
        }
        let mut rd = ru;
        for _ in 0..MAX_DISTORT_ITERATIONS {
            let g = rd * (1.0 + k * rd * rd) - ru;
            let dg = 1.0 + 3.0 * k * rd * rd;
            if dg.is_nan() || dg <= 0.0 {
                break;
            }
            let step = g / dg;
            rd -= step;
            if step.abs() <= 2.0 * f64::EPSILON * rd.abs() {
                break;
            }
        }
        Ok(Point2::from(u.coords * (rd / ru)))
    }

    /// Image (distorted, pixels) → distorted sensor coordinates \[mm\].
    pub fn pixel_to_distorted_sensor(&self, pixel: &Point2<f64>) -> Point2<f64> {
        self.sensor.pixel_to_sensor(pixel)
    }

    /// Image (distorted, pixels) → undistorted sensor coordinates \[mm\], closed form.
    pub fn pixel_to_undistorted_sensor(&self, pixel: &Point2<f64>) -> Point2<f64> {
        self.distorted_to_undistorted_sensor(&self.sensor.pixel_to_sensor(pixel))
    }

    /// Image pixel → undistorted pixel coordinates (closed form): where an ideal pinhole
    /// camera with the same f, Cx, Cy, sx images the point. This is what a line or edge
    /// detector works in.
    pub fn undistort_pixel(&self, pixel: &Point2<f64>) -> Point2<f64> {
        self.sensor
            .sensor_to_pixel(&self.pixel_to_undistorted_sensor(pixel))
    }

    /// Undistorted pixel coordinates → image pixel (iterative; see
    /// [`Camera::undistorted_to_distorted_sensor`]).
    ///
    /// # Errors
    /// [`VisionError::BeyondDistortionFold`] as there.
    pub fn distort_pixel(&self, undistorted: &Point2<f64>) -> Result<Point2<f64>> {
        let u = self.sensor.pixel_to_sensor(undistorted);
        let d = self.undistorted_to_distorted_sensor(&u)?;
        Ok(self.sensor.sensor_to_pixel(&d))
    }

    /// Projects a camera-frame point to image pixels (with distortion).
    ///
    /// # Errors
    /// [`VisionError::BehindCamera`], [`VisionError::BeyondDistortionFold`].
    pub fn project_camera_point(&self, p_c: &Point3<f64>) -> Result<Point2<f64>> {
        let u = self.camera_to_undistorted_sensor(p_c)?;
        let d = self.undistorted_to_distorted_sensor(&u)?;
        Ok(self.sensor.sensor_to_pixel(&d))
    }

    /// Projects a world point to image pixels with distortion (Willson's
    /// `world_coord_to_image_coord`; Tsai 1987, §II-B steps 1–4).
    ///
    /// # Errors
    /// [`VisionError::BehindCamera`], [`VisionError::BeyondDistortionFold`].
    pub fn project(&self, p_w: &Point3<f64>) -> Result<Point2<f64>> {
        self.project_camera_point(&self.world_to_camera(p_w))
    }

    /// Projects a world point to undistorted pixel coordinates (no distortion).
    ///
    /// # Errors
    /// [`VisionError::BehindCamera`].
    pub fn project_undistorted(&self, p_w: &Point3<f64>) -> Result<Point2<f64>> {
        let u = self.camera_to_undistorted_sensor(&self.world_to_camera(p_w))?;
        Ok(self.sensor.sensor_to_pixel(&u))
    }

    /// Back-projects an image pixel to the unit direction of its undistorted ray in the
    /// camera frame: (Xu, Yu, f) / ‖(Xu, Yu, f)‖ (closed form).
    pub fn back_project(&self, pixel: &Point2<f64>) -> Unit<Vector3<f64>> {
        let u = self.pixel_to_undistorted_sensor(pixel);
        Unit::new_normalize(Vector3::new(u.x, u.y, self.f))
    }

    /// Back-projects an image pixel to a ray in the world frame: (origin = camera centre,
    /// unit direction).
    pub fn back_project_world(&self, pixel: &Point2<f64>) -> (Point3<f64>, Unit<Vector3<f64>>) {
        let d_c = self.back_project(pixel);
        (
            self.center_in_world(),
            Unit::new_unchecked(self.r.transpose() * d_c.into_inner()),
        )
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn willson_ncc_true() -> Camera {
        let mut s = SensorConstants::photometrics_star_i();
        s.cx = 262.0;
        s.cy = 212.0;
        Camera::from_rpy(
            s,
            70.0,
            -6e-4,
            [30f64.to_radians(), 1f64.to_radians(), 2f64.to_radians()],
            Vector3::new(-100.0, -85.0, 2000.0),
        )
        .unwrap()
    }

    #[test]
    fn reproduces_willson_generator_points() {
        // First lines of Willson's ncsyn output (noise-free set ncc_noisefree): the
        // generator's forward model must agree to the file's 11 digits.
        let cam = willson_ncc_true();
        let p = cam.project(&Point3::new(10.0, 10.0, 0.0)).unwrap();
        // ncc_noisefree_cd.dat, first and last lines
        assert_relative_eq!(p.x, 1.2359660963e+02, epsilon = 1e-8);
        assert_relative_eq!(p.y, 9.5425122657e+01, epsilon = 1e-8);
        let p = cam.project(&Point3::new(190.0, 190.0, 40.0)).unwrap();
        assert_relative_eq!(p.x, 3.8762267136e+02, epsilon = 1e-8);
        assert_relative_eq!(p.y, 3.0746015475e+02, epsilon = 1e-8);
    }

    #[test]
    fn rpy_round_trip_and_matches_printed_matrix() {
        let r = rotation_from_rpy(30f64.to_radians(), 1f64.to_radians(), 2f64.to_radians());
        // Willson's generator printout of R for (30, 1, 2) deg
        let printed = Matrix3::new(
            0.999239, -0.021503, 0.032555, 0.034894, 0.865802, -0.499168, -0.017452, 0.499924,
            0.865894,
        );
        assert_relative_eq!(r, printed, epsilon = 1e-6);
        let a = rpy_from_rotation(&r);
        assert_relative_eq!(a[0], 30f64.to_radians(), epsilon = 1e-14);
        assert_relative_eq!(a[1], 1f64.to_radians(), epsilon = 1e-14);
        assert_relative_eq!(a[2], 2f64.to_radians(), epsilon = 1e-14);
    }

    #[test]
    fn validation_rejects_nan_and_bad_values() {
        let cam = willson_ncc_true();
        let mut c = cam.clone();
        c.f = f64::NAN;
        assert!(matches!(
            c.validate(),
            Err(VisionError::NonFiniteParameter { name: "f" })
        ));
        let mut c = cam.clone();
        c.kappa1 = f64::INFINITY;
        assert!(matches!(
            c.validate(),
            Err(VisionError::NonFiniteParameter { name: "kappa1" })
        ));
        let mut c = cam.clone();
        c.t.x = f64::NAN;
        assert!(c.validate().is_err());
        let mut c = cam.clone();
        c.r[(0, 1)] = f64::NAN;
        assert!(c.validate().is_err());
        let mut c = cam.clone();
        c.r *= 2.0;
        assert!(matches!(
            c.validate(),
            Err(VisionError::InvalidParameter { .. })
        ));
        let mut c = cam.clone();
        c.f = -1.0;
        assert!(c.validate().is_err());
        let mut c = cam.clone();
        c.sensor.cx = f64::NAN;
        assert!(matches!(
            c.validate(),
            Err(VisionError::NonFiniteParameter { name: "Cx" })
        ));
        assert!(SensorConstants::new(576.0, 576.0, 0.0, 0.023, 1.0, 1.0, 1.0).is_err());
    }

    #[test]
    fn behind_camera_and_fold_are_errors() {
        let cam = willson_ncc_true();
        assert!(matches!(
            cam.project_camera_point(&Point3::new(0.0, 0.0, -1.0)),
            Err(VisionError::BehindCamera { .. })
        ));
        // κ1 = −6e-4: fold at r_d = 1/√(1.8e-3) ≈ 23.6 mm, r_u max ≈ 15.7 mm
        assert!(matches!(
            cam.undistorted_to_distorted_sensor(&Point2::new(16.0, 0.0)),
            Err(VisionError::BeyondDistortionFold { .. })
        ));
        // right at the fold the iteration still lands on it
        let rd_fold = 1.0 / (3.0 * 6e-4f64).sqrt();
        let ru_max = 2.0 / 3.0 * rd_fold;
        let d = cam
            .undistorted_to_distorted_sensor(&Point2::new(ru_max, 0.0))
            .unwrap();
        assert_relative_eq!(d.x, rd_fold, max_relative = 1e-6);
    }

    #[test]
    fn principal_point_projects_to_centre() {
        let cam = willson_ncc_true();
        let p = cam
            .project_camera_point(&Point3::new(0.0, 0.0, 5.0))
            .unwrap();
        assert_relative_eq!(p, cam.principal_point(), epsilon = 1e-12);
        let fp = cam.focal_length_pixels();
        assert_relative_eq!(fp.x, 70.0 / 0.023, epsilon = 1e-9);
        let centre = cam.center_in_world();
        assert_relative_eq!(
            cam.world_to_camera(&centre).coords.norm(),
            0.0,
            epsilon = 1e-9
        );
    }

    #[test]
    fn serde_round_trip() {
        let cam = willson_ncc_true();
        let s = serde_json::to_string(&cam).unwrap();
        let back: Camera = serde_json::from_str(&s).unwrap();
        // serde_json's default float parser may be 1 ulp off
        assert_relative_eq!(cam.r, back.r, max_relative = 1e-15);
        assert_relative_eq!(cam.t, back.t, max_relative = 1e-15);
        assert_eq!(cam.sensor, back.sensor);
        assert_relative_eq!(cam.f, back.f, max_relative = 1e-15);
    }

    proptest! {
        #[test]
        fn distort_undistort_identity(
            x in -8.0f64..8.0, y in -6.0f64..6.0, k in -6e-3f64..6e-3,
        ) {
            let mut cam = willson_ncc_true();
            cam.kappa1 = k;
            let d = Point2::new(x, y);
            let u = cam.distorted_to_undistorted_sensor(&d);
            // only points inside the fold are the image of a distorted point uniquely
            if k >= 0.0 || d.coords.norm() < 1.0 / (-3.0 * k).sqrt() {
                let back = cam.undistorted_to_distorted_sensor(&u).unwrap();
                prop_assert!((back - d).norm() <= 1e-12 * (1.0 + d.coords.norm()));
            }
        }

        #[test]
        fn project_then_back_project(
            x in -100.0f64..250.0, y in -100.0f64..250.0, z in -50.0f64..50.0,
        ) {
            let cam = willson_ncc_true();
            let p_w = Point3::new(x, y, z);
            let pix = cam.project(&p_w).unwrap();
            let (o, dir) = cam.back_project_world(&pix);
            let v = p_w - o;
            // distance of the point from the ray
            let dist = (v - dir.into_inner() * v.dot(&dir)).norm();
            prop_assert!(dist < 1e-9 * v.norm());
            let und = cam.undistort_pixel(&pix);
            let und2 = cam.project_undistorted(&p_w).unwrap();
            prop_assert!((und - und2).norm() < 1e-9);
            let again = cam.distort_pixel(&und).unwrap();
            prop_assert!((again - pix).norm() < 1e-9);
        }
    }
}
