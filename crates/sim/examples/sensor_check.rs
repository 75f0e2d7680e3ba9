//! How rich the simulated sensing is: per step, the map's vertical edges in view of the
//! central camera against those `cps_vision::edges` detects (matched within 1.5 px), and
//! the wall segments `cps_laser` extracts from each scan.
//!
//! ```text
//! cargo run --release -p cps-sim --example sensor_check [-- seed]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_laser::{Scan, SegmentationOptions, segment_scans};
use cps_vision::edges::{EdgeOptions, detect_vertical_edges};

fn main() {
    let seed: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1);
    let sc = cps_sim::Scenario::cps_lab().unwrap();
    let exp = cps_sim::simulate_with(
        &sc,
        seed,
        &cps_sim::SimOptions {
            laser: true,
            images: true,
            calibration: false,
        },
    )
    .unwrap();
    let ci = exp
        .cameras
        .iter()
        .position(|c| c.name == "central")
        .unwrap();
    let cam = &exp.cameras[ci];
    let opts = EdgeOptions::default();
    let (mut n_vis, mut n_det, mut n_match, mut se) = (0usize, 0usize, 0usize, 0.0);
    let mut min_match = usize::MAX;
    for (k, row) in exp.images.iter().enumerate() {
        let det = detect_vertical_edges(&row[ci], Some(&cam.model), &opts).unwrap();
        let vis = &exp.visible_edges[k][ci];
        let mut m = 0;
        for v in vis {
            if let Some(d) = det
                .iter()
                .map(|d| d.column - v.undistorted_column)
                .filter(|d| d.abs() < 1.5)
                .min_by(|a, b| a.abs().total_cmp(&b.abs()))
            {
                m += 1;
                se += d * d;
            }
        }
        n_vis += vis.len();
        n_det += det.len();
        n_match += m;
        min_match = min_match.min(m);
    }
    let steps = exp.steps() as f64;
    println!(
        "central camera: {:.1} map edges in view per image, {:.1} detected edges, {:.1} matched \
         (min {min_match}), recall {:.1} %, RMS column error {:.3} px",
        n_vis as f64 / steps,
        n_det as f64 / steps,
        n_match as f64 / steps,
        100.0 * n_match as f64 / n_vis.max(1) as f64,
        (se / n_match.max(1) as f64).sqrt()
    );
    let scans: Vec<Scan> = exp
        .scans
        .iter()
        .map(|s| s.to_laser_scan(&exp.x_rl, sc.laser.range_sigma))
        .collect();
    let feats = segment_scans(&scans, &SegmentationOptions::default()).unwrap();
    let segs: Vec<usize> = feats.iter().map(|f| f.segments.len()).collect();
    let long: Vec<usize> = feats
        .iter()
        .map(|f| {
            f.segments
                .iter()
                .filter(|s| s.segment.end - s.segment.start > 0.5)
                .count()
        })
        .collect();
    println!(
        "laser: {:.1} segments per scan (min {}), {:.1} longer than 0.5 m (min {})",
        segs.iter().sum::<usize>() as f64 / steps,
        segs.iter().min().unwrap(),
        long.iter().sum::<usize>() as f64 / steps,
        long.iter().min().unwrap()
    );
}
