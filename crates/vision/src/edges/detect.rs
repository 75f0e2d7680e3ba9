//! The detector: row gradient, non-maximum suppression, chain linking (pixel space), then
//! undistortion, splitting, merging and line fitting (undistorted space).

use image::GrayImage;
use nalgebra::{Matrix3, Point2, SymmetricEigen, Vector3};

use super::options::{EdgeOptions, Polarity, VerticalEdge, VerticalReference};
use crate::camera::Camera;
use crate::{Result, VisionError};

/// Smallest image the detector accepts (px); anything smaller cannot hold an edge of the
/// minimum useful length.
pub const MIN_IMAGE_SIDE: u32 = 16;

/// Binomial weights of radius 0..=3.
const BINOMIAL: [&[u16]; 4] = [
    &[1],
    &[1, 2, 1],
    &[1, 4, 6, 4, 1],
    &[1, 6, 15, 20, 15, 6, 1],
];

/// Rows spanned by a chain before its slope is used to predict the next point.
const SLOPE_MIN_ROWS: u32 = 6;

/// Columns searched on each side of a point for the chain it continues.
const LINK_WINDOW: usize = 2;

/// "No chain" in the column → chain map.
const NO_CHAIN: u32 = u32::MAX;

/// An edge point (a row maximum of the row gradient), in raw pixel coordinates.
#[derive(Debug, Clone, Copy)]
struct EdgePoint {
    /// Sub-pixel column.
    u: f64,
    /// Row.
    v: u32,
    /// |gradient| in integer units.
    mag: u16,
    /// Step height estimate (grey levels).
    contrast: f32,
    /// Chain id.
    chain: u32,
}

/// An entry of the column → chain map: the chain whose last point lies in this column,
/// with what linking needs inline (no chain access for rejected candidates).
#[derive(Debug, Clone, Copy)]
struct Owner {
    /// Chain id (`NO_CHAIN` for none).
    id: u32,
    /// Row of the chain's last point.
    row: u32,
    /// Column of the chain's last point.
    u: f32,
    /// Slope du/dv from the first to the last point (0 until `SLOPE_MIN_ROWS` rows).
    slope: f32,
    /// Row and column of the chain's first point.
    first_row: u32,
    first_u: f32,
}

/// Sufficient statistics of a line fit `u = a + b (v − v̄)` in undistorted coordinates,
/// about a fixed origin (the image centre) to keep the sums well conditioned.
#[derive(Debug, Clone, Copy)]
struct Stats {
    n: f64,
    su: f64,
    sv: f64,
    suu: f64,
    suv: f64,
    svv: f64,
    contrast: f64,
    /// Σ cos 2πφ and Σ sin 2πφ of the raw sub-pixel phases φ (for the phase coherence).
    phase_cos: f64,
    phase_sin: f64,
    max_mag: u16,
    positive: bool,
    /// Undistorted v range.
    v_min: f64,
    v_max: f64,
    /// Raw pixel endpoints (of the points with the smallest / largest row).
    raw_top: [f64; 2],
    raw_bottom: [f64; 2],
    alive: bool,
}

impl Stats {
    fn empty(positive: bool) -> Self {
        Self {
            n: 0.0,
            su: 0.0,
            sv: 0.0,
            suu: 0.0,
            suv: 0.0,
            svv: 0.0,
            contrast: 0.0,
            phase_cos: 0.0,
            phase_sin: 0.0,
            max_mag: 0,
            positive,
            v_min: f64::INFINITY,
            v_max: f64::NEG_INFINITY,
            raw_top: [0.0; 2],
            raw_bottom: [0.0; 2],
            alive: true,
        }
    }

    fn add_point(&mut self, u: f64, v: f64, p: &EdgePoint) {
        self.n += 1.0;
        self.su += u;
        self.sv += v;
        self.suu += u * u;
        self.suv += u * v;
        self.svv += v * v;
        self.contrast += f64::from(p.contrast);
        // u ≥ 0: the cast rounds to the nearest integer column.
        let (c, s) = cos_sin_2pi(p.u - ((p.u + 0.5) as u64) as f64);
        self.phase_cos += c;
        self.phase_sin += s;
        self.max_mag = self.max_mag.max(p.mag);
        if v < self.v_min {
            self.v_min = v;
            self.raw_top = [p.u, f64::from(p.v)];
        }
        if v > self.v_max {
            self.v_max = v;
            self.raw_bottom = [p.u, f64::from(p.v)];
        }
    }

    fn merge(&mut self, o: &Stats) {
        self.n += o.n;
        self.su += o.su;
        self.sv += o.sv;
        self.suu += o.suu;
        self.suv += o.suv;
        self.svv += o.svv;
        self.contrast += o.contrast;
        self.phase_cos += o.phase_cos;
        self.phase_sin += o.phase_sin;
        self.max_mag = self.max_mag.max(o.max_mag);
        if o.v_min < self.v_min {
            self.v_min = o.v_min;
            self.raw_top = o.raw_top;
        }
        if o.v_max > self.v_max {
            self.v_max = o.v_max;
            self.raw_bottom = o.raw_bottom;
        }
    }

    fn mean_u(&self) -> f64 {
        self.su / self.n
    }

    fn mean_v(&self) -> f64 {
        self.sv / self.n
    }

    /// Centred second moments (Svv, Suv, Suu).
    fn centred(&self) -> (f64, f64, f64) {
        let (mu, mv) = (self.mean_u(), self.mean_v());
        (
            (self.svv - self.n * mv * mv).max(0.0),
            self.suv - self.n * mu * mv,
            (self.suu - self.n * mu * mu).max(0.0),
        )
    }

    /// Slope `du/dv` of the least-squares line (0 for a degenerate row spread).
    fn slope(&self) -> f64 {
        let (svv, suv, _) = self.centred();
        if svv > 1e-9 { suv / svv } else { 0.0 }
    }

    /// Sum of squared column residuals of the least-squares line.
    fn sse(&self) -> f64 {
        let (svv, suv, suu) = self.centred();
        if svv > 1e-9 {
            (suu - suv * suv / svv).max(0.0)
        } else {
            suu
        }
    }

    /// Phase coherence `R = |mean e^{2πiφ}|` of the raw sub-pixel phases: 1 when every
    /// point has the same phase (a column-aligned edge), near 0 when the phases spread over
    /// a pixel (slanted or bent edges), which averages the interpolation bias out.
    fn phase_coherence(&self) -> f64 {
        (self.phase_cos.hypot(self.phase_sin) / self.n).min(1.0)
    }

    /// Column of the fitted line at row `v`.
    fn column_at(&self, v: f64) -> f64 {
        self.mean_u() + self.slope() * (v - self.mean_v())
    }
}

/// A reusable vertical-edge detector: keeps its buffers between images, so that detecting
/// in a stream of images of one size allocates nothing after the first.
///
/// ```
/// use cps_vision::edges::{EdgeDetector, EdgeOptions};
/// let mut img = image::GrayImage::from_pixel(64, 64, image::Luma([40u8]));
/// for v in 0..64 {
///     for u in 32..64 {
///         img.put_pixel(u, v, image::Luma([200]));
///     }
/// }
/// let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
/// let edges = det.detect(&img, None).unwrap();
/// assert_eq!(edges.len(), 1);
/// assert!((edges[0].column - 31.5).abs() < 0.05);
/// ```
#[derive(Debug, Clone)]
pub struct EdgeDetector {
    options: EdgeOptions,
    smooth: Vec<u16>,
    grad: Vec<i16>,
    points: Vec<EdgePoint>,
    /// The points of one row before the direction test (extraction scratch).
    row_points: Vec<EdgePoint>,
    /// Polarity of each chain, by id.
    chain_positive: Vec<bool>,
    owner: Vec<Owner>,
    cursor: Vec<u32>,
    cand: Vec<u32>,
    mask: Vec<u8>,
    order: Vec<u32>,
    offsets: Vec<u32>,
    undist: Vec<[f64; 2]>,
    stack: Vec<(usize, usize)>,
    pieces: Vec<Stats>,
    by_column: Vec<(f64, u32)>,
    vanishing_point: Option<[f64; 3]>,
    leaning: usize,
}

impl EdgeDetector {
    /// A detector with validated options.
    ///
    /// # Errors
    /// [`VisionError::InvalidEdgeOption`] (see [`EdgeOptions::validate`]).
    pub fn new(options: EdgeOptions) -> Result<Self> {
        options.validate()?;
        Ok(Self {
            options,
            smooth: Vec::new(),
            grad: Vec::new(),
            points: Vec::new(),
            row_points: Vec::new(),
            chain_positive: Vec::new(),
            owner: Vec::new(),
            cursor: Vec::new(),
            cand: Vec::new(),
            mask: Vec::new(),
            order: Vec::new(),
            offsets: Vec::new(),
            undist: Vec::new(),
            stack: Vec::new(),
            pieces: Vec::new(),
            by_column: Vec::new(),
            vanishing_point: None,
            leaning: 0,
        })
    }

    /// The options in use.
    pub fn options(&self) -> &EdgeOptions {
        &self.options
    }

    /// The vertical vanishing point used by the last detection (homogeneous undistorted
    /// pixel coordinates, unit norm for an estimated one); `None` for a level camera.
    pub fn vanishing_point(&self) -> Option<[f64; 3]> {
        self.vanishing_point
    }

    /// Lines of the last detection that were long enough and within
    /// [`EdgeOptions::max_tilt_deg`] of the image columns but dropped because they miss
    /// the image of the vertical by more than `max_angle_deg`: many of them against few
    /// edges kept suggest a tilted or rolled camera given as level.
    pub fn leaning_lines(&self) -> usize {
        self.leaning
    }

    /// Detects the vertical edges of `image` (see the module docs for the method).
    ///
    /// `undistort` maps a raw pixel `(u, v)` to undistorted pixel coordinates; `None` uses
    /// the pixel coordinates as they are. `reference` is the principal point `(u0, v0)`
    /// (where the column of a tilted camera's edge is evaluated); `None` takes the image
    /// centre. Edges are returned sorted by column.
    ///
    /// # Errors
    /// [`VisionError::ImageTooSmall`] for images under [`MIN_IMAGE_SIDE`] pixels a side,
    /// [`VisionError::NonFiniteEdgeInput`] if the undistortion returns non-finite values.
    pub fn detect_with(
        &mut self,
        image: &GrayImage,
        undistort: Option<&dyn Fn(f64, f64) -> (f64, f64)>,
        reference: Option<(f64, f64)>,
    ) -> Result<Vec<VerticalEdge>> {
        let (w, h) = image.dimensions();
        if w < MIN_IMAGE_SIDE || h < MIN_IMAGE_SIDE {
            return Err(VisionError::ImageTooSmall {
                width: w,
                height: h,
                min: MIN_IMAGE_SIDE,
            });
        }
        self.extract_points(image);
        self.link(w as usize);
        self.fit_pieces(undistort)?;
        self.merge_pieces();
        let reference = reference.unwrap_or((f64::from(w - 1) * 0.5, f64::from(h - 1) * 0.5));
        Ok(self.finish(reference))
    }

    /// Detects the vertical edges of `image` seen by `camera`: edge points are undistorted
    /// with [`Camera::undistort_pixel`] and columns of tilted cameras are evaluated at the
    /// principal point's row. With `None`, pixel coordinates are used as they are (principal
    /// point at the image centre). Edges are returned sorted by column.
    ///
    /// # Errors
    /// [`VisionError::ImageTooSmall`]; the camera's own validation errors
    /// ([`VisionError::NonFiniteParameter`], [`VisionError::InvalidParameter`]) for a camera
    /// with NaN or out-of-range parameters.
    pub fn detect(
        &mut self,
        image: &GrayImage,
        camera: Option<&Camera>,
    ) -> Result<Vec<VerticalEdge>> {
        match camera {
            None => self.detect_with(image, None, None),
            Some(cam) => {
                cam.validate()?;
                let undistort = |u: f64, v: f64| {
                    let p = cam.undistort_pixel(&Point2::new(u, v));
                    (p.x, p.y)
                };
                let pp = cam.principal_point();
                self.detect_with(image, Some(&undistort), Some((pp.x, pp.y)))
            }
        }
    }

    /// Stage 1: row gradient (binomial smoothing along the column, central difference along
    /// the row), non-maximum suppression along the row, sub-pixel peak, pixel gradient
    /// direction check. One pass over the image with two row buffers.
    #[inline(never)]
    fn extract_points(&mut self, image: &GrayImage) {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let data = image.as_raw();
        let o = &self.options;
        let radius = o.smoothing_radius;
        let weights = BINOMIAL[radius];
        let wsum = f64::from(1u32 << (2 * radius));
        // Integer gradient g = Σ_k w_k (I[r+k][c+1] − I[r+k][c−1]) = 2·Σw · (grey levels/px).
        let to_int = 2.0 * wsum;
        let low = (o.low_threshold * to_int).ceil().clamp(1.0, 32000.0) as i32;
        let tan_px = o.max_pixel_angle_deg.to_radians().tan();
        // Sobel gy / 8 ≤ tan · g / to_int  ⇔  |gy| · to_int ≤ 8 tan |g|.
        let gy_scale = (to_int / (8.0 * tan_px)) as f32;
        let inv_2wsum = (1.0 / (2.0 * wsum)) as f32;
        let border = o.border.max(radius + 1).max(1);
        self.smooth.clear();
        self.smooth.resize(w, 0);
        self.grad.clear();
        self.grad.resize(w, 0);
        let mut points = std::mem::take(&mut self.points);
        points.clear();
        if h <= 2 * border || w <= 2 * border + 2 {
            self.points = points;
            return;
        }
        self.cand.clear();
        self.cand.resize(w, 0);
        self.mask.clear();
        self.mask.resize(w, 0);
        let blank = EdgePoint {
            u: 0.0,
            v: 0,
            mag: 0,
            contrast: 0.0,
            chain: 0,
        };
        self.row_points.clear();
        self.row_points.resize(w, blank);
        let row_points = &mut self.row_points[..];
        let smooth = &mut self.smooth[..];
        let grad = &mut self.grad[..];
        let cand = &mut self.cand[..];
        let mask = &mut self.mask[..];
        for r in border..h - border {
            // Smoothing along the column into a row buffer (auto-vectorised).
            smooth.fill(0);
            for (k, &wk) in weights.iter().enumerate() {
                let row = &data[(r + k - radius) * w..(r + k - radius + 1) * w];
                for (s, &p) in smooth.iter_mut().zip(row) {
                    *s += wk * u16::from(p);
                }
            }
            // Central difference along the row.
            for ((g, &a), &b) in grad[1..w - 1]
                .iter_mut()
                .zip(&smooth[2..])
                .zip(&smooth[..w - 2])
            {
                *g = (a as i16).wrapping_sub(b as i16);
            }
            let g: &[i16] = grad;
            let up = &data[(r - 1) * w..r * w];
            let down = &data[(r + 1) * w..(r + 2) * w];
            // Candidates: row maxima of |g| above the low threshold. A mask is computed
            // branch-free over the row (the loop vectorises), then scanned eight columns at a
            // time, skipping empty words, and compacted into a list of columns.
            let (c0, c1) = (border, w - border);
            let low16 = low.min(i32::from(i16::MAX)) as i16;
            for (((m, &l), &a), &r) in mask[c0..c1]
                .iter_mut()
                .zip(&g[c0 - 1..c1 - 1])
                .zip(&g[c0..c1])
                .zip(&g[c0 + 1..c1 + 1])
            {
                let pos = (a >= low16) & (a > l) & (a >= r);
                let neg = (a <= -low16) & (a < l) & (a <= r);
                *m = u8::from(pos | neg);
            }
            let mut n = 0usize;
            for (k, chunk) in mask[c0..c1].chunks(8).enumerate() {
                let mut word = [0u8; 8];
                word[..chunk.len()].copy_from_slice(chunk);
                if u64::from_le_bytes(word) == 0 {
                    continue;
                }
                for (j, &m) in chunk.iter().enumerate() {
                    cand[n] = (c0 + 8 * k + j) as u32;
                    n += usize::from(m);
                }
            }
            // Every candidate is written to the row buffer and kept by advancing the count
            // (no data-dependent branch: on noisy images the direction test is a coin flip
            // that a branch predictor cannot learn).
            let mut kept = 0usize;
            for &cc in &cand[..n] {
                let cc = cc as usize;
                let a = i32::from(g[cc]);
                let (s, m) = if a > 0 { (1, a) } else { (-1, -a) };
                let left = s * i32::from(g[cc - 1]);
                let right = s * i32::from(g[cc + 1]);
                // Gradient direction: Sobel gy at (r, cc).
                let gy =
                    (i32::from(down[cc - 1]) + 2 * i32::from(down[cc]) + i32::from(down[cc + 1]))
                        - (i32::from(up[cc - 1]) + 2 * i32::from(up[cc]) + i32::from(up[cc + 1]));
                let keep = (gy.abs() as f32) * gy_scale <= m as f32;
                // Parabola through the three samples: exact for an area-sampled step.
                let (lf, mf, rf) = (left as f32, m as f32, right as f32);
                let den = lf - 2.0 * mf + rf;
                let delta = if den < 0.0 {
                    (0.5 * (lf - rf) / den).clamp(-0.5, 0.5)
                } else {
                    0.0
                };
                // Σ of the three central differences = 2 C for a step of height C.
                let contrast = ((lf + mf + rf) * inv_2wsum).max(0.0);
                row_points[kept] = EdgePoint {
                    u: cc as f64 + f64::from(delta),
                    v: r as u32,
                    mag: m.min(i32::from(u16::MAX)) as u16,
                    contrast,
                    chain: u32::from(s > 0), // polarity until linked
                };
                kept += usize::from(keep);
            }
            points.extend_from_slice(&row_points[..kept]);
        }
        self.points = points;
    }

    /// Stage 2: links the points row by row into near-vertical chains of one polarity.
    ///
    /// A map per polarity from image column to the chain whose last point lies in that
    /// column makes each lookup O(1): a point looks at the columns within
    /// `±LINK_WINDOW` of its own, and joins the chain (not yet continued in this row, last
    /// seen at most `max_gap + 1` rows above) whose predicted column is nearest and within
    /// `link_tolerance`.
    #[inline(never)]
    fn link(&mut self, width: usize) {
        let tol = self.options.link_tolerance as f32;
        let max_age = self.options.max_gap as u32 + 1;
        self.chain_positive.clear();
        self.owner.clear();
        let empty = Owner {
            id: NO_CHAIN,
            row: 0,
            u: 0.0,
            slope: 0.0,
            first_row: 0,
            first_u: 0.0,
        };
        self.owner.resize(2 * width, empty);
        let chain_positive = &mut self.chain_positive;
        let owner = &mut self.owner[..];
        for p in self.points.iter_mut() {
            let row = p.v;
            let positive = p.chain == 1;
            let base = if positive { width } else { 0 };
            // u ≥ 0, so the cast truncates towards the floor.
            let col = ((p.u + 0.5) as usize).min(width - 1);
            let lo = col.saturating_sub(LINK_WINDOW);
            let hi = (col + LINK_WINDOW).min(width - 1);
            let pu = p.u as f32;
            // Branch-free scan of the window (selects instead of jumps: on noisy images which
            // entries qualify is unpredictable); the nearest qualifying entry, first on ties.
            let (mut best_k, mut bd) = (usize::MAX, f32::INFINITY);
            for (k, o) in owner[base + lo..=base + hi].iter().enumerate() {
                let age = row.wrapping_sub(o.row);
                let valid = (o.id != NO_CHAIN) & (age != 0) & (age <= max_age);
                let d = (o.u + o.slope * age as f32 - pu).abs();
                let better = valid & (d <= tol) & (d < bd);
                bd = if better { d } else { bd };
                best_k = if better { k } else { best_k };
            }
            let best = if best_k == usize::MAX {
                None
            } else {
                Some(base + lo + best_k)
            };
            let entry = if let Some(slot) = best {
                // Move the chain's entry to the new column and update it.
                let mut o = owner[slot];
                owner[slot] = empty;
                let span = row - o.first_row;
                o.row = row;
                o.u = pu;
                if span >= SLOPE_MIN_ROWS {
                    o.slope = (pu - o.first_u) / span as f32;
                }
                o
            } else {
                let id = chain_positive.len() as u32;
                chain_positive.push(positive);
                Owner {
                    id,
                    row,
                    u: pu,
                    slope: 0.0,
                    first_row: row,
                    first_u: pu,
                }
            };
            owner[base + col] = entry;
            p.chain = entry.id;
        }
    }

    /// Stage 3: groups the points of each long-enough chain, undistorts them, splits the
    /// chain where it bends (Douglas–Peucker on the undistorted points) and accumulates the
    /// line-fit statistics of each piece.
    #[inline(never)]
    fn fit_pieces(&mut self, undistort: Option<&dyn Fn(f64, f64) -> (f64, f64)>) -> Result<()> {
        let min_pts = self.options.min_chain_points;
        let split_tol = self.options.split_tolerance;
        // Counting sort of the points by chain (each chain's points stay in row order).
        let nc = self.chain_positive.len();
        self.offsets.clear();
        self.offsets.resize(nc + 1, 0);
        for p in &self.points {
            self.offsets[p.chain as usize + 1] += 1;
        }
        for k in 0..nc {
            self.offsets[k + 1] += self.offsets[k];
        }
        self.order.clear();
        self.order.resize(self.points.len(), 0);
        {
            let cursor = &mut self.cursor;
            cursor.clear();
            cursor.extend_from_slice(&self.offsets[..nc]);
            for (idx, p) in self.points.iter().enumerate() {
                let c = p.chain as usize;
                self.order[cursor[c] as usize] = idx as u32;
                cursor[c] += 1;
            }
        }
        self.pieces.clear();
        for c in 0..nc {
            let (s, e) = (self.offsets[c] as usize, self.offsets[c + 1] as usize);
            if e - s < min_pts {
                continue;
            }
            let positive = self.chain_positive[c];
            self.undist.clear();
            for &pi in &self.order[s..e] {
                let p = &self.points[pi as usize];
                let (uu, vu) = match undistort {
                    Some(f) => f(p.u, f64::from(p.v)),
                    None => (p.u, f64::from(p.v)),
                };
                if !(uu.is_finite() && vu.is_finite()) {
                    return Err(VisionError::NonFiniteEdgeInput {
                        what: "undistorted edge point",
                    });
                }
                self.undist.push([uu, vu]);
            }
            // Douglas–Peucker split on the chord.
            self.stack.clear();
            self.stack.push((0, e - s));
            while let Some((a, b)) = self.stack.pop() {
                if b - a < min_pts {
                    continue;
                }
                let (p0, p1) = (self.undist[a], self.undist[b - 1]);
                let (du, dv) = (p1[0] - p0[0], p1[1] - p0[1]);
                let norm = du.hypot(dv).max(1e-12);
                let mut worst = (a, 0.0f64);
                for k in a + 1..b - 1 {
                    let q = self.undist[k];
                    let d = ((q[0] - p0[0]) * dv - (q[1] - p0[1]) * du).abs() / norm;
                    if d > worst.1 {
                        worst = (k, d);
                    }
                }
                if worst.1 > split_tol {
                    self.stack.push((worst.0, b));
                    self.stack.push((a, worst.0));
                    continue;
                }
                let mut st = Stats::empty(positive);
                for k in a..b {
                    let q = self.undist[k];
                    st.add_point(q[0], q[1], &self.points[self.order[s + k] as usize]);
                }
                self.pieces.push(st);
            }
        }
        Ok(())
    }

    /// Stage 4: merges collinear pieces of one polarity separated by a row gap.
    #[inline(never)]
    fn merge_pieces(&mut self) {
        let gap = self.options.merge_gap;
        let tol = self.options.merge_tolerance;
        let window = tol + 2.0;
        loop {
            // Sort alive pieces by their column at a common row.
            self.by_column.clear();
            let v_ref = 0.0;
            for (k, p) in self.pieces.iter().enumerate() {
                if p.alive {
                    self.by_column.push((p.column_at(v_ref), k as u32));
                }
            }
            self.by_column.sort_by(|x, y| x.0.total_cmp(&y.0));
            let mut merged_any = false;
            for x in 0..self.by_column.len() {
                let (cx, ix) = self.by_column[x];
                for y in x + 1..self.by_column.len() {
                    let (cy, iy) = self.by_column[y];
                    if cy - cx > window {
                        break;
                    }
                    let (ix, iy) = (ix as usize, iy as usize);
                    if !(self.pieces[ix].alive && self.pieces[iy].alive) {
                        continue;
                    }
                    let (pa, pb) = (&self.pieces[ix], &self.pieces[iy]);
                    if pa.positive != pb.positive {
                        continue;
                    }
                    let (upper, lower) = if pa.v_min <= pb.v_min {
                        (pa, pb)
                    } else {
                        (pb, pa)
                    };
                    let row_gap = lower.v_min - upper.v_max;
                    if row_gap < -2.0 || row_gap > gap {
                        continue;
                    }
                    let d1 = (upper.column_at(lower.mean_v()) - lower.mean_u()).abs();
                    let d2 = (lower.column_at(upper.mean_v()) - upper.mean_u()).abs();
                    if d1 > tol || d2 > tol {
                        continue;
                    }
                    let mut m = *pa;
                    m.merge(pb);
                    let extra = m.sse() - pa.sse() - pb.sse();
                    if extra > 0.25 * m.n {
                        continue;
                    }
                    self.pieces[ix] = m;
                    self.pieces[iy].alive = false;
                    merged_any = true;
                }
            }
            if !merged_any {
                break;
            }
        }
    }

    /// Stage 5: hysteresis, length, verticality, and the output edges.
    #[inline(never)]
    fn finish(&mut self, reference: (f64, f64)) -> Vec<VerticalEdge> {
        let o = &self.options;
        let wsum = f64::from(1u32 << (2 * o.smoothing_radius));
        let high = (o.high_threshold * 2.0 * wsum).ceil() as u32;
        // Noise correlation along the column from the smoothing: Σ of the correlation
        // coefficients of neighbouring rows' errors = (Σw)² / Σw².
        let weights = BINOMIAL[o.smoothing_radius];
        let w2: f64 = weights.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
        let corr = wsum * wsum / w2;
        let candidates: Vec<&Stats> = self
            .pieces
            .iter()
            .filter(|p| {
                p.alive
                    && u32::from(p.max_mag) >= high
                    && p.n >= 3.0
                    && (p.v_max - p.v_min) * (1.0 + p.slope() * p.slope()).sqrt() >= o.min_length
            })
            .collect();
        let vp = match o.vertical {
            VerticalReference::Level => None,
            VerticalReference::VanishingPoint(p) => Some(Vector3::from(p)),
            VerticalReference::Estimate => {
                let tilt = o.max_tilt_deg.to_radians().tan();
                let loose: Vec<&Stats> = candidates
                    .iter()
                    .copied()
                    .filter(|p| p.slope().abs() <= tilt)
                    .collect();
                estimate_vanishing_point(&loose, o.max_angle_deg.to_radians())
            }
        };
        self.vanishing_point = vp.map(|v| [v[0], v[1], v[2]]);
        let max_angle = o.max_angle_deg.to_radians();
        let max_tilt = o.max_tilt_deg.to_radians();
        let mut edges = Vec::new();
        self.leaning = 0;
        for p in candidates {
            let (mu, mv) = (p.mean_u(), p.mean_v());
            let b = p.slope();
            let ok = match &vp {
                None => b.atan().abs() <= max_angle,
                Some(vp) => angle_to_vanishing_point(mu, mv, b, vp) <= max_angle,
            };
            if !ok {
                self.leaning += usize::from(b.atan().abs() <= max_tilt);
                continue;
            }
            let (svv, _, _) = p.centred();
            let dof = (p.n - 2.0).max(1.0);
            let s2 = p.sse() / dof;
            let var_a = corr * s2 / p.n;
            let var_b = if svv > 1e-9 { corr * s2 / svv } else { 0.0 };
            // The sub-pixel interpolation bias is a periodic function of the raw phase; it
            // averages out over the points in proportion to the phase coherence.
            let floor = o.sigma_floor * p.phase_coherence();
            let floor2 = floor * floor;
            let (column, reference_row, var_col) = if vp.is_none() {
                (mu, mv, var_a)
            } else {
                let dv = reference.1 - mv;
                (mu + b * dv, reference.1, var_a + dv * dv * var_b)
            };
            let top = [mu + b * (p.v_min - mv), p.v_min];
            let bottom = [mu + b * (p.v_max - mv), p.v_max];
            edges.push(VerticalEdge {
                column,
                sigma_column: (var_col + floor2).sqrt(),
                reference_row,
                line_column: mu,
                line_slope: b,
                line_row: mv,
                line_cov: [var_a + floor2, 0.0, 0.0, var_b],
                length: (bottom[0] - top[0]).hypot(bottom[1] - top[1]),
                top,
                bottom,
                pixel_top: p.raw_top,
                pixel_bottom: p.raw_bottom,
                contrast: p.contrast / p.n,
                polarity: if p.positive {
                    Polarity::DarkToLight
                } else {
                    Polarity::LightToDark
                },
                points: p.n as usize,
                rms_residual: (p.sse() / p.n).sqrt(),
            });
        }
        edges.sort_by(|a, b| a.column.total_cmp(&b.column));
        edges
    }
}

/// Angle (rad) between the line through `(u, v)` with slope `b = du/dv` and the direction
/// from that point to the vanishing point `vp` (homogeneous).
fn angle_to_vanishing_point(u: f64, v: f64, b: f64, vp: &Vector3<f64>) -> f64 {
    // Direction towards vp: (vp_u − u·w, vp_v − v·w) (sign irrelevant).
    let (du, dv) = (vp[0] - u * vp[2], vp[1] - v * vp[2]);
    let n = du.hypot(dv);
    if n < 1e-12 {
        return 0.0;
    }
    let cross = (du * 1.0 - dv * b).abs();
    let dot = (du * b + dv * 1.0).abs();
    cross.atan2(dot)
}

/// Lines used as hypotheses by the exhaustive two-line search (the longest ones).
const VP_HYPOTHESIS_LINES: usize = 30;

/// `true` when the line through `(u, v)` with slope `b = du/dv` points to `vp` within the
/// angle whose sine squared is `sin2` (no trigonometry: the cross and dot products of
/// [`angle_to_vanishing_point`]).
fn points_to(u: f64, v: f64, b: f64, vp: &Vector3<f64>, sin2: f64) -> bool {
    let (du, dv) = (vp[0] - u * vp[2], vp[1] - v * vp[2]);
    let cross = du - dv * b;
    let dot = du * b + dv;
    cross * cross <= sin2 * (cross * cross + dot * dot)
}

/// The vertical vanishing point from near-vertical lines, robustly: an exhaustive search
/// over the intersections of every pair of the `VP_HYPOTHESIS_LINES` longest lines (and
/// the level camera's point at infinity, `(0, 1, 0)`) — the deterministic form of RANSAC's
/// minimal two-line samples (Fischler & Bolles, "Random sample consensus", CACM 24(6),
/// 1981) — scored by the number of lines that point to it within `tol`; then
/// the homogeneous point minimising `Σ wᵢ (lᵢ·x)²` over the inliers of the best hypothesis
/// (lᵢ the normalised lines, wᵢ their lengths), re-estimated over its own inliers while the
/// support does not drop (three rounds at most). The same refinement started from the
/// least squares over all lines competes; the point with the larger support is kept.
fn estimate_vanishing_point(lines: &[&Stats], tol: f64) -> Option<Vector3<f64>> {
    let level = Vector3::new(0.0, 1.0, 0.0);
    if lines.len() < 2 {
        return Some(level);
    }
    // Work in coordinates centred on the lines and scaled to about ±1, for conditioning.
    let n = lines.len() as f64;
    let cu = lines.iter().map(|p| p.mean_u()).sum::<f64>() / n;
    let cv = lines.iter().map(|p| p.mean_v()).sum::<f64>() / n;
    let scale = 500.0;
    let to_pixels = |x: Vector3<f64>| {
        let x = Vector3::new(scale * x[0] + cu * x[2], scale * x[1] + cv * x[2], x[2]);
        let nx = x.norm();
        (nx.is_finite() && nx > 0.0).then(|| x / nx)
    };
    let line_of = |p: &Stats| {
        let (mu, mv, b) = (
            (p.mean_u() - cu) / scale,
            (p.mean_v() - cv) / scale,
            p.slope(),
        );
        // u − mu − b (v − mv) = 0  →  l = (1, −b, −mu + b mv) / √(1 + b²)
        Vector3::new(1.0, -b, -mu + b * mv) / (1.0 + b * b).sqrt()
    };
    let weight = |p: &Stats| p.v_max - p.v_min;
    let sin2 = tol.sin().powi(2);
    // support = the number of lines pointing to the point (a length-weighted count let a
    // few long lines outvote many: 107 instead of 125 edges on the rolled Hypersim image)
    let score = |vp: &Vector3<f64>| -> usize {
        lines
            .iter()
            .filter(|p| points_to(p.mean_u(), p.mean_v(), p.slope(), vp, sin2))
            .count()
    };
    let mut longest: Vec<&Stats> = lines.to_vec();
    longest.sort_by(|a, b| weight(b).total_cmp(&weight(a)));
    longest.truncate(VP_HYPOTHESIS_LINES);
    let homog: Vec<Vector3<f64>> = longest.iter().map(|p| line_of(p)).collect();
    let mut best = (score(&level), level);
    for i in 0..homog.len() {
        for j in i + 1..homog.len() {
            let Some(x) = to_pixels(homog[i].cross(&homog[j])) else {
                continue;
            };
            let sc = score(&x);
            if sc > best.0 {
                best = (sc, x);
            }
        }
    }
    let solve = |inlier: &dyn Fn(&Stats) -> bool| -> Option<Vector3<f64>> {
        let mut m = Matrix3::zeros();
        let mut count = 0;
        for p in lines.iter().filter(|p| inlier(p)) {
            let l = line_of(p);
            m += l * l.transpose() * weight(p);
            count += 1;
        }
        if count < 2 {
            return None;
        }
        let e = SymmetricEigen::new(m);
        let (k, _) = e
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        to_pixels(e.eigenvectors.column(k).into_owned())
    };
    // Refine by least squares over the inliers, three rounds, from the consensus winner and
    // from the least squares over all lines; the point with the most support is kept.
    let refine = |start: Vector3<f64>| {
        let mut x = start;
        let mut sx = score(&x);
        for _ in 0..3 {
            let Some(y) = solve(&|p| points_to(p.mean_u(), p.mean_v(), p.slope(), &x, sin2)) else {
                break;
            };
            let sy = score(&y);
            if sy < sx {
                break;
            }
            (x, sx) = (y, sy);
        }
        (sx, x)
    };
    let mut out = refine(best.1);
    if let Some(all) = solve(&|_| true) {
        let alt = refine(all);
        if alt.0 > out.0 {
            out = alt;
        }
    }
    Some(out.1)
}

/// `(cos 2πφ, sin 2πφ)` for `φ ∈ [−½, ½]`, to about 1e-3 (a polynomial, cheaper than libm
/// on the per-point path).
fn cos_sin_2pi(phi: f64) -> (f64, f64) {
    // cos 2πφ with φ folded to [0, ½]; Bhaskara-type rational approximation of cos.
    let cos_turn = |x: f64| {
        // x in [0, ½] turns → angle a = 2πx in [0, π]; cos a = 1 − 2 sin²(a/2), and
        // sin(a/2) for a/2 ∈ [0, π/2] via Bhaskara: 16y(π−y)/(5π² − 4y(π−y)), y = a/2.
        let y = std::f64::consts::PI * x;
        let t = y * (std::f64::consts::PI - y);
        let s = 16.0 * t / (5.0 * std::f64::consts::PI * std::f64::consts::PI - 4.0 * t);
        1.0 - 2.0 * s * s
    };
    let c = cos_turn(phi.abs().min(0.5));
    // sin 2πφ = cos 2π(φ − ¼), folded into [−½, ½].
    let mut q = phi - 0.25;
    if q < -0.5 {
        q += 1.0;
    }
    (c, cos_turn(q.abs().min(0.5)))
}
