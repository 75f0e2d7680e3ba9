#![doc = include_str!("../README.md")]

mod eif;
mod ekf;
mod error;
mod linalg;
mod localizer;
mod measurement;
mod motion;
mod spmap;
mod state;

pub use eif::{IteratedOptions, IteratedResult, eif_update, eif_update_iterated};
pub use ekf::{CovarianceForm, UpdateReport, ekf_predict, ekf_update};
pub use error::{FilterError, Result};
pub use localizer::{EifReport, MapPairingObs, RobotEif};
pub use measurement::{ImplicitMeasurement, ImplicitModel};
pub use motion::{odometry_jacobian, predict_robot};
pub use spmap::{
    Extent, Feature, Innovation, ObservedEntity, PairingObs, SpMap, SpMapData, SpMapOptions,
};
pub use state::{GaussianState, InformationState, nees};
