//! Nearest neighbour: each observation takes its individually compatible feature of
//! smallest `D²`, each feature used at most once.
//!
//! Implemented globally greedy: all compatible pairs by increasing `D²`, a pair accepted
//! when neither its observation nor its feature is taken (so the result does not depend
//! on the order of the observations). Cost `O(K log K)` for K compatible pairs.
//! Nearest neighbour ignores the correlation of the pairings through the robot's
//! uncertainty; it fails in ambiguous scenes (Neira & Tardós 2001, §II).

use nalgebra::DMatrix;

use crate::{ChiSquareGate, CompatibilityMatrix, Hypothesis, Result};

/// The nearest-neighbour hypothesis, with its joint `D²` (which may fail the joint gate:
/// see [`Hypothesis::jointly_compatible`]).
///
/// # Errors
/// [`crate::AssocError::Singular`] if the joint innovation covariance of the chosen
/// pairings is not positive definite; a P of the wrong size.
pub fn nearest_neighbour(
    compat: &CompatibilityMatrix,
    p: &DMatrix<f64>,
    gate: &ChiSquareGate,
) -> Result<Hypothesis> {
    compat.validate()?;
    let mut all: Vec<(f64, usize, usize)> = compat
        .candidates
        .iter()
        .enumerate()
        .flat_map(|(i, cs)| cs.iter().map(move |c| (c.d2, i, c.feature)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut obs_used = vec![false; compat.num_observations()];
    let mut feat_used = vec![false; compat.num_features];
    let mut pairs = Vec::new();
    for (_, i, j) in all {
        if !obs_used[i] && !feat_used[j] {
            obs_used[i] = true;
            feat_used[j] = true;
            pairs.push((i, j));
        }
    }
    pairs.sort_unstable();
    Hypothesis::from_pairs(compat, p, gate, &pairs)
}
