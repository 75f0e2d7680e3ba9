//! Calibration targets in images: the chessboard and the CPS square-grid pattern.
//!
//! Both detectors take an 8-bit grey image ([`image::GrayImage`]; [`load_gray`] reads and
//! converts any file the `image` crate decodes) and return a [`TargetDetection`]: the
//! image points of the target's corners, refined to sub-pixel accuracy and ordered, matched
//! one to one to the target's known world points, ready for the Tsai calibration.
//!
//! Conventions shared by every target:
//! * **Pixel coordinates**: x to the right, y down, the *centre* of pixel (i, j) at (i, j)
//!   (OpenCV's convention).
//! * **Target frame**: origin at the first corner, x along a row of the target, y down
//!   along a column, z = x × y into the board (away from a camera that faces it), so that a
//!   camera looking squarely at the upright board has the target's axes parallel to its
//!   own (Tsai 1987, §II: world points of a coplanar target lie in z = 0).
//! * **Order**: row by row, `index = row · cols + col`.
//!
//! The detectors are hand-written on top of `image`/`imageproc` (Gaussian smoothing,
//! thresholding, connected components): no crate of the ecosystem detects chessboards or
//! square grids with sub-pixel accuracy without pulling in OpenCV.

mod calibrate;
mod chessboard;
mod render;
mod squares;
mod subpix;

pub use calibrate::{
    CalibrationTarget, ImageCalibration, ImageCalibrationOptions, ThreePositionCalibration,
    calibrate, calibrate_files, calibrate_three_positions, combine_positions,
};
pub use chessboard::{ChessboardOptions, detect_chessboard};
pub use render::{RenderOptions, render_target};
pub use squares::{SquareGridOptions, SquareGridTarget, detect_square_grid};
pub use subpix::{GrayF32, SubPixOptions, refine_corner};

use image::{GrayImage, ImageBuffer, Luma};
use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};

use crate::{Result, VisionError};

/// A chessboard described by its inner corners: `cols × rows` corners (OpenCV's
/// `patternSize = (cols, rows)`) and the side of a square.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChessboardTarget {
    /// Inner corners per row (≥ 2).
    pub cols: usize,
    /// Inner corners per column (≥ 2).
    pub rows: usize,
    /// Side of a square, in the unit of the world points (> 0).
    pub square_size: f64,
}

impl ChessboardTarget {
    /// A validated chessboard description.
    ///
    /// # Errors
    /// [`VisionError::InvalidTarget`] for fewer than 2 corners per side (3 for the detector)
    /// or a square size that is not a positive finite number.
    pub fn new(cols: usize, rows: usize, square_size: f64) -> Result<Self> {
        let t = Self {
            cols,
            rows,
            square_size,
        };
        t.validate()?;
        Ok(t)
    }

    pub(crate) fn validate(&self) -> Result<()> {
        if self.cols < 3 || self.rows < 3 {
            return Err(VisionError::InvalidTarget {
                reason: format!(
                    "chessboard of {}x{} inner corners: at least 3x3 needed",
                    self.cols, self.rows
                ),
            });
        }
        if !(self.square_size.is_finite() && self.square_size > 0.0) {
            return Err(VisionError::InvalidTarget {
                reason: format!("square size {} is not positive", self.square_size),
            });
        }
        Ok(())
    }

    /// World points of the inner corners in the target frame (z = 0), row by row:
    /// corner (col, row) is at (col · s, row · s, 0).
    pub fn world_points(&self) -> Vec<Point3<f64>> {
        (0..self.rows)
            .flat_map(|r| {
                (0..self.cols).map(move |c| {
                    Point3::new(
                        c as f64 * self.square_size,
                        r as f64 * self.square_size,
                        0.0,
                    )
                })
            })
            .collect()
    }
}

/// A planar target's appearance, for renderers (tests, the simulator): the colour at a
/// point (x, y) of the target frame (z = 0), `None` outside the board.
pub trait PlanarTarget {
    /// `Some(true)` where the board is dark, `Some(false)` where it is white, `None` off the
    /// board.
    fn is_dark(&self, x: f64, y: f64) -> Option<bool>;
}

impl PlanarTarget for ChessboardTarget {
    /// The board has `(cols + 1) × (rows + 1)` squares around the inner corners, the square
    /// between corners 0, 1, `cols`, `cols + 1` dark, and a white margin of half a square.
    fn is_dark(&self, x: f64, y: f64) -> Option<bool> {
        let s = self.square_size;
        let (x0, y0) = (-1.5 * s, -1.5 * s);
        let (x1, y1) = ((self.cols as f64 + 0.5) * s, (self.rows as f64 + 0.5) * s);
        if !(x >= x0 && x < x1 && y >= y0 && y < y1) {
            return None;
        }
        let (i, j) = ((x / s).floor() as i64, (y / s).floor() as i64);
        if i < -1 || j < -1 || i > self.cols as i64 - 1 || j > self.rows as i64 - 1 {
            return Some(false);
        }
        Some((i + j).rem_euclid(2) == 0)
    }
}

/// Image points of a target's corners matched to its world points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetDetection {
    /// Corner positions in pixels (centre of pixel (i, j) at (i, j)).
    pub image_points: Vec<Point2<f64>>,
    /// The matching world points in the target frame (z = 0).
    pub world_points: Vec<Point3<f64>>,
    /// The target's grid width: inner corners per row for a chessboard, squares per row
    /// for a square grid.
    pub cols: usize,
    /// The target's grid height (inner-corner rows or square rows).
    pub rows: usize,
}

/// Reads an image file and converts it to 8-bit grey.
///
/// # Errors
/// [`VisionError::ImageRead`] with the decoder's message when the file is missing, not an
/// image or truncated; [`VisionError::TargetImageTooSmall`] when it has no pixels.
pub fn load_gray(path: impl AsRef<std::path::Path>) -> Result<GrayImage> {
    let path = path.as_ref();
    let img = image::open(path).map_err(|e| VisionError::ImageRead {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let g = img.to_luma8();
    check_image_size(&g, 1)?;
    Ok(g)
}

pub(crate) fn check_image_size(img: &GrayImage, min: u32) -> Result<()> {
    let (w, h) = img.dimensions();
    if w < min || h < min {
        return Err(VisionError::TargetImageTooSmall {
            width: w,
            height: h,
            min,
        });
    }
    Ok(())
}

/// Converts an 8-bit grey image to `f32` samples (0–255), the input of [`refine_corner`].
pub fn gray_to_f32_image(img: &GrayImage) -> GrayF32 {
    gray_to_f32(img)
}

pub(crate) fn gray_to_f32(img: &GrayImage) -> GrayF32 {
    let (w, h) = img.dimensions();
    let data = img.as_raw().iter().map(|&v| v as f32).collect();
    ImageBuffer::<Luma<f32>, Vec<f32>>::from_raw(w, h, data)
        .unwrap_or_else(|| ImageBuffer::new(w, h))
}
