//! Tsai calibration (Tsai 1987) from world–image point correspondences: coplanar and
//! non-coplanar, basic and with full optimisation, and a multi-view variant for a planar
//! target seen in several images (the chessboard case).
//!
//! # The method, step by step (Tsai 1987; CPS paper §4, camera calibration)
//!
//! Inputs: the sensor constants (Ncx, Nfx, dx, dy, and the starting Cx, Cy, sx), world
//! points `p_w` \[mm\] and their image points (Xf, Yf) \[pix\].
//!
//! 1. **Distorted sensor coordinates** (§II-B step 4 inverted):
//!    Xd = d'x (Xf − Cx)/sx, Yd = d'y (Yf − Cy).
//! 2. **Radial alignment constraint** (§III-B/C stage 1 step i): (Xd, Yd) is parallel to
//!    (`x_c`, `y_c`) whatever f and κ1 are, so Xd `y_c` = Yd `x_c` is linear in
//!    U = (r1, r2, Tx, r4, r5)/Ty (coplanar, `z_w` = 0) or
//!    U = (sx r1, sx r2, sx r3, sx Tx, r4, r5, r6)/Ty (non-coplanar). Solved by linear
//!    least squares: an SVD of the column-scaled system judges the conditioning (rank
//!    deficiency is reported), the solution is computed through the normal equations with
//!    Willson's arithmetic so that the digits agree.
//! 3. **Ty, its sign, R, sx** (steps ii–iii): |Ty| from the unit-norm rows of R, its sign
//!    from the point farthest from the image centre, R's third row from the first two;
//!    sx = ‖(U1, U2, U3)‖ |Ty| for non-coplanar data.
//! 4. **Linear f and Tz** (stage 2 step i), ignoring distortion:
//!    `[y_c' −Yd] (f, Tz)ᵀ = w_c Yd`. A negative f selects the other rotation solution.
//! 5. **Nonlinear f, Tz, κ1** (stage 2 step ii): Levenberg–Marquardt on the undistorted
//!    sensor-plane error, as Willson's `ccal`/`nccal` ([`calibrate_coplanar`],
//!    [`calibrate_noncoplanar`]) — same residuals, same MINPACK algorithm and settings
//!    ([`WillsonLmSettings`]), hence the same results to the printed digit.
//! 6. **Full optimisation** ([`calibrate_coplanar_full`], [`calibrate_noncoplanar_full`]):
//!    all of R, T, f, κ1, Cx, Cy (and sx for non-coplanar data) refined together on the
//!    *distorted image-plane error in pixels* — the maximum-likelihood criterion for pixel
//!    noise — with an analytic Jacobian and tight tolerances. Willson's `*_fo` programs
//!    minimise the undistorted sensor-plane distance through `lmdif` with ftol = 1e-5 and
//!    a residual (a distance, not its components) whose Jacobian vanishes at a perfect
//!    fit; on noise-free data they stop early (f = 269.164 instead of 270 for the
//!    coplanar set), while this implementation reaches the true parameters. Coplanar data
//!    are optimised from both rotation solutions of step 3 and the better fit is kept.
//! 7. **Multi-view** ([`calibrate_planar_views`]): two starts — steps 1–5 per view
//!    (coplanar) with the given centre, and Zhang's closed form from the views' homographies
//!    (Zhang 2000, §3.1), which does not use it — each followed by one joint refinement of
//!    the shared intrinsics and every view's extrinsics on the block normal equations (the
//!    pose blocks eliminated by the Schur complement: cost linear in the views); the lower
//!    sum of squares is kept, and whether the starts agree is reported.
//!
//! Every full optimisation runs from more than one start (single view: the given centre
//! and the centre of the image points) and records them in a `StartCheck`.
//!
//! The [`ErrorReport`] gives Willson's statistics (distorted/undistorted image-plane
//! error, object-space error, Weng's normalised calibration error) and the per-point
//! errors; [`ParameterUncertainty`] the standard deviation of every estimated parameter
//! from the Jacobian at the optimum.
//!
//! Minimum point counts (Willson's FAQ): 5 coplanar, 7 non-coplanar, 11 for the full
//! optimisation. Degenerate data (Ty ≈ 0, a plane parallel to the image plane, collinear
//! points, coplanar data given to the non-coplanar method) give
//! [`VisionError::DegenerateCalibration`], never NaN.
//!
//! ```
//! use cps_vision::calib::{calibrate_noncoplanar_full, CalibrationPoints, FullOptions};
//! use cps_vision::camera::{Camera, SensorConstants};
//! use nalgebra::{Point3, Vector3};
//!
//! let mut sensor = SensorConstants::photometrics_star_i();
//! sensor.cx = 262.0; // the true centre; the calibration starts from 258, 204
//! sensor.cy = 212.0;
//! let truth = Camera::from_rpy(sensor, 70.0, -6e-4,
//!     [30f64.to_radians(), 1f64.to_radians(), 2f64.to_radians()],
//!     Vector3::new(-100.0, -85.0, 2000.0)).unwrap();
//! let world: Vec<_> = (0..300)
//!     .map(|i| Point3::new(10.0 + 20.0 * ((i / 10) % 10) as f64,
//!                          10.0 + 20.0 * (i % 10) as f64, 20.0 * (i / 100) as f64))
//!     .collect();
//! let image = world.iter().map(|p| truth.project(p).unwrap()).collect();
//! let points = CalibrationPoints::new(world, image).unwrap();
//! let cal = calibrate_noncoplanar_full(&SensorConstants::photometrics_star_i(), &points,
//!     &FullOptions::default()).unwrap();
//! assert!((cal.camera.f - 70.0).abs() < 1e-6);
//! assert!(cal.report.distorted.rms < 1e-6);
//! ```

mod basic;
mod full;
mod linear;

mod report;
mod schur;
mod willson;
mod zhang;

pub use report::{
    CorrelatedPair, ErrorReport, ErrorStats, ParameterUncertainty, PointError, error_report,
};
pub use willson::{
    format_willson_camera, parse_willson_camera, parse_willson_points, read_willson_camera,
    read_willson_points,
};

use nalgebra::{Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, SensorConstants, rotation_from_rpy, rpy_from_rotation};
use crate::{Result, VisionError};

/// World–image correspondences of one view: world points \[mm\] and their image points
/// \[pix\], in the same order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationPoints {
    /// World (target) coordinates \[mm\].
    pub world: Vec<Point3<f64>>,
    /// Image coordinates (Xf column, Yf row) \[pix\].
    pub image: Vec<Point2<f64>>,
}

impl CalibrationPoints {
    /// Builds and validates a point set (as [`CalibrationPoints::validate`], no view).
    ///
    /// # Errors
    /// [`VisionError::PointCountMismatch`], [`VisionError::NonFinitePoint`].
    pub fn new(world: Vec<Point3<f64>>, image: Vec<Point2<f64>>) -> Result<Self> {
        let p = Self { world, image };
        p.validate(None)?;
        Ok(p)
    }

    /// Number of correspondences.
    pub fn len(&self) -> usize {
        self.world.len()
    }

    /// True when there are no correspondences.
    pub fn is_empty(&self) -> bool {
        self.world.is_empty()
    }

    /// True when every world point has z = 0 exactly (Tsai's coplanar case).
    pub fn is_coplanar(&self) -> bool {
        self.world.iter().all(|p| p.z == 0.0)
    }

    /// Checks lengths and finiteness; `view` is the index reported in errors (`None` for
    /// single-view data, whose errors name no view).
    ///
    /// # Errors
    /// [`VisionError::PointCountMismatch`], [`VisionError::NonFinitePoint`].
    pub fn validate(&self, view: Option<usize>) -> Result<()> {
        if self.world.len() != self.image.len() {
            return Err(VisionError::PointCountMismatch {
                view,
                world: self.world.len(),
                image: self.image.len(),
            });
        }
        for (index, (w, i)) in self.world.iter().zip(&self.image).enumerate() {
            if !(w.iter().all(|v| v.is_finite()) && i.iter().all(|v| v.is_finite())) {
                return Err(VisionError::NonFinitePoint { view, index });
            }
        }
        Ok(())
    }

    fn check_count(&self, method: &'static str, needed: usize) -> Result<()> {
        if self.len() < needed {
            return Err(VisionError::TooFewPoints {
                method,
                needed,
                got: self.len(),
            });
        }
        Ok(())
    }

    fn check_coplanar(&self, view: Option<usize>) -> Result<()> {
        if let Some((index, p)) = self.world.iter().enumerate().find(|(_, p)| p.z != 0.0) {
            return Err(VisionError::NotCoplanar {
                view,
                index,
                z: p.z,
            });
        }
        Ok(())
    }
}

/// MINPACK settings of the basic (f, Tz, κ1) refinement; the defaults are Willson's
/// (`cal_main.h` of v3.0b3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WillsonLmSettings {
    /// Relative reduction of the sum of squares below which the solver stops (1e-5).
    pub ftol: f64,
    /// Relative change of the parameters below which it stops (1e-7).
    pub xtol: f64,
    /// Orthogonality of residuals and Jacobian columns below which it stops (0).
    pub gtol: f64,
    /// Forward-difference step parameter: h = √epsfcn · |x| (1e-16, so h = 1e-8 |x|, as
    /// Willson's build of `lmdif` behaves; ≤ 0 selects √ε). MINPACK documents
    /// √max(epsfcn, ε); that step ends the basic runs elsewhere in their flat valley.
    pub epsfcn: f64,
    /// Initial step bound factor (100).
    pub factor: f64,
    /// Function evaluations allowed per parameter (1000: Willson's maxfev = 1000 n).
    pub patience: usize,
    /// Keep Willson's Tx = U4·Ty in the non-coplanar linear stage (true, to reproduce
    /// him); false applies Tsai's Tx = U4·Ty / sx, exact when sx ≠ 1.
    pub willson_tx: bool,
    /// Coplanar data: also refine the other rotation solution when its linear f is
    /// positive and keep the better fit (true). Willson keeps the first one with f > 0;
    /// the two agree whenever his choice is right.
    pub try_both_rotations: bool,
}

impl Default for WillsonLmSettings {
    fn default() -> Self {
        Self {
            ftol: 1e-5,
            xtol: 1e-7,
            gtol: 0.0,
            epsfcn: 1e-16,
            factor: 100.0,
            patience: 1000,
            willson_tx: true,
            try_both_rotations: true,
        }
    }
}

/// Options of the full optimisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FullOptions {
    /// Estimate the image centre Cx, Cy (default true).
    pub fit_center: bool,
    /// Estimate sx — non-coplanar data only; planar multi-view data may estimate it too
    /// (default true; ignored for single-view coplanar data, where it is not observable).
    pub fit_sx: bool,
    /// Relative reduction of the sum of squares below which the solver stops (1e-15).
    pub ftol: f64,
    /// Relative parameter change below which it stops (1e-15).
    pub xtol: f64,
    /// Orthogonality tolerance (1e-15).
    pub gtol: f64,
    /// Residual evaluations allowed, per parameter + 1 (200).
    pub patience: usize,
    /// Settings of the basic stage that starts the full optimisation (default: Willson's,
    /// with Tsai's Tx = U4·Ty / sx).
    pub basic: WillsonLmSettings,
}

impl Default for FullOptions {
    fn default() -> Self {
        Self {
            fit_center: true,
            fit_sx: true,
            ftol: 1e-15,
            xtol: 1e-15,
            gtol: 1e-15,
            patience: 200,
            basic: WillsonLmSettings {
                willson_tx: false,
                ..WillsonLmSettings::default()
            },
        }
    }
}

/// Which calibration was run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Method {
    /// Basic coplanar (Willson's `ccal`): f, Tz, κ1 refined; Cx, Cy, sx fixed.
    Coplanar,
    /// Basic non-coplanar (`nccal`): sx from the linear stage; f, Tz, κ1 refined.
    NonCoplanar,
    /// Coplanar with full optimisation (all but sx).
    CoplanarFull,
    /// Non-coplanar with full optimisation (all parameters).
    NonCoplanarFull,
    /// Planar target in several views, joint refinement.
    MultiView,
}

/// A single-view calibration result.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Calibration {
    /// The calibrated camera (its sensor constants carry the final Cx, Cy, sx).
    pub camera: Camera,
    /// The method used.
    pub method: Method,
    /// Error statistics on the calibration points.
    pub report: ErrorReport,
    /// Standard deviations of the estimated parameters (`None` when the Jacobian at the
    /// optimum is singular or there are no redundant points).
    pub uncertainty: Option<ParameterUncertainty>,
    /// Residual evaluations of the last nonlinear stage.
    pub evaluations: usize,
    /// Termination of the last nonlinear stage, as the solver reported it.
    pub termination: String,
    /// The starts tried by the full optimisation and whether they agree (`None` for the
    /// basic methods, which have a single start).
    pub start_check: Option<StartCheck>,
}

/// Where a nonlinear calibration was started from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum StartKind {
    /// Tsai's linear stages with the image centre given in the sensor constants.
    GivenCenter,
    /// Tsai's linear stages with the image centre at the centre of the image points'
    /// bounding box (single view).
    PointsCenter,
    /// Zhang's closed form from the views' homographies, independent of the given centre
    /// (multi-view planar).
    Homographies,
}

/// One start of a nonlinear calibration and where it ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartResult {
    /// The start.
    pub kind: StartKind,
    /// Image centre (Cx, Cy) of the start \[pix\].
    pub start_center: [f64; 2],
    /// Fitted image centre \[pix\] (`None`: the start failed).
    pub center: Option<[f64; 2]>,
    /// Fitted f \[mm\].
    pub f: Option<f64>,
    /// RMS distorted image-plane error of the fit over all points \[pix\].
    pub rms_px: Option<f64>,
    /// The fit kept (lowest sum of squares).
    pub kept: bool,
}

/// The starts of a nonlinear calibration: the result depends on the start when one of
/// them fails while another converges, or two converge to fits that differ by more than
/// 0.1 % in f, 0.5 px in the centre, or 1 % in RMS error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartCheck {
    /// The starts, in the order tried.
    pub starts: Vec<StartResult>,
    /// True when the starts disagree or one of them fails (see the type's docs); the fit
    /// with the lowest sum of squares is kept.
    pub depends_on_start: bool,
}

impl StartCheck {
    fn new(starts: Vec<StartResult>) -> Self {
        let ok: Vec<&StartResult> = starts.iter().filter(|s| s.center.is_some()).collect();
        // a start that fails where another converges is a dependence too
        let mut depends = !ok.is_empty() && ok.len() < starts.len();
        for (i, a) in ok.iter().enumerate() {
            for b in &ok[i + 1..] {
                let (ca, cb) = (a.center.unwrap_or_default(), b.center.unwrap_or_default());
                let (fa, fb) = (a.f.unwrap_or(0.0), b.f.unwrap_or(0.0));
                let (ra, rb) = (a.rms_px.unwrap_or(0.0), b.rms_px.unwrap_or(0.0));
                let df = (fa - fb).abs() > 1e-3 * fa.abs().max(fb.abs());
                let dc = (ca[0] - cb[0]).hypot(ca[1] - cb[1]) > 0.5;
                let dr = (ra - rb).abs() > 0.01 * ra.max(rb) && (ra - rb).abs() > 1e-6;
                depends |= df || dc || dr;
            }
        }
        Self {
            starts,
            depends_on_start: depends,
        }
    }

    /// A one-line warning when the result depends on the start, `None` otherwise.
    pub fn warning(&self) -> Option<String> {
        if !self.depends_on_start {
            return None;
        }
        let describe = |s: &StartResult| {
            let what = match s.kind {
                StartKind::GivenCenter => "the given centre",
                StartKind::PointsCenter => "the image points' centre",
                StartKind::Homographies => "Zhang's homography start",
            };
            match (s.center, s.f, s.rms_px) {
                (Some(c), Some(f), Some(r)) => format!(
                    "from {what} ({:.1}, {:.1}) px: f {f:.4} mm, centre ({:.1}, {:.1}) px, \
                     RMS {r:.3} px{}",
                    s.start_center[0],
                    s.start_center[1],
                    c[0],
                    c[1],
                    if s.kept { " (kept)" } else { "" }
                ),
                _ => format!(
                    "from {what} ({:.1}, {:.1}) px: failed",
                    s.start_center[0], s.start_center[1]
                ),
            }
        };
        let parts: Vec<String> = self.starts.iter().map(describe).collect();
        Some(format!(
            "the calibration depends on its start; {}",
            parts.join("; ")
        ))
    }
}

/// Minimum points of the basic coplanar method.
pub const MIN_POINTS_COPLANAR: usize = 5;
/// Minimum points of the basic non-coplanar method.
pub const MIN_POINTS_NONCOPLANAR: usize = 7;
/// Minimum points of the full optimisation.
pub const MIN_POINTS_FULL: usize = 11;

/// Multi-view start: views tilted less than this (sine of the angle, 5°) against the image
/// plane do not vote for the shared f.
const MULTI_VIEW_MIN_TILT: f64 = linear::HEAD_ON_TILT;

fn basic_camera(
    min_tilt: f64,
    sensor: &SensorConstants,
    points: &CalibrationPoints,
    coplanar: bool,
    settings: &WillsonLmSettings,
) -> Result<(Camera, usize, String)> {
    let mut lin = if coplanar {
        linear::coplanar(min_tilt, sensor, &points.world, &points.image)?
    } else {
        linear::noncoplanar(sensor, &points.world, &points.image)?
    };
    if lin.head_on {
        // placeholders, replaced by the multi-view start
        let rpy = rpy_from_rotation(&lin.r);
        let camera = Camera {
            sensor: *sensor,
            f: 1.0,
            kappa1: 0.0,
            r: rotation_from_rpy(rpy[0], rpy[1], rpy[2]),
            t: Vector3::new(lin.tx, lin.ty, 1.0),
        };
        return Ok((camera, 0, "head-on view: f, Tz from the other views".into()));
    }
    if !coplanar && !settings.willson_tx {
        lin.tx /= lin.sx; // Tsai 1987, §III-C: Tx = U4 Ty / sx
    }
    let (mut x, mut evaluations, mut termination, obj) =
        basic::refine_f_tz_kappa(&lin, &points.world, settings);
    if coplanar
        && settings.try_both_rotations
        && let Some(alt) = linear::coplanar_alternative(&lin, &points.world)
    {
        let (xa, ea, ta, obj_a) = basic::refine_f_tz_kappa(&alt, &points.world, settings);
        if obj_a < obj {
            (x, evaluations, termination, lin) = (xa, ea, ta, alt);
        }
    }
    let mut s = *sensor;
    s.sx = lin.sx;
    // Willson reports the angles of R; the camera holds the rotation they define (for
    // non-coplanar data that is R itself, for coplanar data R's nearest RPY rotation).
    let rpy = rpy_from_rotation(&lin.r);
    let camera = Camera {
        sensor: s,
        f: x[0],
        kappa1: x[2],
        r: rotation_from_rpy(rpy[0], rpy[1], rpy[2]),
        t: Vector3::new(lin.tx, lin.ty, x[1]),
    };
    if camera.validate().is_err() || camera.t.z <= 0.0 {
        return Err(VisionError::NoConvergence {
            stage: "f, Tz, kappa1 refinement",
            reason: termination,
            best: Box::new(camera),
        });
    }
    Ok((camera, evaluations, termination))
}

/// A camera from a linear estimate and refined (f, Tz, κ1), `None` if invalid.
fn camera_from_linear(
    sensor: &SensorConstants,
    lin: &linear::LinearEstimate,
    x: &Vector3<f64>,
) -> Option<Camera> {
    let mut s = *sensor;
    s.sx = lin.sx;
    let rpy = rpy_from_rotation(&lin.r);
    let camera = Camera {
        sensor: s,
        f: x[0],
        kappa1: x[2],
        r: rotation_from_rpy(rpy[0], rpy[1], rpy[2]),
        t: Vector3::new(lin.tx, lin.ty, x[1]),
    };
    (camera.validate().is_ok() && camera.t.z > 0.0).then_some(camera)
}

/// Basic coplanar Tsai calibration, as Willson's `ccal`: all world points on `z_w` = 0;
/// Cx, Cy, sx fixed at the sensor's values.
///
/// # Errors
/// [`VisionError::TooFewPoints`] (< 5), [`VisionError::NotCoplanar`], invalid data
/// ([`VisionError::NonFinitePoint`], …), [`VisionError::DegenerateCalibration`],
/// [`VisionError::NoConvergence`].
pub fn calibrate_coplanar(
    sensor: &SensorConstants,
    points: &CalibrationPoints,
) -> Result<Calibration> {
    calibrate_coplanar_with(sensor, points, &WillsonLmSettings::default())
}

/// [`calibrate_coplanar`] with explicit solver settings.
///
/// # Errors
/// As [`calibrate_coplanar`].
pub fn calibrate_coplanar_with(
    sensor: &SensorConstants,
    points: &CalibrationPoints,
    settings: &WillsonLmSettings,
) -> Result<Calibration> {
    sensor.validate()?;
    points.validate(None)?;
    points.check_count("coplanar Tsai calibration", MIN_POINTS_COPLANAR)?;
    points.check_coplanar(None)?;
    let (camera, evaluations, termination) =
        basic_camera(linear::MIN_TILT, sensor, points, true, settings)?;
    finish_basic(camera, points, Method::Coplanar, evaluations, termination)
}

/// Basic non-coplanar Tsai calibration, as Willson's `nccal`: sx from the linear stage,
/// Cx, Cy fixed.
///
/// # Errors
/// [`VisionError::TooFewPoints`] (< 7), invalid data,
/// [`VisionError::DegenerateCalibration`] (coplanar or collinear points, Ty ≈ 0, …),
/// [`VisionError::NoConvergence`].
pub fn calibrate_noncoplanar(
    sensor: &SensorConstants,
    points: &CalibrationPoints,
) -> Result<Calibration> {
    calibrate_noncoplanar_with(sensor, points, &WillsonLmSettings::default())
}

/// [`calibrate_noncoplanar`] with explicit solver settings.
///
/// # Errors
/// As [`calibrate_noncoplanar`].
pub fn calibrate_noncoplanar_with(
    sensor: &SensorConstants,
    points: &CalibrationPoints,
    settings: &WillsonLmSettings,
) -> Result<Calibration> {
    sensor.validate()?;
    points.validate(None)?;
    points.check_count("non-coplanar Tsai calibration", MIN_POINTS_NONCOPLANAR)?;
    let (camera, evaluations, termination) =
        basic_camera(linear::MIN_TILT, sensor, points, false, settings)?;
    finish_basic(
        camera,
        points,
        Method::NonCoplanar,
        evaluations,
        termination,
    )
}

fn finish_basic(
    camera: Camera,
    points: &CalibrationPoints,
    method: Method,
    evaluations: usize,
    termination: String,
) -> Result<Calibration> {
    let report = error_report(&camera, points)?;
    let uncertainty = report::basic_uncertainty(&camera, points);
    Ok(Calibration {
        camera,
        method,
        report,
        uncertainty,
        evaluations,
        termination,
        start_check: None,
    })
}

/// The best full optimisation from one image centre: Tsai's start (and, coplanar, its
/// mirrored rotation), the lowest sum of squares kept.
fn full_from_center(
    sensor: &SensorConstants,
    points: &CalibrationPoints,
    coplanar: bool,
    options: &FullOptions,
    free: full::Free,
) -> Result<(f64, full::Refined)> {
    let (start, _, _) = basic_camera(linear::MIN_TILT, sensor, points, coplanar, &options.basic)?;
    let views = std::slice::from_ref(points);
    let mut starts = vec![start];
    if coplanar {
        // Tsai's sign test between the two rotation solutions relies on the linear f, Tz,
        // which distortion and weak perspective can spoil: optimise from both, keep the best
        let lin = linear::coplanar(linear::MIN_TILT, sensor, &points.world, &points.image)?;
        let mirrored = linear::coplanar_mirrored(&lin);
        let (x, _, _, _) = basic::refine_f_tz_kappa(&mirrored, &points.world, &options.basic);
        if let Some(cam) = camera_from_linear(sensor, &mirrored, &x) {
            starts.push(cam);
        }
    }
    let mut best: Option<(f64, full::Refined)> = None;
    let mut first_err = None;
    for mut start in starts {
        if full::Bundle::new(std::slice::from_ref(&start), views, free)
            .residuals_now()
            .is_none()
        {
            // the basic κ1 folds some points (strong distortion): start undistorted
            start.kappa1 = 0.0;
        }
        match full::refine(&[start], views, free, options, "full optimisation") {
            Ok(r) => {
                let sse = full::Bundle::new(&r.cameras, views, free)
                    .residuals_now()
                    .map_or(f64::INFINITY, |v| v.norm_squared());
                if best.as_ref().is_none_or(|(b, _)| sse < *b) {
                    best = Some((sse, r));
                }
            }
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    match (best, first_err) {
        (Some(b), _) => Ok(b),
        (None, Some(e)) => Err(e),
        (None, None) => Err(VisionError::DegenerateCalibration {
            reason: "full optimisation: no usable start".into(),
        }),
    }
}

/// Centre of the bounding box of the image points \[pix\].
fn points_center(points: &CalibrationPoints) -> [f64; 2] {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &points.image {
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
    }
    [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0]
}

fn full_single(
    sensor: &SensorConstants,
    points: &CalibrationPoints,
    coplanar: bool,
    options: &FullOptions,
) -> Result<Calibration> {
    sensor.validate()?;
    points.validate(None)?;
    points.check_count("full-optimisation Tsai calibration", MIN_POINTS_FULL)?;
    if coplanar {
        points.check_coplanar(None)?;
    }
    let free = full::Free {
        center: options.fit_center,
        sx: options.fit_sx && !coplanar,
    };
    // Two starts when the centre is estimated: the given centre and the centre of the
    // image points (a bad given centre can end in a wrong local minimum); the lower sum of
    // squares is kept, and a disagreement is reported in `start_check`.
    let mut centers = vec![(StartKind::GivenCenter, [sensor.cx, sensor.cy])];
    let pc = points_center(points);
    if options.fit_center && (pc[0] - sensor.cx).hypot(pc[1] - sensor.cy) > 1.0 {
        centers.push((StartKind::PointsCenter, pc));
    }
    let n = points.len() as f64;
    let mut results = Vec::new();
    let mut tried = Vec::new();
    let mut given_err = None;
    for (kind, c) in centers {
        let mut s = *sensor;
        (s.cx, s.cy) = (c[0], c[1]);
        match full_from_center(&s, points, coplanar, options, free) {
            Ok((sse, r)) => {
                let cam = &r.cameras[0];
                tried.push(StartResult {
                    kind,
                    start_center: c,
                    center: Some([cam.sensor.cx, cam.sensor.cy]),
                    f: Some(cam.f),
                    rms_px: Some((sse / n).sqrt()),
                    kept: false,
                });
                results.push(Some((sse, r)));
            }
            Err(e) => {
                tried.push(StartResult {
                    kind,
                    start_center: c,
                    center: None,
                    f: None,
                    rms_px: None,
                    kept: false,
                });
                if kind == StartKind::GivenCenter {
                    given_err = Some(e);
                }
                results.push(None);
            }
        }
    }
    let best = results
        .iter()
        .enumerate()
        .filter_map(|(k, r)| r.as_ref().map(|(sse, _)| (k, *sse)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k);
    let Some((_, refined)) = best.and_then(|k| {
        tried[k].kept = true;
        results[k].take()
    }) else {
        return Err(given_err.unwrap_or(VisionError::DegenerateCalibration {
            reason: "full optimisation: no usable start".into(),
        }));
    };
    let camera = refined.cameras[0].clone();
    let report = error_report(&camera, points)?;
    let uncertainty = refined
        .covariance
        .as_ref()
        .map(|c| ParameterUncertainty::from_bundle(c, &refined.cameras, refined.free));
    Ok(Calibration {
        camera,
        method: if coplanar {
            Method::CoplanarFull
        } else {
            Method::NonCoplanarFull
        },
        report,
        uncertainty,
        evaluations: refined.evaluations,
        termination: refined.termination,
        start_check: Some(StartCheck::new(tried)),
    })
}

/// Coplanar calibration with full optimisation of R, T, f, κ1, Cx, Cy (sx stays fixed:
/// it is not observable from one plane), started from [`calibrate_coplanar`].
///
/// # Errors
/// As [`calibrate_coplanar`], with at least 11 points.
pub fn calibrate_coplanar_full(
    sensor: &SensorConstants,
    points: &CalibrationPoints,
    options: &FullOptions,
) -> Result<Calibration> {
    full_single(sensor, points, true, options)
}

/// Non-coplanar calibration with full optimisation of every parameter (R, T, f, κ1,
/// Cx, Cy, sx), started from [`calibrate_noncoplanar`].
///
/// # Errors
/// As [`calibrate_noncoplanar`], with at least 11 points.
pub fn calibrate_noncoplanar_full(
    sensor: &SensorConstants,
    points: &CalibrationPoints,
    options: &FullOptions,
) -> Result<Calibration> {
    full_single(sensor, points, false, options)
}

/// Runs the given single-view method with default options.
///
/// # Errors
/// As the method's function; [`Method::MultiView`] gives
/// [`VisionError::InvalidParameter`] (use [`calibrate_planar_views`]).
pub fn calibrate(
    sensor: &SensorConstants,
    points: &CalibrationPoints,
    method: Method,
) -> Result<Calibration> {
    match method {
        Method::Coplanar => calibrate_coplanar(sensor, points),
        Method::NonCoplanar => calibrate_noncoplanar(sensor, points),
        Method::CoplanarFull => calibrate_coplanar_full(sensor, points, &FullOptions::default()),
        Method::NonCoplanarFull => {
            calibrate_noncoplanar_full(sensor, points, &FullOptions::default())
        }
        Method::MultiView => Err(VisionError::InvalidParameter {
            name: "method (use calibrate_planar_views)",
            value: f64::NAN,
        }),
    }
}

/// Options of the multi-view planar calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MultiViewOptions {
    /// Solver options of the joint refinement; `fit_center` and `fit_sx` choose the
    /// free intrinsics (default: centre free, sx fixed at the sensor's value).
    pub full: FullOptions,
    /// k of the outlier-view rule [`OutlierRule`]: a view is an outlier when its RMS error
    /// exceeds median + k·σ̂ of the views' RMS errors (default 3; > 0).
    pub outlier_k: f64,
    /// Parameter pairs with a correlation coefficient of at least this magnitude are
    /// listed in [`MultiViewCalibration::correlated`] (default 0.95; in (0, 1]).
    pub correlation_threshold: f64,
    /// Solver of the joint refinement (default [`MultiViewSolver::Schur`]).
    pub solver: MultiViewSolver,
}

/// Solver of the multi-view joint refinement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum MultiViewSolver {
    /// Levenberg–Marquardt on the block normal equations, the pose blocks eliminated by
    /// the Schur complement: O(V) per iteration (default).
    Schur,
    /// The `levenberg-marquardt` crate on the dense Jacobian (QR of 2n × (p + 6V)):
    /// O(n V²) per iteration; kept for comparison.
    Dense,
}

impl Default for MultiViewOptions {
    fn default() -> Self {
        Self {
            full: FullOptions {
                fit_sx: false,
                ..FullOptions::default()
            },
            outlier_k: 3.0,
            correlation_threshold: 0.95,
            solver: MultiViewSolver::Schur,
        }
    }
}

/// The figures of one view of a multi-view calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewSummary {
    /// Number of points of the view.
    pub points: usize,
    /// RMS distorted image-plane error of the view \[pix\].
    pub rms_px: f64,
    /// Largest distorted image-plane error of the view \[pix\].
    pub max_px: f64,
    /// Flagged by the [`OutlierRule`].
    pub outlier: bool,
}

/// The robust outlier-view rule and its figures: a view is an outlier when its RMS error
/// exceeds `median + k σ̂`, σ̂ = max(1.4826 MAD, 0.1 median), MAD the median absolute
/// deviation of the views' RMS errors from their median — Hampel's identifier (Hampel,
/// "The influence curve and its role in robust estimation", JASA 69, 1974; Leys et al.,
/// "Detecting outliers: do not use standard deviation around the mean, use absolute
/// deviation around the median", J. Exp. Soc. Psychol. 49, 2013). 1.4826 makes the MAD a
/// consistent σ for Gaussian data; the floor 0.1 × median keeps a set of near-identical
/// views (MAD ≈ 0) from flagging one a few per cent worse (the RMS of 54 points with
/// Gaussian noise scatters by ≈ 7 % from view to view).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OutlierRule {
    /// k.
    pub k: f64,
    /// Median of the views' RMS errors \[pix\].
    pub median_px: f64,
    /// σ̂ \[pix\].
    pub sigma_px: f64,
    /// The threshold median + k σ̂ \[pix\].
    pub threshold_px: f64,
}

impl OutlierRule {
    /// The rule's figures for the views' RMS errors `rms` (px).
    pub fn new(k: f64, rms: &[f64]) -> Self {
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if n == 0 {
                0.0
            } else if n % 2 == 1 {
                v[n / 2]
            } else {
                0.5 * (v[n / 2 - 1] + v[n / 2])
            }
        };
        let m = median(&mut rms.to_vec());
        let mad = median(&mut rms.iter().map(|r| (r - m).abs()).collect());
        let sigma = (1.4826 * mad).max(0.1 * m);
        Self {
            k,
            median_px: m,
            sigma_px: sigma,
            threshold_px: m + k * sigma,
        }
    }

    /// True when an RMS error `rms` (px) is an outlier.
    pub fn is_outlier(&self, rms: f64) -> bool {
        rms > self.threshold_px
    }
}

/// The result of a multi-view calibration.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MultiViewCalibration {
    /// One camera per view: the shared intrinsics with that view's R, T (target → camera).
    pub cameras: Vec<Camera>,
    /// The error report of each view.
    pub reports: Vec<ErrorReport>,
    /// The error report over the points of all views (Willson's statistics).
    pub report: ErrorReport,
    /// RMS of the distorted image-plane error over all points \[pix\].
    pub rms_px: f64,
    /// Largest distorted image-plane error over all points \[pix\].
    pub max_px: f64,
    /// Per-view points, RMS, maximum and outlier flag.
    pub views: Vec<ViewSummary>,
    /// The outlier-view rule with its figures.
    pub outlier_rule: OutlierRule,
    /// Views flagged by the rule.
    pub outlier_views: Vec<usize>,
    /// Standard deviations of the shared intrinsics and of every view's extrinsics.
    pub uncertainty: Option<ParameterUncertainty>,
    /// Parameter pairs with |ρ| ≥ the options' `correlation_threshold`, strongest first.
    pub correlated: Vec<CorrelatedPair>,
    /// The starts tried (Tsai's with the given centre, Zhang's homography start) and
    /// whether the result depends on them.
    pub start_check: StartCheck,
    /// Residual evaluations of the joint refinement.
    pub evaluations: usize,
    /// Termination of the joint refinement.
    pub termination: String,
}

/// Tsai's per-view start of the multi-view calibration (basic coplanar per view with the
/// given centre, shared median f).
fn tsai_multi_start(
    sensor: &SensorConstants,
    views: &[CalibrationPoints],
    options: &MultiViewOptions,
) -> Result<Vec<Camera>> {
    let mut starts = Vec::with_capacity(views.len());
    for (v, view) in views.iter().enumerate() {
        let (cam, _, _) =
            basic_camera(0.0, sensor, view, true, &options.full.basic).map_err(|e| match e {
                VisionError::DegenerateCalibration { reason } => {
                    VisionError::DegenerateCalibration {
                        reason: format!("view {v}: {reason}"),
                    }
                }
                other => other,
            })?;
        starts.push(cam);
    }
    // Shared start: the median f of the views seen at a useful tilt (≥ 5°: f and Tz are
    // separable there), κ1 = 0. A view seen (nearly) head-on, or whose f is off by more
    // than 30 %, keeps its R, Tx, Ty from the radial alignment constraint (reliable at any
    // tilt) and gets Tz from the y equations with f fixed:
    // Tz = Σ Yd (f y_c' − w_c Yd) / Σ Yd².
    let tilted: Vec<f64> = starts
        .iter()
        .filter(|c| c.r[(2, 0)].hypot(c.r[(2, 1)]) >= MULTI_VIEW_MIN_TILT)
        .map(|c| c.f)
        .collect();
    if tilted.is_empty() {
        return Err(VisionError::DegenerateCalibration {
            reason: format!(
                "multi-view calibration: no view is tilted by {:.0}° or more against the \
                 image plane, f cannot be separated from the distances",
                MULTI_VIEW_MIN_TILT.asin().to_degrees()
            ),
        });
    }
    let mut fs = tilted;
    fs.sort_by(f64::total_cmp);
    let f0 = fs[fs.len() / 2];
    for (c, view) in starts.iter_mut().zip(views) {
        let tilt = c.r[(2, 0)].hypot(c.r[(2, 1)]);
        if tilt < MULTI_VIEW_MIN_TILT || (c.f / f0 - 1.0).abs() > 0.3 {
            let (mut num, mut den) = (0.0, 0.0);
            for (p, q) in view.world.iter().zip(&view.image) {
                let yd = sensor.dpy() * (q.y - sensor.cy);
                let yc = c.r[(1, 0)] * p.x + c.r[(1, 1)] * p.y + c.t.y;
                let wc = c.r[(2, 0)] * p.x + c.r[(2, 1)] * p.y;
                num += yd * (f0 * yc - wc * yd);
                den += yd * yd;
            }
            if den > 0.0 && num / den > 0.0 {
                c.t.z = num / den;
            } else {
                c.t.z *= f0 / c.f;
            }
        } else {
            c.t.z *= f0 / c.f;
        }
        c.f = f0;
        c.kappa1 = 0.0;
    }
    Ok(starts)
}

/// Multi-view calibration of one camera from a planar target (`z_w` = 0 in the target
/// frame) seen in several images: joint Levenberg–Marquardt refinement of the shared f,
/// κ1, (Cx, Cy), (sx) and each view's R, T on the distorted pixel error, solved on the
/// block normal equations (Schur complement on the per-view pose blocks: the cost of an
/// iteration grows linearly with the views; module `schur`).
///
/// Two starts: basic coplanar Tsai per view with the sensor's Cx, Cy, sx (the shared f
/// the median of the estimates of the views tilted by 5° or more; views seen (nearly)
/// head-on get R, Tx, Ty from the radial alignment constraint and Tz from the shared f),
/// and Zhang's closed form from the views' homographies, which does not use the given
/// centre (module `zhang`; two views or more). The fit with the lower sum of squares is
/// kept; [`MultiViewCalibration::start_check`] says whether the two disagree.
///
/// `views[v]` holds the target points of image v (mm, z = 0) and their image positions
/// (pixels).
///
/// # Errors
/// [`VisionError::TooFewPoints`] (no view, or a view with < 5 points),
/// [`VisionError::NotCoplanar`], invalid data, [`VisionError::DegenerateCalibration`]
/// when a view is degenerate (collinear points, …) or no view is tilted by 5°,
/// [`VisionError::InvalidParameter`] for out-of-range options,
/// [`VisionError::NoConvergence`].
pub fn calibrate_planar_views(
    sensor: &SensorConstants,
    views: &[CalibrationPoints],
    options: &MultiViewOptions,
) -> Result<MultiViewCalibration> {
    sensor.validate()?;
    if !(options.outlier_k.is_finite() && options.outlier_k > 0.0) {
        return Err(VisionError::InvalidParameter {
            name: "outlier_k",
            value: options.outlier_k,
        });
    }
    if !(options.correlation_threshold > 0.0 && options.correlation_threshold <= 1.0) {
        return Err(VisionError::InvalidParameter {
            name: "correlation_threshold",
            value: options.correlation_threshold,
        });
    }
    if views.is_empty() {
        return Err(VisionError::TooFewPoints {
            method: "multi-view calibration (views)",
            needed: 1,
            got: 0,
        });
    }
    for (v, view) in views.iter().enumerate() {
        view.validate(Some(v))?;
        view.check_count("multi-view calibration (per view)", MIN_POINTS_COPLANAR)?;
        view.check_coplanar(Some(v))?;
    }
    let free = full::Free {
        center: options.full.fit_center,
        sx: options.full.fit_sx,
    };
    let total: usize = views.iter().map(CalibrationPoints::len).sum();
    let n_params = free.n_intrinsics() + 6 * views.len();
    if 2 * total <= n_params {
        return Err(VisionError::TooFewPoints {
            method: "multi-view calibration (all views)",
            needed: n_params / 2 + 1,
            got: total,
        });
    }
    let tsai = tsai_multi_start(sensor, views, options)?;
    let mut candidates = vec![(StartKind::GivenCenter, [sensor.cx, sensor.cy], Some(tsai))];
    if free.center {
        let z = zhang::start(sensor, views);
        let c = z
            .as_ref()
            .map_or([f64::NAN; 2], |c| [c[0].sensor.cx, c[0].sensor.cy]);
        candidates.push((StartKind::Homographies, c, z));
    }
    let mut tried = Vec::new();
    let mut results: Vec<Option<(f64, full::Refined)>> = Vec::new();
    let mut first_err = None;
    for (kind, c, start) in candidates {
        let outcome = start.ok_or(VisionError::DegenerateCalibration {
            reason: "Zhang's start: the homographies do not determine the intrinsics".into(),
        });
        let outcome = outcome.and_then(|s| match options.solver {
            MultiViewSolver::Schur => {
                schur::refine(&s, views, free, &options.full, "multi-view refinement")
            }
            MultiViewSolver::Dense => {
                full::refine(&s, views, free, &options.full, "multi-view refinement")
            }
        });
        match outcome {
            Ok(r) => {
                let sse = full::Bundle::new(&r.cameras, views, free)
                    .residuals_now()
                    .map_or(f64::INFINITY, |v| v.norm_squared());
                let cam = &r.cameras[0];
                tried.push(StartResult {
                    kind,
                    start_center: c,
                    center: Some([cam.sensor.cx, cam.sensor.cy]),
                    f: Some(cam.f),
                    rms_px: Some((sse / total as f64).sqrt()),
                    kept: false,
                });
                results.push(Some((sse, r)));
            }
            Err(e) => {
                tried.push(StartResult {
                    kind,
                    start_center: c,
                    center: None,
                    f: None,
                    rms_px: None,
                    kept: false,
                });
                if kind == StartKind::GivenCenter {
                    first_err = Some(e);
                }
                results.push(None);
            }
        }
    }
    let best = results
        .iter()
        .enumerate()
        .filter_map(|(k, r)| r.as_ref().map(|(sse, _)| (k, *sse)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k);
    let Some((_, refined)) = best.and_then(|k| {
        tried[k].kept = true;
        results[k].take()
    }) else {
        return Err(first_err.unwrap_or(VisionError::DegenerateCalibration {
            reason: "multi-view calibration: no usable start".into(),
        }));
    };
    let mut reports = Vec::with_capacity(views.len());
    for (cam, view) in refined.cameras.iter().zip(views) {
        reports.push(error_report(cam, view)?);
    }
    let report = ErrorReport::combine(&reports);
    let view_rms: Vec<f64> = reports.iter().map(|r| r.distorted.rms).collect();
    let outlier_rule = OutlierRule::new(options.outlier_k, &view_rms);
    let summaries: Vec<ViewSummary> = reports
        .iter()
        .map(|r| ViewSummary {
            points: r.points.len(),
            rms_px: r.distorted.rms,
            max_px: r.distorted.max,
            outlier: outlier_rule.is_outlier(r.distorted.rms),
        })
        .collect();
    let outlier_views = summaries
        .iter()
        .enumerate()
        .filter(|(_, v)| v.outlier)
        .map(|(i, _)| i)
        .collect();
    let uncertainty = refined
        .covariance
        .as_ref()
        .map(|c| ParameterUncertainty::from_bundle(c, &refined.cameras, refined.free));
    let correlated = uncertainty
        .as_ref()
        .map(|u| u.correlated_pairs(options.correlation_threshold))
        .unwrap_or_default();
    Ok(MultiViewCalibration {
        cameras: refined.cameras,
        rms_px: report.distorted.rms,
        max_px: report.distorted.max,
        report,
        reports,
        views: summaries,
        outlier_rule,
        outlier_views,
        uncertainty,
        correlated,
        start_check: StartCheck::new(tried),
        evaluations: refined.evaluations,
        termination: refined.termination,
    })
}
