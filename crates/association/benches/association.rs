//! Benchmarks of individual compatibility and JCBB on seeded SLAM scenes (robot
//! 0.3 m / 5°, dense correlated map covariance; see `common/scene.rs`). Each benchmark
//! cycles through 16 scenes, so a figure is a mean over scenes; `examples/jcbb_study.rs`
//! gives medians and worst cases over hundreds of scenes.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

#[path = "common/scene.rs"]
mod scene;

use std::hint::black_box;

use cps_association::{
    ChiSquareGate, CompatibilityMatrix, JcbbOptions, jcbb, jcbb_relinearized, nearest_neighbour,
};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn scenes(n_obs: usize, n_feat: usize, clutter: usize, count: usize) -> Vec<scene::Scene> {
    let mut rng =
        ChaCha8Rng::seed_from_u64(2026 + n_obs as u64 * 1000 + n_feat as u64 + clutter as u64);
    let mut spec = scene::SceneSpec::new(n_obs, n_feat);
    spec.num_clutter = clutter;
    (0..count)
        .map(|_| scene::generate(&spec, &mut rng))
        .collect()
}

fn bench(c: &mut Criterion) {
    let gate = ChiSquareGate::default();
    let opts = JcbbOptions::default();
    for (n_obs, n_feat, clutter) in [(20, 50, 0), (20, 50, 5), (30, 200, 0), (30, 200, 8)] {
        let sc = scenes(n_obs, n_feat, clutter, 16);
        let name = format!(
            "{n_obs}x{n_feat}{}",
            if clutter > 0 {
                format!("+{clutter}clutter")
            } else {
                String::new()
            }
        );
        let mut k = 0;
        c.bench_function(&format!("compat+jcbb/{name}"), |b| {
            b.iter(|| {
                let s = &sc[k % sc.len()];
                k += 1;
                let compat = CompatibilityMatrix::compute(&s.model, &s.p, &gate).unwrap();
                black_box(jcbb(&compat, &s.p, &gate, &opts).unwrap())
            })
        });
        let mut k = 0;
        c.bench_function(&format!("jcbb_relinearized/{name}"), |b| {
            b.iter(|| {
                let s = &sc[k % sc.len()];
                k += 1;
                black_box(jcbb_relinearized(&s.model, &s.p, &gate, &opts, 1).unwrap())
            })
        });
        let compats: Vec<_> = sc
            .iter()
            .map(|s| CompatibilityMatrix::compute(&s.model, &s.p, &gate).unwrap())
            .collect();
        let mut k = 0;
        c.bench_function(&format!("jcbb/{name}"), |b| {
            b.iter(|| {
                let i = k % sc.len();
                k += 1;
                black_box(jcbb(&compats[i], &sc[i].p, &gate, &opts).unwrap())
            })
        });
        let mut k = 0;
        c.bench_function(&format!("nearest_neighbour/{name}"), |b| {
            b.iter(|| {
                let i = k % sc.len();
                k += 1;
                black_box(nearest_neighbour(&compats[i], &sc[i].p, &gate).unwrap())
            })
        });
    }
    let sc = scenes(30, 1000, 0, 4);
    let mut k = 0;
    c.bench_function("individual_compatibility/30x1000", |b| {
        b.iter(|| {
            let s = &sc[k % sc.len()];
            k += 1;
            black_box(CompatibilityMatrix::compute(&s.model, &s.p, &gate).unwrap())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
