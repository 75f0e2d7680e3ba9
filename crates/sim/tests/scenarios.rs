//! The shipped scenarios build, have the structure the issue asks for, and simulate.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_sim::{Scenario, SimOptions, simulate_with, world::World};

#[test]
fn lab_has_the_required_structure() {
    let sc = Scenario::cps_lab().unwrap();
    let w = World::build(&sc.world).unwrap();
    let (corners, doors) = w.edge_counts();
    let n = corners + doors;
    assert!((40..=80).contains(&n), "{n} vertical edges");
    assert!(doors >= 12, "{doors} door frames");
    let b = w.bounds;
    assert!(
        (b[2] - b[0] - 15.0).abs() < 1.0 && (b[3] - b[1] - 10.0).abs() < 1.0,
        "{b:?}"
    );
    let exp = simulate_with(&sc, 1, &SimOptions::laser_only()).unwrap();
    assert!((50..=100).contains(&exp.steps()), "{} steps", exp.steps());
    println!(
        "lab: {corners} corners, {doors} door frames, {} walls, {} steps",
        w.walls.len(),
        exp.steps()
    );
}

#[test]
fn building_floor_is_large() {
    let sc = Scenario::building_floor().unwrap();
    assert!(sc.cameras.is_none());
    let w = World::build(&sc.world).unwrap();
    let n = w.edges.len();
    assert!(n >= 400, "{n} vertical edges");
    let b = w.bounds;
    assert!(b[2] - b[0] >= 38.0 && b[3] - b[1] >= 38.0, "{b:?}");
    let exp = simulate_with(&sc, 1, &SimOptions::laser_only()).unwrap();
    assert!(exp.steps() >= 500, "{} steps", exp.steps());
    println!(
        "floor: {n} edges, {} walls, {} steps",
        w.walls.len(),
        exp.steps()
    );
}
