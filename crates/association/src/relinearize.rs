//! Association at a re-linearisation point (the iterated-EKF idea applied to the gate).
//!
//! With a large heading uncertainty the linearisation at the prior estimate `x̂` is poor
//! for distant features (`r (1 − cos δφ)` is 0.12 m at 8 m and 10°) and the *true*
//! hypothesis can fail the joint test. Linearising instead at a better estimate
//! `x_i = x̂ ⊕ δ` (e.g. `x̂` corrected with a first JCBB hypothesis) while keeping the prior
//! covariance P gives, for `x ~ N(x̂, P)`,
//!
//! ```text
//! f(x) ≈ f(x_i) + H_i (x − x_i)   ⇒   E[f] ≈ f(x_i) − H_i δ,   S = H_i P H_iᵀ + G_i C_y G_iᵀ
//! ```
//!
//! [`Relinearized`] wraps a model built at `x_i` and presents these innovations, so every
//! strategy of the crate runs unchanged on it with the prior P.

use nalgebra::{DMatrix, DVector};

use crate::{AssocError, ChiSquareGate, Linearization, PairingModel, Result};

/// A model linearised at `x_i = x̂ ⊕ δ`, seen from the prior `x̂` (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Relinearized<M> {
    /// The model built at the linearisation point `x_i`.
    pub model: M,
    /// `δ`, the linearisation point relative to the prior estimate, in the state's
    /// perturbation coordinates (dimension n).
    pub delta: DVector<f64>,
}

impl<M: PairingModel> Relinearized<M> {
    /// Wraps `model` (built at `x̂ ⊕ δ`).
    ///
    /// # Errors
    /// [`AssocError::DimensionMismatch`] if `delta` is not of the state's dimension;
    /// [`AssocError::NonFinite`] if it holds NaN or ±∞.
    pub fn new(model: M, delta: DVector<f64>) -> Result<Self> {
        if delta.len() != model.state_dim() {
            return Err(AssocError::DimensionMismatch {
                what: "linearisation offset δ",
                expected: model.state_dim(),
                found: delta.len(),
            });
        }
        if delta.iter().any(|v| !v.is_finite()) {
            return Err(AssocError::NonFinite {
                what: "linearisation offset δ",
                observation: None,
                feature: None,
            });
        }
        Ok(Self { model, delta })
    }
}

impl<M: PairingModel> PairingModel for Relinearized<M> {
    fn num_observations(&self) -> usize {
        self.model.num_observations()
    }

    fn num_features(&self) -> usize {
        self.model.num_features()
    }

    fn state_dim(&self) -> usize {
        self.model.state_dim()
    }

    /// The inner pre-gate bounds `f(x_i)`, not `f(x_i) − H_i δ`: it is used only when
    /// `δ = 0`.
    fn pre_gate(&self, i: usize, j: usize, p: &DMatrix<f64>, gate: &ChiSquareGate) -> bool {
        if self.delta.iter().all(|v| *v == 0.0) {
            self.model.pre_gate(i, j, p, gate)
        } else {
            true
        }
    }

    fn linearize(&self, i: usize, j: usize) -> Result<Option<Linearization>> {
        let Some(mut lin) = self.model.linearize(i, j)? else {
            return Ok(None);
        };
        let n = self.delta.len();
        for b in &lin.h {
            if b.offset + b.width() > n {
                return Err(AssocError::BlockOutOfRange {
                    observation: i,
                    feature: j,
                    offset: b.offset,
                    width: b.width(),
                    state_dim: n,
                });
            }
            lin.f -= &b.block * self.delta.rows(b.offset, b.width());
        }
        Ok(Some(lin))
    }
}
