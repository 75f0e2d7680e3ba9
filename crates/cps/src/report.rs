//! The report of a run: `report.json` (everything, machine-readable), `report.md` (tables
//! and figures), the trajectories in the TUM format, and the paper's figures as SVG and PNG.
//! Every file is written atomically.

use std::path::Path;

use cps_dataset::Dataset;
use cps_spmodel::Location;
use serde::{Deserialize, Serialize};

use crate::eval::{StepEstimate, TrajectoryEvaluation, evaluate};
use crate::experiments::laser_ekf::{LaserEkfResult, MapSegmentError, map_errors};
use crate::experiments::monocular_eif::MonocularEifResult;
use crate::io::{OutputError, write_atomic, write_json, write_tum};
use crate::plot::{Layer, MapFigure, Marker, Rgb, error_figure, render_map, render_panels};

/// Summary of the laser map against the true walls.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MapSummary {
    /// Number of map segments.
    pub segments: usize,
    /// Segments matched to a true wall.
    pub matched: usize,
    /// Largest endpoint distance from the matched wall (m).
    pub max_distance: f64,
    /// RMS endpoint distance (m).
    pub rms_distance: f64,
    /// Largest angle to the matched wall (rad).
    pub max_angle: f64,
    /// Segments within 3 cm and 1° of their wall.
    pub within_3cm_1deg: usize,
    /// Per-segment errors.
    pub per_segment: Vec<MapSegmentError>,
}

/// The monocular experiment's part of the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MonocularReport {
    /// The run.
    pub result: MonocularEifResult,
    /// Its evaluation (None without ground truth).
    pub evaluation: Option<TrajectoryEvaluation>,
    /// Pairings fused over the run.
    pub pairings: usize,
    /// Pairings whose residual at the true location exceeds 3σ.
    pub suspect_pairings: usize,
    /// Wall-clock time of the experiment (s). Not written to `report.json`, which must be
    /// byte-identical for the same inputs whatever the machine or thread count.
    #[serde(skip)]
    pub seconds: f64,
}

/// The laser experiment's part of the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LaserReport {
    /// The run.
    pub result: LaserEkfResult,
    /// Its evaluation (None without ground truth).
    pub evaluation: Option<TrajectoryEvaluation>,
    /// The built map against the true walls (None if the dataset has no walls).
    pub map: Option<MapSummary>,
    /// Wall-clock time of the experiment (s). Not written to `report.json`, which must be
    /// byte-identical for the same inputs whatever the machine or thread count.
    #[serde(skip)]
    pub seconds: f64,
}

/// One row of the comparison of association strategies.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ComparisonRow {
    /// `monocular EIF` or `laser EKF`.
    pub experiment: String,
    /// The strategy.
    pub association: String,
    /// RMS position error (m).
    pub rms_position: f64,
    /// RMS heading error (rad).
    pub rms_heading: f64,
    /// Share of steps inside 2σ (x, y, φ).
    pub inside_2sigma: [f64; 3],
    /// Mean NEES.
    pub mean_nees: f64,
    /// Pairings fused.
    pub pairings: usize,
    /// Pairings judged wrong against the ground truth (monocular: residual > 3σ at the true
    /// location); `None` where not scored.
    pub suspect: Option<usize>,
    /// Why the strategy produced no estimate (the run stopped with an error); the numbers
    /// are then zero and meaningless.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

impl ComparisonRow {
    /// The row of a monocular run.
    pub fn monocular(m: &MonocularReport) -> Option<Self> {
        let e = m.evaluation.as_ref()?;
        Some(Self {
            experiment: "monocular EIF".into(),
            association: m.result.association.to_string(),
            rms_position: e.estimate.rms_position,
            rms_heading: e.estimate.rms_heading,
            inside_2sigma: e.inside_2sigma,
            mean_nees: e.mean_nees,
            pairings: m.pairings,
            suspect: Some(m.suspect_pairings),
            failed: None,
        })
    }

    /// The row of a strategy whose run failed, with the reason.
    pub fn failed(
        experiment: &str,
        association: crate::experiments::Association,
        reason: String,
    ) -> Self {
        Self {
            experiment: experiment.into(),
            association: association.to_string(),
            rms_position: 0.0,
            rms_heading: 0.0,
            inside_2sigma: [0.0; 3],
            mean_nees: 0.0,
            pairings: 0,
            suspect: None,
            failed: Some(reason),
        }
    }

    /// The row of a laser run.
    pub fn laser(l: &LaserReport) -> Option<Self> {
        let e = l.evaluation.as_ref()?;
        Some(Self {
            experiment: "laser EKF".into(),
            association: l.result.association.to_string(),
            rms_position: e.estimate.rms_position,
            rms_heading: e.estimate.rms_heading,
            inside_2sigma: e.inside_2sigma,
            mean_nees: e.mean_nees,
            pairings: l.result.steps.iter().map(|s| s.paired).sum(),
            suspect: None,
            failed: None,
        })
    }
}

/// A whole report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    /// The program's version.
    pub version: String,
    /// The dataset's name.
    pub dataset: String,
    /// Number of steps.
    pub steps: usize,
    /// The monocular EIF experiment.
    pub monocular: Option<MonocularReport>,
    /// The laser EKF experiment.
    pub laser: Option<LaserReport>,
    /// The experiments rerun with the other association strategies (run-all).
    #[serde(default)]
    pub comparison: Vec<ComparisonRow>,
}

impl MonocularReport {
    /// Builds the report part of a monocular run.
    pub fn new(result: MonocularEifResult, seconds: f64) -> Self {
        let evaluation = evaluate(&result.estimates);
        let pairings = result.steps.iter().map(|s| s.paired).sum();
        let suspect_pairings = result.steps.iter().map(|s| s.suspect).sum();
        Self {
            result,
            evaluation,
            pairings,
            suspect_pairings,
            seconds,
        }
    }
}

impl LaserReport {
    /// Builds the report part of a laser run, scoring the map against the dataset's walls.
    pub fn new(result: LaserEkfResult, ds: &Dataset, seconds: f64) -> Self {
        let evaluation = if absolute_truth(ds) {
            evaluate(&result.estimates)
        } else {
            None
        };
        let map = (!ds.map.walls.is_empty()).then(|| {
            let per_segment = map_errors(&result.map, &ds.map.walls);
            let matched: Vec<&MapSegmentError> =
                per_segment.iter().filter(|e| e.wall.is_some()).collect();
            let n = matched.len().max(1) as f64;
            MapSummary {
                segments: per_segment.len(),
                matched: matched.len(),
                max_distance: matched.iter().map(|e| e.distance).fold(0.0, f64::max),
                rms_distance: (matched.iter().map(|e| e.distance * e.distance).sum::<f64>() / n)
                    .sqrt(),
                max_angle: matched.iter().map(|e| e.angle).fold(0.0, f64::max),
                within_3cm_1deg: matched
                    .iter()
                    .filter(|e| e.distance <= 0.03 && e.angle <= 1f64.to_radians())
                    .count(),
                per_segment,
            }
        });
        Self {
            result,
            evaluation,
            map,
            seconds,
        }
    }
}

/// True if the dataset's true locations share the estimate's frame: the run starts from the
/// true location of step 0. A real log whose reference poses live in another frame (a
/// CARMEN log's corrected map frame) is scored by relative errors and ATE after alignment
/// instead (`crate::realdata`).
pub fn absolute_truth(ds: &Dataset) -> bool {
    ds.trajectory.first().is_some_and(|s| s.truth.is_some())
}

fn walls_layer(ds: &Dataset, color: Rgb, label: &str) -> Layer {
    Layer::Segments {
        segments: ds
            .map
            .walls
            .iter()
            .map(|w| [(w.start[0], w.start[1]), (w.end[0], w.end[1])])
            .collect(),
        color,
        width: 1,
        label: Some(label.into()),
    }
}

fn edges_layer(ds: &Dataset) -> Layer {
    Layer::Points {
        points: ds
            .map
            .vertical_edges
            .iter()
            .map(|v| (v.position[0], v.position[1]))
            .collect(),
        color: Rgb::BLACK,
        size: 3,
        marker: Marker::Square,
        label: Some("map vertical edges".into()),
    }
}

fn path(points: impl Iterator<Item = Location>) -> Vec<(f64, f64)> {
    points.map(|l| (l.x, l.y)).collect()
}

/// Timed poses.
type Poses = Vec<(f64, Location)>;

fn trajectories(estimates: &[StepEstimate]) -> (Poses, Poses, Poses) {
    let est = estimates.iter().map(|s| (s.time, s.estimate)).collect();
    let odo = estimates.iter().map(|s| (s.time, s.odometry)).collect();
    let tru = estimates
        .iter()
        .filter_map(|s| s.truth.map(|t| (s.time, t)))
        .collect();
    (est, odo, tru)
}

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

fn eval_rows(md: &mut String, name: &str, e: &TrajectoryEvaluation) {
    md.push_str(&format!(
        "| {name} | {:.3} | {:.2} | {:.3} | {:.3} | {} / {} / {} | {:.2} [{:.2}, {:.2}] |\n",
        e.estimate.rms_position,
        e.estimate.rms_heading.to_degrees(),
        e.estimate.max_position,
        e.estimate.final_position,
        pct(e.inside_2sigma[0]),
        pct(e.inside_2sigma[1]),
        pct(e.inside_2sigma[2]),
        e.mean_nees,
        e.nees_bounds.0,
        e.nees_bounds.1
    ));
    md.push_str(&format!(
        "| odometry alone | {:.3} | {:.2} | {:.3} | {:.3} | – | – |\n",
        e.odometry.rms_position,
        e.odometry.rms_heading.to_degrees(),
        e.odometry.max_position,
        e.odometry.final_position
    ));
}

/// Writes the whole report into `out`.
///
/// # Errors
/// [`OutputError`] naming the file that could not be written.
pub fn write_report(out: &Path, ds: &Dataset, report: &Report) -> Result<(), OutputError> {
    write_json(&out.join("report.json"), report)?;
    let mut md = String::new();
    md.push_str(&format!(
        "# CPS report — dataset `{}` ({} steps)\n\n",
        report.dataset, report.steps
    ));
    md.push_str("| experiment | RMS position (m) | RMS heading (°) | max position (m) | final position (m) | inside 2σ x / y / φ | mean NEES [95 % bounds] |\n");
    md.push_str("|---|---|---|---|---|---|---|\n");
    if let Some(m) = &report.monocular
        && let Some(e) = &m.evaluation
    {
        eval_rows(
            &mut md,
            &format!("monocular EIF ({})", m.result.association),
            e,
        );
    }
    if let Some(l) = &report.laser
        && let Some(e) = &l.evaluation
    {
        eval_rows(&mut md, &format!("laser EKF ({})", l.result.association), e);
    }
    md.push('\n');
    if !report.comparison.is_empty() {
        md.push_str("Association strategies compared on the same data:\n\n| experiment | association | RMS position (m) | RMS heading (°) | inside 2σ x / y / φ | mean NEES | pairings | wrong pairings (> 3σ at the truth) |\n|---|---|---|---|---|---|---|---|\n");
        for r in &report.comparison {
            if let Some(why) = &r.failed {
                md.push_str(&format!(
                    "| {} | {} | failed: {} | | | | | |\n",
                    r.experiment,
                    r.association,
                    why.replace('|', "/")
                ));
                continue;
            }
            md.push_str(&format!(
                "| {} | {} | {:.3} | {:.2} | {} / {} / {} | {:.2} | {} | {} |\n",
                r.experiment,
                r.association,
                r.rms_position,
                r.rms_heading.to_degrees(),
                pct(r.inside_2sigma[0]),
                pct(r.inside_2sigma[1]),
                pct(r.inside_2sigma[2]),
                r.mean_nees,
                r.pairings,
                r.suspect.map_or("–".into(), |v| v.to_string())
            ));
        }
        md.push('\n');
    }

    // Fig. 3: the map with the odometric and true trajectories.
    let any = report
        .laser
        .as_ref()
        .map(|l| l.result.estimates.as_slice())
        .or(report
            .monocular
            .as_ref()
            .map(|m| m.result.estimates.as_slice()));
    if let Some(est) = any {
        let (_, odo, tru) = trajectories(est);
        let fig = MapFigure {
            title: "Map, odometric and true trajectories (paper Fig. 3)".into(),
            layers: vec![
                walls_layer(ds, Rgb::GREY, "walls"),
                edges_layer(ds),
                Layer::Polyline {
                    points: path(tru.iter().map(|p| p.1)),
                    color: Rgb::GREEN,
                    width: 2,
                    label: Some("true".into()),
                },
                Layer::Polyline {
                    points: path(odo.iter().map(|p| p.1)),
                    color: Rgb::RED,
                    width: 2,
                    label: Some("odometry".into()),
                },
            ],
            size: (900, 800),
        };
        render_map(&out.join("fig3_map_trajectories"), &fig)?;
        md.push_str("![Fig. 3](fig3_map_trajectories.png)\n\n");
        write_tum(&out.join("trajectory_true.tum"), &tru)?;
        write_tum(&out.join("trajectory_odometry.tum"), &odo)?;
    }

    if let Some(m) = &report.monocular {
        let (est, _, tru) = trajectories(&m.result.estimates);
        write_tum(&out.join("trajectory_monocular_eif.tum"), &est)?;
        md.push_str(&format!(
            "## Monocular EIF\n\nCamera `{}`, association {}: {} pairings fused, {} suspect (residual > 3σ at the true location), {:.2} s.\n\n",
            m.result.camera, m.result.association, m.pairings, m.suspect_pairings, m.seconds
        ));
        // Fig. 6: observed edges before and after fusion.
        // The step whose fusion moved the estimate most (the most visible correction).
        let moved = |s: &crate::experiments::monocular_eif::MonocularStep| {
            if s.paired == 0 {
                0.0
            } else {
                s.predicted.distance(&s.estimate)
            }
        };
        if let Some(s) = m
            .result
            .steps
            .iter()
            .max_by(|a, b| moved(a).total_cmp(&moved(b)))
        {
            let ray_layer = |x_wr: Location, color: Rgb, label: &str| {
                let segs = s
                    .rays
                    .iter()
                    .map(|r| {
                        let e = x_wr.compose(&Location::new(s.x_rc.x, s.x_rc.y, r.bearing));
                        let far = e.transform_point(&nalgebra::Vector2::new(8.0, 0.0));
                        [(e.x, e.y), (far.x, far.y)]
                    })
                    .collect();
                Layer::Segments {
                    segments: segs,
                    color,
                    width: 1,
                    label: Some(label.into()),
                }
            };
            let fig = MapFigure {
                title: format!(
                    "Observed vertical edges at step {} before and after fusion (paper Fig. 6)",
                    s.step
                ),
                layers: vec![
                    walls_layer(ds, Rgb::GREY, "walls"),
                    edges_layer(ds),
                    ray_layer(s.predicted, Rgb::ORANGE, "rays before fusion"),
                    ray_layer(s.estimate, Rgb::BLUE, "rays after fusion"),
                ],
                size: (900, 800),
            };
            render_map(&out.join("fig6_edges_fusion"), &fig)?;
            md.push_str("![Fig. 6](fig6_edges_fusion.png)\n\n");
        }
        // Fig. 7: the EIF trajectory with its uncertainty ellipses ×3.
        let ellipses = m
            .result
            .estimates
            .iter()
            .step_by((m.result.estimates.len() / 25).max(1))
            .map(|s| {
                (
                    (s.estimate.x, s.estimate.y),
                    [
                        [s.cov[(0, 0)], s.cov[(0, 1)]],
                        [s.cov[(1, 0)], s.cov[(1, 1)]],
                    ],
                )
            })
            .collect();
        let fig = MapFigure {
            title: "Monocular EIF trajectory, 2σ ellipses magnified ×3 (paper Fig. 7)".into(),
            layers: vec![
                walls_layer(ds, Rgb::GREY, "walls"),
                edges_layer(ds),
                Layer::Polyline {
                    points: path(tru.iter().map(|p| p.1)),
                    color: Rgb::GREEN,
                    width: 1,
                    label: Some("true".into()),
                },
                Layer::Polyline {
                    points: path(est.iter().map(|p| p.1)),
                    color: Rgb::BLUE,
                    width: 2,
                    label: Some("EIF estimate".into()),
                },
                Layer::Ellipses {
                    ellipses,
                    scale: 6.0,
                    color: Rgb::RED,
                    label: Some("2σ × 3".into()),
                },
            ],
            size: (900, 800),
        };
        render_map(&out.join("fig7_eif_trajectory"), &fig)?;
        md.push_str("![Fig. 7](fig7_eif_trajectory.png)\n\n");
        if let Some(e) = &m.evaluation {
            render_panels(
                &out.join("fig9_errors_monocular"),
                &error_figure("Monocular EIF: errors and ±2σ bounds (paper Fig. 9)", e),
            )?;
            md.push_str("![Fig. 9, monocular](fig9_errors_monocular.png)\n\n");
        }
    }

    if let Some(l) = &report.laser {
        let (est, _, tru) = trajectories(&l.result.estimates);
        write_tum(&out.join("trajectory_laser_ekf.tum"), &est)?;
        md.push_str(&format!(
            "## Laser EKF (SPmap)\n\nAssociation {}: {} map segments at the end, {:.2} s.\n\n",
            l.result.association,
            l.result.map.len(),
            l.seconds
        ));
        if let Some(ms) = &l.map {
            md.push_str(&format!(
                "Map against the true walls: {} of {} segments matched; endpoint distance RMS {:.1} mm, max {:.1} mm; max angle {:.2}°; {} within 3 cm and 1°.\n\n",
                ms.matched,
                ms.segments,
                1000.0 * ms.rms_distance,
                1000.0 * ms.max_distance,
                ms.max_angle.to_degrees(),
                ms.within_3cm_1deg
            ));
        }
        let fig = MapFigure {
            title: "Laser map built by the SPmap with the estimated trajectory (paper Fig. 8)"
                .into(),
            layers: vec![
                walls_layer(ds, Rgb(210, 210, 210), "true walls"),
                Layer::Segments {
                    segments: l
                        .result
                        .map
                        .iter()
                        .map(|s| {
                            let (a, b) = s.endpoints();
                            [(a.x, a.y), (b.x, b.y)]
                        })
                        .collect(),
                    color: Rgb::BLACK,
                    width: 2,
                    label: Some("map segments".into()),
                },
                Layer::Polyline {
                    points: path(tru.iter().map(|p| p.1)),
                    color: Rgb::GREEN,
                    width: 1,
                    label: Some("true".into()),
                },
                Layer::Polyline {
                    points: path(est.iter().map(|p| p.1)),
                    color: Rgb::BLUE,
                    width: 2,
                    label: Some("EKF estimate".into()),
                },
            ],
            size: (900, 800),
        };
        render_map(&out.join("fig8_laser_map"), &fig)?;
        md.push_str("![Fig. 8](fig8_laser_map.png)\n\n");
        if let Some(e) = &l.evaluation {
            render_panels(
                &out.join("fig9_errors_laser"),
                &error_figure("Laser EKF: errors and ±2σ bounds (paper Fig. 9)", e),
            )?;
            md.push_str("![Fig. 9, laser](fig9_errors_laser.png)\n\n");
        }
    }
    write_atomic(&out.join("report.md"), md.as_bytes())
}
