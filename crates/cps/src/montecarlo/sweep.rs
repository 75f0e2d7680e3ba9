//! Sweeps: the study over a grid of option values (`--sweep laser.alpha=0.001,0.01 --sweep
//! monocular.bearing_sigma_floor=…`), and its table and figure.
//!
//! The grid is the Cartesian product of the axes, the first axis varying slowest; each
//! point is one [`super::Configuration`] run on the same seeds, so the configurations are
//! compared on the same simulated data (common random numbers: differences between them
//! are not blurred by different noise draws). A sweep is sharded like a single study: its
//! items are (configuration, run) pairs.
//!
//! Per configuration the table gives, for each experiment, the ANEES with its 95 % χ²
//! interval, the ANIS per dof, the RMS position error over all runs and steps, and the
//! number of diverged and failed runs; the full report of each configuration is written
//! beside it (`config-NN/montecarlo.{json,md,svg,png}`).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::study::StudySpec;
use super::{DIVERGED_RMS, ExperimentConsistency, MonteCarloReport};
use crate::io::{OutputError, write_atomic, write_json};
use crate::plot::{Panel, PanelsFigure, Rgb, Series, render_panels};

/// One axis of a sweep: an option and its values.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SweepAxis {
    /// `EXPERIMENT.NAME` (nested with dots), as for `--set`.
    pub name: String,
    /// The values, as they would follow `NAME=` in `--set`.
    pub values: Vec<String>,
}

/// Why a `--sweep` argument is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SweepError {
    /// Not `NAME=V1,V2,…`.
    #[error("--sweep {0}: expected EXPERIMENT.NAME=V1,V2,… with at least one value")]
    Syntax(String),
    /// The same option on two axes.
    #[error("--sweep: {0} is swept twice")]
    Twice(String),
    /// More configurations than the study allows.
    #[error("--sweep: {0} configurations (at most {max})", max = MAX_CONFIGURATIONS)]
    TooMany(usize),
}

/// The largest grid accepted (a typing error, not a study, beyond this).
pub const MAX_CONFIGURATIONS: usize = 10_000;

impl std::str::FromStr for SweepAxis {
    type Err = SweepError;
    fn from_str(s: &str) -> Result<Self, SweepError> {
        let bad = || SweepError::Syntax(s.into());
        let (name, values) = s.split_once('=').ok_or_else(bad)?;
        let name = name.trim();
        if name.is_empty() || !name.contains('.') {
            return Err(bad());
        }
        let values = split_values(values);
        if values.is_empty() || values.iter().any(String::is_empty) {
            return Err(bad());
        }
        Ok(SweepAxis {
            name: name.into(),
            values,
        })
    }
}

/// Splits `a,b,[c,d],"e,f"` at the commas outside brackets, braces and quotes.
fn split_values(s: &str) -> Vec<String> {
    let (mut out, mut cur, mut depth, mut quoted) = (Vec::new(), String::new(), 0i32, false);
    let mut prev = '\0';
    for ch in s.chars() {
        match ch {
            '"' if prev != '\\' => quoted = !quoted,
            '[' | '{' if !quoted => depth += 1,
            ']' | '}' if !quoted => depth -= 1,
            ',' if !quoted && depth == 0 => {
                out.push(cur.trim().to_string());
                cur.clear();
                prev = ch;
                continue;
            }
            _ => {}
        }
        cur.push(ch);
        prev = ch;
    }
    if !cur.trim().is_empty() || !out.is_empty() {
        out.push(cur.trim().to_string());
    }
    out
}

/// The grid's points: for each, the `NAME=VALUE` settings in axis order (first axis slowest).
///
/// # Errors
/// [`SweepError`] for an option swept twice or a grid larger than [`MAX_CONFIGURATIONS`].
pub fn grid(axes: &[SweepAxis]) -> Result<Vec<Vec<String>>, SweepError> {
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.name == a.name) {
            return Err(SweepError::Twice(a.name.clone()));
        }
    }
    let n = axes
        .iter()
        .try_fold(1usize, |n, a| n.checked_mul(a.values.len()))
        .unwrap_or(usize::MAX);
    if n > MAX_CONFIGURATIONS {
        return Err(SweepError::TooMany(n));
    }
    let mut points: Vec<Vec<String>> = vec![Vec::new()];
    for a in axes {
        points = points
            .into_iter()
            .flat_map(|p| {
                a.values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push(format!("{}={v}", a.name));
                    q
                })
            })
            .collect();
    }
    Ok(points)
}

/// One experiment in one configuration of the sweep's table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepCell {
    /// Runs that finished.
    pub runs: usize,
    /// ANEES (3 dof) over all runs and steps.
    pub anees: f64,
    /// Its 95 % χ² interval.
    pub anees_bounds: (f64, f64),
    /// ANIS per degree of freedom.
    pub anis: f64,
    /// RMS position error over all runs and steps (m): `√(mean over runs of RMS²)` (every
    /// run has the scenario's steps).
    pub rms_position: f64,
    /// Runs with RMS position error above [`DIVERGED_RMS`].
    pub runs_diverged: usize,
    /// Runs on which the experiment stopped with an error.
    pub runs_failed: usize,
}

impl SweepCell {
    fn of(c: &ExperimentConsistency) -> Self {
        let v: Vec<f64> = c
            .run_rms_position
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .collect();
        let rms = if v.is_empty() {
            f64::NAN
        } else {
            (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
        };
        Self {
            runs: c.runs,
            anees: c.anees,
            anees_bounds: c.anees_bounds,
            anis: c.anis,
            rms_position: rms,
            runs_diverged: c.runs_diverged,
            runs_failed: c.failed_runs.len(),
        }
    }
}

/// One configuration's row of the sweep's table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepRow {
    /// Configuration number (1-based, as in `config-NN`).
    pub configuration: usize,
    /// Its settings.
    pub settings: Vec<String>,
    /// The laser EKF (`None`: no run of this configuration merged).
    pub laser_ekf: Option<SweepCell>,
    /// The monocular EIF (`None` laser-only, or no run merged).
    pub monocular_eif: Option<SweepCell>,
}

/// The sweep's table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepTable {
    /// The scenario's name.
    pub scenario: String,
    /// Runs per configuration.
    pub runs: usize,
    /// First seed (every configuration runs the same seeds).
    pub first_seed: u64,
    /// Whether only some shards were merged.
    pub partial: bool,
    /// One row per configuration.
    pub rows: Vec<SweepRow>,
}

/// The table of a sweep's reports (by configuration index).
pub fn table(
    study: &StudySpec,
    scenario: &str,
    reports: &BTreeMap<usize, MonteCarloReport>,
) -> SweepTable {
    let rows = study
        .configurations
        .iter()
        .enumerate()
        .map(|(c, cfg)| {
            let r = reports.get(&c);
            SweepRow {
                configuration: c + 1,
                settings: cfg.settings.clone(),
                laser_ekf: r.map(|r| SweepCell::of(&r.laser_ekf)),
                monocular_eif: r.and_then(|r| r.monocular_eif.as_ref().map(SweepCell::of)),
            }
        })
        .collect();
    SweepTable {
        scenario: scenario.into(),
        runs: study.runs,
        first_seed: study.first_seed,
        partial: reports.values().any(|r| r.partial.is_some()),
        rows,
    }
}

/// The table as Markdown.
pub fn markdown(t: &SweepTable) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "## Monte Carlo sweep{}\n\n{} configurations × {} runs of `{}` (seeds {}…{}, the same in every configuration).{}\n",
        if t.partial { " (PARTIAL)" } else { "" },
        t.rows.len(),
        t.runs,
        t.scenario,
        t.first_seed,
        t.first_seed.wrapping_add((t.runs as u64).saturating_sub(1)),
        if t.partial {
            " **Partial result**: only some shards merged; see each configuration's report for its runs."
        } else {
            ""
        }
    );
    let _ = writeln!(
        s,
        "| # | settings | experiment | runs | ANEES | 95% bounds | ANIS per dof | RMS position (m) | diverged (RMS > {:.0} cm) | failed |\n|---|---|---|---|---|---|---|---|---|---|",
        100.0 * DIVERGED_RMS
    );
    for r in &t.rows {
        let settings = if r.settings.is_empty() {
            "defaults".to_string()
        } else {
            r.settings
                .iter()
                .map(|x| format!("`{x}`"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let cells = [
            ("laser_ekf", &r.laser_ekf),
            ("monocular_eif", &r.monocular_eif),
        ];
        for (name, c) in cells {
            match c {
                Some(c) => {
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {} | {:.3} | [{:.3}, {:.3}] | {:.3} | {:.4} | {} | {} |",
                        r.configuration,
                        settings,
                        name,
                        c.runs,
                        c.anees,
                        c.anees_bounds.0,
                        c.anees_bounds.1,
                        c.anis,
                        c.rms_position,
                        c.runs_diverged,
                        c.runs_failed
                    );
                }
                None if name == "laser_ekf" => {
                    let _ = writeln!(
                        s,
                        "| {} | {} | – | no run merged | | | | | | |",
                        r.configuration, settings
                    );
                }
                None => {}
            }
        }
    }
    s
}

/// The figure: ANEES (with its band), ANIS per dof, RMS position error and diverged runs
/// against the configuration number, one line per experiment.
pub fn figure(t: &SweepTable) -> PanelsFigure {
    let grey = Rgb(120, 120, 120);
    let colors = [Rgb(31, 119, 180), Rgb(214, 39, 40)];
    let pick = |f: &dyn Fn(&SweepCell) -> f64, mono: bool| -> Vec<(f64, f64)> {
        t.rows
            .iter()
            .filter_map(|r| {
                let c = if mono { &r.monocular_eif } else { &r.laser_ekf };
                c.as_ref()
                    .map(|c| (r.configuration as f64, f(c)))
                    .filter(|p| p.1.is_finite())
            })
            .collect()
    };
    let has_mono = t.rows.iter().any(|r| r.monocular_eif.is_some());
    let experiments: Vec<(&str, bool, Rgb)> = std::iter::once(("laser_ekf", false, colors[0]))
        .chain(has_mono.then_some(("monocular_eif", true, colors[1])))
        .collect();
    let panel = |y_label: &str, f: &dyn Fn(&SweepCell) -> f64, band: bool| {
        let mut series = Vec::new();
        for &(name, mono, color) in &experiments {
            series.push(Series {
                label: name.into(),
                points: pick(f, mono),
                color,
                thin: false,
            });
            if band {
                for (k, lo) in [(1, false), (0, true)] {
                    series.push(Series {
                        label: if lo {
                            String::new()
                        } else {
                            format!("{name}: 95% chi2 bounds")
                        },
                        points: pick(
                            &|c| {
                                if k == 0 {
                                    c.anees_bounds.0
                                } else {
                                    c.anees_bounds.1
                                }
                            },
                            mono,
                        ),
                        color: grey,
                        thin: true,
                    });
                }
            }
        }
        Panel {
            y_label: y_label.into(),
            series,
        }
    };
    PanelsFigure {
        title: format!(
            "Monte Carlo sweep, {} configurations x {} runs of {}{}",
            t.rows.len(),
            t.runs,
            t.scenario,
            if t.partial { " (PARTIAL)" } else { "" }
        ),
        x_label: "configuration (see sweep.md)".into(),
        panels: vec![
            panel("ANEES", &|c| c.anees, true),
            panel("ANIS per dof", &|c| c.anis, false),
            panel("RMS position (m)", &|c| c.rms_position, false),
            panel("diverged runs", &|c| c.runs_diverged as f64, false),
        ],
        size: (1000, 1400),
    }
}

/// Writes `sweep.json`, `sweep.md`, `sweep.{svg,png}` and each configuration's report in
/// `config-NN/` into `out`.
///
/// # Errors
/// [`OutputError`] naming the file.
pub fn write(
    out: &Path,
    t: &SweepTable,
    reports: &BTreeMap<usize, MonteCarloReport>,
) -> Result<(), OutputError> {
    let w = t.rows.len().to_string().len().max(2);
    for (c, r) in reports {
        super::write(&out.join(format!("config-{:0w$}", c + 1)), r)?;
    }
    write_json(&out.join("sweep.json"), t)?;
    write_atomic(&out.join("sweep.md"), markdown(t).as_bytes())?;
    render_panels(&out.join("sweep"), &figure(t))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn axes_parse_and_grid_is_the_product() {
        let a: SweepAxis = "laser.alpha=0.001, 0.01".parse().unwrap();
        assert_eq!(a.values, vec!["0.001", "0.01"]);
        let b: SweepAxis = "monocular.x=[1,2],{\"a\":1,\"b\":2},\"p,q\""
            .parse()
            .unwrap();
        assert_eq!(b.values, vec!["[1,2]", "{\"a\":1,\"b\":2}", "\"p,q\""]);
        let g = grid(&[a.clone(), b]).unwrap();
        assert_eq!(g.len(), 6);
        assert_eq!(g[0], vec!["laser.alpha=0.001", "monocular.x=[1,2]"]);
        assert_eq!(g[5], vec!["laser.alpha=0.01", "monocular.x=\"p,q\""]);
        assert!(matches!(grid(&[a.clone(), a]), Err(SweepError::Twice(_))));
        for bad in ["laser.alpha", "alpha=1", "laser.alpha=", "laser.alpha=1,,2"] {
            assert!(bad.parse::<SweepAxis>().is_err(), "{bad}");
        }
        let big = SweepAxis {
            name: "laser.a".into(),
            values: (0..101).map(|i| i.to_string()).collect(),
        };
        let big2 = SweepAxis {
            name: "laser.b".into(),
            ..big.clone()
        };
        assert!(matches!(
            grid(&[big, big2]),
            Err(SweepError::TooMany(10201))
        ));
    }
}
