//! Importer for the UTIAS MRCLAM dataset (Leung et al., IJRR 30(8), 2011): one robot's wheel
//! odometry, barcode range–bearing measurements and Vicon ground truth, and the landmark map.
//!
//! Format pitfalls handled here (see the data's README): `#` header lines, fields separated
//! by spaces and TABs, CRLF line ends with trailing blanks; times in Unix seconds (made
//! relative to the dataset's start, the origin kept in `time_origin`); the measurement's
//! second column is a *barcode*, mapped to a subject id with `Barcodes.dat` (subjects 1–5 are
//! robots, 6–20 landmarks); barcodes in no table (e.g. 34) are misreads and are dropped.
//!
//! Rows out of time order (none in dataset 6) are sorted, and counted in [`MrclamStats`].
//!
//! Steps: one step at every distinct measurement time (so a measurement's time equals its
//! step's), plus fill-in steps so that no two steps are more than
//! [`MrclamOptions::max_step_period`] apart. Odometric locations integrate the (v, ω) samples,
//! each held until the next one, exactly along arcs:
//! x ← x + (v/ω)(sin(φ + ωΔt) − sin φ), y ← y − (v/ω)(cos(φ + ωΔt) − cos φ), φ ← φ + ωΔt,
//! starting from the true location at step 0 (so the odometry frame O coincides with W
//! there). True locations interpolate the Vicon samples linearly (φ along the shorter arc);
//! a step in a Vicon gap longer than [`MrclamOptions::max_truth_gap`] has no true location.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use cps_spmodel::{Location, normalize_angle};
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::error::{DatasetError, Result};
use crate::io::{parse_f64, read_text_or_gz};
use crate::landmarks::RangeBearing;
use crate::manifest::{Frames, GroundTruth, Manifest, RangeBearingSensor, Source, SourceKind};
use crate::map::{EdgeKind, VerticalEdge};
use crate::trajectory::Step;

/// Options of [`import_mrclam`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MrclamOptions {
    /// Robot number, 1–5 (files `Robot<n>_*.dat`).
    pub robot: u32,
    /// Start of the imported window, seconds after the first ground-truth sample (≥ 0).
    pub start: f64,
    /// Length of the window (s); `None` imports to the end of the data.
    pub duration: Option<f64>,
    /// Largest time between consecutive steps (s, > 0); fill-in steps are added in longer
    /// gaps between measurements. Default 0.5 s.
    pub max_step_period: f64,
    /// Largest gap between the two Vicon samples bracketing a step (s) for the step to get
    /// a true location. Default 0.5 s (the data have gaps up to 0.33 s).
    pub max_truth_gap: f64,
    /// σ of a range written to the manifest (m). Default 0.13 m: the robust σ (1.4826 × MAD)
    /// of the range residuals against the Vicon truth over all of robot 3 in dataset 6
    /// (mean −0.07 m; about 1 % of the residuals lie beyond 5σ).
    pub range_sigma: f64,
    /// σ of a bearing written to the manifest (rad). Default 0.007 rad, measured as
    /// `range_sigma` (robust σ 0.0062 rad; about 2 % beyond 5σ).
    pub bearing_sigma: f64,
}

impl Default for MrclamOptions {
    fn default() -> Self {
        MrclamOptions {
            robot: 3,
            start: 0.0,
            duration: None,
            max_step_period: 0.5,
            max_truth_gap: 0.5,
            range_sigma: 0.13,
            bearing_sigma: 0.007,
        }
    }
}

/// What the importer dropped, for the report (also written to the manifest's description).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MrclamStats {
    /// Landmark measurements kept.
    pub landmark_measurements: usize,
    /// Measurements of other robots (subjects 1–5), dropped.
    pub robot_measurements: usize,
    /// Measurements with a barcode in no table (misreads), dropped.
    pub unknown_barcodes: usize,
    /// Steps without a true location (Vicon gap).
    pub steps_without_truth: usize,
    /// Rows whose time was earlier than the previous row's (the files are then sorted by
    /// time, stably).
    pub out_of_order_rows: usize,
}

/// Parsed rows of a text file: (1-based line, values).
type Rows = Vec<(usize, Vec<f64>)>;

/// Rows of a whitespace-separated MRCLAM file (`#` lines skipped), each with its 1-based line.
fn rows(path: &Path, text: &str, columns: usize) -> Result<Rows> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let t = raw.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = t.split_whitespace().collect();
        if f.len() != columns {
            return Err(DatasetError::parse(
                path,
                line,
                format!("expected {columns} fields, found {}", f.len()),
            ));
        }
        let mut v = Vec::with_capacity(columns);
        for (j, s) in f.iter().enumerate() {
            v.push(parse_f64(path, line, &format!("column {}", j + 1), s)?);
        }
        out.push((line, v));
    }
    Ok(out)
}

fn load(dir: &Path, name: &str, columns: usize) -> Result<(PathBuf, Rows)> {
    let (text, path) = read_text_or_gz(&dir.join(name))?;
    let r = rows(&path, &text, columns)?;
    Ok((path, r))
}

fn as_id(path: &Path, line: usize, v: f64) -> Result<u32> {
    if v >= 0.0 && v.fract() == 0.0 && v <= f64::from(u32::MAX) {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        Ok(v as u32)
    } else {
        Err(DatasetError::parse(
            path,
            line,
            format!("`{v}` is not an id"),
        ))
    }
}

/// Sorts rows by time (stable); returns how many rows were out of order.
fn sort_by_time(r: &mut [(usize, Vec<f64>)]) -> usize {
    let out = r.windows(2).filter(|w| w[1].1[0] < w[0].1[0]).count();
    if out > 0 {
        r.sort_by(|a, b| a.1[0].total_cmp(&b.1[0]));
    }
    out
}

/// Linear interpolation of the Vicon track at absolute time `t`.
fn truth_at(gt: &[(usize, Vec<f64>)], t: f64, max_gap: f64) -> Option<Location> {
    let i = gt.partition_point(|r| r.1[0] <= t);
    if i == 0 {
        return None;
    }
    let a = &gt[i - 1].1;
    if (a[0] - t).abs() < 1e-9 {
        return Some(Location::new(a[1], a[2], normalize_angle(a[3])));
    }
    let b = &gt.get(i)?.1;
    let span = b[0] - a[0];
    if span > max_gap || span <= 0.0 {
        return None;
    }
    let f = (t - a[0]) / span;
    Some(Location::new(
        a[1] + f * (b[1] - a[1]),
        a[2] + f * (b[2] - a[2]),
        normalize_angle(a[3] + f * normalize_angle(b[3] - a[3])),
    ))
}

/// Exact unicycle motion for `dt` seconds at constant (v, ω).
fn advance(x: &mut Location, v: f64, w: f64, dt: f64) {
    if dt <= 0.0 {
        return;
    }
    let phi1 = x.phi + w * dt;
    if (w * dt).abs() < 1e-9 {
        let phim = x.phi + 0.5 * w * dt;
        x.x += v * dt * phim.cos();
        x.y += v * dt * phim.sin();
    } else {
        x.x += v / w * (phi1.sin() - x.phi.sin());
        x.y -= v / w * (phi1.cos() - x.phi.cos());
    }
    x.phi = normalize_angle(phi1);
}

/// Imports one robot of an MRCLAM dataset directory (e.g. `MRCLAM_Dataset6/`) as a dataset
/// with a landmark map, a range–bearing sensor, odometric and true locations. Each file may
/// also be given gzip-compressed (`Robot3_Odometry.dat.gz`).
///
/// # Example
/// ```
/// use cps_dataset::{MrclamOptions, import_mrclam};
/// let dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/mrclam"));
/// let opts = MrclamOptions { duration: Some(30.0), ..MrclamOptions::default() };
/// let (ds, stats) = import_mrclam(dir, &opts)?;
/// assert_eq!(ds.map.vertical_edges.len(), 15);
/// assert!(stats.landmark_measurements > 0 && ds.landmarks.len() == stats.landmark_measurements);
/// # Ok::<(), cps_dataset::DatasetError>(())
/// ```
///
/// # Errors
/// Missing files, parse errors (naming file and line), bad options
/// ([`DatasetError::Invalid`]), an empty window.
pub fn import_mrclam(dir: &Path, options: &MrclamOptions) -> Result<(Dataset, MrclamStats)> {
    let o = options;
    let opath = dir.join("options");
    if !(1..=5).contains(&o.robot) {
        return Err(DatasetError::invalid(&opath, "robot", "must be 1..=5"));
    }
    let positive = |v: f64| v > 0.0 && v.is_finite();
    let non_negative = |v: f64| v >= 0.0 && v.is_finite();
    if !positive(o.max_step_period)
        || !non_negative(o.start)
        || o.duration.is_some_and(|d| !positive(d))
        || !non_negative(o.max_truth_gap)
    {
        return Err(DatasetError::invalid(
            &opath,
            "window",
            "need start ≥ 0, duration > 0, max_step_period > 0, max_truth_gap ≥ 0",
        ));
    }
    let (bpath, barcodes) = load(dir, "Barcodes.dat", 2)?;
    let (lpath, landmarks) = load(dir, "Landmark_Groundtruth.dat", 5)?;
    let n = o.robot;
    let (gpath, mut gt) = load(dir, &format!("Robot{n}_Groundtruth.dat"), 4)?;
    let (odpath, mut odo) = load(dir, &format!("Robot{n}_Odometry.dat"), 3)?;
    let (mpath, mut meas) = load(dir, &format!("Robot{n}_Measurement.dat"), 4)?;
    let mut stats = MrclamStats {
        out_of_order_rows: sort_by_time(&mut gt) + sort_by_time(&mut odo) + sort_by_time(&mut meas),
        ..MrclamStats::default()
    };

    let mut subject_of_barcode = HashMap::new();
    for (line, r) in &barcodes {
        subject_of_barcode.insert(as_id(&bpath, *line, r[1])?, as_id(&bpath, *line, r[0])?);
    }
    let mut barcode_of_subject = HashMap::new();
    for (b, s) in &subject_of_barcode {
        barcode_of_subject.insert(*s, *b);
    }

    let first = gt
        .first()
        .ok_or_else(|| DatasetError::invalid(&gpath, "line 1", "no ground-truth samples"))?
        .1[0];
    let t_start = first + o.start;
    let last_data = gt
        .last()
        .map_or(f64::NEG_INFINITY, |r| r.1[0])
        .min(odo.last().map_or(f64::NEG_INFINITY, |r| r.1[0]));
    let t_end = o
        .duration
        .map_or(last_data, |d| (t_start + d).min(last_data));
    // A corrupt time stamp could ask for billions of fill-in steps: refuse beyond 10⁷.
    if (t_end - t_start) / o.max_step_period > 1e7 {
        return Err(DatasetError::invalid(
            &opath,
            "window",
            format!("window of {} s needs more than 10⁷ steps", t_end - t_start),
        ));
    }
    if t_end <= t_start {
        return Err(DatasetError::invalid(
            &opath,
            "window",
            format!("empty window: start {t_start}, end {t_end}"),
        ));
    }

    // Measurements in the window, grouped by time.
    let mut groups: BTreeMap<u64, Vec<(u32, u32, f64, f64)>> = BTreeMap::new();
    for (line, r) in &meas {
        let t = r[0];
        if t < t_start || t > t_end {
            continue;
        }
        let barcode = as_id(&mpath, *line, r[1])?;
        match subject_of_barcode.get(&barcode) {
            None => stats.unknown_barcodes += 1,
            Some(&s) if s <= 5 => stats.robot_measurements += 1,
            Some(&s) => {
                groups
                    .entry(t.to_bits())
                    .or_default()
                    .push((s, barcode, r[2], r[3]));
                stats.landmark_measurements += 1;
            }
        }
    }

    // Step times: window start, each measurement time, fill-ins, window end.
    let mut times = vec![t_start];
    let push_time = |times: &mut Vec<f64>, t: f64| {
        let last = times.last().copied().unwrap_or(t_start);
        if t <= last {
            return;
        }
        let gap = t - last;
        let k = (gap / o.max_step_period).ceil();
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let k = k as usize;
        for j in 1..k {
            times.push(last + gap * j as f64 / k as f64);
        }
        times.push(t);
    };
    for key in groups.keys() {
        push_time(&mut times, f64::from_bits(*key));
    }
    push_time(&mut times, t_end);

    // Odometric locations.
    let x0 = truth_at(&gt, t_start, o.max_truth_gap.max(1.0)).ok_or_else(|| {
        DatasetError::invalid(
            &gpath,
            "window start",
            "no ground truth at the window start",
        )
    })?;
    let mut x = x0;
    let mut j = odo.partition_point(|r| r.1[0] <= t_start); // next odometry sample
    let (mut v, mut w) = if j > 0 {
        (odo[j - 1].1[1], odo[j - 1].1[2])
    } else {
        (0.0, 0.0)
    };
    let mut t = t_start;
    let mut manifest = Manifest::new(
        format!("mrclam-dataset-robot{n}"),
        Source {
            kind: SourceKind::Mrclam,
            origin: "UTIAS MRCLAM (Leung et al., IJRR 2011)".to_owned(),
            seed: None,
            inputs: [&bpath, &lpath, &gpath, &odpath, &mpath]
                .iter()
                .map(|p| {
                    p.file_name()
                        .map_or_else(String::new, |f| f.to_string_lossy().into_owned())
                })
                .collect(),
        },
    );
    manifest.time_origin = Some(t_start);
    manifest.frames = Frames {
        world: "W: the Vicon frame of the MRCLAM arena (x, y on the floor)".to_owned(),
        odometry: "O = W at step 0: odometry starts at the true location of step 0".to_owned(),
        robot: "R: the robot's centre, x forward, y left".to_owned(),
    };
    manifest.ground_truth = Some(GroundTruth {
        source: "Vicon motion capture, linearly interpolated to the steps".to_owned(),
        sigma_xy: 0.001,
        sigma_phi: 0.005,
    });
    manifest.landmark_sensor = Some(RangeBearingSensor {
        model: "monocular camera reading barcoded cylinders (MRCLAM)".to_owned(),
        x_rs: Location::identity(),
        range_sigma: o.range_sigma,
        bearing_sigma: o.bearing_sigma,
    });
    let mut ds = Dataset::new(manifest);
    for (line, r) in &landmarks {
        let s = as_id(&lpath, *line, r[0])?;
        ds.map.vertical_edges.push(VerticalEdge {
            id: s,
            kind: EdgeKind::Landmark,
            position: [r[1], r[2]],
            covariance: [[r[3] * r[3], 0.0], [0.0, r[4] * r[4]]],
            true_position: None,
            barcode: barcode_of_subject.get(&s).copied(),
        });
    }
    for &tk in &times {
        // Integrate the odometry from t to tk.
        while j < odo.len() && odo[j].1[0] <= tk {
            advance(&mut x, v, w, odo[j].1[0] - t);
            t = odo[j].1[0];
            v = odo[j].1[1];
            w = odo[j].1[2];
            j += 1;
        }
        advance(&mut x, v, w, tk - t);
        t = tk;
        let truth = truth_at(&gt, tk, o.max_truth_gap);
        if truth.is_none() {
            stats.steps_without_truth += 1;
        }
        let k = ds.push_step(Step {
            time: tk - t_start,
            nominal: None,
            odometry: x,
            truth,
        });
        if let Some(g) = groups.get(&tk.to_bits()) {
            for &(s, b, range, bearing) in g {
                ds.landmarks.push(RangeBearing {
                    step: k,
                    time: tk - t_start,
                    landmark: s,
                    barcode: Some(b),
                    range,
                    bearing,
                });
            }
        }
    }
    ds.manifest.description = format!(
        "MRCLAM robot {n}, {:.1} s from {:.1} s after the first Vicon sample: {} steps, {} \
         landmark measurements kept, {} robot-to-robot measurements and {} misread barcodes \
         dropped, {} steps without Vicon truth",
        t_end - t_start,
        o.start,
        ds.steps(),
        stats.landmark_measurements,
        stats.robot_measurements,
        stats.unknown_barcodes,
        stats.steps_without_truth
    );
    ds.validate()?;
    Ok((ds, stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn advance_follows_the_arc_exactly() {
        // A full circle at v = 0.5 m/s, ω = 0.25 rad/s (radius 2 m) in 100 pieces.
        let mut x = Location::new(1.0, -2.0, 0.3);
        let period = 2.0 * std::f64::consts::PI / 0.25;
        let mut half = x;
        for i in 0..100 {
            advance(&mut x, 0.5, 0.25, period / 100.0);
            if i == 49 {
                half = x;
            }
        }
        assert!(x.distance(&Location::new(1.0, -2.0, 0.3)) < 1e-9, "{x:?}");
        // Half way round, the robot is one diameter away, turned by π.
        let d = (half.x - 1.0).hypot(half.y + 2.0);
        assert!((d - 4.0).abs() < 1e-9);
        assert!((normalize_angle(half.phi - 0.3).abs() - std::f64::consts::PI).abs() < 1e-9);
        // Straight line.
        let mut s = Location::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        advance(&mut s, 2.0, 0.0, 1.5);
        assert!(s.distance(&Location::new(0.0, 3.0, std::f64::consts::FRAC_PI_2)) < 1e-12);
    }

    #[test]
    fn rows_are_sorted_by_time() {
        let mut r = vec![
            (1, vec![2.0]),
            (2, vec![1.0]),
            (3, vec![1.0]),
            (4, vec![3.0]),
        ];
        assert_eq!(sort_by_time(&mut r), 1);
        assert_eq!(r.iter().map(|x| x.0).collect::<Vec<_>>(), vec![2, 3, 1, 4]);
    }

    #[test]
    fn truth_interpolates_and_respects_gaps() {
        let gt = vec![
            (1, vec![0.0, 0.0, 0.0, 3.0]),
            (2, vec![1.0, 1.0, 2.0, -3.0]),
            (3, vec![3.0, 2.0, 2.0, -3.0]),
        ];
        let a = truth_at(&gt, 0.5, 1.5).unwrap();
        assert!((a.x - 0.5).abs() < 1e-12 && (a.y - 1.0).abs() < 1e-12);
        // φ goes from 3 to −3 the short way, through π.
        let mid = 3.0 + 0.5 * normalize_angle(-6.0);
        assert!((a.phi - normalize_angle(mid)).abs() < 1e-12);
        assert!(truth_at(&gt, 2.0, 1.5).is_none(), "gap of 2 s > 1.5 s");
        assert!(truth_at(&gt, 2.0, 2.5).is_some());
        assert!(truth_at(&gt, 3.0, 0.1).is_some(), "exactly on a sample");
        assert!(truth_at(&gt, -0.1, 1.0).is_none());
        assert!(truth_at(&gt, 3.1, 1.0).is_none());
    }
}
