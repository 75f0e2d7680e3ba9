//! The extended information filter with implicit measurement equations, and its iterated
//! variant (the CPS paper, §3: "we use an Extended Information Filter"; Castellanos et al.
//! 1999, §3; Bar-Shalom, Li, Kirubarajan 2001, §7.2 for the information form).
//!
//! Each linearised pairing `f̂ᵢ + Hᵢ (x − x̂) + Gᵢ v = 0` adds information:
//!
//! ```text
//! Sᵢ = Gᵢ C_yᵢ Gᵢᵀ                     (mᵢ × mᵢ, the only matrices factorised)
//! Y ← Y + Σᵢ Hᵢᵀ Sᵢ⁻¹ Hᵢ
//! y ← y + Σᵢ Hᵢᵀ Sᵢ⁻¹ (Hᵢ x̂ − f̂ᵢ)
//! ```
//!
//! so many pairings cost a sum of small terms. The **iterated** variant re-linearises at the
//! new estimate `xⱼ = Yⱼ⁻¹ yⱼ` (always adding to the same prior `Y₀`, `y₀`: a Gauss–Newton
//! iteration on the MAP problem) until `‖xⱼ₊₁ − xⱼ‖ < tolerance`.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{FilterError, Result, check_dim, check_finite};
use crate::linalg::symmetrize;
use crate::measurement::{ImplicitMeasurement, ImplicitModel};
use crate::state::{GaussianState, InformationState};

/// Options of the iterated EIF.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IteratedOptions {
    /// Maximum number of linearisations (≥ 1). Default 10.
    pub max_iterations: usize,
    /// Stop when the norm of the correction between two iterations falls below this
    /// (state units, e.g. metres/radians mixed). Default 1e-9. `f64::INFINITY` gives the
    /// plain (non-iterated) EIF.
    pub tolerance: f64,
}

impl Default for IteratedOptions {
    fn default() -> Self {
        Self {
            max_iterations: 10,
            tolerance: 1e-9,
        }
    }
}

impl IteratedOptions {
    /// One linearisation at the prior estimate: the plain EIF.
    pub fn single() -> Self {
        Self {
            max_iterations: 1,
            tolerance: f64::INFINITY,
        }
    }
}

/// The result of an iterated update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IteratedResult {
    /// The posterior in moment form.
    pub state: GaussianState,
    /// The posterior in information form (linearised at the last iterate).
    pub info: InformationState,
    /// Linearisations done.
    pub iterations: usize,
    /// Norm of the last correction step.
    pub last_step: f64,
}

/// Adds the information of a batch of implicit measurements linearised at `x_lin`.
///
/// # Errors
/// Dimension mismatch, non-finite values, invalid observation covariances, or a singular
/// measurement noise `Sᵢ = Gᵢ C_yᵢ Gᵢᵀ`. On error `info` is unchanged.
pub fn eif_update(
    info: &mut InformationState,
    x_lin: &DVector<f64>,
    meas: &[ImplicitMeasurement],
) -> Result<()> {
    let n = info.dim();
    check_dim(x_lin.len(), n, "linearisation point")?;
    check_finite(x_lin.iter(), "linearisation point")?;
    let mut dy_mat = DMatrix::zeros(n, n);
    let mut dy_vec = DVector::zeros(n);
    for m in meas {
        m.validate(Some(n))?;
        let s = m.noise();
        let chol = s.cholesky().ok_or(FilterError::NotPositiveDefinite {
            what: "measurement noise G C Gᵀ",
        })?;
        // Sᵢ⁻¹ Hᵢ and Sᵢ⁻¹ (Hᵢ x − f̂ᵢ) by Cholesky solves.
        let s_inv_h = chol.solve(&m.h);
        let z = &m.h * x_lin - &m.f;
        let s_inv_z = chol.solve(&z);
        dy_mat += m.h.transpose() * s_inv_h;
        dy_vec += m.h.transpose() * s_inv_z;
    }
    info.info_matrix += dy_mat;
    symmetrize(&mut info.info_matrix);
    info.info_vector += dy_vec;
    Ok(())
}

/// The iterated EIF: starting at `x_start` (usually the prior mean), re-linearises `model`
/// at each new estimate, always adding the information to `prior`, until the correction
/// is below `opts.tolerance`.
///
/// # Errors
/// [`FilterError::NotConverged`] (with the last estimate) after `opts.max_iterations`; the
/// errors of [`eif_update`]; [`FilterError::NotPositiveDefinite`] if the posterior
/// information matrix is singular.
pub fn eif_update_iterated<M: ImplicitModel + ?Sized>(
    prior: &InformationState,
    x_start: &DVector<f64>,
    model: &M,
    opts: &IteratedOptions,
) -> Result<IteratedResult> {
    check_dim(x_start.len(), prior.dim(), "start of iteration")?;
    let mut x = x_start.clone();
    let mut last = None;
    let max = opts.max_iterations.max(1);
    for it in 1..=max {
        let meas = model.linearize(&x)?;
        let mut info = prior.clone();
        eif_update(&mut info, &x, &meas)?;
        let state = info.to_gaussian()?;
        let step = (&state.mean - &x).norm();
        x = state.mean.clone();
        if step < opts.tolerance {
            return Ok(IteratedResult {
                state,
                info,
                iterations: it,
                last_step: step,
            });
        }
        last = Some((state, step));
    }
    match last {
        Some((state, step)) => Err(FilterError::NotConverged {
            iterations: max,
            last_step: step,
            estimate: Box::new(state),
        }),
        None => Err(FilterError::NonFinite {
            what: "iterated update",
        }),
    }
}
