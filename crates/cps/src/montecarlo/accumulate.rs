//! The consistency statistics of one experiment, accumulated run by run.
//!
//! [`Accumulator::push`] folds one run's per-step samples into per-step sums and keeps of the
//! run only its few summary numbers (mean NEES, RMS position error, NIS per dof), so the
//! memory held is the per-step sums plus a few numbers per run, whatever the number of runs.
//! The runs are pushed in seed order by every path that produces a report (the unsharded
//! study, the merge of shards), so the floating-point sums are formed in the same order and
//! the reports are identical to the last bit.

use std::collections::BTreeMap;

use super::{DIVERGED_RMS, ExperimentConsistency, RunFailure, StepConsistency};
use crate::eval::{Innovation, chi2_mean_bounds, evaluate};

/// One step of one run: what the study keeps of an experiment's estimate at that step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepSample {
    /// Step index.
    pub step: usize,
    /// NEES (3 dof), if the estimate's covariance could be inverted.
    pub nees: Option<f64>,
    /// Position error (m).
    pub e_pos: f64,
    /// Position σ `√(σx² + σy²)` (m).
    pub s_pos: f64,
    /// Absolute heading error (rad).
    pub e_hdg: f64,
    /// Heading σ (rad).
    pub s_hdg: f64,
    /// The update's joint innovation at this step, if it fused pairings.
    pub innovation: Option<Innovation>,
}

/// Per-step samples of one run.
pub type RunSteps = Vec<StepSample>;

/// One experiment's outcome on one run: its steps, or the experiment's error message.
pub type Outcome = Result<RunSteps, String>;

/// The samples of a run from its estimates and, per step index, its update's innovation.
pub(crate) fn run_steps(
    est: &[crate::eval::StepEstimate],
    innovations: &BTreeMap<usize, Innovation>,
) -> RunSteps {
    evaluate(est)
        .map(|ev| {
            ev.steps
                .iter()
                .map(|s| StepSample {
                    step: s.step,
                    nees: s.nees,
                    e_pos: s.error[0].hypot(s.error[1]),
                    s_pos: s.sigma[0].hypot(s.sigma[1]),
                    e_hdg: s.error[2].abs(),
                    s_hdg: s.sigma[2],
                    innovation: innovations.get(&s.step).copied(),
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Running sums of one experiment over the runs pushed so far.
#[derive(Debug, Clone, Default)]
pub struct Accumulator {
    experiment: String,
    /// step → (Σ nees, n nees, Σ e², Σ σ, Σ eφ², Σ σφ, n, Σ nis, Σ dof, n nis)
    acc: BTreeMap<usize, [f64; 10]>,
    all: (f64, usize),
    all_nis: (f64, usize),
    run_mean_nees: Vec<f64>,
    run_sums: Vec<(f64, usize)>,
    run_rms_position: Vec<f64>,
    run_nis_per_dof: Vec<f64>,
    runs_above_bound: usize,
    runs_diverged: usize,
    failed_runs: Vec<RunFailure>,
}

impl Accumulator {
    /// An empty accumulator for `experiment` (`laser_ekf` or `monocular_eif`).
    pub fn new(experiment: &str) -> Self {
        Self {
            experiment: experiment.into(),
            ..Self::default()
        }
    }

    /// Runs pushed that finished.
    pub fn runs(&self) -> usize {
        self.run_mean_nees.len()
    }

    /// Runs pushed, finished or failed.
    pub fn pushed(&self) -> usize {
        self.run_mean_nees.len() + self.failed_runs.len()
    }

    /// Folds in the run with `seed` (runs must come in seed order for reproducible sums).
    pub fn push(&mut self, seed: u64, outcome: &Outcome) {
        let r = match outcome {
            Ok(r) => r,
            Err(m) => {
                self.failed_runs.push(RunFailure {
                    seed,
                    message: m.clone(),
                });
                return;
            }
        };
        let (mut s, mut n, mut sp) = (0.0, 0usize, 0.0);
        let (mut sn, mut sd) = (0.0, 0usize);
        for x in r {
            let a = self.acc.entry(x.step).or_insert([0.0; 10]);
            if let Some(v) = x.nees {
                a[0] += v;
                a[1] += 1.0;
                s += v;
                n += 1;
            }
            a[2] += x.e_pos * x.e_pos;
            a[3] += x.s_pos;
            a[4] += x.e_hdg * x.e_hdg;
            a[5] += x.s_hdg;
            a[6] += 1.0;
            sp += x.e_pos * x.e_pos;
            if let Some(i) = x.innovation.filter(|i| i.dof > 0 && i.nis.is_finite()) {
                a[7] += i.nis;
                a[8] += i.dof as f64;
                a[9] += 1.0;
                sn += i.nis;
                sd += i.dof;
            }
        }
        self.all.0 += s;
        self.all.1 += n;
        self.all_nis.0 += sn;
        self.all_nis.1 += sd;
        let mean = if n > 0 { s / n as f64 } else { f64::NAN };
        if n > 0 && mean > chi2_mean_bounds(3, n, 0.95).1 {
            self.runs_above_bound += 1;
        }
        self.run_mean_nees.push(mean);
        self.run_sums.push((s, n));
        let rms = if r.is_empty() {
            f64::NAN
        } else {
            (sp / r.len() as f64).sqrt()
        };
        if rms > DIVERGED_RMS {
            self.runs_diverged += 1;
        }
        self.run_rms_position.push(rms);
        self.run_nis_per_dof
            .push(if sd > 0 { sn / sd as f64 } else { f64::NAN });
    }

    /// The statistics of the runs pushed.
    pub fn finish(self) -> ExperimentConsistency {
        let steps: Vec<StepConsistency> = self
            .acc
            .into_iter()
            .map(|(step, a)| {
                let n = a[1] as usize;
                StepConsistency {
                    step,
                    runs: n,
                    anees: if n > 0 { a[0] / a[1] } else { f64::NAN },
                    bounds: chi2_mean_bounds(3, n.max(1), 0.95),
                    rms_position: (a[2] / a[6]).sqrt(),
                    mean_sigma_position: a[3] / a[6],
                    rms_heading: (a[4] / a[6]).sqrt(),
                    mean_sigma_heading: a[5] / a[6],
                    nis_runs: a[9] as usize,
                    nis_dof: a[8] as usize,
                    nis_per_dof: if a[8] > 0.0 { a[7] / a[8] } else { f64::NAN },
                    nis_bounds: nis_bounds(a[8] as usize),
                }
            })
            .collect();
        let k = steps.len().max(1) as f64;
        let share =
            |f: &dyn Fn(&StepConsistency) -> bool| steps.iter().filter(|s| f(s)).count() as f64 / k;
        let steps_inside = share(&|s| s.anees >= s.bounds.0 && s.anees <= s.bounds.1);
        let steps_above = share(&|s| s.anees > s.bounds.1);
        let steps_below = share(&|s| s.anees < s.bounds.0);
        let with_nis = steps.iter().filter(|s| s.nis_dof > 0).count().max(1) as f64;
        let nis_share = |f: &dyn Fn(&StepConsistency) -> bool| {
            steps.iter().filter(|s| s.nis_dof > 0 && f(s)).count() as f64 / with_nis
        };
        let nis_steps_inside =
            nis_share(&|s| s.nis_per_dof >= s.nis_bounds.0 && s.nis_per_dof <= s.nis_bounds.1);
        let nis_steps_above = nis_share(&|s| s.nis_per_dof > s.nis_bounds.1);
        let nis_steps_below = nis_share(&|s| s.nis_per_dof < s.nis_bounds.0);
        let (all, all_nis) = (self.all, self.all_nis);
        ExperimentConsistency {
            experiment: self.experiment,
            runs: self.run_mean_nees.len(),
            anees: if all.1 > 0 {
                all.0 / all.1 as f64
            } else {
                f64::NAN
            },
            anees_bounds: chi2_mean_bounds(3, all.1.max(1), 0.95),
            anees_run_interval: run_interval(&self.run_sums),
            steps,
            steps_inside,
            steps_above,
            steps_below,
            run_mean_nees: self.run_mean_nees,
            run_rms_position: self.run_rms_position,
            anis: if all_nis.1 > 0 {
                all_nis.0 / all_nis.1 as f64
            } else {
                f64::NAN
            },
            anis_bounds: nis_bounds(all_nis.1),
            nis_dof: all_nis.1,
            nis_steps_inside,
            nis_steps_above,
            nis_steps_below,
            run_nis_per_dof: self.run_nis_per_dof,
            runs_above_bound: self.runs_above_bound,
            runs_diverged: self.runs_diverged,
            failed_runs: self.failed_runs,
        }
    }
}

/// The statistics of `outcomes` (seed, outcome), folded in the order given.
#[cfg(test)]
pub(crate) fn consistency(experiment: &str, outcomes: &[(u64, &Outcome)]) -> ExperimentConsistency {
    let mut a = Accumulator::new(experiment);
    for (seed, o) in outcomes {
        a.push(*seed, o);
    }
    a.finish()
}

/// The 95 % interval of the ratio `Σ s_r / Σ n_r` from the spread of the runs' `(s_r, n_r)`
/// (the ratio estimator's standard error with the `R/(R−1)` correction; NaN for fewer than
/// two runs).
fn run_interval(runs: &[(f64, usize)]) -> (f64, f64) {
    let r = runs.iter().filter(|x| x.1 > 0).count();
    let (s, n) = runs
        .iter()
        .fold((0.0, 0usize), |(a, b), x| (a + x.0, b + x.1));
    if r < 2 || n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = s / n as f64;
    let ss: f64 = runs
        .iter()
        .filter(|x| x.1 > 0)
        .map(|&(sr, nr)| (sr - mean * nr as f64).powi(2))
        .sum();
    let se = (ss * r as f64 / (r as f64 - 1.0)).sqrt() / n as f64;
    (mean - 1.96 * se, mean + 1.96 * se)
}

/// The 95 % interval of `Σ NIS / Σ dof` for `dof` pooled degrees of freedom (NaN for 0).
pub(crate) fn nis_bounds(dof: usize) -> (f64, f64) {
    if dof == 0 {
        return (f64::NAN, f64::NAN);
    }
    chi2_mean_bounds(1, dof, 0.95)
}
