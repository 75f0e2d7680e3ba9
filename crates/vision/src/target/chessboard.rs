//! Chessboard detection: X-junction candidates, grid growing, sub-pixel refinement.
//!
//! Method (see `docs/targets.md` for the details and the reasons):
//!
//! 1. **Saddle response.** The image is smoothed with a Gaussian (σ = `blur_sigma`) and the
//!    Hessian H = [Iₓₓ Iₓᵧ; Iₓᵧ Iᵧᵧ] is taken by finite differences. An X-junction is a
//!    saddle of the intensity surface, so R = −det H = Iₓᵧ² − Iₓₓ·Iᵧᵧ peaks there (edges give
//!    R ≈ 0, blobs R < 0). Local maxima of R above `relative_threshold · max R` are the
//!    candidates.
//! 2. **Ring test.** Around each candidate the smoothed image is sampled on a circle of
//!    radius `ring_radius`; an X-junction shows exactly four dark/light transitions with
//!    opposite transitions collinear (a board's border corners, L- and T-junctions show
//!    two). The transitions give the two grid-line directions through the corner.
//! 3. **Grid growing.** From a seed candidate, its neighbours along the four grid-line rays
//!    give a 3 × 3 seed grid; the grid then grows by whole rows and columns on each side,
//!    every new corner predicted by quadratic extrapolation along its column and accepted
//!    only when a candidate lies within `0.35 ×` the local spacing. A row is added only
//!    when every corner of it is found, so the grid stops at the board's border.
//! 4. **Ordering.** The grid is transposed to `cols × rows`, mirrored so that it is
//!    right-handed in the image (column direction × row direction points into the image),
//!    and, of the two remaining orders (a 180° turn), the one whose first square (between
//!    corners 0, 1, `cols`, `cols+1`) is dark is chosen when the board's colours tell them
//!    apart (`cols + rows` odd); otherwise the one starting nearest the image's top-left.
//! 5. **Sub-pixel refinement** of every grid corner by gradient orthogonality
//!    ([`super::refine_corner`], the method of OpenCV's `cornerSubPix`), on the unsmoothed
//!    image.

use image::GrayImage;
use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use super::subpix::{GrayF32, SubPixOptions, bilinear, refine_corner};
use super::{ChessboardTarget, TargetDetection, check_image_size, gray_to_f32};
use crate::{Result, VisionError};

/// Options of [`detect_chessboard`]. The defaults work for 640 × 480 images of boards whose
/// squares are 12–100 pixels wide.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChessboardOptions {
    /// σ of the Gaussian smoothing before the saddle response, in pixels (0.5–3; default 1.5).
    pub blur_sigma: f32,
    /// A candidate's response must exceed this fraction of the image's strongest response
    /// (0–1; default 0.02).
    pub relative_threshold: f32,
    /// Non-maximum suppression radius in pixels (1–10; default 3).
    pub nms_radius: u32,
    /// Radius of the ring test in pixels (3–10; default 5). Must be below half the smallest
    /// square side in the image.
    pub ring_radius: f64,
    /// Minimum difference between the light and dark ring samples, in grey levels (0–255;
    /// default 15).
    pub min_contrast: f32,
    /// Keep at most this many candidates (the strongest; default 600).
    pub max_candidates: usize,
    /// Number of seeds tried before giving up (default 40).
    pub max_seeds: usize,
    /// Sub-pixel refinement (default: OpenCV's 11 × 11 window, 30 iterations, ε 0.01 px).
    pub subpix: SubPixOptions,
    /// Shrink the refinement window to 0.45 × the distance to the nearest neighbouring
    /// corner so that it never reaches the neighbours' edges (default `true`). `false`
    /// reproduces OpenCV's fixed window, which biases corners of small squares.
    pub adaptive_window: bool,
    /// Find the candidates and the grid on a 2 × 2-averaged half-resolution image (σ, ring
    /// and suppression radii halved accordingly; default `true`, about 4× faster); the
    /// refinement always runs at full resolution. Images below 64 pixels run at full size.
    pub half_resolution: bool,
}

impl Default for ChessboardOptions {
    fn default() -> Self {
        Self {
            blur_sigma: 1.5,
            relative_threshold: 0.02,
            nms_radius: 3,
            ring_radius: 5.0,
            min_contrast: 15.0,
            max_candidates: 600,
            max_seeds: 40,
            subpix: SubPixOptions::default(),
            adaptive_window: true,
            half_resolution: true,
        }
    }
}

/// An X-junction candidate.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    p: Vector2<f64>,
    /// Directions of the four half-lines leaving the corner, counter-clockwise in the image
    /// (x right, y down), made collinear in pairs: `rays[2] = rays[0] + π`.
    rays: [f64; 4],
}

/// Detects a chessboard's inner-corner grid in a grey image and returns its corners,
/// refined to sub-pixel accuracy and ordered row by row (see the module docs), matched to
/// [`ChessboardTarget::world_points`].
///
/// # Errors
/// [`VisionError::TargetImageTooSmall`] for images smaller than 16 × 16;
/// [`VisionError::TargetNotFound`] with the reason when the full grid is not found (no
/// candidates, a partial grid of a given size, a grid larger than the target).
///
/// # Example
/// ```
/// use cps_vision::target::{ChessboardOptions, ChessboardTarget, detect_chessboard};
/// # use image::{GrayImage, Luma};
/// // A 5 × 4 inner-corner board of 20-pixel squares drawn axis-aligned.
/// let img = GrayImage::from_fn(160, 140, |x, y| {
///     let (i, j) = ((x as i32 - 10) / 20, (y as i32 - 20) / 20);
///     let inside = x >= 10 && x < 130 && y >= 20 && y < 120;
///     Luma([if inside && (i + j) % 2 == 0 { 30 } else { 220 }])
/// });
/// let target = ChessboardTarget::new(5, 4, 1.0).unwrap();
/// let det = detect_chessboard(&img, &target, &ChessboardOptions::default()).unwrap();
/// assert_eq!(det.image_points.len(), 20);
/// // Pixel centres are at integer coordinates: the first inner corner is at (29.5, 39.5).
/// assert!((det.image_points[0].x - 29.5).abs() < 0.05);
/// ```
pub fn detect_chessboard(
    image: &GrayImage,
    target: &ChessboardTarget,
    opts: &ChessboardOptions,
) -> Result<TargetDetection> {
    target.validate()?;
    check_image_size(image, 16)?;
    let raw = gray_to_f32(image);
    // Candidates and grid on the half-resolution image (4× less work), refinement at full
    // resolution.
    let (w, h) = image.dimensions();
    let half = opts.half_resolution && w >= 64 && h >= 64;
    let scale = if half { 2.0 } else { 1.0 };
    let work = if half { downsample2(&raw) } else { raw.clone() };
    let wopts = ChessboardOptions {
        ring_radius: opts.ring_radius / scale,
        nms_radius: ((opts.nms_radius as f64 / scale).round() as u32).max(1),
        ..*opts
    };
    let blurred = gaussian_blur(&work, (opts.blur_sigma / scale as f32).max(0.3));
    let cands = candidates(&blurred, &wopts);
    if cands.len() < 9 {
        return Err(not_found(format!(
            "{} X-junction candidates found, a grid needs at least 9",
            cands.len()
        )));
    }
    let grid = find_grid(&cands, target.cols, target.rows, &wopts)?;
    let ordered = order_grid(grid, &cands, &blurred, target.cols, target.rows);
    // Back to full-resolution coordinates: the half-resolution pixel (x, y) covers full
    // pixels 2x, 2x+1, so its centre is at 2x + 0.5.
    let offset = 0.5 * (scale - 1.0);
    let full = |k: usize| cands[k].p * scale + Vector2::new(offset, offset);
    // Sub-pixel refinement with a window that never reaches the neighbouring corners.
    let mut out = Vec::with_capacity(ordered.len());
    let mut scratch = Vec::new();
    for (k, &ci) in ordered.iter().enumerate() {
        let (c, r) = (k % target.cols, k / target.cols);
        let p = full(ci);
        let mut dmin = f64::INFINITY;
        for (dc, dr) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
            let (nc, nr) = (c as i64 + dc, r as i64 + dr);
            if nc >= 0 && nr >= 0 && (nc as usize) < target.cols && (nr as usize) < target.rows {
                let q = full(ordered[nr as usize * target.cols + nc as usize]);
                dmin = dmin.min((q - p).norm());
            }
        }
        let hw = if opts.adaptive_window {
            ((0.45 * dmin).floor() as usize).clamp(2, opts.subpix.half_window.max(2))
        } else {
            opts.subpix.half_window.max(1)
        };
        let so = SubPixOptions {
            half_window: hw,
            ..opts.subpix
        };
        out.push(refine_corner(
            &raw,
            Point2::new(p.x, p.y),
            &so,
            &mut scratch,
        ));
    }
    Ok(TargetDetection {
        image_points: out,
        world_points: target.world_points(),
        cols: target.cols,
        rows: target.rows,
    })
}

/// 2 × 2 averaging to half resolution.
fn downsample2(img: &GrayF32) -> GrayF32 {
    let (w, h) = img.dimensions();
    let (hw, hh) = (w / 2, h / 2);
    let src = img.as_raw();
    let wu = w as usize;
    let mut out = vec![0.0f32; hw as usize * hh as usize];
    for y in 0..hh as usize {
        let r0 = &src[2 * y * wu..2 * y * wu + wu];
        let r1 = &src[(2 * y + 1) * wu..(2 * y + 1) * wu + wu];
        for (x, o) in out[y * hw as usize..(y + 1) * hw as usize]
            .iter_mut()
            .enumerate()
        {
            *o = 0.25 * (r0[2 * x] + r0[2 * x + 1] + r1[2 * x] + r1[2 * x + 1]);
        }
    }
    GrayF32::from_raw(hw, hh, out).unwrap_or_else(|| GrayF32::new(hw, hh))
}

/// Separable Gaussian smoothing (radius ⌈3σ⌉, borders clamped). Written here rather than
/// taken from `imageproc::filter::gaussian_blur_f32` because this flat-slice version is
/// about three times faster, which matters for the 5 ms budget.
fn gaussian_blur(img: &GrayF32, sigma: f32) -> GrayF32 {
    let (w, h) = img.dimensions();
    let (wu, hu) = (w as usize, h as usize);
    let r = (3.0 * sigma).ceil() as usize;
    let mut k: Vec<f32> = (0..=2 * r)
        .map(|i| {
            let x = i as f32 - r as f32;
            (-x * x / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    let src = img.as_raw();
    let mut tmp = vec![0.0f32; wu * hu];
    // Horizontal pass: tap by tap over the interior (vectorises), clamped at the borders.
    for y in 0..hu {
        let row = &src[y * wu..(y + 1) * wu];
        let out = &mut tmp[y * wu..(y + 1) * wu];
        if wu > 2 * r {
            let n = wu - 2 * r;
            for (j, b) in k.iter().enumerate() {
                let srow = &row[j..j + n];
                for (o, a) in out[r..r + n].iter_mut().zip(srow) {
                    *o += a * b;
                }
            }
        }
        for x in (0..wu).filter(|&x| x < r || x + r >= wu) {
            let mut acc = 0.0;
            for (j, b) in k.iter().enumerate() {
                let xx = (x as i64 + j as i64 - r as i64).clamp(0, wu as i64 - 1) as usize;
                acc += row[xx] * b;
            }
            out[x] = acc;
        }
    }
    // Vertical pass, row by row (cache friendly).
    let mut dst = vec![0.0f32; wu * hu];
    for y in 0..hu {
        let out = &mut dst[y * wu..(y + 1) * wu];
        for (j, b) in k.iter().enumerate() {
            let yy = (y as i64 + j as i64 - r as i64).clamp(0, hu as i64 - 1) as usize;
            let src_row = &tmp[yy * wu..(yy + 1) * wu];
            for (o, a) in out.iter_mut().zip(src_row) {
                *o += a * b;
            }
        }
    }
    GrayF32::from_raw(w, h, dst).unwrap_or_else(|| GrayF32::new(w, h))
}

fn not_found(reason: String) -> VisionError {
    VisionError::TargetNotFound {
        image: "?".into(),
        reason,
    }
}

/// Saddle response, non-maximum suppression, ring test.
fn candidates(b: &GrayF32, opts: &ChessboardOptions) -> Vec<Candidate> {
    let (w, h) = b.dimensions();
    let (w, h) = (w as usize, h as usize);
    let px = b.as_raw();
    let mut resp = vec![0.0f32; w * h];
    let mut rmax = 0.0f32;
    for y in 1..h - 1 {
        let row = y * w;
        for x in 1..w - 1 {
            let i = row + x;
            let c = px[i];
            let ixx = px[i - 1] + px[i + 1] - 2.0 * c;
            let iyy = px[i - w] + px[i + w] - 2.0 * c;
            let ixy = 0.25 * (px[i + w + 1] + px[i - w - 1] - px[i + w - 1] - px[i - w + 1]);
            let r = ixy * ixy - ixx * iyy;
            resp[i] = r;
            rmax = rmax.max(r);
        }
    }
    if rmax <= 0.0 {
        return Vec::new();
    }
    let thr = rmax * opts.relative_threshold;
    let nr = opts.nms_radius.max(1) as usize;
    let ring = opts.ring_radius.max(2.0);
    let margin = (ring.ceil() as usize + 1).max(nr);
    let mut found = Vec::new();
    for y in margin..h.saturating_sub(margin) {
        for x in margin..w.saturating_sub(margin) {
            let i = y * w + x;
            let r = resp[i];
            if r <= thr {
                continue;
            }
            // 3 × 3 first (cheap), then the full window; ties broken by scan order.
            if resp[i - 1] >= r
                || resp[i + 1] > r
                || resp[i - w] >= r
                || resp[i + w] > r
                || resp[i - w - 1] >= r
                || resp[i - w + 1] >= r
                || resp[i + w - 1] > r
                || resp[i + w + 1] > r
            {
                continue;
            }
            let mut is_max = true;
            'win: for dy in -(nr as i64)..=(nr as i64) {
                let yy = (y as i64 + dy) as usize;
                for dx in -(nr as i64)..=(nr as i64) {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let xx = (x as i64 + dx) as usize;
                    let o = resp[yy * w + xx];
                    let earlier = dy < 0 || (dy == 0 && dx < 0);
                    if o > r || (earlier && o >= r) {
                        is_max = false;
                        break 'win;
                    }
                }
            }
            if !is_max {
                continue;
            }
            // Sub-pixel peak of a quadratic through the 3 × 3 neighbourhood.
            let fx = |dx: i64, dy: i64| {
                resp[(y as i64 + dy) as usize * w + (x as i64 + dx) as usize] as f64
            };
            let dxx = fx(1, 0) + fx(-1, 0) - 2.0 * fx(0, 0);
            let dyy = fx(0, 1) + fx(0, -1) - 2.0 * fx(0, 0);
            let dxy = 0.25 * (fx(1, 1) + fx(-1, -1) - fx(1, -1) - fx(-1, 1));
            let gx = 0.5 * (fx(1, 0) - fx(-1, 0));
            let gy = 0.5 * (fx(0, 1) - fx(0, -1));
            let det = dxx * dyy - dxy * dxy;
            let (mut ox, mut oy) = (0.0, 0.0);
            if det > 1e-12 {
                ox = (-(dyy * gx) + dxy * gy) / det;
                oy = (dxy * gx - dxx * gy) / det;
                if ox.abs() > 1.0 || oy.abs() > 1.0 {
                    ox = 0.0;
                    oy = 0.0;
                }
            }
            found.push((r, x as f64 + ox, y as f64 + oy));
        }
    }
    found.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut out = Vec::new();
    let mut samples = [0.0f32; 32];
    for &(_, x, y) in &found {
        if out.len() >= opts.max_candidates {
            break;
        }
        if let Some(rays) = ring_test(b, x, y, ring, opts.min_contrast, &mut samples) {
            out.push(Candidate {
                p: Vector2::new(x, y),
                rays,
            });
        }
    }
    out
}

/// The ring test: four transitions, opposite ones collinear. Returns the four ray angles.
fn ring_test(
    b: &GrayF32,
    x: f64,
    y: f64,
    radius: f64,
    min_contrast: f32,
    v: &mut [f32; 32],
) -> Option<[f64; 4]> {
    const N: usize = 32;
    let step = std::f64::consts::TAU / N as f64;
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for (k, s) in v.iter_mut().enumerate() {
        let a = k as f64 * step;
        *s = bilinear(b, x + radius * a.cos(), y + radius * a.sin());
        lo = lo.min(*s);
        hi = hi.max(*s);
    }
    if hi - lo < min_contrast {
        return None;
    }
    let mid = 0.5 * (hi + lo);
    let mut trans = [0.0f64; 4];
    let mut nt = 0;
    let mut first = usize::MAX;
    let mut last = 0usize;
    let mut min_run = usize::MAX;
    for k in 0..N {
        let a = v[k] > mid;
        let bnext = v[(k + 1) % N] > mid;
        if a != bnext {
            if nt >= 4 {
                return None;
            }
            let t = ((mid - v[k]) / (v[(k + 1) % N] - v[k])) as f64;
            trans[nt] = (k as f64 + t) * step;
            if first == usize::MAX {
                first = k;
            } else {
                min_run = min_run.min(k - last);
            }
            last = k;
            nt += 1;
        }
    }
    if nt != 4 {
        return None;
    }
    min_run = min_run.min(first + N - last);
    if min_run < 2 {
        return None;
    }
    // Opposite transitions must be (nearly) collinear: straight grid lines through the corner.
    let pi = std::f64::consts::PI;
    let mut rays = [0.0; 4];
    for k in 0..2 {
        let d = angle_diff(trans[k + 2], trans[k] + pi);
        if d.abs() > 0.45 {
            return None;
        }
        let line = trans[k] + 0.5 * d;
        rays[k] = line;
        rays[k + 2] = line + pi;
    }
    Some(rays)
}

/// `a − b` wrapped to (−π, π].
fn angle_diff(a: f64, b: f64) -> f64 {
    cps_spmodel::normalize_angle(a - b)
}

/// Nearest candidate along a ray from `from` (within 0.3 rad of its direction) whose own
/// grid lines include the ray's direction.
fn neighbour_along(cands: &[Candidate], from: usize, dir: f64, min_dist: f64) -> Option<usize> {
    let p = cands[from].p;
    let mut best: Option<(f64, usize)> = None;
    for (j, c) in cands.iter().enumerate() {
        if j == from {
            continue;
        }
        let d = c.p - p;
        let dist = d.norm();
        if dist < min_dist {
            continue;
        }
        let a = d.y.atan2(d.x);
        if angle_diff(a, dir).abs() > 0.3 {
            continue;
        }
        // One of its lines must be parallel (mod π) to the step.
        let aligned = (0..2).any(|k| {
            let e = angle_diff(c.rays[k], a);
            e.abs() < 0.45 || (std::f64::consts::PI - e.abs()) < 0.45
        });
        if !aligned {
            continue;
        }
        if best.is_none_or(|(bd, _)| dist < bd) {
            best = Some((dist, j));
        }
    }
    best.map(|(_, j)| j)
}

/// Nearest unused candidate within `radius` of `pred`.
fn nearest(cands: &[Candidate], used: &[bool], pred: Vector2<f64>, radius: f64) -> Option<usize> {
    let mut best: Option<(f64, usize)> = None;
    let r2 = radius * radius;
    for (j, c) in cands.iter().enumerate() {
        if used[j] {
            continue;
        }
        let d2 = (c.p - pred).norm_squared();
        if d2 <= r2 && best.is_none_or(|(bd, _)| d2 < bd) {
            best = Some((d2, j));
        }
    }
    best.map(|(_, j)| j)
}

/// A grid of candidate indices, `g[row][col]`.
type Grid = Vec<Vec<usize>>;

fn rotate(g: &Grid) -> Grid {
    // 90° turn: new[c][nr-1-r] = old[r][c]
    let nr = g.len();
    let nc = g[0].len();
    (0..nc)
        .map(|c| (0..nr).map(|r| g[nr - 1 - r][c]).collect())
        .collect()
}

fn seed_grid(cands: &[Candidate], s: usize, min_dist: f64) -> Option<Grid> {
    let rays = cands[s].rays;
    let right = neighbour_along(cands, s, rays[0], min_dist)?;
    let down = neighbour_along(cands, s, rays[1], min_dist)?;
    let left = neighbour_along(cands, s, rays[2], min_dist)?;
    let up = neighbour_along(cands, s, rays[3], min_dist)?;
    let p = cands[s].p;
    let steps = [right, down, left, up].map(|k| (cands[k].p - p).norm());
    let smin = steps.iter().cloned().fold(f64::INFINITY, f64::min);
    let smax = steps.iter().cloned().fold(0.0, f64::max);
    if smax > 2.5 * smin {
        return None;
    }
    let mut used = vec![false; cands.len()];
    for k in [s, right, down, left, up] {
        if used[k] {
            return None;
        }
        used[k] = true;
    }
    let mut corner = |h: usize, v: usize| -> Option<usize> {
        let pred = cands[h].p + cands[v].p - p;
        let k = nearest(cands, &used, pred, 0.35 * smin)?;
        used[k] = true;
        Some(k)
    };
    let ul = corner(left, up)?;
    let ur = corner(right, up)?;
    let dl = corner(left, down)?;
    let dr = corner(right, down)?;
    Some(vec![
        vec![ul, up, ur],
        vec![left, s, right],
        vec![dl, down, dr],
    ])
}

/// Tries to add one row below the grid.
fn extend_bottom(cands: &[Candidate], used: &mut [bool], g: &mut Grid) -> bool {
    let n = g.len();
    let nc = g[0].len();
    let mut row = Vec::with_capacity(nc);
    for c in 0..nc {
        let p1 = cands[g[n - 1][c]].p;
        let p2 = cands[g[n - 2][c]].p;
        let pred = if n >= 3 {
            let p3 = cands[g[n - 3][c]].p;
            3.0 * p1 - 3.0 * p2 + p3
        } else {
            2.0 * p1 - p2
        };
        let radius = 0.35 * (p1 - p2).norm();
        match nearest(cands, used, pred, radius) {
            Some(k) if !row.contains(&k) => row.push(k),
            _ => return false,
        }
    }
    for &k in &row {
        used[k] = true;
    }
    g.push(row);
    true
}

fn grow(cands: &[Candidate], seed: Grid, limit: usize) -> Grid {
    let mut used = vec![false; cands.len()];
    for r in &seed {
        for &k in r {
            used[k] = true;
        }
    }
    let mut g = seed;
    loop {
        let mut any = false;
        for _ in 0..4 {
            if g.len() < limit && extend_bottom(cands, &mut used, &mut g) {
                any = true;
            }
            g = rotate(&g);
        }
        if !any {
            break;
        }
    }
    g
}

fn find_grid(
    cands: &[Candidate],
    cols: usize,
    rows: usize,
    opts: &ChessboardOptions,
) -> Result<Grid> {
    let limit = cols.max(rows) + 2;
    let mut best: Option<Grid> = None;
    let mut tried = 0;
    let mut in_grid = vec![false; cands.len()];
    for s in 0..cands.len() {
        if tried >= opts.max_seeds {
            break;
        }
        if in_grid[s] {
            continue;
        }
        let Some(seed) = seed_grid(cands, s, 0.8 * opts.ring_radius) else {
            continue;
        };
        tried += 1;
        let g = grow(cands, seed, limit);
        let (nr, nc) = (g.len(), g[0].len());
        if (nr == rows && nc == cols) || (nr == cols && nc == rows) {
            return Ok(g);
        }
        for r in &g {
            for &k in r {
                in_grid[k] = true;
            }
        }
        if best.as_ref().is_none_or(|b| b.len() * b[0].len() < nr * nc) {
            best = Some(g);
        }
    }
    Err(not_found(match best {
        None => format!(
            "{} X-junction candidates but no 3x3 grid among them",
            cands.len()
        ),
        Some(b) => {
            let (nr, nc) = (b.len(), b[0].len());
            let (fc, fr) = if nc >= nr { (nc, nr) } else { (nr, nc) };
            if fc * fr > cols * rows {
                format!(
                    "found a grid of {fc}x{fr} inner corners, larger than the expected {cols}x{rows} (wrong grid size?)"
                )
            } else {
                format!(
                    "found only a partial grid of {fc}x{fr} inner corners, expected {cols}x{rows} (target partly outside the image, occluded, or wrong grid size)"
                )
            }
        }
    }))
}

/// Orders the grid (see the module docs) into a row-major list of candidate indices.
fn order_grid(
    mut g: Grid,
    cands: &[Candidate],
    b: &GrayF32,
    cols: usize,
    rows: usize,
) -> Vec<usize> {
    if g[0].len() != cols || g.len() != rows {
        g = rotate(&g); // a 90° turn swaps the sizes
    }
    let p = |g: &Grid, r: usize, c: usize| cands[g[r][c]].p;
    let v1 = p(&g, 0, 1) - p(&g, 0, 0);
    let v2 = p(&g, 1, 0) - p(&g, 0, 0);
    if v1.x * v2.y - v1.y * v2.x < 0.0 {
        for r in g.iter_mut() {
            r.reverse();
        }
    }
    let mut turned = g.clone();
    turned.reverse();
    for r in turned.iter_mut() {
        r.reverse();
    }
    let first_square = |g: &Grid| {
        let c = (p(g, 0, 0) + p(g, 0, 1) + p(g, 1, 0) + p(g, 1, 1)) * 0.25;
        bilinear(b, c.x, c.y)
    };
    let keep = if (cols + rows) % 2 == 1 {
        first_square(&g) <= first_square(&turned)
    } else {
        let a = p(&g, 0, 0);
        let t = p(&turned, 0, 0);
        a.x + a.y <= t.x + t.y
    };
    let g = if keep { g } else { turned };
    g.into_iter().flatten().collect()
}
