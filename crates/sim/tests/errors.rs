//! Bad scenarios are reported with what is wrong, never a panic.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use cps_sim::{Scenario, SimError, SimOptions, simulate_with};

#[test]
fn unknown_field_names_the_line() {
    let text = cps_sim::scenario::CPS_LAB_TOML.replace("wall_height = 2.8", "wall_hieght = 2.8");
    match Scenario::from_toml_str(&text, Path::new("lab.toml")) {
        Err(SimError::Parse { path, message }) => {
            assert_eq!(path, Path::new("lab.toml"));
            assert!(message.contains("wall_hieght"), "{message}");
            assert!(message.contains("line"), "{message}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn out_of_range_parameters_are_rejected() {
    let mut sc = Scenario::cps_lab().unwrap();
    sc.laser.range_sigma = f64::NAN;
    assert!(
        matches!(sc.validate(), Err(SimError::InvalidParameter { name, .. }) if name == "laser.range_sigma")
    );
    let mut sc = Scenario::cps_lab().unwrap();
    sc.laser.beams = 1;
    assert!(sc.validate().is_err());
    let mut sc = Scenario::cps_lab().unwrap();
    sc.trajectory.waypoints.clear();
    assert!(sc.validate().is_err());
}

#[test]
fn waypoint_in_a_wall_is_rejected() {
    let mut sc = Scenario::cps_lab().unwrap();
    sc.trajectory.waypoints[1] = [8.85, 4.1]; // inside the corridor's south wall
    match simulate_with(&sc, 1, &SimOptions::laser_only()) {
        Err(SimError::BadWaypoint { index, .. }) => assert_eq!(index, 2),
        other => panic!("expected BadWaypoint, got {other:?}"),
    }
}

#[test]
fn missing_file_is_an_io_error() {
    assert!(matches!(
        Scenario::from_file("/nonexistent/scenario.toml"),
        Err(SimError::Io { .. })
    ));
}
