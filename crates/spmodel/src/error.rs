//! The crate's error type.

use thiserror::Error;

use crate::EntityKind;

/// Errors of the SPmodel crate. Every constructor that takes numbers validates them.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum SpError {
    /// A location, perturbation or covariance holds NaN or ±∞.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// What held the value (e.g. "covariance", "location").
        what: &'static str,
    },
    /// A vector or matrix does not have the size that the entity's binding requires.
    #[error("dimension mismatch in {what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// What was checked.
        what: &'static str,
        /// The expected dimension.
        expected: usize,
        /// The dimension found.
        found: usize,
    },
    /// A covariance matrix is not symmetric (relative asymmetry above 1e-9).
    #[error("covariance is not symmetric (max asymmetry {max_asymmetry:e})")]
    NotSymmetric {
        /// The largest `|C_ij − C_ji|`.
        max_asymmetry: f64,
    },
    /// A covariance matrix has a negative eigenvalue (beyond round-off).
    #[error("covariance is not positive semi-definite (min eigenvalue {min_eigenvalue:e})")]
    NotPositiveSemiDefinite {
        /// The smallest eigenvalue found.
        min_eigenvalue: f64,
    },
    /// A covariance that must be inverted is singular or not positive definite.
    #[error("covariance in {what} is singular")]
    Singular {
        /// Which matrix.
        what: &'static str,
    },
    /// The two entity kinds share no constraint in this order (swap them: e.g. pair an edge
    /// with a point, not a point with an edge).
    #[error("unsupported pairing of {e:?} with {g:?}")]
    UnsupportedPairing {
        /// Kind of the local entity E.
        e: EntityKind,
        /// Kind of the map entity G.
        g: EntityKind,
    },
    /// A segment extent with its end before its start, or non-finite.
    #[error("invalid segment extent [{start}, {end}]")]
    InvalidExtent {
        /// Start abscissa (m).
        start: f64,
        /// End abscissa (m).
        end: f64,
    },
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, SpError>;
