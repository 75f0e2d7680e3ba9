#![doc = include_str!("../README.md")]

pub mod calib;
pub mod camera;
pub mod error;
pub mod experiment;
pub mod laser;
pub mod output;
pub mod render;
mod rng;
pub mod scenario;
pub mod svg;
pub mod trajectory;
pub mod world;

pub use error::{Result, SimError};
pub use experiment::{
    Experiment, MapEdge, MapWall, MeasuredMap, SimOptions, VisibleEdge, simulate, simulate_cameras,
    simulate_laser_only, simulate_with,
};
pub use output::{dataset_digest, to_dataset, write_dataset};
pub use scenario::Scenario;
pub use svg::{SvgOptions, map_svg};
