//! Segmentation speed: one 361-beam scan of a cluttered room (single-threaded), the scans of
//! the synthetic test set (`cps_laser::testset`: doors, boxes, pillars, spurious returns,
//! mixed pixels, 8 m scanners with no-return arcs), reading the test set back from a CARMEN
//! log, and a whole real log (300 MIT CSAIL scans) sequentially and in parallel with rayon.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

#[path = "../tests/common/mod.rs"]
mod common;

use common::*;
use cps_laser::carmen::{CarmenOptions, read_scans};
use cps_laser::{ScanFeatures, SegmentationOptions, Segmenter, segment_scans};
use cps_spmodel::Location;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn rooms(n: usize) -> Vec<cps_laser::Scan> {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let tpl = sick_template();
    (0..n)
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
        .collect()
}

fn bench(c: &mut Criterion) {
    let scans = rooms(64);
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let mut out = ScanFeatures::default();
    let mut g = c.benchmark_group("room_361_beams");
    g.throughput(Throughput::Elements(scans.len() as u64));
    g.bench_function("segment_64_scans_single_thread", |b| {
        b.iter(|| {
            for s in &scans {
                seg.segment_into(black_box(s), &mut out).unwrap();
            }
        })
    });
    let mut pts = Vec::new();
    g.bench_function("points_only_64_scans", |b| {
        b.iter(|| {
            for s in &scans {
                black_box(s.points_into(&mut pts).unwrap());
            }
        })
    });
    g.finish();

    let ts = cps_laser::testset::generate(101, 256);
    let ts_scans: Vec<_> = ts.iter().map(|t| t.scan.clone()).collect();
    let mut g = c.benchmark_group("testset_seed101_256_scans");
    g.throughput(Throughput::Elements(ts_scans.len() as u64));
    g.bench_function("segment_single_thread", |b| {
        b.iter(|| {
            for s in &ts_scans {
                seg.segment_into(black_box(s), &mut out).unwrap();
            }
        })
    });
    let sick: Vec<&cps_laser::testset::TruthScan> = ts
        .iter()
        .filter(|t| t.scanner == cps_laser::testset::Scanner::Sick)
        .collect();
    let mut text = Vec::new();
    cps_laser::testset::write_carmen(&sick, &mut text).unwrap();
    g.throughput(Throughput::Elements(sick.len() as u64));
    g.bench_function("read_carmen_text_361_beams", |b| {
        b.iter(|| {
            let n = cps_laser::carmen::CarmenReader::new(black_box(&text[..]))
                .lasers()
                .count();
            black_box(n)
        })
    });
    g.finish();

    let log = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/laser/mit-csail-first300.clf.gz"
    );
    let recs = read_scans(log, CarmenOptions::default()).unwrap();
    let mit: Vec<_> = recs.into_iter().map(|r| r.scan).collect();
    let mut g = c.benchmark_group("mit_csail_300_scans");
    g.throughput(Throughput::Elements(mit.len() as u64));
    g.bench_function("sequential", |b| {
        b.iter(|| {
            for s in &mit {
                seg.segment_into(black_box(s), &mut out).unwrap();
            }
        })
    });
    g.bench_function("parallel_rayon", |b| {
        b.iter(|| black_box(segment_scans(&mit, &SegmentationOptions::default()).unwrap()))
    });
    g.bench_function("read_gzip_log", |b| {
        b.iter(|| black_box(read_scans(log, CarmenOptions::default()).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
