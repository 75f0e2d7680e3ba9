//! Evaluation of an estimated trajectory against ground truth (the paper's Fig. 9): per-step
//! errors in x, y, φ with their 2σ bounds, RMS and maximum errors, the share of steps inside
//! 2σ, the NEES `ε = eᵀ P⁻¹ e` with its χ² bounds, and the odometry's own errors.
//!
//! Errors are `e = x_true − x̂` in the world frame (angle normalised); the covariance is the
//! world-frame covariance of the robot location (see [`robot_covariance_world`]).

use cps_spmodel::Location;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// One step of an estimated trajectory, as the experiments record it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepEstimate {
    /// Step index.
    pub step: usize,
    /// Time (s).
    pub time: f64,
    /// Estimated robot location `x̂_WR`.
    pub estimate: Location,
    /// Covariance of the robot location in the world frame (x, y, φ).
    pub cov: Matrix3<f64>,
    /// True location, when known.
    pub truth: Option<Location>,
    /// Odometric location (dead reckoning), for comparison.
    pub odometry: Location,
}

impl StepEstimate {
    /// The estimate of dataset step `k`: the robot location `x` with its covariance
    /// `robot_cov` in the robot frame (as the filters keep it), turned into the world frame
    /// ([`robot_covariance_world`]), with the step's time, truth and odometry.
    pub fn of_step(
        ds: &cps_dataset::Dataset,
        k: usize,
        x: Location,
        robot_cov: &Matrix3<f64>,
    ) -> Self {
        let s = &ds.trajectory[k];
        StepEstimate {
            step: k,
            time: s.time,
            estimate: x,
            cov: robot_covariance_world(&x, robot_cov),
            truth: s.truth,
            odometry: s.odometry,
        }
    }
}

/// The normalised innovation squared (NIS) of one step's update: `ν̂ᵀ S⁻¹ ν̂` of the stacked
/// innovation of all the pairings fused at the step, χ²(`dof`) if the filter is consistent and
/// the pairings right (Bar-Shalom, Li, Kirubarajan 2001, §5.4.2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Innovation {
    /// `ν̂ᵀ S⁻¹ ν̂`.
    pub nis: f64,
    /// Dimension of the stacked innovation (degrees of freedom).
    pub dof: usize,
}

/// The world-frame covariance of a robot location whose perturbation (in the robot frame)
/// has covariance `c_r`: `J2⊕{x̂, 0} C_R J2⊕{x̂, 0}ᵀ`.
pub fn robot_covariance_world(x_wr: &Location, c_r: &Matrix3<f64>) -> Matrix3<f64> {
    let j = cps_spmodel::j2_compose(x_wr, &Location::identity());
    let c = j * c_r * j.transpose();
    (c + c.transpose()) * 0.5
}

/// Per-step error and bounds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepError {
    /// Step index.
    pub step: usize,
    /// Time (s).
    pub time: f64,
    /// Error (x, y, φ) = truth − estimate, in m, m, rad.
    pub error: [f64; 3],
    /// Standard deviations (x, y, φ) from the estimated covariance.
    pub sigma: [f64; 3],
    /// NEES of the full (x, y, φ) error; `None` if the covariance is singular.
    pub nees: Option<f64>,
    /// Odometry error (x, y, φ) = truth − odometry.
    pub odometry_error: [f64; 3],
}

/// Summary of a trajectory's errors.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ErrorSummary {
    /// RMS position error (m).
    pub rms_position: f64,
    /// RMS heading error (rad).
    pub rms_heading: f64,
    /// Maximum position error (m).
    pub max_position: f64,
    /// Maximum absolute heading error (rad).
    pub max_heading: f64,
    /// Position error at the last step (m).
    pub final_position: f64,
    /// Heading error at the last step (rad).
    pub final_heading: f64,
}

/// The evaluation of one experiment's trajectory.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrajectoryEvaluation {
    /// Number of steps with ground truth.
    pub steps_evaluated: usize,
    /// Per-step errors.
    pub steps: Vec<StepError>,
    /// The estimate's error summary.
    pub estimate: ErrorSummary,
    /// Odometry's error summary (dead reckoning alone).
    pub odometry: ErrorSummary,
    /// Share of steps whose error lies within ±2σ, per component (x, y, φ).
    pub inside_2sigma: [f64; 3],
    /// Mean NEES over the steps (3 dof).
    pub mean_nees: f64,
    /// The 95% two-sided χ² interval of the mean NEES of a single run of this length
    /// (`χ²(N·3)/N` quantiles).
    pub nees_bounds: (f64, f64),
    /// Share of steps whose NEES lies below the 95% χ²(3) quantile (7.815).
    pub nees_inside_95: f64,
}

/// Evaluates `steps` against their ground truth (steps without truth are skipped).
/// Returns `None` if no step has ground truth.
pub fn evaluate(steps: &[StepEstimate]) -> Option<TrajectoryEvaluation> {
    let mut out = Vec::with_capacity(steps.len());
    for s in steps {
        let Some(truth) = s.truth else { continue };
        let e = truth.difference(&s.estimate);
        let o = truth.difference(&s.odometry);
        let sigma = [
            s.cov[(0, 0)].max(0.0).sqrt(),
            s.cov[(1, 1)].max(0.0).sqrt(),
            s.cov[(2, 2)].max(0.0).sqrt(),
        ];
        let nees = s
            .cov
            .cholesky()
            .map(|c| e.dot(&c.solve(&e)))
            .filter(|v| v.is_finite());
        out.push(StepError {
            step: s.step,
            time: s.time,
            error: [e[0], e[1], e[2]],
            sigma,
            nees,
            odometry_error: [o[0], o[1], o[2]],
        });
    }
    if out.is_empty() {
        return None;
    }
    let n = out.len() as f64;
    let summary = |f: &dyn Fn(&StepError) -> [f64; 3]| {
        let mut s = ErrorSummary::default();
        let (mut sp, mut sh) = (0.0, 0.0);
        for st in &out {
            let e = f(st);
            let p = e[0].hypot(e[1]);
            sp += p * p;
            sh += e[2] * e[2];
            s.max_position = s.max_position.max(p);
            s.max_heading = s.max_heading.max(e[2].abs());
        }
        s.rms_position = (sp / n).sqrt();
        s.rms_heading = (sh / n).sqrt();
        if let Some(last) = out.last() {
            let e = f(last);
            s.final_position = e[0].hypot(e[1]);
            s.final_heading = e[2].abs();
        }
        s
    };
    let estimate = summary(&|s: &StepError| s.error);
    let odometry = summary(&|s: &StepError| s.odometry_error);
    let mut inside = [0.0; 3];
    for st in &out {
        for (k, v) in inside.iter_mut().enumerate() {
            if st.error[k].abs() <= 2.0 * st.sigma[k] {
                *v += 1.0;
            }
        }
    }
    for v in &mut inside {
        *v /= n;
    }
    let nees: Vec<f64> = out.iter().filter_map(|s| s.nees).collect();
    let mean_nees = if nees.is_empty() {
        f64::NAN
    } else {
        nees.iter().sum::<f64>() / nees.len() as f64
    };
    let nees_inside_95 = if nees.is_empty() {
        0.0
    } else {
        nees.iter().filter(|v| **v <= 7.814_727_903_251_178).count() as f64 / nees.len() as f64
    };
    let nees_bounds = chi2_mean_bounds(3, nees.len().max(1), 0.95);
    Some(TrajectoryEvaluation {
        steps_evaluated: out.len(),
        steps: out,
        estimate,
        odometry,
        inside_2sigma: inside,
        mean_nees,
        nees_bounds,
        nees_inside_95,
    })
}

/// The two-sided `p` interval of the mean of `n` independent χ²(dof) variables:
/// `[χ²_{(1−p)/2}(n·dof), χ²_{(1+p)/2}(n·dof)] / n`.
pub fn chi2_mean_bounds(dof: usize, n: usize, p: f64) -> (f64, f64) {
    use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};
    if dof * n == 1 {
        // χ²(1) is the square of a standard normal: its quantile at q is Φ⁻¹((1 + q)/2)²
        // (statrs 0.18 returns NaN for the lower χ²(1) quantiles).
        return match Normal::new(0.0, 1.0) {
            Ok(z) => {
                let q = |a: f64| z.inverse_cdf(0.5 * (1.0 + a)).powi(2);
                (q(0.5 * (1.0 - p)), q(0.5 * (1.0 + p)))
            }
            Err(_) => (f64::NAN, f64::NAN),
        };
    }
    let k = (dof * n) as f64;
    match ChiSquared::new(k) {
        Ok(d) => (
            d.inverse_cdf(0.5 * (1.0 - p)) / n as f64,
            d.inverse_cdf(0.5 * (1.0 + p)) / n as f64,
        ),
        Err(_) => (f64::NAN, f64::NAN),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn chi2_bounds_of_one_dof_are_the_normal_ones() {
        // χ²(1) at 2.5 % and 97.5 %: 0.000982 and 5.024.
        let (lo, hi) = chi2_mean_bounds(1, 1, 0.95);
        assert!(
            (lo - 0.000_982).abs() < 1e-5 && (hi - 5.024).abs() < 1e-3,
            "{lo} {hi}"
        );
        // Continuous with the χ² quantiles of 2 dof.
        let (lo2, hi2) = chi2_mean_bounds(2, 1, 0.95);
        assert!(lo2.is_finite() && lo < lo2 && hi < hi2, "{lo2} {hi2}");
    }

    #[test]
    fn chi2_bounds_match_design_table() {
        // DESIGN.md: dim 3, N = 50 → [2.36, 3.72]; N = 100 → [2.54, 3.50].
        let (lo, hi) = chi2_mean_bounds(3, 50, 0.95);
        assert!(
            (lo - 2.36).abs() < 0.01 && (hi - 3.72).abs() < 0.01,
            "{lo} {hi}"
        );
        let (lo, hi) = chi2_mean_bounds(3, 100, 0.95);
        assert!(
            (lo - 2.54).abs() < 0.01 && (hi - 3.50).abs() < 0.01,
            "{lo} {hi}"
        );
    }

    #[test]
    fn consistent_errors_evaluate_as_consistent() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let sx = 0.02;
        let sphi = 0.01;
        let nx = Normal::new(0.0, sx).unwrap();
        let np = Normal::new(0.0, sphi).unwrap();
        let cov = Matrix3::from_diagonal(&nalgebra::Vector3::new(sx * sx, sx * sx, sphi * sphi));
        let steps: Vec<StepEstimate> = (0..2000)
            .map(|k| {
                let truth = Location::new(k as f64 * 0.1, 1.0, 0.3);
                let est = Location::new(
                    truth.x + nx.sample(&mut rng),
                    truth.y + nx.sample(&mut rng),
                    truth.phi + np.sample(&mut rng),
                );
                StepEstimate {
                    step: k,
                    time: k as f64,
                    estimate: est,
                    cov,
                    truth: Some(truth),
                    odometry: Location::new(truth.x + 1.0, truth.y, truth.phi),
                }
            })
            .collect();
        let ev = evaluate(&steps).unwrap();
        assert!((ev.mean_nees - 3.0).abs() < 0.2, "{}", ev.mean_nees);
        for k in 0..3 {
            assert!((ev.inside_2sigma[k] - 0.954).abs() < 0.02);
        }
        assert!((ev.estimate.rms_position - sx * 2f64.sqrt()).abs() < 0.002);
        assert!((ev.odometry.rms_position - 1.0).abs() < 1e-9);
    }

    #[test]
    fn world_covariance_rotates_with_heading() {
        let c = Matrix3::from_diagonal(&nalgebra::Vector3::new(4.0, 1.0, 0.1));
        let w = robot_covariance_world(&Location::new(0.0, 0.0, std::f64::consts::FRAC_PI_2), &c);
        assert!((w[(0, 0)] - 1.0).abs() < 1e-12 && (w[(1, 1)] - 4.0).abs() < 1e-12);
    }
}
