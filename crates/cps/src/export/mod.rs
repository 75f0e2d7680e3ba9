//! Exports of a run for other tools: [`mcap`] (feature `mcap-export`, on by default) writes
//! a run as an MCAP file in Foxglove's well-known schemas, which the Foxglove app plays back
//! (see docs/ros2.md). [`MapGrowth`] records the laser experiment's map as it grows, from
//! the experiment's progress callback.

use std::path::Path;

use cps_dataset::Dataset;
use cps_filters::SpMap;
use cps_spmodel::{EntityKind, Location};
use serde::{Deserialize, Serialize};

use crate::cli::CliError;
use crate::experiments::laser_ekf::LaserEkfResult;
use crate::experiments::monocular_eif::MonocularEifResult;

#[cfg(feature = "mcap-export")]
pub mod mcap;

/// One feature of a map snapshot, in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MapFeature {
    /// A segment with its endpoints (m).
    Segment([f64; 2], [f64; 2]),
    /// A point (m).
    Point([f64; 2]),
}

/// Snapshots of the laser experiment's map while it is built, taken every `stride` steps and
/// at the last step by [`MapGrowth::record`] from the progress callback.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MapGrowth {
    /// Steps between snapshots (≥ 1).
    pub stride: usize,
    /// Number of steps of the run.
    pub steps: usize,
    /// (step, features) of each snapshot.
    pub snapshots: Vec<(usize, Vec<MapFeature>)>,
}

/// Steps between the snapshots of a run of `steps` steps: `⌈steps / 100⌉` (at least 1), so
/// that paths and maps take `O(steps)` space in a recording.
pub fn stride(steps: usize) -> usize {
    steps.div_ceil(100).max(1)
}

impl MapGrowth {
    /// A recorder for a run of `steps` steps (stride [`stride`]).
    pub fn new(steps: usize) -> Self {
        MapGrowth {
            stride: stride(steps),
            steps,
            snapshots: Vec::new(),
        }
    }

    /// Records the map after step `k` if it is a snapshot step (every `stride` steps and the
    /// last).
    pub fn record(&mut self, k: usize, map: &SpMap) {
        if !(k.is_multiple_of(self.stride) || k + 1 == self.steps) {
            return;
        }
        let features = map
            .features()
            .iter()
            .map(|f| match (f.kind, f.extent) {
                (EntityKind::Edge, Some(e)) => {
                    let a = f.loc.compose(&Location::new(e.start, 0.0, 0.0));
                    let b = f.loc.compose(&Location::new(e.end, 0.0, 0.0));
                    MapFeature::Segment([a.x, a.y], [b.x, b.y])
                }
                _ => MapFeature::Point([f.loc.x, f.loc.y]),
            })
            .collect();
        self.snapshots.push((k, features));
    }
}

/// Checks an `--mcap FILE` option before a run: the export is built in, the path is not a
/// directory.
///
/// # Errors
/// [`CliError::Input`] naming the option.
pub fn check_mcap_target(path: &Path) -> Result<(), CliError> {
    if !cfg!(feature = "mcap-export") {
        return Err(CliError::Input(format!(
            "--mcap {}: this cps is built without the `mcap-export` feature",
            path.display()
        )));
    }
    if path.is_dir() {
        return Err(CliError::Input(format!(
            "--mcap {}: is a directory, expected a file name",
            path.display()
        )));
    }
    Ok(())
}

/// Writes the run as an MCAP recording ([`mcap::write_mcap`]) and prints what it wrote and
/// how long it took against the run's wall time `run_seconds`.
///
/// # Errors
/// [`CliError::Failure`] when the file cannot be written; [`CliError::Input`] without the
/// `mcap-export` feature.
pub fn export_run(
    path: &Path,
    ds: &Dataset,
    laser: Option<(&LaserEkfResult, &MapGrowth)>,
    monocular: Option<&MonocularEifResult>,
    run_seconds: f64,
) -> Result<(), CliError> {
    #[cfg(feature = "mcap-export")]
    {
        let t = std::time::Instant::now();
        let s = mcap::write_mcap(path, ds, laser, monocular)
            .map_err(|e| CliError::Failure(crate::cli::one_line(&e)))?;
        let secs = t.elapsed().as_secs_f64();
        println!(
            "recording {}: {} messages on {} topics, {} bytes, in {secs:.3} s ({:.1} % of the run's {run_seconds:.2} s)",
            path.display(),
            s.messages.values().sum::<usize>(),
            s.messages.len(),
            s.bytes,
            if run_seconds > 0.0 {
                100.0 * secs / run_seconds
            } else {
                0.0
            }
        );
        Ok(())
    }
    #[cfg(not(feature = "mcap-export"))]
    {
        let _ = (ds, laser, monocular, run_seconds);
        check_mcap_target(path)
    }
}
