//! `cps segment`: laser scans → wall segments, corners and door frames per scan (JSON).
//!
//! The scans come from a dataset (`--dataset DIR`, its `laser.jsonl` with the manifest's
//! laser geometry) or a CARMEN log (`--carmen FILE`, plain or gzip, FLASER / ROBOTLASER1
//! scans). Each scan is segmented by `cps-laser`'s split-and-merge + weighted least squares
//! ([`cps_laser::Segmenter`], one per rayon worker, each scan turned into its output record
//! at once so that the points are not kept); the result, in the robot frame, goes to
//! `segments.json` (documented in `docs/outputs.md`), compact JSON unless `--pretty`.
//!
//! Readings at or beyond the scanner's maximum range ("no return"), zero or negative are
//! dropped and counted per scan. The maximum range comes from the log (CARMEN `PARAM`
//! lines, ROBOTLASER1's own field) or the dataset's manifest; `--max-range` overrides it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use cps_laser::carmen::{CarmenOptions, read_scans};
use cps_laser::{FeatureKind, Scan, ScanFeatures, SegmentationOptions, Segmenter};
use rayon::prelude::*;
use serde::Serialize;

use super::{check_file, input, input_from, table};
use crate::cli::CliError;

/// Options of `cps segment`.
#[derive(Debug, clap::Args)]
#[command(
    group(clap::ArgGroup::new("source").required(true).args(["dataset", "carmen"])),
    after_help = "Writes OUT/segments.json (see docs/outputs.md): per scan its segments \
                  (endpoints, line ρ, α with covariance), corners and door frames, in the \
                  robot frame (m, rad)."
)]
pub struct Args {
    /// Dataset directory (needs a laser: manifest.json + laser.jsonl).
    #[arg(long, value_name = "DIR")]
    pub dataset: Option<PathBuf>,
    /// CARMEN log (plain or .gz) whose FLASER / ROBOTLASER1 scans are segmented.
    #[arg(long, value_name = "FILE")]
    pub carmen: Option<PathBuf>,
    /// Segment only the first N scans.
    #[arg(long, value_name = "N")]
    pub max_scans: Option<usize>,
    /// Maximum range of the scanner (m, finite, > the minimum range): readings at or beyond
    /// it are "no return" and dropped. Overrides the log's PARAM lines, ROBOTLASER1's own
    /// field and the dataset's manifest.
    #[arg(long, value_name = "M")]
    pub max_range: Option<f64>,
    /// Write indented JSON for people to read (default: compact, several times smaller and
    /// faster to write and read).
    #[arg(long)]
    pub pretty: bool,
    /// Output directory (created if needed).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// A segment in the output: the `cps-laser` segment in plain numbers.
#[derive(Debug, Serialize)]
pub struct SegmentOut {
    /// First endpoint (beam order) in the robot frame (m).
    pub start: [f64; 2],
    /// Second endpoint (m).
    pub end: [f64; 2],
    /// Length (m).
    pub length: f64,
    /// Supporting line `q·(cos α, sin α) = ρ` in the robot frame: ρ (m, ≥ 0).
    pub rho: f64,
    /// α (rad).
    pub alpha: f64,
    /// Covariance of (ρ, α), row-major 2 × 2 (m², m·rad, rad²).
    pub cov_rho_alpha: [f64; 4],
    /// The SPmodel edge: reference at the midpoint, (x, y, φ) in the robot frame (m, rad).
    pub x_re: [f64; 3],
    /// Covariance of the edge's perturbation (dy, dφ), row-major 2 × 2.
    pub cov_edge: [f64; 4],
    /// Beam numbers (indices into the scan's ranges) of the first and last supporting
    /// points (inclusive).
    pub support: [usize; 2],
    /// Number of points in the support (valid beams inside `support`, less the outliers).
    pub points: usize,
    /// Beam numbers of the returns inside `support` in front of the wall, across which the
    /// wall was fitted (isolated spurious returns, mixed pixels, nearer objects).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub outliers: Vec<usize>,
    /// Σ of squared normalised residuals of the supporting points.
    pub chi2: f64,
}

/// A corner or door frame in the output.
#[derive(Debug, Serialize)]
pub struct PointOut {
    /// Position in the robot frame (m).
    pub position: [f64; 2],
    /// Covariance of the position, row-major 2 × 2 (m²).
    pub cov: [f64; 4],
    /// `concave`, `convex` (corners) or `door-frame`.
    pub kind: &'static str,
    /// Indices into this scan's `segments` of the segments it belongs to.
    pub segments: Vec<usize>,
}

/// One segmented scan.
#[derive(Debug, Serialize)]
pub struct ScanOut {
    /// Index of the scan (dataset step, or 0-based index among the log's laser scans).
    pub index: usize,
    /// Line of the log (CARMEN input only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line: Option<usize>,
    /// Time (s): the dataset's step time, or the log's IPC timestamp.
    pub time: f64,
    /// Beams in the scan.
    pub beams: usize,
    /// Invalid beams dropped (no return, below the minimum range, NaN).
    pub dropped: usize,
    /// Of them, readings at or beyond the maximum range ("no return").
    pub no_return: usize,
    /// Of them, readings below the minimum range (zero and negative ones included).
    pub too_short: usize,
    /// Wall segments in beam order.
    pub segments: Vec<SegmentOut>,
    /// Corners (concave and convex), in beam order.
    pub corners: Vec<PointOut>,
    /// Door frames, in beam order.
    pub door_frames: Vec<PointOut>,
}

/// The whole `segments.json`.
#[derive(Debug, Serialize)]
pub struct SegmentsOut {
    /// Format tag: `cps-segments/2`.
    pub format: &'static str,
    /// The input (dataset directory or log file).
    pub source: String,
    /// Segmentation options used.
    pub options: SegmentationOptions,
    /// One entry per scan.
    pub scans: Vec<ScanOut>,
}

fn m2(m: &nalgebra::DMatrix<f64>) -> [f64; 4] {
    if m.nrows() >= 2 && m.ncols() >= 2 {
        [m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]]
    } else {
        [f64::NAN; 4]
    }
}

fn scan_out(index: usize, line: Option<usize>, time: f64, f: &ScanFeatures) -> ScanOut {
    let segments = f
        .segments
        .iter()
        .map(|s| {
            let (a, b) = s.endpoints();
            let c = &s.line.cov;
            let l = &s.segment.edge.loc;
            SegmentOut {
                start: [a.x, a.y],
                end: [b.x, b.y],
                length: s.length(),
                rho: s.line.rho,
                alpha: s.line.alpha,
                cov_rho_alpha: [c[(0, 0)], c[(0, 1)], c[(1, 0)], c[(1, 1)]],
                x_re: [l.x, l.y, l.phi],
                cov_edge: m2(&s.segment.edge.cov),
                support: s.beams,
                points: s.num_points(),
                outliers: s.outliers.iter().map(|&k| f.points[k].beam).collect(),
                chi2: s.chi2,
            }
        })
        .collect();
    let mut corners = Vec::new();
    let mut door_frames = Vec::new();
    for p in &f.features {
        let pos = p.position();
        let c = p.covariance();
        let o = PointOut {
            position: [pos.x, pos.y],
            cov: [c[(0, 0)], c[(0, 1)], c[(1, 0)], c[(1, 1)]],
            kind: match p.kind {
                FeatureKind::ConcaveCorner => "concave",
                FeatureKind::ConvexCorner => "convex",
                FeatureKind::DoorFrame => "door-frame",
            },
            segments: p.segments.iter().flatten().copied().collect(),
        };
        if p.kind == FeatureKind::DoorFrame {
            door_frames.push(o);
        } else {
            corners.push(o);
        }
    }
    ScanOut {
        index,
        line,
        time,
        beams: f.beams,
        dropped: f.dropped,
        no_return: f.drops.no_return,
        too_short: f.drops.too_short,
        segments,
        corners,
        door_frames,
    }
}

/// Scans of a dataset: (index, line, time, scan).
type Input = Vec<(usize, Option<usize>, f64, Scan)>;

fn from_dataset(dir: &Path, max_range: Option<f64>) -> Result<Input, CliError> {
    let ds = crate::cli::load(dir)?;
    let manifest = dir.join(cps_dataset::MANIFEST_FILE);
    let Some(sensor) = ds.manifest.laser.as_ref() else {
        return Err(input(&manifest, "the dataset has no laser"));
    };
    if ds.scans.is_empty() {
        return Err(input(&dir.join(cps_dataset::LASER_FILE), "no laser scans"));
    }
    Ok(ds
        .scans
        .iter()
        .map(|r| {
            let mut scan = r.to_scan(sensor);
            if let Some(m) = max_range {
                scan.max_range = m;
            }
            (r.step, None, r.time, scan)
        })
        .collect())
}

fn from_carmen(path: &Path, max_range: Option<f64>) -> Result<Input, CliError> {
    check_file(path)?;
    let options = CarmenOptions {
        max_range,
        ..CarmenOptions::default()
    };
    let records = read_scans(path, options).map_err(|e| input_from(path, &e))?;
    let mut out = Vec::with_capacity(records.len());
    for (k, r) in records.into_iter().enumerate() {
        if let Some(i) = r.scan.ranges.iter().position(|v| !v.is_finite()) {
            return Err(input(
                path,
                format!("line {}: non-finite range at beam {i}", r.line),
            ));
        }
        out.push((k, Some(r.line), r.ipc_timestamp, r.scan));
    }
    if out.is_empty() {
        return Err(input(
            path,
            "no laser scans (FLASER / ROBOTLASER1) in the log",
        ));
    }
    Ok(out)
}

/// Runs `cps segment`.
///
/// # Errors
/// [`CliError::Input`] (exit status 2) for a missing, malformed or empty input;
/// [`CliError::Failure`] when the output cannot be written.
pub fn run(args: &Args) -> Result<(), CliError> {
    let t0 = Instant::now();
    if let Some(m) = args.max_range
        && !(m.is_finite() && m > 0.0)
    {
        return Err(CliError::Input(format!(
            "cps segment: --max-range {m}: must be a finite range > 0 (m)"
        )));
    }
    let (source, mut scans) = match (&args.dataset, &args.carmen) {
        (Some(d), _) => (d.clone(), from_dataset(d, args.max_range)?),
        (None, Some(c)) => (c.clone(), from_carmen(c, args.max_range)?),
        (None, None) => {
            return Err(CliError::Input(
                "cps segment: give --dataset DIR or --carmen FILE".into(),
            ));
        }
    };
    if let Some(m) = args.max_scans {
        scans.truncate(m);
    }
    let options = SegmentationOptions::default();
    if let Some(m) = args.max_range
        && let Some((_, _, _, s)) = scans.iter().find(|s| s.3.max_range <= s.3.min_range)
    {
        return Err(CliError::Input(format!(
            "cps segment: --max-range {m}: not above the scans' minimum range {} m",
            s.min_range
        )));
    }
    let proto = Segmenter::new(options.clone()).map_err(|e| input_from(&source, &e))?;
    let records: Vec<ScanOut> = scans
        .par_iter()
        .map_init(
            || (proto.clone(), ScanFeatures::default()),
            |(seg, f), (i, l, t, scan)| {
                seg.segment_into(scan, f)
                    .map(|()| scan_out(*i, *l, *t, f))
                    .map_err(|e| input_from(&source, &e))
            },
        )
        .collect::<Result<_, _>>()?;
    drop(scans);
    let out = SegmentsOut {
        format: "cps-segments/2",
        source: source.display().to_string(),
        options,
        scans: records,
    };
    let path = args.out.join("segments.json");
    let mut bytes = Vec::with_capacity(512 * out.scans.len() + 4096);
    let written = if args.pretty {
        serde_json::to_writer_pretty(&mut bytes, &out)
    } else {
        serde_json::to_writer(&mut bytes, &out)
    };
    written.map_err(|source| crate::io::OutputError::Json {
        path: path.clone(),
        source,
    })?;
    bytes.push(b'\n');
    crate::io::write_atomic(&path, &bytes)?;
    let n = out.scans.len().max(1) as f64;
    let sum = |g: &dyn Fn(&ScanOut) -> usize| out.scans.iter().map(g).sum::<usize>();
    let (ns, nc, nd) = (
        sum(&|s| s.segments.len()),
        sum(&|s| s.corners.len()),
        sum(&|s| s.door_frames.len()),
    );
    let (nd_all, nnr) = (sum(&|s| s.dropped), sum(&|s| s.no_return));
    let rows = vec![
        vec!["scans".into(), out.scans.len().to_string(), String::new()],
        vec![
            "dropped beams".into(),
            nd_all.to_string(),
            format!("{:.1}", nd_all as f64 / n),
        ],
        vec![
            "  of them no return".into(),
            nnr.to_string(),
            format!("{:.1}", nnr as f64 / n),
        ],
        vec![
            "segments".into(),
            ns.to_string(),
            format!("{:.1}", ns as f64 / n),
        ],
        vec![
            "corners".into(),
            nc.to_string(),
            format!("{:.1}", nc as f64 / n),
        ],
        vec![
            "door frames".into(),
            nd.to_string(),
            format!("{:.1}", nd as f64 / n),
        ],
    ];
    print!("{}", table(&["segment", "total", "per scan"], &rows));
    println!(
        "wrote {} in {:.2} s",
        path.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
