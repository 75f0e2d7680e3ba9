//! The laser experiment on a real log (issue 11, part 1): the SPmap trajectory scored against
//! the log's reference poses with the Kümmerle et al. 2009 relative-pose metric and as ATE
//! after rigid alignment ([`crate::scoring`]), next to the raw odometry's figures; the built
//! map drawn over the scan points; a Markdown section with the table.
//!
//! Entry point: [`laser_realdata_report`], called after
//! [`crate::experiments::laser_ekf::run`] on a dataset imported with
//! `cps_dataset::import_carmen` (steps carry `truth` only at the reference scans).

use std::path::Path;

use cps_dataset::Dataset;
use cps_spmodel::Location;
use serde::{Deserialize, Serialize};

use crate::experiments::laser_ekf::{LaserEkfResult, scan_of};
use crate::io::{OutputError, write_atomic, write_json};
use crate::plot::{Layer, MapFigure, Marker, Rgb, render_map};
use crate::scoring::{
    AteSummary, MIT_CSAIL_BAD_WINDOWS, PairError, RelativeSummary, ate_by, in_windows,
    relative_errors_by, summarize,
};

/// The goals of issue 11 for the MIT CSAIL log: mean relative error ≤ 0.030 m and ≤ 0.6°,
/// the whole log in under 20 s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RealDataGoals {
    /// Largest acceptable mean translational relative error (m).
    pub mean_translation: f64,
    /// Largest acceptable mean rotational relative error (rad).
    pub mean_rotation: f64,
    /// Largest acceptable run time (s).
    pub seconds: f64,
}

impl Default for RealDataGoals {
    fn default() -> Self {
        Self {
            mean_translation: 0.030,
            mean_rotation: 0.6f64.to_radians(),
            seconds: 20.0,
        }
    }
}

/// The scores of one real-data laser run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RealDataLaserSummary {
    /// The dataset's name.
    pub dataset: String,
    /// Steps (scans) run.
    pub steps: usize,
    /// Steps with a reference pose.
    pub reference_steps: usize,
    /// Step windows whose reference pairs are known to be wrong (excluded in the `*_clean`
    /// figures).
    pub bad_windows: Vec<(usize, usize)>,
    /// Pairs inside the bad windows.
    pub bad_pairs: Vec<(usize, usize)>,
    /// The estimate's relative-pose errors over all consecutive reference pairs.
    pub relative: RelativeSummary,
    /// The same without the bad pairs.
    pub relative_clean: RelativeSummary,
    /// Raw odometry's relative-pose errors (all pairs).
    pub odometry_relative: RelativeSummary,
    /// Raw odometry's relative-pose errors without the bad pairs.
    pub odometry_relative_clean: RelativeSummary,
    /// The estimate's ATE after rigid alignment.
    pub ate: Option<AteSummary>,
    /// Raw odometry's ATE after rigid alignment.
    pub odometry_ate: Option<AteSummary>,
    /// Map segments at the end.
    pub map_segments: usize,
    /// Pairings fused over the run.
    pub pairings: usize,
    /// Wall-clock time of the experiment (s), as given by the caller.
    pub seconds: f64,
    /// The goals checked.
    pub goals: RealDataGoals,
    /// Whether the clean mean relative errors and the time meet the goals.
    pub goals_met: bool,
}

/// The bad-pair windows of a dataset: those of the MIT CSAIL log for a dataset named
/// `mit-csail*`, none otherwise.
pub fn bad_windows_for(ds: &Dataset) -> Vec<(usize, usize)> {
    if ds.manifest.name.starts_with("mit-csail") {
        MIT_CSAIL_BAD_WINDOWS.to_vec()
    } else {
        Vec::new()
    }
}

/// Scores a laser run on a real log (no files written).
pub fn score_laser_run(
    ds: &Dataset,
    result: &LaserEkfResult,
    seconds: f64,
) -> RealDataLaserSummary {
    let windows = bad_windows_for(ds);
    let est = &result.estimates;
    let rel = relative_errors_by(est, |s| s.estimate);
    let odo = relative_errors_by(est, |s| s.odometry);
    let goals = RealDataGoals::default();
    let relative_clean = summarize(&rel, &windows);
    let goals_met = relative_clean.mean_translation <= goals.mean_translation
        && relative_clean.mean_rotation <= goals.mean_rotation
        && seconds <= goals.seconds
        && relative_clean.pairs > 0;
    RealDataLaserSummary {
        dataset: ds.manifest.name.clone(),
        steps: est.len(),
        reference_steps: est.iter().filter(|s| s.truth.is_some()).count(),
        bad_pairs: rel
            .iter()
            .filter(|p| in_windows(p, &windows))
            .map(|p| (p.from, p.to))
            .collect(),
        relative: summarize(&rel, &[]),
        relative_clean,
        odometry_relative: summarize(&odo, &[]),
        odometry_relative_clean: summarize(&odo, &windows),
        ate: ate_by(est, |s| s.estimate),
        odometry_ate: ate_by(est, |s| s.odometry),
        map_segments: result.map.len(),
        pairings: result.steps.iter().map(|s| s.paired).sum(),
        seconds,
        goals,
        goals_met,
        bad_windows: windows,
    }
}

/// The Markdown section of a real-data laser run (a heading, the table, the goals).
pub fn markdown(s: &RealDataLaserSummary) -> String {
    let row = |name: &str, r: &RelativeSummary| {
        format!(
            "| {name} | {} | {:.4} ± {:.4} | {:.3} ± {:.3} | {:.3} | {:.2} |\n",
            r.pairs,
            r.mean_translation,
            r.std_translation,
            r.mean_rotation.to_degrees(),
            r.std_rotation.to_degrees(),
            r.max_translation,
            r.max_rotation.to_degrees(),
        )
    };
    let ate = |a: &Option<AteSummary>| {
        a.map_or("—".to_owned(), |a| {
            format!(
                "{:.3} m / {:.2}°",
                a.rms_position,
                a.rms_heading.to_degrees()
            )
        })
    };
    let mut md = format!(
        "## Laser SPmap on a real log: {}\n\n{} scans, {} with a reference pose; {} map \
         segments at the end, {} pairings fused; {:.1} s.\n\n\
         Relative-pose metric (Kümmerle et al. 2009) over consecutive reference pairs, mean ± \
         std:\n\n\
         | trajectory | pairs | translation (m) | rotation (°) | max translation (m) | max rotation (°) |\n\
         |---|---|---|---|---|---|\n",
        s.dataset, s.steps, s.reference_steps, s.map_segments, s.pairings, s.seconds
    );
    md.push_str(&row("SPmap EKF, all pairs", &s.relative));
    if !s.bad_windows.is_empty() {
        md.push_str(&row("SPmap EKF, without the bad pairs", &s.relative_clean));
    }
    md.push_str(&row("raw odometry, all pairs", &s.odometry_relative));
    if !s.bad_windows.is_empty() {
        md.push_str(&row(
            "raw odometry, without the bad pairs",
            &s.odometry_relative_clean,
        ));
    }
    md.push_str(&format!(
        "\nATE after rigid SE(2) alignment (RMS position / heading): SPmap EKF {}, raw \
         odometry {}.\n\n",
        ate(&s.ate),
        ate(&s.odometry_ate)
    ));
    if !s.bad_pairs.is_empty() {
        let pairs: Vec<String> = s
            .bad_pairs
            .iter()
            .map(|(a, b)| format!("{a}–{b}"))
            .collect();
        md.push_str(&format!(
            "Bad pairs (the reference is wrong by 11–20° in three fast turns): {}.\n\n",
            pairs.join(", ")
        ));
    }
    md.push_str(&format!(
        "Goals: mean relative error ≤ {:.3} m and ≤ {:.1}° (without the bad pairs), under \
         {:.0} s: **{}**.\n\n![map](realdata_laser_map.svg)\n",
        s.goals.mean_translation,
        s.goals.mean_rotation.to_degrees(),
        s.goals.seconds,
        if s.goals_met { "met" } else { "missed" }
    ));
    md
}

/// The map figure: scan points (every `scan_stride`-th scan, every `beam_stride`-th beam)
/// placed with the estimated poses, the map segments, the estimated trajectory and the
/// reference poses aligned into the estimate's frame.
pub fn map_figure(
    ds: &Dataset,
    result: &LaserEkfResult,
    scan_stride: usize,
    beam_stride: usize,
) -> MapFigure {
    let mut points = Vec::new();
    let mut buf = Vec::new();
    for s in result.estimates.iter().step_by(scan_stride.max(1)) {
        let Ok(Some(scan)) = scan_of(ds, s.step) else {
            continue;
        };
        if scan.points_into(&mut buf).is_err() {
            continue;
        }
        for p in buf.iter().step_by(beam_stride.max(1)) {
            if p.range > 20.0 {
                continue;
            }
            let w = s.estimate.transform_point(&p.pos);
            points.push((w.x, w.y));
        }
    }
    let mut layers = vec![Layer::Points {
        points,
        color: Rgb::GREY,
        size: 1,
        marker: Marker::Circle,
        label: Some("scan points (at the estimate)".into()),
    }];
    layers.push(Layer::Segments {
        segments: result
            .map
            .iter()
            .map(|s| {
                let (a, b) = s.endpoints();
                [(a.x, a.y), (b.x, b.y)]
            })
            .collect(),
        color: Rgb::BLUE,
        width: 2,
        label: Some("map segments".into()),
    });
    layers.push(Layer::Polyline {
        points: result
            .estimates
            .iter()
            .map(|s| (s.estimate.x, s.estimate.y))
            .collect(),
        color: Rgb::RED,
        width: 1,
        label: Some("SPmap trajectory".into()),
    });
    if let Some(a) = ate_by(&result.estimates, |s| s.estimate) {
        // x_ref ≈ T ⊕ x̂  ⇒  the reference in the estimate's frame is ⊖T ⊕ x_ref.
        let inv: Location = a.alignment.inverse();
        layers.push(Layer::Points {
            points: result
                .estimates
                .iter()
                .filter_map(|s| s.truth)
                .map(|t| {
                    let p = inv.compose(&t);
                    (p.x, p.y)
                })
                .collect(),
            color: Rgb::GREEN,
            size: 2,
            marker: Marker::Cross,
            label: Some("reference poses (aligned)".into()),
        });
    }
    MapFigure {
        title: format!("{}: SPmap over the scan points", ds.manifest.name),
        layers,
        size: (1400, 1200),
    }
}

fn pairs_csv(rel: &[PairError], odo: &[PairError], windows: &[(usize, usize)]) -> String {
    let mut s = String::from(
        "pair,from,to,reference_length_m,translation_m,rotation_rad,odometry_translation_m,odometry_rotation_rad,bad\n",
    );
    for (p, o) in rel.iter().zip(odo) {
        s.push_str(&format!(
            "{},{},{},{:.4},{:.5},{:.6},{:.5},{:.6},{}\n",
            p.pair,
            p.from,
            p.to,
            p.reference_length,
            p.translation,
            p.rotation,
            o.translation,
            o.rotation,
            u8::from(in_windows(p, windows))
        ));
    }
    s
}

/// Scores a laser run on a real log and writes into `out`: `realdata_laser.json` (the
/// summary), `realdata_laser_pairs.csv` (every pair's errors), `realdata_laser_map.svg/.png`
/// (the map over the scan points) and `realdata_laser.md` (the Markdown section).
///
/// # Errors
/// [`OutputError`] naming the file that could not be written.
pub fn laser_realdata_report(
    ds: &Dataset,
    result: &LaserEkfResult,
    seconds: f64,
    out: &Path,
) -> Result<RealDataLaserSummary, OutputError> {
    std::fs::create_dir_all(out).map_err(|source| OutputError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let summary = score_laser_run(ds, result, seconds);
    write_json(&out.join("realdata_laser.json"), &summary)?;
    let rel = relative_errors_by(&result.estimates, |s| s.estimate);
    let odo = relative_errors_by(&result.estimates, |s| s.odometry);
    write_atomic(
        &out.join("realdata_laser_pairs.csv"),
        pairs_csv(&rel, &odo, &summary.bad_windows).as_bytes(),
    )?;
    let stride = (result.estimates.len() / 300).max(1);
    render_map(
        &out.join("realdata_laser_map"),
        &map_figure(ds, result, stride, 2),
    )?;
    write_atomic(
        &out.join("realdata_laser.md"),
        markdown(&summary).as_bytes(),
    )?;
    Ok(summary)
}
