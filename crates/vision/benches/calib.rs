//! Benchmark of Tsai calibration: a full non-coplanar calibration (linear stages, basic
//! f/Tz/κ1 refinement, full optimisation of 11 parameters, error report, parameter
//! covariance) on 300 points (Willson's `ncsyn` geometry, 0.05 px noise, seeded), and the
//! basic methods alone.
//!
//! Times are the benchmarking thread's CPU time (`/proc/thread-self/schedstat`), since
//! the development machine is shared and overloaded; `CPS_BENCH_WALL=1` measures wall
//! time instead.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use cps_vision::calib::{
    CalibrationPoints, FullOptions, calibrate_coplanar, calibrate_noncoplanar,
    calibrate_noncoplanar_full,
};
use cps_vision::camera::{Camera, SensorConstants};
use criterion::{Criterion, black_box, criterion_group, criterion_main};
use nalgebra::{Point2, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::time::{Duration, Instant};

fn data(nz: usize) -> CalibrationPoints {
    let mut s = SensorConstants::photometrics_star_i();
    s.cx = 262.0;
    s.cy = 212.0;
    let cam = Camera::from_rpy(
        s,
        70.0,
        -6e-4,
        [30f64.to_radians(), 1f64.to_radians(), 2f64.to_radians()],
        Vector3::new(-100.0, -85.0, 2000.0),
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let noise = Normal::new(0.0, 0.05).unwrap();
    let mut world = Vec::new();
    let mut image = Vec::new();
    for z in 0..nz {
        for x in 0..10 {
            for y in 0..10 {
                let p = Point3::new(
                    10.0 + 20.0 * x as f64,
                    10.0 + 20.0 * y as f64,
                    20.0 * z as f64,
                );
                let q = cam.project(&p).unwrap();
                world.push(p);
                image.push(Point2::new(
                    q.x + noise.sample(&mut rng),
                    q.y + noise.sample(&mut rng),
                ));
            }
        }
    }
    CalibrationPoints::new(world, image).unwrap()
}

/// CPU time of this thread [ns], `None` where unavailable or when wall time is asked for.
fn thread_ns() -> Option<u64> {
    if std::env::var_os("CPS_BENCH_WALL").is_some() {
        return None;
    }
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Runs `f` `iters` times and returns the thread CPU time (or wall time).
fn timed<T>(iters: u64, mut f: impl FnMut() -> T) -> Duration {
    let wall = Instant::now();
    let cpu = thread_ns();
    for _ in 0..iters {
        black_box(f());
    }
    match (cpu, thread_ns()) {
        // schedstat may not advance over a very short batch: fall back to wall time
        (Some(a), Some(b)) if b > a => Duration::from_nanos(b - a),
        _ => wall.elapsed(),
    }
}

fn bench(c: &mut Criterion) {
    let sensor = SensorConstants::photometrics_star_i();
    let ncc = data(3);
    let cc = data(1);
    let opts = FullOptions::default();
    c.bench_function("noncoplanar_full_300", |b| {
        b.iter_custom(|n| {
            timed(n, || {
                calibrate_noncoplanar_full(&sensor, &ncc, &opts).unwrap()
            })
        })
    });
    c.bench_function("noncoplanar_basic_300", |b| {
        b.iter_custom(|n| timed(n, || calibrate_noncoplanar(&sensor, &ncc).unwrap()))
    });
    c.bench_function("coplanar_basic_100", |b| {
        b.iter_custom(|n| timed(n, || calibrate_coplanar(&sensor, &cc).unwrap()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
