//! The paper's two experiments, end to end on a dataset:
//!
//! - [`laser_ekf`]: laser map building and localization with the SPmap EKF (paper §4);
//! - [`monocular_eif`]: localization from monocular vertical edges against the a priori map
//!   with the EIF (paper §3).
//!
//! Both return the per-step estimates ([`crate::eval::StepEstimate`]) that
//! [`crate::eval::evaluate`] scores against the ground truth.

pub mod landmarks;
pub mod laser_ekf;
pub mod monocular_eif;

use cps_dataset::Dataset;
use cps_spmodel::Location;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Which data-association strategy an experiment uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum Association {
    /// The paper's: fuse the observations with exactly one compatible feature, in rounds.
    UniqueCandidate,
    /// The smallest Mahalanobis distance per observation, features used once.
    NearestNeighbour,
    /// Joint compatibility branch and bound (Neira & Tardós 2001).
    Jcbb,
}

impl std::fmt::Display for Association {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Association::UniqueCandidate => "unique-candidate",
            Association::NearestNeighbour => "nearest-neighbour",
            Association::Jcbb => "jcbb",
        })
    }
}

/// Errors of the experiments (bad datasets are reported with the step and the reason).
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The dataset lacks something the experiment needs.
    #[error("dataset {dataset}: {what}")]
    MissingData {
        /// The dataset's name.
        dataset: String,
        /// What is missing.
        what: String,
    },
    /// A step's data could not be used.
    #[error("step {step}: {message}")]
    Step {
        /// The step.
        step: usize,
        /// What went wrong.
        message: String,
    },
    /// Reading an image failed.
    #[error("{path}: {message}")]
    Image {
        /// The image file.
        path: String,
        /// What went wrong.
        message: String,
    },
}

/// The odometric increment `u_k = ⊖x_odo(k−1) ⊕ x_odo(k)` and its covariance, from the
/// dataset's rotate–translate–rotate [`OdometryNoise`] model (or [`odometry_noise`]'s
/// defaults), expressed in the new robot frame as the filters expect (`u = û ⊕ d_u`,
/// `d_u ~ N(0, Q)`).
///
/// [`OdometryNoise`]: cps_dataset::OdometryNoise
pub fn odometry_increment(ds: &Dataset, k: usize) -> (Location, Matrix3<f64>) {
    let a = ds.trajectory[k - 1].odometry;
    let b = ds.trajectory[k].odometry;
    let u = a.relative(&b);
    (u, odometry_noise(ds).covariance(&u))
}

/// The dataset's odometry error coefficients, or, when the manifest has none, 5 % of the
/// distance, 2 % of the angle, 0.01 rad per metre and a 4 mm / 1 mrad floor. (On the MIT
/// CSAIL log, whose import has no model, a 2 mm floor gives a relative-pose error of
/// 0.0357 m / 0.586°, 4 mm 0.0333 m / 0.564°: the scan matcher's prior must not be too sure
/// of small steps.)
pub fn odometry_noise(ds: &Dataset) -> cps_dataset::OdometryNoise {
    ds.manifest
        .odometry
        .clone()
        .unwrap_or(cps_dataset::OdometryNoise {
            translation_per_metre: 0.05,
            translation_floor: 0.004,
            translation_per_radian: 0.0,
            rotation_per_radian: 0.02,
            rotation_per_metre: 0.01,
            rotation_floor: 0.001,
        })
}

/// The initial robot location: the true one when known (the paper starts from the measured
/// location), otherwise the odometric one, with a small covariance.
pub(crate) fn initial_location(ds: &Dataset) -> (Location, Matrix3<f64>) {
    let s = &ds.trajectory[0];
    let x0 = s.truth.unwrap_or(s.odometry);
    let c = Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-6, 1e-6, 1e-7));
    (x0, c)
}

/// The error of step `step` with a message (the experiments' one way to report a failing step).
pub(crate) fn step_err(step: usize) -> impl Fn(&dyn std::fmt::Display) -> ExperimentError {
    move |e| ExperimentError::Step {
        step,
        message: e.to_string(),
    }
}

/// A 3 × 3 robot covariance as the dynamic matrix the association crate takes.
pub(crate) fn to_dyn(m: &Matrix3<f64>) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(3, 3, |i, j| m[(i, j)])
}
