//! CPU time (not wall time: the development machine is shared) of the target detectors,
//! from the thread's scheduler statistics. Run with `--profile bench`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::target::{
    ChessboardOptions, ChessboardTarget, RenderOptions, SquareGridOptions, SquareGridTarget,
    detect_chessboard, detect_square_grid, load_gray, render_target,
};
use nalgebra::{Matrix3, Vector3};

/// Nanoseconds this thread has run on a CPU (Linux `/proc/thread-self/schedstat`).
fn cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

fn time<F: FnMut()>(name: &str, n: usize, mut f: F) {
    f();
    let mut cpu = Vec::new();
    let mut wall = Vec::new();
    for _ in 0..5 {
        let (t, w) = (cpu_ns(), std::time::Instant::now());
        for _ in 0..n {
            f();
        }
        cpu.push((cpu_ns() - t) as f64 * 1e-6 / n as f64);
        wall.push(w.elapsed().as_secs_f64() * 1e3 / n as f64);
    }
    cpu.sort_by(f64::total_cmp);
    wall.sort_by(f64::total_cmp);
    println!(
        "{name}: {:.2} ms CPU (median of 5 batches of {n}), fastest batch wall {:.2} ms",
        cpu[2], wall[0]
    );
}

fn main() {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/calibration/opencv-chessboard"
    );
    let t = ChessboardTarget::new(9, 6, 1.0).unwrap();
    let opts = ChessboardOptions::default();
    for n in ["left01", "left02", "left05", "left13"] {
        let img = load_gray(format!("{dir}/{n}.jpg")).unwrap();
        time(&format!("chessboard 9x6 + subpix {n}"), 50, || {
            detect_chessboard(&img, &t, &opts).unwrap();
        });
    }
    let grid = SquareGridTarget::cps_default();
    let (x0, y0, x1, y1) = grid.extent();
    let sensor = SensorConstants::new(640.0, 640.0, 0.01, 0.01, 320.0, 240.0, 1.0).unwrap();
    let tr = Vector3::new(-0.5 * (x0 + x1), -0.5 * (y0 + y1), 700.0);
    let cam = Camera::new(sensor, 8.0, 1e-3, Matrix3::identity(), tr).unwrap();
    let img = render_target(&cam, &grid, 640, 480, &RenderOptions::default());
    time("square grid 7x5", 30, || {
        detect_square_grid(&img, &grid, &SquareGridOptions::default()).unwrap();
    });
}
