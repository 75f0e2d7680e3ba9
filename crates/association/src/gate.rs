//! The χ² gate: `D² ≤ χ²_{m,α}` (Castellanos et al. 1999, §4; Bar-Shalom & Fortmann 1988).
//!
//! Under the Gaussian hypothesis the Mahalanobis distance `D²` of a correct pairing of
//! dimension m follows χ²(m); the gate rejects a correct pairing with probability α.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, Continuous, ContinuousCDF};

use crate::{AssocError, Result};

/// Upper χ² quantile `χ²_{m,α}`: the value exceeded with probability α by a χ²(m)
/// variable, for any m ≥ 1 and α in (0, 1).
///
/// statrs' `inverse_cdf` gives the starting point (bisection then Newton on the CDF);
/// a few Newton steps on the survival function `Q(x) = α` follow, which keep full relative
/// precision for small α where `1 − α` would cancel.
///
/// ```
/// let q = cps_association::chi2_quantile(2, 0.05).unwrap();
/// assert!((q - 5.991464547107979).abs() < 1e-9);
/// ```
///
/// # Errors
/// [`AssocError::InvalidAlpha`] unless `0 < α < 1`; [`AssocError::InvalidDof`] for m = 0.
pub fn chi2_quantile(dof: usize, alpha: f64) -> Result<f64> {
    // The comparison form also rejects NaN.
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(AssocError::InvalidAlpha { alpha });
    }
    if dof == 0 {
        return Err(AssocError::InvalidDof { dof });
    }
    let dist = ChiSquared::new(dof as f64).map_err(|_| AssocError::InvalidDof { dof })?;
    let mut x = dist.inverse_cdf(1.0 - alpha);
    if !(x.is_finite() && x > 0.0) {
        x = dof as f64;
    }
    for _ in 0..50 {
        let pdf = dist.pdf(x);
        if !(pdf.is_finite() && pdf > 0.0) {
            break;
        }
        // Q(x) = sf(x); Q'(x) = −pdf(x); Newton on Q(x) − α = 0, kept positive.
        let step = (dist.sf(x) - alpha) / pdf;
        let next = if x + step > 0.0 { x + step } else { 0.5 * x };
        let done = (next - x).abs() <= 1e-14 * x.max(1.0);
        x = next;
        if done {
            break;
        }
    }
    Ok(x)
}

/// A χ² gate at significance level α with its quantiles cached for dimensions
/// `1..=max_dof` (larger dimensions are computed on demand).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChiSquareGate {
    alpha: f64,
    /// `thresholds[m − 1] = χ²_{m,α}`.
    thresholds: Vec<f64>,
}

impl ChiSquareGate {
    /// Dimensions cached by [`ChiSquareGate::new`].
    pub const DEFAULT_MAX_DOF: usize = 128;

    /// A gate at level α (the probability of rejecting a correct pairing), caching
    /// dimensions up to [`ChiSquareGate::DEFAULT_MAX_DOF`].
    ///
    /// # Errors
    /// [`AssocError::InvalidAlpha`] unless `0 < α < 1`.
    pub fn new(alpha: f64) -> Result<Self> {
        Self::with_max_dof(alpha, Self::DEFAULT_MAX_DOF)
    }

    /// A gate at level α caching dimensions `1..=max_dof`.
    ///
    /// # Errors
    /// [`AssocError::InvalidAlpha`] unless `0 < α < 1`.
    pub fn with_max_dof(alpha: f64, max_dof: usize) -> Result<Self> {
        let thresholds = (1..=max_dof.max(1))
            .map(|m| chi2_quantile(m, alpha))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { alpha, thresholds })
    }

    /// The significance level α.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The largest cached dimension.
    pub fn max_cached_dof(&self) -> usize {
        self.thresholds.len()
    }

    /// `χ²_{m,α}`; 0 for m = 0 (an empty hypothesis has D² = 0 and passes).
    pub fn threshold(&self, dof: usize) -> f64 {
        if dof == 0 {
            return 0.0;
        }
        match self.thresholds.get(dof - 1) {
            Some(&t) => t,
            // α was validated at construction and dof ≥ 1, so this cannot fail; NaN would
            // make every test fail rather than panic.
            None => chi2_quantile(dof, self.alpha).unwrap_or(f64::NAN),
        }
    }

    /// Whether `d2` passes the gate in dimension `dof`.
    pub fn accepts(&self, d2: f64, dof: usize) -> bool {
        d2 <= self.threshold(dof)
    }
}

impl Default for ChiSquareGate {
    /// α = 0.05, the customary level (the paper does not state its α).
    fn default() -> Self {
        match Self::new(0.05) {
            Ok(g) => g,
            // Unreachable for α = 0.05; kept panic-free.
            Err(_) => Self {
                alpha: 0.05,
                thresholds: (1..=Self::DEFAULT_MAX_DOF).map(wilson_hilferty).collect(),
            },
        }
    }
}

/// Wilson–Hilferty approximation of `χ²_{m,0.05}` (only a fallback).
fn wilson_hilferty(m: usize) -> f64 {
    let m = m as f64;
    let z = 1.644_853_626_951_472_2;
    let a = 2.0 / (9.0 * m);
    m * (1.0 - a + z * a.sqrt()).powi(3)
}
