//! Segmentation of a scan into uncertain wall segments, corners and door frames.
//!
//! The pipeline (each step cites the work it follows):
//!
//! 1. **Points with covariance** from the range/bearing noise model (see [`crate::scan`]).
//! 2. **Breakpoints** between consecutive valid points `p₋, p` when the bearing gap exceeds
//!    [`SegmentationOptions::max_angle_gap`] or when
//!    `‖p − p₋‖ > r·sin Δθ / sin(λ − Δθ) + k σᵣ(r)`, `r = min(r₋, r)` — the adaptive
//!    breakpoint detector of Borges & Aldon 2004 (§3.1), with λ =
//!    [`SegmentationOptions::breakpoint_lambda`].
//! 3. **Split** (iterative end-point fit, Duda & Hart 1973; Castellanos & Tardós 1996 §3.1):
//!    within a group, the signed distances `dᵢ` of the points to the chord between the
//!    group's (averaged) end points are smoothed by a moving average of
//!    [`SegmentationOptions::split_window`] points; the group is split at the point where
//!    `|d̄ᵢ| / τᵢ` is largest if it exceeds 1, with
//!    `τᵢ = max(split_distance, split_sigmas·σᵣ(rᵢ)/√w)`; a step test (difference of the
//!    mean distances of the `step_window` points before and after a point) runs alongside.
//!    A candidate whose two sides fit one line (the χ² test of step 5) is noise and is not
//!    split. Smoothing is what lets a 3 cm step
//!    (a door leaf set back in its frame) be found under 1 cm noise without splitting
//!    straight walls at noise peaks.
//! 4. **Weighted least-squares line fit** per piece (Pfister, Roumeliotis & Burdick 2003,
//!    §III; Arras & Siegwart 1997): minimise `Σ wᵢ (n(α)·pᵢ − ρ)²` with
//!    `wᵢ = 1 / (nᵀ Cᵢ n)`, the variance of point i across the line, iterated from the
//!    total-least-squares solution. With `tᵢ = d(α)·pᵢ` the abscissa along
//!    `d = (−sin α, cos α)`, `W = Σwᵢ`, `t̄ = Σwᵢtᵢ/W`, `S = Σwᵢ(tᵢ − t̄)²`:
//!
//!    ```text
//!    C(ρ, α) = [ 1/W + t̄²/S   t̄/S ]
//!              [ t̄/S          1/S ]     (the inverse of the Gauss–Newton information)
//!    ```
//! 5. **Merge** of adjacent pieces of one group when the χ² test on their (ρ, α) difference,
//!    `Δᵀ (C₁ + C₂)⁻¹ Δ < χ²₂(merge_confidence)`, passes and the merged fit needs no split.
//!    End points that lie more than [`SegmentationOptions::trim_sigmas`] from their line are
//!    trimmed from the fit (corner vertices, mixed pixels). The segment's *extent* is then
//!    widened again over the neighbouring points of its group within
//!    [`SegmentationOptions::extend_sigmas`] of the line (`σ²` = the point's variance across
//!    the line plus the line's own there), without refitting.
//! 6. **Fit across occluders** (outlier-tolerant segmentation): an isolated return in front
//!    of a wall (dust, a mixed pixel) or anything nearer the sensor (a box, a pillar) breaks
//!    the wall into two groups. Two segments — the second one of the next four — are one wall
//!    when their lines pass the χ² merge test and every point between them lies in front of
//!    the merged line by more than `max(door_min_depth, 3σ)`, with no dropped beam between
//!    (a gap of no returns is not explained by anything nearer). Points on the wall's line
//!    between two occluders block the bridge: allowing them bridged door leaves set back 3 cm
//!    (within the gate) and raised the mean NEES of the cluttered-room segments to 3.4. The wall is refitted on the
//!    points of both sides; the points between become its [`LineSegment::outliers`] (the
//!    nearer segments among them stay their own segments). Repeated, so a wall with several
//!    spurious returns is one segment. A door leaf set back behind its wall is not in front
//!    and is never bridged.
//! 7. **Segments** as SPmodel edges relative to the robot (Castellanos et al. 1999 §2.3):
//!    the reference at the midpoint of the extent, x axis along the segment,
//!    `C_E` of `p = (dy, dφ)` from `C(ρ, α)` by `(dy, dφ) = (−dρ + t dα, dα)`.
//! 8. **Corners** at the intersection `p` of neighbouring segments meeting at more than
//!    [`SegmentationOptions::corner_min_angle`], even when their ends were trimmed back: the
//!    points between the two segments must be contiguous (no missing beam) and each within
//!    `extend_sigmas` of one of the two lines, `p` must be seen between the last point of
//!    the first and the first point of the second (within 3 beam spacings plus 3σ of `p`),
//!    and no farther from either end than the ends are apart plus
//!    [`SegmentationOptions::corner_max_distance`] (across a breakpoint with nothing between,
//!    within `corner_max_distance` of both ends). Both segments are then extended to `p`.
//!    The corner's covariance is the first-order propagation of the two lines' (ρ, α)
//!    covariances through the intersection. **Door frames** at a segment end that is a
//!    visible vertical edge: followed by a gap (no return), by farther points (a range jump
//!    outward, e.g. an open door), or by a parallel segment set back behind it (a closed
//!    door leaf). Both are point entities with covariance.
//!
//! **Direction convention.** Points, and so the two ends of every segment, are ordered by
//! increasing beam angle: the segment's x axis runs from the end seen at the smaller bearing
//! to the end seen at the larger one. Because the scan turns counter-clockwise about the
//! sensor, the sensor always lies on the segment's **+y side** (its left). A wall face seen
//! from any robot pose therefore gets the same direction, and two observations of it pair by
//! the edge–edge constraint (y, φ) without sign flips. [`orient_segment_towards`] re-orients a
//! segment built elsewhere to the same convention.

use cps_spmodel::{EntityKind, Line, Location, Segment, UncertainLocation, normalize_angle};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF};

use crate::scan::{DropCounts, NoiseModel, Scan, ScanPoint};
use crate::{LaserError, Result};

/// Every threshold of the segmentation, with its unit. `Default` fits a SICK LMS-200 class
/// scanner (0.5° or 1° beams, σᵣ ≈ 1 cm, indoor ranges up to ~10 m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentationOptions {
    /// λ of the adaptive breakpoint detector (rad, in (`max_angle_gap`, π/2)): the smallest
    /// angle between a beam and a surface for which consecutive points are still joined.
    /// Default 10°.
    pub breakpoint_lambda: f64,
    /// Range-noise multiple added to the breakpoint distance (dimensionless, ≥ 0). Default 3.
    pub breakpoint_sigmas: f64,
    /// Largest bearing gap between consecutive valid points inside one group (rad, > 0);
    /// larger gaps (missing returns) always break. Default 2.5° (one missing beam at 1°,
    /// four at 0.5°).
    pub max_angle_gap: f64,
    /// Smallest split distance (m, > 0): a piece is split where its smoothed distance to the
    /// chord exceeds this. Default 0.02 (a door leaf set back 3 cm is split off).
    pub split_distance: f64,
    /// Noise multiple of the split distance (dimensionless, ≥ 0): the threshold is at least
    /// `split_sigmas · σᵣ(r) / √split_window`. Default 3.
    pub split_sigmas: f64,
    /// Width of the moving average applied to the point-to-chord distances (points, odd,
    /// 1 = no smoothing, ≤ 15). Default 5.
    pub split_window: usize,
    /// Points on each side of the step test (points, 3–30): a piece also splits where the
    /// mean distances of the points just before and just after a point differ by more than
    /// `max(split_distance, split_sigmas·σᵣ·√(2/step_window))`. Default 7.
    pub step_window: usize,
    /// Confidence of the χ² test (2 dof) that merges adjacent collinear pieces (in (0, 1)).
    /// Default 0.99.
    pub merge_confidence: f64,
    /// A merged piece may exceed the smoothed-distance split threshold by this factor
    /// (dimensionless, ≥ 1): noise peaks that caused a split do not block the merge back, a
    /// corner does. The step test gets no slack.
    /// Default 2.
    pub merge_slack: f64,
    /// End points farther than this many σ from their line are trimmed from the fit
    /// (dimensionless, > 0; σ² = the point's variance across the line). Default 2.
    pub trim_sigmas: f64,
    /// Gate of a point explained by a line (dimensionless, > 0; σ² = the point's variance
    /// across the line plus the line's own there): a segment's extent is widened over the
    /// neighbouring points within it (not refitted), and a corner needs every point between
    /// its two walls within it of one of them. Default 3.
    pub extend_sigmas: f64,
    /// Largest angle between a beam and the normal of the segment it supports (rad, in
    /// (0, π/2]): points seen more obliquely are trimmed from the segment's ends. At grazing
    /// incidence the breakpoint test selects points by their range error, which biases the
    /// line. Default 80° (= 90° − the default λ).
    pub max_incidence: f64,
    /// Fewest points in a segment (≥ 2). Default 10.
    pub min_points: usize,
    /// Shortest segment (m, ≥ 0). Default 0.2.
    pub min_length: f64,
    /// Reweighting iterations of the weighted line fit (0–10). Default 1 (a second pass changes
    /// nothing measurable).
    pub fit_iterations: usize,
    /// Smallest angle between consecutive segments for a corner (rad, in (0, π/2)).
    /// Default 20°.
    pub corner_min_angle: f64,
    /// Largest distance from a corner (line intersection) to the segment ends it joins (m,
    /// > 0). Default 0.3.
    pub corner_max_distance: f64,
    /// Smallest depth of a step or jump behind a segment end for a door frame (m, > 0).
    /// Default 0.02 (a leaf set back 3 cm).
    pub door_min_depth: f64,
}

impl Default for SegmentationOptions {
    fn default() -> Self {
        Self {
            breakpoint_lambda: 10f64.to_radians(),
            breakpoint_sigmas: 3.0,
            max_angle_gap: 2.5f64.to_radians(),
            split_distance: 0.02,
            split_sigmas: 3.0,
            split_window: 5,
            step_window: 7,
            merge_confidence: 0.99,
            merge_slack: 2.0,
            trim_sigmas: 2.0,
            extend_sigmas: 3.0,
            max_incidence: 80f64.to_radians(),
            min_points: 10,
            min_length: 0.2,
            fit_iterations: 1,
            corner_min_angle: 20f64.to_radians(),
            corner_max_distance: 0.3,
            door_min_depth: 0.02,
        }
    }
}

impl SegmentationOptions {
    /// A preset that explains as much of a cluttered real scan as possible with short
    /// segments (polyline coverage, e.g. for display or scan matching): `min_points` 3,
    /// `min_length` 0.03 m, `breakpoint_lambda` 5°, the rest as [`Default`]. The default
    /// options keep only walls worth mapping.
    pub fn dense() -> Self {
        Self {
            min_points: 3,
            min_length: 0.03,
            breakpoint_lambda: 5f64.to_radians(),
            ..Self::default()
        }
    }

    /// Checks every option against its documented range.
    ///
    /// # Errors
    /// [`LaserError::InvalidOption`] naming the first offending field.
    pub fn validate(&self) -> Result<()> {
        use std::f64::consts::FRAC_PI_2;
        let bad = |name: &'static str, value: f64| Err(LaserError::InvalidOption { name, value });
        let in_open = |v: f64, lo: f64, hi: f64| v.is_finite() && v > lo && v < hi;
        if !in_open(self.max_angle_gap, 0.0, FRAC_PI_2) {
            return bad("max_angle_gap", self.max_angle_gap);
        }
        if !in_open(self.breakpoint_lambda, self.max_angle_gap, FRAC_PI_2) {
            return bad("breakpoint_lambda", self.breakpoint_lambda);
        }
        if !(self.breakpoint_sigmas.is_finite() && self.breakpoint_sigmas >= 0.0) {
            return bad("breakpoint_sigmas", self.breakpoint_sigmas);
        }
        if !in_open(self.split_distance, 0.0, f64::INFINITY) {
            return bad("split_distance", self.split_distance);
        }
        if !(self.split_sigmas.is_finite() && self.split_sigmas >= 0.0) {
            return bad("split_sigmas", self.split_sigmas);
        }
        if self.split_window.is_multiple_of(2) || self.split_window > 15 {
            return bad("split_window", self.split_window as f64);
        }
        if !(3..=30).contains(&self.step_window) {
            return bad("step_window", self.step_window as f64);
        }
        if !in_open(self.merge_confidence, 0.0, 1.0) {
            return bad("merge_confidence", self.merge_confidence);
        }
        if !(self.merge_slack.is_finite() && self.merge_slack >= 1.0) {
            return bad("merge_slack", self.merge_slack);
        }
        if !in_open(self.trim_sigmas, 0.0, f64::INFINITY) {
            return bad("trim_sigmas", self.trim_sigmas);
        }
        if !in_open(self.extend_sigmas, 0.0, f64::INFINITY) {
            return bad("extend_sigmas", self.extend_sigmas);
        }
        if !(self.max_incidence > 0.0 && self.max_incidence <= FRAC_PI_2) {
            return bad("max_incidence", self.max_incidence);
        }
        if self.min_points < 2 {
            return bad("min_points", self.min_points as f64);
        }
        if !(self.min_length.is_finite() && self.min_length >= 0.0) {
            return bad("min_length", self.min_length);
        }
        if self.fit_iterations > 10 {
            return bad("fit_iterations", self.fit_iterations as f64);
        }
        if !in_open(self.corner_min_angle, 0.0, FRAC_PI_2) {
            return bad("corner_min_angle", self.corner_min_angle);
        }
        if !in_open(self.corner_max_distance, 0.0, f64::INFINITY) {
            return bad("corner_max_distance", self.corner_max_distance);
        }
        if !in_open(self.door_min_depth, 0.0, f64::INFINITY) {
            return bad("door_min_depth", self.door_min_depth);
        }
        Ok(())
    }
}

/// A wall segment extracted from a scan, in the robot frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineSegment {
    /// The segment as an SPmodel edge relative to the robot: reference at the midpoint,
    /// x axis along the segment in the direction of increasing beam angle (the sensor on its
    /// +y side), `p = (dy, dφ)` with covariance `C_E`, extent `[−L/2, L/2]`.
    pub segment: Segment,
    /// The supporting line `q·(cos α, sin α) = ρ` in the robot frame with the covariance of
    /// `(ρ, α)`, normalised to `ρ ≥ 0`.
    pub line: Line,
    /// Index of the first supporting point in [`ScanFeatures::points`] (the valid points,
    /// not the beams: they differ once readings are dropped).
    pub first: usize,
    /// Index of the last supporting point (inclusive); the support is `first..=last`, less
    /// the [`LineSegment::outliers`].
    pub last: usize,
    /// Beam numbers (indices into [`Scan::ranges`]) of the first and last supporting points.
    pub beams: [usize; 2],
    /// Indices into [`ScanFeatures::points`] of the points inside `first..=last` that are not
    /// part of the fit: isolated returns in front of the wall (dust, a mixed pixel, a thin
    /// occluder) across which the wall was fitted. Empty for most segments.
    pub outliers: Vec<usize>,
    /// Σ of the squared normalised residuals of the supporting points (≈ χ² with n − 2 dof).
    pub chi2: f64,
}

impl LineSegment {
    /// Number of supporting points (the outliers inside the span excluded).
    pub fn num_points(&self) -> usize {
        self.last + 1 - self.first - self.outliers.len()
    }

    /// Endpoints in the robot frame, in beam order.
    pub fn endpoints(&self) -> (Vector2<f64>, Vector2<f64>) {
        self.segment.endpoints()
    }

    /// Length (m).
    pub fn length(&self) -> f64 {
        self.segment.length()
    }
}

/// What a point feature is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum FeatureKind {
    /// Two segments meet turning away from the sensor (the inside of a room corner).
    ConcaveCorner,
    /// Two segments meet turning towards the sensor (the outside corner of a box or pillar).
    ConvexCorner,
    /// A segment end that is a visible vertical edge at a discontinuity: a gap with no return,
    /// a jump outward in range (open door, silhouette of a box), or a parallel surface set
    /// back behind it (a closed door leaf).
    DoorFrame,
}

/// A corner or door frame: a point entity in the robot frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointFeature {
    /// Point entity (kind [`EntityKind::Point`], φ = 0, so `C_E` is the covariance of the
    /// point's (x, y) in the robot frame).
    pub entity: UncertainLocation,
    /// What it is.
    pub kind: FeatureKind,
    /// Indices into [`ScanFeatures::segments`] of the segments it belongs to: both for a
    /// corner (in beam order), one for a door frame.
    pub segments: [Option<usize>; 2],
}

impl PointFeature {
    /// Position in the robot frame (m).
    pub fn position(&self) -> Vector2<f64> {
        self.entity.loc.translation()
    }

    /// Covariance of the position (m²).
    pub fn covariance(&self) -> Matrix2<f64> {
        let c = &self.entity.cov;
        Matrix2::new(c[(0, 0)], c[(0, 1)], c[(1, 0)], c[(1, 1)])
    }
}

/// Everything extracted from one scan.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ScanFeatures {
    /// Number of beams in the scan.
    pub beams: usize,
    /// Number of invalid beams dropped (NaN, ±∞, below min range, at or beyond max range).
    pub dropped: usize,
    /// The dropped beams by reason (no return, too short, NaN).
    pub drops: DropCounts,
    /// The valid beams as points in the robot frame, in beam order.
    pub points: Vec<ScanPoint>,
    /// Wall segments, in beam order.
    pub segments: Vec<LineSegment>,
    /// Corners and door frames, in beam order.
    pub features: Vec<PointFeature>,
}

impl ScanFeatures {
    /// Empties all vectors (keeping their capacity).
    pub fn clear(&mut self) {
        self.beams = 0;
        self.dropped = 0;
        self.drops = DropCounts::default();
        self.points.clear();
        self.segments.clear();
        self.features.clear();
    }

    /// Fraction of the valid points that lie within `k` σ of some segment (σ² = the point's
    /// variance across the line plus the line's own variance there), counting only
    /// projections inside the segment's extent widened by 5 cm. 1 when there are no points.
    pub fn explained_fraction(&self, k: f64) -> f64 {
        if self.points.is_empty() {
            return 1.0;
        }
        let mut hit = 0usize;
        for (i, p) in self.points.iter().enumerate() {
            // Supporting segment first (the common case), then any other.
            let own = self.segments.iter().find(|s| s.first <= i && i <= s.last);
            let ok = own.is_some_and(|s| within(s, p, k))
                || self.segments.iter().any(|s| within(s, p, k));
            if ok {
                hit += 1;
            }
        }
        hit as f64 / self.points.len() as f64
    }
}

fn within(s: &LineSegment, p: &ScanPoint, k: f64) -> bool {
    let q = s.segment.edge.loc.inverse_transform_point(&p.pos);
    if q.x < s.segment.start - 0.05 || q.x > s.segment.end + 0.05 {
        return false;
    }
    let c = &s.segment.edge.cov;
    let var_line = c[(0, 0)] + 2.0 * q.x * c[(0, 1)] + q.x * q.x * c[(1, 1)];
    let (sn, cs) = s.segment.edge.loc.phi.sin_cos();
    let n = Vector2::new(-sn, cs);
    let var_pt = (n.transpose() * p.cov * n)[(0, 0)];
    q.y.abs() <= k * (var_line + var_pt).max(0.0).sqrt()
}

/// Reverses a segment's direction (x axis turned by π, extent mirrored). The covariance of
/// `(dy, dφ)` changes the sign of its off-diagonal term (dy → −dy, dφ → dφ).
pub fn reverse_segment(seg: &Segment) -> Segment {
    let l = seg.edge.loc;
    let mut edge = seg.edge.clone();
    edge.loc = Location::new(l.x, l.y, l.phi + std::f64::consts::PI);
    if edge.pert.len() == 2 {
        edge.pert[0] = -edge.pert[0];
    }
    if edge.cov.nrows() == 2 && edge.cov.ncols() == 2 {
        edge.cov[(0, 1)] = -edge.cov[(0, 1)];
        edge.cov[(1, 0)] = -edge.cov[(1, 0)];
    }
    Segment {
        edge,
        start: -seg.end,
        end: -seg.start,
    }
}

/// The segment oriented so that `viewpoint` (a point in the segment's reference frame, e.g.
/// the sensor position) lies on its +y side — this crate's direction convention. A viewpoint
/// on the line itself leaves the segment unchanged.
pub fn orient_segment_towards(seg: &Segment, viewpoint: &Vector2<f64>) -> Segment {
    let q = seg.edge.loc.inverse_transform_point(viewpoint);
    if q.y < 0.0 {
        reverse_segment(seg)
    } else {
        seg.clone()
    }
}

/// A line fit in the oriented form: `α` is chosen so that `d = (−sin α, cos α)` points from
/// the first to the last supporting point (then ρ may be negative).
#[derive(Debug, Clone, Copy)]
struct Fit {
    rho: f64,
    alpha: f64,
    /// Covariance of (ρ, α).
    c_rr: f64,
    c_ra: f64,
    c_aa: f64,
    chi2: f64,
    /// Abscissas along d of the projected first and last points.
    t0: f64,
    t1: f64,
    /// Supporting points s..=e.
    s: usize,
    e: usize,
}

impl Fit {
    #[inline]
    fn normal(&self) -> (f64, f64) {
        let (s, c) = self.alpha.sin_cos();
        (c, s)
    }
    /// Signed distance to the +y side of the oriented edge (the sensor's side).
    #[inline]
    fn side(&self, p: &Vector2<f64>) -> f64 {
        let (c, s) = self.normal();
        self.rho - (c * p.x + s * p.y)
    }
    #[inline]
    fn point_at(&self, t: f64) -> Vector2<f64> {
        let (c, s) = self.normal();
        Vector2::new(self.rho * c - t * s, self.rho * s + t * c)
    }
    fn cov(&self) -> Matrix2<f64> {
        Matrix2::new(self.c_rr, self.c_ra, self.c_ra, self.c_aa)
    }
    /// Abscissa of the projection of `p` on the line.
    #[inline]
    fn abscissa(&self, p: &Vector2<f64>) -> f64 {
        let (c, s) = self.normal();
        -s * p.x + c * p.y
    }
    /// Whether point `q` lies within `k` σ of the line (σ² = the point's variance across
    /// the line plus the line's own there).
    #[inline]
    fn explains(&self, q: &ScanPoint, k: f64) -> bool {
        let (c, s) = self.normal();
        let r = c * q.pos.x + s * q.pos.y - self.rho;
        let v = var_normal(q, c, s) + self.var_across(self.abscissa(&q.pos)).max(0.0);
        r * r <= k * k * v
    }
    /// Variance across the line of the line's point at abscissa t.
    #[inline]
    fn var_across(&self, t: f64) -> f64 {
        self.c_rr - 2.0 * t * self.c_ra + t * t * self.c_aa
    }
    fn is_finite(&self) -> bool {
        [
            self.rho, self.alpha, self.c_rr, self.c_ra, self.c_aa, self.t0, self.t1,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// Variance of a point across the line of normal (c, s).
#[inline]
fn var_normal(p: &ScanPoint, c: f64, s: f64) -> f64 {
    let m = &p.cov;
    (c * c * m[(0, 0)] + 2.0 * c * s * m[(0, 1)] + s * s * m[(1, 1)]).max(1e-12)
}

/// Weighted total least squares on the points of `pts` (weights from the normal `alpha_w`
/// if given): returns (α, ρ). One pass over the points, coordinates shifted by `o`.
#[inline]
fn weighted_tls<'a, I: Iterator<Item = &'a ScanPoint>>(
    pts: I,
    o: Vector2<f64>,
    alpha_w: Option<f64>,
) -> Option<(f64, f64)> {
    let (cw, sw) = match alpha_w {
        Some(a) => {
            let (s, c) = a.sin_cos();
            (c, s)
        }
        None => (1.0, 0.0),
    };
    let (mut w, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for p in pts {
        let wi = if alpha_w.is_some() {
            1.0 / var_normal(p, cw, sw)
        } else {
            1.0
        };
        let x = p.pos.x - o.x;
        let y = p.pos.y - o.y;
        w += wi;
        sx += wi * x;
        sy += wi * y;
        sxx += wi * x * x;
        sxy += wi * x * y;
        syy += wi * y * y;
    }
    if w.is_nan() || w <= 0.0 {
        return None;
    }
    let (mx, my) = (sx / w, sy / w);
    let cxx = sxx - w * mx * mx;
    let cxy = sxy - w * mx * my;
    let cyy = syy - w * my * my;
    let alpha = 0.5 * (-2.0 * cxy).atan2(cyy - cxx);
    let (s, c) = alpha.sin_cos();
    let rho = (mx + o.x) * c + (my + o.y) * s;
    Some((alpha, rho))
}

/// The weighted line fit of `pts[s..=e]` with its covariance (Pfister et al. 2003, §III).
fn fit_line(pts: &[ScanPoint], s: usize, e: usize, iterations: usize) -> Option<Fit> {
    if e <= s || e >= pts.len() {
        return None;
    }
    let seg = &pts[s..=e];
    fit_points(|| seg.iter(), s, e, iterations)
}

/// The weighted line fit of the points of several disjoint ranges `parts` (in beam order,
/// inclusive): a wall seen on both sides of something nearer the sensor.
fn fit_parts(pts: &[ScanPoint], parts: &[(usize, usize)], iterations: usize) -> Option<Fit> {
    let (&(s, _), &(_, e)) = (parts.first()?, parts.last()?);
    if e <= s || e >= pts.len() || parts.iter().any(|&(a, b)| b < a || b >= pts.len()) {
        return None;
    }
    fit_points(
        || parts.iter().flat_map(|&(a, b)| pts[a..=b].iter()),
        s,
        e,
        iterations,
    )
}

/// The fit of the points `mk()` yields (first `pts[s]`, last `pts[e]`).
#[inline]
fn fit_points<'a, I: Iterator<Item = &'a ScanPoint>>(
    mk: impl Fn() -> I,
    s: usize,
    e: usize,
    iterations: usize,
) -> Option<Fit> {
    let mut it = mk();
    let first = it.next()?.pos;
    let last = it.last()?.pos;
    let (mut alpha, mut rho) = weighted_tls(mk(), first, None)?;
    for _ in 0..iterations {
        (alpha, rho) = weighted_tls(mk(), first, Some(alpha))?;
    }
    let (sa, ca) = alpha.sin_cos();
    if -sa * (last.x - first.x) + ca * (last.y - first.y) < 0.0 {
        alpha += std::f64::consts::PI;
        rho = -rho;
    }
    let alpha = normalize_angle(alpha);
    let (sa, ca) = alpha.sin_cos();
    // Information of (ρ, α): residual rᵢ = n·pᵢ − ρ, ∂r/∂ρ = −1, ∂r/∂α = tᵢ.
    let t_ref = -sa * first.x + ca * first.y;
    let (mut w, mut swt, mut swtt, mut chi2) = (0.0, 0.0, 0.0, 0.0);
    for p in mk() {
        let wi = 1.0 / var_normal(p, ca, sa);
        let t = -sa * p.pos.x + ca * p.pos.y - t_ref;
        let r = ca * p.pos.x + sa * p.pos.y - rho;
        w += wi;
        swt += wi * t;
        swtt += wi * t * t;
        chi2 += wi * r * r;
    }
    let tbar = swt / w;
    let stt = swtt - w * tbar * tbar;
    if !(stt > 0.0 && w > 0.0) {
        return None;
    }
    let tb = tbar + t_ref;
    let f = Fit {
        rho,
        alpha,
        c_rr: 1.0 / w + tb * tb / stt,
        c_ra: tb / stt,
        c_aa: 1.0 / stt,
        chi2,
        t0: -sa * first.x + ca * first.y,
        t1: -sa * last.x + ca * last.y,
        s,
        e,
    };
    f.is_finite().then_some(f)
}

/// The intersection of two fitted lines and its covariance (the lines independent):
/// `A p = (ρ₁, ρ₂)` with rows `nᵢᵀ`; `∂p/∂ρᵢ = A⁻¹eᵢ`, `∂p/∂αᵢ = −tᵢ A⁻¹eᵢ`,
/// `tᵢ = dᵢ·p` (Castellanos & Tardós 1996 §3.2).
fn intersect(a: &Fit, b: &Fit) -> Option<(Vector2<f64>, Matrix2<f64>)> {
    let (c1, s1) = a.normal();
    let (c2, s2) = b.normal();
    let m = Matrix2::new(c1, s1, c2, s2);
    let inv = m.try_inverse()?;
    let p = inv * Vector2::new(a.rho, b.rho);
    let t1 = -s1 * p.x + c1 * p.y;
    let t2 = -s2 * p.x + c2 * p.y;
    let g1 = inv.column(0).into_owned();
    let g2 = inv.column(1).into_owned();
    let j1 = Matrix2::from_columns(&[g1, -t1 * g1]);
    let j2 = Matrix2::from_columns(&[g2, -t2 * g2]);
    let c = j1 * a.cov() * j1.transpose() + j2 * b.cov() * j2.transpose();
    let c = (c + c.transpose()) * 0.5;
    (p.iter().all(|v| v.is_finite()) && c.iter().all(|v| v.is_finite())).then_some((p, c))
}

/// Reusable segmentation workspace: holds the options and scratch buffers so that segmenting
/// a scan allocates nothing per beam (only the output's segments and features).
///
/// ```
/// use cps_laser::{Scan, Segmenter, SegmentationOptions};
/// // A wall 2 m ahead seen by a 361-beam scan over ±45°.
/// let n = 361;
/// let inc = std::f64::consts::FRAC_PI_2 / (n - 1) as f64;
/// let ranges = (0..n).map(|i| 2.0 / (-std::f64::consts::FRAC_PI_4 + i as f64 * inc).cos()).collect();
/// let scan = Scan::uniform(-std::f64::consts::FRAC_PI_4, inc, ranges);
/// let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
/// let out = seg.segment(&scan).unwrap();
/// assert_eq!(out.segments.len(), 1);
/// assert!((out.segments[0].line.rho - 2.0).abs() < 1e-9);
/// ```
#[derive(Debug, Clone)]
pub struct Segmenter {
    options: SegmentationOptions,
    merge_threshold: f64,
    groups: Vec<(usize, usize)>,
    stack: Vec<(usize, usize)>,
    pieces: Vec<(usize, usize)>,
    fits: Vec<Fit>,
    merged: Vec<Fit>,
    finals: Vec<Final>,
    prefix: Vec<f64>,
    /// (1/√k, 1/k) for k = 0..=30 (k = 0 unused).
    inv_sqrt: [(f64, f64); 31],
    /// Cached breakpoint factor sin Δθ / sin(λ − Δθ) for the last Δθ seen.
    bp_cache: (f64, f64),
    /// Per final segment: has its end / start been claimed by a pair rule.
    end_done: Vec<bool>,
    start_done: Vec<bool>,
}

impl Segmenter {
    /// A segmenter with these options.
    ///
    /// # Errors
    /// [`LaserError::InvalidOption`] if an option is out of its documented range.
    pub fn new(options: SegmentationOptions) -> Result<Segmenter> {
        options.validate()?;
        let merge_threshold = ChiSquared::new(2.0)
            .map(|d| d.inverse_cdf(options.merge_confidence))
            .map_err(|_| LaserError::InvalidOption {
                name: "merge_confidence",
                value: options.merge_confidence,
            })?;
        Ok(Segmenter {
            options,
            merge_threshold,
            groups: Vec::new(),
            stack: Vec::new(),
            pieces: Vec::new(),
            fits: Vec::new(),
            merged: Vec::new(),
            finals: Vec::new(),
            prefix: Vec::new(),
            inv_sqrt: std::array::from_fn(|k| {
                let k = k.max(1) as f64;
                (1.0 / k.sqrt(), 1.0 / k)
            }),
            bp_cache: (f64::NAN, 0.0),
            end_done: Vec::new(),
            start_done: Vec::new(),
        })
    }

    /// The options in use.
    pub fn options(&self) -> &SegmentationOptions {
        &self.options
    }

    /// Segments a scan.
    ///
    /// An empty or all-invalid scan gives an empty result (with `dropped` counting the
    /// invalid beams), not an error.
    ///
    /// # Errors
    /// A structurally invalid scan (see [`Scan::validate`]).
    pub fn segment(&mut self, scan: &Scan) -> Result<ScanFeatures> {
        let mut out = ScanFeatures::default();
        self.segment_into(scan, &mut out)?;
        Ok(out)
    }

    /// Segments a scan into `out`, reusing its vectors.
    ///
    /// # Errors
    /// As [`Segmenter::segment`]; `out` is left cleared on error.
    pub fn segment_into(&mut self, scan: &Scan, out: &mut ScanFeatures) -> Result<()> {
        out.clear();
        out.drops = scan.points_counted(&mut out.points)?;
        out.dropped = out.drops.total();
        out.beams = scan.len();
        let ScanFeatures {
            points,
            segments,
            features,
            ..
        } = out;
        let pts: &[ScanPoint] = points;
        let noise = scan.noise;
        self.find_groups(pts, &noise);
        self.finals.clear();
        for g in 0..self.groups.len() {
            let (gs, ge) = self.groups[g];
            if ge + 1 - gs < self.options.min_points {
                continue;
            }
            self.split(pts, gs, ge, &noise);
            self.fits.clear();
            for k in 0..self.pieces.len() {
                let (s, e) = self.pieces[k];
                if let Some(f) = fit_line(pts, s, e, self.options.fit_iterations) {
                    self.fits.push(f);
                }
            }
            self.merge(pts, &noise);
            for k in 0..self.merged.len() {
                let f = self.merged[k];
                if let Some(f) = self.trim(pts, &scan.x_rs.translation(), f)
                    && f.e + 1 - f.s >= self.options.min_points
                    && f.t1 - f.t0 >= self.options.min_length
                {
                    self.finals.push(Final {
                        fit: f,
                        parts: Vec::new(),
                        first: f.s,
                        last: f.e,
                        g0: g,
                        g1: g,
                        outliers: Vec::new(),
                    });
                }
            }
        }
        for k in 0..self.finals.len() {
            self.extend(pts, k);
        }
        self.bridge(pts);
        self.find_features(pts, scan, features);
        for f in &self.finals {
            segments.push(to_line_segment(f, pts));
        }
        Ok(())
    }

    /// Widens the extent of final `k` over the neighbouring points of its groups that lie
    /// within `extend_sigmas` of its line (end points the trimming removed from the fit), up
    /// to the next and previous segments. The fit is unchanged.
    fn extend(&mut self, pts: &[ScanPoint], k: usize) {
        let ks = self.options.extend_sigmas;
        let f = &self.finals[k];
        let next = self.finals[k + 1..]
            .iter()
            .map(|g| g.first)
            .find(|&s| s > f.last)
            .unwrap_or(usize::MAX);
        let prev = self.finals[..k]
            .iter()
            .map(|g| g.last)
            .filter(|&e| e < f.first)
            .max();
        let (gs, _) = self.groups[f.g0];
        let (_, ge) = self.groups[f.g1];
        let fit = f.fit;
        let (mut first, mut last) = (f.first, f.last);
        while last < ge && last + 1 < next && fit.explains(&pts[last + 1], ks) {
            last += 1;
        }
        while first > gs && prev.is_none_or(|p| first - 1 > p) && fit.explains(&pts[first - 1], ks)
        {
            first -= 1;
        }
        let f = &mut self.finals[k];
        f.first = first;
        f.last = last;
        f.fit.t0 = fit.abscissa(&pts[first].pos);
        f.fit.t1 = fit.abscissa(&pts[last].pos);
    }

    /// Merges collinear segments across what occludes them (module docs, step 6): final `i`
    /// and one of the next few finals `j` are one wall when their lines pass the χ² merge
    /// test and every point between them lies nearer the sensor than the merged line (an
    /// isolated spurious return, a mixed pixel, a box or pillar in front), with no dropped
    /// beam between. The points between become the wall's outliers; nearer segments among
    /// them stay as they are.
    fn bridge(&mut self, pts: &[ScanPoint]) {
        const LOOKAHEAD: usize = 4;
        let mut i = 0;
        while i < self.finals.len() {
            let mut merged = false;
            let end = (i + 1 + LOOKAHEAD).min(self.finals.len());
            for j in i + 1..end {
                if let Some(m) = self.try_bridge(pts, i, j) {
                    self.finals[i] = m;
                    self.finals.remove(j);
                    merged = true;
                    break;
                }
            }
            if !merged {
                i += 1;
            }
        }
    }

    fn try_bridge(&self, pts: &[ScanPoint], i: usize, j: usize) -> Option<Final> {
        let (a, c) = (&self.finals[i], &self.finals[j]);
        if c.first <= a.last + 1 {
            return None;
        }
        // Something must be there: no dropped (no-return) beam between the two.
        if pts[c.first].beam - pts[a.last].beam != c.first - a.last {
            return None;
        }
        if !self.compatible(&a.fit, &c.fit) {
            return None;
        }
        let mut parts = a.fit_parts();
        parts.extend(c.fit_parts());
        let m = fit_parts(pts, &parts, self.options.fit_iterations)?;
        let (nc, ns) = m.normal();
        let dmin = self.options.door_min_depth;
        // Every point between is in front of the wall. (Points on the wall's line between
        // two occluders are not allowed: that would bridge over a door leaf set back 3 cm
        // whose points lie within the gate, and biased the fits in the tests.)
        let in_front = pts[a.last + 1..c.first].iter().all(|q| {
            let sd = 3.0 * var_normal(q, nc, ns).sqrt();
            m.side(&q.pos) > dmin.max(sd)
        });
        if !in_front {
            return None;
        }
        let mut outliers = a.outliers.clone();
        outliers.push((a.last + 1, c.first - 1));
        outliers.extend_from_slice(&c.outliers);
        let mut fit = m;
        fit.t0 = m.abscissa(&pts[a.first].pos);
        fit.t1 = m.abscissa(&pts[c.last].pos);
        Some(Final {
            fit,
            parts,
            first: a.first,
            last: c.last,
            g0: a.g0,
            g1: c.g1,
            outliers,
        })
    }

    /// Groups of consecutive points between breakpoints (Borges & Aldon 2004 §3.1).
    fn find_groups(&mut self, pts: &[ScanPoint], noise: &NoiseModel) {
        self.groups.clear();
        if pts.is_empty() {
            return;
        }
        let o = &self.options;
        let mut start = 0usize;
        for i in 1..pts.len() {
            let (a, b) = (&pts[i - 1], &pts[i]);
            let dth = b.bearing - a.bearing;
            let brk = if dth.is_nan() || dth > o.max_angle_gap {
                true
            } else {
                let r = a.range.min(b.range);
                // Uniform scans repeat the same Δθ: compute the sines once.
                if (dth - self.bp_cache.0).abs() > 1e-12 || self.bp_cache.0.is_nan() {
                    self.bp_cache = (dth, dth.sin() / (o.breakpoint_lambda - dth).sin());
                }
                let dmax = r * self.bp_cache.1 + o.breakpoint_sigmas * noise.sigma_range_at(r);
                (b.pos - a.pos).norm_squared() > dmax * dmax
            };
            if brk {
                self.groups.push((start, i - 1));
                start = i;
            }
        }
        self.groups.push((start, pts.len() - 1));
    }

    /// The split candidate of `pts[s..=e]` against the line `(c, s, ρ)`: the larger of
    /// (a) the smoothed distance to the line and (b) the step between the mean distances of
    /// the (up to `step_window`) points before and after a point, each relative to its
    /// threshold. Returns (index, ratio of (a), ratio of (b)); the piece splits after
    /// `index` when the larger ratio exceeds 1.
    fn worst_point(
        &mut self,
        pts: &[ScanPoint],
        s: usize,
        e: usize,
        line: (f64, f64, f64),
        noise: &NoiseModel,
    ) -> (usize, f64, f64) {
        let (nc, ns, rho) = line;
        let n = e + 1 - s;
        self.prefix.clear();
        self.prefix.push(0.0);
        let mut acc = 0.0;
        for p in &pts[s..=e] {
            acc += nc * p.pos.x + ns * p.pos.y - rho;
            self.prefix.push(acc);
        }
        let o = &self.options;
        let h = o.split_window / 2;
        let w = o.step_window;
        let inv_sqrt = &self.inv_sqrt;
        let (mut best, mut best_ratio) = (s, 0.0);
        let (mut best_step, mut rs) = (s, 0.0f64);
        let mut rd = 0.0f64;
        for i in 0..n {
            let sr = o.split_sigmas * noise.sigma_range_at(pts[s + i].range);
            let lo = i.saturating_sub(h);
            let hi = (i + h).min(n - 1);
            let cnt = hi + 1 - lo;
            let avg = (self.prefix[hi + 1] - self.prefix[lo]) * inv_sqrt[cnt].1;
            let thr = o.split_distance.max(sr * inv_sqrt[cnt].0);
            let ratio = avg.abs() / thr;
            rd = rd.max(ratio);
            if ratio > best_ratio {
                best_ratio = ratio;
                best = s + i;
            }
            let ml = (i + 1).min(w);
            let mr = (n - 1 - i).min(w);
            if ml >= 3 && mr >= 3 {
                let left = (self.prefix[i + 1] - self.prefix[i + 1 - ml]) * inv_sqrt[ml].1;
                let right = (self.prefix[i + 1 + mr] - self.prefix[i + 1]) * inv_sqrt[mr].1;
                let gain = if ml == mr {
                    inv_sqrt[ml].0 * std::f64::consts::SQRT_2
                } else {
                    (inv_sqrt[ml].1 + inv_sqrt[mr].1).sqrt()
                };
                let thr = o.split_distance.max(sr * gain);
                let ratio = (right - left).abs() / thr;
                if ratio > rs {
                    rs = ratio;
                    best_step = s + i;
                }
            }
        }
        // A step, when there is one, is located precisely: split there first.
        if rs > 1.0 {
            best = best_step;
        }
        (best, rd, rs)
    }

    /// Iterative end-point fit on one group; fills `self.pieces` in order.
    fn split(&mut self, pts: &[ScanPoint], gs: usize, ge: usize, noise: &NoiseModel) {
        self.pieces.clear();
        self.stack.clear();
        self.stack.push((gs, ge));
        while let Some((s, e)) = self.stack.pop() {
            let n = e + 1 - s;
            if n < 3 {
                self.pieces.push((s, e));
                continue;
            }
            // Chord between the averaged ends (`step_window` points each, at most a third of
            // the piece): averaging keeps the chord's own noise from causing splits.
            let m = self.options.step_window.min(n / 3).max(1);
            let a = mean_pos(&pts[s..s + m]);
            let b = mean_pos(&pts[e + 1 - m..=e]);
            let d = b - a;
            let len = d.norm();
            let line = if len > 1e-9 {
                let (nc, ns) = (-d.y / len, d.x / len);
                (nc, ns, nc * a.x + ns * a.y)
            } else {
                match fit_line(pts, s, e, 0) {
                    Some(f) => {
                        let (c, sn) = f.normal();
                        (c, sn, f.rho)
                    }
                    None => {
                        self.pieces.push((s, e));
                        continue;
                    }
                }
            };
            let (k, rd, rs) = self.worst_point(pts, s, e, line, noise);
            let k = k.clamp(s + 1, e - 1);
            // A candidate whose two sides fit one line (χ²) is a noise excursion: splitting
            // there would bias both pieces, so the piece is kept whole.
            let noise_split = rd.max(rs) > 1.0
                && match (fit_line(pts, s, k, 0), fit_line(pts, k + 1, e, 0)) {
                    (Some(a), Some(b)) => {
                        k + 1 - s >= self.options.min_points
                            && e - k >= self.options.min_points
                            && self.compatible(&a, &b)
                    }
                    _ => false,
                };
            if rd.max(rs) > 1.0 && !noise_split {
                self.stack.push((k + 1, e));
                self.stack.push((s, k));
            } else {
                self.pieces.push((s, e));
            }
        }
    }

    /// Greedy merge of adjacent compatible fits (χ² on (ρ, α), then no split needed).
    fn merge(&mut self, pts: &[ScanPoint], noise: &NoiseModel) {
        self.merged.clear();
        let mut cur: Option<Fit> = None;
        for k in 0..self.fits.len() {
            let f = self.fits[k];
            let Some(c) = cur else {
                cur = Some(f);
                continue;
            };
            if self.compatible(&c, &f)
                && let Some(u) = fit_line(pts, c.s, f.e, self.options.fit_iterations)
            {
                let (nc, ns) = u.normal();
                let (_, rd, rs) = self.worst_point(pts, u.s, u.e, (nc, ns, u.rho), noise);
                // Two large pieces: the χ² test decides (a noise-made split merges
                // back). A small piece also needs the step test to pass.
                let w = 2 * self.options.step_window;
                let large = c.e + 1 - c.s >= w && f.e + 1 - f.s >= w;
                if rd <= self.options.merge_slack && (large || rs <= 1.0) {
                    cur = Some(u);
                    continue;
                }
            }
            self.merged.push(c);
            cur = Some(f);
        }
        if let Some(c) = cur {
            self.merged.push(c);
        }
    }

    fn compatible(&self, a: &Fit, b: &Fit) -> bool {
        let dr = b.rho - a.rho;
        let da = normalize_angle(b.alpha - a.alpha);
        let s = a.cov() + b.cov();
        let Some(si) = s.try_inverse() else {
            return false;
        };
        let v = Vector2::new(dr, da);
        (v.transpose() * si * v)[(0, 0)] < self.merge_threshold
    }

    /// Drops end points seen at more than `max_incidence` from the line's normal, then end
    /// points farther than `trim_sigmas` from the line, refitting (≤ 3 rounds).
    fn trim(&self, pts: &[ScanPoint], origin: &Vector2<f64>, mut f: Fit) -> Option<Fit> {
        let cos_max = self.options.max_incidence.cos();
        let grazing = |f: &Fit, p: &ScanPoint| {
            let (c, sn) = f.normal();
            let d = p.pos - origin;
            (c * d.x + sn * d.y).abs() < cos_max * d.norm()
        };
        let (mut s, mut e) = (f.s, f.e);
        while s < e && grazing(&f, &pts[s]) {
            s += 1;
        }
        while e > s && grazing(&f, &pts[e]) {
            e -= 1;
        }
        if (s, e) != (f.s, f.e) {
            f = fit_line(pts, s, e, self.options.fit_iterations)?;
        }
        for _ in 0..3 {
            let (mut s, mut e) = (f.s, f.e);
            if e + 1 - s <= self.options.min_points {
                break;
            }
            let (c, sn) = f.normal();
            let out = |p: &ScanPoint| {
                let r = c * p.pos.x + sn * p.pos.y - f.rho;
                r * r > self.options.trim_sigmas.powi(2) * var_normal(p, c, sn)
            };
            if out(&pts[s]) {
                s += 1;
            }
            if out(&pts[e]) {
                e -= 1;
            }
            if (s, e) == (f.s, f.e) {
                break;
            }
            f = fit_line(pts, s, e, self.options.fit_iterations)?;
        }
        Some(f)
    }

    /// Corners and door frames from the final segments (see the module docs, step 7).
    fn find_features(&mut self, pts: &[ScanPoint], scan: &Scan, out: &mut Vec<PointFeature>) {
        let o = self.options.clone();
        let nf = self.finals.len();
        self.end_done.clear();
        self.end_done.resize(nf, false);
        self.start_done.clear();
        self.start_done.resize(nf, false);
        // Pairs of neighbouring segments: each with the next one that starts after its end
        // (a wall fitted across an occluder is paired with what follows the occluder).
        for i in 0..nf {
            let Some(j) = (i + 1..nf).find(|&j| self.finals[j].first > self.finals[i].last) else {
                continue;
            };
            let (a, b) = (self.finals[i].fit, self.finals[j].fit);
            let dphi = normalize_angle(b.alpha - a.alpha);
            let is_corner_angle = dphi.abs() >= o.corner_min_angle
                && dphi.abs() <= std::f64::consts::PI - o.corner_min_angle;
            if is_corner_angle
                && let Some((p, c)) = intersect(&a, &b)
                && self.corner_ok(pts, scan, i, j, &p, &c)
            {
                let kind = if dphi > 0.0 {
                    FeatureKind::ConcaveCorner
                } else {
                    FeatureKind::ConvexCorner
                };
                push_point(out, p, c, kind, [Some(i), Some(j)]);
                // Both walls run to the corner.
                self.finals[i].fit.t1 = a.abscissa(&p);
                self.finals[j].fit.t0 = b.abscissa(&p);
                self.end_done[i] = true;
                self.start_done[j] = true;
                continue;
            }
            if self.finals[i].g1 != self.finals[j].g0 {
                continue;
            }
            let a_end = a.point_at(a.t1);
            let b_start = b.point_at(b.t0);
            // A step between near-parallel segments: the end of one in front of the other's
            // line (a door leaf set back in its frame).
            if dphi.abs() < o.corner_min_angle {
                if b.side(&a_end) > o.door_min_depth {
                    push_door(out, pts, scan, &self.finals[i], true, i);
                } else if a.side(&b_start) > o.door_min_depth {
                    push_door(out, pts, scan, &self.finals[j], false, j);
                }
            }
            self.end_done[i] = true;
            self.start_done[j] = true;
        }
        // Ends next to a breakpoint: a door frame when nothing lies in front of them.
        const MAX_LOOSE: usize = 3;
        let mut pending: Vec<(usize, PointFeature)> = Vec::new();
        for i in 0..nf {
            let f = &self.finals[i];
            let gs = self.groups[f.g0].0;
            let ge = self.groups[f.g1].1;
            if !self.start_done[i] && f.first <= gs + MAX_LOOSE {
                let visible = if gs == 0 {
                    pts[0].beam > 0
                } else {
                    let q = &pts[gs - 1];
                    pts[gs].bearing - q.bearing > o.max_angle_gap
                        || f.fit.side(&q.pos) < -o.door_min_depth
                };
                if visible && let Some(pf) = door_feature(pts, scan, f, false, i) {
                    pending.push((f.first, pf));
                }
            }
            if !self.end_done[i] && f.last + MAX_LOOSE >= ge {
                let visible = if ge + 1 >= pts.len() {
                    pts[ge].beam + 1 < scan.len()
                } else {
                    let q = &pts[ge + 1];
                    q.bearing - pts[ge].bearing > o.max_angle_gap
                        || f.fit.side(&q.pos) < -o.door_min_depth
                };
                if visible && let Some(pf) = door_feature(pts, scan, f, true, i) {
                    pending.push((f.last, pf));
                }
            }
        }
        // All features in beam order of their supporting point.
        let mut all: Vec<(usize, PointFeature)> = out
            .drain(..)
            .map(|pf| {
                let key = match (pf.kind, pf.segments[0]) {
                    (_, None) => 0,
                    (FeatureKind::DoorFrame, Some(k)) => {
                        let f = &self.finals[k];
                        let p = pf.entity.loc.translation();
                        let (t0, t1) = (f.fit.point_at(f.fit.t0), f.fit.point_at(f.fit.t1));
                        if (p - t0).norm() < (p - t1).norm() {
                            f.first
                        } else {
                            f.last
                        }
                    }
                    (_, Some(k)) => self.finals[k].last,
                };
                (key, pf)
            })
            .collect();
        all.extend(pending);
        all.sort_by_key(|(k, _)| *k);
        out.extend(all.into_iter().map(|(_, pf)| pf));
    }

    /// Whether the intersection `p` (covariance `c`) of finals `i` and `j` is their corner:
    /// the points between the two are contiguous (no missing beam) and each within
    /// `extend_sigmas` of one of the two lines, `p` is seen between the last point of `i`
    /// and the first of `j` (within a beam and 3σ), and it is no farther from either end
    /// than the ends are apart plus `corner_max_distance`.
    fn corner_ok(
        &self,
        pts: &[ScanPoint],
        scan: &Scan,
        i: usize,
        j: usize,
        p: &Vector2<f64>,
        c: &Matrix2<f64>,
    ) -> bool {
        let o = &self.options;
        let (fa, fb) = (&self.finals[i], &self.finals[j]);
        let (a, b) = (fa.fit, fb.fit);
        let (qa, qb) = (&pts[fa.last], &pts[fb.first]);
        let a_end = a.point_at(a.t1);
        let b_start = b.point_at(b.t0);
        if fa.g1 != fb.g0
            && fb.first == fa.last + 1
            && ((p - a_end).norm() > o.corner_max_distance
                || (p - b_start).norm() > o.corner_max_distance)
        {
            // A breakpoint with nothing between and the intersection away from the ends:
            // a jump (a box in front of a wall), not a corner.
            return false;
        }
        let (mut max_gap, mut min_gap) = (0.0f64, f64::INFINITY);
        for k in fa.last..fb.first {
            let g = pts[k + 1].bearing - pts[k].bearing;
            max_gap = max_gap.max(g);
            min_gap = min_gap.min(g);
        }
        if max_gap > o.max_angle_gap {
            return false;
        }
        let reach = (b_start - a_end).norm() + o.corner_max_distance;
        if (p - a_end).norm() > reach || (p - b_start).norm() > reach {
            return false;
        }
        // Bearing of p in the sensor frame.
        let x_rs = &scan.x_rs;
        let d = p - x_rs.translation();
        let r = d.norm();
        let th = normalize_angle(d.y.atan2(d.x) - x_rs.phi);
        // The extents may overshoot the corner by a beam or two (points of the other wall
        // near the corner lie within the gate of both lines).
        let eps = 3.0 * min_gap + 3.0 * c.trace().max(0.0).sqrt() / r.max(1e-9);
        let lo = qa.bearing - eps;
        let hi = qb.bearing + eps;
        let th = if th < lo - std::f64::consts::PI {
            th + std::f64::consts::TAU
        } else {
            th
        };
        if !(lo..=hi).contains(&th) {
            return false;
        }
        let ks = o.extend_sigmas;
        pts[fa.last + 1..fb.first]
            .iter()
            .all(|q| a.explains(q, ks) || b.explains(q, ks))
    }
}

/// A segment in the making: its fit, the point ranges fitted, its extent and outliers.
#[derive(Debug, Clone)]
struct Final {
    fit: Fit,
    /// The ranges of points the fit used when it spans an occluder; empty = `fit.s..=fit.e`.
    parts: Vec<(usize, usize)>,
    /// Extent: first and last point (the fit's, widened over points within the gate).
    first: usize,
    last: usize,
    /// Groups of the first and last point.
    g0: usize,
    g1: usize,
    /// Ranges of points inside the extent in front of the wall (not fitted).
    outliers: Vec<(usize, usize)>,
}

impl Final {
    fn fit_parts(&self) -> Vec<(usize, usize)> {
        if self.parts.is_empty() {
            vec![(self.fit.s, self.fit.e)]
        } else {
            self.parts.clone()
        }
    }
}

fn mean_pos(p: &[ScanPoint]) -> Vector2<f64> {
    let mut s = Vector2::zeros();
    for q in p {
        s += q.pos;
    }
    s / p.len().max(1) as f64
}

fn push_point(
    out: &mut Vec<PointFeature>,
    p: Vector2<f64>,
    c: Matrix2<f64>,
    kind: FeatureKind,
    segments: [Option<usize>; 2],
) {
    out.push(PointFeature {
        entity: UncertainLocation {
            loc: Location::new(p.x, p.y, 0.0),
            kind: EntityKind::Point,
            pert: DVector::zeros(2),
            cov: DMatrix::from_row_slice(2, 2, &[c[(0, 0)], c[(0, 1)], c[(1, 0)], c[(1, 1)]]),
        },
        kind,
        segments,
    });
}

fn push_door(
    out: &mut Vec<PointFeature>,
    pts: &[ScanPoint],
    scan: &Scan,
    f: &Final,
    at_end: bool,
    i: usize,
) {
    if let Some(pf) = door_feature(pts, scan, f, at_end, i) {
        out.push(pf);
    }
}

/// A door frame at one end of a segment: the projected extreme point; across the line the
/// line's variance there, along it `s²/3 + σ²` for the beam spacing `s` on the line (the edge
/// lies between this beam and the next).
fn door_feature(
    pts: &[ScanPoint],
    scan: &Scan,
    fin: &Final,
    at_end: bool,
    i: usize,
) -> Option<PointFeature> {
    let f = &fin.fit;
    let t = if at_end { f.t1 } else { f.t0 };
    let p = f.point_at(t);
    let q = if at_end {
        &pts[fin.last]
    } else {
        &pts[fin.first]
    };
    let o = scan.x_rs.translation();
    let r = (q.pos - o).norm();
    let n_pts = (fin.last - fin.first) as f64;
    let dth = ((pts[fin.last].bearing - pts[fin.first].bearing) / n_pts.max(1.0)).abs();
    let (c, s) = f.normal();
    let u = (q.pos - o) / r.max(1e-9);
    let cosb = (c * u.x + s * u.y).abs().max(0.1);
    let spacing = r * dth / cosb;
    let sr = scan.noise.sigma_range_at(r);
    let var_along = spacing * spacing / 3.0 + sr * sr;
    let var_across = f.var_across(t);
    let n = Vector2::new(c, s);
    let d = Vector2::new(-s, c);
    let cov = n * n.transpose() * var_across + d * d.transpose() * var_along;
    if !(p.iter().all(|v| v.is_finite()) && cov.iter().all(|v| v.is_finite())) {
        return None;
    }
    let mut v = Vec::with_capacity(1);
    push_point(&mut v, p, cov, FeatureKind::DoorFrame, [Some(i), None]);
    v.pop()
}

/// The output segment of a final: the SPmodel edge at the midpoint and the normalised line.
fn to_line_segment(fin: &Final, pts: &[ScanPoint]) -> LineSegment {
    let f = &fin.fit;
    let tm = 0.5 * (f.t0 + f.t1);
    let half = 0.5 * (f.t1 - f.t0);
    let mid = f.point_at(tm);
    // (dy, dφ) = (−dρ + t dα, dα) at the reference abscissa t = tm.
    let c_yy = f.var_across(tm);
    let c_yp = -f.c_ra + tm * f.c_aa;
    let edge = UncertainLocation {
        loc: Location::new(mid.x, mid.y, f.alpha + std::f64::consts::FRAC_PI_2),
        kind: EntityKind::Edge,
        pert: DVector::zeros(2),
        cov: DMatrix::from_row_slice(2, 2, &[c_yy, c_yp, c_yp, f.c_aa]),
    };
    let outliers = fin.outliers.iter().flat_map(|&(a, b)| a..=b).collect();
    LineSegment {
        segment: Segment {
            edge,
            start: -half,
            end: half,
        },
        line: Line {
            rho: f.rho,
            alpha: f.alpha,
            cov: f.cov(),
        }
        .normalized(),
        first: fin.first,
        last: fin.last,
        beams: [pts[fin.first].beam, pts[fin.last].beam],
        outliers,
        chi2: f.chi2,
    }
}

/// Segments many scans in parallel (rayon), one [`Segmenter`] per worker thread.
///
/// # Errors
/// Invalid options, or the first structurally invalid scan.
pub fn segment_scans(scans: &[Scan], options: &SegmentationOptions) -> Result<Vec<ScanFeatures>> {
    let proto = Segmenter::new(options.clone())?;
    scans
        .par_iter()
        .map_init(|| proto.clone(), |seg, scan| seg.segment(scan))
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use approx::assert_relative_eq;
    use cps_spmodel::numerical_jacobian;

    fn fit_of(rho: f64, alpha: f64, c: [f64; 3]) -> Fit {
        Fit {
            rho,
            alpha,
            c_rr: c[0],
            c_ra: c[1],
            c_aa: c[2],
            chi2: 0.0,
            t0: 0.0,
            t1: 1.0,
            s: 0,
            e: 1,
        }
    }

    #[test]
    fn intersection_jacobian_matches_numerical() {
        let a = fit_of(2.0, 0.3, [1.0, 0.0, 1.0]);
        let b = fit_of(1.5, 1.7, [1.0, 0.0, 1.0]);
        let f = |v: &DVector<f64>| {
            let fa = fit_of(v[0], v[1], [1.0, 0.0, 1.0]);
            let fb = fit_of(v[2], v[3], [1.0, 0.0, 1.0]);
            let (p, _) = intersect(&fa, &fb).unwrap();
            DVector::from_vec(vec![p.x, p.y])
        };
        let x = DVector::from_vec(vec![2.0, 0.3, 1.5, 1.7]);
        let j = numerical_jacobian(f, &x, 1e-6);
        // With identity covariances C = J Jᵀ.
        let (_, c) = intersect(&a, &b).unwrap();
        let jj = &j * j.transpose();
        for r in 0..2 {
            for k in 0..2 {
                assert_relative_eq!(c[(r, k)], jj[(r, k)], epsilon = 1e-6, max_relative = 1e-6);
            }
        }
    }

    #[test]
    fn reverse_twice_is_identity() {
        let s = Segment::new(
            Location::new(1.0, 2.0, 0.4),
            DMatrix::from_row_slice(2, 2, &[1e-4, 2e-5, 2e-5, 1e-5]),
            -0.3,
            0.7,
        )
        .unwrap();
        let r = reverse_segment(&s);
        assert_relative_eq!(r.edge.cov[(0, 1)], -2e-5);
        let (a, b) = s.endpoints();
        let (c, d) = r.endpoints();
        assert_relative_eq!(a, d, epsilon = 1e-12);
        assert_relative_eq!(b, c, epsilon = 1e-12);
        let rr = reverse_segment(&r);
        assert_relative_eq!(rr.edge.loc.phi, s.edge.loc.phi, epsilon = 1e-12);
        let o = orient_segment_towards(&r, &Vector2::new(0.0, 0.0));
        let o2 = orient_segment_towards(&s, &Vector2::new(0.0, 0.0));
        assert_relative_eq!(o.edge.loc.phi, o2.edge.loc.phi, epsilon = 1e-12);
    }

    #[test]
    fn options_are_validated() {
        let mut o = SegmentationOptions::default();
        assert!(o.validate().is_ok());
        o.split_window = 4;
        assert!(matches!(
            o.validate(),
            Err(LaserError::InvalidOption {
                name: "split_window",
                ..
            })
        ));
        let o = SegmentationOptions {
            merge_confidence: 1.0,
            ..Default::default()
        };
        assert!(Segmenter::new(o).is_err());
    }
}
