//! The crate's error type.

use thiserror::Error;

/// Errors of data association. Bad input (NaN, wrong sizes, singular innovation
/// covariances, invalid significance levels) is reported, never a panic.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum AssocError {
    /// The significance level α is not in the open interval (0, 1).
    #[error("significance level {alpha} is not in (0, 1)")]
    InvalidAlpha {
        /// The offending α.
        alpha: f64,
    },
    /// A χ² quantile was asked for zero degrees of freedom.
    #[error("χ² quantile asked for {dof} degrees of freedom")]
    InvalidDof {
        /// The offending number of degrees of freedom.
        dof: usize,
    },
    /// A matrix or vector has the wrong size.
    #[error("dimension mismatch in {what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// What was checked (e.g. "state covariance", "Jacobian block").
        what: &'static str,
        /// The expected size.
        expected: usize,
        /// The size found.
        found: usize,
    },
    /// A Jacobian block reaches beyond the end of the state.
    #[error(
        "Jacobian block at offset {offset} with {width} columns exceeds the state of dimension {state_dim} (observation {observation}, feature {feature})"
    )]
    BlockOutOfRange {
        /// Observation index.
        observation: usize,
        /// Feature index.
        feature: usize,
        /// Block offset in the state.
        offset: usize,
        /// Block width.
        width: usize,
        /// State dimension.
        state_dim: usize,
    },
    /// A value is NaN or infinite.
    #[error("non-finite value in {what} (observation {observation:?}, feature {feature:?})")]
    NonFinite {
        /// What held the value.
        what: &'static str,
        /// The observation concerned, if any.
        observation: Option<usize>,
        /// The feature concerned, if any.
        feature: Option<usize>,
    },
    /// The innovation covariance `S = H P Hᵀ + G C Gᵀ` of a pairing (or of a joint
    /// hypothesis) is not positive definite.
    #[error(
        "innovation covariance of observation {observation} with feature {feature} is not positive definite"
    )]
    Singular {
        /// Observation index.
        observation: usize,
        /// Feature index.
        feature: usize,
    },
    /// An observation or feature index out of range, or a feature used twice in a
    /// hypothesis.
    #[error("invalid pairing of observation {observation} with feature {feature}: {reason}")]
    InvalidPairing {
        /// Observation index.
        observation: usize,
        /// Feature index.
        feature: usize,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// A model built from inconsistent parts (e.g. a state offset beyond the state, an
    /// entity not centred).
    #[error("invalid model: {what} (index {index})")]
    InvalidModel {
        /// What is wrong.
        what: &'static str,
        /// The observation or feature index concerned.
        index: usize,
    },
    /// The measurement model failed (an SPmodel error).
    #[error("measurement model of observation {observation} with feature {feature}: {source}")]
    Model {
        /// Observation index.
        observation: usize,
        /// Feature index.
        feature: usize,
        /// The underlying error.
        source: cps_spmodel::SpError,
    },
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, AssocError>;
