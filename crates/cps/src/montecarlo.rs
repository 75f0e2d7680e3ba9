//! Monte Carlo consistency study of both experiments (issue 12, item 4).
//!
//! `N` datasets are simulated from one scenario with seeds `first_seed, first_seed+1, …`;
//! each is run through the laser EKF ([`crate::experiments::laser_ekf::run`]) and, unless
//! `laser_only`, the monocular EIF ([`crate::experiments::monocular_eif::run`], which reads
//! its images from a dataset directory, so those runs go through a temporary directory).
//! Runs are independent and run in parallel with rayon; the result does not depend on the
//! number of threads (each run has its own seed and results are kept in seed order).
//!
//! For every step k the average NEES over the runs
//! `ε̄_k = (1/N) Σᵢ eᵢ,ₖᵀ Pᵢ,ₖ⁻¹ eᵢ,ₖ` (3 dof: x, y, φ; `e = x_true ⊖ x̂` in the world
//! frame, as [`crate::eval::evaluate`] computes it) is compared with the 95 % interval of
//! the mean of N χ²(3) variables, [`crate::eval::chi2_mean_bounds`]`(3, N, 0.95)`
//! (Bar-Shalom, Li, Kirubarajan 2001, §5.4.2). The overall ANEES averages over all runs and
//! steps and is compared with the interval for `N·K` samples. A consistent filter keeps
//! `ε̄_k` inside the band at about 95 % of the steps; `ε̄_k` above the band means the
//! covariance is too small for the actual errors (over-confident), below it too large.
//!
//! The experiments record no innovations, so no NIS is computed here (see
//! `docs/montecarlo.md`).

use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::eval::{chi2_mean_bounds, evaluate};
use crate::experiments::{laser_ekf, monocular_eif};
use crate::io::{OutputError, write_atomic, write_json};
use crate::plot::{Panel, PanelsFigure, Rgb, Series, render_panels};

/// What can go wrong in the study.
#[derive(Debug, thiserror::Error)]
pub enum MonteCarloError {
    /// No runs were asked for.
    #[error("the number of runs must be at least 1")]
    NoRuns,
    /// Simulating a run's dataset failed.
    #[error("run with seed {seed}: simulation failed: {message}")]
    Simulation {
        /// The run's seed.
        seed: u64,
        /// The simulator's message.
        message: String,
    },
    /// An experiment failed on a run's dataset.
    #[error("run with seed {seed}: {experiment}: {message}")]
    Experiment {
        /// The run's seed.
        seed: u64,
        /// `laser_ekf` or `monocular_eif`.
        experiment: String,
        /// The experiment's message.
        message: String,
    },
    /// A run's dataset could not be written to its temporary directory.
    #[error("run with seed {seed}: temporary dataset: {message}")]
    TempDir {
        /// The run's seed.
        seed: u64,
        /// What went wrong.
        message: String,
    },
}

/// Per-step statistics of one experiment over the runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepConsistency {
    /// Step index.
    pub step: usize,
    /// Runs with a finite NEES at this step.
    pub runs: usize,
    /// Average NEES over the runs (3 dof).
    pub anees: f64,
    /// 95 % χ² interval of the average of `runs` χ²(3) variables.
    pub bounds: (f64, f64),
    /// RMS position error over the runs (m).
    pub rms_position: f64,
    /// Mean of the position standard deviation `√(σx² + σy²)` the filter reports (m).
    pub mean_sigma_position: f64,
    /// RMS heading error (rad).
    pub rms_heading: f64,
    /// Mean heading σ the filter reports (rad).
    pub mean_sigma_heading: f64,
}

/// The consistency of one experiment over all runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExperimentConsistency {
    /// `laser_ekf` or `monocular_eif`.
    pub experiment: String,
    /// Runs evaluated.
    pub runs: usize,
    /// Per-step statistics.
    pub steps: Vec<StepConsistency>,
    /// Average NEES over all runs and steps.
    pub anees: f64,
    /// 95 % χ² interval of the overall average (`runs × steps` samples).
    pub anees_bounds: (f64, f64),
    /// Share of steps whose average NEES lies inside its 95 % band (≈ 0.95 if consistent).
    pub steps_inside: f64,
    /// Share of steps above the band (over-confident).
    pub steps_above: f64,
    /// Share of steps below the band (pessimistic).
    pub steps_below: f64,
    /// Per run: its mean NEES over the steps (seed order).
    pub run_mean_nees: Vec<f64>,
    /// Per run: RMS position error (m).
    pub run_rms_position: Vec<f64>,
}

/// The whole study.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MonteCarloReport {
    /// The scenario's name.
    pub scenario: String,
    /// Number of runs.
    pub runs: usize,
    /// Seed of the first run (run i uses `first_seed + i`).
    pub first_seed: u64,
    /// Whether only the laser experiment was run.
    pub laser_only: bool,
    /// The laser EKF's consistency.
    pub laser_ekf: ExperimentConsistency,
    /// The monocular EIF's consistency (`None` with `laser_only`).
    pub monocular_eif: Option<ExperimentConsistency>,
}

/// Per-step errors of one run: (step, NEES, position error, position σ, heading error,
/// heading σ).
type RunSteps = Vec<(usize, Option<f64>, f64, f64, f64, f64)>;

fn run_steps(est: &[crate::eval::StepEstimate]) -> RunSteps {
    evaluate(est)
        .map(|ev| {
            ev.steps
                .iter()
                .map(|s| {
                    (
                        s.step,
                        s.nees,
                        s.error[0].hypot(s.error[1]),
                        s.sigma[0].hypot(s.sigma[1]),
                        s.error[2].abs(),
                        s.sigma[2],
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

fn one_run(
    scenario: &cps_sim::Scenario,
    seed: u64,
    laser_only: bool,
) -> Result<(RunSteps, Option<RunSteps>), MonteCarloError> {
    let sim_err = |e: cps_sim::SimError| MonteCarloError::Simulation {
        seed,
        message: e.to_string(),
    };
    let exp_err =
        |experiment: &str, e: crate::experiments::ExperimentError| MonteCarloError::Experiment {
            seed,
            experiment: experiment.into(),
            message: e.to_string(),
        };
    if laser_only {
        let exp = cps_sim::simulate_laser_only(scenario, seed).map_err(sim_err)?;
        let ds = cps_sim::to_dataset(&exp);
        let l = laser_ekf::run(&ds, &laser_ekf::LaserEkfOptions::default())
            .map_err(|e| exp_err("laser_ekf", e))?;
        return Ok((run_steps(&l.estimates), None));
    }
    let exp = cps_sim::simulate(scenario, seed).map_err(sim_err)?;
    let tmp = TempDir::new(seed).map_err(|e| MonteCarloError::TempDir {
        seed,
        message: e.to_string(),
    })?;
    let ds = cps_sim::write_dataset(&exp, tmp.path()).map_err(sim_err)?;
    let l = laser_ekf::run(&ds, &laser_ekf::LaserEkfOptions::default())
        .map_err(|e| exp_err("laser_ekf", e))?;
    let m = monocular_eif::run(
        &ds,
        tmp.path(),
        &monocular_eif::MonocularEifOptions::default(),
    )
    .map_err(|e| exp_err("monocular_eif", e))?;
    Ok((run_steps(&l.estimates), Some(run_steps(&m.estimates))))
}

/// A run's dataset directory, removed when dropped (`tempfile` is only a dev-dependency of
/// this package, and this is all that is needed).
struct TempDir(std::path::PathBuf);

impl TempDir {
    fn new(seed: u64) -> std::io::Result<TempDir> {
        use std::sync::atomic::{AtomicU64, Ordering};
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let p =
            std::env::temp_dir().join(format!("cps-montecarlo-{}-{seed}-{n}", std::process::id()));
        std::fs::create_dir_all(&p)?;
        Ok(TempDir(p))
    }
    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn consistency(experiment: &str, runs: &[&RunSteps]) -> ExperimentConsistency {
    use std::collections::BTreeMap;
    // step → (Σ nees, n nees, Σ e², Σ σ, Σ eφ², Σ σφ, n)
    let mut acc: BTreeMap<usize, [f64; 7]> = BTreeMap::new();
    let mut all = (0.0, 0usize);
    let mut run_mean_nees = Vec::with_capacity(runs.len());
    let mut run_rms_position = Vec::with_capacity(runs.len());
    for r in runs {
        let (mut s, mut n, mut sp) = (0.0, 0usize, 0.0);
        for &(step, nees, ep, sgp, eh, sgh) in r.iter() {
            let a = acc.entry(step).or_insert([0.0; 7]);
            if let Some(v) = nees {
                a[0] += v;
                a[1] += 1.0;
                s += v;
                n += 1;
            }
            a[2] += ep * ep;
            a[3] += sgp;
            a[4] += eh * eh;
            a[5] += sgh;
            a[6] += 1.0;
            sp += ep * ep;
        }
        all.0 += s;
        all.1 += n;
        run_mean_nees.push(if n > 0 { s / n as f64 } else { f64::NAN });
        run_rms_position.push(if r.is_empty() {
            f64::NAN
        } else {
            (sp / r.len() as f64).sqrt()
        });
    }
    let steps: Vec<StepConsistency> = acc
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
            }
        })
        .collect();
    let k = steps.len().max(1) as f64;
    let share =
        |f: &dyn Fn(&StepConsistency) -> bool| steps.iter().filter(|s| f(s)).count() as f64 / k;
    let steps_inside = share(&|s| s.anees >= s.bounds.0 && s.anees <= s.bounds.1);
    let steps_above = share(&|s| s.anees > s.bounds.1);
    let steps_below = share(&|s| s.anees < s.bounds.0);
    ExperimentConsistency {
        experiment: experiment.into(),
        runs: runs.len(),
        anees: if all.1 > 0 {
            all.0 / all.1 as f64
        } else {
            f64::NAN
        },
        anees_bounds: chi2_mean_bounds(3, all.1.max(1), 0.95),
        steps,
        steps_inside,
        steps_above,
        steps_below,
        run_mean_nees,
        run_rms_position,
    }
}

/// Runs the study: `runs` seeded simulations of `scenario` (seeds `first_seed + i`), both
/// experiments on each (only the laser EKF with `laser_only`), in parallel.
///
/// # Errors
/// [`MonteCarloError`] naming the seed of the first run (in seed order) that failed.
pub fn run(
    scenario: &cps_sim::Scenario,
    runs: usize,
    first_seed: u64,
    laser_only: bool,
) -> Result<MonteCarloReport, MonteCarloError> {
    if runs == 0 {
        return Err(MonteCarloError::NoRuns);
    }
    let results: Vec<(RunSteps, Option<RunSteps>)> = (0..runs as u64)
        .into_par_iter()
        .map(|i| one_run(scenario, first_seed.wrapping_add(i), laser_only))
        .collect::<Result<_, _>>()?;
    let laser: Vec<&RunSteps> = results.iter().map(|r| &r.0).collect();
    let mono: Vec<&RunSteps> = results.iter().filter_map(|r| r.1.as_ref()).collect();
    Ok(MonteCarloReport {
        scenario: scenario.name.clone(),
        runs,
        first_seed,
        laser_only,
        laser_ekf: consistency("laser_ekf", &laser),
        monocular_eif: (!laser_only).then(|| consistency("monocular_eif", &mono)),
    })
}

fn figure(report: &MonteCarloReport) -> PanelsFigure {
    let mut panels = Vec::new();
    let mut add = |c: &ExperimentConsistency, color: Rgb| {
        let pts = |f: &dyn Fn(&StepConsistency) -> f64| -> Vec<(f64, f64)> {
            c.steps
                .iter()
                .filter(|s| f(s).is_finite())
                .map(|s| (s.step as f64, f(s)))
                .collect()
        };
        panels.push(Panel {
            y_label: format!("{}: ANEES", c.experiment),
            series: vec![
                Series {
                    label: format!("average NEES over {} runs", c.runs),
                    points: pts(&|s| s.anees),
                    color,
                    thin: false,
                },
                Series {
                    label: "95% chi2 bounds".into(),
                    points: pts(&|s| s.bounds.1),
                    color: Rgb(120, 120, 120),
                    thin: true,
                },
                Series {
                    label: String::new(),
                    points: pts(&|s| s.bounds.0),
                    color: Rgb(120, 120, 120),
                    thin: true,
                },
            ],
        });
        panels.push(Panel {
            y_label: format!("{}: position (m)", c.experiment),
            series: vec![
                Series {
                    label: "RMS error".into(),
                    points: pts(&|s| s.rms_position),
                    color,
                    thin: false,
                },
                Series {
                    label: "mean reported sigma".into(),
                    points: pts(&|s| s.mean_sigma_position),
                    color: Rgb(120, 120, 120),
                    thin: true,
                },
            ],
        });
    };
    add(&report.laser_ekf, Rgb(31, 119, 180));
    if let Some(m) = &report.monocular_eif {
        add(m, Rgb(214, 39, 40));
    }
    PanelsFigure {
        title: format!(
            "Monte Carlo consistency, {} runs of {}",
            report.runs, report.scenario
        ),
        x_label: "step".into(),
        panels,
        size: (
            1000,
            300 * (1 + u32::from(report.monocular_eif.is_some())) + 200,
        ),
    }
}

/// The report as a Markdown section.
pub fn markdown(report: &MonteCarloReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "## Monte Carlo consistency\n\n{} runs of `{}` (seeds {}…{}).\n",
        report.runs,
        report.scenario,
        report.first_seed,
        report.first_seed.wrapping_add(report.runs as u64 - 1)
    );
    let _ = writeln!(
        s,
        "| experiment | ANEES | 95% bounds | verdict | steps inside band | above | below | median run NEES |\n|---|---|---|---|---|---|---|---|"
    );
    for c in std::iter::once(&report.laser_ekf).chain(report.monocular_eif.as_ref()) {
        let mut v = c.run_mean_nees.clone();
        v.retain(|x| x.is_finite());
        v.sort_by(f64::total_cmp);
        let med = v.get(v.len() / 2).copied().unwrap_or(f64::NAN);
        let verdict = if c.anees > c.anees_bounds.1 {
            "over-confident"
        } else if c.anees < c.anees_bounds.0 {
            "pessimistic"
        } else {
            "consistent"
        };
        let _ = writeln!(
            s,
            "| {} | {:.3} | [{:.3}, {:.3}] | {} | {:.1} % | {:.1} % | {:.1} % | {:.3} |",
            c.experiment,
            c.anees,
            c.anees_bounds.0,
            c.anees_bounds.1,
            verdict,
            100.0 * c.steps_inside,
            100.0 * c.steps_above,
            100.0 * c.steps_below,
            med
        );
    }
    s
}

/// Writes `montecarlo.json`, `montecarlo.md` and the figure `montecarlo.{svg,png}` into `out`.
///
/// # Errors
/// [`OutputError`] naming the file.
pub fn write(out: &Path, report: &MonteCarloReport) -> Result<(), OutputError> {
    std::fs::create_dir_all(out).map_err(|source| OutputError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    write_json(&out.join("montecarlo.json"), report)?;
    write_atomic(&out.join("montecarlo.md"), markdown(report).as_bytes())?;
    render_panels(&out.join("montecarlo"), &figure(report))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn aggregation_of_unit_nees_is_consistent() {
        // 40 runs × 30 steps of NEES exactly 3 (the χ²(3) mean) are consistent everywhere.
        let r: RunSteps = (0..30)
            .map(|k| (k, Some(3.0), 0.1, 0.1, 0.01, 0.01))
            .collect();
        let runs: Vec<&RunSteps> = (0..40).map(|_| &r).collect();
        let c = consistency("x", &runs);
        assert_eq!(c.steps.len(), 30);
        assert!((c.anees - 3.0).abs() < 1e-12);
        assert!(c.anees_bounds.0 < 3.0 && c.anees_bounds.1 > 3.0);
        assert!((c.steps_inside - 1.0).abs() < 1e-12);
    }

    /// The study itself (slow): `MC_RUNS=100 MC_OUT=out/mc [MC_LASER_ONLY=1] cargo test
    /// --release --lib montecarlo::tests::study -- --ignored --nocapture`.
    #[test]
    #[ignore = "Monte Carlo study, minutes in release"]
    fn study() {
        let runs: usize = std::env::var("MC_RUNS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(20);
        let out = std::env::var("MC_OUT").unwrap_or_else(|_| "out/montecarlo".into());
        let laser_only = std::env::var("MC_LASER_ONLY").is_ok_and(|v| v == "1");
        let sc = cps_sim::Scenario::cps_lab().unwrap();
        let t = std::time::Instant::now();
        let rep = run(&sc, runs, 1, laser_only).unwrap();
        println!("{} runs in {:.1} s", runs, t.elapsed().as_secs_f64());
        write(Path::new(&out), &rep).unwrap();
        println!("{}", markdown(&rep));
    }
}
