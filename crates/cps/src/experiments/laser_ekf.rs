//! Experiment 2: laser map building and localization with the SPmap (paper §4;
//! Castellanos, Montiel, Neira, Tardós 1999).
//!
//! Per step k:
//! 1. prediction `x_WR ← x_WR ⊕ u_k` with the odometric increment and its covariance
//!    (implausible increments — jumps, zeros while moving — replaced by the previous one
//!    with a wide covariance); with [`LaserEkfOptions::scan_match`] (real logs) `u_k` is the
//!    point-to-line ICP of the scan against a keyframe scan, the odometric increment its
//!    prior ([`cps_laser::ScanMatcher`]);
//! 2. the scan is segmented into wall segments (edge entities relative to the robot);
//! 3. each local segment is paired with the map segments by the edge–edge constraint
//!    `f = (y, φ)_{EG} = 0`, Mahalanobis distance against `χ²₂`, plus an overlap test on the
//!    segments' extents (a collinear wall elsewhere is not the same wall); the strategy is
//!    nearest neighbour or JCBB; when fewer than two segments pair, the association is
//!    retried with an inflated prediction ([`LaserEkfOptions::recovery_inflation`]);
//! 4. the EKF update with all pairings at once (the map's cross-covariances correct every
//!    feature), extents of the paired map segments grown; the joint NIS is recorded;
//! 5. unpaired segments long enough are added to the map with their full cross-covariance
//!    (optionally not when they lie on an existing map segment,
//!    [`LaserEkfOptions::duplicate_distance`]); a new segment not paired again within
//!    [`LaserEkfOptions::confirm_steps`] is removed.

use cps_association::{
    ChiSquareGate, CompatibilityMatrix, EntityModel, EntityModelOptions, JcbbOptions,
    Linearization, MapFeature, PairingModel, jcbb, nearest_neighbour, unique_candidate,
};
use cps_dataset::Dataset;
use cps_filters::{ObservedEntity, PairingObs, SpMap};
use cps_laser::{Scan, SegmentationOptions, Segmenter};
use cps_spmodel::{Location, Segment, normalize_angle};
use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::{
    Association, ExperimentError, RecoveryPolicy, initial_location, odometry_increment,
    odometry_noise, recover_association, step_err,
};
use crate::eval::{Innovation, StepEstimate, robot_covariance_world};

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
    /// recess or mixed pixel biases every scan alike), and for the EKF-SLAM linearisation
    /// inconsistency: without floors the innovations are consistent (NIS per dof 0.998 over
    /// 100 runs) while the state is not (ANEES 5.08, growing from the first steps: a heading
    /// error committed while the map is young stays in it). Default 1.7 mm (with 0.85 mrad
    /// for the angle): the values that bring the simulated lab's ANEES over 300 Monte Carlo
    /// runs to 2.98 against [2.97, 3.03] (1.5 mm / 0.8 mrad gives 3.14, 1.1 mm / 0.55 mrad
    /// 3.61; docs/montecarlo.md). [`LaserEkfOptions::real_log`] uses 3 mm and 0.1°.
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
    /// Largest plausible speed (m/s): a larger logged odometric increment is a glitch and is
    /// replaced by the previous increment (constant velocity) with a wide covariance.
    pub max_speed: f64,
    /// Largest plausible turn rate (rad/s), as `max_speed` (the MIT log's 85° jump).
    pub max_turn_rate: f64,
    /// Odometry lag: σ of the increment's error added as this fraction of the increment
    /// (translation and rotation; 0.1 s lag at 4.7 scans/s ≈ 0.5). Default 0 (a dataset
    /// whose odometry is synchronous, as the simulator's); [`LaserEkfOptions::real_log`]
    /// sets 0.5.
    pub lag_fraction: f64,
    /// σ (m) added to a replaced increment's translation.
    pub replaced_sigma_translation: f64,
    /// σ (rad) added to a replaced increment's rotation.
    pub replaced_sigma_rotation: f64,
    /// Correct the prediction with a quick scan-to-map alignment before the EKF update.
    /// Default `false`; [`LaserEkfOptions::real_log`] turns it on. On the simulated lab it
    /// hurts (over 8 seeds RMS 0.5–1 cm without it and 3–16 cm with it, with the lag
    /// widening): the aligned prediction is treated as if it were the odometric one, so its
    /// error is correlated with the update that follows.
    pub align: bool,
    /// Gauss–Newton iterations of the alignment.
    pub align_iterations: usize,
    /// Correspondence distance (m) of a scan point to a map segment (2× in the first
    /// iteration, shrinking to 1×).
    pub align_max_distance: f64,
    /// Huber threshold (m) of the alignment residuals.
    pub align_huber: f64,
    /// σ (m) of a scan point's distance to its wall in the alignment.
    pub align_sigma: f64,
    /// Fewest matched points for the alignment to be used.
    pub align_min_points: usize,
    /// Use every n-th beam in the alignment.
    pub align_beam_stride: usize,
    /// Longest range (m) used in the alignment.
    pub align_max_range: f64,
    /// A map segment is a pairing candidate of a local one if the local endpoint nearer to
    /// its line lies within this distance (m) …
    pub candidate_distance: f64,
    /// … and their directions differ by less than this (rad).
    pub candidate_angle: f64,
    /// Predict with point-to-line ICP of each scan against the previous one
    /// ([`cps_laser::ScanMatcher`]), the robust odometric increment as the prior, instead of
    /// the odometric increment alone. Default `false` (the paper's filter predicts from
    /// odometry); [`LaserEkfOptions::real_log`] turns it on.
    pub scan_match: bool,
    /// Options of the scan matcher.
    pub icp: cps_laser::IcpOptions,
    /// Scans are matched against a keyframe scan, which is replaced by the current scan
    /// once the robot is farther than this from it (m) …
    pub keyframe_distance: f64,
    /// … or has turned more than this (rad) since it; (0, 0) matches every scan against the
    /// previous one. Matching against a keyframe keeps the increments' errors from adding up
    /// as a random walk while the keyframe lasts.
    pub keyframe_angle: f64,
    /// σ (m) added in quadrature to the translation of a scan-matched increment, per metre
    /// travelled, for the errors the information form does not see (correlated residuals,
    /// the unmodelled motion during a scan) … Small: consecutive matches against one
    /// keyframe share most of their error, which cancels in the increment (on the MIT log,
    /// floors of 3 mm / 1 % let the map updates jitter the robot by ≈ 4 mm per step and
    /// raised the relative-pose error from 0.030 to 0.032 m).
    pub icp_sigma_translation_per_metre: f64,
    /// … and a floor (m) …
    pub icp_sigma_translation_floor: f64,
    /// … and the same for the rotation, per radian turned …
    pub icp_sigma_rotation_per_radian: f64,
    /// … and its floor (rad).
    pub icp_sigma_rotation_floor: f64,
    /// An unpaired local segment is not added to the map when a map segment lies within
    /// this distance (m) of its line, overlapping it, with directions within
    /// `duplicate_angle`: it is the same wall seen again with a pairing the gate refused,
    /// and a second copy would split the wall's later pairings between the two.
    pub duplicate_distance: f64,
    /// See `duplicate_distance` (rad).
    pub duplicate_angle: f64,
    /// When fewer than `recovery_min_pairings` local segments pair although the map has
    /// candidates for them, the step's odometry covariance is added again
    /// `recovery_inflation^a − 1` times at attempt a (up to `recovery_attempts`) and the
    /// association retried; an inflated state is kept only if more segments pair
    /// (`experiments::recover_association`, shared with the monocular EIF). ≤ 1 disables
    /// it. The
    /// simulated odometry's heading errors have a heavy tail (2.5 % of the steps beyond 3σ,
    /// up to 5σ, from the per-run wheel scale errors): without the retry such a step pairs
    /// nothing, adds the walls again as new features, and the filter goes on, confident,
    /// against the wrong copies.
    pub recovery_inflation: f64,
    /// See `recovery_inflation`.
    pub recovery_attempts: usize,
    /// The recovery is tried when fewer segments than this paired (and at least two more
    /// were seen).
    pub recovery_min_pairings: usize,
}

impl LaserEkfOptions {
    /// The options for a real log with odometry glitches and lag (the MIT CSAIL CARMEN log):
    /// the lag widening of the odometry covariance and the scan-matching prediction on, and
    /// the segment covariance floors of real scans (3 mm, 0.1°).
    pub fn real_log() -> Self {
        Self {
            lag_fraction: 0.5,
            scan_match: true,
            // Real scans carry errors the per-scan fit does not see (surface texture, mixed
            // pixels, 1 cm range quantisation): wider floors than the simulator's.
            sigma_y_floor: 0.003,
            sigma_phi_floor: 0.1f64.to_radians(),
            // The scan matcher's prediction has no heavy tail to recover from (on the MIT
            // log the recovery costs 0.2 mm and 0.01° of relative error).
            recovery_inflation: 1.0,
            ..Self::default()
        }
    }

    /// The default options for the dataset: [`LaserEkfOptions::real_log`] for an imported
    /// CARMEN log, [`LaserEkfOptions::default`] otherwise.
    pub fn for_dataset(ds: &Dataset) -> Self {
        if ds.manifest.source.kind == cps_dataset::SourceKind::Carmen {
            Self::real_log()
        } else {
            Self::default()
        }
    }
}

impl Default for LaserEkfOptions {
    fn default() -> Self {
        Self {
            association: Association::Jcbb,
            alpha: 0.01,
            min_length: 0.3,
            min_new_length: 0.5,
            overlap_margin: 0.5,
            sigma_y_floor: 0.0017,
            sigma_phi_floor: 0.00085,
            confirm_steps: 3,
            pre_gate: false,
            segmentation: SegmentationOptions::default(),
            max_speed: 2.0,
            max_turn_rate: 2.0,
            lag_fraction: 0.0,
            replaced_sigma_translation: 0.2,
            replaced_sigma_rotation: 0.3,
            align: false,
            align_iterations: 8,
            align_max_distance: 0.2,
            align_huber: 0.05,
            align_sigma: 0.05,
            align_min_points: 20,
            align_beam_stride: 3,
            align_max_range: 20.0,
            candidate_distance: 1.0,
            candidate_angle: 0.6,
            scan_match: false,
            icp: cps_laser::IcpOptions::default(),
            keyframe_distance: 0.5,
            keyframe_angle: 0.2,
            icp_sigma_translation_per_metre: 0.003,
            icp_sigma_translation_floor: 0.0005,
            icp_sigma_rotation_per_radian: 0.003,
            icp_sigma_rotation_floor: 0.0002,
            duplicate_distance: 0.0,
            duplicate_angle: 0.0,
            recovery_inflation: 4.0,
            recovery_attempts: 2,
            recovery_min_pairings: 2,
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
    /// The joint NIS of the step's update (`None` when nothing was fused).
    pub innovation: Option<Innovation>,
    /// Association retries with an inflated prediction covariance that were kept (see
    /// [`LaserEkfOptions::recovery_inflation`]).
    pub recoveries: usize,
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

/// Where an observed segment (world frame: endpoints `a`, `b`, direction `phi`) lies against
/// a map segment `m`: the one geometry the candidate selection, the overlap test of the
/// pairing model and the duplicate-wall guard share.
#[derive(Debug, Clone, Copy)]
struct Placement {
    /// Its extent along `m`'s line overlaps `m`'s extent widened by the margin on each side.
    overlaps: bool,
    /// Distance of its nearer endpoint from `m`'s line (m).
    near: f64,
    /// Distance of its farther endpoint from `m`'s line (m).
    far: f64,
    /// |angle| between its direction and `m`'s (rad, in [0, π]).
    angle: f64,
}

fn placement(a: &Vector2<f64>, b: &Vector2<f64>, phi: f64, m: &Segment, margin: f64) -> Placement {
    let l = m.edge.loc;
    let (pa, pb) = (l.inverse_transform_point(a), l.inverse_transform_point(b));
    let (lo, hi) = (pa.x.min(pb.x), pa.x.max(pb.x));
    Placement {
        overlaps: hi >= m.start - margin && lo <= m.end + margin,
        near: pa.y.abs().min(pb.y.abs()),
        far: pa.y.abs().max(pb.y.abs()),
        angle: normalize_angle(phi - l.phi).abs(),
    }
}

/// An observed segment in the world frame at the current robot estimate: endpoints and
/// direction.
type WorldSegment = (Vector2<f64>, Vector2<f64>, f64);

fn to_world(x_wr: &Location, s: &Segment) -> WorldSegment {
    let (a, b) = s.endpoints();
    (
        x_wr.transform_point(&a),
        x_wr.transform_point(&b),
        x_wr.compose(&s.edge.loc).phi,
    )
}

/// A pairing model for segments: the SPmodel edge–edge model plus an overlap test of the
/// extents.
struct SegmentModel {
    inner: EntityModel,
    /// Observed segments in the world frame (at the current robot estimate).
    obs_world: Vec<WorldSegment>,
    /// Map segments (world frame).
    map: Vec<Segment>,
    margin: f64,
}

impl SegmentModel {
    fn overlaps(&self, i: usize, j: usize) -> bool {
        let (Some((a, b, phi)), Some(s)) = (self.obs_world.get(i), self.map.get(j)) else {
            return false;
        };
        placement(a, b, *phi, s, self.margin).overlaps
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
    Ok(Some(rec.to_scan(sensor)))
}

/// `diag(σxy², σxy², σφ²)`: an isotropic position and a heading variance.
fn diag_xy_phi(sxy: f64, sphi: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(sxy * sxy, sxy * sxy, sphi * sphi))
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

/// True if the local segment `s` (robot frame, robot at `x_wr`) lies on one of the map
/// segments (see [`LaserEkfOptions::duplicate_distance`]).
fn duplicates_a_wall(
    x_wr: &Location,
    s: &Segment,
    map: &[Segment],
    opts: &LaserEkfOptions,
) -> bool {
    let (a, b, phi) = to_world(x_wr, s);
    map.iter().any(|m| {
        let p = placement(&a, &b, phi, m, 0.0);
        p.overlaps && p.far < opts.duplicate_distance && p.angle < opts.duplicate_angle
    })
}

/// Pairs the local segments with the map (see the module docs, step 3): `(pairing, number of
/// candidate map segments)`, the counts added to `record`.
fn associate(
    map: &SpMap,
    local: &[Segment],
    gate: &ChiSquareGate,
    opts: &LaserEkfOptions,
    record: &mut LaserStep,
    k: usize,
) -> Result<(Vec<Option<usize>>, usize), ExperimentError> {
    let err = step_err(k);
    let x_wr = map.robot();
    // Association against the map features near the local segments, in a reduced
    // state [robot, candidates] (block accessors: no O(n²) copy of the covariance).
    let mut pairing: Vec<Option<usize>> = vec![None; local.len()];
    let mut candidates = 0;
    if !map.is_empty() && !local.is_empty() {
        let obs_world: Vec<WorldSegment> = local.iter().map(|s| to_world(&x_wr, s)).collect();
        let mut cand = Vec::new();
        let mut segs = Vec::new();
        for j in 0..map.len() {
            let sg = map.segment(j).map_err(|e| err(&e))?;
            let near = obs_world.iter().any(|(a, b, phi)| {
                let p = placement(a, b, *phi, &sg, opts.overlap_margin);
                p.overlaps && p.near < opts.candidate_distance && p.angle < opts.candidate_angle
            });
            if near {
                cand.push(j);
                segs.push(sg);
            }
        }
        candidates = cand.len();
        if !cand.is_empty() {
            let dim = 3 + 2 * cand.len();
            let mut p = DMatrix::zeros(dim, dim);
            let rc = map.robot_cov();
            p.view_mut((0, 0), (3, 3)).copy_from(&rc);
            let mut features = Vec::with_capacity(cand.len());
            for (a, &j) in cand.iter().enumerate() {
                let oa = 3 + 2 * a;
                let ent = map.feature_entity(j).map_err(|e| err(&e))?;
                let rf = map.robot_feature_cross(j).map_err(|e| err(&e))?;
                p.view_mut((0, oa), (3, 2)).copy_from(&rf);
                p.view_mut((oa, 0), (2, 3)).copy_from(&rf.transpose());
                p.view_mut((oa, oa), (2, 2)).copy_from(&ent.cov);
                for (b, &i) in cand.iter().enumerate().take(a) {
                    let ob = 3 + 2 * b;
                    let fc = map.feature_cross(j, i).map_err(|e| err(&e))?;
                    p.view_mut((oa, ob), (2, 2)).copy_from(&fc);
                    p.view_mut((ob, oa), (2, 2)).copy_from(&fc.transpose());
                }
                features.push(MapFeature::in_state(ent, oa));
            }
            let observations = local.iter().map(|s| s.edge.clone()).collect();
            let inner = EntityModel::new(x_wr, Some(0), observations, features, dim)
                .map_err(|e| err(&e))?
                .with_options(EntityModelOptions {
                    pre_gate: opts.pre_gate,
                    ..EntityModelOptions::default()
                });
            let model = SegmentModel {
                inner,
                obs_world,
                map: segs,
                margin: opts.overlap_margin,
            };
            let compat = CompatibilityMatrix::compute(&model, &p, gate).map_err(|e| err(&e))?;
            record.tested += compat.tested;
            record.pre_gated += compat.pre_gated + map.len() - cand.len();
            record.compatible += compat.candidates.iter().map(Vec::len).sum::<usize>();
            let hyp = match opts.association {
                Association::NearestNeighbour => nearest_neighbour(&compat, &p, gate),
                Association::Jcbb => {
                    jcbb(&compat, &p, gate, &JcbbOptions::default()).map(|r| r.hypothesis)
                }
                Association::UniqueCandidate => {
                    unique_candidate(&compat, &p, gate, Default::default())
                }
            }
            .map_err(|e| err(&e))?;
            pairing = hyp
                .pairing
                .iter()
                .map(|o| o.and_then(|a| cand.get(a).copied()))
                .collect();
        }
    }
    Ok((pairing, candidates))
}

/// Runs the laser SPmap experiment on a dataset.
///
/// # Errors
/// [`ExperimentError`] for a dataset without laser data or a step whose data cannot be used.
pub fn run(ds: &Dataset, opts: &LaserEkfOptions) -> Result<LaserEkfResult, ExperimentError> {
    run_with_progress(ds, opts, &mut |_, _| {})
}

/// How the prediction of a step was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Increment {
    /// The odometric increment as logged.
    Odometry,
    /// The logged increment was implausible (a jump, or zero while moving): the previous
    /// increment (constant velocity) with an inflated covariance.
    Replaced,
}

/// The robust odometric increment of step `k` (see [`LaserEkfOptions::max_speed`]): the
/// logged one with its covariance widened for the lag, or, when it is implausible, the
/// previous increment with a wide covariance.
fn robust_increment(
    ds: &Dataset,
    k: usize,
    previous: &Location,
    opts: &LaserEkfOptions,
) -> (Location, Matrix3<f64>, Increment) {
    let (u, q) = odometry_increment(ds, k);
    let dt = (ds.trajectory[k].time - ds.trajectory[k - 1].time).max(0.0);
    let d = u.x.hypot(u.y);
    let moving = previous.x.hypot(previous.y) > 1e-3 || previous.phi.abs() > 1e-3;
    let zero = d < 1e-9 && u.phi.abs() < 1e-9;
    let jump = d > opts.max_speed * dt + 0.05 || u.phi.abs() > opts.max_turn_rate * dt + 0.05;
    let lag = |u: &Location, q: Matrix3<f64>| {
        let f = opts.lag_fraction;
        let st = f * u.x.hypot(u.y);
        let sr = f * u.phi.abs();
        q + diag_xy_phi(st, sr)
    };
    if jump || (zero && moving) {
        let qp = odometry_noise(ds).covariance(previous);
        let st = opts.replaced_sigma_translation;
        let sr = opts.replaced_sigma_rotation;
        let q = lag(previous, qp) + diag_xy_phi(st, sr);
        (*previous, q, Increment::Replaced)
    } else {
        (u, lag(&u, q), Increment::Odometry)
    }
}

/// A map segment prepared for the point-to-segment alignment: an endpoint, the unit
/// direction, the unit normal and the length.
struct AlignSegment {
    a: Vector2<f64>,
    dir: Vector2<f64>,
    normal: Vector2<f64>,
    length: f64,
}

/// Quick scan-to-map alignment (Gauss–Newton, point-to-segment, Huber weights) of the scan
/// points `pts` (robot frame) against the map segments, with the prediction `x0` and its
/// world-frame covariance `p0` as a prior (so that a corridor's unconstrained direction stays
/// at the prediction). Returns the aligned location and the number of inlier points, or
/// `None` if too few points found a segment.
fn align_to_map(
    x0: &Location,
    p0: &Matrix3<f64>,
    pts: &[Vector2<f64>],
    segs: &[AlignSegment],
    opts: &LaserEkfOptions,
) -> Option<(Location, usize)> {
    let prior = (p0 + Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, 1e-7))).try_inverse()?;
    let mut x = *x0;
    let mut inliers = 0;
    let iters = opts.align_iterations.max(1);
    for it in 0..iters {
        // Correspondence distance shrinks from 2× to 1× the option over the iterations.
        let dmax = opts.align_max_distance * (2.0 - it as f64 / (iters - 1).max(1) as f64);
        let (s, c) = x.phi.sin_cos();
        let mut h = Matrix3::<f64>::zeros();
        let mut g = Vector3::<f64>::zeros();
        inliers = 0;
        for p in pts {
            let pw = Vector2::new(x.x + c * p.x - s * p.y, x.y + s * p.x + c * p.y);
            let mut best: Option<(f64, &AlignSegment)> = None;
            for sg in segs {
                let v = pw - sg.a;
                let t = v.dot(&sg.dir);
                if t < -opts.overlap_margin * 0.5 || t > sg.length + opts.overlap_margin * 0.5 {
                    continue;
                }
                let r = v.dot(&sg.normal);
                if r.abs() < dmax && best.is_none_or(|(b, _)| r.abs() < b.abs()) {
                    best = Some((r, sg));
                }
            }
            let Some((r, sg)) = best else { continue };
            inliers += 1;
            let w = if r.abs() <= opts.align_huber {
                1.0
            } else {
                opts.align_huber / r.abs()
            };
            // ∂pw/∂φ = (−(pw_y − y), pw_x − x).
            let dphi = Vector2::new(-(pw.y - x.y), pw.x - x.x);
            let j = Vector3::new(sg.normal.x, sg.normal.y, sg.normal.dot(&dphi));
            let wn = w / (opts.align_sigma * opts.align_sigma);
            h += j * j.transpose() * wn;
            g += j * (r * wn);
        }
        if inliers < opts.align_min_points {
            return None;
        }
        let dx = Vector3::new(x.x - x0.x, x.y - x0.y, normalize_angle(x.phi - x0.phi));
        let hh = h + prior;
        let step = hh.try_inverse()? * -(g + prior * dx);
        x = Location::new(x.x + step.x, x.y + step.y, normalize_angle(x.phi + step.z));
        if step.x.hypot(step.y) < 1e-4 && step.z.abs() < 1e-5 {
            break;
        }
    }
    Some((x, inliers))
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
    let mut previous_u = Location::identity();
    let mut points = Vec::new();
    let mut align_pts: Vec<Vector2<f64>> = Vec::new();
    let mut matcher = cps_laser::ScanMatcher::new(opts.icp.clone()).map_err(|e| step_err(0)(&e))?;
    // The keyframe scan, the current frame in it and that location's covariance.
    let mut reference: Option<(cps_laser::ReferenceScan, Location, Matrix3<f64>)> = None;
    let mut matched_now: Option<(Location, Matrix3<f64>)> = None;
    let mut scan_pts: Vec<Vector2<f64>> = Vec::new();
    let mut last_q: Option<Matrix3<f64>> = None;
    for k in 0..ds.trajectory.len() {
        let err = step_err(k);
        let scan = scan_of(ds, k)?;
        if opts.scan_match {
            scan_pts.clear();
            if let Some(scan) = &scan
                && scan.points_into(&mut points).is_ok()
            {
                scan_pts.extend(points.iter().map(|p| p.pos));
            }
        }
        if k > 0 {
            let (mut u, mut q, kind) = robust_increment(ds, k, &previous_u, opts);
            let mut matched: Option<(Location, Matrix3<f64>)> = None;
            if opts.scan_match
                && let Some((r, x_kp, c_kp)) = &reference
                && !scan_pts.is_empty()
            {
                // Prior of the current frame in the keyframe's: x_kp ⊕ u, its perturbation's
                // covariance J C_kp Jᵀ + Q, J the SPmodel's differential Jacobian of u⁻¹
                // (d ⊕ u = u ⊕ J d moves d into the new frame).
                let ad = cps_spmodel::differential_jacobian(&u.inverse());
                let x0 = x_kp.compose(&u);
                let q0 = ad * c_kp * ad.transpose() + q;
                if let Ok(m) = matcher.align(r, &scan_pts, &x0, Some(&q0)) {
                    let inc = x_kp.relative(&m.x_ab);
                    let d = inc.x.hypot(inc.y);
                    let st =
                        opts.icp_sigma_translation_per_metre * d + opts.icp_sigma_translation_floor;
                    let sr = opts.icp_sigma_rotation_per_radian * inc.phi.abs()
                        + opts.icp_sigma_rotation_floor;
                    // The increment's covariance: that of one match (the keyframe's own
                    // error is common to consecutive matches and cancels in their increment).
                    let c_inc = if x_kp.x.hypot(x_kp.y) < 1e-12 && x_kp.phi.abs() < 1e-12 {
                        m.cov
                    } else {
                        (m.cov + ad * c_kp * ad.transpose()) * 0.5
                    };
                    u = inc;
                    q = c_inc + diag_xy_phi(st, sr);
                    matched = Some((m.x_ab, m.cov));
                }
            }
            // The corrected prediction: align the scan to the map from the odometric
            // prediction, with the increment's covariance as the prior.
            if opts.align
                && map.len() >= 2
                && let Some(scan) = &scan
            {
                {
                    let x_prev = map.robot();
                    let x_pred = x_prev.compose(&u);
                    let p_pred = robot_covariance_world(&x_pred, &q);
                    if scan.points_into(&mut points).is_ok() {
                        align_pts.clear();
                        align_pts.extend(
                            points
                                .iter()
                                .step_by(opts.align_beam_stride.max(1))
                                .filter(|p| p.range <= opts.align_max_range)
                                .map(|p| p.pos),
                        );
                        let mut segs = Vec::with_capacity(map.len());
                        for j in 0..map.len() {
                            let sg = map.segment(j).map_err(|e| err(&e))?;
                            let (a, b) = sg.endpoints();
                            let l = (b - a).norm();
                            if l < 1e-6 {
                                continue;
                            }
                            let dir = (b - a) / l;
                            // Only segments that a beam from here can reach.
                            let v = Vector2::new(x_pred.x, x_pred.y) - a;
                            let t = v.dot(&dir).clamp(0.0, l);
                            if (v - dir * t).norm() > opts.align_max_range + 1.0 {
                                continue;
                            }
                            segs.push(AlignSegment {
                                a,
                                dir,
                                normal: Vector2::new(-dir.y, dir.x),
                                length: l,
                            });
                        }
                        if let Some((x_al, _)) =
                            align_to_map(&x_pred, &p_pred, &align_pts, &segs, opts)
                        {
                            u = x_prev.relative(&x_al);
                        }
                    }
                }
            }
            map.predict(u, q).map_err(|e| err(&e))?;
            last_q = Some(q);
            matched_now = matched;
            previous_u = match kind {
                Increment::Odometry => odometry_increment(ds, k).0,
                Increment::Replaced => previous_u,
            };
        }
        if opts.scan_match && !scan_pts.is_empty() {
            // Keep the keyframe while the robot is near it; otherwise this scan replaces it.
            match (matched_now.take(), &mut reference) {
                (Some((x, c)), Some(r))
                    if x.x.hypot(x.y) < opts.keyframe_distance
                        && x.phi.abs() < opts.keyframe_angle =>
                {
                    r.1 = x;
                    r.2 = c;
                }
                _ => {
                    reference = cps_laser::ReferenceScan::new(&scan_pts, &opts.icp)
                        .ok()
                        .map(|r| (r, Location::identity(), Matrix3::zeros()));
                }
            }
        } else {
            reference = None;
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
            innovation: None,
            recoveries: 0,
        };
        if let Some(scan) = &scan {
            let feats = segmenter.segment(scan).map_err(|e| err(&e))?;
            let local: Vec<Segment> = feats
                .segments
                .iter()
                .map(|s| &s.segment)
                .filter(|s| s.length() >= opts.min_length)
                .map(|s| with_floor(s, opts))
                .collect();
            record.segments = local.len();
            let (mut pairing, candidates) = associate(&map, &local, &gate, opts, &mut record, k)?;
            // Recovery: fewer than `recovery_min_pairings` segments paired although the map
            // has candidates for them (see `LaserEkfOptions::recovery_inflation`).
            if let Some(q) = last_q {
                let paired_now = |p: &Vec<Option<usize>>| p.iter().filter(|o| o.is_some()).count();
                record.recoveries += recover_association(
                    &mut map,
                    &mut pairing,
                    RecoveryPolicy {
                        q,
                        inflation: opts.recovery_inflation,
                        attempts: opts.recovery_attempts,
                    },
                    |p| {
                        candidates > 0
                            && paired_now(p) < opts.recovery_min_pairings
                            && local.len() >= paired_now(p) + 2
                    },
                    paired_now,
                    |m: &mut SpMap, dq| m.predict(Location::identity(), dq).map_err(|e| err(&e)),
                    |m: &SpMap| Ok(associate(m, &local, &gate, opts, &mut record, k)?.0),
                )?;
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
                let rep = map.update(&obs).map_err(|e| err(&e))?;
                record.innovation = Some(Innovation {
                    nis: rep.mahalanobis2,
                    dof: rep.dim,
                });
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
            // New segments: unpaired, long enough, and not lying on an existing map segment
            // (a second copy of a wall would take the pairings of the first).
            let x_now = map.robot();
            let mut map_segs = Vec::new();
            if opts.duplicate_distance > 0.0 {
                for j in 0..map.len() {
                    map_segs.push(map.segment(j).map_err(|e| err(&e))?);
                }
            }
            let new: Vec<ObservedEntity> = local
                .iter()
                .enumerate()
                .filter(|(i, s)| pairing[*i].is_none() && s.length() >= opts.min_new_length)
                .filter(|(_, s)| !duplicates_a_wall(&x_now, s, &map_segs, opts))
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
        estimates.push(StepEstimate::of_step(ds, k, map.robot(), &map.robot_cov()));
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
