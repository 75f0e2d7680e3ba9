//! A small renderer of test images for the vertical-edge detector (shared by the edge tests
//! and benchmarks through `#[path]`).
//!
//! A scene is a background (level + smooth texture) plus shapes that add an intensity
//! offset: vertical bands (door frames, strips; their sides are the true edges), horizontal
//! bands and slanted bars (distractors). Shapes are given in *undistorted* pixel
//! coordinates; an optional undistortion `raw pixel → undistorted pixel` renders the image
//! a lens with radial distortion would take. Vertical bands are area-sampled exactly along
//! the row (the pixel's footprint is mapped through the undistortion at its left and right
//! borders); the other shapes are 4 × 4 super-sampled. Then an optional Gaussian blur
//! (point-spread function), Gaussian noise, and rounding to 8 bits.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use image::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A vertical band `[u_left, u_right] × [v_top, v_bottom]` adding `delta` grey levels.
#[derive(Debug, Clone, Copy)]
pub struct Band {
    pub u_left: f64,
    pub u_right: f64,
    pub v_top: f64,
    pub v_bottom: f64,
    pub delta: f64,
}

/// A bar of width `width` along the segment `a → b` (any direction), adding `delta`.
#[derive(Debug, Clone, Copy)]
pub struct Bar {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub width: f64,
    pub delta: f64,
}

/// A true edge: a side of a band.
#[derive(Debug, Clone, Copy)]
pub struct TrueEdge {
    pub u: f64,
    pub v_top: f64,
    pub v_bottom: f64,
    /// +1 dark→light (left to right), −1 light→dark.
    pub sign: f64,
    pub contrast: f64,
}

/// The scene and the imaging parameters.
#[derive(Clone)]
pub struct Scene {
    pub width: u32,
    pub height: u32,
    pub background: f64,
    /// Amplitude of the smooth background texture (grey levels).
    pub texture: f64,
    pub texture_seed: u64,
    pub bands: Vec<Band>,
    pub bars: Vec<Bar>,
    /// σ of the Gaussian blur (px), 0 = none.
    pub blur: f64,
    /// σ of the additive Gaussian noise (grey levels).
    pub noise: f64,
    pub noise_seed: u64,
}

impl Scene {
    pub fn new(width: u32, height: u32, background: f64) -> Self {
        Self {
            width,
            height,
            background,
            texture: 0.0,
            texture_seed: 1,
            bands: Vec::new(),
            bars: Vec::new(),
            blur: 0.0,
            noise: 0.0,
            noise_seed: 2,
        }
    }

    /// The true edges (both sides of every band).
    pub fn true_edges(&self) -> Vec<TrueEdge> {
        let mut out = Vec::new();
        for b in &self.bands {
            let s = b.delta.signum();
            out.push(TrueEdge {
                u: b.u_left,
                v_top: b.v_top,
                v_bottom: b.v_bottom,
                sign: s,
                contrast: b.delta.abs(),
            });
            out.push(TrueEdge {
                u: b.u_right,
                v_top: b.v_top,
                v_bottom: b.v_bottom,
                sign: -s,
                contrast: b.delta.abs(),
            });
        }
        out
    }

    /// Renders without distortion.
    pub fn render(&self) -> GrayImage {
        self.render_with(&|u, v| (u, v))
    }

    /// Renders through `undistort` (raw pixel → undistorted pixel).
    pub fn render_with(&self, undistort: &dyn Fn(f64, f64) -> (f64, f64)) -> GrayImage {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut f = vec![self.background; w * h];
        // Smooth texture: a few random plane waves.
        if self.texture > 0.0 {
            let mut rng = ChaCha8Rng::seed_from_u64(self.texture_seed);
            let waves: Vec<(f64, f64, f64, f64)> = (0..6)
                .map(|_| {
                    let ang: f64 = rng.random_range(0.0..std::f64::consts::PI);
                    let period: f64 = rng.random_range(15.0..80.0);
                    let k = 2.0 * std::f64::consts::PI / period;
                    (
                        k * ang.cos(),
                        k * ang.sin(),
                        rng.random_range(0.0..6.3),
                        rng.random_range(0.5..1.0),
                    )
                })
                .collect();
            let norm: f64 = waves.iter().map(|w| w.3).sum();
            for r in 0..h {
                for c in 0..w {
                    let mut t = 0.0;
                    for &(kx, ky, ph, a) in &waves {
                        t += a * (kx * c as f64 + ky * r as f64 + ph).sin();
                    }
                    f[r * w + c] += self.texture * t / norm;
                }
            }
        }
        // Vertical bands, exact coverage along the row.
        let mut edges_u = vec![0.0; w + 1];
        for r in 0..h {
            for (c, e) in edges_u.iter_mut().enumerate() {
                *e = undistort(c as f64 - 0.5, r as f64).0;
            }
            let rv = undistort(w as f64 * 0.5, r as f64).1;
            for b in &self.bands {
                // Row inclusion by the undistorted row of the pixel centre (approx.).
                let vr = undistort(0.5 * (b.u_left + b.u_right), r as f64).1;
                let _ = rv;
                if vr < b.v_top - 0.5 || vr > b.v_bottom + 0.5 {
                    continue;
                }
                let vcov = (vr - (b.v_top - 0.5))
                    .min(b.v_bottom + 0.5 - vr)
                    .clamp(0.0, 1.0);
                for c in 0..w {
                    let (a0, a1) = (edges_u[c], edges_u[c + 1]);
                    let (lo, hi) = if a0 <= a1 { (a0, a1) } else { (a1, a0) };
                    if hi <= b.u_left || lo >= b.u_right {
                        continue;
                    }
                    let cov = (hi.min(b.u_right) - lo.max(b.u_left)) / (hi - lo);
                    f[r * w + c] += b.delta * cov * vcov;
                }
            }
        }
        // Bars, 4 × 4 super-sampled inside their bounding boxes.
        for bar in &self.bars {
            let (d0, d1) = (bar.b[0] - bar.a[0], bar.b[1] - bar.a[1]);
            let len = d0.hypot(d1);
            let (tx, ty) = (d0 / len, d1 / len);
            let pad = bar.width + 2.0;
            let umin = (bar.a[0].min(bar.b[0]) - pad).max(0.0) as usize;
            let umax = ((bar.a[0].max(bar.b[0]) + pad) as usize).min(w - 1);
            let vmin = (bar.a[1].min(bar.b[1]) - pad).max(0.0) as usize;
            let vmax = ((bar.a[1].max(bar.b[1]) + pad) as usize).min(h - 1);
            for r in vmin..=vmax {
                for c in umin..=umax {
                    let mut inside = 0;
                    for i in 0..4 {
                        for j in 0..4 {
                            let (su, sv) = (
                                c as f64 - 0.375 + 0.25 * j as f64,
                                r as f64 - 0.375 + 0.25 * i as f64,
                            );
                            let (uu, vv) = undistort(su, sv);
                            let (px, py) = (uu - bar.a[0], vv - bar.a[1]);
                            let along = px * tx + py * ty;
                            let across = -px * ty + py * tx;
                            if along >= 0.0 && along <= len && across.abs() <= 0.5 * bar.width {
                                inside += 1;
                            }
                        }
                    }
                    f[r * w + c] += bar.delta * inside as f64 / 16.0;
                }
            }
        }
        if self.blur > 0.0 {
            gaussian_blur(&mut f, w, h, self.blur);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.noise_seed);
        let normal = Normal::new(0.0, self.noise.max(1e-12)).unwrap();
        let mut img = GrayImage::new(self.width, self.height);
        for (k, p) in img.pixels_mut().enumerate() {
            let n = if self.noise > 0.0 {
                normal.sample(&mut rng)
            } else {
                0.0
            };
            p.0[0] = (f[k] + n).round().clamp(0.0, 255.0) as u8;
        }
        img
    }
}

/// Separable Gaussian blur, edges clamped.
pub fn gaussian_blur(f: &mut [f64], w: usize, h: usize, sigma: f64) {
    let rad = (3.0 * sigma).ceil() as isize;
    let k: Vec<f64> = (-rad..=rad)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    let k: Vec<f64> = k.iter().map(|x| x / s).collect();
    let mut tmp = vec![0.0; w * h];
    for r in 0..h {
        for c in 0..w {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let cc = (c as isize + i as isize - rad).clamp(0, w as isize - 1) as usize;
                acc += kv * f[r * w + cc];
            }
            tmp[r * w + c] = acc;
        }
    }
    for r in 0..h {
        for c in 0..w {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let rr = (r as isize + i as isize - rad).clamp(0, h as isize - 1) as usize;
                acc += kv * tmp[rr * w + c];
            }
            f[r * w + c] = acc;
        }
    }
}

/// A random indoor-like scene: door frames (wide bands), thin strips (3–4 px, both sides
/// are edges), wall corners (wide low-contrast bands), horizontal bands and slanted bars in
/// free columns (distractors). Edges are at least 8 px apart except across thin strips.
pub fn random_scene(seed: u64, width: u32, height: u32) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut s = Scene::new(width, height, rng.random_range(90.0..150.0));
    s.texture = 4.0;
    s.texture_seed = seed ^ 0x55;
    s.noise = 2.5;
    s.noise_seed = seed ^ 0xaa;
    s.blur = 0.7;
    let (w, h) = (f64::from(width), f64::from(height));
    let mut u = 12.0 + rng.random_range(0.0..10.0);
    while u < w - 40.0 {
        let kind: f64 = rng.random_range(0.0..1.0);
        let width_band = if kind < 0.3 {
            rng.random_range(3.0..4.0)
        } else if kind < 0.8 {
            rng.random_range(10.0..40.0)
        } else {
            // Leave a gap for a distractor.
            let gap = rng.random_range(40.0..70.0);
            if u + gap < w - 20.0 {
                let v0 = rng.random_range(20.0..h - 120.0);
                if rng.random_bool(0.5) {
                    s.bars.push(Bar {
                        a: [u + 4.0, v0],
                        b: [u + gap - 8.0, v0],
                        width: rng.random_range(4.0..12.0),
                        delta: signed(&mut rng, 30.0, 80.0),
                    });
                } else {
                    let slant = rng.random_range(25.0f64..60.0).to_radians();
                    let dv = (gap - 12.0) / slant.tan();
                    s.bars.push(Bar {
                        a: [u + 6.0, v0],
                        b: [u + gap - 6.0, v0 + dv.min(h - v0 - 10.0)],
                        width: rng.random_range(3.0..8.0),
                        delta: signed(&mut rng, 30.0, 80.0),
                    });
                }
            }
            u += gap;
            continue;
        };
        let len = rng.random_range(40.0..h);
        let v_top = rng.random_range(0.0..(h - len).max(1.0)).floor() + 0.5;
        let v_top = if rng.random_bool(0.3) { -1.0 } else { v_top };
        let v_bottom = (v_top + len).min(h + 1.0);
        let delta = signed(&mut rng, 20.0, 80.0);
        s.bands.push(Band {
            u_left: u,
            u_right: u + width_band,
            v_top,
            v_bottom,
            delta,
        });
        u += width_band + rng.random_range(8.0..30.0);
    }
    s
}

fn signed(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    let m = rng.random_range(lo..hi);
    if rng.random_bool(0.5) { m } else { -m }
}
