//! Vertical edges of an image file: counts, timing, and an overlay PNG.
//!
//! `cargo run --release -p cps-vision --example edges_image -- <image|rendered|noisy=σ>
//! [out.png] [estimate] [low=<gl/px>] [high=<gl/px>]` (`rendered`: a seeded 640 × 480 indoor
//! scene of the test renderer; `noisy=σ`: the same with sensor noise of σ grey levels).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use cps_vision::edges::{EdgeDetector, EdgeOptions, VerticalReference, to_gray};

#[path = "../tests/edges_render/mod.rs"]
mod edges_render;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).cloned().unwrap_or_else(|| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/images/york_P1020829_indoor.jpg"
        )
        .to_string()
    });
    let gray = if path == "rendered" {
        edges_render::random_scene(1, 640, 480).render()
    } else if let Some(sigma) = path.strip_prefix("noisy=") {
        let mut s = edges_render::random_scene(1, 640, 480);
        s.noise = sigma.parse().unwrap();
        s.render()
    } else {
        let img = image::open(&path).expect("cannot read the image");
        to_gray(&img).unwrap().into_owned()
    };
    let mut opts = EdgeOptions::default();
    for a in &args {
        if let Some(v) = a.strip_prefix("low=") {
            opts.low_threshold = v.parse().unwrap();
        }
        if let Some(v) = a.strip_prefix("high=") {
            opts.high_threshold = v.parse().unwrap();
        }
    }
    if args.iter().any(|a| a == "estimate") {
        opts.vertical = VerticalReference::Estimate;
    }
    let mut det = EdgeDetector::new(opts).unwrap();
    let mut edges = det.detect(&gray, None).unwrap();
    let runs = 200;
    let cpu0 = thread_cpu_ns();
    let t = Instant::now();
    for _ in 0..runs {
        edges = det.detect(&gray, None).unwrap();
    }
    let dt = t.elapsed().as_secs_f64() / f64::from(runs) * 1e3;
    let cpu = (thread_cpu_ns() - cpu0) as f64 / f64::from(runs) * 1e-6;
    let long40 = edges.iter().filter(|e| e.length >= 40.0).count();
    println!(
        "{path}: {}x{}, {} vertical edges ({long40} ≥ 40 px), {dt:.3} ms per image (wall), {cpu:.3} ms (thread CPU)",
        gray.width(),
        gray.height(),
        edges.len()
    );
    for e in edges.iter().take(400) {
        println!(
            "  u {:8.2} ± {:.3}  slope {:+.4}  rows {:6.1}..{:6.1}  len {:6.1}  contrast {:6.1} {:?}",
            e.column,
            e.sigma_column,
            e.line_slope,
            e.top[1],
            e.bottom[1],
            e.length,
            e.contrast,
            e.polarity
        );
    }
    if let Some(out) = args.get(2).filter(|a| a.ends_with(".png")) {
        let mut rgb = image::DynamicImage::ImageLuma8(gray.clone()).to_rgb8();
        for e in &edges {
            let n = e.length.ceil() as usize + 1;
            for k in 0..n {
                let t = k as f64 / (n - 1).max(1) as f64;
                let u = e.pixel_top[0] + t * (e.pixel_bottom[0] - e.pixel_top[0]);
                let v = e.pixel_top[1] + t * (e.pixel_bottom[1] - e.pixel_top[1]);
                let (x, y) = (u.round() as i64, v.round() as i64);
                if x >= 0 && y >= 0 && (x as u32) < rgb.width() && (y as u32) < rgb.height() {
                    let c = match e.polarity {
                        cps_vision::edges::Polarity::DarkToLight => [255, 0, 0],
                        cps_vision::edges::Polarity::LightToDark => [0, 255, 0],
                    };
                    rgb.put_pixel(x as u32, y as u32, image::Rgb(c));
                }
            }
        }
        rgb.save(out).unwrap();
    }
}

/// CPU time of this thread (ns) from `/proc/thread-self/schedstat` (0 where unavailable):
/// on a shared machine the wall clock includes the time other processes hold the core.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}
