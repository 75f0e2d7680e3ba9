//! `cps segment`: laser scans → wall segments, corners and door frames per scan (JSON).
//!
//! The scans come from a dataset (`--dataset DIR`, its `laser.jsonl` with the manifest's
//! laser geometry) or a CARMEN log (`--carmen FILE`, plain or gzip, FLASER / ROBOTLASER1
//! scans). Each scan is segmented by `cps-laser`'s split-and-merge + weighted least squares
//! ([`cps_laser::segment_scans`], in parallel); the result, in the robot frame, goes to
//! `segments.json` (documented in `docs/outputs.md`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use cps_laser::carmen::{CarmenOptions, read_scans};
use cps_laser::{FeatureKind, Scan, ScanFeatures, SegmentationOptions, segment_scans};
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
    /// Indices of the first and last supporting points (inclusive) among the valid points.
    pub support: [usize; 2],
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
    /// Invalid beams dropped (no return, below the minimum range).
    pub dropped: usize,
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
    /// Format tag: `cps-segments/1`.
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
                support: [s.first, s.last],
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
        segments,
        corners,
        door_frames,
    }
}

/// Scans of a dataset: (index, line, time, scan).
type Input = Vec<(usize, Option<usize>, f64, Scan)>;

fn from_dataset(dir: &Path) -> Result<Input, CliError> {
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
        .map(|r| (r.step, None, r.time, r.to_scan(sensor)))
        .collect())
}

fn from_carmen(path: &Path) -> Result<Input, CliError> {
    check_file(path)?;
    let records = read_scans(path, CarmenOptions::default()).map_err(|e| input_from(path, &e))?;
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
    let (source, mut scans) = match (&args.dataset, &args.carmen) {
        (Some(d), _) => (d.clone(), from_dataset(d)?),
        (None, Some(c)) => (c.clone(), from_carmen(c)?),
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
    let plain: Vec<Scan> = scans.iter().map(|s| s.3.clone()).collect();
    let feats = segment_scans(&plain, &options).map_err(|e| input_from(&source, &e))?;
    let out = SegmentsOut {
        format: "cps-segments/1",
        source: source.display().to_string(),
        options,
        scans: scans
            .iter()
            .zip(&feats)
            .map(|((i, l, t, _), f)| scan_out(*i, *l, *t, f))
            .collect(),
    };
    let path = args.out.join("segments.json");
    crate::io::write_json(&path, &out)?;
    let n = out.scans.len().max(1) as f64;
    let sum = |g: &dyn Fn(&ScanOut) -> usize| out.scans.iter().map(g).sum::<usize>();
    let (ns, nc, nd) = (
        sum(&|s| s.segments.len()),
        sum(&|s| s.corners.len()),
        sum(&|s| s.door_frames.len()),
    );
    let rows = vec![
        vec!["scans".into(), out.scans.len().to_string(), String::new()],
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
