//! Segments the synthetic cluttered rooms of the benchmark many times and prints the
//! throughput (wall clock, single thread). Run under `perf stat -e task-clock` on a loaded
//! machine to see the CPU time instead.
//!
//! `cargo run --release -p cps-laser --example throughput -- [repetitions]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/common/mod.rs"]
mod common;

use common::*;
use cps_laser::{ScanFeatures, SegmentationOptions, Segmenter};
use cps_spmodel::Location;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200);
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let tpl = sick_template();
    let scans: Vec<_> = (0..64)
        .map(|_| {
            let (w, h) = (rng.random_range(4.0..8.0), rng.random_range(3.0..6.0));
            let robot = v(
                rng.random_range(1.0..w - 1.0),
                rng.random_range(1.0..h - 1.0),
            );
            let room = make_room(&mut rng, RoomSpec::cluttered(), &robot, w, h);
            let x_wr = Location::new(robot.x, robot.y, rng.random_range(-3.1..3.1));
            noisy_scan(&mut rng, &room.world, &x_wr, &tpl, 3).0
        })
        .collect();
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let mut out = ScanFeatures::default();
    let t = std::time::Instant::now();
    let mut nseg = 0usize;
    for _ in 0..reps {
        for s in &scans {
            seg.segment_into(s, &mut out).unwrap();
            nseg += out.segments.len();
        }
    }
    let n = reps * scans.len();
    let dt = t.elapsed().as_secs_f64();
    println!(
        "{n} scans of 361 beams in {dt:.3} s wall: {:.0} scans/s, {:.1} µs/scan, {:.1} segments/scan",
        n as f64 / dt,
        1e6 * dt / n as f64,
        nseg as f64 / n as f64
    );
}
