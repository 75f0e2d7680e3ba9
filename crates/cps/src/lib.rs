//! `cps`: the CPS experiment — multisensor mobile-robot localization and map building.
//!
//! This crate re-exports every crate of the workspace, so that a user can depend on `cps`
//! alone, and holds the experiments, their evaluation and the `cps` program.

pub use cps_association as association;
pub use cps_dataset as dataset;
pub use cps_filters as filters;
pub use cps_laser as laser;
pub use cps_sim as sim;
pub use cps_spmodel as spmodel;
pub use cps_vision as vision;

pub mod cli;
pub mod commands;
pub mod eval;
pub mod experiments;
pub mod export;
pub mod io;
pub mod montecarlo;
pub mod plot;
pub mod realdata;
pub mod report;
pub mod scoring;
