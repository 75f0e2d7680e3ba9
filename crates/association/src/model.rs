//! The measurement-model interface: what the association algorithms need to know about a
//! pairing of observation i with feature j, and nothing about sensors.
//!
//! A pairing states an implicit measurement equation `f_ij(x, y_i) = 0` (Castellanos et
//! al. 1999, §3, EIF with implicit equations), linearised at the estimates:
//!
//! ```text
//! f_ij(x, y) ≈ f̂_ij + H_ij (x − x̂) + G_ij (y − ŷ),   x ~ N(x̂, P),   y ~ N(ŷ, C_y)
//! S_ij = H_ij P H_ijᵀ + G_ij C_y G_ijᵀ          (innovation covariance, m × m)
//! ```
//!
//! `H_ij` is given by the blocks of the state it touches (for SLAM: the robot and the one
//! map feature), so that `H P Hᵀ` costs `O(m² · w²)` for blocks of total width w, and not
//! `O(m n²)`, for a state of dimension n.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::{AssocError, ChiSquareGate, Result};

/// One block of a Jacobian with respect to the state: the columns
/// `offset .. offset + block.ncols()` of `H` (all other columns are zero).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateBlock {
    /// First state index touched by this block.
    pub offset: usize,
    /// The dense block (m × width).
    pub block: DMatrix<f64>,
}

impl StateBlock {
    /// A block of `H` starting at state index `offset`.
    pub fn new(offset: usize, block: DMatrix<f64>) -> Self {
        Self { offset, block }
    }

    /// Number of state columns covered.
    pub fn width(&self) -> usize {
        self.block.ncols()
    }
}

/// A linearised pairing of observation i with feature j.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Linearization {
    /// The constraint value `f̂_ij` at the estimates (dimension m; angles normalised).
    pub f: DVector<f64>,
    /// `H_ij = ∂f/∂x` by non-overlapping state blocks (may be empty when the state is
    /// known exactly).
    pub h: Vec<StateBlock>,
    /// `G_ij = ∂f/∂y` (m × dim y). Everything uncertain that is not in the state — the
    /// observation itself, and a priori map features whose covariance is not part of the
    /// state — belongs in `y`.
    pub g: DMatrix<f64>,
    /// `C_y`, the covariance of `y` (dim y × dim y), independent of the state and of the
    /// other observations.
    pub c_y: DMatrix<f64>,
}

impl Linearization {
    /// Dimension m of the constraint.
    pub fn dim(&self) -> usize {
        self.f.len()
    }

    /// `H` as a dense `m × n` matrix (for tests and small states).
    pub fn dense_h(&self, state_dim: usize) -> DMatrix<f64> {
        let mut h = DMatrix::zeros(self.dim(), state_dim);
        for b in &self.h {
            h.view_mut((0, b.offset), (self.dim(), b.width()))
                .copy_from(&b.block);
        }
        h
    }

    /// Checks sizes and finiteness against a state of dimension `state_dim`.
    ///
    /// # Errors
    /// [`AssocError::DimensionMismatch`], [`AssocError::BlockOutOfRange`] or
    /// [`AssocError::NonFinite`], naming observation `i` and feature `j`.
    pub fn validate(&self, state_dim: usize, i: usize, j: usize) -> Result<()> {
        let m = self.dim();
        let nonfinite = |what| AssocError::NonFinite {
            what,
            observation: Some(i),
            feature: Some(j),
        };
        if m == 0 {
            return Err(AssocError::DimensionMismatch {
                what: "constraint dimension",
                expected: 1,
                found: 0,
            });
        }
        if self.f.iter().any(|v| !v.is_finite()) {
            return Err(nonfinite("constraint value f"));
        }
        for b in &self.h {
            if b.block.nrows() != m {
                return Err(AssocError::DimensionMismatch {
                    what: "Jacobian block rows",
                    expected: m,
                    found: b.block.nrows(),
                });
            }
            if b.offset + b.width() > state_dim {
                return Err(AssocError::BlockOutOfRange {
                    observation: i,
                    feature: j,
                    offset: b.offset,
                    width: b.width(),
                    state_dim,
                });
            }
            if b.block.iter().any(|v| !v.is_finite()) {
                return Err(nonfinite("Jacobian H"));
            }
        }
        if self.g.nrows() != m {
            return Err(AssocError::DimensionMismatch {
                what: "Jacobian G rows",
                expected: m,
                found: self.g.nrows(),
            });
        }
        if self.c_y.nrows() != self.g.ncols() || self.c_y.ncols() != self.g.ncols() {
            return Err(AssocError::DimensionMismatch {
                what: "observation covariance",
                expected: self.g.ncols(),
                found: self.c_y.nrows(),
            });
        }
        if self.g.iter().chain(self.c_y.iter()).any(|v| !v.is_finite()) {
            return Err(nonfinite("Jacobian G or observation covariance"));
        }
        Ok(())
    }
}

/// A measurement model for data association: observations `0..num_observations()`,
/// features `0..num_features()`, a state of dimension `state_dim()` whose covariance P the
/// caller supplies to the algorithms.
///
/// Implement [`PairingModel::linearize`]; override [`PairingModel::pre_gate`] with a cheap
/// test for large maps. [`crate::EntityModel`] implements it for SPmodel entities (points,
/// edges/segments, rays) observed from a robot.
pub trait PairingModel {
    /// Number of observations.
    fn num_observations(&self) -> usize;

    /// Number of map features.
    fn num_features(&self) -> usize;

    /// Dimension n of the state (P is n × n).
    fn state_dim(&self) -> usize;

    /// A cheap test run before [`PairingModel::linearize`]: return `false` only if
    /// observation i certainly fails the individual gate with feature j (it must be
    /// conservative: it may keep incompatible pairs, never drop compatible ones). The
    /// default keeps every pair.
    fn pre_gate(&self, i: usize, j: usize, p: &DMatrix<f64>, gate: &ChiSquareGate) -> bool {
        let _ = (i, j, p, gate);
        true
    }

    /// The features that pass [`PairingModel::pre_gate`] for each observation listed (one
    /// list per entry of `observations`, by increasing feature index). The default tests
    /// pair by pair; override it to share per-feature work across observations.
    fn pre_gate_all(
        &self,
        observations: &[usize],
        p: &DMatrix<f64>,
        gate: &ChiSquareGate,
    ) -> Vec<Vec<usize>> {
        observations
            .iter()
            .map(|&i| {
                (0..self.num_features())
                    .filter(|&j| self.pre_gate(i, j, p, gate))
                    .collect()
            })
            .collect()
    }

    /// The linearised pairing of observation i with feature j, or `None` when the pairing
    /// is geometrically impossible (e.g. a map point behind the camera).
    ///
    /// # Errors
    /// Whatever the model cannot compute (non-finite input, unsupported entity kinds).
    fn linearize(&self, i: usize, j: usize) -> Result<Option<Linearization>>;
}
