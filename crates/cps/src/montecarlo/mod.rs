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
//! **NIS.** Each experiment records, per step, the joint NIS `ν̂ᵀ S⁻¹ ν̂` of the pairings it
//! fused and its dimension m (`crate::eval::Innovation`; m varies from run to run). Per
//! step the runs that updated are pooled: `Σᵢ NISᵢ ~ χ²(Σᵢ mᵢ)` for a consistent filter
//! with right pairings, so the report gives `Σ NIS / Σ m` ("NIS per dof", 1 if consistent)
//! with the χ²(Σ m) 95 % quantiles divided alike; the overall ANIS pools every step of
//! every run the same way. NIS above its band means the innovations are larger than the
//! filter's S (over-confident prediction, wrong pairings, or too small a sensor noise);
//! below, S too large. JCBB accepts only jointly compatible hypotheses, so the NIS is
//! truncated at the gate (χ²(m) at α = 0.01) and a little below 1 even for a perfect
//! filter.
//!
//! **The runs' spread.** A run's errors are correlated in time (an error committed while a
//! SLAM map is young stays in it), so the `N·K` step errors are not independent and the
//! χ² band of the ANEES is narrower than its real sampling uncertainty. The report also
//! gives the ANEES's 95 % interval from the spread between the runs
//! (`ExperimentConsistency::anees_run_interval`: the ratio estimator `Σ sᵣ / Σ nᵣ` over the
//! runs' NEES sums and counts, its standard error ×1.96).
//!
//! Both experiments' options can be set ([`StudyOptions`], [`run_with`]; on the command
//! line `cps montecarlo --set laser.NAME=VALUE --set monocular.NAME=VALUE`); the report
//! records them.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::experiments::{laser_ekf, monocular_eif};
use crate::io::{OutputError, write_atomic, write_json};
use crate::plot::{Panel, PanelsFigure, Rgb, Series, render_panels};

mod accumulate;
pub mod part;
pub mod study;
pub mod sweep;

pub use accumulate::{Accumulator, Outcome, RunSteps, StepSample};
pub use study::{Configuration, RunRecord, Shard, StudyFold, StudySpec, execute, run_study};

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
    /// A run's dataset could not be written to its temporary directory.
    #[error("run with seed {seed}: temporary dataset: {message}")]
    TempDir {
        /// The run's seed.
        seed: u64,
        /// What went wrong.
        message: String,
    },
    /// A record was folded out of item order (a bug, or a part that lies about its items).
    #[error("item {item} out of order")]
    OutOfOrder {
        /// The item.
        item: usize,
    },
    /// A partial result (shard) cannot be used: damaged, of another study, or missing.
    #[error(transparent)]
    Part(#[from] part::PartError),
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
    /// Runs that fused at least one pairing at this step (and so have a NIS).
    pub nis_runs: usize,
    /// Σ of the innovation dimensions over those runs.
    pub nis_dof: usize,
    /// `Σ NIS / Σ dof` over those runs (1 for a consistent filter; NaN without updates).
    pub nis_per_dof: f64,
    /// 95 % interval of `Σ NIS / Σ dof`: the χ²(Σ dof) quantiles divided by Σ dof.
    pub nis_bounds: (f64, f64),
}

/// The consistency of one experiment over all runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExperimentConsistency {
    /// `laser_ekf` or `monocular_eif`.
    pub experiment: String,
    /// Runs evaluated (the runs that finished).
    pub runs: usize,
    /// Per-step statistics.
    pub steps: Vec<StepConsistency>,
    /// Average NEES over all runs and steps.
    pub anees: f64,
    /// 95 % χ² interval of the overall average (`runs × steps` samples).
    pub anees_bounds: (f64, f64),
    /// 95 % interval of [`ExperimentConsistency::anees`] from the spread between the runs
    /// (the ratio estimator's standard error over runs, ×1.96). The χ² interval above treats
    /// every step of every run as independent; a run's errors are correlated in time (an
    /// error committed early stays in a SLAM map), so the runs, not the steps, are the
    /// independent samples, and this interval is the honest width of a study of this size.
    #[serde(default)]
    pub anees_run_interval: (f64, f64),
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
    /// Overall average NIS per degree of freedom, `Σ NIS / Σ dof` over all runs and steps.
    pub anis: f64,
    /// 95 % interval of [`ExperimentConsistency::anis`] (χ²(Σ dof) quantiles / Σ dof).
    pub anis_bounds: (f64, f64),
    /// Σ dof of all the updates.
    pub nis_dof: usize,
    /// Share of the steps with updates whose NIS per dof lies inside its band.
    pub nis_steps_inside: f64,
    /// Share of the steps with updates whose NIS per dof lies above its band.
    pub nis_steps_above: f64,
    /// Share of the steps with updates whose NIS per dof lies below its band.
    pub nis_steps_below: f64,
    /// Per run: `Σ NIS / Σ dof` over its steps (seed order; NaN without updates).
    pub run_nis_per_dof: Vec<f64>,
    /// Runs whose mean NEES lies above the single-run 95 % bound (`χ²(3K)/K`).
    pub runs_above_bound: usize,
    /// Runs that diverged: RMS position error above [`DIVERGED_RMS`].
    pub runs_diverged: usize,
    /// Runs on which the experiment stopped with an error (seed order); they are not in
    /// the averages above, which then describe only the runs that finished.
    #[serde(default)]
    pub failed_runs: Vec<RunFailure>,
}

/// A run on which an experiment stopped with an error.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunFailure {
    /// The run's seed.
    pub seed: u64,
    /// The experiment's error.
    pub message: String,
}

/// The RMS position error (m) above which a run counts as diverged (five times the
/// project's 1 cm accuracy goal for the monocular EIF on the lab).
pub const DIVERGED_RMS: f64 = 0.05;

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
    /// The laser EKF's options in every run.
    pub laser_options: laser_ekf::LaserEkfOptions,
    /// The monocular EIF's options in every run (`None` with `laser_only`).
    pub monocular_options: Option<monocular_eif::MonocularEifOptions>,
    /// The laser EKF's consistency.
    pub laser_ekf: ExperimentConsistency,
    /// The monocular EIF's consistency (`None` with `laser_only`).
    pub monocular_eif: Option<ExperimentConsistency>,
    /// Set when the report merges only some of the study's shards (`cps montecarlo merge
    /// --partial`); absent for a complete study.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partial: Option<PartialNote>,
}

/// Which part of a study a partial report describes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PartialNote {
    /// The shards merged (1-based).
    pub shards_merged: Vec<usize>,
    /// The number of shards of the study.
    pub shards: usize,
    /// The runs the complete study has in this configuration.
    pub runs_planned: usize,
    /// The seeds merged, as inclusive ranges.
    pub seeds: Vec<(u64, u64)>,
}

/// The options of both experiments in a study (each experiment's defaults by default).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct StudyOptions {
    /// The laser EKF's options.
    pub laser: laser_ekf::LaserEkfOptions,
    /// The monocular EIF's options.
    pub monocular: monocular_eif::MonocularEifOptions,
}

/// Runs the study with both experiments' default options: `runs` seeded simulations of
/// `scenario` (seeds `first_seed + i`), both experiments on each (only the laser EKF with
/// `laser_only`), in parallel.
///
/// # Errors
/// [`MonteCarloError`] naming the seed of the first run (in seed order) that failed.
pub fn run(
    scenario: &cps_sim::Scenario,
    runs: usize,
    first_seed: u64,
    laser_only: bool,
) -> Result<MonteCarloReport, MonteCarloError> {
    run_with(
        scenario,
        runs,
        first_seed,
        laser_only,
        &StudyOptions::default(),
    )
}

/// [`run`] with the experiments' options given.
///
/// # Errors
/// As [`run`].
pub fn run_with(
    scenario: &cps_sim::Scenario,
    runs: usize,
    first_seed: u64,
    laser_only: bool,
    opts: &StudyOptions,
) -> Result<MonteCarloReport, MonteCarloError> {
    let spec = StudySpec::single(runs, first_seed, laser_only, opts.clone());
    run_study(scenario, &spec, &|| {})?
        .into_iter()
        .next()
        .ok_or(MonteCarloError::NoRuns)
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
        let grey = Rgb(120, 120, 120);
        let line = |label: &str, points, color, thin| Series {
            label: label.into(),
            points,
            color,
            thin,
        };
        // A value with its 95 % band (upper bound labelled, lower unlabelled).
        let banded =
            |y_label: String, label: &str, value: Vec<(f64, f64)>, band: [Vec<(f64, f64)>; 2]| {
                let [lo, hi] = band;
                Panel {
                    y_label,
                    series: vec![
                        line(label, value, color, false),
                        line("95% chi2 bounds", hi, grey, true),
                        line("", lo, grey, true),
                    ],
                }
            };
        panels.push(banded(
            format!("{}: ANEES", c.experiment),
            &format!("average NEES over {} runs", c.runs),
            pts(&|s| s.anees),
            [pts(&|s| s.bounds.0), pts(&|s| s.bounds.1)],
        ));
        panels.push(banded(
            format!("{}: NIS per dof", c.experiment),
            "sum of NIS / sum of dof over the runs that updated",
            pts(&|s| s.nis_per_dof),
            [pts(&|s| s.nis_bounds.0), pts(&|s| s.nis_bounds.1)],
        ));
        panels.push(Panel {
            y_label: format!("{}: position (m)", c.experiment),
            series: vec![
                line("RMS error", pts(&|s| s.rms_position), color, false),
                line(
                    "mean reported sigma",
                    pts(&|s| s.mean_sigma_position),
                    grey,
                    true,
                ),
            ],
        });
    };
    add(&report.laser_ekf, Rgb(31, 119, 180));
    if let Some(m) = &report.monocular_eif {
        add(m, Rgb(214, 39, 40));
    }
    PanelsFigure {
        title: format!(
            "Monte Carlo consistency, {} runs of {}{}",
            report.runs,
            report.scenario,
            if report.partial.is_some() {
                " (PARTIAL)"
            } else {
                ""
            }
        ),
        x_label: "step".into(),
        panels,
        size: (
            1000,
            450 * (1 + u32::from(report.monocular_eif.is_some())) + 200,
        ),
    }
}

/// The options of `value` that differ from `default`, as `path=value` (leaves of the JSON
/// trees, nested names joined by dots).
fn option_changes(
    path: &str,
    value: &serde_json::Value,
    default: &serde_json::Value,
    out: &mut Vec<String>,
) {
    match (value, default) {
        (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
            for (k, v) in a {
                let p = format!("{path}.{k}");
                match b.get(k) {
                    Some(d) => option_changes(&p, v, d, out),
                    None => out.push(format!("`{p}={v}`")),
                }
            }
        }
        (a, b) if a != b => out.push(format!("`{path}={a}`")),
        _ => {}
    }
}

/// The report's heading: the study, or which shards a partial report merges.
fn heading(report: &MonteCarloReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    match &report.partial {
        None => {
            let _ = writeln!(
                s,
                "## Monte Carlo consistency\n\n{} runs of `{}` (seeds {}…{}).\n",
                report.runs,
                report.scenario,
                report.first_seed,
                report
                    .first_seed
                    .wrapping_add((report.runs as u64).saturating_sub(1))
            );
        }
        Some(p) => {
            let shards: Vec<String> = p.shards_merged.iter().map(usize::to_string).collect();
            let seeds: Vec<String> = p.seeds.iter().map(|(a, b)| format!("{a}…{b}")).collect();
            let _ = writeln!(
                s,
                "## Monte Carlo consistency (PARTIAL)\n\n**Partial result**: shards {} of {} merged, {} of the {} planned runs of `{}` (seeds {}); the statistics describe only these runs.\n",
                shards.join(", "),
                p.shards,
                report.runs,
                p.runs_planned,
                report.scenario,
                seeds.join(", ")
            );
        }
    }
    s
}

/// The report as a Markdown section.
pub fn markdown(report: &MonteCarloReport) -> String {
    use std::fmt::Write as _;
    let mut s = heading(report);
    let mut changed = Vec::new();
    if let (Ok(a), Ok(b)) = (
        serde_json::to_value(&report.laser_options),
        serde_json::to_value(laser_ekf::LaserEkfOptions::default()),
    ) {
        option_changes("laser", &a, &b, &mut changed);
    }
    if let Some(m) = &report.monocular_options
        && let (Ok(a), Ok(b)) = (
            serde_json::to_value(m),
            serde_json::to_value(monocular_eif::MonocularEifOptions::default()),
        )
    {
        option_changes("monocular", &a, &b, &mut changed);
    }
    if !changed.is_empty() {
        let _ = writeln!(
            s,
            "Options changed from the defaults: {}.\n",
            changed.join(", ")
        );
    }
    let _ = writeln!(
        s,
        "| experiment | ANEES | 95% bounds | verdict | 95% interval from the runs' spread | steps inside band | above | below | median run NEES | runs above their bound | runs diverged (RMS > {:.0} cm) | runs failed |\n|---|---|---|---|---|---|---|---|---|---|---|---|",
        100.0 * DIVERGED_RMS
    );
    for c in std::iter::once(&report.laser_ekf).chain(report.monocular_eif.as_ref()) {
        let mut v = c.run_mean_nees.clone();
        v.retain(|x| x.is_finite());
        v.sort_by(f64::total_cmp);
        let med = v.get(v.len() / 2).copied().unwrap_or(f64::NAN);
        let verdict = if c.runs == 0 {
            "no run finished"
        } else if c.anees > c.anees_bounds.1 {
            "over-confident"
        } else if c.anees < c.anees_bounds.0 {
            "pessimistic"
        } else if c.failed_runs.is_empty() {
            "consistent"
        } else {
            "consistent on the runs that finished"
        };
        let _ = writeln!(
            s,
            "| {} | {:.3} | [{:.3}, {:.3}] | {} | [{:.2}, {:.2}] | {:.1} % | {:.1} % | {:.1} % | {:.3} | {} | {} | {} |",
            c.experiment,
            c.anees,
            c.anees_bounds.0,
            c.anees_bounds.1,
            verdict,
            c.anees_run_interval.0,
            c.anees_run_interval.1,
            100.0 * c.steps_inside,
            100.0 * c.steps_above,
            100.0 * c.steps_below,
            med,
            c.runs_above_bound,
            c.runs_diverged,
            c.failed_runs.len()
        );
    }
    for c in std::iter::once(&report.laser_ekf).chain(report.monocular_eif.as_ref()) {
        for f in &c.failed_runs {
            let _ = writeln!(
                s,
                "\n{} stopped on the run with seed {}: {}",
                c.experiment, f.seed, f.message
            );
        }
    }
    let _ = writeln!(
        s,
        "\nNIS (joint, per update; pooled as Σ NIS / Σ dof):\n\n| experiment | ANIS per dof | 95% bounds | Σ dof | steps inside band | above | below | median run NIS/dof |\n|---|---|---|---|---|---|---|---|"
    );
    for c in std::iter::once(&report.laser_ekf).chain(report.monocular_eif.as_ref()) {
        let mut v = c.run_nis_per_dof.clone();
        v.retain(|x| x.is_finite());
        v.sort_by(f64::total_cmp);
        let med = v.get(v.len() / 2).copied().unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "| {} | {:.3} | [{:.3}, {:.3}] | {} | {:.1} % | {:.1} % | {:.1} % | {:.3} |",
            c.experiment,
            c.anis,
            c.anis_bounds.0,
            c.anis_bounds.1,
            c.nis_dof,
            100.0 * c.nis_steps_inside,
            100.0 * c.nis_steps_above,
            100.0 * c.nis_steps_below,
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
    use super::accumulate::{consistency, nis_bounds};
    use super::study::TempDir;
    use super::*;
    use crate::eval::{Innovation, evaluate};

    #[test]
    fn nis_bounds_bracket_one() {
        for dof in [1, 2, 3, 5, 10, 100, 10_000] {
            let (lo, hi) = nis_bounds(dof);
            println!("{dof}: {lo} {hi}");
            assert!(lo < 1.0 && 1.0 < hi, "{dof}: [{lo}, {hi}]");
        }
        assert!(nis_bounds(0).0.is_nan());
    }

    #[test]
    fn aggregation_of_unit_nees_is_consistent() {
        // 40 runs × 30 steps of NEES exactly 3 (the χ²(3) mean) are consistent everywhere.
        // NIS: every other step has an update of 2 dof with NIS 2 (its mean).
        let r: RunSteps = (0..30)
            .map(|k| StepSample {
                step: k,
                nees: Some(3.0),
                e_pos: 0.1,
                s_pos: 0.1,
                e_hdg: 0.01,
                s_hdg: 0.01,
                innovation: (k % 2 == 0).then_some(Innovation { nis: 2.0, dof: 2 }),
            })
            .collect();
        let ok: Outcome = Ok(r);
        let failed: Outcome = Err("step 7: iterated update did not converge".into());
        let mut runs: Vec<(u64, &Outcome)> = (0..40).map(|i| (i, &ok)).collect();
        runs.push((40, &failed));
        let c = consistency("x", &runs);
        // The failed run is listed, not averaged.
        assert_eq!(c.runs, 40);
        assert_eq!(c.failed_runs.len(), 1);
        assert_eq!(c.failed_runs[0].seed, 40);
        assert!(c.failed_runs[0].message.contains("step 7"));
        assert_eq!(c.steps.len(), 30);
        assert!((c.anees - 3.0).abs() < 1e-12);
        assert!(c.anees_bounds.0 < 3.0 && c.anees_bounds.1 > 3.0);
        assert!((c.steps_inside - 1.0).abs() < 1e-12);
        assert!((c.anis - 1.0).abs() < 1e-12);
        assert_eq!(c.nis_dof, 40 * 15 * 2);
        assert!(c.anis_bounds.0 < 1.0 && c.anis_bounds.1 > 1.0);
        assert!((c.nis_steps_inside - 1.0).abs() < 1e-12);
        assert_eq!(c.steps[0].nis_dof, 80);
        assert!(c.steps[1].nis_per_dof.is_nan() && c.steps[1].nis_runs == 0);
        assert_eq!(c.runs_above_bound, 0);
        assert_eq!(c.runs_diverged, 40);
    }

    /// Diagnosis of the monocular EIF on some seeds (slow): per step the NEES, the rays, the
    /// pairings and which of them are wrong by the simulator's truth (the ray's nearest
    /// visible map edge at the true location). `MC_SEEDS=2,3 cargo test --release --lib
    /// montecarlo::tests::diagnose -- --ignored --nocapture`.
    #[test]
    #[ignore = "diagnosis, minutes in release"]
    fn diagnose() {
        let seeds: Vec<u64> = std::env::var("MC_SEEDS")
            .unwrap_or_else(|_| "2,3".into())
            .split(',')
            .filter_map(|s| s.trim().parse().ok())
            .collect();
        let verbose = std::env::var("MC_VERBOSE").is_ok_and(|v| v == "1");
        let sc = cps_sim::Scenario::cps_lab().unwrap();
        for seed in seeds {
            let exp = cps_sim::simulate(&sc, seed).unwrap();
            let tmp = TempDir::new(seed).unwrap();
            let ds = cps_sim::write_dataset(&exp, tmp.path()).unwrap();
            let opts = diag_options();
            let r = monocular_eif::run(&ds, tmp.path(), &opts).unwrap();
            let ev = evaluate(&r.estimates).unwrap();
            let cam = exp.cameras.iter().position(|c| c.name == r.camera).unwrap();
            let pos = |id: u32| {
                exp.map
                    .edges
                    .iter()
                    .find(|e| e.id == id as usize)
                    .map(|e| e.truth)
            };
            let (mut n_wrong, mut n_pairs, mut n_unmatched) = (0, 0, 0);
            let (mut r2, mut nr, mut r_big) = (0.0, 0usize, 0usize);
            println!(
                "seed {seed}: mean NEES {:.2}, RMS {:.4} m",
                ev.mean_nees, ev.estimate.rms_position
            );
            for (st, se) in r.steps.iter().zip(&ev.steps) {
                let truth = exp.trajectory.steps[st.step].truth;
                let x_wc = truth.compose(&st.x_rc);
                // True bearing (robot frame) of each visible edge.
                let vis: Vec<(u32, f64, f64)> = exp.visible_edges[st.step][cam]
                    .iter()
                    .map(|v| {
                        let q = x_wc.inverse_transform_point(&exp.world.edges[v.edge].position);
                        (
                            v.edge as u32,
                            cps_spmodel::normalize_angle(q.y.atan2(q.x) + st.x_rc.phi),
                            v.range,
                        )
                    })
                    .collect();
                let mut line = String::new();
                let mut wrong = 0;
                for ray in &st.rays {
                    let best = vis
                        .iter()
                        .map(|&(id, b, rg)| {
                            (
                                id,
                                (cps_spmodel::normalize_angle(b - ray.bearing)).abs(),
                                rg,
                            )
                        })
                        .min_by(|a, b| a.1.total_cmp(&b.1));
                    let true_id = best
                        .filter(|b| b.1 < 4.0 * ray.sigma.max(0.002))
                        .map(|b| b.0);
                    if true_id.is_none() {
                        n_unmatched += 1;
                    }
                    if let Some(p) = ray.paired_with {
                        n_pairs += 1;
                        if let (true, Some(v)) = (Some(p) == true_id, ray.residual_at_truth) {
                            r2 += v * v;
                            nr += 1;
                            if v > 3.0 {
                                r_big += 1;
                            }
                        }
                        if Some(p) != true_id {
                            wrong += 1;
                            n_wrong += 1;
                            let d = match (pos(p), true_id.and_then(pos)) {
                                (Some(a), Some(b)) => (a - b).norm(),
                                _ => f64::NAN,
                            };
                            line += &format!(
                                " [ray {:.2}° σ {:.3}° → {p} (true {:?}, {:.2} m apart, {:.1}σ at truth)]",
                                ray.bearing.to_degrees(),
                                ray.sigma.to_degrees(),
                                true_id,
                                d,
                                ray.residual_at_truth.unwrap_or(f64::NAN)
                            );
                        }
                    }
                }
                let pred_err = truth.difference(&st.predicted);
                if verbose || wrong > 0 || se.nees.unwrap_or(0.0) > 15.0 {
                    println!(
                        "  k {:2} nees {:8.2} err ({:+.4} {:+.4} {:+.3}°) σ ({:.4} {:.4} {:.3}°) pred err ({:+.3} {:+.3} {:+.2}°) pσφ {:.2}° rays {} vis {} cand {} compat {} amb {} paired {} wrong {} nis {:?} nodes {:?} {:?}{}",
                        st.step,
                        se.nees.unwrap_or(f64::NAN),
                        se.error[0],
                        se.error[1],
                        se.error[2].to_degrees(),
                        se.sigma[0],
                        se.sigma[1],
                        se.sigma[2].to_degrees(),
                        pred_err[0],
                        pred_err[1],
                        pred_err[2].to_degrees(),
                        st.predicted_sigma[2].to_degrees(),
                        st.rays.len(),
                        vis.len(),
                        st.candidates,
                        st.compatible,
                        st.ambiguous,
                        st.paired,
                        wrong,
                        st.innovation.map(|i| (format!("{:.2}", i.nis), i.dof)),
                        st.jcbb_nodes,
                        st.jcbb_complete,
                        line
                    );
                }
            }
            println!(
                "seed {seed}: {n_wrong} wrong of {n_pairs} pairings; {n_unmatched} rays without a visible map edge; right pairings: RMS residual at truth {:.2} σ, {r_big} of {nr} beyond 3σ",
                (r2 / nr.max(1) as f64).sqrt()
            );
        }
    }

    /// Monocular options with overrides from the environment (diagnosis only).
    fn diag_options() -> monocular_eif::MonocularEifOptions {
        let mut o = monocular_eif::MonocularEifOptions::default();
        let env = |k: &str| std::env::var(k).ok();
        if let Some(v) = env("MC_NODES").and_then(|v| v.parse().ok()) {
            o.jcbb.max_nodes = Some(v);
        }
        if let Some(v) = env("MC_PASSES").and_then(|v| v.parse().ok()) {
            o.relinearized_passes = v;
        }
        if let Some(v) = env("MC_FLOOR_DEG").and_then(|v| v.parse::<f64>().ok()) {
            o.bearing_sigma_floor = v.to_radians();
        }
        if let Some(v) = env("MC_ALPHA").and_then(|v| v.parse().ok()) {
            o.alpha = v;
        }
        o
    }

    /// The odometry model against the simulator: per step the NEES of the increment's error
    /// `d_u = ⊖u_odo ⊕ u_true` with the covariance the filters use, over `MC_RUNS` seeds.
    #[test]
    #[ignore = "diagnosis"]
    #[allow(clippy::needless_range_loop)]
    fn odometry_consistency() {
        let runs: u64 = std::env::var("MC_RUNS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(50);
        let sc = cps_sim::Scenario::cps_lab().unwrap();
        let mut acc: Vec<[f64; 9]> = Vec::new();
        for seed in 1..=runs {
            let exp = cps_sim::simulate_laser_only(&sc, seed).unwrap();
            let ds = cps_sim::to_dataset(&exp);
            if acc.is_empty() {
                acc = vec![[0.0; 9]; ds.steps()];
            }
            for k in 1..ds.steps() {
                let (u, q) = crate::experiments::odometry_increment(&ds, k);
                let t0 = exp.trajectory.steps[k - 1].truth;
                let t1 = exp.trajectory.steps[k].truth;
                let ut = t0.relative(&t1);
                let d = u.relative(&ut);
                let e = nalgebra::Vector3::new(d.x, d.y, d.phi);
                let nees = e.dot(&(q.try_inverse().unwrap() * e));
                let a = &mut acc[k];
                a[0] += nees;
                a[1] += d.phi;
                a[2] += d.phi * d.phi;
                a[3] += q[(2, 2)].sqrt();
                a[4] += (d.x * d.x + d.y * d.y).sqrt();
                a[5] += (q[(0, 0)] + q[(1, 1)]).sqrt();
                for i in 0..3 {
                    a[6 + i] += e[i] * e[i] / q[(i, i)];
                }
            }
        }
        let n = runs as f64;
        let mut tot = 0.0;
        for (k, a) in acc.iter().enumerate().skip(1) {
            tot += a[0];
            let u = exp_cmd(&sc, k);
            println!(
                "k {k:2} cmd {u} nees {:7.2}  mean eφ {:+.3}° rms eφ {:.3}° σφ {:.3}°  |exy| {:.4} σxy {:.4}  e²/σ² x {:.2} y {:.2} φ {:.2}",
                a[0] / n,
                (a[1] / n).to_degrees(),
                (a[2] / n).sqrt().to_degrees(),
                (a[3] / n).to_degrees(),
                a[4] / n,
                a[5] / n,
                a[6] / n,
                a[7] / n,
                a[8] / n
            );
        }
        println!(
            "mean increment NEES {:.3}",
            tot / (n * (acc.len() - 1) as f64)
        );
    }

    fn exp_cmd(sc: &cps_sim::Scenario, k: usize) -> String {
        let c = cps_sim::trajectory::nominal_commands(&sc.trajectory);
        c.get(k - 1)
            .map(|c| format!("({:+6.1}° {:.2} m)", c.rotation.to_degrees(), c.translation))
            .unwrap_or_default()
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
        let first: u64 = std::env::var("MC_FIRST")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(1);
        let opts = StudyOptions {
            monocular: diag_options(),
            ..StudyOptions::default()
        };
        let rep = run_with(&sc, runs, first, laser_only, &opts).unwrap();
        println!("{} runs in {:.1} s", runs, t.elapsed().as_secs_f64());
        write(Path::new(&out), &rep).unwrap();
        println!("{}", markdown(&rep));
    }
}
