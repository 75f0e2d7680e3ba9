//! Levenberg–Marquardt for the multi-view bundle on its block-structured normal equations
//! (B. Triggs et al. 2000, "Bundle adjustment — a modern
//! synthesis", §6.1; Hartley & Zisserman 2004, appendix A6.3).
//!
//! The parameters are the shared intrinsics `a` (f, κ1, [Cx, Cy], [sx]) and one pose block
//! `b_v` = (ω, T) per view. View v's residuals depend on `a` and `b_v` only, so
//!
//! ```text
//! JᵀJ = [ U    W₁  …  W_V ]        U  = Σ_v J_aᵥᵀ J_aᵥ   (≤ 5 × 5)
//!       [ W₁ᵀ  V₁        ]        W_v = J_aᵥᵀ J_bᵥ       (≤ 5 × 6)
//!       [ ⋮        ⋱     ]        V_v = J_bᵥᵀ J_bᵥ       (6 × 6)
//!       [ W_Vᵀ        V_V ]
//! ```
//!
//! The damped step `(JᵀJ + μ D) h = −g` (`D = diag JᵀJ`, Marquardt's scaling) is solved by
//! eliminating the pose blocks — the Schur complement
//! `S = U + μD_U − Σ_v W_v (V_v + μD_v)⁻¹ W_vᵀ`, `S h_a = −g_a + Σ_v W_v (V_v + μD_v)⁻¹ g_v`,
//! then `h_v = −(V_v + μD_v)⁻¹ (g_v + W_vᵀ h_a)` — so an iteration costs O(V) (one 6 × 6
//! Cholesky factorisation per view and one ≤ 5 × 5 one), where the dense solver of the
//! `levenberg-marquardt` crate factors the whole (2n × (p + 6V)) Jacobian, O(n V²).
//! Damping follows Nielsen (1999) as in Madsen, Nielsen & Tingleff, "Methods for
//! non-linear least squares problems" (2004), §3.2: μ₀ = 1e-3, on an accepted step
//! μ ← μ max(1/3, 1 − (2ρ − 1)³), on a rejected one μ ← μν, ν ← 2ν. Stopping: MINPACK's
//! tests (relative reduction ≤ ftol, scaled step ≤ xtol × scaled x, largest cosine between
//! the residual and a Jacobian column ≤ gtol).
//!
//! Written with nalgebra's fixed-size matrices rather than a sparse solver crate: the
//! structure is one dense border of ≤ 5 columns on 6 × 6 blocks, which fixed-size
//! Cholesky factorisations handle with no allocation per point or per iteration, and a
//! general sparse factorisation would only rediscover this ordering.

use nalgebra::{DMatrix, DVector, Matrix5, Matrix5x6, Matrix6, Vector5, Vector6};

use super::FullOptions;
use super::full::{Bundle, Free, Refined, covariance_from_normal};
use crate::calib::CalibrationPoints;
use crate::camera::Camera;
use crate::{Result, VisionError};

/// The normal equations at one parameter vector, in blocks (intrinsics in the full
/// five-slot layout, fixed ones zeroed).
struct Normal {
    u: Matrix5<f64>,
    ga: Vector5<f64>,
    w: Vec<Matrix5x6<f64>>,
    v: Vec<Matrix6<f64>>,
    gv: Vec<Vector6<f64>>,
    /// ½ ‖r‖².
    cost: f64,
}

impl Normal {
    fn new(views: usize) -> Self {
        Self {
            u: Matrix5::zeros(),
            ga: Vector5::zeros(),
            w: vec![Matrix5x6::zeros(); views],
            v: vec![Matrix6::zeros(); views],
            gv: vec![Vector6::zeros(); views],
            cost: 0.0,
        }
    }

    /// Accumulates the blocks at `x`; `false` when a point cannot be projected.
    fn build(&mut self, bundle: &Bundle<'_>, x: &DVector<f64>, mask: &Vector5<f64>) -> bool {
        self.u.fill(0.0);
        self.ga.fill(0.0);
        for ((w, v), g) in self.w.iter_mut().zip(&mut self.v).zip(&mut self.gv) {
            w.fill(0.0);
            v.fill(0.0);
            g.fill(0.0);
        }
        let mut cost = 0.0;
        let (u, ga, w, v, gv) = (
            &mut self.u,
            &mut self.ga,
            &mut self.w,
            &mut self.v,
            &mut self.gv,
        );
        let ok = bundle.visit_points(x, |k, e, da, dp| {
            let mut ja = *da;
            for c in 0..5 {
                if mask[c] == 0.0 {
                    ja.column_mut(c).fill(0.0);
                }
            }
            *u += ja.transpose() * ja;
            *ga += ja.transpose() * e;
            w[k] += ja.transpose() * dp;
            v[k] += dp.transpose() * dp;
            gv[k] += dp.transpose() * e;
            cost += 0.5 * e.norm_squared();
        });
        for c in 0..5 {
            if mask[c] == 0.0 {
                self.u[(c, c)] = 1.0;
            }
        }
        self.cost = cost;
        ok && cost.is_finite()
    }

    /// Largest cosine between the residual and a Jacobian column (MINPACK's gtol test).
    fn max_cosine(&self, mask: &Vector5<f64>) -> f64 {
        let rnorm = (2.0 * self.cost).sqrt();
        if rnorm == 0.0 {
            return 0.0;
        }
        let mut worst = 0.0f64;
        for c in 0..5 {
            if mask[c] != 0.0 && self.u[(c, c)] > 0.0 {
                worst = worst.max(self.ga[c].abs() / (self.u[(c, c)].sqrt() * rnorm));
            }
        }
        for (v, g) in self.v.iter().zip(&self.gv) {
            for c in 0..6 {
                if v[(c, c)] > 0.0 {
                    worst = worst.max(g[c].abs() / (v[(c, c)].sqrt() * rnorm));
                }
            }
        }
        worst
    }

    /// The damped step (intrinsics in the five-slot layout, poses per view), or `None`
    /// when a block is not positive definite.
    fn step(
        &self,
        mu: f64,
        floor: f64,
        hv: &mut [Vector6<f64>],
        yv: &mut [Matrix5x6<f64>],
    ) -> Option<Vector5<f64>> {
        let damp = |d: f64| mu * d.max(floor);
        let mut s = self.u;
        for c in 0..5 {
            s[(c, c)] += damp(self.u[(c, c)]);
        }
        let mut b = -self.ga;
        for (k, ((w, v), g)) in self.w.iter().zip(&self.v).zip(&self.gv).enumerate() {
            let mut vd = *v;
            for c in 0..6 {
                vd[(c, c)] += damp(v[(c, c)]);
            }
            let chol = vd.cholesky()?;
            // Y = W V⁻¹ (V symmetric: Yᵀ = V⁻¹ Wᵀ)
            let y = chol.solve(&w.transpose()).transpose();
            s -= y * w.transpose();
            b += y * g;
            yv[k] = y;
            hv[k] = chol.solve(g);
        }
        let ha = s.cholesky()?.solve(&b);
        // h_v = −V⁻¹ (g_v + Wᵀ h_a) = −V⁻¹ g_v − Yᵀ h_a
        for (h, y) in hv.iter_mut().zip(yv.iter()) {
            *h = -(*h) - y.transpose() * ha;
        }
        ha.iter().all(|v| v.is_finite()).then_some(ha)
    }
}

/// The multi-view refinement of [`super::full::refine`], solved on the block normal
/// equations (module docs). Same parameters, residuals, tolerances and result layout.
///
/// # Errors
/// As [`super::full::refine`].
pub(crate) fn refine(
    start: &[Camera],
    views: &[CalibrationPoints],
    free: Free,
    options: &FullOptions,
    stage: &'static str,
) -> Result<Refined> {
    let mut bundle = Bundle::new(start, views, free);
    let nv = bundle.view_count();
    let cols = bundle.intrinsic_columns();
    let mask = Vector5::from_fn(|c, _| if cols[c].is_some() { 1.0 } else { 0.0 });
    let ni = free.n_intrinsics();
    let n = bundle.parameter_count();
    let m = bundle.residual_count();
    let mut x = bundle.x_now().clone();
    let mut normal = Normal::new(nv);
    if !normal.build(&bundle, &x, &mask) {
        return Err(VisionError::DegenerateCalibration {
            reason: format!(
                "{stage}: the starting camera cannot project every point (behind the camera \
                 or beyond the distortion fold)"
            ),
        });
    }
    let mut trial = Normal::new(nv);
    let mut hv = vec![Vector6::zeros(); nv];
    let mut yv = vec![Matrix5x6::zeros(); nv];
    let mut x_new = x.clone();
    let max_evaluations = options.patience.saturating_mul(n + 1).max(1);
    let mut evaluations = 1usize;
    let (mut mu, mut nu) = (1e-3f64, 2.0f64);
    let termination: String;
    loop {
        if normal.cost == 0.0 {
            termination = "residuals zero".into();
            break;
        }
        if normal.max_cosine(&mask) <= options.gtol {
            termination = "orthogonal (gtol)".into();
            break;
        }
        if evaluations >= max_evaluations {
            return Err(VisionError::NoConvergence {
                stage,
                reason: format!("{evaluations} evaluations without convergence"),
                best: Box::new(bundle.cameras()[0].clone()),
            });
        }
        if !(mu.is_finite() && mu < 1e32) {
            termination = "no improvement possible (damping exhausted)".into();
            break;
        }
        // diagonal of JᵀJ, the floor keeps unobserved directions damped
        let dmax = (0..5)
            .filter(|&c| mask[c] != 0.0)
            .map(|c| normal.u[(c, c)])
            .chain(normal.v.iter().flat_map(|v| (0..6).map(move |c| v[(c, c)])))
            .fold(0.0f64, f64::max);
        let floor = 1e-12 * dmax.max(f64::MIN_POSITIVE);
        let Some(ha) = normal.step(mu, floor, &mut hv, &mut yv) else {
            mu *= nu;
            nu *= 2.0;
            continue;
        };
        // into the compact parameter vector; predicted reduction ½ hᵀ (μ D h − g)
        let (mut hsq, mut xsq, mut pred) = (0.0, 0.0, 0.0);
        for (c, col) in cols.iter().enumerate() {
            if let Some(j) = *col {
                let d = normal.u[(c, c)].max(floor);
                x_new[j] = x[j] + ha[c];
                hsq += d * ha[c] * ha[c];
                xsq += d * x[j] * x[j];
                pred += 0.5 * (mu * d * ha[c] * ha[c] - ha[c] * normal.ga[c]);
            }
        }
        for (k, h) in hv.iter().enumerate() {
            for c in 0..6 {
                let j = ni + 6 * k + c;
                let d = normal.v[k][(c, c)].max(floor);
                x_new[j] = x[j] + h[c];
                hsq += d * h[c] * h[c];
                xsq += d * x[j] * x[j];
                pred += 0.5 * (mu * d * h[c] * h[c] - h[c] * normal.gv[k][c]);
            }
        }
        evaluations += 1;
        let valid = trial.build(&bundle, &x_new, &mask);
        let actual = normal.cost - trial.cost;
        let rho = if valid && pred > 0.0 {
            actual / pred
        } else {
            -1.0
        };
        if rho > 0.0 {
            let ftol_met =
                actual <= options.ftol * normal.cost && pred <= options.ftol * normal.cost;
            let xtol_met = hsq.sqrt() <= options.xtol * xsq.sqrt();
            std::mem::swap(&mut x, &mut x_new);
            std::mem::swap(&mut normal, &mut trial);
            mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
            nu = 2.0;
            if ftol_met || xtol_met {
                termination = format!("converged (ftol: {ftol_met}, xtol: {xtol_met})");
                break;
            }
        } else {
            if hsq.sqrt() <= options.xtol * xsq.sqrt() {
                termination = "converged (xtol)".into();
                break;
            }
            mu *= nu;
            nu *= 2.0;
        }
    }
    bundle.set_x(&x);
    let cameras = bundle.cameras();
    if cameras.iter().any(|c| c.validate().is_err()) {
        return Err(VisionError::NoConvergence {
            stage,
            reason: termination,
            best: Box::new(cameras[0].clone()),
        });
    }
    let covariance = (m > n)
        .then(|| {
            covariance_from_normal(
                &dense_normal(&normal, &cols, ni, n),
                2.0 * normal.cost / (m - n) as f64,
            )
        })
        .flatten();
    Ok(Refined {
        cameras,
        evaluations,
        termination: format!("Schur LM: {termination}"),
        covariance,
        free,
    })
}

/// `JᵀJ` in the compact parameter layout from its blocks.
fn dense_normal(normal: &Normal, cols: &[Option<usize>; 5], ni: usize, n: usize) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(n, n);
    for (r, cr) in cols.iter().enumerate() {
        let Some(i) = cr else { continue };
        for (c, cc) in cols.iter().enumerate() {
            if let Some(j) = cc {
                a[(*i, *j)] = normal.u[(r, c)];
            }
        }
    }
    for (k, (w, v)) in normal.w.iter().zip(&normal.v).enumerate() {
        let o = ni + 6 * k;
        for r in 0..6 {
            for c in 0..6 {
                a[(o + r, o + c)] = v[(r, c)];
            }
        }
        for (r, cr) in cols.iter().enumerate() {
            let Some(i) = cr else { continue };
            for c in 0..6 {
                a[(*i, o + c)] = w[(r, c)];
                a[(o + c, *i)] = w[(r, c)];
            }
        }
    }
    a
}
