//! The paper's unique-candidate pairing, in rounds (Castellanos et al. 1999, §3): "all
//! observations having only one candidate feature whose location can be considered
//! compatible are fused in the estimation of the robot location … This process … is
//! repeated until none of the remaining observations has a suitable candidate."
//!
//! Each round pairs the not-yet-paired observations that have exactly one individually
//! compatible feature among the features not yet used. If several observations share the
//! same single candidate, none of them is paired (the pairing would be ambiguous). With
//! [`UniqueCandidateOptions::require_mutual`], a feature must in addition be compatible
//! with only one remaining observation. Between rounds the caller fuses the round's
//! pairings (e.g. with the EIF) and recomputes the compatibility with the corrected state.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::{AssocError, ChiSquareGate, CompatibilityMatrix, Hypothesis, Result};

/// Options of the unique-candidate pairing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct UniqueCandidateOptions {
    /// Also require the feature to be compatible with only one remaining observation
    /// (stricter than the paper; default `false`, the paper's rule).
    pub require_mutual: bool,
    /// Condition each round on the pairings of the earlier rounds, with the one
    /// compatibility matrix computed at the prior: a candidate c counts only if
    /// `D²_{ℋ∪c} − D²_ℋ ≤ χ²_{m,α}` for the pairings ℋ accepted so far — what a linear
    /// filter update between the rounds would give, without running the filter. Default
    /// `false`: the caller updates the state and recomputes the matrix between rounds, as
    /// the paper does.
    pub conditional: bool,
}

/// The pairings accepted in one round, with their joint `D²` at the state of the round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Round {
    /// (observation, feature) pairs accepted in this round, by observation.
    pub pairs: Vec<(usize, usize)>,
    /// Joint Mahalanobis distance of the round's pairings.
    pub joint_d2: f64,
    /// Dimension of the round's joint constraint.
    pub dim: usize,
    /// Whether `joint_d2 ≤ χ²_{dim,α}`.
    pub jointly_compatible: bool,
}

/// The state of the unique-candidate rounds: which observations and features are taken.
///
/// ```
/// # use cps_association::{ChiSquareGate, CompatibilityMatrix, Linearization, PairingModel, StateBlock, UniqueCandidate};
/// # use nalgebra::{DMatrix, DVector};
/// # struct Ruler { z: Vec<f64>, c: Vec<f64> }
/// # impl PairingModel for Ruler {
/// #     fn num_observations(&self) -> usize { self.z.len() }
/// #     fn num_features(&self) -> usize { self.c.len() }
/// #     fn state_dim(&self) -> usize { 1 }
/// #     fn linearize(&self, i: usize, j: usize) -> cps_association::Result<Option<Linearization>> {
/// #         Ok(Some(Linearization { f: DVector::from_element(1, self.z[i] - self.c[j]),
/// #             h: vec![StateBlock::new(0, DMatrix::from_element(1, 1, -1.0))],
/// #             g: DMatrix::from_element(1, 1, 1.0), c_y: DMatrix::from_element(1, 1, 1e-4) }))
/// #     }
/// # }
/// let model = Ruler { z: vec![1.0, 2.1], c: vec![1.0, 2.0, 2.3] };
/// let p = DMatrix::from_element(1, 1, 0.01);
/// let gate = ChiSquareGate::default();
/// let mut uc = UniqueCandidate::new(model.num_observations(), model.num_features());
/// loop {
///     let compat = CompatibilityMatrix::compute_for(&model, &p, &gate, &uc.remaining_observations()).unwrap();
///     let round = uc.round(&compat, &p, &gate).unwrap();
///     if round.pairs.is_empty() { break; }
///     // here the EIF would fuse `round.pairs` and update the state and P
/// }
/// assert_eq!(uc.hypothesis().pairing, vec![Some(0), Some(1)]);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UniqueCandidate {
    pairing: Vec<Option<usize>>,
    feature_used: Vec<bool>,
    rounds: Vec<Round>,
    /// The options.
    pub options: UniqueCandidateOptions,
    alpha: f64,
}

impl UniqueCandidate {
    /// Starts with nothing paired.
    pub fn new(num_observations: usize, num_features: usize) -> Self {
        Self::with_options(
            num_observations,
            num_features,
            UniqueCandidateOptions::default(),
        )
    }

    /// Starts with nothing paired, with options.
    pub fn with_options(
        num_observations: usize,
        num_features: usize,
        options: UniqueCandidateOptions,
    ) -> Self {
        Self {
            pairing: vec![None; num_observations],
            feature_used: vec![false; num_features],
            rounds: Vec::new(),
            options,
            alpha: f64::NAN,
        }
    }

    /// The observations not paired yet.
    pub fn remaining_observations(&self) -> Vec<usize> {
        self.pairing
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.is_none().then_some(i))
            .collect()
    }

    /// Whether feature j has been paired already.
    pub fn feature_used(&self, j: usize) -> bool {
        self.feature_used.get(j).copied().unwrap_or(false)
    }

    /// The rounds run so far.
    pub fn rounds(&self) -> &[Round] {
        &self.rounds
    }

    /// One round with the compatibility `compat` computed at the current state and its
    /// covariance `p`: pairs the remaining observations with a unique candidate among the
    /// unused features. An empty round means the process is over.
    ///
    /// # Errors
    /// [`AssocError::DimensionMismatch`] if `compat` does not have as many observations
    /// or features as this state; errors of [`CompatibilityMatrix::joint_d2`].
    pub fn round(
        &mut self,
        compat: &CompatibilityMatrix,
        p: &DMatrix<f64>,
        gate: &ChiSquareGate,
    ) -> Result<Round> {
        if compat.num_observations() != self.pairing.len() {
            return Err(AssocError::DimensionMismatch {
                what: "observations in the compatibility matrix",
                expected: self.pairing.len(),
                found: compat.num_observations(),
            });
        }
        if compat.num_features != self.feature_used.len() {
            return Err(AssocError::DimensionMismatch {
                what: "features in the compatibility matrix",
                expected: self.feature_used.len(),
                found: compat.num_features,
            });
        }
        compat.validate()?;
        self.alpha = gate.alpha();
        // The pairings so far (conditional mode) and their joint D².
        let earlier: Vec<(usize, usize)> = if self.options.conditional {
            self.pairing
                .iter()
                .enumerate()
                .filter_map(|(i, p)| p.map(|j| (i, j)))
                .collect()
        } else {
            Vec::new()
        };
        let (d2_earlier, _) = compat.joint_d2(p, &earlier)?;
        // For each remaining observation: its compatible unused features.
        let mut free_lists: Vec<(usize, Vec<usize>)> = Vec::new();
        for (i, cands) in compat.candidates.iter().enumerate() {
            if self.pairing[i].is_some() {
                continue;
            }
            let mut free = Vec::new();
            for c in cands.iter().filter(|c| !self.feature_used[c.feature]) {
                if self.options.conditional && !earlier.is_empty() {
                    let mut h = earlier.clone();
                    h.push((i, c.feature));
                    let (d2, _) = compat.joint_d2(p, &h)?;
                    if !gate.accepts(d2 - d2_earlier, c.lin.dim()) {
                        continue;
                    }
                }
                free.push(c.feature);
            }
            free_lists.push((i, free));
        }
        let mut sole: Vec<(usize, usize)> = Vec::new();
        let mut obs_per_feature = vec![0usize; self.feature_used.len()];
        let mut sole_per_feature = vec![0usize; self.feature_used.len()];
        for (i, free) in &free_lists {
            for &j in free {
                obs_per_feature[j] += 1;
            }
            if let [j] = free.as_slice() {
                sole.push((*i, *j));
                sole_per_feature[*j] += 1;
            }
        }
        let pairs: Vec<(usize, usize)> = sole
            .into_iter()
            .filter(|&(_, j)| {
                sole_per_feature[j] == 1
                    && (!self.options.require_mutual || obs_per_feature[j] == 1)
            })
            .collect();
        let (joint_d2, dim) = if self.options.conditional && !earlier.is_empty() {
            // The round's share of the joint distance: D²(earlier ∪ round) − D²(earlier).
            let mut all = earlier.clone();
            all.extend_from_slice(&pairs);
            let (d2_all, _) = compat.joint_d2(p, &all)?;
            let dim: usize = pairs
                .iter()
                .filter_map(|&(i, j)| compat.candidate(i, j))
                .map(|c| c.lin.dim())
                .sum();
            (d2_all - d2_earlier, dim)
        } else {
            compat.joint_d2(p, &pairs)?
        };
        for &(i, j) in &pairs {
            self.pairing[i] = Some(j);
            self.feature_used[j] = true;
        }
        let round = Round {
            pairs,
            joint_d2,
            dim,
            jointly_compatible: gate.accepts(joint_d2, dim),
        };
        if !round.pairs.is_empty() {
            self.rounds.push(round.clone());
        }
        Ok(round)
    }

    /// The hypothesis accumulated over the rounds; its `joint_d2` and `dim` are the sums
    /// over the rounds.
    pub fn hypothesis(&self) -> Hypothesis {
        let joint_d2: f64 = self.rounds.iter().map(|r| r.joint_d2).sum();
        let dim: usize = self.rounds.iter().map(|r| r.dim).sum();
        let jointly_compatible = if dim == 0 {
            true
        } else {
            crate::chi2_quantile(dim, self.alpha).is_ok_and(|t| joint_d2 <= t)
        };
        Hypothesis {
            pairing: self.pairing.clone(),
            joint_d2,
            dim,
            jointly_compatible,
        }
    }
}

/// The unique-candidate rounds on one compatibility matrix, without state updates in
/// between (each round only removes the features already taken): what the EIF would pair
/// if it fused everything at the end. The joint `D²` is that of all the pairings together.
///
/// # Errors
/// As [`UniqueCandidate::round`].
pub fn unique_candidate(
    compat: &CompatibilityMatrix,
    p: &DMatrix<f64>,
    gate: &ChiSquareGate,
    options: UniqueCandidateOptions,
) -> Result<Hypothesis> {
    let mut uc =
        UniqueCandidate::with_options(compat.num_observations(), compat.num_features, options);
    let mut pairs = Vec::new();
    loop {
        let round = uc.round(compat, p, gate)?;
        if round.pairs.is_empty() {
            break;
        }
        pairs.extend(round.pairs);
    }
    pairs.sort_unstable();
    Hypothesis::from_pairs(compat, p, gate, &pairs)
}
