//! Reads a CARMEN log (plain or gzip), segments every scan in parallel and prints a summary.
//!
//! `cargo run --release -p cps-laser --example segment_log -- data/laser/mit-csail-first300.clf.gz`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_laser::carmen::{CarmenOptions, read_scans};
use cps_laser::{FeatureKind, SegmentationOptions, segment_scans};

fn main() {
    let path = std::env::args().nth(1).unwrap_or_else(|| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/laser/mit-csail-first300.clf.gz"
        )
        .to_string()
    });
    let records = match read_scans(&path, CarmenOptions::default()) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let scans: Vec<_> = records.iter().map(|r| r.scan.clone()).collect();
    let t = std::time::Instant::now();
    let out = segment_scans(&scans, &SegmentationOptions::default()).expect("valid scans");
    let dt = t.elapsed().as_secs_f64();
    let segs: usize = out.iter().map(|f| f.segments.len()).sum();
    let count = |k: FeatureKind| -> usize {
        out.iter()
            .map(|f| f.features.iter().filter(|p| p.kind == k).count())
            .sum()
    };
    let dropped: usize = out.iter().map(|f| f.dropped).sum();
    let beams: usize = out.iter().map(|f| f.beams).sum();
    println!(
        "{path}: {} scans, {beams} beams ({dropped} invalid dropped)",
        out.len()
    );
    println!(
        "  {segs} segments, {} concave / {} convex corners, {} door frames, in {:.1} ms ({:.0} scans/s)",
        count(FeatureKind::ConcaveCorner),
        count(FeatureKind::ConvexCorner),
        count(FeatureKind::DoorFrame),
        1e3 * dt,
        out.len() as f64 / dt
    );
    if let (Some(r), Some(f)) = (records.first(), out.first()) {
        println!("  first scan (line {}, robot at {:?}):", r.line, r.x_wr);
        for s in &f.segments {
            let (a, b) = s.endpoints();
            println!(
                "    segment {:>3} points  ({:6.2}, {:6.2}) → ({:6.2}, {:6.2})  ρ = {:.3} ± {:.3} m, α = {:7.2}° ± {:.2}°",
                s.num_points(),
                a.x,
                a.y,
                b.x,
                b.y,
                s.line.rho,
                s.line.cov[(0, 0)].sqrt(),
                s.line.alpha.to_degrees(),
                s.line.cov[(1, 1)].sqrt().to_degrees()
            );
        }
    }
}
