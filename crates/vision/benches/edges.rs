//! Vertical-edge detection speed: one 640 × 480 image single-threaded (rendered indoor
//! scenes — clean, and with heavy sensor noise of σ = 4 and 6 grey levels — and the real
//! images of `data/images`), and a trinocular set of three in parallel (rayon).
//!
//! `cargo bench -p cps-vision --bench edges -- --warm-up-time 1 --measurement-time 3`
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

#[path = "../tests/edges_render/mod.rs"]
mod edges_render;

use cps_vision::edges::{EdgeDetector, EdgeOptions, to_gray};
use criterion::{Criterion, criterion_group, criterion_main};
use rayon::prelude::*;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let scene = edges_render::random_scene(1, 640, 480);
    let img = scene.render();
    let york = {
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/images/york_P1020829_indoor.jpg"
        );
        to_gray(&image::open(p).unwrap()).unwrap().into_owned()
    };
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    c.bench_function("edges/rendered_640x480", |b| {
        b.iter(|| det.detect(black_box(&img), None).unwrap())
    });
    c.bench_function("edges/york_640x480", |b| {
        b.iter(|| det.detect(black_box(&york), None).unwrap())
    });
    for sigma in [4.0, 6.0] {
        let mut noisy = edges_render::random_scene(1, 640, 480);
        noisy.noise = sigma;
        let img = noisy.render();
        c.bench_function(&format!("edges/noisy_sigma{sigma}_640x480"), |b| {
            b.iter(|| det.detect(black_box(&img), None).unwrap())
        });
    }
    let facades = {
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/images/deeplsd_example_facades.jpg"
        );
        to_gray(&image::open(p).unwrap()).unwrap().into_owned()
    };
    c.bench_function("edges/facades_640x480", |b| {
        b.iter(|| det.detect(black_box(&facades), None).unwrap())
    });
    let hypersim = {
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/images/hypersim_ai_001_001_indoor.jpg"
        );
        to_gray(&image::open(p).unwrap()).unwrap().into_owned()
    };
    let mut auto = EdgeDetector::new(EdgeOptions {
        vertical: cps_vision::edges::VerticalReference::Estimate,
        ..EdgeOptions::default()
    })
    .unwrap();
    c.bench_function("edges/hypersim_1024x768_auto_vertical", |b| {
        b.iter(|| auto.detect(black_box(&hypersim), None).unwrap())
    });
    let set: Vec<_> = (10..13)
        .map(|s| edges_render::random_scene(s, 640, 480).render())
        .collect();
    let mut dets: Vec<EdgeDetector> = (0..3)
        .map(|_| EdgeDetector::new(EdgeOptions::default()).unwrap())
        .collect();
    c.bench_function("edges/trinocular_3x640x480_rayon", |b| {
        b.iter(|| {
            dets.par_iter_mut()
                .zip(set.par_iter())
                .map(|(d, im)| d.detect(im, None).unwrap().len())
                .sum::<usize>()
        })
    });
    c.bench_function("edges/trinocular_3x640x480_sequential", |b| {
        b.iter(|| {
            dets.iter_mut()
                .zip(set.iter())
                .map(|(d, im)| d.detect(im, None).unwrap().len())
                .sum::<usize>()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
