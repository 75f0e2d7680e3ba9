//! Writes the map-and-trajectories pictures of the shipped scenarios (SVG) into a folder.
//!
//! ```text
//! cargo run --release -p cps-sim --example figures -- docs
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

fn main() {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "docs".into()));
    for (sc, file) in [
        (
            cps_sim::Scenario::cps_lab().unwrap(),
            "simulator-cps-lab.svg",
        ),
        (
            cps_sim::Scenario::building_floor().unwrap(),
            "simulator-building-floor.svg",
        ),
    ] {
        let exp = cps_sim::simulate_laser_only(&sc, 1).unwrap();
        let scale = if sc.name == "cps-lab" { 50.0 } else { 16.0 };
        let svg = cps_sim::map_svg(
            &exp,
            &cps_sim::SvgOptions {
                scale,
                ..Default::default()
            },
        );
        std::fs::write(dir.join(file), svg).unwrap();
        let last = exp.trajectory.steps.last().unwrap();
        println!(
            "{file}: {} steps, {} vertical edges, final odometry error {:.2} m / {:.1}°",
            exp.steps(),
            exp.world.edges.len(),
            (last.odometry.translation() - last.truth.translation()).norm(),
            cps_spmodel::normalize_angle(last.odometry.phi - last.truth.phi).to_degrees()
        );
    }
}
