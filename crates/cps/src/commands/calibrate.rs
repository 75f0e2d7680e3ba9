//! `cps calibrate`: camera calibration (Tsai 1987; CPS paper §2) in three forms.
//!
//! * `--points FILE`: world–image correspondences in Willson's format (`xw yw zw Xf Yf`
//!   per line, mm and pixels) with the sensor constants (`--constants FILE`, the flags
//!   `--ncx … --sx`, or Willson's Photometrics Star I preset by default) → Tsai's coplanar
//!   or non-coplanar method, basic or with full optimisation
//!   ([`cps_vision::calib::calibrate`]).
//! * image files with `--chessboard WxH --square MM` or `--square-grid CxR --square MM`
//!   (or `--square-grid cps`): the target is detected in every image and the camera
//!   calibrated from all views jointly ([`cps_vision::target::calibrate`]).
//! * `--dataset DIR`: each camera of the dataset from its calibration images
//!   (`calibration.json`: the square grid at measured poses in the robot frame): the
//!   detected corners of all positions, expressed in the robot frame, form one
//!   non-coplanar point set calibrated with full optimisation, so that the resulting
//!   camera maps robot-frame points (the dataset's camera model).
//!
//! Outputs (documented in `docs/outputs.md`): `OUT/calibration.json` (parameters, error
//! report, parameter standard deviations), `OUT/camera.json` (the camera model that
//! `cps edges --camera` reads; dataset mode: one per camera, `camera-<name>.json`), and for
//! point files Willson's model dump `OUT/camera.cpcc.dat`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use cps_vision::calib::{
    CalibrationPoints, CorrelatedPair, ErrorReport, FullOptions, Method, OutlierRule,
    ParameterUncertainty, StartCheck, calibrate_noncoplanar_full, format_willson_camera,
    read_willson_points,
};
use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::target::{
    CalibrationTarget, ChessboardTarget, ImageCalibrationOptions, SquareGridTarget,
};
use nalgebra::{Matrix3, Point3, Vector3};
use serde::Serialize;

use super::{check_file, input, input_from, read_json, table};
use crate::cli::CliError;

/// Which Tsai method to run on a point file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// Coplanar or non-coplanar by the data (all z = 0 → coplanar), full optimisation when
    /// there are at least 11 points.
    Auto,
    /// Basic coplanar (Willson's `ccal`).
    Coplanar,
    /// Basic non-coplanar (`nccal`).
    Noncoplanar,
    /// Coplanar with full optimisation (`ccal_fo`).
    CoplanarFull,
    /// Non-coplanar with full optimisation (`nccal_fo`).
    NoncoplanarFull,
}

/// Options of `cps calibrate`.
#[derive(Debug, clap::Args)]
#[command(
    allow_negative_numbers = true,
    after_help = "Examples:\n  cps calibrate --points cd.dat --out cal\n  \
    cps calibrate left*.jpg --chessboard 9x6 --square 25 --out cal\n  \
    cps calibrate --dataset data/cps-lab --out cal\n\
    Negative values may follow their flag (`--cx -5` or `--cx=-5`).\n\
    Writes OUT/calibration.json and OUT/camera.json (see docs/outputs.md)."
)]
pub struct Args {
    /// Dataset directory: calibrate each camera from its calibration images.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["points", "images"])]
    pub dataset: Option<PathBuf>,
    /// Calibration points in Willson's format (`xw yw zw Xf Yf` per line; mm, pixels).
    #[arg(long, value_name = "FILE", conflicts_with = "images")]
    pub points: Option<PathBuf>,
    /// Images of a calibration target (with --chessboard or --square-grid).
    #[arg(value_name = "IMAGE")]
    pub images: Vec<PathBuf>,
    /// Chessboard of W x H inner corners, e.g. `9x6` (with --square).
    #[arg(long, value_name = "WxH", conflicts_with = "square_grid")]
    pub chessboard: Option<String>,
    /// Square-grid target of C x R squares, e.g. `7x5` (with --square), or `cps` for the
    /// paper's pattern (7 x 5 squares of 25 mm, 25 mm apart).
    #[arg(long, value_name = "CxR")]
    pub square_grid: Option<String>,
    /// Side of a square (mm).
    #[arg(long, value_name = "MM")]
    pub square: Option<f64>,
    /// Square grid: gap between neighbouring squares (mm; default: the square side).
    #[arg(long, value_name = "MM")]
    pub spacing: Option<f64>,
    /// Use the images where the target is found and list the others (default: fail).
    #[arg(long)]
    pub skip_failed: bool,
    /// Method for a point file.
    #[arg(long, value_enum, default_value_t = MethodArg::Auto)]
    pub method: MethodArg,
    /// Sensor constants as JSON `{"ncx","nfx","dx","dy","cx","cy","sx"}` (Willson's names
    /// and units: sensor elements, pixels, mm, pixels, 1). Default for point files:
    /// Willson's Photometrics Star I; for images: Ncx = Nfx = image width, dx = dy =
    /// 0.01 mm, centre at the image centre, sx = 1.
    #[arg(long, value_name = "FILE")]
    pub constants: Option<PathBuf>,
    /// Sensor elements along x (overrides the constants).
    #[arg(long)]
    pub ncx: Option<f64>,
    /// Pixels per frame-grabber line.
    #[arg(long)]
    pub nfx: Option<f64>,
    /// Sensor element size along x (mm).
    #[arg(long)]
    pub dx: Option<f64>,
    /// Sensor element size along y (mm).
    #[arg(long)]
    pub dy: Option<f64>,
    /// Image centre column, the start of the estimate (px).
    #[arg(long)]
    pub cx: Option<f64>,
    /// Image centre row (px).
    #[arg(long)]
    pub cy: Option<f64>,
    /// Horizontal scale factor.
    #[arg(long)]
    pub sx: Option<f64>,
    /// Output directory (created if needed).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// A single camera's calibration in `calibration.json`.
#[derive(Debug, Serialize)]
pub struct CameraOut {
    /// Camera name (dataset mode) or `camera`.
    pub name: String,
    /// The method run.
    pub method: Method,
    /// The camera (world → camera: `p_c = R p_w + T`, T in mm).
    pub camera: Camera,
    /// Willson's angles (Rx, Ry, Rz) of R (rad; R = Rz·Ry·Rx).
    pub rpy: [f64; 3],
    /// Focal length in pixels (fx, fy).
    pub focal_px: [f64; 2],
    /// Error statistics on all the calibration points (image mode: every view's points).
    pub report: ErrorReport,
    /// Standard deviations of the estimated parameters, when available.
    pub uncertainty: Option<ParameterUncertainty>,
    /// Parameter pairs with |ρ| ≥ 0.95, strongest first.
    pub correlated: Vec<CorrelatedPair>,
    /// Image mode: per view, the image, its points, RMS and largest error (px), the
    /// outlier flag and the target's pose in the camera.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub views: Vec<ViewOut>,
    /// Image mode: the outlier-view rule (median + k·σ̂ of the views' RMS errors).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outlier_rule: Option<OutlierRule>,
    /// The starts of the nonlinear optimisation and whether the result depends on them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_check: Option<StartCheck>,
    /// Warnings (also printed on stderr).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// Number of calibration points.
    pub points: usize,
    /// Images used (image modes).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub images: Vec<String>,
    /// Images without a detected target (with `--skip-failed`): file and reason.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub rejected: Vec<(String, String)>,
    /// Image mode: the images flagged by the outlier rule (always written, empty when
    /// none).
    pub outlier_images: Vec<String>,
    /// Dataset mode: the manifest's camera model (the truth for simulated data) and the
    /// difference calibrated − manifest of f (mm), κ1 (1/mm²), Cx, Cy (px), T (mm).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub versus_manifest: Option<Versus>,
}

/// One view of an image-mode calibration.
#[derive(Debug, Serialize)]
pub struct ViewOut {
    /// The image file.
    pub image: String,
    /// Number of target points detected.
    pub points: usize,
    /// RMS distorted image-plane error (px).
    pub rms_px: f64,
    /// Largest distorted image-plane error (px).
    pub max_px: f64,
    /// Flagged by the outlier rule.
    pub outlier: bool,
    /// Rotation target → camera (row-major).
    pub r: [[f64; 3]; 3],
    /// Translation target → camera (mm).
    pub t: [f64; 3],
}

/// Calibrated minus manifest values (dataset mode).
#[derive(Debug, Serialize)]
pub struct Versus {
    /// Δf (mm).
    pub f: f64,
    /// Δκ1 (1/mm²).
    pub kappa1: f64,
    /// Differences of the image centre, Cx and Cy (px).
    pub center: [f64; 2],
    /// ΔT (mm).
    pub translation: [f64; 3],
    /// Angle of the rotation between the two R (rad).
    pub rotation: f64,
}

/// The whole `calibration.json`.
#[derive(Debug, Serialize)]
pub struct CalibrationOut {
    /// Format tag: `cps-calibration/1`.
    pub format: &'static str,
    /// `points`, `images` or `dataset`.
    pub mode: &'static str,
    /// The input (point file, dataset directory, or the first image).
    pub source: String,
    /// The sensor constants the calibration started from.
    pub sensor: SensorConstants,
    /// One entry per camera.
    pub cameras: Vec<CameraOut>,
}

fn bad_arg(msg: impl std::fmt::Display) -> CliError {
    CliError::Input(format!("cps calibrate: {msg}"))
}

fn sensor(a: &Args, base: SensorConstants) -> Result<SensorConstants, CliError> {
    let mut s = match &a.constants {
        Some(p) => read_json::<SensorConstants>(p)?,
        None => base,
    };
    for (slot, v) in [
        (&mut s.ncx, a.ncx),
        (&mut s.nfx, a.nfx),
        (&mut s.dx, a.dx),
        (&mut s.dy, a.dy),
        (&mut s.cx, a.cx),
        (&mut s.cy, a.cy),
        (&mut s.sx, a.sx),
    ] {
        if let Some(v) = v {
            *slot = v;
        }
    }
    s.validate().map_err(|e| match &a.constants {
        Some(p) => input_from(p, &e),
        None => bad_arg(crate::cli::one_line(&e)),
    })?;
    Ok(s)
}

fn parse_grid(s: &str, what: &str) -> Result<(usize, usize), CliError> {
    let parse = || -> Option<(usize, usize)> {
        let (a, b) = s.split_once(['x', 'X'])?;
        Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
    };
    parse().ok_or_else(|| bad_arg(format!("{what} {s:?}: expected WxH, e.g. 9x6")))
}

fn camera_out(
    name: &str,
    method: Method,
    camera: Camera,
    report: ErrorReport,
    uncertainty: Option<ParameterUncertainty>,
    points: usize,
) -> CameraOut {
    let fp = camera.focal_length_pixels();
    let correlated = uncertainty
        .as_ref()
        .map(|u| u.correlated_pairs(0.95))
        .unwrap_or_default();
    CameraOut {
        name: name.to_owned(),
        method,
        rpy: camera.rpy(),
        focal_px: [fp.x, fp.y],
        camera,
        report,
        uncertainty,
        correlated,
        views: Vec::new(),
        outlier_rule: None,
        start_check: None,
        warnings: Vec::new(),
        points,
        images: Vec::new(),
        rejected: Vec::new(),
        outlier_images: Vec::new(),
        versus_manifest: None,
    }
}

fn from_points(a: &Args, path: &Path) -> Result<CalibrationOut, CliError> {
    check_file(path)?;
    let sensor = sensor(a, SensorConstants::photometrics_star_i())?;
    let pts = read_willson_points(path).map_err(|e| input_from(path, &e))?;
    let coplanar = pts.is_coplanar();
    let method = match a.method {
        MethodArg::Auto => match (coplanar, pts.len() >= cps_vision::calib::MIN_POINTS_FULL) {
            (true, true) => Method::CoplanarFull,
            (true, false) => Method::Coplanar,
            (false, true) => Method::NonCoplanarFull,
            (false, false) => Method::NonCoplanar,
        },
        MethodArg::Coplanar => Method::Coplanar,
        MethodArg::Noncoplanar => Method::NonCoplanar,
        MethodArg::CoplanarFull => Method::CoplanarFull,
        MethodArg::NoncoplanarFull => Method::NonCoplanarFull,
    };
    let cal =
        cps_vision::calib::calibrate(&sensor, &pts, method).map_err(|e| input_from(path, &e))?;
    let mut c = camera_out(
        "camera",
        cal.method,
        cal.camera,
        cal.report,
        cal.uncertainty,
        pts.len(),
    );
    c.warnings
        .extend(cal.start_check.as_ref().and_then(StartCheck::warning));
    c.start_check = cal.start_check;
    Ok(CalibrationOut {
        format: "cps-calibration/1",
        mode: "points",
        source: path.display().to_string(),
        sensor,
        cameras: vec![c],
    })
}

fn image_target(a: &Args) -> Result<CalibrationTarget, CliError> {
    let square = || {
        a.square
            .ok_or_else(|| bad_arg("--square MM is required with this target"))
    };
    let vision = |e: cps_vision::VisionError| bad_arg(crate::cli::one_line(&e));
    if let Some(c) = &a.chessboard {
        let (w, h) = parse_grid(c, "--chessboard")?;
        return Ok(CalibrationTarget::Chessboard(
            ChessboardTarget::new(w, h, square()?).map_err(vision)?,
        ));
    }
    match a.square_grid.as_deref() {
        Some("cps") if a.square.is_none() => Ok(CalibrationTarget::SquareGrid(
            SquareGridTarget::cps_default(),
        )),
        Some(g) => {
            let (c, r) = parse_grid(if g == "cps" { "7x5" } else { g }, "--square-grid")?;
            let s = square()?;
            let sp = a.spacing.unwrap_or(s);
            Ok(CalibrationTarget::SquareGrid(
                SquareGridTarget::new(c, r, s, sp, sp).map_err(vision)?,
            ))
        }
        None => Err(bad_arg(
            "images need a target: --chessboard WxH --square MM or --square-grid CxR --square MM",
        )),
    }
}

fn from_images(a: &Args) -> Result<CalibrationOut, CliError> {
    let target = image_target(a)?;
    let mut images = Vec::with_capacity(a.images.len());
    for p in &a.images {
        images.push(super::edges::load_gray(p)?);
    }
    let (w, h) = images[0].dimensions();
    for (p, img) in a.images.iter().zip(&images) {
        if img.dimensions() != (w, h) {
            let (iw, ih) = img.dimensions();
            return Err(input(
                p,
                format!(
                    "image is {iw}x{ih} px, but {} is {w}x{h}",
                    a.images[0].display()
                ),
            ));
        }
    }
    let base = SensorConstants {
        ncx: f64::from(w),
        nfx: f64::from(w),
        dx: 0.01,
        dy: 0.01,
        cx: (f64::from(w) - 1.0) / 2.0,
        cy: (f64::from(h) - 1.0) / 2.0,
        sx: 1.0,
    };
    let sensor = sensor(a, base)?;
    if (sensor.nfx - f64::from(w)).abs() > 0.5 {
        return Err(input(
            &a.images[0],
            format!(
                "image is {w} px wide but the sensor constants say Nfx = {}",
                sensor.nfx
            ),
        ));
    }
    let opts = ImageCalibrationOptions {
        skip_failed: a.skip_failed,
        ..ImageCalibrationOptions::default()
    };
    let cal = cps_vision::target::calibrate(&images, &target, &sensor, &opts).map_err(|e| {
        if let cps_vision::VisionError::TargetFoundNowhere { images, reason } = &e {
            // no file is to blame: say so, with the first file's reason
            let why = reason.split_once(": ").map_or(reason.as_str(), |(_, r)| r);
            return bad_arg(format!(
                "--skip-failed: the target was found in none of the {images} images \
                 (first, {}: {why})",
                a.images[0].display()
            ));
        }
        // the library names the image by its index: name the file instead
        let msg = crate::cli::one_line(&e);
        let file = (0..a.images.len())
            .rev()
            .find(|k| msg.contains(&format!("image {k}")))
            .map(|k| a.images[k].clone())
            .unwrap_or_else(|| a.images[0].clone());
        input(&file, msg)
    })?;
    let name = |k: &usize| a.images[*k].display().to_string();
    let mv = cal.calibration;
    let camera = mv.cameras[0].clone();
    let points: usize = cal.detections.iter().map(|d| d.image_points.len()).sum();
    let mut c = camera_out(
        "camera",
        Method::MultiView,
        camera,
        mv.report,
        mv.uncertainty,
        points,
    );
    c.correlated = mv.correlated;
    c.views = cal
        .used
        .iter()
        .zip(&mv.views)
        .zip(&mv.cameras)
        .map(|((k, v), cam)| ViewOut {
            image: name(k),
            points: v.points,
            rms_px: v.rms_px,
            max_px: v.max_px,
            outlier: v.outlier,
            r: [0, 1, 2].map(|i| [0, 1, 2].map(|j| cam.r[(i, j)])),
            t: [cam.t.x, cam.t.y, cam.t.z],
        })
        .collect();
    c.outlier_rule = Some(mv.outlier_rule);
    c.warnings.extend(mv.start_check.warning());
    c.start_check = Some(mv.start_check);
    c.images = cal.used.iter().map(name).collect();
    c.rejected = cal
        .rejected
        .iter()
        .map(|(k, r)| (name(k), r.clone()))
        .collect();
    c.outlier_images = cal.outlier_images.iter().map(name).collect();
    Ok(CalibrationOut {
        format: "cps-calibration/1",
        mode: "images",
        source: a.images[0].display().to_string(),
        sensor,
        cameras: vec![c],
    })
}

fn rot_angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let r = a.transpose() * b;
    ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

fn from_dataset(dir: &Path) -> Result<CalibrationOut, CliError> {
    let ds = crate::cli::load(dir)?;
    let calib_file = dir.join(cps_dataset::CALIBRATION_FILE);
    if ds.manifest.cameras.is_empty() {
        return Err(input(
            &dir.join(cps_dataset::MANIFEST_FILE),
            "the dataset has no cameras",
        ));
    }
    let mut cameras = Vec::new();
    let mut first_sensor = None;
    for cam in &ds.manifest.cameras {
        let truth = cam
            .vision_camera()
            .map_err(|e| input_from(&dir.join(cps_dataset::MANIFEST_FILE), &e))?;
        let sensor = truth.sensor;
        first_sensor.get_or_insert(sensor);
        let mut world = Vec::new();
        let mut image_pts = Vec::new();
        let mut used = Vec::new();
        // Tsai's method needs the world origin in front of the camera (Tz > 0), which the
        // robot origin is not (the cameras sit ahead of it): the points are calibrated in
        // the frame B of the first pattern position (p_B = R_Bᵀ (p_R − t_B), mm) and the
        // camera mapped back to the robot frame afterwards.
        let mut base: Option<(Matrix3<f64>, Vector3<f64>)> = None;
        for ci in ds.calibration.iter().filter(|c| c.camera == cam.name) {
            let cps_dataset::CalibrationPattern::SquareGrid {
                rows,
                cols,
                square,
                pitch,
            } = ci.pattern
            else {
                continue;
            };
            let path = cps_dataset::Dataset::resolve(dir, &ci.path);
            let img = super::edges::load_gray(&path)?;
            if img.dimensions() != (cam.width, cam.height) {
                let (w, h) = img.dimensions();
                return Err(input(
                    &path,
                    format!(
                        "image is {w}x{h} px, camera {} is {}x{}",
                        cam.name, cam.width, cam.height
                    ),
                ));
            }
            let (s_mm, pitch_mm) = (square * 1000.0, pitch * 1000.0);
            let target = SquareGridTarget::new(cols, rows, s_mm, pitch_mm - s_mm, pitch_mm - s_mm)
                .map_err(|e| input_from(&calib_file, &e))?;
            let det = CalibrationTarget::SquareGrid(target)
                .detect(&img, &ImageCalibrationOptions::default())
                .map_err(|e| input_from(&path, &e))?;
            // The detector's target frame (mm) has its origin at the first corner of the
            // square at the image's top left, x to the right and y *down* the image; the
            // dataset's pattern frame P (m) has its origin at the centre of square (0, 0),
            // x along the columns, y along the rows and z out of the printed face, i.e.
            // towards the camera: seen by the camera its y axis points *up*. So square
            // row 0 of P is the image's bottom row, and y flips:
            // p_P = (x_v − s/2, (rows − 1)·pitch + s/2 − y_v). Then p_R = R p_P + t (mm).
            let r = Matrix3::from_fn(|i, j| ci.x_rp.rotation[i][j]);
            let t = Vector3::from(ci.x_rp.translation);
            let top = (rows.saturating_sub(1)) as f64 * pitch_mm + s_mm / 2.0;
            for (pw, pi) in det.world_points.iter().zip(&det.image_points) {
                let p_p = Vector3::new((pw.x - s_mm / 2.0) / 1000.0, (top - pw.y) / 1000.0, 0.0);
                let p_r = (r * p_p + t) * 1000.0;
                let (rb, tb) = *base.get_or_insert((r, t * 1000.0));
                world.push(Point3::from(rb.transpose() * (p_r - tb)));
                image_pts.push(*pi);
            }
            used.push(path.display().to_string());
        }
        if used.is_empty() {
            return Err(input(
                &calib_file,
                format!("no square-grid calibration images of camera {}", cam.name),
            ));
        }
        let pts =
            CalibrationPoints::new(world, image_pts).map_err(|e| input_from(&calib_file, &e))?;
        let n = pts.len();
        let mut cal = calibrate_noncoplanar_full(&sensor, &pts, &FullOptions::default())
            .map_err(|e| input_from(&calib_file, &e))?;
        if let Some((rb, tb)) = base {
            // p_c = R p_B + T = R R_Bᵀ p_R + (T − R R_Bᵀ t_B)
            let r_rc = cal.camera.r * rb.transpose();
            cal.camera.t -= r_rc * tb;
            cal.camera.r = r_rc;
        }
        let c = &cal.camera;
        let versus = Versus {
            f: c.f - truth.f,
            kappa1: c.kappa1 - truth.kappa1,
            center: [c.sensor.cx - truth.sensor.cx, c.sensor.cy - truth.sensor.cy],
            translation: [c.t.x - truth.t.x, c.t.y - truth.t.y, c.t.z - truth.t.z],
            rotation: rot_angle(&c.r, &truth.r),
        };
        let mut out = camera_out(
            &cam.name,
            cal.method,
            cal.camera,
            cal.report,
            cal.uncertainty,
            n,
        );
        out.warnings
            .extend(cal.start_check.as_ref().and_then(StartCheck::warning));
        out.start_check = cal.start_check;
        out.images = used;
        out.versus_manifest = Some(versus);
        cameras.push(out);
    }
    Ok(CalibrationOut {
        format: "cps-calibration/1",
        mode: "dataset",
        source: dir.display().to_string(),
        sensor: first_sensor.unwrap_or_default(),
        cameras,
    })
}

/// Prints a camera's per-view figures, outlier rule, intrinsic σ, strongly correlated
/// pairs and warnings (stdout; warnings on stderr).
fn print_details(c: &CameraOut) {
    let tag = if c.name == "camera" {
        String::new()
    } else {
        format!("{}: ", c.name)
    };
    if !c.views.is_empty() {
        let rows: Vec<Vec<String>> = c
            .views
            .iter()
            .map(|v| {
                vec![
                    v.image.clone(),
                    v.points.to_string(),
                    format!("{:.4}", v.rms_px),
                    format!("{:.4}", v.max_px),
                    if v.outlier { "OUTLIER" } else { "" }.to_owned(),
                ]
            })
            .collect();
        print!(
            "{}",
            table(&["view", "points", "RMS px", "max px", "outlier"], &rows)
        );
    }
    if let Some(r) = &c.outlier_rule {
        println!(
            "{tag}overall RMS {:.4} px over {} points; outlier views: RMS > median {:.4} + {} × σ̂ {:.4} = {:.4} px (σ̂ = max(1.4826·MAD, 0.1·median)): {}",
            c.report.distorted.rms,
            c.points,
            r.median_px,
            r.k,
            r.sigma_px,
            r.threshold_px,
            if c.views.iter().any(|v| v.outlier) {
                c.views
                    .iter()
                    .filter(|v| v.outlier)
                    .map(|v| v.image.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            } else {
                "none".to_owned()
            }
        );
    }
    if let Some(u) = &c.uncertainty {
        let intrinsic = |n: &str| !n.contains(['[', 'R', 'T']);
        let sig: Vec<String> = u
            .names
            .iter()
            .zip(u.values.iter().zip(&u.std))
            .filter(|(n, _)| intrinsic(n))
            .map(|(n, (v, s))| format!("{n} {v:.6e} ± {s:.2e}"))
            .collect();
        println!("{tag}σ: {}", sig.join(", "));
        let shown: Vec<String> = c
            .correlated
            .iter()
            .filter(|p| intrinsic(&p.a) || intrinsic(&p.b))
            .take(8)
            .map(|p| format!("{}~{} {:+.3}", p.a, p.b, p.rho))
            .collect();
        println!(
            "{tag}strongly correlated (|ρ| ≥ 0.95): {} pairs{}{}",
            c.correlated.len(),
            if shown.is_empty() {
                ""
            } else {
                "; with an intrinsic: "
            },
            shown.join(", ")
        );
    }
    for w in &c.warnings {
        eprintln!("warning: {tag}{w}");
    }
}

/// Runs `cps calibrate`.
///
/// # Errors
/// [`CliError::Input`] (exit status 2) for missing or malformed inputs, degenerate data,
/// images without the target; [`CliError::Failure`] when the output cannot be written.
pub fn run(args: &Args) -> Result<(), CliError> {
    let t0 = Instant::now();
    let out = if let Some(d) = &args.dataset {
        from_dataset(d)?
    } else if let Some(p) = &args.points {
        from_points(args, p)?
    } else if !args.images.is_empty() {
        from_images(args)?
    } else {
        return Err(bad_arg(
            "give --points FILE, image files with a target, or --dataset DIR",
        ));
    };
    // every result is computed: now write
    let path = args.out.join("calibration.json");
    if out.mode == "dataset" {
        for c in &out.cameras {
            crate::io::write_json(&args.out.join(format!("camera-{}.json", c.name)), &c.camera)?;
        }
    } else if let Some(c) = out.cameras.first() {
        crate::io::write_json(&args.out.join("camera.json"), &c.camera)?;
        if out.mode == "points" {
            crate::io::write_atomic(
                &args.out.join("camera.cpcc.dat"),
                format_willson_camera(&c.camera).as_bytes(),
            )?;
        }
    }
    crate::io::write_json(&path, &out)?;
    let rows: Vec<Vec<String>> = out
        .cameras
        .iter()
        .map(|c| {
            vec![
                c.name.clone(),
                format!("{:?}", c.method),
                c.points.to_string(),
                format!("{:.4}", c.camera.f),
                format!("{:.3e}", c.camera.kappa1),
                format!("{:.2}/{:.2}", c.camera.sensor.cx, c.camera.sensor.cy),
                format!("{:.4}", c.report.distorted.rms),
                format!("{:.4}", c.report.distorted.max),
                format!("{:.4}", c.report.object_space.rms),
            ]
        })
        .collect();
    print!(
        "{}",
        table(
            &[
                "camera",
                "method",
                "points",
                "f mm",
                "κ1 1/mm²",
                "Cx/Cy px",
                "RMS px",
                "max px",
                "obj mm"
            ],
            &rows
        )
    );
    for c in &out.cameras {
        print_details(c);
    }
    println!(
        "wrote {} in {:.2} s",
        path.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
