//! The crate's error type.

use cps_spmodel::{EntityKind, SpError};
use thiserror::Error;

use crate::GaussianState;

/// Errors of the filters. Bad input (NaN, wrong sizes, covariances that are not symmetric
/// positive semi-definite, singular innovation covariances, unknown feature indices) is
/// reported here, never by a panic.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum FilterError {
    /// A mean, location, odometry reading, Jacobian or covariance holds NaN or ±∞.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// What held the value (e.g. "odometry", "innovation").
        what: &'static str,
    },
    /// A vector or matrix does not have the size the state or the entity requires.
    #[error("dimension mismatch in {what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// What was checked.
        what: &'static str,
        /// The expected dimension.
        expected: usize,
        /// The dimension found.
        found: usize,
    },
    /// A covariance given as input failed validation (not symmetric, not PSD, ...).
    #[error("invalid covariance in {what}: {source}")]
    InvalidCovariance {
        /// Which input.
        what: &'static str,
        /// The reason, from `cps_spmodel::validate_covariance`.
        source: SpError,
    },
    /// A matrix that must be factorised (innovation covariance `S`, information matrix `Y`,
    /// state covariance) is not positive definite.
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
    },
    /// A feature index beyond the map.
    #[error("feature index {index} out of range (map has {len} features)")]
    FeatureIndex {
        /// The index asked for.
        index: usize,
        /// Number of features in the map.
        len: usize,
    },
    /// A map feature must be a point or an edge (a robot-kind entity is not a feature).
    #[error("entity kind {kind:?} cannot be a map feature (use Point or Edge)")]
    UnsupportedFeatureKind {
        /// The kind given.
        kind: EntityKind,
    },
    /// An error of the SPmodel layer (e.g. an unsupported pairing of a point with an edge).
    #[error("spmodel: {0}")]
    Spmodel(#[from] SpError),
    /// The iterated filter did not reach its tolerance; the best estimate is returned.
    #[error(
        "iterated update did not converge in {iterations} iterations (last step {last_step:e})"
    )]
    NotConverged {
        /// Iterations done.
        iterations: usize,
        /// Norm of the last correction step.
        last_step: f64,
        /// The estimate after the last iteration (mean and covariance of the state).
        estimate: Box<GaussianState>,
    },
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, FilterError>;

/// Validates a covariance, mapping the spmodel error with the name of the input.
pub(crate) fn check_cov(c: &nalgebra::DMatrix<f64>, n: usize, what: &'static str) -> Result<()> {
    if c.nrows() != n || c.ncols() != n {
        return Err(FilterError::DimensionMismatch {
            what,
            expected: n,
            found: if c.nrows() != n { c.nrows() } else { c.ncols() },
        });
    }
    cps_spmodel::validate_covariance(c, n)
        .map_err(|source| FilterError::InvalidCovariance { what, source })
}

/// Checks that every entry is finite.
pub(crate) fn check_finite<'a>(
    values: impl IntoIterator<Item = &'a f64>,
    what: &'static str,
) -> Result<()> {
    if values.into_iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(FilterError::NonFinite { what })
    }
}

/// Checks a dimension.
pub(crate) fn check_dim(found: usize, expected: usize, what: &'static str) -> Result<()> {
    if found == expected {
        Ok(())
    } else {
        Err(FilterError::DimensionMismatch {
            what,
            expected,
            found,
        })
    }
}
