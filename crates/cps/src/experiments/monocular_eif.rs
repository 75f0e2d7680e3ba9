//! Experiment 1: robot localization from monocular vertical edges with an a priori map
//! (paper §3), with the Extended Information Filter and implicit measurement equations.
//!
//! Per step k:
//! 1. prediction `x_WR ← x_WR ⊕ u_k` with the odometric increment and its covariance;
//! 2. vertical edges are extracted from the central camera's image and undistorted with its
//!    Tsai model; each becomes a projection ray in the robot frame, an edge entity with
//!    `p = (dy, dφ)` and `σ_θ` from the column's uncertainty;
//! 3. rays are paired with the map's vertical edges (points): `f = y_EP = 0` (the point lies
//!    on the ray, in front of the camera), Mahalanobis distance against `χ²₁`;
//! 4. the paper's strategy: the rays with exactly one compatible map point are fused with the
//!    iterated EIF; compatibility is recomputed with the improved estimate and the process
//!    repeats until no ray has a unique candidate (nearest neighbour or JCBB, the default,
//!    can be chosen instead, in one shot). When a hypothesis pairs at most half of the rays,
//!    the association is retried with a widened prediction
//!    (`experiments::recover_association`, [`MonocularEifOptions::recovery_fraction`]); an
//!    iterated update that does not converge is replaced by one plain EIF update
//!    ([`MonocularStep::unconverged`]).

use std::path::Path;

use cps_association::{
    ChiSquareGate, CompatibilityMatrix, EntityModel, Hypothesis, JcbbOptions, MapFeature,
    Termination, UniqueCandidate, jcbb, jcbb_relinearized, nearest_neighbour,
};
use cps_dataset::{CameraSensor, Dataset};
use cps_filters::{FilterError, IteratedOptions, MapPairingObs, ObservedEntity, RobotEif};
use cps_spmodel::{Location, UncertainLocation};
use cps_vision::camera::Camera;
use cps_vision::edges::{EdgeDetector, EdgeOptions, edge_ray_in_robot, to_gray};
use nalgebra::{Matrix3, Vector2};
use serde::{Deserialize, Serialize};

use super::{
    Association, ExperimentError, RecoveryPolicy, initial_location, odometry_increment,
    recover_association, step_err, to_dyn,
};
use crate::eval::{Innovation, StepEstimate, robot_covariance_world};

/// Options of the monocular experiment.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MonocularEifOptions {
    /// Association strategy. Default JCBB: on the CPS-like dataset the paper's unique-candidate
    /// rounds stall once the prediction is uncertain enough for every ray to have two
    /// candidates (see docs/experiments.md); `run-all` reports both.
    pub association: Association,
    /// Significance level α of the χ² gates (individual and joint). Default 0.001: at 0.01
    /// the true pairings fail the individual gate at ≈ 1 % of the steps (a 2.6σ heading
    /// error of the prediction), and JCBB then fuses a small wrong hypothesis that happens
    /// to be compatible; over 20 Monte Carlo runs 0.001 removed every over-confident run
    /// (docs/montecarlo.md).
    pub alpha: f64,
    /// Name of the camera to use; `None` takes the one named `central`/`center`, else the
    /// middle one of the rig.
    pub camera: Option<String>,
    /// A floor on the bearing standard deviation (rad) for errors the column σ does not
    /// cover (rig calibration, vertical alignment, the detector's bias at blurred corners).
    /// Default 0.025°: the line fit's σ is far smaller, and on the simulator the right
    /// pairings' bearing residuals at the true location are ≈ 0.03° RMS, map error
    /// included (docs/montecarlo.md).
    pub bearing_sigma_floor: f64,
    /// Minimum edge length (px) to be used.
    pub min_edge_length: f64,
    /// Map points farther than this from the robot (m) are not considered.
    pub max_range: f64,
    /// Use the a priori map's walls to keep only the map points visible from the predicted
    /// camera location (not occluded, inside the field of view widened by
    /// `fov_margin`). Without walls in the map, every point in range is a candidate.
    pub visibility: bool,
    /// Margin (rad) added to each side of the camera's horizontal field of view.
    pub fov_margin: f64,
    /// Edge extraction options.
    pub edges: EdgeOptions,
    /// Iterated EIF options. Default: at most 20 iterations, stop when the correction is
    /// below 1e-5 (m and rad: 10 µm, 0.0006°, two orders below the estimate's σ). A
    /// fusion that does not converge (a hypothesis with wrong pairings can leave the
    /// iteration cycling) is done as one plain EIF update instead and counted in
    /// [`MonocularStep::unconverged`]; the run goes on.
    pub iterated: IteratedOptions,
    /// JCBB search budget and order.
    pub jcbb: JcbbOptions,
    /// Extra JCBB passes re-linearised at the estimate corrected by the previous pass's
    /// hypothesis (`cps_association::jcbb_relinearized`); 0 for plain JCBB.
    pub relinearized_passes: usize,
    /// Association recovery: when the JCBB (or nearest-neighbour) hypothesis pairs at most
    /// this share of the step's rays (with at least 4 rays), the prediction's
    /// covariance is inflated by `recovery_inflation` and the association retried; the
    /// inflated state is kept only if more rays pair. 0 disables it. A heading error beyond
    /// the gate (seed 54 of the Monte Carlo study: −3.0° at σ 0.9°) leaves the true pairings
    /// individually incompatible, and a small wrong hypothesis would be fused instead.
    pub recovery_fraction: f64,
    /// Factor on the prediction covariance per recovery attempt: attempt a adds the step's
    /// odometry covariance `recovery_inflation^a − 1` times
    /// (`experiments::recover_association`, shared with the laser EKF).
    pub recovery_inflation: f64,
    /// Recovery attempts at most.
    pub recovery_attempts: usize,
}

impl Default for MonocularEifOptions {
    fn default() -> Self {
        Self {
            association: Association::Jcbb,
            alpha: 0.001,
            camera: None,
            bearing_sigma_floor: 0.025f64.to_radians(),
            min_edge_length: 40.0,
            max_range: 15.0,
            visibility: true,
            fov_margin: 5f64.to_radians(),
            edges: EdgeOptions::default(),
            iterated: IteratedOptions {
                max_iterations: 20,
                tolerance: 1e-5,
            },
            jcbb: JcbbOptions::default(),
            relinearized_passes: 0,
            recovery_fraction: 0.5,
            recovery_inflation: 4.0,
            recovery_attempts: 2,
        }
    }
}

/// One ray of a step, for the report and the paper's Fig. 6.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RayRecord {
    /// Bearing of the ray in the robot frame (rad).
    pub bearing: f64,
    /// Standard deviation of the bearing (rad).
    pub sigma: f64,
    /// The map vertical edge (id) it was paired with.
    pub paired_with: Option<u32>,
    /// Fusion round in which it was paired (0-based).
    pub round: Option<usize>,
    /// For a pairing: its bearing residual at the true location, in σ (`|y| / σ_y`); large
    /// values flag a wrong pairing. `None` without ground truth.
    pub residual_at_truth: Option<f64>,
}

/// What happened at one step.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MonocularStep {
    /// Step index.
    pub step: usize,
    /// Vertical edges extracted.
    pub edges: usize,
    /// Pairings fused.
    pub paired: usize,
    /// Fusion rounds.
    pub rounds: usize,
    /// Map points considered (in range and, with visibility, visible).
    pub candidates: usize,
    /// Individually compatible (ray, point) pairs before the first fusion.
    pub compatible: usize,
    /// Rays with more than one compatible point before the first fusion.
    pub ambiguous: usize,
    /// Pairings whose residual at the true location exceeds 3σ (likely wrong).
    pub suspect: usize,
    /// The predicted location before fusion.
    pub predicted: Location,
    /// Standard deviations (x, y, φ; world frame) of the prediction.
    #[serde(default)]
    pub predicted_sigma: [f64; 3],
    /// The estimate after fusion.
    pub estimate: Location,
    /// The camera's location on the robot.
    pub x_rc: Location,
    /// The rays.
    pub rays: Vec<RayRecord>,
    /// The joint NIS of the pairings fused at the step, at the prior linearisation point
    /// (see [`joint_innovation`]); with the unique-candidate rounds, the sum over the rounds
    /// (each round's innovation is independent of the previous ones). `None` when nothing
    /// was fused.
    #[serde(default)]
    pub innovation: Option<Innovation>,
    /// JCBB: interpretation-tree nodes visited (`None` for the other strategies).
    #[serde(default)]
    pub jcbb_nodes: Option<u64>,
    /// JCBB: whether the search completed within its budget.
    #[serde(default)]
    pub jcbb_complete: Option<bool>,
    /// Association retries with an inflated prediction that were kept (see
    /// [`MonocularEifOptions::recovery_fraction`]).
    #[serde(default)]
    pub recoveries: usize,
    /// Fusions whose iterated update did not converge within
    /// [`MonocularEifOptions::iterated`] and were done as one plain EIF update at the
    /// prediction instead (a hypothesis with wrong pairings can leave the iteration
    /// cycling). 0 at almost every step.
    #[serde(default)]
    pub unconverged: usize,
}

/// The result of the monocular experiment.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MonocularEifResult {
    /// Per-step estimates for the evaluation.
    pub estimates: Vec<StepEstimate>,
    /// Per-step details.
    pub steps: Vec<MonocularStep>,
    /// The camera used.
    pub camera: String,
    /// The strategy used.
    pub association: Association,
}

/// The 2D location of a camera on the robot: the optical centre projected on the floor plane
/// and the heading of the optical axis, in metres. The camera's "world" frame is the robot
/// frame (x forward, y left, z up) in millimetres, as [`CameraSensor::vision_camera`] builds
/// it from the dataset.
pub fn camera_on_robot(camera: &Camera) -> Location {
    let c = camera.center_in_world() / 1000.0;
    let r = camera.r;
    // Optical axis (camera z) in the robot frame: Rᵀ (0, 0, 1) = third row of R.
    let z = nalgebra::Vector3::new(r[(2, 0)], r[(2, 1)], r[(2, 2)]);
    Location::new(c.x, c.y, z.y.atan2(z.x))
}

/// Chooses the camera of the experiment.
///
/// # Errors
/// [`ExperimentError::MissingData`] if the dataset has no such camera.
pub fn choose_camera<'a>(
    ds: &'a Dataset,
    name: Option<&str>,
) -> Result<&'a CameraSensor, ExperimentError> {
    let cams = &ds.manifest.cameras;
    let missing = |what: String| ExperimentError::MissingData {
        dataset: ds.manifest.name.clone(),
        what,
    };
    if let Some(n) = name {
        return cams
            .iter()
            .find(|c| c.name == n)
            .ok_or_else(|| missing(format!("no camera named {n}")));
    }
    if cams.is_empty() {
        return Err(missing("no camera in the manifest".into()));
    }
    Ok(cams
        .iter()
        .find(|c| c.name == "central" || c.name == "center")
        .unwrap_or(&cams[cams.len() / 2]))
}

/// Loads an image as 8-bit grey.
///
/// # Errors
/// [`ExperimentError::Image`] naming the file.
pub fn load_gray(path: &Path) -> Result<image::GrayImage, ExperimentError> {
    let img = image::open(path).map_err(|e| ExperimentError::Image {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    to_gray(&img)
        .map(|c| c.into_owned())
        .map_err(|e| ExperimentError::Image {
            path: path.display().to_string(),
            message: e.to_string(),
        })
}

/// Runs the monocular EIF experiment on a dataset stored in `dir`.
///
/// # Errors
/// [`ExperimentError`] for a dataset without a camera or map, or unreadable images.
pub fn run(
    ds: &Dataset,
    dir: &Path,
    opts: &MonocularEifOptions,
) -> Result<MonocularEifResult, ExperimentError> {
    run_with_progress(ds, dir, opts, &mut |_| {})
}

/// [`run`], calling `progress(k)` after each step k.
///
/// # Errors
/// As [`run`].
pub fn run_with_progress(
    ds: &Dataset,
    dir: &Path,
    opts: &MonocularEifOptions,
    progress: &mut dyn FnMut(usize),
) -> Result<MonocularEifResult, ExperimentError> {
    if ds.trajectory.is_empty() {
        return Err(ExperimentError::MissingData {
            dataset: ds.manifest.name.clone(),
            what: "empty trajectory".into(),
        });
    }
    let sensor = choose_camera(ds, opts.camera.as_deref())?;
    let camera = sensor.vision_camera().map_err(|e| step_err(0)(&e))?;
    let x_rc = camera_on_robot(&camera);
    let gate = ChiSquareGate::new(opts.alpha).map_err(|e| step_err(0)(&e))?;
    let mut detector = EdgeDetector::new(opts.edges.clone()).map_err(|e| step_err(0)(&e))?;
    let map_points: Vec<(u32, UncertainLocation)> = ds
        .map
        .vertical_edges
        .iter()
        .map(|v| v.entity().map(|e| (v.id, e)))
        .collect::<Result<_, _>>()
        .map_err(|e| step_err(0)(&e))?;
    if map_points.is_empty() {
        return Err(ExperimentError::MissingData {
            dataset: ds.manifest.name.clone(),
            what: "the a priori map has no vertical edges".into(),
        });
    }
    let walls: Vec<(Vector2<f64>, Vector2<f64>)> = ds
        .map
        .walls
        .iter()
        .map(|w| (Vector2::from(w.start), Vector2::from(w.end)))
        .collect();
    let f_px = camera.focal_length_pixels().x;
    let half_fov = (0.5 * f64::from(sensor.width) / f_px).atan();
    let (x0, c0) = initial_location(ds);
    let mut eif = RobotEif::new(x0, c0).map_err(|e| step_err(0)(&e))?;
    let mut estimates = Vec::with_capacity(ds.trajectory.len());
    let mut steps = Vec::with_capacity(ds.trajectory.len());
    let mut last_q: Option<Matrix3<f64>> = None;
    for k in 0..ds.trajectory.len() {
        let err = step_err(k);
        if k > 0 {
            let (u, q) = odometry_increment(ds, k);
            eif.predict(u, q).map_err(|e| err(&e))?;
            last_q = Some(q);
        }
        let predicted = eif.robot();
        let pc = robot_covariance_world(&predicted, &eif.cov());
        let predicted_sigma = [pc[(0, 0)].sqrt(), pc[(1, 1)].sqrt(), pc[(2, 2)].sqrt()];
        let truth = ds.trajectory[k].truth;
        let mut rays: Vec<UncertainLocation> = Vec::new();
        let mut n_edges = 0;
        if let Some(rel) = ds.image(k, &sensor.name) {
            let path = Dataset::resolve(dir, rel);
            let img = load_gray(&path)?;
            let edges = detector.detect(&img, Some(&camera)).map_err(|e| err(&e))?;
            n_edges = edges.len();
            for e in edges.iter().filter(|e| e.length >= opts.min_edge_length) {
                let mut ray = edge_ray_in_robot(e, &camera, &x_rc).map_err(|e| err(&e))?;
                let floor = opts.bearing_sigma_floor * opts.bearing_sigma_floor;
                if ray.cov.nrows() == 2 && ray.cov[(1, 1)] < floor {
                    ray.cov[(1, 1)] = floor;
                }
                rays.push(ray);
            }
        }
        let mut records: Vec<RayRecord> = rays
            .iter()
            .map(|r| RayRecord {
                bearing: r.loc.phi,
                sigma: r.cov[(1, 1)].sqrt(),
                paired_with: None,
                round: None,
                residual_at_truth: None,
            })
            .collect();
        // Candidate map points: in range, in the field of view and not occluded by a wall,
        // seen from the predicted camera location.
        let x_wc = predicted.compose(&x_rc);
        let near: Vec<usize> = map_points
            .iter()
            .enumerate()
            .filter(|(_, (_, p))| {
                let q = p.loc.translation();
                let d = x_wc.inverse_transform_point(&q);
                if d.norm() > opts.max_range {
                    return false;
                }
                if !opts.visibility {
                    return true;
                }
                d.x > 0.0
                    && d.y.atan2(d.x).abs() <= half_fov + opts.fov_margin
                    && !occluded(&walls, &x_wc.translation(), &q)
            })
            .map(|(j, _)| j)
            .collect();
        let features: Vec<MapFeature> = near
            .iter()
            .map(|&j| MapFeature::a_priori(map_points[j].1.clone()))
            .collect();
        let mut rounds = 0;
        let mut paired = 0;
        let mut compatible = 0;
        let mut ambiguous = 0;
        let mut innovation: Option<Innovation> = None;
        let mut jcbb_nodes = None;
        let mut jcbb_complete = None;
        let mut recoveries = 0;
        let mut unconverged = 0;
        if !rays.is_empty() && !features.is_empty() {
            let mut fuse =
                |eif: &mut RobotEif, pairs: &[(usize, usize)]| -> Result<(), ExperimentError> {
                    let obs: Vec<MapPairingObs> = pairs
                        .iter()
                        .map(|&(i, j)| {
                            Ok(MapPairingObs {
                                observed: ObservedEntity::from_uncertain(&rays[i])
                                    .map_err(|e| err(&e))?,
                                map: features[j].entity.clone(),
                            })
                        })
                        .collect::<Result<_, ExperimentError>>()?;
                    let inn = joint_innovation(eif, &obs).map_err(|e| err(&e))?;
                    match eif.update(&obs, &opts.iterated) {
                        Ok(_) => {}
                        // Not converged: the estimate is unchanged; fuse with one
                        // linearisation at the prediction instead, and say so.
                        Err(FilterError::NotConverged { .. }) => {
                            eif.update(&obs, &IteratedOptions::single())
                                .map_err(|e| err(&e))?;
                            unconverged += 1;
                        }
                        Err(e) => return Err(err(&e)),
                    }
                    if let Some(inn) = inn {
                        let acc = innovation.get_or_insert(Innovation { nis: 0.0, dof: 0 });
                        acc.nis += inn.nis;
                        acc.dof += inn.dof;
                    }
                    Ok(())
                };
            let model_at =
                |x: Location| EntityModel::new(x, Some(0), rays.clone(), features.clone(), 3);
            let hyp: Hypothesis = match opts.association {
                Association::UniqueCandidate => {
                    let mut uc = UniqueCandidate::new(rays.len(), features.len());
                    loop {
                        let model = model_at(eif.robot()).map_err(|e| err(&e))?;
                        let p = to_dyn(&eif.cov());
                        let compat = CompatibilityMatrix::compute_for(
                            &model,
                            &p,
                            &gate,
                            &uc.remaining_observations(),
                        )
                        .map_err(|e| err(&e))?;
                        if rounds == 0 {
                            compatible = compat.candidates.iter().map(Vec::len).sum();
                            ambiguous = compat.candidates.iter().filter(|c| c.len() > 1).count();
                        }
                        let round = uc.round(&compat, &p, &gate).map_err(|e| err(&e))?;
                        if round.pairs.is_empty() {
                            break;
                        }
                        for &(i, _) in &round.pairs {
                            records[i].round = Some(rounds);
                        }
                        fuse(&mut eif, &round.pairs)?;
                        rounds += 1;
                    }
                    uc.hypothesis()
                }
                Association::NearestNeighbour | Association::Jcbb => {
                    let associate = |eif: &RobotEif| -> Result<_, ExperimentError> {
                        let model = model_at(eif.robot()).map_err(|e| err(&e))?;
                        let p = to_dyn(&eif.cov());
                        let compat =
                            CompatibilityMatrix::compute(&model, &p, &gate).map_err(|e| err(&e))?;
                        let compatible: usize = compat.candidates.iter().map(Vec::len).sum();
                        let ambiguous = compat.candidates.iter().filter(|c| c.len() > 1).count();
                        let mut nodes = None;
                        let h = if opts.association == Association::Jcbb {
                            let r = if opts.relinearized_passes > 0 {
                                jcbb_relinearized(
                                    &model,
                                    &p,
                                    &gate,
                                    &opts.jcbb,
                                    opts.relinearized_passes,
                                )
                                .map(|r| r.result)
                            } else {
                                jcbb(&compat, &p, &gate, &opts.jcbb)
                            }
                            .map_err(|e| err(&e))?;
                            nodes = Some((r.nodes, r.termination == Termination::Complete));
                            r.hypothesis
                        } else {
                            nearest_neighbour(&compat, &p, &gate).map_err(|e| err(&e))?
                        };
                        Ok((h, compatible, ambiguous, nodes))
                    };
                    let (mut h, c0, a0, n0) = associate(&eif)?;
                    (compatible, ambiguous) = (c0, a0);
                    if let Some((n, c)) = n0 {
                        jcbb_nodes = Some(n);
                        jcbb_complete = Some(c);
                    }
                    // Recovery (see `MonocularEifOptions::recovery_fraction`).
                    if let Some(q) = last_q {
                        recoveries += recover_association(
                            &mut eif,
                            &mut h,
                            RecoveryPolicy {
                                q,
                                inflation: opts.recovery_inflation,
                                attempts: opts.recovery_attempts,
                            },
                            |h: &Hypothesis| {
                                rays.len() >= 4
                                    && opts.recovery_fraction > 0.0
                                    && (h.pairs().len() as f64)
                                        <= opts.recovery_fraction * rays.len() as f64
                            },
                            |h: &Hypothesis| h.pairs().len(),
                            |e: &mut RobotEif, dq| {
                                e.predict(Location::identity(), dq).map_err(|x| err(&x))
                            },
                            |e: &RobotEif| Ok(associate(e)?.0),
                        )?;
                    }
                    let pairs = h.pairs();
                    if !pairs.is_empty() {
                        fuse(&mut eif, &pairs)?;
                        rounds = 1;
                        for &(i, _) in &pairs {
                            records[i].round = Some(0);
                        }
                    }
                    h
                }
            };
            for (i, j) in hyp.pairs() {
                paired += 1;
                let (id, point) = &map_points[near[j]];
                records[i].paired_with = Some(*id);
                if let Some(t) = truth {
                    // The ray seen from the true location: the point's offset across it.
                    let x_we = t.compose(&rays[i].loc);
                    let y = x_we.inverse_transform_point(&point.loc.translation());
                    let sigma_y = y.x.abs().max(0.1) * records[i].sigma;
                    records[i].residual_at_truth = Some(y.y.abs() / sigma_y);
                }
            }
        }
        let suspect = records
            .iter()
            .filter(|r| r.residual_at_truth.is_some_and(|v| v > 3.0))
            .count();
        let x = eif.robot();
        estimates.push(StepEstimate::of_step(ds, k, x, &eif.cov()));
        steps.push(MonocularStep {
            step: k,
            edges: n_edges,
            paired,
            rounds,
            candidates: near.len(),
            compatible,
            ambiguous,
            suspect,
            predicted,
            predicted_sigma,
            estimate: x,
            x_rc,
            rays: records,
            innovation,
            jcbb_nodes,
            jcbb_complete,
            recoveries,
            unconverged,
        });
        progress(k);
    }
    Ok(MonocularEifResult {
        estimates,
        steps,
        camera: sensor.name.clone(),
        association: opts.association,
    })
}

/// The joint innovation of a set of pairings fused together, at the filter's current
/// (prior) estimate: the stacked constraint values `f̂ = (f̂₁ … f̂ₘ)` and
///
/// ```text
/// S = H C_R Hᵀ + blockdiag(G_Eᵢ C_Eᵢ G_Eᵢᵀ) + [H_Gᵢ C_G H_Gⱼᵀ]_{same map entity}
/// ```
///
/// with `H = (H_R,1; …; H_R,m)`: every pairing shares the robot, so S is not block diagonal
/// (the off-diagonal blocks are `H_R,i C_R H_R,jᵀ`); two pairings with the same map entity
/// also share its error. Returns `NIS = f̂ᵀ S⁻¹ f̂` with `dof = m` (Bar-Shalom, Li,
/// Kirubarajan 2001, §5.4.2), `None` for no pairing.
///
/// # Errors
/// An invalid pairing ([`RobotEif::innovation`]) or a singular S.
pub fn joint_innovation(
    eif: &RobotEif,
    obs: &[MapPairingObs],
) -> Result<Option<Innovation>, cps_filters::FilterError> {
    if obs.is_empty() {
        return Ok(None);
    }
    let mut blocks = Vec::with_capacity(obs.len());
    for o in obs {
        let p = eif.pairing(o)?;
        let inn = eif.innovation(o)?;
        blocks.push((p, inn));
    }
    let m: usize = blocks.iter().map(|(_, i)| i.f.len()).sum();
    let c_r = to_dyn(&eif.cov());
    let mut f = nalgebra::DVector::zeros(m);
    let mut s = nalgebra::DMatrix::zeros(m, m);
    let mut oi = 0;
    for (i, (pi, ii)) in blocks.iter().enumerate() {
        let mi = ii.f.len();
        f.rows_mut(oi, mi).copy_from(&ii.f);
        s.view_mut((oi, oi), (mi, mi)).copy_from(&ii.s);
        let mut oj = 0;
        for (j, (pj, ij)) in blocks.iter().enumerate() {
            let mj = ij.f.len();
            if j != i {
                let mut c = &pi.h_r * &c_r * pj.h_r.transpose();
                let (gi, gj) = (&obs[i].map, &obs[j].map);
                if gi.kind == gj.kind && gi.loc == gj.loc && gi.cov == gj.cov {
                    c += &pi.h_g * &gi.cov * pj.h_g.transpose();
                }
                s.view_mut((oi, oj), (mi, mj)).copy_from(&c);
            }
            oj += mj;
        }
        oi += mi;
    }
    let s = (&s + s.transpose()) * 0.5;
    let chol = s
        .cholesky()
        .ok_or(cps_filters::FilterError::NotPositiveDefinite {
            what: "joint innovation covariance S",
        })?;
    Ok(Some(Innovation {
        nis: f.dot(&chol.solve(&f)),
        dof: m,
    }))
}

/// True if the sight line from `c` to `q` crosses a wall, ignoring the last 5 cm before `q`
/// (the walls that meet at a corner end at the corner itself).
fn occluded(walls: &[(Vector2<f64>, Vector2<f64>)], c: &Vector2<f64>, q: &Vector2<f64>) -> bool {
    let d = q - c;
    let len = d.norm();
    if len <= 0.05 {
        return false;
    }
    let end = c + d * ((len - 0.05) / len);
    walls.iter().any(|(a, b)| segments_cross(c, &end, a, b))
}

/// Proper intersection of segments pq and ab.
fn segments_cross(p: &Vector2<f64>, q: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> bool {
    let cross = |o: &Vector2<f64>, u: &Vector2<f64>, v: &Vector2<f64>| {
        (u.x - o.x) * (v.y - o.y) - (u.y - o.y) * (v.x - o.x)
    };
    let d1 = cross(a, b, p);
    let d2 = cross(a, b, q);
    let d3 = cross(p, q, a);
    let d4 = cross(p, q, b);
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}
