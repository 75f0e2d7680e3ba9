#![doc = include_str!("../README.md")]

mod compat;
mod entity;
mod error;
mod gate;
mod hypothesis;
mod jcbb;
mod model;
mod nn;
mod relinearize;
mod unique;

pub use compat::{
    Candidate, CompatibilityMatrix, innovation_covariance, mahalanobis, state_cross_covariance,
};
pub use entity::{EntityModel, EntityModelOptions, MapFeature};
pub use error::{AssocError, Result};
pub use gate::{ChiSquareGate, chi2_quantile};
pub use hypothesis::Hypothesis;
pub use jcbb::{JcbbOptions, JcbbResult, ObservationOrder, Termination, jcbb};
pub use model::{Linearization, PairingModel, StateBlock};
pub use nn::nearest_neighbour;
pub use relinearize::{Relinearized, RelinearizedJcbb, Shiftable, jcbb_relinearized};
pub use unique::{Round, UniqueCandidate, UniqueCandidateOptions, unique_candidate};
