//! Full optimisation: every parameter of Tsai's model refined at once by minimising the
//! distorted image-plane reprojection error in pixels (the maximum-likelihood estimate
//! under independent Gaussian pixel noise), for one or several views of a target that
//! share the intrinsics. Levenberg–Marquardt from the `levenberg-marquardt` crate with an
//! analytic Jacobian.
//!
//! Parameters: the shared intrinsics (f, κ1, [Cx, Cy], [sx]) and, per view, a rotation
//! increment ω (R = exp([ω]×) R₀, R₀ the starting rotation) and T. Willson's programs use
//! roll–pitch–yaw angles instead; the increment has no singularity at Ry = ±90°.
//!
//! Jacobian of the distorted projection (u = undistorted, d = distorted sensor point):
//!
//!   u = d (1 + κ1 ‖d‖²)  ⇒  A = ∂u/∂d = (1 + κ1 ‖d‖²) I + 2 κ1 d dᵀ,
//!   ∂d/∂u = A⁻¹,  ∂d/∂κ1 = −A⁻¹ ‖d‖² d,
//!   ∂u/∂`p_c` = (f / `z_c`) [1 0 −`x_c`/`z_c`; 0 1 −`y_c`/`z_c`],  ∂u/∂f = (`x_c`, `y_c`)/`z_c`,
//!   `∂p_c/∂ω = −[R p_w]× J_l(ω)`,  ∂`p_c`/∂T = I,
//!   ∂(Xf, Yf)/∂d = diag(sx/d'x, 1/d'y),  ∂Xf/∂sx = Xd/d'x,  ∂(Xf, Yf)/∂(Cx, Cy) = I.
//!
//! It is checked against a finite difference in the unit tests.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{
    DMatrix, DVector, Dyn, Matrix2, Matrix2x3, Matrix2x5, Matrix2x6, Matrix3, Owned, Point3,
    Rotation3, Vector2, Vector3,
};

use super::{CalibrationPoints, FullOptions};
use crate::camera::{Camera, SensorConstants};
use crate::{Result, VisionError};

/// Which intrinsics are free besides f and κ1.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Free {
    /// Cx, Cy free.
    pub center: bool,
    /// sx free.
    pub sx: bool,
}

impl Free {
    pub fn n_intrinsics(&self) -> usize {
        2 + 2 * usize::from(self.center) + usize::from(self.sx)
    }
}

/// Skew matrix [v]×.
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Left Jacobian of SO(3) at ω.
fn left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = w.norm_squared();
    let k = skew(w);
    let (a, b) = if th2 < 1e-12 {
        (0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0)
    } else {
        let th = th2.sqrt();
        ((1.0 - th.cos()) / th2, (th - th.sin()) / (th2 * th))
    };
    Matrix3::identity() + k * a + k * k * b
}

/// The derivatives of one projected point.
pub(crate) struct PointDerivatives {
    /// Distorted pixel (Xf, Yf).
    pub pixel: Vector2<f64>,
    /// ∂pixel/∂(f, κ1, Cx, Cy, sx).
    pub d_intr: Matrix2x5<f64>,
    /// ∂pixel/∂`p_c`.
    pub d_pc: Matrix2x3<f64>,
}

/// Projects a camera-frame point with its derivatives; `None` when the point is behind
/// the camera or beyond the distortion fold.
pub(crate) fn project_with_derivatives(
    cam: &Camera,
    p_c: &Point3<f64>,
) -> Option<PointDerivatives> {
    let u = cam.camera_to_undistorted_sensor(p_c).ok()?;
    let d = cam.undistorted_to_distorted_sensor(&u).ok()?.coords;
    let k = cam.kappa1;
    let d2 = d.norm_squared();
    let a = Matrix2::identity() * (1.0 + k * d2) + d * d.transpose() * (2.0 * k);
    let ainv = a.try_inverse()?;
    let s = &cam.sensor;
    let (dpx, dpy) = (s.dpx(), s.dpy());
    let sm = Matrix2::new(s.sx / dpx, 0.0, 0.0, 1.0 / dpy);
    let pix_d = sm * ainv; // ∂pixel/∂u
    let zc = p_c.z;
    let du_dpc = Matrix2x3::new(1.0, 0.0, -p_c.x / zc, 0.0, 1.0, -p_c.y / zc) * (cam.f / zc);
    let du_df = Vector2::new(p_c.x / zc, p_c.y / zc);
    let dd_dk = -(ainv * d) * d2;
    let mut d_intr = Matrix2x5::zeros();
    d_intr.set_column(0, &(pix_d * du_df));
    d_intr.set_column(1, &(sm * dd_dk));
    d_intr.set_column(2, &Vector2::new(1.0, 0.0));
    d_intr.set_column(3, &Vector2::new(0.0, 1.0));
    d_intr.set_column(4, &Vector2::new(d.x / dpx, 0.0));
    let pixel = Vector2::new(s.sx * d.x / dpx + s.cx, d.y / dpy + s.cy);
    Some(PointDerivatives {
        pixel,
        d_intr,
        d_pc: pix_d * du_dpc,
    })
}

/// The bundle: shared intrinsics, per-view extrinsics.
pub(crate) struct Bundle<'a> {
    sensor: SensorConstants,
    views: &'a [CalibrationPoints],
    r0: Vec<Matrix3<f64>>,
    free: Free,
    x: DVector<f64>,
    m: usize,
}

impl<'a> Bundle<'a> {
    /// A bundle started at `cameras` (one per view; their intrinsics must agree, the
    /// first one's are used).
    pub fn new(cameras: &[Camera], views: &'a [CalibrationPoints], free: Free) -> Self {
        let c0 = &cameras[0];
        let ni = free.n_intrinsics();
        let mut x = DVector::zeros(ni + 6 * cameras.len());
        x[0] = c0.f;
        x[1] = c0.kappa1;
        let mut j = 2;
        if free.center {
            x[j] = c0.sensor.cx;
            x[j + 1] = c0.sensor.cy;
            j += 2;
        }
        if free.sx {
            x[j] = c0.sensor.sx;
        }
        for (v, c) in cameras.iter().enumerate() {
            let o = ni + 6 * v;
            x[o + 3] = c.t.x;
            x[o + 4] = c.t.y;
            x[o + 5] = c.t.z;
        }
        Self {
            sensor: c0.sensor,
            views,
            r0: cameras.iter().map(|c| c.r).collect(),
            free,
            x,
            m: 2 * views.iter().map(CalibrationPoints::len).sum::<usize>(),
        }
    }

    /// Number of residuals.
    pub fn residual_count(&self) -> usize {
        self.m
    }

    /// Number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.x.len()
    }

    /// The camera of view `v` at parameters `x`, with `J_l(ω)`.
    fn camera_at(&self, x: &DVector<f64>, v: usize) -> (Camera, Matrix3<f64>) {
        let mut sensor = self.sensor;
        let mut j = 2;
        if self.free.center {
            sensor.cx = x[j];
            sensor.cy = x[j + 1];
            j += 2;
        }
        if self.free.sx {
            sensor.sx = x[j];
        }
        let o = self.free.n_intrinsics() + 6 * v;
        let w = Vector3::new(x[o], x[o + 1], x[o + 2]);
        let r = Rotation3::from_scaled_axis(w).into_inner() * self.r0[v];
        let cam = Camera {
            sensor,
            f: x[0],
            kappa1: x[1],
            r,
            t: Vector3::new(x[o + 3], x[o + 4], x[o + 5]),
        };
        (cam, left_jacobian(&w))
    }

    /// The cameras of all views at the current parameters.
    pub fn cameras(&self) -> Vec<Camera> {
        (0..self.views.len())
            .map(|v| self.camera_at(&self.x, v).0)
            .collect()
    }

    /// Residuals (projected − measured, pixels) and, if asked, the Jacobian.
    fn evaluate(&self, want_jacobian: bool) -> Option<(DVector<f64>, Option<DMatrix<f64>>)> {
        let n = self.x.len();
        let ni = self.free.n_intrinsics();
        let mut res = DVector::zeros(self.m);
        let mut jac = want_jacobian.then(|| DMatrix::zeros(self.m, n));
        let mut row = 0;
        // columns of the full intrinsic block (f, κ1, Cx, Cy, sx) kept in the parameters
        let mut intr_cols: [Option<usize>; 5] = [Some(0), Some(1), None, None, None];
        let mut j = 2;
        if self.free.center {
            intr_cols[2] = Some(j);
            intr_cols[3] = Some(j + 1);
            j += 2;
        }
        if self.free.sx {
            intr_cols[4] = Some(j);
        }
        for (v, view) in self.views.iter().enumerate() {
            let (cam, jl) = self.camera_at(&self.x, v);
            let o = ni + 6 * v;
            for (pw, obs) in view.world.iter().zip(&view.image) {
                let rp = cam.r * pw.coords;
                let pc = Point3::from(rp + cam.t);
                let d = project_with_derivatives(&cam, &pc)?;
                let e = d.pixel - obs.coords;
                res[row] = e.x;
                res[row + 1] = e.y;
                if let Some(jac) = jac.as_mut() {
                    for (k, col) in intr_cols.iter().enumerate() {
                        if let Some(c) = col {
                            jac[(row, *c)] = d.d_intr[(0, k)];
                            jac[(row + 1, *c)] = d.d_intr[(1, k)];
                        }
                    }
                    let dw = d.d_pc * (-skew(&rp) * jl);
                    for k in 0..3 {
                        jac[(row, o + k)] = dw[(0, k)];
                        jac[(row + 1, o + k)] = dw[(1, k)];
                        jac[(row, o + 3 + k)] = d.d_pc[(0, k)];
                        jac[(row + 1, o + 3 + k)] = d.d_pc[(1, k)];
                    }
                }
                row += 2;
            }
        }
        Some((res, jac))
    }

    /// Full-intrinsic column of each free intrinsic in the parameter vector: entry k of
    /// (f, κ1, Cx, Cy, sx) is `Some(column)` when that intrinsic is estimated.
    pub fn intrinsic_columns(&self) -> [Option<usize>; 5] {
        let mut cols: [Option<usize>; 5] = [Some(0), Some(1), None, None, None];
        let mut j = 2;
        if self.free.center {
            cols[2] = Some(j);
            cols[3] = Some(j + 1);
            j += 2;
        }
        if self.free.sx {
            cols[4] = Some(j);
        }
        cols
    }

    /// Number of views.
    pub fn view_count(&self) -> usize {
        self.views.len()
    }

    /// Visits every point at parameters `x`: `visit(view, e, d_intr, d_pose)` with the
    /// residual `e` (projected − measured, px), `∂e/∂(f, κ1, Cx, Cy, sx)` (all five; the
    /// caller masks the fixed ones) and `∂e/∂(ω, T)` of the view. Nothing is allocated.
    /// `false` when a point cannot be projected (behind the camera, beyond the fold).
    pub fn visit_points(
        &self,
        x: &DVector<f64>,
        mut visit: impl FnMut(usize, &Vector2<f64>, &Matrix2x5<f64>, &Matrix2x6<f64>),
    ) -> bool {
        for (v, view) in self.views.iter().enumerate() {
            let (cam, jl) = self.camera_at(x, v);
            if cam.f <= 0.0 || !cam.f.is_finite() {
                return false;
            }
            for (pw, obs) in view.world.iter().zip(&view.image) {
                let rp = cam.r * pw.coords;
                let pc = Point3::from(rp + cam.t);
                let Some(d) = project_with_derivatives(&cam, &pc) else {
                    return false;
                };
                let e = d.pixel - obs.coords;
                let dw = d.d_pc * (-skew(&rp) * jl);
                let mut dp = Matrix2x6::zeros();
                dp.fixed_view_mut::<2, 3>(0, 0).copy_from(&dw);
                dp.fixed_view_mut::<2, 3>(0, 3).copy_from(&d.d_pc);
                visit(v, &e, &d.d_intr, &dp);
            }
        }
        true
    }

    /// Sets the parameter vector.
    pub fn set_x(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
    }

    /// The parameter vector.
    pub fn x_now(&self) -> &DVector<f64> {
        &self.x
    }

    /// Jacobian at the current parameters.
    pub fn jacobian_now(&self) -> Option<DMatrix<f64>> {
        self.evaluate(true).and_then(|(_, j)| j)
    }

    /// Residuals at the current parameters.
    pub fn residuals_now(&self) -> Option<DVector<f64>> {
        self.evaluate(false).map(|(r, _)| r)
    }

    /// Parameter vector (for tests).
    #[cfg(test)]
    pub fn x(&self) -> &DVector<f64> {
        &self.x
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Bundle<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        match self.evaluate(false) {
            Some((r, _)) => Some(r),
            // an invalid trial step (point behind the camera, beyond the distortion fold,
            // f ≤ 0): a huge residual makes the solver reject it and shrink its step
            None => Some(DVector::from_element(self.m, 1e12)),
        }
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        self.jacobian_now()
    }
}

/// Result of a bundle refinement.
pub(crate) struct Refined {
    pub cameras: Vec<Camera>,
    pub evaluations: usize,
    pub termination: String,
    /// Covariance of the parameters (σ² (JᵀJ)⁻¹), layout as the bundle's x.
    pub covariance: Option<DMatrix<f64>>,
    pub free: Free,
}

/// Runs the refinement from `start`.
///
/// # Errors
/// [`VisionError::BehindCamera`]-like failures of the start become
/// [`VisionError::DegenerateCalibration`]; a failed solver becomes
/// [`VisionError::NoConvergence`] with the best camera.
pub(crate) fn refine(
    start: &[Camera],
    views: &[CalibrationPoints],
    free: Free,
    options: &FullOptions,
    stage: &'static str,
) -> Result<Refined> {
    let bundle = Bundle::new(start, views, free);
    if bundle.residuals_now().is_none() {
        return Err(VisionError::DegenerateCalibration {
            reason: format!(
                "{stage}: the starting camera cannot project every point (behind the camera \
                 or beyond the distortion fold)"
            ),
        });
    }
    let m = bundle.residual_count();
    let n = bundle.parameter_count();
    let lm = LevenbergMarquardt::new()
        .with_ftol(options.ftol)
        .with_xtol(options.xtol)
        .with_gtol(options.gtol)
        .with_patience(options.patience);
    let (bundle, report) = lm.minimize(bundle);
    let cameras = bundle.cameras();
    use levenberg_marquardt::TerminationReason as T;
    let ok = matches!(
        report.termination,
        T::Converged { .. } | T::ResidualsZero | T::Orthogonal | T::NoImprovementPossible(_)
    );
    if !ok || cameras.iter().any(|c| c.validate().is_err()) {
        return Err(VisionError::NoConvergence {
            stage,
            reason: format!("{:?}", report.termination),
            best: Box::new(cameras[0].clone()),
        });
    }
    let covariance = covariance(&bundle, m, n);
    Ok(Refined {
        cameras,
        evaluations: report.number_of_evaluations,
        termination: format!("{:?}", report.termination),
        covariance,
        free,
    })
}

/// σ² (JᵀJ)⁻¹ with σ² = SSE / (m − n), inverted after scaling the columns to unit norm.
fn covariance(bundle: &Bundle<'_>, m: usize, n: usize) -> Option<DMatrix<f64>> {
    if m <= n {
        return None;
    }
    let (res, jac) = bundle.evaluate(true)?;
    let jac = jac?;
    let sigma2 = res.norm_squared() / (m - n) as f64;
    covariance_from_jacobian(&jac, sigma2)
}

/// `σ² (JᵀJ)⁻¹`, `None` when `JᵀJ` is singular.
pub(crate) fn covariance_from_jacobian(jac: &DMatrix<f64>, sigma2: f64) -> Option<DMatrix<f64>> {
    let n = jac.ncols();
    let scale: Vec<f64> = (0..n)
        .map(|j| {
            let s = jac.column(j).norm();
            if s > 0.0 { 1.0 / s } else { 1.0 }
        })
        .collect();
    let mut js = jac.clone();
    for (j, s) in scale.iter().enumerate() {
        js.column_mut(j).scale_mut(*s);
    }
    let jtj = js.transpose() * &js;
    let inv = jtj.cholesky()?.inverse();
    let mut cov = inv * sigma2;
    for i in 0..n {
        for j in 0..n {
            cov[(i, j)] *= scale[i] * scale[j];
        }
    }
    Some(cov)
}

/// `σ² A⁻¹` for the normal matrix `A = JᵀJ`, inverted after scaling to unit diagonal
/// (the same conditioning as [`covariance_from_jacobian`]'s column scaling); `None` when
/// `A` is singular.
pub(crate) fn covariance_from_normal(a: &DMatrix<f64>, sigma2: f64) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let scale: Vec<f64> = (0..n)
        .map(|j| {
            let d = a[(j, j)];
            if d > 0.0 { 1.0 / d.sqrt() } else { 1.0 }
        })
        .collect();
    let scaled = DMatrix::from_fn(n, n, |i, j| a[(i, j)] * scale[i] * scale[j]);
    let inv = scaled.cholesky()?.inverse();
    Some(DMatrix::from_fn(n, n, |i, j| {
        inv[(i, j)] * sigma2 * scale[i] * scale[j]
    }))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::camera::SensorConstants;

    #[test]
    fn analytic_jacobian_matches_finite_difference() {
        let mut s = SensorConstants::photometrics_star_i();
        s.sx = 1.01;
        let cam = Camera::from_rpy(
            s,
            70.0,
            -6e-4,
            [0.5, 0.02, 0.03],
            Vector3::new(-100.0, -85.0, 2000.0),
        )
        .unwrap();
        let mut world = Vec::new();
        for i in 0..5 {
            for j in 0..4 {
                world.push(Point3::new(
                    10.0 + 40.0 * f64::from(i),
                    10.0 + 50.0 * f64::from(j),
                    f64::from(i % 3) * 20.0,
                ));
            }
        }
        let image: Vec<_> = world.iter().map(|p| cam.project(p).unwrap()).collect();
        let views = vec![CalibrationPoints::new(world, image).unwrap()];
        let mut cam2 = cam.clone();
        cam2.kappa1 = -5e-4;
        let mut b = Bundle::new(
            &[cam2],
            &views,
            Free {
                center: true,
                sx: true,
            },
        );
        // move ω away from zero to exercise J_l
        let mut x = b.x().clone();
        let o = 5;
        x[o] = 0.01;
        x[o + 1] = -0.02;
        x[o + 2] = 0.015;
        b.set_params(&x);
        let ja = b.jacobian_now().unwrap();
        let r0 = b.residuals_now().unwrap();
        for j in 0..x.len() {
            let h = 1e-6 * x[j].abs().max(1e-3);
            let mut xp = x.clone();
            xp[j] += h;
            let mut xm = x.clone();
            xm[j] -= h;
            b.set_params(&xp);
            let rp = b.residuals_now().unwrap();
            b.set_params(&xm);
            let rm = b.residuals_now().unwrap();
            let num = (rp - rm) / (2.0 * h);
            let an = ja.column(j);
            let scale = an.norm().max(1e-9);
            let err = (num - an).norm() / scale;
            assert!(err < 1e-5, "column {j}: relative error {err}");
            b.set_params(&x);
        }
        assert_eq!(r0.len(), 40);
    }
}
