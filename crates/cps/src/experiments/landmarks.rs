//! Localization and map building with point landmarks seen by a range–bearing sensor (the
//! UTIAS MRCLAM data: a monocular camera reading barcoded cylinders), in the paper's terms.
//!
//! **Localization** ([`run_localization`], paper §3 with MRCLAM's landmarks as the a priori
//! map's vertical edges): per step k
//! 1. prediction `x_WR ← x_WR ⊕ u_k` with the odometric increment, read `lag` seconds
//!    earlier than the step (the odometry's time stamps lead Vicon's by ≈ 0.2 s), and the
//!    rotate–translate–rotate covariance ([`super::odometry_covariance`]);
//! 2. every sighting becomes an entity in the robot frame: bearing-only, a *ray* — an edge
//!    at the sensor origin `x_RS ⊕ (0, 0, θ)` with `C = diag(ε, σ_θ²)` (the range dropped,
//!    as the paper's monocular edges); range–bearing, a *point* `x_RS ⊕ r (cos θ, sin θ)`
//!    with `C = J diag(σ_r², σ_θ²) Jᵀ`, `J = ∂(r cos θ, r sin θ)/∂(r, θ)`;
//! 3. pairing with the map's points: by the barcode ([`LandmarkAssociation::Known`]), or by
//!    the cps-association strategies (unique candidate in rounds, nearest neighbour, JCBB)
//!    on the Mahalanobis distance of the ray–point (`f = y_EP = 0`) or point–point
//!    (`f = x_EP = 0`) pairings, with the barcodes used only to count wrong pairings;
//! 4. the iterated EIF update ([`cps_filters::RobotEif`]).
//!
//! **Map building** ([`run_mapping`], paper §4's SPmap with points instead of segments):
//! the SPmap EKF ([`cps_filters::SpMap`]) starts from the robot's true location and an empty
//! map; range–bearing points are paired with the map's points by JCBB; a sighting compatible
//! with no feature (at a wider gate, so that a poorly paired re-sighting does not duplicate
//! a landmark) starts a new point feature. The built map is then compared with the landmark
//! ground truth after a rigid 2D alignment (Kabsch/Umeyama without scale, written here: a
//! 2 × 2 SVD-free closed form is a few lines), each feature matched to the landmark whose
//! barcode its pairings carried most often (for the score only).

use std::collections::HashMap;

use cps_association::{
    ChiSquareGate, CompatibilityMatrix, EntityModel, Hypothesis, JcbbOptions, MapFeature,
    UniqueCandidate, jcbb, nearest_neighbour,
};
use cps_dataset::{Dataset, RangeBearing};
use cps_filters::{IteratedOptions, MapPairingObs, ObservedEntity, PairingObs, RobotEif, SpMap};
use cps_spmodel::{EntityKind, Location, UncertainLocation};
use nalgebra::{DMatrix, Matrix2, Matrix3, Vector2};
use serde::{Deserialize, Serialize};

use super::{ExperimentError, odometry_covariance, odometry_noise, step_err, to_dyn};
use crate::eval::{StepEstimate, robot_covariance_world};

/// What a sighting contributes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum LandmarkMode {
    /// The bearing only, as a projection ray (the paper's monocular edges).
    BearingOnly,
    /// Range and bearing, as a point.
    RangeBearing,
}

/// How sightings are paired with the map's landmarks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum LandmarkAssociation {
    /// The barcodes: every sighting paired with its landmark.
    Known,
    /// The paper's: the sightings with exactly one compatible landmark, fused in rounds.
    UniqueCandidate,
    /// Smallest Mahalanobis distance per sighting, landmarks used once.
    NearestNeighbour,
    /// Joint compatibility branch and bound.
    Jcbb,
}

impl std::fmt::Display for LandmarkAssociation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LandmarkAssociation::Known => "known",
            LandmarkAssociation::UniqueCandidate => "unique-candidate",
            LandmarkAssociation::NearestNeighbour => "nearest-neighbour",
            LandmarkAssociation::Jcbb => "jcbb",
        })
    }
}

/// Options of the landmark experiments.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LandmarkOptions {
    /// Bearing-only or range–bearing (localization; map building always uses both).
    pub mode: LandmarkMode,
    /// Pairing strategy (map building: `Known` or any other, which uses JCBB).
    pub association: LandmarkAssociation,
    /// Significance level α of the χ² gate (0 < α < 1). Default 0.01.
    pub alpha: f64,
    /// σ of a bearing (rad); `None` takes the manifest's. Default `None`.
    pub bearing_sigma: Option<f64>,
    /// σ of a range (m); `None` takes the manifest's. Default `None`.
    pub range_sigma: Option<f64>,
    /// A range σ proportional to the range (fraction, ≥ 0), added in quadrature to
    /// `range_sigma`: MRCLAM's ranges carry per-landmark biases up to 4 %. Default 0.03.
    pub range_sigma_per_metre: f64,
    /// Time by which the odometry's stamps lead the truth and the sightings (s): the
    /// increment of step k is read at `t_k − lag`. Default 0.2 s (MRCLAM).
    pub odometry_lag: f64,
    /// Factor on the odometry covariance (≥ 0). Default 60 (σ × 7.7): with the 5 % / 2 %
    /// rotate–translate–rotate defaults MRCLAM's odometry is far worse than modelled (wheel
    /// slip on turns); on the 200 s subset the mean NEES with known association is 74 at 1,
    /// 7.4 at 10, 3.7 at 30, 2.85 at 60 (the 95 % bounds are 2.8–3.2).
    pub odometry_noise_scale: f64,
    /// Landmarks farther than this from the sensor (m) are not candidates. Default 8 m.
    pub max_range: f64,
    /// Half field of view of the sensor (rad) for the candidates. Default 0.65 rad
    /// (MRCLAM bearings lie within ±0.55 rad).
    pub half_fov: f64,
    /// Map building: a sighting compatible with no feature at this (wider) significance
    /// starts a new feature. Default 1e-4.
    pub new_feature_alpha: f64,
    /// With [`LandmarkAssociation::Known`], drop the pairings that fail the χ² gate on
    /// their own (range and bearing outliers). Default `false`: on the whole robot-3 log
    /// the estimate once drifts beyond its gate during a long gap between sightings and the
    /// gated filter then rejects every later sighting (2.65 m RMS instead of 0.17 m).
    pub gate_known: bool,
    /// Iterated EIF options.
    pub iterated: IteratedOptions,
}

impl Default for LandmarkOptions {
    fn default() -> Self {
        Self {
            mode: LandmarkMode::BearingOnly,
            association: LandmarkAssociation::Jcbb,
            alpha: 0.01,
            bearing_sigma: None,
            range_sigma: None,
            range_sigma_per_metre: 0.03,
            odometry_lag: 0.2,
            odometry_noise_scale: 60.0,
            max_range: 8.0,
            half_fov: 0.65,
            new_feature_alpha: 1e-4,
            gate_known: false,
            iterated: IteratedOptions {
                max_iterations: 30,
                tolerance: 1e-6,
            },
        }
    }
}

/// Pairing counts of one step.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct LandmarkStep {
    /// Step index.
    pub step: usize,
    /// Landmark sightings at this step.
    pub sightings: usize,
    /// Sightings paired (and fused).
    pub paired: usize,
    /// Paired sightings whose landmark differs from the barcode's.
    pub wrong: usize,
    /// Map building: features started at this step.
    pub new_features: usize,
}

/// The result of [`run_localization`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LandmarkResult {
    /// Per-step estimates for [`crate::eval::evaluate`].
    pub estimates: Vec<StepEstimate>,
    /// Per-step pairing counts (steps with sightings only).
    pub steps: Vec<LandmarkStep>,
    /// Total sightings.
    pub sightings: usize,
    /// Total pairings.
    pub paired: usize,
    /// Total wrong pairings.
    pub wrong: usize,
    /// The mode used.
    pub mode: LandmarkMode,
    /// The strategy used.
    pub association: LandmarkAssociation,
}

impl LandmarkResult {
    /// Share of the pairings that are wrong (0 without pairings).
    pub fn wrong_share(&self) -> f64 {
        if self.paired == 0 {
            0.0
        } else {
            self.wrong as f64 / self.paired as f64
        }
    }
}

/// One landmark of a built map.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MappedLandmark {
    /// Estimated position in W (m).
    pub position: [f64; 2],
    /// Its 2 × 2 covariance (row-major).
    pub cov: [[f64; 2]; 2],
    /// The landmark whose barcode its pairings carried most often.
    pub landmark: u32,
    /// Sightings paired with it (its first included).
    pub sightings: usize,
    /// Its position after the alignment to the ground truth (m).
    pub aligned: [f64; 2],
    /// Distance to its landmark after alignment (m).
    pub error: f64,
}

/// The result of [`run_mapping`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MappingResult {
    /// Per-step estimates for [`crate::eval::evaluate`].
    pub estimates: Vec<StepEstimate>,
    /// Per-step pairing counts (steps with sightings only).
    pub steps: Vec<LandmarkStep>,
    /// The built map.
    pub map: Vec<MappedLandmark>,
    /// Total sightings, pairings, wrong pairings (feature's majority landmark ≠ barcode).
    pub sightings: usize,
    /// Total pairings.
    pub paired: usize,
    /// Total wrong pairings.
    pub wrong: usize,
    /// Distinct ground-truth landmarks mapped.
    pub landmarks_mapped: usize,
    /// Features beyond one per mapped landmark (duplicates).
    pub duplicates: usize,
    /// The alignment `x_W'W` applied to the map (x, y, φ).
    pub alignment: Location,
    /// RMS distance (m) of the aligned features to their landmarks (one per landmark: the
    /// most sighted feature of each).
    pub rms_error: f64,
    /// RMS distance (m) without alignment (the map is built in W from the true start).
    pub rms_error_unaligned: f64,
}

fn missing(ds: &Dataset, what: &str) -> ExperimentError {
    ExperimentError::MissingData {
        dataset: ds.manifest.name.clone(),
        what: what.to_owned(),
    }
}

/// The sensor model of the experiments: `x_RS`, `σ_θ`, `σ_r`.
struct Sensor {
    x_rs: Location,
    sigma_b: f64,
    sigma_r: f64,
    sigma_r_rel: f64,
}

impl Sensor {
    fn of(ds: &Dataset, opts: &LandmarkOptions) -> Result<Self, ExperimentError> {
        let s = ds
            .manifest
            .landmark_sensor
            .as_ref()
            .ok_or_else(|| missing(ds, "no landmark sensor in the manifest"))?;
        let sigma_b = opts.bearing_sigma.unwrap_or(s.bearing_sigma);
        let sigma_r = opts.range_sigma.unwrap_or(s.range_sigma);
        if !(sigma_b > 0.0 && sigma_r > 0.0 && opts.range_sigma_per_metre >= 0.0) {
            return Err(missing(ds, "bearing and range σ must be positive"));
        }
        Ok(Self {
            x_rs: s.x_rs,
            sigma_b,
            sigma_r,
            sigma_r_rel: opts.range_sigma_per_metre,
        })
    }

    /// The ray of a sighting, in the robot frame.
    fn ray(&self, m: &RangeBearing) -> Result<UncertainLocation, cps_spmodel::SpError> {
        let loc = self.x_rs.compose(&Location::new(0.0, 0.0, m.bearing));
        let cov = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
            1e-10,
            self.sigma_b * self.sigma_b,
        ]));
        UncertainLocation::centered(loc, EntityKind::Edge, cov)
    }

    /// The point of a sighting in the robot frame, with its covariance.
    fn point(&self, m: &RangeBearing) -> (Vector2<f64>, Matrix2<f64>) {
        let (s, c) = m.bearing.sin_cos();
        let r = m.range;
        let sr2 = self.sigma_r * self.sigma_r + (self.sigma_r_rel * r).powi(2);
        let j = Matrix2::new(c, -r * s, s, r * c);
        let cs = j * Matrix2::new(sr2, 0.0, 0.0, self.sigma_b * self.sigma_b) * j.transpose();
        let (sp, cp) = self.x_rs.phi.sin_cos();
        let rot = Matrix2::new(cp, -sp, sp, cp);
        let p = self.x_rs.transform_point(&Vector2::new(r * c, r * s));
        let cov = rot * cs * rot.transpose();
        (p, (cov + cov.transpose()) * 0.5)
    }

    fn entity(
        &self,
        m: &RangeBearing,
        mode: LandmarkMode,
    ) -> Result<UncertainLocation, cps_spmodel::SpError> {
        match mode {
            LandmarkMode::BearingOnly => self.ray(m),
            LandmarkMode::RangeBearing => {
                let (p, c) = self.point(m);
                cps_spmodel::point_entity(p, c)
            }
        }
    }
}

/// The odometric location at time `t`, interpolated between the steps (clamped at the ends).
fn odometry_at(ds: &Dataset, t: f64) -> Location {
    let tr = &ds.trajectory;
    let i = tr.partition_point(|s| s.time <= t);
    if i == 0 {
        return tr[0].odometry;
    }
    if i >= tr.len() {
        return tr[tr.len() - 1].odometry;
    }
    let (a, b) = (&tr[i - 1], &tr[i]);
    let dt = b.time - a.time;
    let w = if dt > 0.0 { (t - a.time) / dt } else { 0.0 };
    let d = a.odometry.relative(&b.odometry);
    a.odometry
        .compose(&Location::new(w * d.x, w * d.y, w * d.phi))
}

/// The increment of step k (odometry read `lag` earlier) and its covariance.
fn increment(ds: &Dataset, k: usize, opts: &LandmarkOptions) -> (Location, Matrix3<f64>) {
    let a = odometry_at(ds, ds.trajectory[k - 1].time - opts.odometry_lag);
    let b = odometry_at(ds, ds.trajectory[k].time - opts.odometry_lag);
    let u = a.relative(&b);
    (
        u,
        odometry_covariance(&u, &odometry_noise(ds)) * opts.odometry_noise_scale,
    )
}

fn check_options(ds: &Dataset, opts: &LandmarkOptions) -> Result<(), ExperimentError> {
    if ds.trajectory.is_empty() {
        return Err(missing(ds, "empty trajectory"));
    }
    if !(opts.odometry_noise_scale >= 0.0 && opts.max_range > 0.0 && opts.half_fov > 0.0) {
        return Err(missing(
            ds,
            "options: need odometry_noise_scale ≥ 0, max_range > 0, half_fov > 0",
        ));
    }
    Ok(())
}

/// Runs the localization against the dataset's landmark map (`map.vertical_edges`).
///
/// # Errors
/// [`ExperimentError::MissingData`] without a landmark sensor or map, bad options;
/// [`ExperimentError::Step`] when a step's update fails.
pub fn run_localization(
    ds: &Dataset,
    opts: &LandmarkOptions,
) -> Result<LandmarkResult, ExperimentError> {
    check_options(ds, opts)?;
    let sensor = Sensor::of(ds, opts)?;
    let gate = ChiSquareGate::new(opts.alpha).map_err(|e| step_err(0)(&e))?;
    let map: Vec<(u32, UncertainLocation)> = ds
        .map
        .vertical_edges
        .iter()
        .map(|v| v.entity().map(|e| (v.id, e)))
        .collect::<Result<_, _>>()
        .map_err(|e| step_err(0)(&e))?;
    if map.is_empty() {
        return Err(missing(ds, "the map has no landmarks"));
    }
    let index: HashMap<u32, usize> = map
        .iter()
        .enumerate()
        .map(|(j, (id, _))| (*id, j))
        .collect();
    let (x0, c0) = super::initial_location(ds);
    let mut eif = RobotEif::new(x0, c0).map_err(|e| step_err(0)(&e))?;
    let mut estimates = Vec::with_capacity(ds.trajectory.len());
    let mut steps = Vec::new();
    let (mut total_s, mut total_p, mut total_w) = (0, 0, 0);
    for k in 0..ds.trajectory.len() {
        let err = step_err(k);
        if k > 0 {
            let (u, q) = increment(ds, k, opts);
            eif.predict(u, q).map_err(|e| err(&e))?;
        }
        let sightings: Vec<&RangeBearing> = ds
            .landmarks_at(k)
            .iter()
            .filter(|m| m.range.is_finite() && m.bearing.is_finite())
            .collect();
        if !sightings.is_empty() {
            let obs: Vec<UncertainLocation> = sightings
                .iter()
                .map(|m| sensor.entity(m, opts.mode))
                .collect::<Result<_, _>>()
                .map_err(|e| err(&e))?;
            let pairs = localization_pairs(
                &mut eif, &obs, &sightings, &map, &index, &sensor, &gate, opts,
            )
            .map_err(|e| err(&e))?;
            let mut st = LandmarkStep {
                step: k,
                sightings: sightings.len(),
                ..Default::default()
            };
            for &(i, j) in &pairs {
                st.paired += 1;
                if map[j].0 != sightings[i].landmark {
                    st.wrong += 1;
                }
            }
            total_s += st.sightings;
            total_p += st.paired;
            total_w += st.wrong;
            steps.push(st);
        }
        let s = &ds.trajectory[k];
        let x = eif.robot();
        estimates.push(StepEstimate {
            step: k,
            time: s.time,
            estimate: x,
            cov: robot_covariance_world(&x, &eif.cov()),
            truth: s.truth,
            odometry: s.odometry,
        });
    }
    Ok(LandmarkResult {
        estimates,
        steps,
        sightings: total_s,
        paired: total_p,
        wrong: total_w,
        mode: opts.mode,
        association: opts.association,
    })
}

/// Pairs a step's observations with the map and fuses them; returns the (observation,
/// map index) pairs fused.
#[allow(clippy::too_many_arguments)]
fn localization_pairs(
    eif: &mut RobotEif,
    obs: &[UncertainLocation],
    sightings: &[&RangeBearing],
    map: &[(u32, UncertainLocation)],
    index: &HashMap<u32, usize>,
    sensor: &Sensor,
    gate: &ChiSquareGate,
    opts: &LandmarkOptions,
) -> Result<Vec<(usize, usize)>, Box<dyn std::error::Error>> {
    let fuse = |eif: &mut RobotEif,
                pairs: &[(usize, usize)],
                feats: &[usize]|
     -> Result<(), Box<dyn std::error::Error>> {
        let o: Vec<MapPairingObs> = pairs
            .iter()
            .map(|&(i, j)| {
                Ok(MapPairingObs {
                    observed: ObservedEntity::from_uncertain(&obs[i])?,
                    map: map[feats[j]].1.clone(),
                })
            })
            .collect::<Result<_, cps_filters::FilterError>>()?;
        // A pairing set that the iterations cannot settle (a wrong pairing far from the
        // prediction) is fused once, linearised at the prediction.
        if eif.update(&o, &opts.iterated).is_err() {
            eif.update(&o, &IteratedOptions::single())?;
        }
        Ok(())
    };
    if opts.association == LandmarkAssociation::Known {
        let all: Vec<usize> = (0..map.len()).collect();
        let pairs: Vec<(usize, usize)> = sightings
            .iter()
            .enumerate()
            .filter_map(|(i, m)| index.get(&m.landmark).map(|&j| (i, j)))
            .collect();
        // Outliers (≈ 2 % of MRCLAM's bearings lie beyond 5σ) are gated individually.
        let mut kept = Vec::with_capacity(pairs.len());
        for (i, j) in pairs {
            let o = MapPairingObs {
                observed: ObservedEntity::from_uncertain(&obs[i])?,
                map: map[j].1.clone(),
            };
            let inn = eif.innovation(&o)?;
            if !opts.gate_known || gate.accepts(inn.mahalanobis2, inn.f.len()) {
                kept.push((i, j));
            }
        }
        let pairs = kept;
        if !pairs.is_empty() {
            fuse(eif, &pairs, &all)?;
        }
        return Ok(pairs);
    }
    // Candidates: the landmarks in range and in the field of view of the predicted sensor.
    let x_ws = eif.robot().compose(&sensor.x_rs);
    let near: Vec<usize> = map
        .iter()
        .enumerate()
        .filter(|(_, (_, p))| {
            let d = x_ws.inverse_transform_point(&p.loc.translation());
            d.norm() <= opts.max_range && d.x > 0.0 && d.y.atan2(d.x).abs() <= opts.half_fov
        })
        .map(|(j, _)| j)
        .collect();
    if near.is_empty() {
        return Ok(Vec::new());
    }
    let features: Vec<MapFeature> = near
        .iter()
        .map(|&j| MapFeature::a_priori(map[j].1.clone()))
        .collect();
    let model_at = |x: Location| EntityModel::new(x, Some(0), obs.to_vec(), features.clone(), 3);
    let hyp: Hypothesis = match opts.association {
        LandmarkAssociation::UniqueCandidate => {
            let mut uc = UniqueCandidate::new(obs.len(), features.len());
            loop {
                let model = model_at(eif.robot())?;
                let p = to_dyn(&eif.cov());
                let compat = CompatibilityMatrix::compute_for(
                    &model,
                    &p,
                    gate,
                    &uc.remaining_observations(),
                )?;
                let round = uc.round(&compat, &p, gate)?;
                if round.pairs.is_empty() {
                    break;
                }
                fuse(eif, &round.pairs, &near)?;
            }
            uc.hypothesis()
        }
        _ => {
            let model = model_at(eif.robot())?;
            let p = to_dyn(&eif.cov());
            let compat = CompatibilityMatrix::compute(&model, &p, gate)?;
            let h = if opts.association == LandmarkAssociation::Jcbb {
                jcbb(&compat, &p, gate, &JcbbOptions::default())?.hypothesis
            } else {
                nearest_neighbour(&compat, &p, gate)?
            };
            let pairs = h.pairs();
            if !pairs.is_empty() {
                fuse(eif, &pairs, &near)?;
            }
            h
        }
    };
    Ok(hyp.pairs().into_iter().map(|(i, j)| (i, near[j])).collect())
}

/// Builds the landmark map with the SPmap EKF from range–bearing points (the map unknown),
/// pairing by JCBB (or by the barcodes with [`LandmarkAssociation::Known`]), and scores it
/// against the landmark ground truth after alignment.
///
/// # Errors
/// As [`run_localization`]; [`ExperimentError::MissingData`] if no feature could be matched
/// to a ground-truth landmark.
pub fn run_mapping(ds: &Dataset, opts: &LandmarkOptions) -> Result<MappingResult, ExperimentError> {
    check_options(ds, opts)?;
    let sensor = Sensor::of(ds, opts)?;
    let gate = ChiSquareGate::new(opts.alpha).map_err(|e| step_err(0)(&e))?;
    let wide = ChiSquareGate::new(opts.new_feature_alpha).map_err(|e| step_err(0)(&e))?;
    let (x0, c0) = super::initial_location(ds);
    let mut slam = SpMap::new(x0, c0).map_err(|e| step_err(0)(&e))?;
    // Per feature: counts of the barcodes of its sightings.
    let mut votes: Vec<HashMap<u32, usize>> = Vec::new();
    let mut known: HashMap<u32, usize> = HashMap::new();
    let mut estimates = Vec::with_capacity(ds.trajectory.len());
    let mut steps = Vec::new();
    let mut pair_log: Vec<(usize, u32)> = Vec::new();
    let mut total_s = 0;
    for k in 0..ds.trajectory.len() {
        let err = step_err(k);
        if k > 0 {
            let (u, q) = increment(ds, k, opts);
            slam.predict(u, q).map_err(|e| err(&e))?;
        }
        let sightings: Vec<&RangeBearing> = ds
            .landmarks_at(k)
            .iter()
            .filter(|m| m.range.is_finite() && m.bearing.is_finite() && m.range > 0.0)
            .collect();
        if !sightings.is_empty() {
            let obs: Vec<ObservedEntity> = sightings
                .iter()
                .map(|m| {
                    let (p, c) = sensor.point(m);
                    ObservedEntity::point(p, c)
                })
                .collect::<Result<_, _>>()
                .map_err(|e| err(&e))?;
            let mut st = LandmarkStep {
                step: k,
                sightings: sightings.len(),
                ..Default::default()
            };
            let mut pairs: Vec<(usize, usize)> = Vec::new();
            let mut fresh: Vec<usize> = Vec::new();
            if opts.association == LandmarkAssociation::Known {
                for (i, m) in sightings.iter().enumerate() {
                    match known.get(&m.landmark) {
                        Some(&f) => pairs.push((i, f)),
                        None => fresh.push(i),
                    }
                }
            } else if slam.is_empty() {
                fresh = (0..obs.len()).collect();
            } else {
                let x = slam.robot();
                let x_ws = x.compose(&sensor.x_rs);
                let near: Vec<usize> = (0..slam.len())
                    .filter(|&f| {
                        let p = slam.features()[f].loc.translation();
                        x_ws.inverse_transform_point(&p).norm() <= opts.max_range + 1.0
                    })
                    .collect();
                let features: Vec<MapFeature> = near
                    .iter()
                    .map(|&f| {
                        let e = slam.feature_entity(f)?;
                        Ok(MapFeature::in_state(e, slam.feature_offset(f)?))
                    })
                    .collect::<Result<_, cps_filters::FilterError>>()
                    .map_err(|e| err(&e))?;
                let us: Vec<UncertainLocation> = obs
                    .iter()
                    .map(|o| UncertainLocation::centered(o.x_re, o.kind, o.cov.clone()))
                    .collect::<Result<_, _>>()
                    .map_err(|e| err(&e))?;
                let p = slam.covariance();
                let model = EntityModel::new(x, Some(0), us, features, slam.state_dim())
                    .map_err(|e| err(&e))?;
                let compat =
                    CompatibilityMatrix::compute(&model, &p, &gate).map_err(|e| err(&e))?;
                let h = jcbb(&compat, &p, &gate, &JcbbOptions::default())
                    .map_err(|e| err(&e))?
                    .hypothesis;
                pairs = h.pairs().into_iter().map(|(i, j)| (i, near[j])).collect();
                // Unpaired sightings: new features only if compatible with nothing at the
                // wide gate.
                let wide_compat =
                    CompatibilityMatrix::compute_for(&model, &p, &wide, &h.unpaired())
                        .map_err(|e| err(&e))?;
                for i in h.unpaired() {
                    if wide_compat.candidates(i).is_empty() {
                        fresh.push(i);
                    }
                }
            }
            if !pairs.is_empty() {
                let po: Vec<PairingObs> = pairs
                    .iter()
                    .map(|&(i, f)| PairingObs {
                        feature: f,
                        observed: obs[i].clone(),
                    })
                    .collect();
                slam.update(&po).map_err(|e| err(&e))?;
            }
            for &(i, f) in &pairs {
                st.paired += 1;
                *votes[f].entry(sightings[i].landmark).or_default() += 1;
                pair_log.push((f, sightings[i].landmark));
            }
            // Two fresh sightings of the same landmark at one step: keep the first.
            for &i in &fresh {
                let f = slam.add_feature(&obs[i]).map_err(|e| err(&e))?;
                let mut v = HashMap::new();
                v.insert(sightings[i].landmark, 1);
                votes.push(v);
                known.entry(sightings[i].landmark).or_insert(f);
                st.new_features += 1;
            }
            total_s += st.sightings;
            steps.push(st);
        }
        let s = &ds.trajectory[k];
        let x = slam.robot();
        estimates.push(StepEstimate {
            step: k,
            time: s.time,
            estimate: x,
            cov: robot_covariance_world(&x, &slam.robot_cov()),
            truth: s.truth,
            odometry: s.odometry,
        });
    }
    // Score: each feature's majority landmark; wrong pairings against it.
    let majority: Vec<(u32, usize)> = votes
        .iter()
        .map(|v| {
            v.iter()
                .max_by_key(|(id, n)| (**n, std::cmp::Reverse(**id)))
                .map(|(id, n)| (*id, *n))
                .unwrap_or((0, 0))
        })
        .collect();
    let wrong = pair_log
        .iter()
        .filter(|(f, id)| majority[*f].0 != *id)
        .count();
    for st in &mut steps {
        st.wrong = 0;
    }
    let truth: HashMap<u32, Vector2<f64>> = ds
        .map
        .vertical_edges
        .iter()
        .map(|v| (v.id, v.point()))
        .collect();
    // One feature per landmark (the most sighted) for the score.
    let mut best: HashMap<u32, usize> = HashMap::new();
    for (f, (id, _)) in majority.iter().enumerate() {
        if !truth.contains_key(id) {
            continue;
        }
        let total = |f: usize| votes[f].values().sum::<usize>();
        let e = best.entry(*id).or_insert(f);
        if total(f) > total(*e) {
            *e = f;
        }
    }
    let mut matched: Vec<(usize, Vector2<f64>, Vector2<f64>)> = best
        .iter()
        .map(|(id, &f)| (f, slam.features()[f].loc.translation(), truth[id]))
        .collect();
    matched.sort_by_key(|m| m.0);
    if matched.is_empty() {
        return Err(missing(
            ds,
            "no mapped feature matches a ground-truth landmark",
        ));
    }
    let alignment = align_2d(&matched.iter().map(|m| (m.1, m.2)).collect::<Vec<_>>());
    let mut map = Vec::with_capacity(slam.len());
    for (f, feat) in slam.features().iter().enumerate() {
        let p = feat.loc.translation();
        let a = alignment.transform_point(&p);
        let c = slam.feature_cov(f).map_err(|e| step_err(0)(&e))?;
        let id = majority[f].0;
        map.push(MappedLandmark {
            position: [p.x, p.y],
            cov: [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]],
            landmark: id,
            sightings: votes[f].values().sum(),
            aligned: [a.x, a.y],
            error: truth.get(&id).map_or(f64::NAN, |t| (a - t).norm()),
        });
    }
    let n = matched.len() as f64;
    let rms = |al: &Location| {
        (matched
            .iter()
            .map(|m| (al.transform_point(&m.1) - m.2).norm_squared())
            .sum::<f64>()
            / n)
            .sqrt()
    };
    Ok(MappingResult {
        estimates,
        steps,
        sightings: total_s,
        paired: pair_log.len(),
        wrong,
        landmarks_mapped: matched.len(),
        duplicates: slam.len() - matched.len(),
        rms_error: rms(&alignment),
        rms_error_unaligned: rms(&Location::identity()),
        alignment,
        map,
    })
}

/// The rigid motion `T` (rotation and translation, no scale) minimising
/// `Σ |T(a_i) − b_i|²` over the pairs `(a_i, b_i)` (Umeyama 1991 in 2D: the angle is
/// `atan2(Σ a'×b', Σ a'·b')` of the centred points).
pub fn align_2d(pairs: &[(Vector2<f64>, Vector2<f64>)]) -> Location {
    if pairs.is_empty() {
        return Location::identity();
    }
    let n = pairs.len() as f64;
    let ca = pairs.iter().map(|p| p.0).sum::<Vector2<f64>>() / n;
    let cb = pairs.iter().map(|p| p.1).sum::<Vector2<f64>>() / n;
    let (mut s_dot, mut s_cross) = (0.0, 0.0);
    for (a, b) in pairs {
        let (a, b) = (a - ca, b - cb);
        s_dot += a.dot(&b);
        s_cross += a.x * b.y - a.y * b.x;
    }
    let phi = if pairs.len() < 2 {
        0.0
    } else {
        s_cross.atan2(s_dot)
    };
    let (s, c) = phi.sin_cos();
    let t = cb - Matrix2::new(c, -s, s, c) * ca;
    Location::new(t.x, t.y, phi)
}
