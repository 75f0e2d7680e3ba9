//! The extended Kalman filter with implicit measurement equations, on a dense state.
//!
//! Update with the stacked linearised measurements (see [`crate::measurement`]):
//!
//! ```text
//! A = P Hᵀ,  S = H A + G C Gᵀ = L Lᵀ (Cholesky),  K = A S⁻¹,
//! x̂ ← x̂ − K f̂,
//! P ← (I − K H) P (I − K H)ᵀ + K R Kᵀ          (Joseph form, Bucy & Joseph 1968)
//!   = P − K Aᵀ − A Kᵀ + (K L)(K L)ᵀ              (the same, in O(n² m))
//! ```
//!
//! or, in [`CovarianceForm::Symmetric`], `P ← P − W Wᵀ` with `W = A L⁻ᵀ` (`= K S Kᵀ`). Both
//! are evaluated as rank-m corrections and symmetrised; only the m × m matrix `S` is
//! factorised, never an n × n matrix inverted (Bar-Shalom, Li, Kirubarajan 2001, §5.2).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{FilterError, Result, check_cov, check_dim, check_finite};
use crate::linalg::{downdate, sub_outer, symmetrize};
use crate::measurement::{ImplicitMeasurement, stack};
use crate::state::GaussianState;

/// How the covariance correction is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum CovarianceForm {
    /// Joseph form `(I − KH) P (I − KH)ᵀ + K R Kᵀ`, expanded to rank-m corrections: stays
    /// positive semi-definite to first order even with an inexact gain. About three times the
    /// work of [`CovarianceForm::Symmetric`].
    #[default]
    Joseph,
    /// `P − W Wᵀ`, `W = P Hᵀ L⁻ᵀ`: the optimal-gain form in square-root (symmetric) shape.
    Symmetric,
}

/// What an update did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateReport {
    /// Total dimension m of the stacked constraints.
    pub dim: usize,
    /// Joint Mahalanobis distance `f̂ᵀ S⁻¹ f̂` of the stacked innovation (χ²(m) if the
    /// pairings are right).
    pub mahalanobis2: f64,
}

/// EKF prediction on a dense state: `x̂ ← new_mean`, `P ← F P Fᵀ + Q`.
///
/// # Errors
/// Dimension mismatch, non-finite values, or `Q` not symmetric PSD.
pub fn ekf_predict(
    state: &mut GaussianState,
    new_mean: DVector<f64>,
    f_jac: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<()> {
    let n = state.dim();
    check_dim(new_mean.len(), n, "predicted mean")?;
    check_finite(new_mean.iter(), "predicted mean")?;
    check_dim(f_jac.nrows(), n, "rows of F")?;
    check_dim(f_jac.ncols(), n, "columns of F")?;
    check_finite(f_jac.iter(), "Jacobian F")?;
    check_cov(q, n, "process noise")?;
    let mut p = f_jac * &state.cov * f_jac.transpose() + q;
    symmetrize(&mut p);
    state.mean = new_mean;
    state.cov = p;
    Ok(())
}

/// EKF update with a batch of implicit measurements, all linearised at `state.mean`.
///
/// # Errors
/// Dimension mismatch, non-finite values, an invalid observation covariance, or an
/// innovation covariance `S` that is not positive definite. On error the state is unchanged.
///
/// ```
/// use cps_filters::{CovarianceForm, GaussianState, ImplicitMeasurement, ekf_update};
/// use nalgebra::{DMatrix, DVector};
/// let mut s = GaussianState::new(DVector::zeros(2), DMatrix::identity(2, 2)).unwrap();
/// // Observe x₀ = 1 with unit variance: f = x₀ − z, G = −1.
/// let z = DVector::from_vec(vec![1.0]);
/// let h = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
/// let m = ImplicitMeasurement::from_linear(&z, &h, &DMatrix::identity(1, 1), &s.mean).unwrap();
/// ekf_update(&mut s, &[m], CovarianceForm::Joseph).unwrap();
/// assert!((s.mean[0] - 0.5).abs() < 1e-12 && (s.cov[(0, 0)] - 0.5).abs() < 1e-12);
/// ```
pub fn ekf_update(
    state: &mut GaussianState,
    meas: &[ImplicitMeasurement],
    form: CovarianceForm,
) -> Result<UpdateReport> {
    let n = state.dim();
    if meas.is_empty() {
        return Ok(UpdateReport {
            dim: 0,
            mahalanobis2: 0.0,
        });
    }
    let (f, h, r) = stack(meas, n)?;
    let a = &state.cov * h.transpose(); // n × m
    let mut s = &h * &a + &r;
    symmetrize(&mut s);
    let gain = kalman_gain(&a, &s, &f)?;
    correct_covariance(&mut state.cov, &a, &gain, form)?;
    state.mean += &gain.correction;
    Ok(UpdateReport {
        dim: f.len(),
        mahalanobis2: gain.d2,
    })
}

/// The gain of a Kalman update in square-root form.
pub(crate) struct Gain {
    /// Cholesky factor `L` of `S`.
    pub l: DMatrix<f64>,
    /// `W = A L⁻ᵀ` (n × m): `K S Kᵀ = W Wᵀ`.
    pub w: DMatrix<f64>,
    /// `−K f̂`.
    pub correction: DVector<f64>,
    /// `f̂ᵀ S⁻¹ f̂`.
    pub d2: f64,
}

const NOT_PD: FilterError = FilterError::NotPositiveDefinite {
    what: "innovation covariance S",
};

/// The gain from `A = P Hᵀ`, `S = H A + R` and `f̂` (Cholesky of the m × m `S`).
pub(crate) fn kalman_gain(a: &DMatrix<f64>, s: &DMatrix<f64>, f: &DVector<f64>) -> Result<Gain> {
    if !crate::linalg::all_finite(s) || !crate::linalg::all_finite(a) {
        return Err(FilterError::NonFinite {
            what: "innovation covariance S",
        });
    }
    let chol = s.clone().cholesky().ok_or(NOT_PD)?;
    let l = chol.l();
    // Wᵀ = L⁻¹ Aᵀ (m × n), u = L⁻¹ f.
    let wt = l.solve_lower_triangular(&a.transpose()).ok_or(NOT_PD)?;
    let u = l.solve_lower_triangular(f).ok_or(NOT_PD)?;
    let d2 = u.norm_squared();
    let w = wt.transpose();
    let correction = -(&w * &u); // −K f = −A S⁻¹ f = −W L⁻¹ f
    if correction.iter().any(|v| !v.is_finite()) || !crate::linalg::all_finite(&w) {
        return Err(FilterError::NonFinite {
            what: "state correction",
        });
    }
    Ok(Gain {
        l,
        w,
        correction,
        d2,
    })
}

/// Applies the covariance correction of `gain` to `p` in place (`A = P Hᵀ`).
pub(crate) fn correct_covariance(
    p: &mut DMatrix<f64>,
    a: &DMatrix<f64>,
    gain: &Gain,
    form: CovarianceForm,
) -> Result<()> {
    match form {
        CovarianceForm::Symmetric => downdate(p, &gain.w),
        CovarianceForm::Joseph => {
            // K = W L⁻¹  ⇒  Kᵀ = L⁻ᵀ Wᵀ.
            let kt = gain
                .l
                .tr_solve_lower_triangular(&gain.w.transpose())
                .ok_or(NOT_PD)?;
            let k = kt.transpose();
            // (I−KH)P(I−KH)ᵀ + KRKᵀ = P − KAᵀ − AKᵀ + K S Kᵀ, with S = HA + R.
            sub_outer(p, &k, a);
            sub_outer(p, a, &k);
            let v = &k * &gain.l; // K S Kᵀ = (K L)(K L)ᵀ
            let vt = v.transpose();
            p.gemm(1.0, &v, &vt, 1.0);
        }
    }
    symmetrize(p);
    Ok(())
}
