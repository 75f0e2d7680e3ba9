//! Benchmark of Tsai calibration: a full non-coplanar calibration (linear stages, basic
//! f/Tz/κ1 refinement, full optimisation of 11 parameters, error report, parameter
//! covariance) on 300 points (Willson's `ncsyn` geometry, 0.05 px noise, seeded), and the
//! basic methods alone; and the multi-view planar calibration of OpenCV's 13 chessboard
//! views of 54 corners (the detector's golden corners) with the Schur-complement solver and
//! with the dense one it replaced, plus synthetic sets of 5–40 views (cost against views).
//!
//! Times are the benchmarking thread's CPU time (`/proc/thread-self/schedstat`), since
//! the development machine is shared and overloaded; `CPS_BENCH_WALL=1` measures wall
//! time instead.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use cps_vision::calib::{
    CalibrationPoints, FullOptions, MultiViewOptions, MultiViewSolver, calibrate_coplanar,
    calibrate_noncoplanar, calibrate_noncoplanar_full, calibrate_planar_views,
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

fn board() -> Vec<Point3<f64>> {
    (0..6)
        .flat_map(|r| (0..9).map(move |c| Point3::new(25.0 * c as f64, 25.0 * r as f64, 0.0)))
        .collect()
}

fn opencv_views() -> Vec<CalibrationPoints> {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/calibration/opencv-chessboard/corners.golden.json"
    ))
    .unwrap();
    let corners: Vec<Vec<[f64; 2]>> = serde_json::from_str(&text).unwrap();
    corners
        .iter()
        .map(|v| {
            let image = v.iter().map(|p| Point2::new(p[0], p[1])).collect();
            CalibrationPoints::new(board(), image).unwrap()
        })
        .collect()
}

/// `n` synthetic views of the 9 × 6 board (poses cycling through tilts of 15–35°),
/// 0.1 px noise.
fn synthetic_views(n: usize) -> Vec<CalibrationPoints> {
    let sensor = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 330.0, 235.0, 1.0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    let noise = Normal::new(0.0, 0.1).unwrap();
    (0..n)
        .map(|k| {
            let a = k as f64 * 2.399;
            let rpy = [0.45 * a.cos(), 0.45 * a.sin(), 0.2 * (1.7 * a).sin()];
            let t = Vector3::new(-100.0 + 10.0 * a.sin(), -60.0, 430.0 + 30.0 * a.cos());
            let cam = Camera::from_rpy(sensor, 3.2, 4e-3, rpy, t).unwrap();
            let image = board()
                .iter()
                .map(|p| {
                    let q = cam.project(p).unwrap();
                    Point2::new(q.x + noise.sample(&mut rng), q.y + noise.sample(&mut rng))
                })
                .collect();
            CalibrationPoints::new(board(), image).unwrap()
        })
        .collect()
}

fn bench_multi_view(c: &mut Criterion) {
    let sensor = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 320.0, 240.0, 1.0).unwrap();
    let views = opencv_views();
    for (name, solver) in [
        ("multiview_opencv_13x54_schur", MultiViewSolver::Schur),
        ("multiview_opencv_13x54_dense", MultiViewSolver::Dense),
    ] {
        let opts = MultiViewOptions {
            solver,
            ..MultiViewOptions::default()
        };
        c.bench_function(name, |b| {
            b.iter_custom(|n| {
                timed(n, || {
                    calibrate_planar_views(&sensor, &views, &opts).unwrap()
                })
            })
        });
    }
    let opts = MultiViewOptions::default();
    for n in [5usize, 10, 20, 40] {
        let views = synthetic_views(n);
        c.bench_function(&format!("multiview_synthetic_{n}x54_schur"), |b| {
            b.iter_custom(|k| {
                timed(k, || {
                    calibrate_planar_views(&sensor, &views, &opts).unwrap()
                })
            })
        });
    }
}

criterion_group!(benches, bench, bench_multi_view);
criterion_main!(benches);
