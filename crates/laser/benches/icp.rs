//! Scan-matching speed: point-to-line ICP of consecutive real scans (the first 300 of the
//! MIT CSAIL log), each against the previous one with the odometric increment as the initial
//! guess and prior; and the preparation of a reference scan (normals, bearing order).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use cps_laser::carmen::{CarmenOptions, read_scans};
use cps_laser::{IcpOptions, ReferenceScan, ScanMatcher};
use cps_spmodel::Location;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{Matrix3, Vector2, Vector3};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let log = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/laser/mit-csail-first300.clf.gz"
    );
    let recs = read_scans(log, CarmenOptions::default()).unwrap();
    let opts = IcpOptions::default();
    let pts: Vec<Vec<Vector2<f64>>> = recs
        .iter()
        .map(|r| r.scan.points().unwrap().iter().map(|p| p.pos).collect())
        .collect();
    let refs: Vec<ReferenceScan> = pts
        .iter()
        .map(|p| ReferenceScan::new(p, &opts).unwrap())
        .collect();
    let odo: Vec<Location> = recs
        .iter()
        .map(|r| r.odometry.or(r.x_wr).unwrap_or_else(Location::identity))
        .collect();
    let q = Matrix3::from_diagonal(&Vector3::new(0.05 * 0.05, 0.05 * 0.05, 0.05 * 0.05));
    let mut m = ScanMatcher::new(opts.clone()).unwrap();
    let pairs = pts.len() - 1;
    let mut g = c.benchmark_group("icp_mit_csail");
    g.throughput(Throughput::Elements(pairs as u64));
    g.bench_function("match_299_consecutive_pairs", |b| {
        b.iter(|| {
            let mut ok = 0usize;
            for k in 1..pts.len() {
                let u = odo[k - 1].relative(&odo[k]);
                if m.align(&refs[k - 1], &pts[k], &u, Some(&q)).is_ok() {
                    ok += 1;
                }
            }
            black_box(ok)
        })
    });
    g.bench_function("reference_scan_300", |b| {
        b.iter(|| {
            for p in &pts {
                black_box(ReferenceScan::new(p, &opts).unwrap());
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
