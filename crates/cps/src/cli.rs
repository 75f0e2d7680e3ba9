//! The command line of the `cps` program (clap): subcommands, their options, and the
//! mapping of errors to exit codes (2 for bad input, 1 for other failures).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Parser, Subcommand};
use cps_dataset::Dataset;

use crate::experiments::laser_ekf::{self, LaserEkfOptions};
use crate::experiments::monocular_eif::{self, MonocularEifOptions};
use crate::experiments::{Association, ExperimentError};
use crate::report::{ComparisonRow, LaserReport, MonocularReport, Report, write_report};

/// `cps`: multisensor mobile-robot localization and map building (the CPS experiment).
#[derive(Debug, Parser)]
#[command(name = "cps", version, about, long_about = None)]
pub struct Cli {
    /// The subcommand; without one, `run-all` on the default CPS-like dataset.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate a CPS-like dataset with the simulator.
    Simulate(SimulateArgs),
    /// Import a real log (CARMEN, UTIAS MRCLAM) into the dataset format.
    Import(crate::commands::import::Args),
    /// Calibrate cameras (a dataset's, images of a target, or Willson-format points).
    Calibrate(crate::commands::calibrate::Args),
    /// Segment laser scans into walls, corners and door frames.
    Segment(crate::commands::segment::Args),
    /// Extract vertical edges and their projection rays from images.
    Edges(crate::commands::edges::Args),
    /// Run the monocular-vision EIF localization with the a priori map (paper §3).
    MonocularEif(ExperimentArgs),
    /// Run the laser SPmap EKF map building and localization (paper §4).
    LaserEkf(ExperimentArgs),
    /// Run both experiments and write the report with the paper's figures.
    RunAll(RunAllArgs),
    /// Localization (or map building) from range–bearing landmark sightings, e.g. an
    /// imported UTIAS MRCLAM robot, scored against its ground truth.
    Landmarks(LandmarksArgs),
    /// Monte Carlo consistency study: N seeded simulations, both experiments on each, the
    /// average NEES per step with its 95 % χ² bounds.
    Montecarlo(MonteCarloArgs),
}

/// Options of `cps montecarlo`.
#[derive(Debug, Args)]
pub struct MonteCarloArgs {
    /// Number of runs.
    #[arg(long, default_value_t = 100)]
    pub runs: usize,
    /// Seed of the first run (run i uses `seed + i`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scenario file (TOML); default: the built-in CPS lab.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Laser experiment only (no images: much faster).
    #[arg(long)]
    pub laser_only: bool,
    /// Override an experiment's option in every run: `laser.NAME=VALUE` or
    /// `monocular.NAME=VALUE`, nested with dots (as `--set` of `laser-ekf` and
    /// `monocular-eif`); repeatable.
    #[arg(long = "set", value_name = "EXPERIMENT.NAME=VALUE")]
    pub set: Vec<String>,
    /// Sweep an option over values: `EXPERIMENT.NAME=V1,V2,…`; repeatable, the study runs
    /// the grid of all combinations (first `--sweep` varying slowest) on the same seeds and
    /// writes a table and a figure per configuration (`sweep.md`, `sweep.svg`).
    #[arg(long = "sweep", value_name = "EXPERIMENT.NAME=V1,V2,...")]
    pub sweep: Vec<String>,
    /// Run only part K of N of the study (1 ≤ K ≤ N; a contiguous block of its runs) and
    /// write it as `part-K-of-N.jsonl` into `--out`; skipped if that complete part is
    /// there. Merge the parts with `cps montecarlo merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<crate::montecarlo::Shard>,
    /// Output directory (the report, or with `--shard` the part).
    #[arg(long, default_value = "out-montecarlo")]
    pub out: PathBuf,
    /// `merge`: merge the parts of a sharded study.
    #[command(subcommand)]
    pub command: Option<MonteCarloCommand>,
}

/// Subcommands of `cps montecarlo`.
#[derive(Debug, Subcommand)]
pub enum MonteCarloCommand {
    /// Merge the parts written by `cps montecarlo --shard K/N` into the study's report,
    /// byte-identical to the report of the unsharded study.
    Merge(MergeArgs),
}

/// Options of `cps montecarlo merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Part files (`part-K-of-N.jsonl`), or directories holding them.
    #[arg(required = true, value_name = "PART")]
    pub parts: Vec<PathBuf>,
    /// Output directory of the report.
    #[arg(long)]
    pub out: PathBuf,
    /// Report what is there when shards are missing (the report says so) instead of
    /// refusing.
    #[arg(long)]
    pub partial: bool,
}

/// Options of `cps landmarks`.
#[derive(Debug, Args)]
pub struct LandmarksArgs {
    /// Dataset directory with landmark sightings (e.g. from `cps import mrclam`).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Bearing only (the paper's monocular rays) or range and bearing.
    #[arg(long, value_enum, default_value = "bearing-only")]
    pub mode: crate::experiments::landmarks::LandmarkMode,
    /// Pairing: by the barcodes (known), or by a strategy that ignores them.
    #[arg(long, value_enum, default_value = "jcbb")]
    pub association: crate::experiments::landmarks::LandmarkAssociation,
    /// Build the landmark map (EKF, map unknown) instead of localizing with the known map.
    #[arg(long)]
    pub mapping: bool,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
}

/// Options of `cps simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario file (TOML); default: the built-in CPS lab (data/scenarios/cps-lab.toml).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Laser only: no images (much faster).
    #[arg(long)]
    pub laser_only: bool,
    /// Output dataset directory.
    #[arg(long)]
    pub out: PathBuf,
}

/// Options shared by the experiment subcommands.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Dataset directory; default: the CPS-like dataset in the cache (generated if absent).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Data-association strategy.
    #[arg(long, value_enum)]
    pub association: Option<Association>,
    /// Override one of the experiment's options, `NAME=VALUE` (repeatable), e.g.
    /// `--set scan_match=false --set icp.huber=0.05`; `NAME` is a field of the experiment's
    /// options (`LaserEkfOptions`, `MonocularEifOptions`; nested with dots), `VALUE` is JSON
    /// (a bare word is a string).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Also write the run as an MCAP recording in Foxglove's schemas (docs/ros2.md).
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
}

/// Applies `NAME=VALUE` overrides (see [`ExperimentArgs::set`]) to serialisable options.
///
/// # Errors
/// [`CliError::Input`] naming the override that is malformed, names no option, or has a
/// value of the wrong type.
pub fn apply_overrides<T>(base: &T, sets: &[String]) -> Result<T, CliError>
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    let mut v = serde_json::to_value(base).map_err(|e| CliError::Failure(e.to_string()))?;
    for s in sets {
        let Some((name, value)) = s.split_once('=') else {
            return Err(CliError::Input(format!("--set {s}: expected NAME=VALUE")));
        };
        let value: serde_json::Value = serde_json::from_str(value.trim())
            .unwrap_or_else(|_| serde_json::Value::String(value.trim().to_string()));
        let mut slot = &mut v;
        for part in name.trim().split('.') {
            slot = match slot.get_mut(part) {
                Some(x) => x,
                None => {
                    return Err(CliError::Input(format!(
                        "--set {s}: no option named {name:?}"
                    )));
                }
            };
        }
        *slot = value;
        // Type-check each override as it is applied, so the message names it.
        serde_json::from_value::<T>(v.clone())
            .map_err(|e| CliError::Input(format!("--set {s}: {e}")))?;
    }
    serde_json::from_value(v).map_err(|e| CliError::Input(e.to_string()))
}

/// Options of `cps run-all`.
#[derive(Debug, Args)]
pub struct RunAllArgs {
    /// Dataset directory; default: the CPS-like dataset in the cache (generated if absent).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Also rewrite the results section of this README (between the
    /// `<!-- results:start -->` and `<!-- results:end -->` markers) with the run's table,
    /// and copy the figures (PNG) into `docs/figures/` next to it.
    #[arg(long)]
    pub readme: Option<PathBuf>,
    /// Also write both runs as an MCAP recording in Foxglove's schemas (docs/ros2.md).
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
}

/// An error of the program, with its exit code.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input: a missing or malformed file, a wrong format version, an unreadable image.
    #[error("{0}")]
    Input(String),
    /// Anything else (an output that cannot be written, an internal failure).
    #[error("{0}")]
    Failure(String),
}

impl CliError {
    /// The exit status: 2 for bad input, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Input(_) => 2,
            CliError::Failure(_) => 1,
        }
    }
}

impl From<cps_dataset::DatasetError> for CliError {
    fn from(e: cps_dataset::DatasetError) -> Self {
        CliError::Input(one_line(&e))
    }
}

impl From<ExperimentError> for CliError {
    fn from(e: ExperimentError) -> Self {
        CliError::Input(one_line(&e))
    }
}

impl From<crate::io::OutputError> for CliError {
    fn from(e: crate::io::OutputError) -> Self {
        CliError::Failure(one_line(&e))
    }
}

impl From<cps_sim::SimError> for CliError {
    fn from(e: cps_sim::SimError) -> Self {
        CliError::Input(one_line(&e))
    }
}

/// An error and its sources on one line.
pub fn one_line(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        let t = c.to_string();
        if !s.contains(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        src = c.source();
    }
    s.replace('\n', " ")
}

/// The cache directory of the default dataset: `$CPS_CACHE` or `./cache`.
pub fn cache_dir() -> PathBuf {
    std::env::var_os("CPS_CACHE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("cache"))
}

/// The default CPS-like dataset (the built-in lab scenario, seed 1), generated into the
/// cache on first use, and again when the cached one was written by another simulator: its
/// manifest's source, odometry model, laser and ground truth differ from those the current
/// simulator writes (found from a laser-only simulation, a few milliseconds; the images'
/// part of the manifest needs the rendering and is not compared).
///
/// # Errors
/// Simulation or dataset errors.
pub fn default_dataset() -> Result<PathBuf, CliError> {
    let dir = cache_dir().join("cps-lab-seed1");
    let scenario = cps_sim::Scenario::cps_lab()?;
    let now = cps_sim::to_dataset(&cps_sim::simulate_laser_only(&scenario, 1)?).manifest;
    let current = |m: &cps_dataset::Manifest| {
        m.source == now.source
            && m.odometry == now.odometry
            && m.laser == now.laser
            && m.ground_truth == now.ground_truth
    };
    if dir.join(cps_dataset::MANIFEST_FILE).is_file()
        && Dataset::load(&dir).is_ok_and(|d| current(&d.manifest))
    {
        return Ok(dir);
    }
    eprintln!(
        "cps: generating the default CPS-like dataset into {} …",
        dir.display()
    );
    let t = Instant::now();
    let exp = cps_sim::simulate(&scenario, 1)?;
    cps_sim::write_dataset(&exp, &dir)?;
    eprintln!(
        "cps: dataset generated in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    Ok(dir)
}

fn dataset_dir(arg: &Option<PathBuf>) -> Result<PathBuf, CliError> {
    match arg {
        Some(d) => Ok(d.clone()),
        None => default_dataset(),
    }
}

/// Loads a dataset, with a one-line error naming the directory when it is missing.
///
/// # Errors
/// [`CliError::Input`].
pub fn load(dir: &Path) -> Result<Dataset, CliError> {
    if !dir.exists() {
        return Err(CliError::Input(format!(
            "{}: no such dataset directory",
            dir.display()
        )));
    }
    if !dir.is_dir() {
        return Err(CliError::Input(format!(
            "{}: not a directory",
            dir.display()
        )));
    }
    Ok(Dataset::load(dir)?)
}

/// Runs a parsed command line.
///
/// # Errors
/// [`CliError`] with the message to print and the exit code.
pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        None => run_all(&RunAllArgs {
            dataset: None,
            out: PathBuf::from("out"),
            readme: None,
            mcap: None,
        }),
        Some(Command::Simulate(a)) => simulate(&a),
        Some(Command::Import(a)) => crate::commands::import::run(&a),
        Some(Command::Calibrate(a)) => crate::commands::calibrate::run(&a),
        Some(Command::Segment(a)) => crate::commands::segment::run(&a),
        Some(Command::Edges(a)) => crate::commands::edges::run(&a),
        Some(Command::MonocularEif(a)) => {
            let dir = dataset_dir(&a.dataset)?;
            let ds = load(&dir)?;
            let mut opts = apply_overrides(&MonocularEifOptions::default(), &a.set)?;
            if let Some(s) = a.association {
                opts.association = s;
            }
            if let Some(p) = &a.mcap {
                crate::export::check_mcap_target(p)?;
            }
            let m = run_monocular(&ds, &dir, &opts)?;
            if let Some(p) = &a.mcap {
                crate::export::export_run(p, &ds, None, Some(&m.result), m.seconds)?;
            }
            let report = Report {
                version: env!("CARGO_PKG_VERSION").into(),
                dataset: ds.manifest.name.clone(),
                steps: ds.steps(),
                monocular: Some(m),
                laser: None,
                comparison: Vec::new(),
            };
            finish(&a.out, &ds, &report)
        }
        Some(Command::LaserEkf(a)) => {
            let dir = dataset_dir(&a.dataset)?;
            let ds = load(&dir)?;
            let mut opts = apply_overrides(&LaserEkfOptions::for_dataset(&ds), &a.set)?;
            if let Some(s) = a.association {
                opts.association = s;
            }
            if let Some(p) = &a.mcap {
                crate::export::check_mcap_target(p)?;
            }
            let mut growth = a
                .mcap
                .as_ref()
                .map(|_| crate::export::MapGrowth::new(ds.steps()));
            let l = run_laser(&ds, &opts, growth.as_mut())?;
            if let (Some(p), Some(g)) = (&a.mcap, &growth) {
                crate::export::export_run(p, &ds, Some((&l.result, g)), None, l.seconds)?;
            }
            // Real logs (a reference at some scans only): the relative-pose metric and ATE.
            let real = ds.manifest.source.kind != cps_dataset::SourceKind::Simulated
                && ds.trajectory.iter().any(|s| s.truth.is_some());
            if real {
                let s = crate::realdata::laser_realdata_report(&ds, &l.result, l.seconds, &a.out)?;
                println!(
                    "relative-pose error (Kümmerle et al. 2009) over {} reference pairs: {:.4} m, {:.3}° (odometry {:.4} m, {:.3}°); details in {}",
                    s.relative.pairs,
                    s.relative.mean_translation,
                    s.relative.mean_rotation.to_degrees(),
                    s.odometry_relative.mean_translation,
                    s.odometry_relative.mean_rotation.to_degrees(),
                    a.out.join("realdata_laser.md").display()
                );
            }
            let report = Report {
                version: env!("CARGO_PKG_VERSION").into(),
                dataset: ds.manifest.name.clone(),
                steps: ds.steps(),
                monocular: None,
                laser: Some(l),
                comparison: Vec::new(),
            };
            finish(&a.out, &ds, &report)
        }
        Some(Command::RunAll(a)) => run_all(&a),
        Some(Command::Landmarks(a)) => landmarks(&a),
        Some(Command::Montecarlo(a)) => montecarlo(&a),
    }
}

fn montecarlo(a: &MonteCarloArgs) -> Result<(), CliError> {
    use crate::montecarlo::{Configuration, StudySpec, part, sweep};
    if let Some(MonteCarloCommand::Merge(m)) = &a.command {
        return montecarlo_merge(m);
    }
    if a.runs == 0 {
        return Err(CliError::Input("--runs: must be at least 1".into()));
    }
    let scenario = match &a.scenario {
        Some(p) => cps_sim::Scenario::from_file(p)?,
        None => cps_sim::Scenario::cps_lab()?,
    };
    let base: crate::montecarlo::StudyOptions =
        apply_overrides(&crate::montecarlo::StudyOptions::default(), &a.set)?;
    let axes: Vec<sweep::SweepAxis> = a
        .sweep
        .iter()
        .map(|s| s.parse().map_err(|e| CliError::Input(one_line(&e))))
        .collect::<Result<_, _>>()?;
    let points = sweep::grid(&axes).map_err(|e| CliError::Input(one_line(&e)))?;
    let configurations = points
        .into_iter()
        .map(|settings| {
            let options = apply_overrides(&base, &settings).map_err(|e| match e {
                CliError::Input(m) => CliError::Input(m.replacen("--set", "--sweep", 1)),
                other => other,
            })?;
            Ok(Configuration { settings, options })
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    let spec = StudySpec {
        runs: a.runs,
        first_seed: a.seed,
        laser_only: a.laser_only,
        configurations,
        sweep: !axes.is_empty(),
    };
    let t = Instant::now();
    let mc_err = |e: crate::montecarlo::MonteCarloError| CliError::Input(one_line(&e));
    if let Some(shard) = a.shard {
        let (start, end) = shard.range(spec.items());
        let what = format!(
            "shard {shard}: runs {}–{} of {}",
            start + 1,
            end,
            spec.items()
        );
        println!("{what}");
        let progress = RunProgress::new(end - start, &format!("shard {shard}"));
        let done = part::run_shard(&scenario, &spec, shard, &a.out, &|| progress.tick());
        progress.finish();
        match done.map_err(|e| match e {
            crate::montecarlo::MonteCarloError::Part(part::PartError::Io { .. }) => {
                CliError::Failure(one_line(&e))
            }
            e => mc_err(e),
        })? {
            part::ShardOutcome::Skipped(p) => {
                println!("{what}: complete part exists, skipped ({})", p.display());
            }
            part::ShardOutcome::Written { path, replaced } => println!(
                "{what} in {:.1} s{}; part in {}",
                t.elapsed().as_secs_f64(),
                if replaced {
                    " (replaced a damaged part)"
                } else {
                    ""
                },
                path.display()
            ),
        }
        return Ok(());
    }
    let progress = RunProgress::new(spec.items(), "runs");
    let reports = crate::montecarlo::run_study(&scenario, &spec, &|| progress.tick());
    progress.finish();
    let reports: std::collections::BTreeMap<usize, _> =
        reports.map_err(mc_err)?.into_iter().enumerate().collect();
    write_study(&a.out, &spec, &scenario.name, &reports)?;
    println!(
        "{} runs in {:.1} s; results in {}",
        spec.items(),
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// Writes a study's outputs (one report, or a sweep's table, figure and reports) and
/// prints its Markdown.
fn write_study(
    out: &Path,
    spec: &crate::montecarlo::StudySpec,
    scenario: &str,
    reports: &std::collections::BTreeMap<usize, crate::montecarlo::MonteCarloReport>,
) -> Result<(), CliError> {
    use crate::montecarlo::sweep;
    if spec.sweep {
        let t = sweep::table(spec, scenario, reports);
        sweep::write(out, &t, reports)?;
        println!("{}", sweep::markdown(&t));
    } else if let Some(r) = reports.values().next() {
        crate::montecarlo::write(out, r)?;
        println!("{}", crate::montecarlo::markdown(r));
    } else {
        return Err(CliError::Input("no run in the parts merged".into()));
    }
    Ok(())
}

fn montecarlo_merge(m: &MergeArgs) -> Result<(), CliError> {
    use crate::montecarlo::part;
    let t = Instant::now();
    let err = |e: &dyn std::error::Error| CliError::Input(one_line(e));
    let files = part::part_files(&m.parts).map_err(|e| err(&e))?;
    let merged = part::merge(&files, m.partial).map_err(|e| err(&e))?;
    let scenario = merged
        .reports
        .values()
        .next()
        .map(|r| r.scenario.clone())
        .unwrap_or_default();
    write_study(&m.out, &merged.study, &scenario, &merged.reports)?;
    println!(
        "{} parts merged{} in {:.1} s; results in {}",
        files.len(),
        if merged.partial { " (PARTIAL)" } else { "" },
        t.elapsed().as_secs_f64(),
        m.out.display()
    );
    Ok(())
}

/// Progress over a study's runs: a bar with the ETA on a terminal; otherwise (batch jobs'
/// logs) a line at every tenth of the runs with the ETA.
struct RunProgress {
    bar: indicatif::ProgressBar,
    label: String,
    total: usize,
    done: std::sync::atomic::AtomicUsize,
    start: Instant,
}

impl RunProgress {
    fn new(total: usize, label: &str) -> Self {
        let bar = indicatif::ProgressBar::with_draw_target(
            Some(total as u64),
            indicatif::ProgressDrawTarget::stderr(),
        );
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} runs ({elapsed}, ETA {eta})",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(label.to_owned());
        Self {
            bar,
            label: label.into(),
            total,
            done: std::sync::atomic::AtomicUsize::new(0),
            start: Instant::now(),
        }
    }

    fn tick(&self) {
        self.bar.inc(1);
        let n = self.done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        if self.bar.is_hidden()
            && self.total > 0
            && (n * 10 / self.total) > ((n - 1) * 10 / self.total)
        {
            let el = self.start.elapsed().as_secs_f64();
            let eta = el / n as f64 * (self.total - n) as f64;
            eprintln!(
                "{}: {n}/{} runs, {:.0} s elapsed, ETA {:.0} s",
                self.label, self.total, el, eta
            );
        }
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

fn landmarks(a: &LandmarksArgs) -> Result<(), CliError> {
    use crate::experiments::landmarks::{LandmarkOptions, run_localization, run_mapping};
    let ds = load(&a.dataset)?;
    let opts = LandmarkOptions {
        mode: a.mode,
        association: a.association,
        ..LandmarkOptions::default()
    };
    let t = Instant::now();
    let (estimates, value, line) = if a.mapping {
        let m = run_mapping(&ds, &opts)?;
        let line = format!(
            "map: {} landmarks mapped ({} duplicates), RMS error {:.3} m after alignment ({:.3} m before)",
            m.landmarks_mapped, m.duplicates, m.rms_error, m.rms_error_unaligned
        );
        let v = serde_json::to_value(&m).map_err(|e| CliError::Failure(e.to_string()))?;
        (m.estimates, v, line)
    } else {
        let r = run_localization(&ds, &opts)?;
        let line = format!(
            "pairings: {} of {} sightings, {} wrong ({:.1} %)",
            r.paired,
            r.sightings,
            r.wrong,
            100.0 * r.wrong_share()
        );
        let v = serde_json::to_value(&r).map_err(|e| CliError::Failure(e.to_string()))?;
        (r.estimates, v, line)
    };
    let seconds = t.elapsed().as_secs_f64();
    let evaluation = crate::eval::evaluate(&estimates);
    let doc = serde_json::json!({ "dataset": ds.manifest.name, "result": value, "evaluation": evaluation });
    crate::io::write_json(&a.out.join("landmarks.json"), &doc)?;
    let est: Vec<(f64, cps_spmodel::Location)> =
        estimates.iter().map(|s| (s.time, s.estimate)).collect();
    crate::io::write_tum(&a.out.join("trajectory_landmarks.tum"), &est)?;
    if let Some(e) = &evaluation {
        crate::plot::render_panels(
            &a.out.join("fig9_errors_landmarks"),
            &crate::plot::error_figure("Landmark localization: errors and ±2σ bounds", e),
        )?;
        println!(
            "dataset {} ({} steps), {:?} / {:?}{}: RMS {:.3} m {:.2}°, inside 2σ {:.0}/{:.0}/{:.0} %, NEES {:.2}; odometry RMS {:.3} m; {:.2} s",
            ds.manifest.name,
            ds.steps(),
            a.mode,
            a.association,
            if a.mapping { ", mapping" } else { "" },
            e.estimate.rms_position,
            e.estimate.rms_heading.to_degrees(),
            100.0 * e.inside_2sigma[0],
            100.0 * e.inside_2sigma[1],
            100.0 * e.inside_2sigma[2],
            e.mean_nees,
            e.odometry.rms_position,
            seconds
        );
    }
    println!("{line}");
    println!("results: {}", a.out.join("landmarks.json").display());
    Ok(())
}

fn simulate(a: &SimulateArgs) -> Result<(), CliError> {
    let scenario = match &a.scenario {
        Some(p) => cps_sim::Scenario::from_file(p)?,
        None => cps_sim::Scenario::cps_lab()?,
    };
    let t = Instant::now();
    let exp = if a.laser_only {
        cps_sim::simulate_laser_only(&scenario, a.seed)?
    } else {
        cps_sim::simulate(&scenario, a.seed)?
    };
    let ds = cps_sim::write_dataset(&exp, &a.out)?;
    println!(
        "simulated {} steps, {} scans, {} images, {} vertical edges, {} walls into {} in {:.1} s",
        ds.steps(),
        ds.scans.len(),
        ds.images.len(),
        ds.map.vertical_edges.len(),
        ds.map.walls.len(),
        a.out.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// A progress bar on stderr when it is a terminal; hidden when piped.
fn progress_bar(len: usize, what: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::with_draw_target(
        Some(len as u64),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg:>14} [{bar:40}] {pos}/{len} steps ({elapsed})",
    ) {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(what.to_owned());
    pb
}

fn run_monocular(
    ds: &Dataset,
    dir: &Path,
    opts: &MonocularEifOptions,
) -> Result<MonocularReport, CliError> {
    let t = Instant::now();
    let pb = progress_bar(ds.steps(), "monocular EIF");
    let r = monocular_eif::run_with_progress(ds, dir, opts, &mut |_| pb.inc(1));
    pb.finish_and_clear();
    let mut m = MonocularReport::new(r?, t.elapsed().as_secs_f64());
    if !crate::report::absolute_truth(ds) {
        m.evaluation = None;
    }
    Ok(m)
}

fn run_laser(
    ds: &Dataset,
    opts: &LaserEkfOptions,
    mut growth: Option<&mut crate::export::MapGrowth>,
) -> Result<LaserReport, CliError> {
    let t = Instant::now();
    let pb = progress_bar(ds.steps(), "laser EKF");
    let r = laser_ekf::run_with_progress(ds, opts, &mut |k, map| {
        pb.inc(1);
        if let Some(g) = growth.as_deref_mut() {
            g.record(k, map);
        }
    });
    pb.finish_and_clear();
    Ok(LaserReport::new(r?, ds, t.elapsed().as_secs_f64()))
}

fn run_all(a: &RunAllArgs) -> Result<(), CliError> {
    if let Some(p) = &a.mcap {
        crate::export::check_mcap_target(p)?;
    }
    let dir = dataset_dir(&a.dataset)?;
    let ds = load(&dir)?;
    let mut growth = a
        .mcap
        .as_ref()
        .map(|_| crate::export::MapGrowth::new(ds.steps()));
    let monocular = if ds.manifest.cameras.is_empty() || ds.map.vertical_edges.is_empty() {
        None
    } else {
        Some(run_monocular(&ds, &dir, &MonocularEifOptions::default())?)
    };
    let laser = if ds.manifest.laser.is_some() && !ds.scans.is_empty() {
        Some(run_laser(
            &ds,
            &LaserEkfOptions::for_dataset(&ds),
            growth.as_mut(),
        )?)
    } else {
        None
    };
    if let (Some(p), Some(g)) = (&a.mcap, &growth) {
        let seconds = monocular.as_ref().map_or(0.0, |m| m.seconds)
            + laser.as_ref().map_or(0.0, |l| l.seconds);
        crate::export::export_run(
            p,
            &ds,
            laser.as_ref().map(|l| (&l.result, g)),
            monocular.as_ref().map(|m| &m.result),
            seconds,
        )?;
    }
    // The other association strategies, for the comparison table.
    let mut comparison = Vec::new();
    if let Some(m) = &monocular {
        comparison.extend(ComparisonRow::monocular(m));
        for s in [Association::UniqueCandidate, Association::NearestNeighbour] {
            let opts = MonocularEifOptions {
                association: s,
                ..MonocularEifOptions::default()
            };
            // A strategy that fails on this data is reported as failed, not fatal.
            match monocular_eif::run(&ds, &dir, &opts) {
                Ok(r) => comparison.extend(ComparisonRow::monocular(&MonocularReport::new(r, 0.0))),
                Err(e) => comparison.push(ComparisonRow::failed("monocular EIF", s, one_line(&e))),
            }
        }
    }
    if let Some(l) = &laser {
        comparison.extend(ComparisonRow::laser(l));
        let opts = LaserEkfOptions {
            association: Association::NearestNeighbour,
            ..LaserEkfOptions::for_dataset(&ds)
        };
        match laser_ekf::run(&ds, &opts) {
            Ok(r) => comparison.extend(ComparisonRow::laser(&LaserReport::new(r, &ds, 0.0))),
            Err(e) => comparison.push(ComparisonRow::failed(
                "laser EKF",
                Association::NearestNeighbour,
                one_line(&e),
            )),
        }
    }
    let report = Report {
        version: env!("CARGO_PKG_VERSION").into(),
        dataset: ds.manifest.name.clone(),
        steps: ds.steps(),
        monocular,
        laser,
        comparison,
    };
    finish(&a.out, &ds, &report)?;
    if let Some(readme) = &a.readme {
        update_readme(readme, &a.out, &report)?;
        println!("updated {}", readme.display());
    }
    Ok(())
}

fn finish(out: &Path, ds: &Dataset, report: &Report) -> Result<(), CliError> {
    write_report(out, ds, report)?;
    println!("{}", summary_table(report));
    println!("report: {}", out.join("report.md").display());
    Ok(())
}

/// Rewrites the results section of a README with the run's tables and figures.
///
/// # Errors
/// [`CliError::Input`] if the README has no results markers; [`CliError::Failure`] if a file
/// cannot be written.
pub fn update_readme(readme: &Path, out: &Path, report: &Report) -> Result<(), CliError> {
    const START: &str = "<!-- results:start -->";
    const END: &str = "<!-- results:end -->";
    let text = std::fs::read_to_string(readme)
        .map_err(|e| CliError::Input(format!("{}: {e}", readme.display())))?;
    let (Some(i), Some(j)) = (text.find(START), text.find(END)) else {
        return Err(CliError::Input(format!(
            "{}: no `{START}` … `{END}` markers",
            readme.display()
        )));
    };
    if j < i {
        return Err(CliError::Input(format!(
            "{}: results markers out of order",
            readme.display()
        )));
    }
    let base = readme.parent().unwrap_or(Path::new("."));
    let figdir = base.join("docs").join("figures");
    let md = std::fs::read_to_string(out.join("report.md"))
        .map_err(|e| CliError::Failure(format!("{}: {e}", out.join("report.md").display())))?;
    // Copy the PNG figures the report links to and point the links at the copies.
    let mut section = String::new();
    section.push_str(&format!(
        "Produced by `cargo run --release -- run-all --readme README.md` (cps {}) on the dataset `{}` ({} steps).\n\n",
        report.version, report.dataset, report.steps
    ));
    for line in md.lines().skip(1) {
        if let Some(rest) = line.strip_prefix("![")
            && let Some(k) = rest.find("](")
        {
            let name = rest[k + 2..].trim_end_matches(')');
            let bytes = std::fs::read(out.join(name))
                .map_err(|e| CliError::Failure(format!("{}: {e}", out.join(name).display())))?;
            crate::io::write_atomic(&figdir.join(name), &bytes)?;
            section.push_str(&format!("![{}](docs/figures/{name})\n", &rest[..k]));
            continue;
        }
        let line = line
            .strip_prefix("## ")
            .map_or(line.to_owned(), |h| format!("### {h}"));
        section.push_str(&line);
        section.push('\n');
    }
    let new = format!("{}{START}\n{section}{}", &text[..i], &text[j..]);
    crate::io::write_atomic(readme, new.as_bytes())?;
    Ok(())
}

/// The short summary table printed at the end of a run.
pub fn summary_table(r: &Report) -> String {
    let mut s = format!(
        "dataset {} ({} steps)\n{:<22} {:>10} {:>10} {:>10} {:>16} {:>9}\n",
        r.dataset,
        r.steps,
        "experiment",
        "RMS pos m",
        "RMS hdg °",
        "final m",
        "in 2σ x/y/φ %",
        "NEES"
    );
    let mut row = |name: &str, e: &Option<crate::eval::TrajectoryEvaluation>| match e {
        Some(e) => s.push_str(&format!(
            "{:<22} {:>10.3} {:>10.2} {:>10.3} {:>16} {:>9.2}\n{:<22} {:>10.3} {:>10.2} {:>10.3}\n",
            name,
            e.estimate.rms_position,
            e.estimate.rms_heading.to_degrees(),
            e.estimate.final_position,
            format!(
                "{:.0}/{:.0}/{:.0}",
                100.0 * e.inside_2sigma[0],
                100.0 * e.inside_2sigma[1],
                100.0 * e.inside_2sigma[2]
            ),
            e.mean_nees,
            "  odometry alone",
            e.odometry.rms_position,
            e.odometry.rms_heading.to_degrees(),
            e.odometry.final_position
        )),
        None => s.push_str(&format!(
            "{name:<22} (no ground truth in the run's frame)\n"
        )),
    };
    if let Some(m) = &r.monocular {
        row("monocular EIF", &m.evaluation);
    }
    if let Some(l) = &r.laser {
        row("laser EKF", &l.evaluation);
    }
    s
}
