//! Sub-pixel corner refinement by gradient orthogonality (the method of OpenCV's
//! `cornerSubPix`; Förstner & Gülch 1987).
//!
//! For a corner q and every pixel p of a window around it, the image gradient gₚ at p is
//! orthogonal to q − p: either p lies in a flat region (gₚ = 0) or on an edge through q
//! (gₚ ⊥ edge ∋ q). Minimising Σ wₚ (gₚᵀ(q − p))² gives the normal equations
//!
//! ```text
//! (Σ wₚ gₚ gₚᵀ) q = Σ wₚ gₚ gₚᵀ p,      wₚ = exp(−|p − q₀|² / r²)
//! ```
//!
//! solved and iterated with the window re-centred (bilinearly resampled) at the new q until
//! the step is below ε. It works for X-junctions (chessboard) and L-corners alike.

use image::{ImageBuffer, Luma};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// A grey image with `f32` samples (0–255), the working type of the detectors.
pub type GrayF32 = ImageBuffer<Luma<f32>, Vec<f32>>;

/// Options of [`refine_corner`], matching OpenCV's `cornerSubPix(11×11, 30 it., ε 0.01)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SubPixOptions {
    /// Half size r of the square window in pixels (window = (2r+1)²); 2–15, default 5.
    /// The detectors shrink it for small squares so that it never reaches a neighbour corner.
    pub half_window: usize,
    /// Maximum number of iterations; default 30.
    pub max_iterations: usize,
    /// Stop when the corner moves less than this (pixels); default 0.01.
    pub epsilon: f64,
}

impl Default for SubPixOptions {
    fn default() -> Self {
        Self {
            half_window: 5,
            max_iterations: 30,
            epsilon: 0.01,
        }
    }
}

/// Bilinear sample of `img` at (x, y), clamped to the border.
#[inline]
pub(crate) fn bilinear(img: &GrayF32, x: f64, y: f64) -> f32 {
    let (w, h) = img.dimensions();
    let xm = (w - 1) as f64;
    let ym = (h - 1) as f64;
    let x = x.clamp(0.0, xm);
    let y = y.clamp(0.0, ym);
    let x0 = x.floor();
    let y0 = y.floor();
    let fx = (x - x0) as f32;
    let fy = (y - y0) as f32;
    let x0 = x0 as u32;
    let y0 = y0 as u32;
    let x1 = (x0 + 1).min(w - 1);
    let y1 = (y0 + 1).min(h - 1);
    let p = |xx: u32, yy: u32| img.get_pixel(xx, yy)[0];
    let a = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
    let b = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
    a * (1.0 - fy) + b * fy
}

/// Refines one corner in place of OpenCV's `cornerSubPix`. Returns the refined position, or
/// the start point when the normal equations are singular (flat window) or the corner would
/// leave the window (a corner never moves by more than `half_window` pixels).
///
/// `scratch` is a reusable buffer (no allocation per call once it has grown).
pub fn refine_corner(
    img: &GrayF32,
    start: Point2<f64>,
    opts: &SubPixOptions,
    scratch: &mut Vec<f32>,
) -> Point2<f64> {
    let r = opts.half_window.max(1);
    let n = 2 * r + 3; // patch with a one-pixel border for central differences
    scratch.clear();
    scratch.resize(n * n, 0.0);
    let (w, h) = img.dimensions();
    let inv_r2 = 1.0 / (r * r) as f64;
    let mut q = start;
    for _ in 0..opts.max_iterations.max(1) {
        // Resample the patch centred at q (the same fractional weights for every sample).
        let x0 = q.x - (r + 1) as f64;
        let y0 = q.y - (r + 1) as f64;
        let fx0 = x0.floor();
        let fy0 = y0.floor();
        let ax = (x0 - fx0) as f32;
        let ay = (y0 - fy0) as f32;
        let ix0 = fx0 as i64;
        let iy0 = fy0 as i64;
        let clampx = |v: i64| v.clamp(0, w as i64 - 1) as u32;
        let clampy = |v: i64| v.clamp(0, h as i64 - 1) as u32;
        for j in 0..n {
            let ya = clampy(iy0 + j as i64);
            let yb = clampy(iy0 + j as i64 + 1);
            for i in 0..n {
                let xa = clampx(ix0 + i as i64);
                let xb = clampx(ix0 + i as i64 + 1);
                let p00 = img.get_pixel(xa, ya)[0];
                let p10 = img.get_pixel(xb, ya)[0];
                let p01 = img.get_pixel(xa, yb)[0];
                let p11 = img.get_pixel(xb, yb)[0];
                let top = p00 + (p10 - p00) * ax;
                let bot = p01 + (p11 - p01) * ax;
                scratch[j * n + i] = top + (bot - top) * ay;
            }
        }
        let (mut a, mut b, mut c, mut bb1, mut bb2) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for j in 0..(2 * r + 1) {
            let py = j as f64 - r as f64;
            for i in 0..(2 * r + 1) {
                let px = i as f64 - r as f64;
                let m = (-(px * px + py * py) * inv_r2).exp();
                let gx = (scratch[(j + 1) * n + i + 2] - scratch[(j + 1) * n + i]) as f64;
                let gy = (scratch[(j + 2) * n + i + 1] - scratch[j * n + i + 1]) as f64;
                let gxx = gx * gx * m;
                let gxy = gx * gy * m;
                let gyy = gy * gy * m;
                a += gxx;
                b += gxy;
                c += gyy;
                bb1 += gxx * px + gxy * py;
                bb2 += gxy * px + gyy * py;
            }
        }
        let det = a * c - b * b;
        if det.abs() <= f64::EPSILON * (a * c).abs().max(1e-30) || det == 0.0 {
            break;
        }
        let s = 1.0 / det;
        let dx = (c * bb1 - b * bb2) * s;
        let dy = (a * bb2 - b * bb1) * s;
        let next = Point2::new(q.x + dx, q.y + dy);
        if !next.x.is_finite()
            || !next.y.is_finite()
            || next.x < 0.0
            || next.y < 0.0
            || next.x > (w - 1) as f64
            || next.y > (h - 1) as f64
        {
            break;
        }
        q = next;
        if dx * dx + dy * dy <= opts.epsilon * opts.epsilon {
            break;
        }
    }
    if (q.x - start.x).abs() > r as f64 || (q.y - start.y).abs() > r as f64 {
        start
    } else {
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An anti-aliased X-junction centred at (cx, cy) (4×4 supersampling), blurred like
    /// a lens (σ = 0.8 px).
    fn xcorner(cx: f64, cy: f64, angle: f64) -> GrayF32 {
        let (s, c) = angle.sin_cos();
        let img = ImageBuffer::from_fn(41, 41, |x, y| {
            let mut acc = 0.0;
            for sy in 0..4 {
                for sx in 0..4 {
                    let px = x as f64 + (sx as f64 + 0.5) / 4.0 - 0.5 - cx;
                    let py = y as f64 + (sy as f64 + 0.5) / 4.0 - 0.5 - cy;
                    let u = c * px + s * py;
                    let v = -s * px + c * py;
                    acc += if u * v > 0.0 { 200.0 } else { 40.0 };
                }
            }
            Luma([acc / 16.0])
        });
        imageproc::filter::gaussian_blur_f32(&img, 0.8)
    }

    #[test]
    fn refines_synthetic_x_corner() {
        let mut scratch = Vec::new();
        for &(cx, cy, a) in &[(20.3, 19.7, 0.2), (20.0, 20.0, 0.0), (19.55, 20.41, -0.5)] {
            let img = xcorner(cx, cy, a);
            let q = refine_corner(
                &img,
                Point2::new(21.0, 19.0),
                &SubPixOptions::default(),
                &mut scratch,
            );
            assert!((q.x - cx).abs() < 0.02, "{q:?} vs {cx}");
            assert!((q.y - cy).abs() < 0.02, "{q:?} vs {cy}");
        }
    }

    #[test]
    fn flat_window_keeps_start() {
        let img: GrayF32 = ImageBuffer::from_pixel(30, 30, Luma([100.0]));
        let mut scratch = Vec::new();
        let q = refine_corner(
            &img,
            Point2::new(15.0, 15.0),
            &SubPixOptions::default(),
            &mut scratch,
        );
        assert_eq!(q, Point2::new(15.0, 15.0));
    }
}
