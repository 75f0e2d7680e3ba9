//! The cost of recording a run as MCAP (`--mcap`) against the run itself: both experiments
//! on the default CPS-like dataset (lab scenario, seed 1; generation excluded), the laser
//! experiment with its map snapshots, and `write_mcap` of both runs.
//!
//! `cargo bench --bench export_mcap`

#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use cps::experiments::laser_ekf::{self, LaserEkfOptions};
use cps::experiments::monocular_eif::{self, MonocularEifOptions};
use cps::export::MapGrowth;
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("cps-bench-mcap-{}", std::process::id()));
    let scenario = cps_sim::Scenario::cps_lab().expect("scenario");
    let exp = cps_sim::simulate(&scenario, 1).expect("simulation");
    cps_sim::write_dataset(&exp, &dir).expect("dataset");
    let ds = cps_dataset::Dataset::load(&dir).expect("load");
    let rec = dir.join("run.mcap");
    let lopts = LaserEkfOptions::for_dataset(&ds);
    let mopts = MonocularEifOptions::default();
    let mut g = c.benchmark_group("export_mcap");
    g.sample_size(10);
    g.bench_function("both_runs", |b| {
        b.iter(|| {
            let m = monocular_eif::run(&ds, &dir, &mopts).unwrap();
            let l = laser_ekf::run(&ds, &lopts).unwrap();
            (m, l)
        })
    });
    g.bench_function("both_runs_recording_map", |b| {
        b.iter(|| {
            let m = monocular_eif::run(&ds, &dir, &mopts).unwrap();
            let mut growth = MapGrowth::new(ds.steps());
            let l = laser_ekf::run_with_progress(&ds, &lopts, &mut |k, map| growth.record(k, map))
                .unwrap();
            (m, l, growth)
        })
    });
    let m = monocular_eif::run(&ds, &dir, &mopts).unwrap();
    let mut growth = MapGrowth::new(ds.steps());
    let l = laser_ekf::run_with_progress(&ds, &lopts, &mut |k, map| growth.record(k, map)).unwrap();
    g.bench_function("write_mcap_both", |b| {
        b.iter(|| cps::export::mcap::write_mcap(&rec, &ds, Some((&l, &growth)), Some(&m)).unwrap())
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
