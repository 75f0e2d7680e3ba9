#![doc = include_str!("../README.md")]

mod entity;
mod error;
mod location;
mod pairing;
mod segment;
mod uncertain;

#[cfg(feature = "proptest")]
pub mod strategies;

pub use entity::EntityKind;
pub use error::{Result, SpError};
pub use location::{
    Location, differential_jacobian, j_inverse, j1_compose, j2_compose, normalize_angle,
    numerical_jacobian,
};
pub use pairing::{Pairing, pairing_binding, pairing_rows};
pub use segment::{Line, Segment, point_entity, point_from_entity};
pub use uncertain::{UncertainLocation, symmetrize, validate_covariance};
