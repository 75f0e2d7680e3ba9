//! SPmap update and prediction cost versus map size (n = 100, 200, 400, 800 features).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use cps_filters::{ObservedEntity, PairingObs, SpMap};
use cps_spmodel::{EntityKind, Location};
use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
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

/// CPU time of the benchmarking thread (`/proc/thread-self/schedstat`, ns on the CPU), so
/// that figures taken on the shared, overloaded development machine do not count the time
/// other processes held the cores. Falls back to wall-clock time where it is unavailable.
/// `CPS_BENCH_WALL=1` selects wall-clock time.
pub struct CpuTime {
    wall: bool,
    t0: std::time::Instant,
}

impl CpuTime {
    fn new() -> Self {
        let wall = std::env::var_os("CPS_BENCH_WALL").is_some() || Self::thread_ns().is_none();
        Self {
            wall,
            t0: std::time::Instant::now(),
        }
    }

    fn thread_ns() -> Option<u64> {
        let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
        s.split_whitespace().next()?.parse().ok()
    }

    fn now(&self) -> u64 {
        if self.wall {
            self.t0.elapsed().as_nanos() as u64
        } else {
            Self::thread_ns().unwrap_or(0)
        }
    }
}

impl Measurement for CpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        self.now()
    }
    fn end(&self, i: u64) -> u64 {
        self.now().saturating_sub(i)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &NsFormatter
    }
}

/// Formats nanoseconds like criterion's wall-clock formatter.
pub struct NsFormatter;

impl ValueFormatter for NsFormatter {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (f, unit) = if typical < 1e3 {
            (1.0, "ns")
        } else if typical < 1e6 {
            (1e-3, "µs")
        } else if typical < 1e9 {
            (1e-6, "ms")
        } else {
            (1e-9, "s")
        };
        values.iter_mut().for_each(|v| *v *= f);
        unit
    }
    fn scale_throughputs(
        &self,
        _typical: f64,
        _t: &Throughput,
        values: &mut [f64],
    ) -> &'static str {
        values.iter_mut().for_each(|v| *v = 1e9 / *v);
        "elem/s"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

fn bench(c: &mut Criterion<CpuTime>) {
    let mut group = c.benchmark_group("spmap");
    group.sample_size(20);
    group.sampling_mode(criterion::SamplingMode::Flat);
    for n in [100usize, 200, 400, 800] {
        let map = build_map(n, 1);
        let one = vec![reobserve(&map, n / 2)];
        let ten: Vec<_> = (0..10).map(|k| reobserve(&map, (k * n) / 10 + 1)).collect();
        // The same pairings are applied again and again to one copy of the map (the cost
        // does not depend on the values; cloning a 20 MB covariance per iteration would
        // dominate the measurement).
        let mut m1 = map.clone();
        group.bench_with_input(BenchmarkId::new("update_1_pairing", n), &n, |b, _| {
            b.iter(|| m1.update(&one).unwrap())
        });
        let mut m10 = map.clone();
        group.bench_with_input(BenchmarkId::new("update_10_pairings", n), &n, |b, _| {
            b.iter(|| m10.update(&ten).unwrap())
        });
        // Reference: one read-modify-write pass over a matrix the size of the covariance,
        // the floor of any O(n²) update (it shows the memory hierarchy's own cliff).
        let mut p = map.covariance().clone();
        group.bench_with_input(
            BenchmarkId::new("one_pass_over_covariance", n),
            &n,
            |b, _| b.iter(|| p.as_mut_slice().iter_mut().for_each(|x| *x = -*x)),
        );
        let mut pm = map.clone();
        group.bench_with_input(BenchmarkId::new("predict", n), &n, |b, _| {
            b.iter(|| pm.predict(Location::new(0.1, 0.0, 0.01), q()).unwrap())
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().with_measurement(CpuTime::new());
    targets = bench
}
criterion_main!(benches);
