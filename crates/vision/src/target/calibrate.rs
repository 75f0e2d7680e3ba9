//! Calibration from images: detection in every image, then the Tsai calibration of
//! [`crate::calib`] — multi-view for a planar target seen in several images
//! ([`calibrate`]), or the paper's three-position procedure ([`calibrate_three_positions`]):
//! the pattern at three known positions, all corners expressed in one frame, which makes a
//! single non-coplanar point set for Tsai's non-coplanar method (Tsai 1987, §III-C; CPS
//! paper §2, Fig. 1).

use image::GrayImage;
use nalgebra::{Matrix3, Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{
    ChessboardOptions, ChessboardTarget, SquareGridOptions, SquareGridTarget, TargetDetection,
    detect_chessboard, detect_square_grid, load_gray,
};
use crate::calib::{
    Calibration, CalibrationPoints, FullOptions, MultiViewCalibration, MultiViewOptions,
    calibrate_noncoplanar_full, calibrate_planar_views,
};
use crate::camera::SensorConstants;
use crate::rig::{PatternPlacement, camera_in_robot, camera_in_robot_from_calibration};
use crate::{Result, VisionError};
use cps_spmodel::UncertainLocation;

/// A calibration target of either kind.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum CalibrationTarget {
    /// A chessboard (inner-corner grid).
    Chessboard(ChessboardTarget),
    /// The CPS square-grid pattern.
    SquareGrid(SquareGridTarget),
}

/// Options of the calibration from images.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ImageCalibrationOptions {
    /// Chessboard detector options.
    pub chessboard: ChessboardOptions,
    /// Square-grid detector options.
    pub square_grid: SquareGridOptions,
    /// Multi-view calibration options (joint refinement, outlier-view factor).
    pub multi_view: MultiViewOptions,
    /// Calibrate from the images where the target was found and list the others in
    /// [`ImageCalibration::rejected`] (`true`), or fail on the first image without the
    /// target (`false`, default).
    pub skip_failed: bool,
}

impl CalibrationTarget {
    /// Detects the target in one image.
    ///
    /// # Errors
    /// As [`detect_chessboard`] / [`detect_square_grid`].
    pub fn detect(
        &self,
        image: &GrayImage,
        opts: &ImageCalibrationOptions,
    ) -> Result<TargetDetection> {
        match self {
            Self::Chessboard(t) => detect_chessboard(image, t, &opts.chessboard),
            Self::SquareGrid(t) => detect_square_grid(image, t, &opts.square_grid),
        }
    }
}

/// The result of [`calibrate`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImageCalibration {
    /// The multi-view calibration of the used views (cameras, per-view error reports, RMS,
    /// outlier views — indices into `used`, parameter uncertainties).
    pub calibration: MultiViewCalibration,
    /// Indices (into the input images) of the views used, in order.
    pub used: Vec<usize>,
    /// Per-view RMS reprojection error \[pix\] of the used views, in order.
    pub view_rms_px: Vec<f64>,
    /// Input indices of the views flagged as outliers.
    pub outlier_images: Vec<usize>,
    /// The detections of the used views.
    pub detections: Vec<TargetDetection>,
    /// Images without the target, with the reason (only with `skip_failed`).
    pub rejected: Vec<(usize, String)>,
}

fn with_image_index(e: VisionError, k: usize) -> VisionError {
    match e {
        VisionError::TargetNotFound { reason, .. } => VisionError::TargetNotFound {
            image: k.to_string(),
            reason,
        },
        other => other,
    }
}

/// Detects the target in every image (in parallel) and calibrates the camera from all views
/// with the multi-view Tsai calibration ([`calibrate_planar_views`]): camera model, error
/// report per view, outlier-view flags and parameter standard deviations.
///
/// # Errors
/// [`VisionError::TooFewObservations`] without images; with `skip_failed`,
/// [`VisionError::TargetFoundNowhere`] without a single detection; the first detection error (with the image index) unless
/// `skip_failed`; the calibration's errors.
///
/// # Example
/// ```no_run
/// use cps_vision::camera::SensorConstants;
/// use cps_vision::target::{calibrate, load_gray, CalibrationTarget, ChessboardTarget, ImageCalibrationOptions};
/// let images: Vec<_> = ["left01.jpg", "left02.jpg", "left03.jpg"]
///     .iter().map(|p| load_gray(p)).collect::<Result<_, _>>().unwrap();
/// let target = CalibrationTarget::Chessboard(ChessboardTarget::new(9, 6, 25.0).unwrap());
/// let sensor = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
/// let cal = calibrate(&images, &target, &sensor, &ImageCalibrationOptions::default()).unwrap();
/// println!("RMS {:.3} px, f = {:.3} mm", cal.calibration.rms_px, cal.calibration.cameras[0].f);
/// ```
pub fn calibrate(
    images: &[GrayImage],
    target: &CalibrationTarget,
    sensor: &SensorConstants,
    opts: &ImageCalibrationOptions,
) -> Result<ImageCalibration> {
    if images.is_empty() {
        return Err(VisionError::TooFewObservations {
            what: "calibration images",
            found: 0,
            needed: 1,
        });
    }
    let dets: Vec<Result<TargetDetection>> = images
        .par_iter()
        .map(|img| target.detect(img, opts))
        .collect();
    let mut used = Vec::new();
    let mut detections = Vec::new();
    let mut rejected = Vec::new();
    for (k, d) in dets.into_iter().enumerate() {
        match d {
            Ok(d) => {
                used.push(k);
                detections.push(d);
            }
            Err(e) => {
                let e = with_image_index(e, k);
                if opts.skip_failed {
                    rejected.push((k, e.to_string()));
                } else {
                    return Err(e);
                }
            }
        }
    }
    if detections.is_empty() {
        // only reached with `skip_failed` (otherwise the first failure was returned)
        let reason = rejected.first().map(|(_, r)| r.clone()).unwrap_or_default();
        return Err(VisionError::TargetFoundNowhere {
            images: images.len(),
            reason,
        });
    }
    let views: Vec<CalibrationPoints> = detections
        .iter()
        .map(|d| CalibrationPoints::new(d.world_points.clone(), d.image_points.clone()))
        .collect::<Result<_>>()?;
    let calibration = calibrate_planar_views(sensor, &views, &opts.multi_view)?;
    let view_rms_px = calibration
        .reports
        .iter()
        .map(|r| r.distorted.rms)
        .collect();
    let outlier_images = calibration.outlier_views.iter().map(|&v| used[v]).collect();
    Ok(ImageCalibration {
        calibration,
        used,
        view_rms_px,
        outlier_images,
        detections,
        rejected,
    })
}

/// [`calibrate`] on image files ([`load_gray`]).
///
/// # Errors
/// [`VisionError::ImageRead`] for a file that is not a readable image; as [`calibrate`].
pub fn calibrate_files<P: AsRef<std::path::Path>>(
    paths: &[P],
    target: &CalibrationTarget,
    sensor: &SensorConstants,
    opts: &ImageCalibrationOptions,
) -> Result<ImageCalibration> {
    let images = paths.iter().map(load_gray).collect::<Result<Vec<_>>>()?;
    calibrate(&images, target, sensor, opts)
}

/// Expresses the detections of a planar target at several known positions in one frame:
/// detection k's world points are mapped by `(R_k, t_k)` (`p = R_k p_target + t_k`). The
/// result is one (non-coplanar) point set with the detections' image points.
///
/// # Errors
/// [`VisionError::TooFewObservations`] when the lists differ in length or are empty;
/// the point validation of [`CalibrationPoints::new`].
pub fn combine_positions(
    detections: &[TargetDetection],
    transforms: &[(Matrix3<f64>, Vector3<f64>)],
) -> Result<(CalibrationPoints, TargetDetection)> {
    if detections.is_empty() || detections.len() != transforms.len() {
        return Err(VisionError::TooFewObservations {
            what: "pattern positions (one transform per detection)",
            found: transforms.len().min(detections.len()),
            needed: detections.len().max(1),
        });
    }
    let mut world = Vec::new();
    let mut image = Vec::new();
    for (d, (r, t)) in detections.iter().zip(transforms) {
        world.extend(
            d.world_points
                .iter()
                .map(|p| Point3::from(r * p.coords + t)),
        );
        image.extend(d.image_points.iter().copied());
    }
    let det = TargetDetection {
        image_points: image.clone(),
        world_points: world.clone(),
        cols: detections[0].cols,
        rows: detections[0].rows,
    };
    Ok((CalibrationPoints::new(world, image)?, det))
}

/// The result of [`calibrate_three_positions`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ThreePositionCalibration {
    /// The non-coplanar Tsai calibration (full optimisation); the world frame is the
    /// pattern frame of the first position.
    pub calibration: Calibration,
    /// The camera's planar location in the robot frame with covariance (kind Robot).
    pub x_rc: UncertainLocation,
    /// The detections, one per position.
    pub detections: Vec<TargetDetection>,
}

/// The paper's procedure: the pattern photographed at (at least) three measured positions
/// in the robot frame; the corners of all positions, expressed in the frame of the first
/// pattern position ([`PatternPlacement::to_frame_of`]), form one non-coplanar point set,
/// calibrated by Tsai's non-coplanar method with full optimisation. The camera's location
/// on the robot follows from the first placement and the calibration's covariance
/// ([`camera_in_robot_from_calibration`]; [`camera_in_robot`] when the calibration reports
/// no uncertainty).
///
/// # Errors
/// [`VisionError::TooFewObservations`] for fewer than 2 positions or mismatched lists;
/// detection errors (with the image index); the calibration's errors.
pub fn calibrate_three_positions(
    images: &[GrayImage],
    target: &CalibrationTarget,
    placements: &[PatternPlacement],
    sensor: &SensorConstants,
    opts: &ImageCalibrationOptions,
) -> Result<ThreePositionCalibration> {
    if images.len() < 2 || images.len() != placements.len() {
        return Err(VisionError::TooFewObservations {
            what: "pattern positions (images with a placement each)",
            found: images.len().min(placements.len()),
            needed: 2.max(images.len()),
        });
    }
    let detections = images
        .par_iter()
        .enumerate()
        .map(|(k, img)| target.detect(img, opts).map_err(|e| with_image_index(e, k)))
        .collect::<Result<Vec<_>>>()?;
    let transforms: Vec<_> = placements
        .iter()
        .map(|p| p.to_frame_of(&placements[0]))
        .collect();
    let (points, combined) = combine_positions(&detections, &transforms)?;
    let full = FullOptions {
        fit_sx: opts.multi_view.full.fit_sx,
        fit_center: opts.multi_view.full.fit_center,
        ..FullOptions::default()
    };
    let calibration = calibrate_noncoplanar_full(sensor, &points, &full)?;
    let x_rc = match &calibration.uncertainty {
        Some(u) => camera_in_robot_from_calibration(&calibration.camera, u, "", &placements[0])?,
        None => camera_in_robot(&calibration.camera, &combined, &placements[0], None)?.1,
    };
    Ok(ThreePositionCalibration {
        calibration,
        x_rc,
        detections,
    })
}
