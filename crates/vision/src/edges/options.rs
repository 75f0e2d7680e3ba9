//! Options of the vertical-edge detector and the types it returns.

use serde::{Deserialize, Serialize};

use crate::{Result, VisionError};

/// What "vertical" looks like in the (undistorted) image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum VerticalReference {
    /// A level camera (optical axis horizontal, no roll): world verticals are image columns.
    /// This is the CPS rig's case (paper §5.1) and the default.
    Level,
    /// A tilted camera whose vertical vanishing point is known, in homogeneous undistorted
    /// pixel coordinates `(u, v, w)` (`w = 0` for a vanishing point at infinity; `(0, 1, 0)`
    /// is the level case).
    VanishingPoint([f64; 3]),
    /// A tilted camera, vertical vanishing point unknown: it is estimated from the detected
    /// near-vertical lines — an exhaustive search over the intersections of pairs of the
    /// longest lines, scored by the number of lines pointing to each within
    /// `max_angle_deg` (RANSAC's two-line minimal samples, all of them), then weighted
    /// least squares on the inliers' homogeneous coordinates — and used as with
    /// [`VerticalReference::VanishingPoint`]. Candidate lines may deviate from the image
    /// columns by up to [`EdgeOptions::max_tilt_deg`].
    Estimate,
}

/// Options of [`detect_vertical_edges`](super::detect_vertical_edges).
///
/// Gradient values are in grey levels per pixel (the derivative of the intensity along the
/// row, after smoothing along the column). A sharp step of contrast `C` grey levels gives a
/// peak of about `C/2` (the central difference spreads it over two pixels); a step blurred
/// with a Gaussian of σ = 1 px about `0.4 C`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeOptions {
    /// Radius of the binomial smoothing along the column (rows), 0..=3: 0 = none,
    /// 1 = `[1 2 1]` (Sobel), 2 = `[1 4 6 4 1]`, 3 = `[1 6 15 20 15 6 1]`. Smoothing along
    /// the edge does not blur a vertical edge and lowers the noise of the row gradient by
    /// the factor `√(Σw²)/Σw` (0.61, 0.52, 0.47). Default 2.
    pub smoothing_radius: usize,
    /// Low hysteresis threshold on the row gradient (grey levels / px), > 0. Pixels that are
    /// row maxima above it are linked into chains. Default 2.5.
    pub low_threshold: f64,
    /// High hysteresis threshold (grey levels / px), ≥ `low_threshold`. A chain is kept
    /// only if at least one of its pixels reaches it. Default 5.0.
    pub high_threshold: f64,
    /// Largest angle between a pixel's gradient (Sobel) and the image row for the pixel
    /// to count as a point of a near-vertical edge (degrees, 0..90). Default 35.
    pub max_pixel_angle_deg: f64,
    /// Largest column jump (px) between the predicted position of a chain and the next
    /// point linked to it. Bending by radial distortion is a fraction of a pixel per row, so
    /// 1 px is ample. Default 1.0.
    pub link_tolerance: f64,
    /// Rows without a point that a chain may bridge (0 = none). Default 2.
    pub max_gap: usize,
    /// Chains with fewer points are dropped before fitting. Default 8.
    pub min_chain_points: usize,
    /// Largest distance (px, undistorted) of a chain point from the chord of its piece
    /// before the chain is split there (Douglas–Peucker). Default 1.5.
    pub split_tolerance: f64,
    /// Largest row gap (px) across which two collinear pieces of the same polarity are
    /// merged (occlusions, texture, weak stretches). Default 24.
    pub merge_gap: f64,
    /// Largest column offset (px) between two pieces, each extrapolated to the other's
    /// centroid, for them to be merged. Default 1.0.
    pub merge_tolerance: f64,
    /// Minimum edge length (px, undistorted, endpoint to endpoint). Default 30.
    pub min_length: f64,
    /// Largest angle between a fitted line and the image of the vertical direction at the
    /// line (degrees). Default 2.
    pub max_angle_deg: f64,
    /// What the image of the vertical direction is (level camera or vanishing point).
    /// Default [`VerticalReference::Level`].
    pub vertical: VerticalReference,
    /// Largest deviation (degrees) from the image columns of the candidate lines used to
    /// estimate the vanishing point ([`VerticalReference::Estimate`]), and the range of the
    /// lines counted by `EdgeDetector::leaning_lines` in the other modes. Default 20.
    pub max_tilt_deg: f64,
    /// Floor added in quadrature to the column σ (px): the sub-pixel interpolation bias,
    /// which does not average out along a column-aligned edge. The parabola's bias is a
    /// periodic function of the sub-pixel phase with an RMS of about 0.025 px for a
    /// point-spread σ of 0.5–1 px (0 for a sharp, area-sampled step); it is scaled by the
    /// phase coherence of the edge's points (slanted or bent edges average it out).
    /// Default 0.025.
    pub sigma_floor: f64,
    /// Pixels along each image border where no edge point is taken (≥ 1; the smoothing
    /// radius + 1 is always excluded). Default 2.
    pub border: usize,
}

impl Default for EdgeOptions {
    fn default() -> Self {
        Self {
            smoothing_radius: 2,
            low_threshold: 2.5,
            high_threshold: 5.0,
            max_pixel_angle_deg: 35.0,
            link_tolerance: 1.0,
            max_gap: 2,
            min_chain_points: 8,
            split_tolerance: 1.5,
            merge_gap: 24.0,
            merge_tolerance: 1.0,
            min_length: 30.0,
            max_angle_deg: 2.0,
            vertical: VerticalReference::Level,
            max_tilt_deg: 20.0,
            sigma_floor: 0.025,
            border: 2,
        }
    }
}

impl EdgeOptions {
    /// Checks every field's range.
    ///
    /// # Errors
    /// [`VisionError::InvalidEdgeOption`] naming the first offending field.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |name: &'static str, value: f64| Err(VisionError::InvalidEdgeOption { name, value });
        if self.smoothing_radius > 3 {
            return bad("smoothing_radius", self.smoothing_radius as f64);
        }
        let positive = [
            ("low_threshold", self.low_threshold),
            ("link_tolerance", self.link_tolerance),
            ("split_tolerance", self.split_tolerance),
            ("merge_tolerance", self.merge_tolerance),
            ("max_angle_deg", self.max_angle_deg),
            ("max_pixel_angle_deg", self.max_pixel_angle_deg),
            ("max_tilt_deg", self.max_tilt_deg),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, v);
            }
        }
        if !(self.high_threshold.is_finite() && self.high_threshold >= self.low_threshold) {
            return bad("high_threshold", self.high_threshold);
        }
        for (name, v) in [
            ("max_angle_deg", self.max_angle_deg),
            ("max_pixel_angle_deg", self.max_pixel_angle_deg),
            ("max_tilt_deg", self.max_tilt_deg),
        ] {
            if v >= 90.0 {
                return bad(name, v);
            }
        }
        for (name, v) in [
            ("merge_gap", self.merge_gap),
            ("min_length", self.min_length),
            ("sigma_floor", self.sigma_floor),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v);
            }
        }
        if self.min_chain_points < 3 {
            return bad("min_chain_points", self.min_chain_points as f64);
        }
        if let VerticalReference::VanishingPoint(p) = self.vertical {
            let n = p.iter().map(|x| x * x).sum::<f64>();
            if !(n.is_finite() && n > 0.0) {
                return bad("vertical", n);
            }
        }
        Ok(())
    }
}

/// Sign of the intensity change across an edge, from left to right along the row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Polarity {
    /// Intensity increases with the column (dark on the left, light on the right).
    DarkToLight,
    /// Intensity decreases with the column (light on the left, dark on the right).
    LightToDark,
}

impl Polarity {
    /// +1 for [`Polarity::DarkToLight`], −1 for [`Polarity::LightToDark`].
    pub fn sign(self) -> f64 {
        match self {
            Polarity::DarkToLight => 1.0,
            Polarity::LightToDark => -1.0,
        }
    }
}

/// A vertical edge found in an image. All coordinates are undistorted pixel coordinates
/// (column `u`, row `v`, pixel centres at integers) unless named `pixel_*`; without a camera
/// they are the image's own pixel coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerticalEdge {
    /// The column of the edge (px): for [`VerticalReference::Level`] the mean column of the
    /// edge points (the least-squares fit of a vertical line); otherwise the fitted line's
    /// column at `reference_row`.
    pub column: f64,
    /// Standard deviation of `column` (px).
    pub sigma_column: f64,
    /// The row at which `column` holds (px): the centroid row for a level camera, else the
    /// principal point's row (image centre without a camera).
    pub reference_row: f64,
    /// The fitted line `u = line_column + line_slope · (v − line_row)`: column at
    /// `line_row` (px).
    pub line_column: f64,
    /// Slope `du/dv` of the fitted line (px / px).
    pub line_slope: f64,
    /// The centroid row of the fit (px).
    pub line_row: f64,
    /// Covariance of `(line_column, line_slope)`, row-major 2 × 2.
    pub line_cov: [f64; 4],
    /// Length (px, undistorted), endpoint to endpoint.
    pub length: f64,
    /// Upper endpoint (smallest row) on the fitted line, `[u, v]`.
    pub top: [f64; 2],
    /// Lower endpoint (largest row) on the fitted line, `[u, v]`.
    pub bottom: [f64; 2],
    /// Upper endpoint in raw (distorted) pixel coordinates, `[u, v]`.
    pub pixel_top: [f64; 2],
    /// Lower endpoint in raw (distorted) pixel coordinates, `[u, v]`.
    pub pixel_bottom: [f64; 2],
    /// Mean step height across the edge (grey levels, ≥ 0: a point's step height is clamped
    /// at 0, so a chain along a thin line, a ridge rather than a step, can average 0).
    pub contrast: f64,
    /// Dark→light or light→dark, left to right.
    pub polarity: Polarity,
    /// Number of edge points fitted.
    pub points: usize,
    /// RMS distance of the points from the fitted line (px).
    pub rms_residual: f64,
}

impl VerticalEdge {
    /// The fitted line's column at row `v` (undistorted px).
    pub fn column_at(&self, v: f64) -> f64 {
        self.line_column + self.line_slope * (v - self.line_row)
    }
}
