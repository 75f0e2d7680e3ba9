//! A small renderer of planar targets seen by a known camera (tests, benchmarks, examples;
//! the simulator may use it too).
//!
//! Every pixel is supersampled `n × n` times (an n-rooks pattern); each sample's ray is back-projected through
//! the camera (with its distortion, [`Camera::back_project`]) and intersected with the
//! target plane z = 0 of the world frame, which is the target frame. The result is blurred
//! by a Gaussian (the lens) and quantised to 8 bits.

use image::{GrayImage, ImageBuffer, Luma};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::PlanarTarget;
use crate::camera::Camera;

/// Options of [`render_target`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RenderOptions {
    /// Samples per pixel side (1–8; default 4).
    pub supersample: usize,
    /// Grey level of dark areas (0–255; default 30).
    pub dark: f32,
    /// Grey level of white areas (default 220).
    pub light: f32,
    /// Grey level off the board (default 120).
    pub background: f32,
    /// σ of the Gaussian blur in pixels; 0 for none (default 0.7).
    pub blur_sigma: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            supersample: 4,
            dark: 30.0,
            light: 220.0,
            background: 120.0,
            blur_sigma: 0.7,
        }
    }
}

/// Renders `target` (in the world frame's z = 0 plane) as seen by `camera`, as a
/// `width × height` grey image. Pixel centres are at integer coordinates.
pub fn render_target(
    camera: &Camera,
    target: &(dyn PlanarTarget + Sync),
    width: u32,
    height: u32,
    opts: &RenderOptions,
) -> GrayImage {
    let n = opts.supersample.clamp(1, 16);
    let o = camera.center_in_world();
    let rt = camera.r.transpose();
    let mut data = vec![0.0f32; width as usize * height as usize];
    data.par_chunks_mut(width.max(1) as usize)
        .enumerate()
        .for_each(|(y, row)| {
            for (x, v) in row.iter_mut().enumerate() {
                let mut acc = 0.0;
                for sy in 0..n {
                    for sx in 0..n {
                        // "n-rooks" pattern: n² distinct x and y offsets, so that edges
                        // parallel to the pixel grid are not quantised to 1/n pixel.
                        let nf = n as f64;
                        let px = x as f64 + (sx as f64 + (sy as f64 + 0.5) / nf) / nf - 0.5;
                        let py = y as f64 + (sy as f64 + (sx as f64 + 0.5) / nf) / nf - 0.5;
                        let d = rt
                            * camera
                                .back_project(&nalgebra::Point2::new(px, py))
                                .into_inner();
                        let level = if d.z.abs() < 1e-12 || -o.z / d.z <= 0.0 {
                            opts.background
                        } else {
                            let t = -o.z / d.z;
                            let p = o + d * t;
                            match target.is_dark(p.x, p.y) {
                                Some(true) => opts.dark,
                                Some(false) => opts.light,
                                None => opts.background,
                            }
                        };
                        acc += level;
                    }
                }
                *v = acc / (n * n) as f32;
            }
        });
    let img: ImageBuffer<Luma<f32>, Vec<f32>> = ImageBuffer::from_raw(width, height, data)
        .unwrap_or_else(|| ImageBuffer::new(width, height));
    let img = if opts.blur_sigma > 0.0 && width > 0 && height > 0 {
        imageproc::filter::gaussian_blur_f32(&img, opts.blur_sigma)
    } else {
        img
    };
    GrayImage::from_fn(width, height, |x, y| {
        Luma([img.get_pixel(x, y)[0].round().clamp(0.0, 255.0) as u8])
    })
}
