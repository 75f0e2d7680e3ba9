//! The whole `run-all` on the default CPS-like dataset (dataset generation excluded), and
//! each experiment alone (per-step cost = time / steps).
//!
//! `cargo bench --bench run_all`

#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use cps::experiments::laser_ekf::{self, LaserEkfOptions};
use cps::experiments::monocular_eif::{self, MonocularEifOptions};
use cps::report::{LaserReport, MonocularReport, Report, write_report};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("cps-bench-{}", std::process::id()));
    let scenario = cps_sim::Scenario::cps_lab().expect("scenario");
    let exp = cps_sim::simulate(&scenario, 1).expect("simulation");
    cps_sim::write_dataset(&exp, &dir).expect("dataset");
    let ds = cps_dataset::Dataset::load(&dir).expect("load");
    let out = dir.join("out");
    println!("dataset: {} steps", ds.steps());
    let mut g = c.benchmark_group("run_all");
    g.sample_size(10);
    g.bench_function("monocular_eif", |b| {
        b.iter(|| monocular_eif::run(&ds, &dir, &MonocularEifOptions::default()).unwrap())
    });
    g.bench_function("laser_ekf", |b| {
        b.iter(|| laser_ekf::run(&ds, &LaserEkfOptions::default()).unwrap())
    });
    g.bench_function("both_with_report", |b| {
        b.iter(|| {
            let m = monocular_eif::run(&ds, &dir, &MonocularEifOptions::default()).unwrap();
            let l = laser_ekf::run(&ds, &LaserEkfOptions::default()).unwrap();
            let report = Report {
                version: String::new(),
                dataset: ds.manifest.name.clone(),
                steps: ds.steps(),
                monocular: Some(MonocularReport::new(m, 0.0)),
                laser: Some(LaserReport::new(l, &ds, 0.0)),
                comparison: Vec::new(),
            };
            write_report(&out, &ds, &report).unwrap();
        })
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
