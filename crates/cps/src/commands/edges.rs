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
use cps_vision::edges::{EdgeDetector, EdgeOptions, VerticalEdge, edge_ray, to_gray};
use rayon::prelude::*;
use serde::Serialize;

use super::{check_file, input, input_from, read_json, table};
use crate::cli::CliError;

/// Options of `cps edges`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Writes OUT/edges.json (see docs/outputs.md): per image its vertical \
                        edges (pixel columns, endpoints, σ) and, with --camera, their rays \
                        in the camera's planar frame (rad)."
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
    let edges = EdgeDetector::new(options.clone())
        .and_then(|mut d| d.detect(&g, camera))
        .map_err(|e| input_from(path, &e))?;
    let edges = edges
        .into_iter()
        .map(|e| {
            let ray = match camera {
                Some(c) => {
                    let r = edge_ray(&e, c).map_err(|er| input_from(path, &er))?;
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
    let images = args
        .images
        .par_iter()
        .map(|p| one(p, camera.as_ref(), &options))
        .collect::<Result<Vec<_>, CliError>>()?;
    let out = EdgesOut {
        format: "cps-edges/1",
        camera: args.camera.as_ref().map(|p| p.display().to_string()),
        undistorted: camera.is_some(),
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
