//! `cps edges`: image files → vertical edges and their projection rays (JSON).
//!
//! Each image is decoded (any format the `image` crate reads; colour is converted to grey),
//! its vertical edges are extracted by [`cps_vision::edges::EdgeDetector`], and with
//! `--camera FILE` (a `cps_vision::camera::Camera` as JSON, or the `camera.json` /
//! `calibration.json` that `cps calibrate` writes) the edge points are undistorted and every
//! edge becomes a projection ray `θ = atan((u0 − u)/f)` with `σθ = f σu / (f² + (u − u0)²)`
//! (CPS paper §5.1, [`cps_vision::edges::edge_ray`]). Output: `OUT/edges.json`, documented
//! in `docs/outputs.md`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use cps_vision::camera::Camera;
use cps_vision::edges::{
    EdgeDetector, EdgeOptions, VerticalEdge, VerticalReference, edge_ray, edge_ray_tilted, to_gray,
    vertical_vanishing_point,
};
use rayon::prelude::*;
use serde::Serialize;

use super::{check_file, input, input_from, read_json, table};
use crate::cli::CliError;

/// Options of `cps edges`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Writes OUT/edges.json (see docs/outputs.md): per image its vertical \
                        edges (pixel columns, endpoints, σ) and, with --camera, their rays \
                        in the camera's planar frame (rad).\n\
                        The default --vertical level assumes a level camera (no tilt, no \
                        roll); use --vertical auto for tilted or rolled cameras."
)]
pub struct Args {
    /// Image files (PNG, JPEG, PNM, TIFF; colour is converted to grey).
    #[arg(required = true, value_name = "IMAGE")]
    pub images: Vec<PathBuf>,
    /// Camera model (JSON of `cps_vision::camera::Camera`, or the `camera.json` of
    /// `cps calibrate`): undistorts the edges and gives each its projection ray. The images
    /// must be `nfx` pixels wide.
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// Minimum edge length (px); default: the detector's.
    #[arg(long, value_name = "PX")]
    pub min_length: Option<f64>,
    /// What vertical looks like in the image. `level` (default) ASSUMES A LEVEL CAMERA
    /// (optical axis horizontal, no roll): world verticals are image columns, and lines
    /// leaning more than 2° are dropped (a warning says when many are). `auto`: the
    /// vertical vanishing point is estimated from the image's near-vertical lines (within
    /// 20° of the columns; exhaustive two-line search) and edges are taken along it, for
    /// tilted or rolled cameras. `camera`: the vanishing point of the --camera model's
    /// rotation with its world z axis up (a camera calibrated in a z-up frame, e.g. by
    /// `cps calibrate --dataset`). `U,V,W`: a known vanishing point, homogeneous
    /// undistorted pixels (`0,1,0` is level). With a camera and any mode but `level`, rays
    /// are bearings of the vertical planes in the levelled camera frame.
    #[arg(
        long,
        value_name = "level|auto|camera|U,V,W",
        default_value = "level",
        allow_hyphen_values = true
    )]
    pub vertical: String,
    /// Output directory (created if needed).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// A projection ray in the camera's planar frame (x forward, y left).
#[derive(Debug, Serialize)]
pub struct RayOut {
    /// Bearing θ (rad, counter-clockwise positive, 0 along the optical axis).
    pub theta: f64,
    /// Standard deviation of θ (rad).
    pub sigma_theta: f64,
}

/// One edge with its ray.
#[derive(Debug, Serialize)]
pub struct EdgeOut {
    /// The detector's edge (pixels; see `cps_vision::edges::VerticalEdge`).
    #[serde(flatten)]
    pub edge: VerticalEdge,
    /// Its projection ray (with `--camera` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ray: Option<RayOut>,
}

/// The edges of one image.
#[derive(Debug, Serialize)]
pub struct ImageOut {
    /// The image file as given.
    pub path: String,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// The vertical vanishing point used (homogeneous undistorted px; `null` for `level`).
    pub vanishing_point: Option<[f64; 3]>,
    /// Near-vertical lines (within 20° of the columns) dropped for missing the vertical
    /// by more than 2°.
    pub leaning_lines: usize,
    /// Edges, sorted by column.
    pub edges: Vec<EdgeOut>,
}

/// The whole `edges.json`.
#[derive(Debug, Serialize)]
pub struct EdgesOut {
    /// Format tag: `cps-edges/1`.
    pub format: &'static str,
    /// The camera file, if given.
    pub camera: Option<String>,
    /// Whether edge points were undistorted (a camera was given).
    pub undistorted: bool,
    /// The `--vertical` mode: `level`, `auto`, `camera` or the given `U,V,W`.
    pub vertical: String,
    /// Warnings (also printed on stderr).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// Detector options used.
    pub options: EdgeOptions,
    /// One entry per image, in the order given.
    pub images: Vec<ImageOut>,
}

/// Reads a camera JSON: a `Camera`, or an object holding one under `camera`.
///
/// # Errors
/// [`CliError::Input`] naming the file.
pub(crate) fn read_camera(path: &Path) -> Result<Camera, CliError> {
    let v: serde_json::Value = read_json(path)?;
    let v = match v.get("camera") {
        Some(c) => c.clone(),
        None => v,
    };
    let cam: Camera =
        serde_json::from_value(v).map_err(|e| input(path, format!("not a camera model: {e}")))?;
    cam.validate().map_err(|e| input_from(path, &e))?;
    Ok(cam)
}

/// Reads an image file as 8-bit grey, with one-line errors naming the file.
pub(crate) fn load_gray(path: &Path) -> Result<image::GrayImage, CliError> {
    check_file(path)?;
    let img = image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| input(path, format!("cannot read image: {e}")))?
        .decode()
        .map_err(|e| input(path, format!("not a readable image: {e}")))?;
    let g = to_gray(&img).map_err(|e| input_from(path, &e))?;
    Ok(g.into_owned())
}

/// Parses `--vertical`.
fn vertical(arg: &str, camera: Option<&Camera>) -> Result<VerticalReference, CliError> {
    let bad = |why: &str| CliError::Input(format!("--vertical {arg}: {why}"));
    match arg {
        "level" => Ok(VerticalReference::Level),
        "auto" => Ok(VerticalReference::Estimate),
        "camera" => {
            let cam = camera.ok_or_else(|| bad("needs --camera FILE"))?;
            let vp = vertical_vanishing_point(cam, &nalgebra::Vector3::z())
                .map_err(|e| bad(&crate::cli::one_line(&e)))?;
            Ok(VerticalReference::VanishingPoint(vp))
        }
        _ => {
            let v: Vec<f64> = arg
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| bad("expected level, auto, camera or three numbers U,V,W"))?;
            let [u, vv, w] = v[..] else {
                return Err(bad("expected level, auto, camera or three numbers U,V,W"));
            };
            if !(u.is_finite() && vv.is_finite() && w.is_finite()) || u.hypot(vv).hypot(w) == 0.0 {
                return Err(bad("the vanishing point must be finite and not (0, 0, 0)"));
            }
            Ok(VerticalReference::VanishingPoint([u, vv, w]))
        }
    }
}

fn one(path: &Path, camera: Option<&Camera>, options: &EdgeOptions) -> Result<ImageOut, CliError> {
    let g = load_gray(path)?;
    let (w, h) = g.dimensions();
    if let Some(c) = camera {
        let nfx = c.sensor.nfx.round();
        if (f64::from(w) - nfx).abs() > 0.5 || c.sensor.cy < 0.0 || c.sensor.cy > f64::from(h) {
            return Err(input(
                path,
                format!(
                    "image is {w}x{h} px but the camera expects {nfx} px lines and a \
                     principal point at row {:.1}",
                    c.sensor.cy
                ),
            ));
        }
    }
    let mut det = EdgeDetector::new(options.clone()).map_err(|e| input_from(path, &e))?;
    let edges = det.detect(&g, camera).map_err(|e| input_from(path, &e))?;
    let vp = det.vanishing_point();
    let edges = edges
        .into_iter()
        .map(|e| {
            let ray = match camera {
                Some(c) => {
                    let r = match &vp {
                        Some(vp) => edge_ray_tilted(&e, c, vp),
                        None => edge_ray(&e, c),
                    }
                    .map_err(|er| input_from(path, &er))?;
                    Some(RayOut {
                        theta: r.loc.phi,
                        sigma_theta: r.cov[(1, 1)].max(0.0).sqrt(),
                    })
                }
                None => None,
            };
            Ok(EdgeOut { edge: e, ray })
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    Ok(ImageOut {
        path: path.display().to_string(),
        width: w,
        height: h,
        vanishing_point: vp,
        leaning_lines: det.leaning_lines(),
        edges,
    })
}

/// Runs `cps edges`.
///
/// # Errors
/// [`CliError::Input`] (exit status 2) for a missing or unreadable image, an image of the
/// wrong size for the camera, a bad camera file; [`CliError::Failure`] when the output
/// cannot be written.
pub fn run(args: &Args) -> Result<(), CliError> {
    let t0 = Instant::now();
    let camera = args.camera.as_deref().map(read_camera).transpose()?;
    let mut options = EdgeOptions::default();
    if let Some(l) = args.min_length {
        if !(l.is_finite() && l >= 0.0) {
            return Err(CliError::Input(format!(
                "--min-length {l}: must be a non-negative number"
            )));
        }
        options.min_length = l;
    }
    options.vertical = vertical(&args.vertical, camera.as_ref())?;
    let images = args
        .images
        .par_iter()
        .map(|p| one(p, camera.as_ref(), &options))
        .collect::<Result<Vec<_>, CliError>>()?;
    // a level camera assumed on an image whose near-vertical lines mostly lean: say so
    let warnings: Vec<String> = images
        .iter()
        .filter(|i| {
            matches!(options.vertical, VerticalReference::Level)
                && i.leaning_lines >= 5
                && i.leaning_lines > i.edges.len()
        })
        .map(|i| {
            format!(
                "{}: {} near-vertical lines lean 2–20° from the image columns against {} \
                 edges kept: is the camera tilted or rolled? (--vertical auto)",
                i.path,
                i.leaning_lines,
                i.edges.len()
            )
        })
        .collect();
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let out = EdgesOut {
        format: "cps-edges/1",
        camera: args.camera.as_ref().map(|p| p.display().to_string()),
        undistorted: camera.is_some(),
        vertical: args.vertical.clone(),
        warnings,
        options,
        images,
    };
    let path = args.out.join("edges.json");
    crate::io::write_json(&path, &out)?;
    let rows: Vec<Vec<String>> = out
        .images
        .iter()
        .map(|i| {
            let mean_sigma = if i.edges.is_empty() {
                f64::NAN
            } else {
                i.edges.iter().map(|e| e.edge.sigma_column).sum::<f64>() / i.edges.len() as f64
            };
            vec![
                i.path.clone(),
                format!("{}x{}", i.width, i.height),
                i.edges.len().to_string(),
                format!("{mean_sigma:.3}"),
            ]
        })
        .collect();
    print!(
        "{}",
        table(&["image", "size", "edges", "mean σu px"], &rows)
    );
    println!(
        "wrote {} in {:.2} s",
        path.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
