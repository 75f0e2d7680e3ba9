//! SPmap update and prediction cost versus map size (n = 100, 200, 400, 800 features).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use cps_filters::{ObservedEntity, PairingObs, SpMap};
use cps_spmodel::{EntityKind, Location};
use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn q() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-5))
}

/// A map of `n` features (alternating points and edges) built by driving and adding them
/// in batches, so that all blocks of the covariance are correlated.
pub fn build_map(n: usize, seed: u64) -> SpMap {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut map = SpMap::new(Location::identity(), Matrix3::zeros()).unwrap();
    let c = DMatrix::identity(2, 2) * 1e-4;
    let mut added = 0;
    while added < n {
        map.predict(Location::new(0.2, 0.0, 0.05), q()).unwrap();
        let batch: Vec<_> = (0..(n - added).min(20))
            .map(|k| {
                let kind = if (added + k) % 2 == 0 {
                    EntityKind::Point
                } else {
                    EntityKind::Edge
                };
                let x_re = Location::new(
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-3.0..3.0),
                );
                ObservedEntity::new(x_re, kind, c.clone(), None).unwrap()
            })
            .collect();
        added += batch.len();
        map.add_features(&batch).unwrap();
        // Re-observe two old features so that the map blocks correlate too.
        let obs: Vec<_> = (0..2)
            .map(|k| reobserve(&map, (added * 7 + k * 13) % added))
            .collect();
        map.update(&obs).unwrap();
    }
    map
}

/// An observation of feature `i` consistent with the current estimate.
pub fn reobserve(map: &SpMap, i: usize) -> PairingObs {
    let f = map.feature(i).unwrap();
    let x_re = map.robot().relative(&f.loc);
    PairingObs {
        feature: i,
        observed: ObservedEntity::new(x_re, f.kind, DMatrix::identity(2, 2) * 1e-4, None).unwrap(),
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("spmap");
    group.sample_size(20);
    for n in [100usize, 200, 400, 800] {
        let map = build_map(n, 1);
        let one = vec![reobserve(&map, n / 2)];
        let ten: Vec<_> = (0..10).map(|k| reobserve(&map, (k * n) / 10 + 1)).collect();
        group.bench_with_input(BenchmarkId::new("update_1_pairing", n), &n, |b, _| {
            b.iter_batched(
                || map.clone(),
                |mut m| {
                    m.update(&one).unwrap();
                    m
                },
                BatchSize::LargeInput,
            )
        });
        group.bench_with_input(BenchmarkId::new("update_10_pairings", n), &n, |b, _| {
            b.iter_batched(
                || map.clone(),
                |mut m| {
                    m.update(&ten).unwrap();
                    m
                },
                BatchSize::LargeInput,
            )
        });
        let mut pm = map.clone();
        group.bench_with_input(BenchmarkId::new("predict", n), &n, |b, _| {
            b.iter(|| pm.predict(Location::new(0.1, 0.0, 0.01), q()).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
