//! Chessboard detection with sub-pixel refinement on a 640 × 480 image (OpenCV's left01),
//! and the square-grid detector on a rendered 640 × 480 image.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::target::{
    ChessboardOptions, ChessboardTarget, RenderOptions, SquareGridOptions, SquareGridTarget,
    detect_chessboard, detect_square_grid, load_gray, render_target,
};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix3, Vector3};

const DIR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../data/calibration/opencv-chessboard"
);

fn bench(c: &mut Criterion) {
    let target = ChessboardTarget::new(9, 6, 1.0).unwrap();
    let opts = ChessboardOptions::default();
    for name in ["left01", "left02"] {
        let img = load_gray(format!("{DIR}/{name}.jpg")).unwrap();
        c.bench_function(&format!("chessboard 9x6 + subpix, 640x480 ({name})"), |b| {
            b.iter(|| detect_chessboard(&img, &target, &opts).unwrap())
        });
    }
    let grid = SquareGridTarget::cps_default();
    let (x0, y0, x1, y1) = grid.extent();
    let sensor = SensorConstants::new(640.0, 640.0, 0.01, 0.01, 320.0, 240.0, 1.0).unwrap();
    let t = Vector3::new(-0.5 * (x0 + x1), -0.5 * (y0 + y1), 700.0);
    let cam = Camera::new(sensor, 8.0, 1e-3, Matrix3::identity(), t).unwrap();
    let img = render_target(&cam, &grid, 640, 480, &RenderOptions::default());
    let gopts = SquareGridOptions::default();
    c.bench_function("square grid 7x5 + sub-pixel sides, 640x480", |b| {
        b.iter(|| detect_square_grid(&img, &grid, &gopts).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
