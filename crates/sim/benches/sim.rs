//! Cost of the simulator's parts: one scan, one image, the lab's trajectory and scans, the
//! large floor's trajectory and scans.
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let lab = cps_sim::Scenario::cps_lab().unwrap();
    let floor = cps_sim::Scenario::building_floor().unwrap();
    let one_step = {
        let mut s = lab.clone();
        s.trajectory.waypoints.truncate(1);
        s.trajectory.step_length = 10.0; // a single step
        s.calibration.enabled = false;
        s
    };
    let images_only = cps_sim::SimOptions {
        laser: false,
        images: true,
        calibration: false,
    };
    c.bench_function("lab: 2 steps x 3 images 512x512", |b| {
        b.iter(|| cps_sim::simulate_with(&one_step, 1, &images_only).unwrap())
    });
    c.bench_function("lab: trajectory + 82 scans", |b| {
        b.iter(|| cps_sim::simulate_laser_only(&lab, 1).unwrap())
    });
    c.bench_function("floor: trajectory + 532 scans", |b| {
        b.iter(|| cps_sim::simulate_laser_only(&floor, 1).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
