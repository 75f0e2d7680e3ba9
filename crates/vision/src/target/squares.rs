//! The CPS square-grid pattern (the paper's Fig. 1): black squares on a white board.
//!
//! Detection (see `docs/targets.md`):
//!
//! 1. **Squares.** Otsu's threshold (or a fixed level) separates dark from light; the dark
//!    connected components (4-connectivity) of plausible size that do not touch the image
//!    border become square candidates (labelled by flood fill). A candidate's four rough corners are its extreme
//!    pixels: the farthest from the centroid, the farthest from that one, and the farthest
//!    on each side of their diagonal. It is kept when the quadrilateral's area matches the
//!    pixel count (convex, square-like blob).
//! 2. **Grid.** From the candidate nearest the image centre, neighbours are predicted one
//!    pitch away along the square's own axes (pitch / side = (size + spacing) / size) and
//!    matched to the nearest candidate centre within 0.3 pitch; breadth-first growth
//!    assigns every reached square its (col, row).
//! 3. **Order.** The pattern is symmetric, so its order comes from the image: the grid is
//!    made right-handed and turned so that the column direction points to the image's +x
//!    (when `cols ≠ rows` the turn must also match the sizes; then +x or −x by the sign).
//!    Corner 0 is the top-left corner of the top-left square for a camera that is upright
//!    within ±45° (±90° when `cols ≠ rows`).
//! 4. **Sub-pixel corners.** Each side of each square is re-measured: along its normal at
//!    points spread over its middle 70 %, the 50 % level crossing between the local dark
//!    and light levels is found by linear interpolation on bilinear samples; a total least
//!    squares line is fitted to them and adjacent lines are intersected.

use image::{GrayImage, ImageBuffer, Luma};
use nalgebra::{Matrix2, Point2, Point3, Vector2};
use serde::{Deserialize, Serialize};

use super::subpix::{GrayF32, bilinear};
use super::{PlanarTarget, TargetDetection, check_image_size, gray_to_f32};
use crate::{Result, VisionError};

/// The CPS calibration pattern: `cols × rows` black squares of side `square_size`,
/// separated by white gaps of `spacing`, on a white board with a white `margin` around.
///
/// Geometry in the target frame (x right along a row, y down, z = 0 on the board; the unit
/// is the unit of the sizes, millimetres for the Tsai calibration): the pitch is
/// `p = square_size + spacing`; square (c, r) covers `[c·p, c·p + s] × [r·p, r·p + s]`;
/// its corners are numbered 0 = (c·p, r·p) top-left, 1 top-right, 2 bottom-right,
/// 3 bottom-left; corner k of square (c, r) has index `4·(r·cols + c) + k` in
/// [`SquareGridTarget::world_points`]. The board spans
/// `[−margin, (cols−1)·p + s + margin] × [−margin, (rows−1)·p + s + margin]`.
///
/// ```
/// use cps_vision::target::SquareGridTarget;
/// let t = SquareGridTarget::new(4, 3, 20.0, 10.0, 15.0).unwrap();
/// let w = t.world_points();
/// assert_eq!(w.len(), 4 * 4 * 3);
/// assert_eq!((w[5].x, w[5].y), (50.0, 0.0)); // square (1, 0), corner 1 (top-right)
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SquareGridTarget {
    /// Squares per row (≥ 2).
    pub cols: usize,
    /// Squares per column (≥ 2).
    pub rows: usize,
    /// Side of a black square (> 0).
    pub square_size: f64,
    /// White gap between neighbouring squares, edge to edge (> 0).
    pub spacing: f64,
    /// White border around the outer squares (≥ 0; the detector needs at least half the
    /// spacing of white between the outer squares and anything dark).
    pub margin: f64,
}

impl SquareGridTarget {
    /// A validated description.
    ///
    /// # Errors
    /// [`VisionError::InvalidTarget`] for fewer than 2 squares per side or sizes that are
    /// not positive finite numbers.
    pub fn new(
        cols: usize,
        rows: usize,
        square_size: f64,
        spacing: f64,
        margin: f64,
    ) -> Result<Self> {
        let t = Self {
            cols,
            rows,
            square_size,
            spacing,
            margin,
        };
        t.validate()?;
        Ok(t)
    }

    /// A pattern like the paper's Fig. 1: 7 × 5 squares of 25 mm, 25 mm apart, 30 mm margin.
    pub fn cps_default() -> Self {
        Self {
            cols: 7,
            rows: 5,
            square_size: 25.0,
            spacing: 25.0,
            margin: 30.0,
        }
    }

    pub(crate) fn validate(&self) -> Result<()> {
        if self.cols < 2 || self.rows < 2 {
            return Err(VisionError::InvalidTarget {
                reason: format!(
                    "square grid of {}x{} squares: at least 2x2 needed",
                    self.cols, self.rows
                ),
            });
        }
        for (name, v, strict) in [
            ("square size", self.square_size, true),
            ("spacing", self.spacing, true),
            ("margin", self.margin, false),
        ] {
            if !v.is_finite() || v < 0.0 || (strict && v <= 0.0) {
                return Err(VisionError::InvalidTarget {
                    reason: format!("{name} {v} is not positive"),
                });
            }
        }
        Ok(())
    }

    /// Pitch `square_size + spacing`.
    pub fn pitch(&self) -> f64 {
        self.square_size + self.spacing
    }

    /// Number of corners, `4 · cols · rows`.
    pub fn corner_count(&self) -> usize {
        4 * self.cols * self.rows
    }

    /// World points of every square's corners in the target frame (z = 0), ordered as in the
    /// type's docs.
    pub fn world_points(&self) -> Vec<Point3<f64>> {
        let p = self.pitch();
        let s = self.square_size;
        let mut out = Vec::with_capacity(self.corner_count());
        for r in 0..self.rows {
            for c in 0..self.cols {
                let (x, y) = (c as f64 * p, r as f64 * p);
                out.push(Point3::new(x, y, 0.0));
                out.push(Point3::new(x + s, y, 0.0));
                out.push(Point3::new(x + s, y + s, 0.0));
                out.push(Point3::new(x, y + s, 0.0));
            }
        }
        out
    }

    /// The board's extent `(x_min, y_min, x_max, y_max)` including the margin.
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        let p = self.pitch();
        (
            -self.margin,
            -self.margin,
            (self.cols - 1) as f64 * p + self.square_size + self.margin,
            (self.rows - 1) as f64 * p + self.square_size + self.margin,
        )
    }
}

impl PlanarTarget for SquareGridTarget {
    fn is_dark(&self, x: f64, y: f64) -> Option<bool> {
        let (x0, y0, x1, y1) = self.extent();
        if !(x >= x0 && x < x1 && y >= y0 && y < y1) {
            return None;
        }
        let p = self.pitch();
        let (c, r) = ((x / p).floor(), (y / p).floor());
        let inside = c >= 0.0
            && r >= 0.0
            && (c as usize) < self.cols
            && (r as usize) < self.rows
            && x - c * p < self.square_size
            && y - r * p < self.square_size;
        Some(inside)
    }
}

/// Options of [`detect_square_grid`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SquareGridOptions {
    /// Grey level separating dark from light (0–255), or `None` for Otsu's level (default).
    pub threshold: Option<u8>,
    /// Smallest square blob in pixels (default 30; a square of ~6 px side).
    pub min_area: usize,
    /// Largest square blob as a fraction of the image area (0–1; default 0.2).
    pub max_area_fraction: f64,
    /// Half length of the normal profile searched for each edge point, as a fraction of the
    /// image gap between squares (0.1–0.5; default 0.4), never more than 6 px.
    pub profile_fraction: f64,
}

impl Default for SquareGridOptions {
    fn default() -> Self {
        Self {
            threshold: None,
            min_area: 30,
            max_area_fraction: 0.2,
            profile_fraction: 0.4,
        }
    }
}

/// A dark blob that looks like a square.
#[derive(Debug, Clone, Copy)]
struct Quad {
    center: Vector2<f64>,
    /// Rough corners, in cyclic order (counter-clockwise in the image, y down).
    corners: [Vector2<f64>; 4],
}

/// Detects the CPS square-grid pattern and returns the corners of every square, refined to
/// sub-pixel accuracy and matched to [`SquareGridTarget::world_points`].
///
/// # Errors
/// [`VisionError::TargetImageTooSmall`] for images smaller than 16 × 16;
/// [`VisionError::InvalidTarget`] for an invalid description;
/// [`VisionError::TargetNotFound`] with the reason when not every square is found (no dark
/// squares, a partial grid of a given size, a grid larger than the target).
pub fn detect_square_grid(
    image: &GrayImage,
    target: &SquareGridTarget,
    opts: &SquareGridOptions,
) -> Result<TargetDetection> {
    target.validate()?;
    check_image_size(image, 16)?;
    let level = opts
        .threshold
        .unwrap_or_else(|| imageproc::contrast::otsu_level(image));
    let quads = find_quads(image, level, opts);
    if quads.len() < target.cols * target.rows {
        return Err(not_found(format!(
            "{} square blobs found, the target has {}x{} squares",
            quads.len(),
            target.cols,
            target.rows
        )));
    }
    let ratio = target.pitch() / target.square_size;
    let grid = grow_grid(&quads, ratio);
    let (gc, gr) = grid_size(&grid);
    let (cols, rows) = (target.cols, target.rows);
    if !((gc == cols && gr == rows) || (gc == rows && gr == cols)) || grid.len() != cols * rows {
        let (fc, fr) = if gc >= gr { (gc, gr) } else { (gr, gc) };
        let what = if grid.len() > cols * rows {
            "a grid larger than the target (wrong grid size?)"
        } else {
            "only a partial grid (target partly outside the image, occluded, or wrong grid size)"
        };
        return Err(not_found(format!(
            "found {} squares spanning {fc}x{fr}, expected {cols}x{rows}: {what}",
            grid.len()
        )));
    }
    let ordered = order(&grid, &quads, cols, rows);
    let img = gray_to_f32(image);
    let gap_px = image_gap(&ordered, &quads, cols, target.spacing / target.square_size);
    let half = (opts.profile_fraction * gap_px).clamp(1.5, 6.0);
    let mut pts = Vec::with_capacity(target.corner_count());
    for r in 0..rows {
        for c in 0..cols {
            let q = &quads[ordered[r * cols + c].0];
            let corners = corner_order(q, ordered[r * cols + c].1);
            pts.extend(refine_quad(&img, &corners, half));
        }
    }
    Ok(TargetDetection {
        image_points: pts,
        world_points: target.world_points(),
        cols,
        rows,
    })
}

fn not_found(reason: String) -> VisionError {
    VisionError::TargetNotFound {
        image: "?".into(),
        reason,
    }
}

fn find_quads(image: &GrayImage, level: u8, opts: &SquareGridOptions) -> Vec<Quad> {
    let (w, h) = image.dimensions();
    let labels = label_dark(image, level);
    // Per label: area, sums, bbox, touches border.
    #[derive(Clone, Copy)]
    struct Acc {
        n: usize,
        sx: f64,
        sy: f64,
        border: bool,
    }
    let mut acc: Vec<Acc> = Vec::new();
    for (x, y, l) in labels.enumerate_pixels() {
        let l = l[0] as usize;
        if l == 0 {
            continue;
        }
        if acc.len() <= l {
            acc.resize(
                l + 1,
                Acc {
                    n: 0,
                    sx: 0.0,
                    sy: 0.0,
                    border: false,
                },
            );
        }
        let a = &mut acc[l];
        a.n += 1;
        a.sx += x as f64;
        a.sy += y as f64;
        if x == 0 || y == 0 || x == w - 1 || y == h - 1 {
            a.border = true;
        }
    }
    let max_area = (opts.max_area_fraction * (w as f64) * (h as f64)) as usize;
    let keep: Vec<bool> = acc
        .iter()
        .map(|a| a.n >= opts.min_area.max(4) && a.n <= max_area && !a.border)
        .collect();
    let centroid =
        |l: usize| Vector2::new(acc[l].sx / acc[l].n as f64, acc[l].sy / acc[l].n as f64);
    // Farthest pixel from the centroid.
    let mut far1: Vec<(f64, Vector2<f64>)> = vec![(-1.0, Vector2::zeros()); acc.len()];
    for (x, y, l) in labels.enumerate_pixels() {
        let l = l[0] as usize;
        if l == 0 || !keep[l] {
            continue;
        }
        let p = Vector2::new(x as f64, y as f64);
        let d = (p - centroid(l)).norm_squared();
        if d > far1[l].0 {
            far1[l] = (d, p);
        }
    }
    let mut far2: Vec<(f64, Vector2<f64>)> = vec![(-1.0, Vector2::zeros()); acc.len()];
    for (x, y, l) in labels.enumerate_pixels() {
        let l = l[0] as usize;
        if l == 0 || !keep[l] {
            continue;
        }
        let p = Vector2::new(x as f64, y as f64);
        let d = (p - far1[l].1).norm_squared();
        if d > far2[l].0 {
            far2[l] = (d, p);
        }
    }
    // Farthest on each side of the diagonal far1–far2.
    let mut side: Vec<[(f64, Vector2<f64>); 2]> =
        vec![[(0.0, Vector2::zeros()), (0.0, Vector2::zeros())]; acc.len()];
    for (x, y, l) in labels.enumerate_pixels() {
        let l = l[0] as usize;
        if l == 0 || !keep[l] {
            continue;
        }
        let p = Vector2::new(x as f64, y as f64);
        let a = far1[l].1;
        let d = far2[l].1 - a;
        let cross = d.x * (p.y - a.y) - d.y * (p.x - a.x);
        let k = usize::from(cross < 0.0);
        if cross.abs() > side[l][k].0 {
            side[l][k] = (cross.abs(), p);
        }
    }
    let mut quads = Vec::new();
    for l in 1..acc.len() {
        if !keep[l] {
            continue;
        }
        // Cyclic order: far1, side+ , far2, side−   (cross > 0 side first)
        let c = [far1[l].1, side[l][0].1, far2[l].1, side[l][1].1];
        let area = polygon_area(&c);
        let n = acc[l].n as f64;
        // Pixel-count area of a polygon through pixel centres is ~ its area + half the
        // perimeter; accept a generous band.
        if !(area > 0.6 * n && area < 1.2 * n) {
            continue;
        }
        // Square-like: opposite sides of similar length, adjacent sides not too different.
        let len = |i: usize| (c[(i + 1) % 4] - c[i]).norm();
        let (l0, l1, l2, l3) = (len(0), len(1), len(2), len(3));
        let lmin = l0.min(l1).min(l2).min(l3);
        let lmax = l0.max(l1).max(l2).max(l3);
        if lmin < 2.0 || lmax > 4.0 * lmin {
            continue;
        }
        // Make the order counter-clockwise in the image frame (positive signed area).
        let mut corners = c;
        if signed_area(&corners) < 0.0 {
            corners.swap(1, 3);
        }
        quads.push(Quad {
            center: centroid(l),
            corners,
        });
    }
    quads
}

/// Labels the 4-connected components of the pixels `≤ level` (1, 2, …; 0 = light) by
/// flood fill. Written here instead of `imageproc::region_labelling::connected_components`
/// because visiting only the dark pixels is about five times faster on a target image.
fn label_dark(image: &GrayImage, level: u8) -> ImageBuffer<Luma<u32>, Vec<u32>> {
    let (w, h) = image.dimensions();
    let (wu, hu) = (w as usize, h as usize);
    let px = image.as_raw();
    let mut lab = vec![0u32; wu * hu];
    let mut next = 0u32;
    let mut stack: Vec<usize> = Vec::new();
    for start in 0..wu * hu {
        if px[start] > level || lab[start] != 0 {
            continue;
        }
        next += 1;
        lab[start] = next;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % wu, i / wu);
            let mut visit = |j: usize| {
                if px[j] <= level && lab[j] == 0 {
                    lab[j] = next;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < wu {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - wu);
            }
            if y + 1 < hu {
                visit(i + wu);
            }
        }
    }
    ImageBuffer::from_raw(w, h, lab).unwrap_or_else(|| ImageBuffer::new(w, h))
}

fn signed_area(c: &[Vector2<f64>; 4]) -> f64 {
    let mut a = 0.0;
    for i in 0..4 {
        let (p, q) = (c[i], c[(i + 1) % 4]);
        a += p.x * q.y - q.x * p.y;
    }
    0.5 * a
}

fn polygon_area(c: &[Vector2<f64>; 4]) -> f64 {
    signed_area(c).abs()
}

/// A square of the ordered grid: its quad and the image directions of increasing col, row.
type Placed = (usize, (Vector2<f64>, Vector2<f64>));

/// A grid: (quad index, col, row) for every reached square.
type SqGrid = Vec<(usize, i64, i64)>;

/// Axes of a quad: from the mid-point of side 3 to side 1, and of side 0 to side 2
/// (sides i = corners i → i+1).
fn axes(q: &Quad) -> (Vector2<f64>, Vector2<f64>) {
    let mid = |i: usize| 0.5 * (q.corners[i] + q.corners[(i + 1) % 4]);
    (mid(1) - mid(3), mid(2) - mid(0))
}

fn grow_grid(quads: &[Quad], ratio: f64) -> SqGrid {
    // Seed: the quad nearest the centroid of all quads.
    let mean = quads.iter().fold(Vector2::zeros(), |a, q| a + q.center) / quads.len() as f64;
    let mut seed = 0;
    for (i, q) in quads.iter().enumerate() {
        if (q.center - mean).norm() < (quads[seed].center - mean).norm() {
            seed = i;
        }
    }
    let mut cell: Vec<Option<(i64, i64)>> = vec![None; quads.len()];
    // Axes of the seed define the grid's directions; every later quad's axes are matched to
    // them (sign and swap) so the labels stay consistent.
    let (a0, b0) = axes(&quads[seed]);
    let mut dir: Vec<(Vector2<f64>, Vector2<f64>)> = vec![(a0, b0); quads.len()];
    cell[seed] = Some((0, 0));
    let mut queue = std::collections::VecDeque::from([seed]);
    let mut out = vec![(seed, 0, 0)];
    while let Some(i) = queue.pop_front() {
        let Some((c, r)) = cell[i] else { continue };
        let (a, b) = dir[i];
        for (dc, dr, step) in [(1, 0, a), (-1, 0, -a), (0, 1, b), (0, -1, -b)] {
            let pred = quads[i].center + step * ratio;
            let radius = 0.3 * step.norm() * ratio;
            let mut best: Option<(f64, usize)> = None;
            for (j, q) in quads.iter().enumerate() {
                let d = (q.center - pred).norm();
                if d < radius && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, j));
                }
            }
            let Some((_, j)) = best else { continue };
            if cell[j].is_some() {
                continue;
            }
            // Align j's axes with i's.
            let (aj, bj) = axes(&quads[j]);
            let (mut na, mut nb) = if aj.dot(&a).abs() >= bj.dot(&a).abs() {
                (aj, bj)
            } else {
                (bj, aj)
            };
            if na.dot(&a) < 0.0 {
                na = -na;
            }
            if nb.dot(&b) < 0.0 {
                nb = -nb;
            }
            dir[j] = (na, nb);
            cell[j] = Some((c + dc, r + dr));
            out.push((j, c + dc, r + dr));
            queue.push_back(j);
        }
    }
    out
}

fn grid_size(g: &SqGrid) -> (usize, usize) {
    let (mut c0, mut c1, mut r0, mut r1) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
    for &(_, c, r) in g {
        c0 = c0.min(c);
        c1 = c1.max(c);
        r0 = r0.min(r);
        r1 = r1.max(r);
    }
    ((c1 - c0 + 1) as usize, (r1 - r0 + 1) as usize)
}

/// The row-major list of (quad, transform) for the target's order; the transform maps
/// target (col, row) directions to image directions and is used to name each quad's
/// corners: `(u, v)` unit image vectors of increasing col and row.
fn order(g: &SqGrid, quads: &[Quad], cols: usize, rows: usize) -> Vec<Placed> {
    // The 8 symmetries of the index lattice: (c, r) → M (c, r) with M a signed permutation.
    let mats: [[i64; 4]; 8] = [
        [1, 0, 0, 1],
        [0, -1, 1, 0],
        [-1, 0, 0, -1],
        [0, 1, -1, 0],
        [-1, 0, 0, 1],
        [0, 1, 1, 0],
        [1, 0, 0, -1],
        [0, -1, -1, 0],
    ];
    let center_of = |c: i64, r: i64| {
        g.iter()
            .find(|e| e.1 == c && e.2 == r)
            .map(|e| quads[e.0].center)
    };
    // Image directions of the raw grid axes, from the mean of neighbour differences.
    let mut du = Vector2::zeros();
    let mut dv = Vector2::zeros();
    for &(i, c, r) in g {
        if let Some(p) = center_of(c + 1, r) {
            du += p - quads[i].center;
        }
        if let Some(p) = center_of(c, r + 1) {
            dv += p - quads[i].center;
        }
    }
    let mut best: Option<(f64, usize)> = None;
    for (k, m) in mats.iter().enumerate() {
        // New axes in image: col' direction = image of raw vector M⁻¹ e1, etc.
        // For a signed permutation, M⁻¹ = Mᵀ.
        let ucol = du * m[0] as f64 + dv * m[1] as f64;
        let urow = du * m[2] as f64 + dv * m[3] as f64;
        // Right-handed in the image (y down): ucol × urow > 0.
        if ucol.x * urow.y - ucol.y * urow.x <= 0.0 {
            continue;
        }
        // Sizes must match.
        let (gc, gr) = grid_size(g);
        let (nc, nr) = if m[0] != 0 { (gc, gr) } else { (gr, gc) };
        if nc != cols || nr != rows {
            continue;
        }
        let score = ucol.x / ucol.norm();
        if best.is_none_or(|(s, _)| score > s) {
            best = Some((score, k));
        }
    }
    let k = best.map_or(0, |b| b.1);
    let m = mats[k];
    let mapped: Vec<(usize, i64, i64)> = g
        .iter()
        .map(|&(i, c, r)| (i, m[0] * c + m[1] * r, m[2] * c + m[3] * r))
        .collect();
    let c0 = mapped.iter().map(|e| e.1).min().unwrap_or(0);
    let r0 = mapped.iter().map(|e| e.2).min().unwrap_or(0);
    let ucol = du * m[0] as f64 + dv * m[1] as f64;
    let urow = du * m[2] as f64 + dv * m[3] as f64;
    let mut out = vec![(0usize, (ucol, urow)); cols * rows];
    for (i, c, r) in mapped {
        let idx = ((r - r0) as usize) * cols + (c - c0) as usize;
        if idx < out.len() {
            out[idx] = (i, (ucol, urow));
        }
    }
    out
}

/// Mean image gap between neighbouring squares in pixels (from the square sides).
fn image_gap(ordered: &[Placed], quads: &[Quad], _cols: usize, gap_ratio: f64) -> f64 {
    let mut side = 0.0;
    let mut n = 0.0;
    for &(i, _) in ordered {
        let q = &quads[i];
        for k in 0..4 {
            side += (q.corners[(k + 1) % 4] - q.corners[k]).norm();
            n += 1.0;
        }
    }
    if n > 0.0 { side / n * gap_ratio } else { 4.0 }
}

/// The quad's corners in target order (TL, TR, BR, BL) given the image directions of
/// increasing col (`u`) and row (`v`).
fn corner_order(q: &Quad, (u, v): (Vector2<f64>, Vector2<f64>)) -> [Vector2<f64>; 4] {
    let mut out = q.corners;
    let want = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
    // Express each corner in the (u, v) basis relative to the centre.
    let m = Matrix2::new(u.x, v.x, u.y, v.y);
    let inv = m.try_inverse().unwrap_or_else(Matrix2::identity);
    for (k, &(su, sv)) in want.iter().enumerate() {
        let mut best = (f64::NEG_INFINITY, q.corners[0]);
        for &c in &q.corners {
            let l = inv * (c - q.center);
            let s = su * l.x + sv * l.y;
            if s > best.0 {
                best = (s, c);
            }
        }
        out[k] = best.1;
    }
    out
}

/// Sub-pixel corners of one square from four refined side lines.
fn refine_quad(img: &GrayF32, c: &[Vector2<f64>; 4], half: f64) -> [Point2<f64>; 4] {
    let mut lines = [(Vector2::zeros(), Vector2::zeros()); 4]; // (point, unit direction)
    for k in 0..4 {
        let (a, b) = (c[k], c[(k + 1) % 4]);
        lines[k] = fit_side(img, a, b, half).unwrap_or((0.5 * (a + b), (b - a).normalize()));
    }
    let mut out = [Point2::origin(); 4];
    for k in 0..4 {
        // Corner k is where side k−1 (ends at k) meets side k (starts at k).
        let (p1, d1) = lines[(k + 3) % 4];
        let (p2, d2) = lines[k];
        let m = Matrix2::new(d1.x, -d2.x, d1.y, -d2.y);
        let q = match m.try_inverse() {
            Some(inv) => {
                let t = inv * (p2 - p1);
                p1 + d1 * t.x
            }
            None => c[k],
        };
        // Guard against a wild intersection.
        let q = if (q - c[k]).norm() < 3.0 + half {
            q
        } else {
            c[k]
        };
        out[k] = Point2::new(q.x, q.y);
    }
    out
}

/// Edge points along the side a → b (middle 70 %), then a total-least-squares line.
fn fit_side(
    img: &GrayF32,
    a: Vector2<f64>,
    b: Vector2<f64>,
    half: f64,
) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let d = b - a;
    let len = d.norm();
    if len < 3.0 {
        return None;
    }
    let t = d / len;
    let n = Vector2::new(-t.y, t.x);
    let count = ((0.7 * len) / 1.0).ceil().max(4.0) as usize;
    let step = 0.25;
    let ns = (2.0 * half / step).round() as usize + 1;
    let mut prof = vec![0.0f32; ns];
    let mut pts: Vec<Vector2<f64>> = Vec::with_capacity(count);
    for i in 0..count {
        let s = 0.15 + 0.7 * (i as f64 + 0.5) / count as f64;
        let m = a + d * s;
        for (j, v) in prof.iter_mut().enumerate() {
            let o = -half + j as f64 * step;
            let p = m + n * o;
            *v = bilinear(img, p.x, p.y);
        }
        // Local dark and light levels from the profile's ends.
        let k = (ns / 6).max(1);
        let e0: f32 = prof[..k].iter().sum::<f32>() / k as f32;
        let e1: f32 = prof[ns - k..].iter().sum::<f32>() / k as f32;
        if (e0 - e1).abs() < 10.0 {
            continue;
        }
        let mid = 0.5 * (e0 + e1);
        // Crossing nearest the centre.
        let mut best: Option<(f64, f64)> = None;
        for j in 0..ns - 1 {
            let (v0, v1) = (prof[j], prof[j + 1]);
            if (v0 - mid) * (v1 - mid) <= 0.0 && (v1 - v0).abs() > 1e-6 {
                let f = ((mid - v0) / (v1 - v0)) as f64;
                let o = -half + (j as f64 + f) * step;
                if best.is_none_or(|(bo, _)| o.abs() < bo) {
                    best = Some((o.abs(), o));
                }
            }
        }
        if let Some((_, o)) = best {
            pts.push(m + n * o);
        }
    }
    if pts.len() < 3 {
        return None;
    }
    let mean = pts.iter().fold(Vector2::zeros(), |s, p| s + p) / pts.len() as f64;
    let mut cov = Matrix2::zeros();
    for p in &pts {
        let q = p - mean;
        cov += q * q.transpose();
    }
    let eig = cov.symmetric_eigen();
    let k = if eig.eigenvalues[0] > eig.eigenvalues[1] {
        0
    } else {
        1
    };
    let dir = eig.eigenvectors.column(k).into_owned();
    Some((mean, dir))
}
