//! What a study runs ([`StudySpec`]: runs × configurations), how it is cut into shards
//! ([`Shard`]), and how its runs are executed: in parallel, delivered in order, with at most
//! a small window of finished runs waiting for an earlier one (so memory does not grow with
//! the number of runs).
//!
//! The study's *items* are its (configuration, run) pairs, numbered configuration-major:
//! item `g` is run `g mod R` (seed `first_seed + g mod R`) of configuration `g div R`, for
//! `R` runs per configuration. Shard `K/N` holds the contiguous items
//! `[⌊(K−1)·G/N⌋, ⌊K·G/N⌋)` of the `G` items, so the shards in order are the study in order.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Condvar, Mutex};

use serde::{Deserialize, Serialize};

use super::accumulate::{Accumulator, Outcome, run_steps};
use super::{MonteCarloError, MonteCarloReport, StudyOptions};
use crate::experiments::{laser_ekf, monocular_eif};

/// One configuration of a study: the experiments' options, and the settings of the sweep
/// that made them (empty without a sweep).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Configuration {
    /// The sweep's settings, `EXPERIMENT.NAME=VALUE`, in the order of the `--sweep` options.
    pub settings: Vec<String>,
    /// Both experiments' options.
    pub options: StudyOptions,
}

/// What a study runs: `runs` seeds of every configuration.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudySpec {
    /// Runs per configuration (≥ 1).
    pub runs: usize,
    /// Seed of the first run (run i uses `first_seed + i`).
    pub first_seed: u64,
    /// Only the laser experiment (no images).
    pub laser_only: bool,
    /// The configurations (one without a sweep; ≥ 1).
    pub configurations: Vec<Configuration>,
    /// Whether the configurations come from a sweep (the output is then a sweep table and
    /// figure with one report per configuration).
    pub sweep: bool,
}

impl StudySpec {
    /// A study of one configuration.
    pub fn single(runs: usize, first_seed: u64, laser_only: bool, options: StudyOptions) -> Self {
        Self {
            runs,
            first_seed,
            laser_only,
            configurations: vec![Configuration {
                settings: Vec::new(),
                options,
            }],
            sweep: false,
        }
    }

    /// Number of items (runs × configurations).
    pub fn items(&self) -> usize {
        self.runs * self.configurations.len()
    }

    /// Configuration index and seed of item `g`.
    pub fn item(&self, g: usize) -> (usize, u64) {
        (
            g / self.runs,
            self.first_seed.wrapping_add((g % self.runs) as u64),
        )
    }

    /// Checks that there is at least one run and one configuration.
    ///
    /// # Errors
    /// [`MonteCarloError::NoRuns`].
    pub fn validate(&self) -> Result<(), MonteCarloError> {
        if self.runs == 0 || self.configurations.is_empty() {
            return Err(MonteCarloError::NoRuns);
        }
        Ok(())
    }
}

/// Part `index` of `count` of a study (1 ≤ index ≤ count).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This part, 1-based.
    pub index: usize,
    /// Number of parts (≥ 1).
    pub count: usize,
}

impl Shard {
    /// The whole study as one part.
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// The items `[start, end)` of this part of a study of `items` items.
    pub fn range(&self, items: usize) -> (usize, usize) {
        let at = |k: usize| ((k as u128 * items as u128) / self.count as u128) as usize;
        (at(self.index - 1), at(self.index))
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?}: expected K/N with 1 ≤ K ≤ N, e.g. 3/8");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if index == 0 || count == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What one item produced: the laser EKF's outcome and, unless laser-only, the monocular
/// EIF's.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRecord {
    /// Item number in the study.
    pub item: usize,
    /// The run's seed.
    pub seed: u64,
    /// The laser EKF.
    pub laser: Outcome,
    /// The monocular EIF (`None` laser-only).
    pub monocular: Option<Outcome>,
}

fn laser_innovations(r: &laser_ekf::LaserEkfResult) -> BTreeMap<usize, crate::eval::Innovation> {
    r.steps
        .iter()
        .filter_map(|s| s.innovation.map(|i| (s.step, i)))
        .collect()
}

fn monocular_innovations(
    r: &monocular_eif::MonocularEifResult,
) -> BTreeMap<usize, crate::eval::Innovation> {
    r.steps
        .iter()
        .filter_map(|s| s.innovation.map(|i| (s.step, i)))
        .collect()
}

/// Runs one seed. A failing experiment is that run's failure (recorded in the report); a
/// failing simulation or temporary directory is an error of the whole study.
pub(crate) fn one_run(
    scenario: &cps_sim::Scenario,
    seed: u64,
    laser_only: bool,
    opts: &StudyOptions,
) -> Result<(Outcome, Option<Outcome>), MonteCarloError> {
    let sim_err = |e: cps_sim::SimError| MonteCarloError::Simulation {
        seed,
        message: e.to_string(),
    };
    let laser = |ds: &cps_dataset::Dataset| -> Outcome {
        laser_ekf::run(ds, &opts.laser)
            .map(|l| run_steps(&l.estimates, &laser_innovations(&l)))
            .map_err(|e| e.to_string())
    };
    if laser_only {
        let exp = cps_sim::simulate_laser_only(scenario, seed).map_err(sim_err)?;
        let ds = cps_sim::to_dataset(&exp);
        return Ok((laser(&ds), None));
    }
    // The experiments read neither the calibration images nor (the monocular EIF uses one
    // camera) the other cameras' images; each image has its own random stream, so leaving
    // them out changes none of the images that are made.
    let exp = match monocular_camera(scenario, &opts.monocular) {
        Some(c) => {
            let sim = cps_sim::SimOptions {
                laser: true,
                images: true,
                calibration: false,
            };
            let mut exp =
                cps_sim::simulate_cameras(scenario, seed, &sim, Some(&[c])).map_err(sim_err)?;
            exp.cameras = vec![exp.cameras[c].clone()];
            for row in &mut exp.images {
                *row = vec![row.swap_remove(c)];
            }
            for row in &mut exp.visible_edges {
                *row = vec![row.swap_remove(c)];
            }
            exp
        }
        None => cps_sim::simulate(scenario, seed).map_err(sim_err)?,
    };
    let tmp = TempDir::new(seed).map_err(|e| MonteCarloError::TempDir {
        seed,
        message: e.to_string(),
    })?;
    let ds = cps_sim::write_dataset(&exp, tmp.path()).map_err(sim_err)?;
    let m = monocular_eif::run(&ds, tmp.path(), &opts.monocular)
        .map(|m| run_steps(&m.estimates, &monocular_innovations(&m)))
        .map_err(|e| e.to_string());
    Ok((laser(&ds), Some(m)))
}

/// The index in the scenario's rig of the camera the monocular EIF will choose (as
/// `monocular_eif::choose_camera`: the one named, else `central`/`center`, else the middle
/// one); `None` if there is no rig or no camera of that name.
fn monocular_camera(
    scenario: &cps_sim::Scenario,
    opts: &monocular_eif::MonocularEifOptions,
) -> Option<usize> {
    let cams = &scenario.cameras.as_ref()?.cameras;
    if cams.is_empty() {
        return None;
    }
    match &opts.camera {
        Some(n) => cams.iter().position(|c| &c.name == n),
        None => cams
            .iter()
            .position(|c| c.name == "central" || c.name == "center")
            .or(Some(cams.len() / 2)),
    }
}

/// A run's dataset directory, removed when dropped (`tempfile` is only a dev-dependency of
/// this package, and this is all that is needed).
pub(crate) struct TempDir(std::path::PathBuf);

impl TempDir {
    pub(crate) fn new(seed: u64) -> std::io::Result<TempDir> {
        use std::sync::atomic::{AtomicU64, Ordering};
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let p =
            std::env::temp_dir().join(format!("cps-montecarlo-{}-{seed}-{n}", std::process::id()));
        std::fs::create_dir_all(&p)?;
        Ok(TempDir(p))
    }
    pub(crate) fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Shared state of [`for_each_ordered`]'s workers.
struct Queue {
    /// Next item to hand out.
    next: usize,
    /// Items before this one have been delivered.
    delivered: usize,
    /// Set when the sink failed or a worker's item failed: no more items are handed out.
    stop: bool,
}

/// Computes `work(g)` for every `g` in `range` on `threads` worker threads and hands the
/// results to `sink` on the calling thread in the order of `g`. A worker takes item `g` only
/// when `g < delivered + window`, so at most `window` results wait for an earlier one.
///
/// # Errors
/// The first error in item order, from `work` or from `sink`; nothing after it is delivered.
pub(crate) fn for_each_ordered<T, E, W, S>(
    range: (usize, usize),
    threads: usize,
    work: W,
    mut sink: S,
) -> Result<(), E>
where
    T: Send,
    E: Send,
    W: Fn(usize) -> Result<T, E> + Sync,
    S: FnMut(usize, T) -> Result<(), E>,
{
    let (start, end) = range;
    if start >= end {
        return Ok(());
    }
    let threads = threads.clamp(1, end - start);
    let window = 2 * threads + 2;
    let queue = Mutex::new(Queue {
        next: start,
        delivered: start,
        stop: false,
    });
    let wake = Condvar::new();
    let (tx, rx) = std::sync::mpsc::channel::<(usize, Result<T, E>)>();
    std::thread::scope(|scope| {
        for _ in 0..threads {
            let tx = tx.clone();
            let (queue, wake, work) = (&queue, &wake, &work);
            scope.spawn(move || {
                loop {
                    let g = {
                        let Ok(mut q) = queue.lock() else { return };
                        while !q.stop && q.next < end && q.next >= q.delivered + window {
                            q = match wake.wait(q) {
                                Ok(q) => q,
                                Err(_) => return,
                            };
                        }
                        if q.stop || q.next >= end {
                            return;
                        }
                        q.next += 1;
                        q.next - 1
                    };
                    let r = work(g);
                    if tx.send((g, r)).is_err() {
                        return;
                    }
                }
            });
        }
        drop(tx);
        let mut pending: BTreeMap<usize, Result<T, E>> = BTreeMap::new();
        let mut at = start;
        let mut result = Ok(());
        let stop = |queue: &Mutex<Queue>| {
            if let Ok(mut q) = queue.lock() {
                q.stop = true;
            }
            wake.notify_all();
        };
        while at < end {
            let Ok((g, r)) = rx.recv() else { break };
            pending.insert(g, r);
            while let Some(r) = pending.remove(&at) {
                let delivered = r.and_then(|t| sink(at, t));
                at += 1;
                if let Err(e) = delivered {
                    result = Err(e);
                    break;
                }
            }
            if result.is_err() {
                stop(&queue);
                break;
            }
            if let Ok(mut q) = queue.lock() {
                q.delivered = at;
            }
            wake.notify_all();
        }
        // Let the workers finish the items they hold (their results are dropped).
        drop(rx);
        result
    })
}

/// The number of runs executed at once: rayon's thread count (`RAYON_NUM_THREADS`).
pub(crate) fn worker_threads() -> usize {
    rayon::current_num_threads().max(1)
}

/// Runs the items `range` of `spec`, delivering each record in item order to `sink`, and
/// calling `progress` after each.
///
/// # Errors
/// The first [`MonteCarloError`] in item order (a failed simulation), or the sink's.
pub fn execute(
    scenario: &cps_sim::Scenario,
    spec: &StudySpec,
    range: (usize, usize),
    progress: &(dyn Fn() + Sync),
    mut sink: impl FnMut(RunRecord) -> Result<(), MonteCarloError>,
) -> Result<(), MonteCarloError> {
    spec.validate()?;
    for_each_ordered(
        range,
        worker_threads(),
        |g| {
            let (c, seed) = spec.item(g);
            let opts = &spec.configurations[c].options;
            let (laser, monocular) = one_run(scenario, seed, spec.laser_only, opts)?;
            Ok(RunRecord {
                item: g,
                seed,
                laser,
                monocular,
            })
        },
        |_, r| {
            sink(r)?;
            progress();
            Ok(())
        },
    )
}

/// Folds records (in item order) into one report per configuration.
#[derive(Debug)]
pub struct StudyFold<'a> {
    spec: &'a StudySpec,
    scenario: String,
    /// The configuration being folded and its accumulators.
    current: Option<(usize, Accumulator, Option<Accumulator>)>,
    /// Finished reports, by configuration.
    done: BTreeMap<usize, MonteCarloReport>,
    /// The last item folded.
    last: Option<usize>,
}

impl<'a> StudyFold<'a> {
    /// An empty fold of `spec` for the scenario named `scenario`.
    pub fn new(spec: &'a StudySpec, scenario: &str) -> Self {
        Self {
            spec,
            scenario: scenario.into(),
            current: None,
            done: BTreeMap::new(),
            last: None,
        }
    }

    /// Folds in `r`, whose item must come after the last one folded.
    ///
    /// # Errors
    /// [`MonteCarloError::OutOfOrder`] otherwise.
    pub fn push(&mut self, r: &RunRecord) -> Result<(), MonteCarloError> {
        if self.last.is_some_and(|l| r.item <= l) || r.item >= self.spec.items() {
            return Err(MonteCarloError::OutOfOrder { item: r.item });
        }
        self.last = Some(r.item);
        let (c, _) = self.spec.item(r.item);
        if self.current.as_ref().is_some_and(|(cc, ..)| *cc != c) {
            self.close();
        }
        let laser_only = self.spec.laser_only;
        let (_, l, m) = self.current.get_or_insert_with(|| {
            (
                c,
                Accumulator::new("laser_ekf"),
                (!laser_only).then(|| Accumulator::new("monocular_eif")),
            )
        });
        l.push(r.seed, &r.laser);
        if let (Some(m), Some(o)) = (m.as_mut(), r.monocular.as_ref()) {
            m.push(r.seed, o);
        }
        Ok(())
    }

    fn close(&mut self) {
        if let Some((c, l, m)) = self.current.take() {
            let cfg = &self.spec.configurations[c];
            let report = MonteCarloReport {
                scenario: self.scenario.clone(),
                runs: l.pushed(),
                first_seed: self.spec.first_seed,
                laser_only: self.spec.laser_only,
                laser_options: cfg.options.laser.clone(),
                monocular_options: (!self.spec.laser_only).then(|| cfg.options.monocular.clone()),
                laser_ekf: l.finish(),
                monocular_eif: m.map(Accumulator::finish),
                partial: None,
            };
            self.done.insert(c, report);
        }
    }

    /// The reports of the configurations that have at least one run folded, by
    /// configuration index.
    pub fn finish(mut self) -> BTreeMap<usize, MonteCarloReport> {
        self.close();
        self.done
    }
}

/// Runs the whole study on this machine: one report per configuration (in order).
///
/// # Errors
/// As [`execute`].
pub fn run_study(
    scenario: &cps_sim::Scenario,
    spec: &StudySpec,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<MonteCarloReport>, MonteCarloError> {
    let mut fold = StudyFold::new(spec, &scenario.name);
    execute(scenario, spec, (0, spec.items()), progress, |r| {
        fold.push(&r)
    })?;
    Ok(fold.finish().into_values().collect())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn shards_partition_the_items_in_order() {
        for items in [0, 1, 7, 100, 1001] {
            for count in [1, 2, 3, 4, 8, 13, 200] {
                let mut at = 0;
                for index in 1..=count {
                    let (a, b) = Shard { index, count }.range(items);
                    assert_eq!(a, at, "{items} items, {index}/{count}");
                    assert!(b >= a && b - a <= items / count + 1);
                    at = b;
                }
                assert_eq!(at, items);
            }
        }
        assert_eq!(
            "3/8".parse::<Shard>().unwrap(),
            Shard { index: 3, count: 8 }
        );
        for bad in ["0/4", "5/4", "4", "a/b", "1/0", "-1/3"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn results_arrive_in_order_with_a_bounded_window() {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let running = AtomicUsize::new(0);
        let max_ahead = AtomicUsize::new(0);
        let delivered = AtomicUsize::new(5); // the first item of the range
        let mut seen = Vec::new();
        let r: Result<(), ()> = for_each_ordered(
            (5, 205),
            4,
            |g| {
                running.fetch_add(1, Ordering::SeqCst);
                // Item 10 is slow: the others must wait for it within the window.
                if g == 10 {
                    std::thread::sleep(std::time::Duration::from_millis(50));
                }
                let ahead = g.saturating_sub(delivered.load(Ordering::SeqCst));
                max_ahead.fetch_max(ahead, Ordering::SeqCst);
                Ok(g * 2)
            },
            |g, v| {
                assert_eq!(v, g * 2);
                seen.push(g);
                delivered.store(g + 1, Ordering::SeqCst);
                Ok(())
            },
        );
        r.unwrap();
        assert_eq!(seen, (5..205).collect::<Vec<_>>());
        assert_eq!(running.load(Ordering::SeqCst), 200);
        assert!(
            max_ahead.load(Ordering::SeqCst) <= 2 * 4 + 2,
            "{max_ahead:?}"
        );
    }

    #[test]
    fn the_first_error_in_order_stops_the_work() {
        let mut seen = Vec::new();
        let r = for_each_ordered(
            (0, 1000),
            3,
            |g| if g == 17 || g == 30 { Err(g) } else { Ok(g) },
            |g, _| {
                seen.push(g);
                Ok(())
            },
        );
        assert_eq!(r, Err(17));
        assert_eq!(seen, (0..17).collect::<Vec<_>>());
        // The sink's error too.
        let r = for_each_ordered((0, 50), 2, Ok::<usize, usize>, |g, _| {
            if g == 9 { Err(99) } else { Ok(()) }
        });
        assert_eq!(r, Err(99));
    }
}
