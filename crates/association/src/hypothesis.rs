//! A data-association hypothesis: for each observation, its feature or "unpaired".

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::{ChiSquareGate, CompatibilityMatrix, Result};

/// A hypothesis `ℋ`: observation i ↦ feature `pairing[i]`, or `None` (spurious, or a new
/// feature to add to the map), with its joint Mahalanobis distance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hypothesis {
    /// `pairing[i]`: the feature paired with observation i, or `None`.
    pub pairing: Vec<Option<usize>>,
    /// Joint Mahalanobis distance `D²_ℋ` of the pairings (0 for none). For
    /// [`crate::UniqueCandidate`] run with state updates between rounds, the sum of the
    /// rounds' joint distances, each at the state of its round.
    pub joint_d2: f64,
    /// Dimension of the joint constraint (sum of the pairings' dimensions).
    pub dim: usize,
    /// Whether `D²_ℋ ≤ χ²_{dim,α}` (always true for JCBB; nearest neighbour and unique
    /// candidate may break it).
    pub jointly_compatible: bool,
}

impl Hypothesis {
    /// The hypothesis pairing nothing, for `num_observations` observations.
    pub fn empty(num_observations: usize) -> Self {
        Self {
            pairing: vec![None; num_observations],
            joint_d2: 0.0,
            dim: 0,
            jointly_compatible: true,
        }
    }

    /// Builds a hypothesis from pairings (observation, feature) that are individually
    /// compatible in `compat`, computing its joint `D²`.
    ///
    /// # Errors
    /// As [`CompatibilityMatrix::joint_d2`].
    pub fn from_pairs(
        compat: &CompatibilityMatrix,
        p: &DMatrix<f64>,
        gate: &ChiSquareGate,
        pairs: &[(usize, usize)],
    ) -> Result<Self> {
        let (joint_d2, dim) = compat.joint_d2(p, pairs)?;
        let mut pairing = vec![None; compat.num_observations()];
        for &(i, j) in pairs {
            pairing[i] = Some(j);
        }
        Ok(Self {
            pairing,
            joint_d2,
            dim,
            jointly_compatible: gate.accepts(joint_d2, dim),
        })
    }

    /// Number of paired observations.
    pub fn num_paired(&self) -> usize {
        self.pairing.iter().filter(|p| p.is_some()).count()
    }

    /// The pairings as (observation, feature), by observation.
    pub fn pairs(&self) -> Vec<(usize, usize)> {
        self.pairing
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.map(|j| (i, j)))
            .collect()
    }

    /// The observations left unpaired (spurious, or new features).
    pub fn unpaired(&self) -> Vec<usize> {
        self.pairing
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.is_none().then_some(i))
            .collect()
    }
}
