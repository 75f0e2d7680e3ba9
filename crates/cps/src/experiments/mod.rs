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

/// How an association recovery widens the prediction (see [`recover_association`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct RecoveryPolicy {
    /// The step's odometry covariance (in the new robot frame, as `predict` takes it).
    pub q: Matrix3<f64>,
    /// Factor on the prediction covariance per attempt (≤ 1 disables the recovery).
    pub inflation: f64,
    /// Attempts at most.
    pub attempts: usize,
}

/// Association recovery, shared by the experiments. When `needs(&hyp)` says the step's
/// association paired too few observations — the prediction is likely off by more than its
/// covariance allows (a heading error in the odometry's tail), so the true pairings fail
/// the individual gate — the association is retried with a wider prediction: attempt `a`
/// (1, 2, …) adds `(inflation^a − 1)·q` to the state *as predicted* (process noise at this
/// step), and a retry is kept only if it pairs more observations than the best so far. The
/// attempts stop when `needs` no longer holds. Returns the number of retries kept; `state`
/// and `hyp` are the kept ones.
///
/// Without it, a laser step pairs nothing and adds the walls again as new features, and a
/// monocular step fuses a small wrong hypothesis that happens to be jointly compatible; in
/// both the filter goes on, confident, against the wrong features (docs/montecarlo.md).
///
/// # Errors
/// The first error of `inflate` or `associate`.
pub(crate) fn recover_association<S: Clone, H, E>(
    state: &mut S,
    hyp: &mut H,
    policy: RecoveryPolicy,
    needs: impl Fn(&H) -> bool,
    paired: impl Fn(&H) -> usize,
    mut inflate: impl FnMut(&mut S, Matrix3<f64>) -> Result<(), E>,
    mut associate: impl FnMut(&S) -> Result<H, E>,
) -> Result<usize, E> {
    // A NaN factor disables the recovery too.
    if policy.inflation.is_nan() || policy.inflation <= 1.0 || !needs(hyp) {
        return Ok(0);
    }
    // `state` stays the prediction until the end; the best retry's state is kept aside.
    let mut best: Option<S> = None;
    let mut kept = 0;
    let mut factor = 1.0;
    for _ in 0..policy.attempts {
        factor *= policy.inflation;
        let mut trial = state.clone();
        inflate(&mut trial, policy.q * (factor - 1.0))?;
        let retry = associate(&trial)?;
        if paired(&retry) > paired(hyp) {
            best = Some(trial);
            *hyp = retry;
            kept += 1;
            if !needs(hyp) {
                break;
            }
        }
    }
    if let Some(b) = best {
        *state = b;
    }
    Ok(kept)
}

/// A 3 × 3 robot covariance as the dynamic matrix the association crate takes.
pub(crate) fn to_dyn(m: &Matrix3<f64>) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(3, 3, |i, j| m[(i, j)])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A toy filter: the state is the prediction's variance; the association pairs
    /// `⌊variance⌋` observations of 10.
    fn run(inflation: f64, attempts: usize, needed: usize) -> (f64, usize, usize, usize) {
        let mut state = 1.0f64;
        let mut hyp = 1usize;
        let mut calls = 0;
        let kept = recover_association(
            &mut state,
            &mut hyp,
            RecoveryPolicy {
                q: Matrix3::identity(),
                inflation,
                attempts,
            },
            |h: &usize| *h < needed,
            |h: &usize| *h,
            |s: &mut f64, dq: Matrix3<f64>| -> Result<(), ()> {
                *s += dq[(0, 0)];
                Ok(())
            },
            |s: &f64| {
                calls += 1;
                Ok((s.floor() as usize).min(10))
            },
        )
        .unwrap();
        (state, hyp, kept, calls)
    }

    #[test]
    fn recovery_inflates_from_the_prediction_and_keeps_only_better_retries() {
        // Attempt 1: variance 1 + 3 = 4 → 4 pairs (kept, still < 5 needed); attempt 2:
        // 1 + 15 = 16 → 10 pairs (kept).
        assert_eq!(run(4.0, 2, 5), (16.0, 10, 2, 2));
        // Enough after the first retry: no second attempt.
        assert_eq!(run(4.0, 2, 3), (4.0, 4, 1, 1));
        // Not needed, or disabled: nothing is tried.
        assert_eq!(run(4.0, 2, 1), (1.0, 1, 0, 0));
        assert_eq!(run(1.0, 2, 5), (1.0, 1, 0, 0));
        assert_eq!(run(f64::NAN, 2, 5), (1.0, 1, 0, 0));
        // A factor that pairs no more is not kept.
        assert_eq!(run(1.5, 1, 5), (1.0, 1, 0, 1));
    }
}
