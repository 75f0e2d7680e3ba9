//! Experiment 2: laser map building and localization with the SPmap (paper §4;
//! Castellanos, Montiel, Neira, Tardós 1999).
//!
//! Per step k:
//! 1. prediction `x_WR ← x_WR ⊕ u_k` with the odometric increment and its covariance;
//! 2. the scan is segmented into wall segments (edge entities relative to the robot);
//! 3. each local segment is paired with the map segments by the edge–edge constraint
//!    `f = (y, φ)_{EG} = 0`, Mahalanobis distance against `χ²₂`, plus an overlap test on the
//!    segments' extents (a collinear wall elsewhere is not the same wall); the strategy is
//!    nearest neighbour or JCBB;
//! 4. the EKF update with all pairings at once (the map's cross-covariances correct every
//!    feature), extents of the paired map segments grown;
//! 5. unpaired segments long enough are added to the map with their full cross-covariance.

use cps_association::{
    ChiSquareGate, CompatibilityMatrix, EntityModel, EntityModelOptions, JcbbOptions,
    Linearization, MapFeature, PairingModel, jcbb, nearest_neighbour, unique_candidate,
};
use cps_dataset::Dataset;
use cps_filters::{ObservedEntity, PairingObs, SpMap};
use cps_laser::{NoiseModel, Scan, SegmentationOptions, Segmenter};
use cps_spmodel::Segment;
use nalgebra::{DMatrix, Vector2};
use serde::{Deserialize, Serialize};

use super::{Association, ExperimentError, initial_location, odometry_increment};
use crate::eval::{StepEstimate, robot_covariance_world};

/// Options of the laser experiment.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LaserEkfOptions {
    /// Association strategy (nearest neighbour or JCBB; unique-candidate also works).
    pub association: Association,
    /// Significance level α of the χ² gate (probability of rejecting a correct pairing).
    pub alpha: f64,
    /// Minimum length (m) of a local segment to be used at all.
    pub min_length: f64,
    /// Minimum length (m) of an unpaired segment to be added to the map.
    pub min_new_length: f64,
    /// Margin (m) by which a local segment may reach beyond a map segment's extent and
    /// still be paired with it (0 = must overlap).
    pub overlap_margin: f64,
    /// A floor (m) on the standard deviation of a local segment's lateral position `dy`, for
    /// errors that the per-scan fit does not see (the same surface irregularity, door
    /// recess or mixed pixel biases every scan alike).
    pub sigma_y_floor: f64,
    /// A floor (rad) on the standard deviation of a local segment's angle `dφ` (as above).
    pub sigma_phi_floor: f64,
    /// A new map segment is kept only if it is paired again in at least one of the next
    /// `confirm_steps` steps (a spurious segment seen once is removed); 0 keeps all.
    pub confirm_steps: usize,
    /// Use the association crate's cheap conservative pre-gate before the full test.
    pub pre_gate: bool,
    /// Segmentation options.
    pub segmentation: SegmentationOptions,
}

impl Default for LaserEkfOptions {
    fn default() -> Self {
        Self {
            association: Association::Jcbb,
            alpha: 0.01,
            min_length: 0.3,
            min_new_length: 0.5,
            overlap_margin: 0.5,
            sigma_y_floor: 0.003,
            sigma_phi_floor: 0.1f64.to_radians(),
            confirm_steps: 3,
            pre_gate: false,
            segmentation: SegmentationOptions::default(),
        }
    }
}

/// What happened at one step.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LaserStep {
    /// Step index.
    pub step: usize,
    /// Segments extracted from the scan (after the length filter).
    pub segments: usize,
    /// Segments paired with the map.
    pub paired: usize,
    /// Segments added to the map.
    pub added: usize,
    /// Unconfirmed map segments removed (seen once, never paired again).
    pub removed: usize,
    /// Map size after the step.
    pub map_features: usize,
    /// Pairs tested with the full Mahalanobis distance.
    pub tested: usize,
    /// Pairs dropped by the cheap pre-gate (and the overlap test).
    pub pre_gated: usize,
    /// Individually compatible pairs.
    pub compatible: usize,
}

/// The result of the laser experiment.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LaserEkfResult {
    /// Per-step estimates for the evaluation.
    pub estimates: Vec<StepEstimate>,
    /// Per-step counts.
    pub steps: Vec<LaserStep>,
    /// The final map's segments (world frame).
    pub map: Vec<Segment>,
    /// The final map's segment covariances are in `map`; the robot's final covariance is in
    /// the last estimate.
    pub association: Association,
}

/// A pairing model for segments: the SPmodel edge–edge model plus an overlap test of the
/// extents.
struct SegmentModel {
    inner: EntityModel,
    /// Observed endpoints in the world frame (at the current robot estimate).
    obs_world: Vec<(Vector2<f64>, Vector2<f64>)>,
    /// Map segments (world frame).
    map: Vec<Segment>,
    margin: f64,
}

impl SegmentModel {
    fn overlaps(&self, i: usize, j: usize) -> bool {
        let (Some((a, b)), Some(s)) = (self.obs_world.get(i), self.map.get(j)) else {
            return false;
        };
        let l = s.edge.loc;
        let ta = l.inverse_transform_point(a).x;
        let tb = l.inverse_transform_point(b).x;
        let (lo, hi) = (ta.min(tb), ta.max(tb));
        hi >= s.start - self.margin && lo <= s.end + self.margin
    }
}

impl PairingModel for SegmentModel {
    fn num_observations(&self) -> usize {
        self.inner.num_observations()
    }
    fn num_features(&self) -> usize {
        self.inner.num_features()
    }
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }
    fn pre_gate(&self, i: usize, j: usize, p: &DMatrix<f64>, gate: &ChiSquareGate) -> bool {
        self.overlaps(i, j) && self.inner.pre_gate(i, j, p, gate)
    }
    fn linearize(&self, i: usize, j: usize) -> cps_association::Result<Option<Linearization>> {
        if !self.overlaps(i, j) {
            return Ok(None);
        }
        self.inner.linearize(i, j)
    }
}

/// Builds the laser scan of step `k` from the dataset's record and sensor description.
///
/// # Errors
/// [`ExperimentError::MissingData`] if the dataset has no laser.
pub fn scan_of(ds: &Dataset, k: usize) -> Result<Option<Scan>, ExperimentError> {
    let Some(sensor) = &ds.manifest.laser else {
        return Err(ExperimentError::MissingData {
            dataset: ds.manifest.name.clone(),
            what: "no laser sensor in the manifest".into(),
        });
    };
    let Some(rec) = ds.scan(k) else {
        return Ok(None);
    };
    Ok(Some(
        Scan::uniform(
            sensor.first_angle,
            sensor.angle_increment,
            rec.ranges.clone(),
        )
        .with_sensor(sensor.x_rs)
        .with_range_limits(sensor.min_range, sensor.max_range)
        .with_noise(NoiseModel {
            sigma_range: sensor.range_sigma,
            sigma_range_per_m: 0.0,
            sigma_bearing: sensor.angle_sigma,
        }),
    ))
}

/// The segment with the covariance floors of the options added.
fn with_floor(s: &Segment, opts: &LaserEkfOptions) -> Segment {
    let mut s = s.clone();
    if s.edge.cov.nrows() == 2 {
        s.edge.cov[(0, 0)] += opts.sigma_y_floor * opts.sigma_y_floor;
        s.edge.cov[(1, 1)] += opts.sigma_phi_floor * opts.sigma_phi_floor;
    }
    s
}

fn step_err(step: usize) -> impl Fn(&dyn std::fmt::Display) -> ExperimentError {
    move |e| ExperimentError::Step {
        step,
        message: e.to_string(),
    }
}

/// Runs the laser SPmap experiment on a dataset.
///
/// # Errors
/// [`ExperimentError`] for a dataset without laser data or a step whose data cannot be used.
pub fn run(ds: &Dataset, opts: &LaserEkfOptions) -> Result<LaserEkfResult, ExperimentError> {
    run_with_progress(ds, opts, &mut |_, _| {})
}

/// [`run`], calling `progress(k, &map)` after each step k with the map as it stands.
///
/// # Errors
/// As [`run`].
pub fn run_with_progress(
    ds: &Dataset,
    opts: &LaserEkfOptions,
    progress: &mut dyn FnMut(usize, &SpMap),
) -> Result<LaserEkfResult, ExperimentError> {
    if ds.trajectory.is_empty() {
        return Err(ExperimentError::MissingData {
            dataset: ds.manifest.name.clone(),
            what: "empty trajectory".into(),
        });
    }
    let gate = ChiSquareGate::new(opts.alpha).map_err(|e| step_err(0)(&e))?;
    let mut segmenter = Segmenter::new(opts.segmentation.clone()).map_err(|e| step_err(0)(&e))?;
    let (x0, c0) = initial_location(ds);
    let mut map = SpMap::new(x0, c0).map_err(|e| step_err(0)(&e))?;
    let mut estimates = Vec::with_capacity(ds.trajectory.len());
    let mut steps = Vec::with_capacity(ds.trajectory.len());
    // Per map feature: (step created, times paired since).
    let mut tracks: Vec<(usize, usize)> = Vec::new();
    for k in 0..ds.trajectory.len() {
        let err = step_err(k);
        if k > 0 {
            let (u, q) = odometry_increment(ds, k);
            map.predict(u, q).map_err(|e| err(&e))?;
        }
        let mut record = LaserStep {
            step: k,
            segments: 0,
            paired: 0,
            added: 0,
            removed: 0,
            map_features: map.len(),
            tested: 0,
            pre_gated: 0,
            compatible: 0,
        };
        if let Some(scan) = scan_of(ds, k)? {
            let feats = segmenter.segment(&scan).map_err(|e| err(&e))?;
            let local: Vec<Segment> = feats
                .segments
                .iter()
                .map(|s| &s.segment)
                .filter(|s| s.length() >= opts.min_length)
                .map(|s| with_floor(s, opts))
                .collect();
            record.segments = local.len();
            let x_wr = map.robot();
            // Association against the current map.
            let mut pairing: Vec<Option<usize>> = vec![None; local.len()];
            if !map.is_empty() && !local.is_empty() {
                let observations = local.iter().map(|s| s.edge.clone()).collect();
                let mut features = Vec::with_capacity(map.len());
                let mut segs = Vec::with_capacity(map.len());
                for j in 0..map.len() {
                    let ent = map.feature_entity(j).map_err(|e| err(&e))?;
                    let off = map.feature_offset(j).map_err(|e| err(&e))?;
                    features.push(MapFeature::in_state(ent, off));
                    segs.push(map.segment(j).map_err(|e| err(&e))?);
                }
                let inner =
                    EntityModel::new(x_wr, Some(0), observations, features, map.state_dim())
                        .map_err(|e| err(&e))?
                        .with_options(EntityModelOptions {
                            pre_gate: opts.pre_gate,
                            ..EntityModelOptions::default()
                        });
                let model = SegmentModel {
                    inner,
                    obs_world: local
                        .iter()
                        .map(|s| {
                            let (a, b) = s.endpoints();
                            (x_wr.transform_point(&a), x_wr.transform_point(&b))
                        })
                        .collect(),
                    map: segs,
                    margin: opts.overlap_margin,
                };
                let p = &map.covariance();
                let compat = CompatibilityMatrix::compute(&model, p, &gate).map_err(|e| err(&e))?;
                record.tested = compat.tested;
                record.pre_gated = compat.pre_gated;
                record.compatible = compat.candidates.iter().map(Vec::len).sum();
                let hyp = match opts.association {
                    Association::NearestNeighbour => nearest_neighbour(&compat, p, &gate),
                    Association::Jcbb => {
                        jcbb(&compat, p, &gate, &JcbbOptions::default()).map(|r| r.hypothesis)
                    }
                    Association::UniqueCandidate => {
                        unique_candidate(&compat, p, &gate, Default::default())
                    }
                }
                .map_err(|e| err(&e))?;
                pairing = hyp.pairing;
            }
            let mut obs = Vec::new();
            for (i, s) in local.iter().enumerate() {
                if let Some(j) = pairing[i] {
                    obs.push(PairingObs {
                        feature: j,
                        observed: ObservedEntity::from_segment(s).map_err(|e| err(&e))?,
                    });
                }
            }
            record.paired = obs.len();
            if !obs.is_empty() {
                map.update(&obs).map_err(|e| err(&e))?;
                for o in &obs {
                    if let Some(t) = tracks.get_mut(o.feature) {
                        t.1 += 1;
                    }
                }
            }
            // Remove the map segments that were never paired again within the window.
            if opts.confirm_steps > 0 {
                for j in (0..tracks.len()).rev() {
                    let (created, seen) = tracks[j];
                    if seen == 0 && k >= created + opts.confirm_steps {
                        map.remove_feature(j).map_err(|e| err(&e))?;
                        tracks.remove(j);
                        record.removed += 1;
                    }
                }
            }
            let new: Vec<ObservedEntity> = local
                .iter()
                .enumerate()
                .filter(|(i, s)| pairing[*i].is_none() && s.length() >= opts.min_new_length)
                .map(|(_, s)| ObservedEntity::from_segment(s))
                .collect::<Result<_, _>>()
                .map_err(|e| err(&e))?;
            record.added = new.len();
            if !new.is_empty() {
                map.add_features(&new).map_err(|e| err(&e))?;
                tracks.extend(std::iter::repeat_n((k, 0usize), new.len()));
            }
            record.map_features = map.len();
        }
        let st = &ds.trajectory[k];
        let x = map.robot();
        estimates.push(StepEstimate {
            step: k,
            time: st.time,
            estimate: x,
            cov: robot_covariance_world(&x, &map.robot_cov()),
            truth: st.truth,
            odometry: st.odometry,
        });
        steps.push(record);
        progress(k, &map);
    }
    let mut segments = Vec::with_capacity(map.len());
    for j in 0..map.len() {
        if let Ok(s) = map.segment(j) {
            segments.push(s);
        }
    }
    Ok(LaserEkfResult {
        estimates,
        steps,
        map: segments,
        association: opts.association,
    })
}

/// Accuracy of one map segment against the true walls: the distance of its endpoints from
/// the nearest true wall's line and the angle between them.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MapSegmentError {
    /// Index of the map segment.
    pub index: usize,
    /// Index (id) of the true wall it was matched to.
    pub wall: Option<u32>,
    /// Largest distance of the segment's endpoints from the wall's line (m).
    pub distance: f64,
    /// Angle between the segment and the wall (rad, in [0, π/2]).
    pub angle: f64,
    /// Length of the map segment (m).
    pub length: f64,
}

/// Matches every map segment to the true wall that it lies closest to (endpoints' distance
/// to the wall's line, with the wall's extent overlapping) and reports the errors.
pub fn map_errors(map: &[Segment], walls: &[cps_dataset::Wall]) -> Vec<MapSegmentError> {
    map.iter()
        .enumerate()
        .map(|(index, s)| {
            let (a, b) = s.endpoints();
            let dir = (b - a).normalize();
            let mut best: Option<(f64, f64, u32)> = None;
            for w in walls {
                let (p, q) = (Vector2::from(w.start), Vector2::from(w.end));
                let wl = (q - p).norm();
                if wl <= 0.0 {
                    continue;
                }
                let wd = (q - p) / wl;
                let n = Vector2::new(-wd.y, wd.x);
                let d = ((a - p).dot(&n)).abs().max(((b - p).dot(&n)).abs());
                // Overlap along the wall.
                let (ta, tb) = ((a - p).dot(&wd), (b - p).dot(&wd));
                if ta.max(tb) < -0.2 || ta.min(tb) > wl + 0.2 {
                    continue;
                }
                let ang = dir.dot(&wd).abs().clamp(0.0, 1.0).acos();
                if best.is_none_or(|(bd, _, _)| d < bd) {
                    best = Some((d, ang, w.id));
                }
            }
            match best {
                Some((distance, angle, id)) => MapSegmentError {
                    index,
                    wall: Some(id),
                    distance,
                    angle,
                    length: s.length(),
                },
                None => MapSegmentError {
                    index,
                    wall: None,
                    distance: f64::INFINITY,
                    angle: f64::NAN,
                    length: s.length(),
                },
            }
        })
        .collect()
}
