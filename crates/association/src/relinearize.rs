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
use serde::{Deserialize, Serialize};

use crate::{AssocError, ChiSquareGate, Linearization, PairingModel, Result};

/// A model linearised at `x_i = x̂ ⊕ δ`, seen from the prior `x̂` (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// A model that can be rebuilt at another estimate `x̂ ⊕ δ` of the state (for
/// [`jcbb_relinearized`]).
pub trait Shiftable: PairingModel + Sized {
    /// The model at `x̂ ⊕ δ`.
    ///
    /// # Errors
    /// A `δ` of the wrong size, or what the model cannot compute.
    fn shifted(&self, delta: &DVector<f64>) -> Result<Self>;
}

impl Shiftable for crate::EntityModel {
    fn shifted(&self, delta: &DVector<f64>) -> Result<Self> {
        crate::EntityModel::shifted(self, delta)
    }
}

/// The outcome of [`jcbb_relinearized`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelinearizedJcbb {
    /// The chosen pass's result (`nodes` summed over all passes).
    pub result: crate::JcbbResult,
    /// The compatibility matrix of that pass: its linearisations (innovations
    /// `f(x_i) − H_i δ` with `H_i` at `x_i`, covariances with the prior P) are what a filter
    /// should update with.
    pub compat: crate::CompatibilityMatrix,
    /// The linearisation offset `δ` of that pass (zero for the first).
    pub delta: DVector<f64>,
    /// Which pass was chosen (0 = the prior linearisation).
    pub pass: usize,
}

/// JCBB at the prior, then `passes` more JCBB searches, each linearised at the state
/// corrected by the previous hypothesis ([`crate::CompatibilityMatrix::state_correction`],
/// [`Relinearized`]) with the prior covariance P. The pairs tested again are those the
/// model's pre-gate keeps at the prior (the innovations agree to first order). The pass
/// with the most pairings is returned (ties: the later pass).
///
/// In the benchmark scenes (0.3 m / 5° robot, features up to 9 m away) one extra pass
/// raises the scenes paired entirely right from ≈ 65 % to ≈ 80 % for about twice the cost
/// (docs/performance.md).
///
/// # Errors
/// As [`crate::CompatibilityMatrix::compute`], [`crate::jcbb`] and [`Shiftable::shifted`].
pub fn jcbb_relinearized<M: Shiftable>(
    model: &M,
    p: &DMatrix<f64>,
    gate: &ChiSquareGate,
    options: &crate::JcbbOptions,
    passes: usize,
) -> Result<RelinearizedJcbb> {
    let all: Vec<usize> = (0..model.num_observations()).collect();
    let lists = model.pre_gate_all(&all, p, gate);
    let compat = crate::CompatibilityMatrix::compute_pairs(model, p, gate, &all, &lists)?;
    let result = crate::jcbb(&compat, p, gate, options)?;
    let mut nodes = result.nodes;
    let mut best = RelinearizedJcbb {
        result,
        compat,
        delta: DVector::zeros(model.state_dim()),
        pass: 0,
    };
    let mut last_pairs = best.result.hypothesis.pairs();
    let mut last_compat = best.compat.clone();
    for pass in 1..=passes {
        let delta = last_compat.state_correction(p, &last_pairs)?;
        let relin = Relinearized::new(model.shifted(&delta)?, delta.clone())?;
        let compat = crate::CompatibilityMatrix::compute_pairs(&relin, p, gate, &all, &lists)?;
        let result = crate::jcbb(&compat, p, gate, options)?;
        nodes += result.nodes;
        last_pairs = result.hypothesis.pairs();
        last_compat = compat.clone();
        if result.hypothesis.num_paired() >= best.result.hypothesis.num_paired() {
            best = RelinearizedJcbb {
                result,
                compat,
                delta,
                pass,
            };
        }
    }
    best.result.nodes = nodes;
    Ok(best)
}
