//! Generates a dataset from a scenario and writes the map picture next to it.
//!
//! ```text
//! cargo run --release -p cps-sim --example generate -- [scenario.toml] [out_dir] [seed]
//! ```
//! Defaults: the embedded `cps-lab` scenario, `target/cps-lab-dataset`, seed 1.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scenario = match args.first() {
        Some(p) if p != "-" => cps_sim::Scenario::from_file(p).unwrap(),
        _ => cps_sim::Scenario::cps_lab().unwrap(),
    };
    let out = args
        .get(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(format!("target/{}-dataset", scenario.name)));
    let seed: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(1);
    let t0 = Instant::now();
    let exp = cps_sim::simulate(&scenario, seed).unwrap();
    let t1 = Instant::now();
    cps_sim::write_dataset(&exp, &out).unwrap();
    let t2 = Instant::now();
    let svg = cps_sim::map_svg(&exp, &cps_sim::SvgOptions::default());
    std::fs::write(out.join("map.svg"), svg).unwrap();
    let (corners, doors) = exp.world.edge_counts();
    println!(
        "{}: {} steps, {} walls, {} corners, {} door frames, {} images, {} calibration images",
        scenario.name,
        exp.steps(),
        exp.world.walls.len(),
        corners,
        doors,
        exp.images.iter().map(Vec::len).sum::<usize>(),
        exp.calibration.len()
    );
    println!(
        "simulate {:.2} s, write {:.2} s, digest {}",
        (t1 - t0).as_secs_f64(),
        (t2 - t1).as_secs_f64(),
        cps_sim::dataset_digest(&out).unwrap()
    );
    println!("written to {}", out.display());
}
