//! Nonlinear refinement of f, Tz, κ1 with the rest fixed (Tsai 1987, §III-B stage 2 step
//! ii), exactly as Willson's `cc_/ncc_compute_exact_f_and_Tz`: the residual of point i is
//! the distance in the undistorted sensor plane, in mm,
//!
//!   eᵢ = ‖ f (`x_c`, `y_c`)/`z_c` − (Xd, Yd)(1 + κ1 r²) ‖,
//!
//! minimised by MINPACK's Levenberg–Marquardt with a forward-difference Jacobian (`lmdif`)
//! and Willson's settings (ftol 1e-5, xtol 1e-7, gtol 0, step bound factor 100, scaling by
//! column norms). The `levenberg-marquardt` crate is a port of MINPACK's `lmder`; fed
//! with `lmdif`'s forward differences (with the step of Willson's build, h = 1e-8 |x|) it
//! stops at the same iterate as Willson's program: every printed digit agrees.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Matrix3, Owned, Point3, U3, Vector3};

use super::WillsonLmSettings;
use super::linear::LinearEstimate;

/// The (f, Tz, κ1) problem.
struct ThreeParam<'a> {
    r: Matrix3<f64>,
    tx: f64,
    ty: f64,
    world: &'a [Point3<f64>],
    xd: &'a [f64],
    yd: &'a [f64],
    x: Vector3<f64>,
    epsfcn: f64,
}

impl ThreeParam<'_> {
    fn eval(&self, x: &Vector3<f64>, out: &mut DVector<f64>) {
        let (f, tz, k) = (x[0], x[1], x[2]);
        let r = &self.r;
        for (i, p) in self.world.iter().enumerate() {
            let xc = r[(0, 0)] * p.x + r[(0, 1)] * p.y + r[(0, 2)] * p.z + self.tx;
            let yc = r[(1, 0)] * p.x + r[(1, 1)] * p.y + r[(1, 2)] * p.z + self.ty;
            let zc = r[(2, 0)] * p.x + r[(2, 1)] * p.y + r[(2, 2)] * p.z + tz;
            let xu1 = f * xc / zc;
            let yu1 = f * yc / zc;
            let (xd, yd) = (self.xd[i], self.yd[i]);
            let factor = 1.0 + k * (xd * xd + yd * yd);
            out[i] = (xu1 - xd * factor).hypot(yu1 - yd * factor);
        }
    }
}

impl LeastSquaresProblem<f64, Dyn, U3> for ThreeParam<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, U3>;
    type ParameterStorage = Owned<f64, U3>;

    fn set_params(&mut self, x: &Vector3<f64>) {
        self.x = *x;
    }

    fn params(&self) -> Vector3<f64> {
        self.x
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let mut out = DVector::zeros(self.world.len());
        self.eval(&self.x, &mut out);
        out.iter().all(|v| v.is_finite()).then_some(out)
    }

    fn jacobian(&self) -> Option<nalgebra::OMatrix<f64, Dyn, U3>> {
        // MINPACK fdjac2: h = sqrt(max(epsfcn, machep)) |x_j| (or that root if x_j = 0).
        // Willson's f2c build behaves as if machep < epsfcn = 1e-16, i.e. h = 1e-8 |x_j|:
        // with that step his printed results are reproduced to the last digit, with
        // machep = 2.2e-16 (h = 1.49e-8 |x_j|) the run stops elsewhere in the flat valley
        let n = self.world.len();
        let mut f0 = DVector::zeros(n);
        self.eval(&self.x, &mut f0);
        let eps = if self.epsfcn > 0.0 {
            self.epsfcn.sqrt()
        } else {
            f64::EPSILON.sqrt()
        };
        let mut jac = DMatrix::zeros(n, 3);
        let mut f1 = DVector::zeros(n);
        for j in 0..3 {
            let mut h = eps * self.x[j].abs();
            if h == 0.0 {
                h = eps;
            }
            let mut xp = self.x;
            xp[j] += h;
            self.eval(&xp, &mut f1);
            for i in 0..n {
                jac[(i, j)] = (f1[i] - f0[i]) / h;
            }
        }
        let jac = nalgebra::OMatrix::<f64, Dyn, U3>::from_column_slice(jac.as_slice());
        jac.iter().all(|v| v.is_finite()).then_some(jac)
    }
}

/// Refines (f, Tz, κ1) from the linear estimate; returns them, the number of residual
/// evaluations, the solver's termination reason and the final sum of squares / 2.
pub(crate) fn refine_f_tz_kappa(
    lin: &LinearEstimate,
    world: &[Point3<f64>],
    settings: &WillsonLmSettings,
) -> (Vector3<f64>, usize, String, f64) {
    let problem = ThreeParam {
        r: lin.r,
        tx: lin.tx,
        ty: lin.ty,
        world,
        xd: &lin.xd,
        yd: &lin.yd,
        x: Vector3::new(lin.f, lin.tz, 0.0),
        epsfcn: settings.epsfcn,
    };
    let lm = LevenbergMarquardt::new()
        .with_ftol(settings.ftol)
        .with_xtol(settings.xtol)
        .with_gtol(settings.gtol)
        .with_stepbound(settings.factor)
        .with_patience(settings.patience)
        .with_scale_diag(true);
    let (problem, report) = lm.minimize(problem);
    (
        problem.x,
        report.number_of_evaluations,
        format!("{:?}", report.termination),
        report.objective_function,
    )
}
