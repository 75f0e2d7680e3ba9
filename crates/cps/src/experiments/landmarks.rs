//! Localization and map building with point landmarks seen by a range–bearing sensor (the
//! UTIAS MRCLAM data: a monocular camera reading barcoded cylinders), in the paper's terms.
//!
//! **Localization** ([`run_localization`], paper §3 with MRCLAM's landmarks as the a priori
//! map's vertical edges): per step k
//! 1. prediction `x_WR ← x_WR ⊕ u_k` with the odometric increment, read `lag` seconds
//!    earlier than the step (the odometry's time stamps lead Vicon's by ≈ 0.2 s),
//!    corrected and with the covariance of a calibrated random-walk model
//!    ([`OdometryModel`], fitted against the ground truth of a calibration interval);
//! 2. every sighting becomes an entity in the robot frame: bearing-only, a *ray* — an edge
//!    at the sensor origin `x_RS ⊕ (0, 0, θ)` with `C = diag(ε, σ_θ²)` (the range dropped,
//!    as the paper's monocular edges); range–bearing, a *point* `x_RS ⊕ r (cos θ, sin θ)`
//!    with `C = J diag(σ_r², σ_θ²) Jᵀ`, `J = ∂(r cos θ, r sin θ)/∂(r, θ)`;
//! 3. pairing with the map's points: by the barcode ([`LandmarkAssociation::Known`]), or by
//!    the cps-association strategies (unique candidate in rounds, nearest neighbour, JCBB)
//!    on the Mahalanobis distance of the ray–point (`f = y_EP = 0`) or point–point
//!    (`f = x_EP = 0`) pairings, with the barcodes used only to count wrong pairings;
//!    A pairing is fused only if no rival hypothesis with as many pairings is jointly
//!    compatible at a wider gate (`unambiguous_pairs`: the paper's unique-candidate rule
//!    applied to the joint hypothesis of a burst of sightings taken at one time);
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
use cps_spmodel::{EntityKind, Location, UncertainLocation, normalize_angle};
use nalgebra::{DMatrix, Matrix2, Matrix3, Vector2};
use serde::{Deserialize, Serialize};

use super::{ExperimentError, step_err, to_dyn};
use crate::eval::StepEstimate;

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
    /// The paper's: the sightings with exactly one compatible landmark, fused in rounds;
    /// then the same uniqueness for the joint hypothesis of the burst.
    UniqueCandidate,
    /// Smallest Mahalanobis distance per sighting, landmarks used once; ambiguous pairings
    /// refused.
    NearestNeighbour,
    /// Joint compatibility branch and bound; ambiguous pairings refused.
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
    /// σ of a bearing (rad); `None` takes the manifest's. Default 0.01 rad: MRCLAM's
    /// robust residual σ is 0.0066 rad, but the landmarks carry bearing biases of up to
    /// 0.007 rad and the sightings of a burst (4 Hz) have correlated errors; with the
    /// manifest's 0.007 the known-association NEES on the whole robot-3 log is 6.1, with
    /// 0.01 it is 4.1 (RMS unchanged).
    pub bearing_sigma: Option<f64>,
    /// σ of a range (m) for the localization; `None` takes the manifest's (0.13 m for
    /// MRCLAM: the robust σ of the range residuals, whose mean is −0.07 m). Default 0.2 m.
    pub range_sigma: Option<f64>,
    /// A range σ proportional to the range (fraction, ≥ 0), added in quadrature to
    /// `range_sigma`: MRCLAM's ranges carry per-landmark biases up to 4 %. Default 0.08:
    /// on the whole robot-3 log, range–bearing with known association has a mean NEES of
    /// 15 with 0.13 m ⊕ 3 % and 5.4 with 0.2 m ⊕ 8 % (RMS 0.21 → 0.15 m).
    pub range_sigma_per_metre: f64,
    /// `range_sigma` of map building; `None` takes the manifest's. Default `None`.
    pub mapping_range_sigma: Option<f64>,
    /// `range_sigma_per_metre` of map building. Default 0.03 (with 0.2 m ⊕ 8 % the map of
    /// the 200 s subset is 0.24 m RMS instead of 0.13 m: the wider points pair worse).
    pub mapping_range_sigma_per_metre: f64,
    /// The odometry model (lag, systematic correction, noise). Default: calibrated on the
    /// first 200 s of MRCLAM dataset 6, robot 3 ([`OdometryModel`]).
    pub odometry: OdometryModel,
    /// Factor on the odometry covariance (≥ 0). Default 2.5, chosen on the whole robot-3
    /// log for a consistent known-association run (mean NEES 8.7 at 1, 3.3 at 2, 3.0 at
    /// 2.5, 2.8 at 3; bounds 2.91–3.09): the fitted variances grow with the fitting window
    /// (correlated errors), and the sighting gaps (up to 55 s) are longer than the 10 s
    /// windows of the fit.
    pub odometry_noise_scale: f64,
    /// Landmarks farther than this from the sensor (m) are not candidates. Default 8 m.
    pub max_range: f64,
    /// Half field of view of the sensor (rad) for the candidates. Default 0.65 rad
    /// (MRCLAM bearings lie within ±0.55 rad).
    pub half_fov: f64,
    /// Map building: a sighting compatible with no feature at this (wider) significance
    /// starts a new feature. Default 1e-4.
    pub new_feature_alpha: f64,
    /// With [`LandmarkAssociation::Known`], drop the pairings that fail a χ² gate of this
    /// significance on their own: misread barcodes (a landmark across the arena) and gross
    /// outliers (≈ 2 % of MRCLAM's bearings lie beyond 5σ). `None` fuses every pairing.
    /// Default `Some(1e-3)`.
    pub known_gate_alpha: Option<f64>,
    /// Refuse ambiguous pairings (JCBB and nearest neighbour, localization and map
    /// building): a pairing is fused only if every rival hypothesis with as many pairings,
    /// jointly compatible at this wider significance, shares it. `None` fuses the
    /// strategy's hypothesis as it is. Default `Some(1e-3)`.
    pub ambiguity_alpha: Option<f64>,
    /// A rival hypothesis counts only if its joint Mahalanobis distance exceeds the chosen
    /// one's by less than this (≥ 0; `+∞` counts every rival). Default 6 (a likelihood
    /// ratio of 20).
    pub ambiguity_margin: f64,
    /// Node budget of the rival enumeration (beyond it nothing is fused). Default 20 000.
    pub ambiguity_max_nodes: usize,
    /// Sightings less than this apart (s) are one burst (one camera frame: MRCLAM stamps
    /// the sightings of a frame up to a few ms apart), paired and fused together. Default
    /// 0.02 s.
    pub burst_window: f64,
    /// Iterated EIF options.
    pub iterated: IteratedOptions,
}

impl Default for LandmarkOptions {
    fn default() -> Self {
        Self {
            mode: LandmarkMode::BearingOnly,
            association: LandmarkAssociation::Jcbb,
            alpha: 0.01,
            bearing_sigma: Some(0.01),
            range_sigma: Some(0.2),
            range_sigma_per_metre: 0.08,
            mapping_range_sigma: None,
            mapping_range_sigma_per_metre: 0.03,
            odometry: OdometryModel::default(),
            odometry_noise_scale: 2.5,
            max_range: 8.0,
            half_fov: 0.65,
            new_feature_alpha: 1e-4,
            known_gate_alpha: Some(1e-3),
            ambiguity_alpha: Some(0.01),
            ambiguity_margin: 12.0,
            burst_window: 0.02,
            ambiguity_max_nodes: 20_000,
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
    /// The sensor of the localization (`mapping = false`) or of map building.
    fn of(ds: &Dataset, opts: &LandmarkOptions, mapping: bool) -> Result<Self, ExperimentError> {
        let s = ds
            .manifest
            .landmark_sensor
            .as_ref()
            .ok_or_else(|| missing(ds, "no landmark sensor in the manifest"))?;
        let sigma_b = opts.bearing_sigma.unwrap_or(s.bearing_sigma);
        let (sigma_r, sigma_r_rel) = if mapping {
            (
                opts.mapping_range_sigma.unwrap_or(s.range_sigma),
                opts.mapping_range_sigma_per_metre,
            )
        } else {
            (
                opts.range_sigma.unwrap_or(s.range_sigma),
                opts.range_sigma_per_metre,
            )
        };
        if !(sigma_b > 0.0 && sigma_r > 0.0 && sigma_r_rel >= 0.0) {
            return Err(missing(ds, "bearing and range σ must be positive"));
        }
        Ok(Self {
            x_rs: s.x_rs,
            sigma_b,
            sigma_r,
            sigma_r_rel,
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

/// The increment of step k (odometry read `lag` earlier, corrected) and its covariance.
fn increment(ds: &Dataset, k: usize, opts: &LandmarkOptions) -> (Location, Matrix3<f64>) {
    let m = &opts.odometry;
    let a = odometry_at(ds, ds.trajectory[k - 1].time - m.lag);
    let b = odometry_at(ds, ds.trajectory[k].time - m.lag);
    let dt = ds.trajectory[k].time - ds.trajectory[k - 1].time;
    let (u, q) = m.increment(&a.relative(&b), dt);
    (u, q * opts.odometry_noise_scale)
}

/// A calibrated odometry model for MRCLAM-like wheel odometry: the systematic errors
/// corrected, the random ones as variances that grow with the distance driven, the angle
/// turned and the time elapsed (a random walk, so that the covariance of an interval does
/// not depend on how finely it is cut into steps — a σ proportional to the increment, as in
/// the rotate–translate–rotate model, shrinks with finer steps).
///
/// For a raw odometric increment over `Δt` (read `lag` earlier) with signed distance `d`
/// (chord, negative backwards) and rotation `Δφ`:
/// `Δφ' = w_scale·Δφ + w_per_metre·d + w_bias·Δt`, `d' = v_scale·d`, the chord turned by
/// `(Δφ' − Δφ)/2`; covariance in the frame at the start, along/across the chord:
/// `σ_a² = var_along_per_metre·|d'| + var_xy_per_second·Δt`,
/// `σ_c² = var_across_per_metre·|d'| + var_xy_per_second·Δt`,
/// `σ_φ² = var_phi_per_radian·|Δφ'| + var_phi_per_metre·|d'| + var_phi_per_second·Δt`,
/// then expressed as the perturbation of the new robot frame.
///
/// [`OdometryModel::fit`] estimates every coefficient from an interval with ground truth by
/// least squares over windows (systematic part: `Δφ_truth` on the odometry's rotation,
/// distance and time, and the forward distances; random part: the squared residuals of the
/// corrected odometry on `|Δφ'|`, `|d'|`, `Δt`, non-negative). The default is the fit on
/// the first 200 s of MRCLAM dataset 6, robot 3 (the subset in `data/mrclam`), windows of
/// 10 s, lag 0.2 s — except `var_phi_per_radian`, raised from the fitted 7.1e-4 to 0.01
/// rad²/rad: the three heading terms are nearly collinear (the robot drives at almost
/// constant speed) and the fit puts the turning noise into the per-metre term, but MRCLAM's
/// turns are bang-bang pulses of ω = 0.408 rad/s whose heading residual is much larger
/// (over 5 s windows of the whole robot-3 log: RMS 0.084 rad in pulse turns, ≈ 0.019
/// rad²/rad, against 0.047 rad driving straight); with the fitted value a turn during a
/// 14 s gap at t ≈ 365 s ends 19° off at σ 7.8°, and the unknown-association runs lose the
/// track there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdometryModel {
    /// Time by which the odometry's stamps lead the truth and the sightings (s): the
    /// increment of step k is read at `t_k − lag`. MRCLAM: 0.2 s (the heading residual over
    /// 1 s windows is smallest there: 0.035 rad at 0, 0.023 rad at 0.2 s).
    pub lag: f64,
    /// Factor on the forward distance (> 0).
    pub v_scale: f64,
    /// Factor on the rotation (> 0).
    pub w_scale: f64,
    /// Rotation per metre driven forward (rad/m), e.g. unequal wheel diameters.
    pub w_per_metre: f64,
    /// Rotation per second (rad/s), a gyro-like bias.
    pub w_bias: f64,
    /// Variance along the chord per metre driven (m²/m).
    pub var_along_per_metre: f64,
    /// Variance across the chord per metre driven (m²/m).
    pub var_across_per_metre: f64,
    /// Variance of the position per second (m²/s), both axes.
    pub var_xy_per_second: f64,
    /// Heading variance per radian turned (rad²/rad).
    pub var_phi_per_radian: f64,
    /// Heading variance per metre driven (rad²/m).
    pub var_phi_per_metre: f64,
    /// Heading variance per second (rad²/s).
    pub var_phi_per_second: f64,
}

impl Default for OdometryModel {
    fn default() -> Self {
        // Fitted by `OdometryModel::fit(&subset, 0.0, 200.0, 10.0, 0.2)` (see the tests).
        Self {
            lag: 0.2,
            v_scale: 0.9662,
            w_scale: 0.9587,
            w_per_metre: -0.1679,
            w_bias: 0.00967,
            var_along_per_metre: 3.75e-3,
            var_across_per_metre: 1.90e-3,
            var_xy_per_second: 0.0,
            // Fitted 7.06e-4; raised to 0.01 (see the type's docs).
            var_phi_per_radian: 0.01,
            var_phi_per_metre: 2.68e-3,
            var_phi_per_second: 6.66e-5,
        }
    }
}

impl OdometryModel {
    /// No correction and no variance, with the given lag (the starting point of
    /// [`OdometryModel::fit`]).
    pub fn uncorrected(lag: f64) -> Self {
        Self {
            lag,
            v_scale: 1.0,
            w_scale: 1.0,
            w_per_metre: 0.0,
            w_bias: 0.0,
            var_along_per_metre: 0.0,
            var_across_per_metre: 0.0,
            var_xy_per_second: 0.0,
            var_phi_per_radian: 0.0,
            var_phi_per_metre: 0.0,
            var_phi_per_second: 0.0,
        }
    }

    /// Signed chord length and chord direction of an increment (backwards: negative length,
    /// the direction of the reversed chord).
    fn chord(u: &Location) -> (f64, f64) {
        let d = u.x.hypot(u.y);
        if d < 1e-12 {
            (0.0, 0.5 * u.phi)
        } else if u.x >= 0.0 {
            (d, u.y.atan2(u.x))
        } else {
            (-d, (-u.y).atan2(-u.x))
        }
    }

    /// The time of an increment that counts for the per-second terms: `dt` while the
    /// odometry moves, 0 when it reports no motion (standing still, or before the first
    /// odometry sample).
    fn moving_time(u: &Location, dt: f64) -> f64 {
        if u.x.abs() + u.y.abs() + u.phi.abs() > 1e-9 {
            dt.max(0.0)
        } else {
            0.0
        }
    }

    /// The systematic correction of a raw increment over `dt` seconds.
    pub fn correct(&self, u: &Location, dt: f64) -> Location {
        let dt = Self::moving_time(u, dt);
        let (d, a) = Self::chord(u);
        let phi = self.w_scale * u.phi + self.w_per_metre * d + self.w_bias * dt;
        let a = a + 0.5 * (phi - u.phi);
        let d = self.v_scale * d;
        Location::new(d * a.cos(), d * a.sin(), phi)
    }

    /// The corrected increment and the covariance of its perturbation `d_u` in the new
    /// robot frame (`u = û ⊕ d_u`), as the filters' `predict` takes it.
    pub fn increment(&self, u: &Location, dt: f64) -> (Location, Matrix3<f64>) {
        let c = self.correct(u, dt);
        let (d, a) = Self::chord(&c);
        let (d, dt) = (d.abs(), Self::moving_time(u, dt));
        let va = self.var_along_per_metre * d + self.var_xy_per_second * dt;
        let vc = self.var_across_per_metre * d + self.var_xy_per_second * dt;
        let vp = self.var_phi_per_radian * c.phi.abs()
            + self.var_phi_per_metre * d
            + self.var_phi_per_second * dt;
        // A floor keeps Q positive definite when standing still.
        let (va, vc, vp) = (va.max(1e-12), vc.max(1e-12), vp.max(1e-12));
        // Along/across the chord → the start frame → the end frame (a rotation by a − φ').
        let (s, co) = (a - c.phi).sin_cos();
        let r = Matrix2::new(co, -s, s, co);
        let xy = r * Matrix2::new(va, 0.0, 0.0, vc) * r.transpose();
        let mut q = Matrix3::zeros();
        q.fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&((xy + xy.transpose()) * 0.5));
        q[(2, 2)] = vp;
        (c, q)
    }

    /// Fits the model on the steps with times in `[from, to]` (s) of a dataset with ground
    /// truth, over consecutive windows of about `window` seconds, the odometry read `lag`
    /// earlier. See the type's docs.
    ///
    /// # Errors
    /// [`ExperimentError::MissingData`] with fewer than 10 windows with truth at both ends
    /// or a singular least-squares problem.
    pub fn fit(
        ds: &Dataset,
        from: f64,
        to: f64,
        window: f64,
        lag: f64,
    ) -> Result<Self, ExperimentError> {
        let tr = &ds.trajectory;
        // Windows: (first step, last step), both with truth.
        let mut windows = Vec::new();
        let mut k0 = tr.partition_point(|s| s.time < from);
        while k0 < tr.len() && tr[k0].time <= to {
            if tr[k0].truth.is_none() {
                k0 += 1;
                continue;
            }
            let mut k1 = k0 + 1;
            while k1 < tr.len() && tr[k1].time < tr[k0].time + window {
                k1 += 1;
            }
            if k1 >= tr.len() || tr[k1].time > to {
                break;
            }
            if tr[k1].truth.is_some() {
                windows.push((k0, k1));
            }
            k0 = k1;
        }
        if windows.len() < 10 {
            return Err(missing(
                ds,
                "odometry fit: fewer than 10 windows with truth",
            ));
        }
        let raw = |k: usize| {
            let a = odometry_at(ds, tr[k - 1].time - lag);
            let b = odometry_at(ds, tr[k].time - lag);
            (a.relative(&b), tr[k].time - tr[k - 1].time)
        };
        let truth_rel = |k0: usize, k1: usize| match (tr[k0].truth, tr[k1].truth) {
            (Some(a), Some(b)) => a.relative(&b),
            _ => Location::identity(),
        };
        // Systematic heading: Δφ_truth ~ [ΣΔφ, Σd, Δt].
        let mut rows = Vec::with_capacity(windows.len());
        let mut target = Vec::with_capacity(windows.len());
        for &(k0, k1) in &windows {
            let mut f = [0.0; 3];
            for k in k0 + 1..=k1 {
                let (u, dt) = raw(k);
                f[0] += u.phi;
                f[1] += Self::chord(&u).0;
                f[2] += Self::moving_time(&u, dt);
            }
            rows.push(f.to_vec());
            target.push(truth_rel(k0, k1).phi);
        }
        let w = least_squares(&rows, &target, false)
            .ok_or_else(|| missing(ds, "odometry fit: singular heading problem"))?;
        let mut m = Self::uncorrected(lag);
        m.w_scale = w[0];
        m.w_per_metre = w[1];
        m.w_bias = w[2];
        // Forward scale: truth displacement on the heading-corrected odometry's.
        let compose = |m: &Self, k0: usize, k1: usize| {
            let mut x = Location::identity();
            let (mut rot, mut dist, mut time) = (0.0, 0.0, 0.0);
            for k in k0 + 1..=k1 {
                let (u, dt) = raw(k);
                let c = m.correct(&u, dt);
                rot += c.phi.abs();
                dist += c.x.hypot(c.y);
                time += Self::moving_time(&u, dt);
                x = x.compose(&c);
            }
            (x, rot, dist, time)
        };
        let (mut num, mut den) = (0.0, 0.0);
        for &(k0, k1) in &windows {
            let (o, _, _, _) = compose(&m, k0, k1);
            let r = truth_rel(k0, k1);
            num += r.x * o.x + r.y * o.y;
            den += o.x * o.x + o.y * o.y;
        }
        if den <= 0.0 {
            return Err(missing(ds, "odometry fit: the robot does not move"));
        }
        m.v_scale = num / den;
        // Random part: squared residuals of the corrected odometry.
        let (mut fp, mut fxy) = (Vec::new(), Vec::new());
        let (mut ep, mut ea, mut ec) = (Vec::new(), Vec::new(), Vec::new());
        for &(k0, k1) in &windows {
            let (o, rot, dist, dt) = compose(&m, k0, k1);
            let r = truth_rel(k0, k1);
            let a = if o.x.hypot(o.y) > 1e-9 {
                o.y.atan2(o.x)
            } else {
                0.0
            };
            let (s, c) = a.sin_cos();
            let (ex, ey) = (r.x - o.x, r.y - o.y);
            ea.push((c * ex + s * ey).powi(2));
            ec.push((-s * ex + c * ey).powi(2));
            ep.push(normalize_angle(r.phi - o.phi).powi(2));
            fp.push(vec![rot, dist, dt]);
            fxy.push(vec![dist, dt]);
        }
        let p = least_squares(&fp, &ep, true)
            .ok_or_else(|| missing(ds, "odometry fit: singular heading-noise problem"))?;
        let a = least_squares(&fxy, &ea, true)
            .ok_or_else(|| missing(ds, "odometry fit: singular position-noise problem"))?;
        let c = least_squares(&fxy, &ec, true)
            .ok_or_else(|| missing(ds, "odometry fit: singular position-noise problem"))?;
        m.var_phi_per_radian = p[0];
        m.var_phi_per_metre = p[1];
        m.var_phi_per_second = p[2];
        m.var_along_per_metre = a[0];
        m.var_across_per_metre = c[0];
        m.var_xy_per_second = 0.5 * (a[1] + c[1]);
        Ok(m)
    }
}

/// Least squares `min |A x − b|` (normal equations; a few unknowns), optionally with
/// `x ≥ 0` (active set: negative coefficients are fixed at 0 and the rest refitted).
fn least_squares(rows: &[Vec<f64>], b: &[f64], non_negative: bool) -> Option<Vec<f64>> {
    let n = rows.first()?.len();
    let mut active = vec![true; n];
    loop {
        let idx: Vec<usize> = (0..n).filter(|&j| active[j]).collect();
        let mut x = vec![0.0; n];
        if idx.is_empty() {
            return Some(x);
        }
        let m = idx.len();
        let mut ata = DMatrix::<f64>::zeros(m, m);
        let mut atb = nalgebra::DVector::<f64>::zeros(m);
        for (r, y) in rows.iter().zip(b) {
            for (i, &ji) in idx.iter().enumerate() {
                atb[i] += r[ji] * y;
                for (j, &jj) in idx.iter().enumerate() {
                    ata[(i, j)] += r[ji] * r[jj];
                }
            }
        }
        let sol = ata.lu().solve(&atb)?;
        for (i, &j) in idx.iter().enumerate() {
            x[j] = sol[i];
        }
        if !non_negative {
            return Some(x);
        }
        match idx
            .iter()
            .copied()
            .filter(|&j| x[j] < 0.0)
            .min_by(|&a, &b| x[a].total_cmp(&x[b]))
        {
            Some(j) => active[j] = false,
            None => return Some(x),
        }
    }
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

/// Whether the sightings pending at step k belong to a burst that goes on at step k + 1
/// (sightings there, less than `window` after the first pending one).
fn burst_continues(ds: &Dataset, k: usize, pending: &[&RangeBearing], window: f64) -> bool {
    let Some(first) = pending.first() else {
        return false;
    };
    k + 1 < ds.trajectory.len()
        && ds.trajectory[k + 1].time - first.time <= window
        && !ds.landmarks_at(k + 1).is_empty()
}

/// Records the estimate of a step whose sightings wait for the rest of their burst.
fn continue_step(estimates: &mut Vec<StepEstimate>, ds: &Dataset, k: usize, eif: &RobotEif) {
    estimates.push(StepEstimate::of_step(ds, k, eif.robot(), &eif.cov()));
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
    let sensor = Sensor::of(ds, opts, false)?;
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
    let mut pending: Vec<&RangeBearing> = Vec::new();
    for k in 0..ds.trajectory.len() {
        let err = step_err(k);
        if k > 0 {
            let (u, q) = increment(ds, k, opts);
            eif.predict(u, q).map_err(|e| err(&e))?;
        }
        pending.extend(
            ds.landmarks_at(k)
                .iter()
                .filter(|m| m.range.is_finite() && m.bearing.is_finite()),
        );
        if burst_continues(ds, k, &pending, opts.burst_window) {
            continue_step(&mut estimates, ds, k, &eif);
            continue;
        }
        let sightings = std::mem::take(&mut pending);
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
        estimates.push(StepEstimate::of_step(ds, k, eif.robot(), &eif.cov()));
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
        let known_gate = opts.known_gate_alpha.map(ChiSquareGate::new).transpose()?;
        let mut kept = Vec::with_capacity(pairs.len());
        for (i, j) in pairs {
            let o = MapPairingObs {
                observed: ObservedEntity::from_uncertain(&obs[i])?,
                map: map[j].1.clone(),
            };
            let inn = eif.innovation(&o)?;
            if known_gate
                .as_ref()
                .is_none_or(|g| g.accepts(inn.mahalanobis2, inn.f.len()))
            {
                kept.push((i, j));
            }
        }
        let pairs = kept;
        if !pairs.is_empty() {
            fuse(eif, &pairs, &all)?;
        }
        return Ok(pairs);
    }
    // Candidates: the landmarks in range and in the field of view of the predicted sensor,
    // both widened by three standard deviations of the robot location.
    let x_ws = eif.robot().compose(&sensor.x_rs);
    let c = eif.cov();
    let s_xy = (c[(0, 0)] + c[(1, 1)]).max(0.0).sqrt();
    let s_phi = c[(2, 2)].max(0.0).sqrt();
    let near: Vec<usize> = map
        .iter()
        .enumerate()
        .filter(|(_, (_, p))| {
            let d = x_ws.inverse_transform_point(&p.loc.translation());
            let r = d.norm();
            let fov =
                opts.half_fov + 3.0 * s_phi + (3.0 * s_xy / r.max(1e-6)).min(std::f64::consts::PI);
            r <= opts.max_range + 3.0 * s_xy && d.y.atan2(d.x).abs() <= fov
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
    let pairs: Vec<(usize, usize)> = match opts.association {
        LandmarkAssociation::UniqueCandidate => {
            let mut uc = UniqueCandidate::new(obs.len(), features.len());
            let mut fused: Vec<(usize, usize)> = Vec::new();
            let (mut obs_done, mut feat_used) = (vec![false; obs.len()], vec![false; near.len()]);
            loop {
                let model = model_at(eif.robot())?;
                let p = to_dyn(&eif.cov());
                let remaining: Vec<usize> = uc
                    .remaining_observations()
                    .into_iter()
                    .filter(|&i| !obs_done[i])
                    .collect();
                if remaining.is_empty() {
                    break;
                }
                let compat = CompatibilityMatrix::compute_for(&model, &p, gate, &remaining)?;
                let rivals = |pairs: Vec<(usize, usize)>| -> Result<_, Box<dyn std::error::Error>> {
                    Ok(match opts.ambiguity_alpha {
                        Some(a) if !pairs.is_empty() => {
                            let wide = ChiSquareGate::new(a)?;
                            let wide_compat =
                                CompatibilityMatrix::compute_for(&model, &p, &wide, &remaining)?;
                            unambiguous_pairs(
                                &wide_compat,
                                &p,
                                &wide,
                                &pairs,
                                opts.ambiguity_margin,
                                opts.ambiguity_max_nodes,
                            )
                        }
                        _ => pairs,
                    })
                };
                // The paper's rule: the sightings with a single compatible landmark; their
                // pairings are unique one by one, and a rival joint hypothesis of the burst
                // (e.g. every sighting shifted by one landmark) still refuses them.
                let round = uc.round(&compat, &p, gate)?;
                let single: Vec<(usize, usize)> = round
                    .pairs
                    .into_iter()
                    .filter(|&(_, j)| !feat_used[j])
                    .collect();
                let mut pairs = rivals(single)?;
                if pairs.is_empty() {
                    // No single sighting is unique (landmarks in clusters 0.2 m apart): the
                    // same rule for the burst as a whole — the pairings that every jointly
                    // compatible hypothesis as large as the best one shares.
                    let best: Vec<(usize, usize)> =
                        jcbb(&compat, &p, gate, &JcbbOptions::default())?
                            .hypothesis
                            .pairs()
                            .into_iter()
                            .filter(|&(_, j)| !feat_used[j])
                            .collect();
                    pairs = rivals(best)?;
                }
                if pairs.is_empty() {
                    break;
                }
                fuse(eif, &pairs, &near)?;
                for &(i, j) in &pairs {
                    obs_done[i] = true;
                    feat_used[j] = true;
                }
                fused.extend(pairs);
            }
            fused
        }
        _ => {
            let model = model_at(eif.robot())?;
            let p = to_dyn(&eif.cov());
            let compat = CompatibilityMatrix::compute(&model, &p, gate)?;
            let h: Hypothesis = if opts.association == LandmarkAssociation::Jcbb {
                jcbb(&compat, &p, gate, &JcbbOptions::default())?.hypothesis
            } else {
                nearest_neighbour(&compat, &p, gate)?
            };
            let mut pairs = h.pairs();
            if let Some(a) = opts.ambiguity_alpha {
                let wide = ChiSquareGate::new(a)?;
                let wide_compat = CompatibilityMatrix::compute(&model, &p, &wide)?;
                pairs = unambiguous_pairs(
                    &wide_compat,
                    &p,
                    &wide,
                    &pairs,
                    opts.ambiguity_margin,
                    opts.ambiguity_max_nodes,
                );
            }
            if !pairs.is_empty() {
                fuse(eif, &pairs, &near)?;
            }
            pairs
        }
    };
    Ok(pairs.into_iter().map(|(i, j)| (i, near[j])).collect())
}

/// The pairings of `best` that every rival hypothesis shares: a rival is any other set of
/// at least `best.len()` pairings (each sighting with one landmark, each landmark once)
/// that is jointly compatible at the wider gate `wide` (the pairing candidates from
/// `compat`, computed at that gate) and whose joint Mahalanobis distance exceeds best's by
/// less than `margin` (a likelihood ratio below `exp(margin / 2)`). A pairing that some
/// rival replaces or drops is ambiguous and refused — the paper's unique-candidate rule
/// (§3) lifted from single sightings to the joint hypothesis of a burst. Returns no pairing
/// when the enumeration exceeds `max_nodes` (then everything counts as ambiguous).
fn unambiguous_pairs(
    compat: &CompatibilityMatrix,
    p: &DMatrix<f64>,
    wide: &ChiSquareGate,
    best: &[(usize, usize)],
    margin: f64,
    max_nodes: usize,
) -> Vec<(usize, usize)> {
    struct Search<'a> {
        compat: &'a CompatibilityMatrix,
        p: &'a DMatrix<f64>,
        wide: &'a ChiSquareGate,
        need: usize,
        limit: f64,
        nodes: usize,
        max_nodes: usize,
        best: Vec<(usize, usize)>,
        common: Vec<(usize, usize)>,
        current: Vec<(usize, usize)>,
        used: Vec<bool>,
    }
    impl Search<'_> {
        /// Returns false when the node budget is exhausted.
        fn visit(&mut self, i: usize, d2: f64) -> bool {
            let n = self.compat.num_observations();
            if self.common.is_empty() || self.current.len() + (n - i) < self.need {
                return true;
            }
            if i == n {
                // A rival (not best itself, close enough): keep only what it shares.
                let mut cur = self.current.clone();
                cur.sort_unstable();
                if cur != self.best && d2 < self.limit {
                    self.common.retain(|c| cur.contains(c));
                }
                return true;
            }
            for c in self.compat.candidates(i) {
                let j = c.feature;
                if self.used[j] {
                    continue;
                }
                self.nodes += 1;
                if self.nodes > self.max_nodes {
                    return false;
                }
                self.current.push((i, j));
                let joint = self
                    .compat
                    .joint_d2(self.p, &self.current)
                    .ok()
                    .filter(|&(d2, dof)| self.wide.accepts(d2, dof));
                if let Some((d2, _)) = joint {
                    self.used[j] = true;
                    let go_on = self.visit(i + 1, d2);
                    self.used[j] = false;
                    if !go_on {
                        return false;
                    }
                }
                self.current.pop();
                if self.common.is_empty() {
                    return true;
                }
            }
            self.visit(i + 1, d2)
        }
    }
    if best.is_empty() {
        return Vec::new();
    }
    let Ok((d2_best, _)) = compat.joint_d2(p, best) else {
        return Vec::new();
    };
    let mut sorted = best.to_vec();
    sorted.sort_unstable();
    let mut s = Search {
        compat,
        p,
        wide,
        need: best.len(),
        limit: d2_best + margin,
        nodes: 0,
        max_nodes,
        best: sorted,
        common: best.to_vec(),
        current: Vec::with_capacity(best.len()),
        used: vec![false; compat.num_features],
    };
    if s.visit(0, 0.0) {
        s.common
    } else {
        Vec::new()
    }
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
    let sensor = Sensor::of(ds, opts, true)?;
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
                // Misread barcodes: each known pairing gated on its own, as in localization.
                if let (Some(a), false) = (opts.known_gate_alpha, pairs.is_empty()) {
                    let g = ChiSquareGate::new(a).map_err(|e| err(&e))?;
                    let features: Vec<MapFeature> = pairs
                        .iter()
                        .map(|&(_, f)| {
                            Ok(MapFeature::in_state(
                                slam.feature_entity(f)?,
                                slam.feature_offset(f)?,
                            ))
                        })
                        .collect::<Result<_, cps_filters::FilterError>>()
                        .map_err(|e| err(&e))?;
                    let us: Vec<UncertainLocation> = pairs
                        .iter()
                        .map(|&(i, _)| {
                            UncertainLocation::centered(
                                obs[i].x_re,
                                obs[i].kind,
                                obs[i].cov.clone(),
                            )
                        })
                        .collect::<Result<_, _>>()
                        .map_err(|e| err(&e))?;
                    let model =
                        EntityModel::new(slam.robot(), Some(0), us, features, slam.state_dim())
                            .map_err(|e| err(&e))?;
                    let k: Vec<usize> = (0..pairs.len()).collect();
                    let own: Vec<Vec<usize>> = k.iter().map(|&q| vec![q]).collect();
                    let compat = CompatibilityMatrix::compute_pairs(
                        &model,
                        &slam.covariance(),
                        &g,
                        &k,
                        &own,
                    )
                    .map_err(|e| err(&e))?;
                    pairs = pairs
                        .into_iter()
                        .enumerate()
                        .filter(|&(q, _)| compat.is_compatible(q, q))
                        .map(|(_, pr)| pr)
                        .collect();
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
                let mut hp = h.pairs();
                if let Some(a) = opts.ambiguity_alpha {
                    let amb = ChiSquareGate::new(a).map_err(|e| err(&e))?;
                    let amb_compat =
                        CompatibilityMatrix::compute(&model, &p, &amb).map_err(|e| err(&e))?;
                    hp = unambiguous_pairs(
                        &amb_compat,
                        &p,
                        &amb,
                        &hp,
                        opts.ambiguity_margin,
                        opts.ambiguity_max_nodes,
                    );
                }
                pairs = hp.into_iter().map(|(i, j)| (i, near[j])).collect();
                // Unpaired sightings (the refused ones are compatible, so never new): new features only if compatible with nothing at the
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
        estimates.push(StepEstimate::of_step(
            ds,
            k,
            slam.robot(),
            &slam.robot_cov(),
        ));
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
