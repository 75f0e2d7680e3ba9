//! The simulated experiment in memory ([`Experiment`]) and how it is made ([`simulate`]).

use image::GrayImage;
use nalgebra::{Vector2, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use cps_spmodel::Location;

use crate::calib::{CalibrationShot, calibration_shots};
use crate::camera::SimCamera;
use crate::error::Result;
use crate::laser::{SimScan, simulate_scan};
use crate::render::{RayTables, Shader, render_image};
use crate::rng::{Stream, gauss, rng_for};
use crate::scenario::{Scenario, Surface};
use crate::trajectory::{self, Trajectory};
use crate::world::{CornerShape, EdgeKind, World};

/// What to simulate. The scenario's own `enabled` switches still apply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SimOptions {
    /// Laser scans at every step.
    pub laser: bool,
    /// Camera images at every step (the expensive part).
    pub images: bool,
    /// Calibration images.
    pub calibration: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            laser: true,
            images: true,
            calibration: true,
        }
    }
}

impl SimOptions {
    /// Laser and trajectory only: the fast path for tests (well under a second for the lab).
    pub fn laser_only() -> Self {
        Self {
            laser: true,
            images: false,
            calibration: false,
        }
    }
}

/// A vertical edge of the a priori map: its theodolite measurement and the truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapEdge {
    /// Identifier (index in the world's edges).
    pub id: usize,
    /// Corner or door frame.
    pub kind: EdgeKind,
    /// Concave, convex or flat.
    pub shape: CornerShape,
    /// Measured position (m): truth plus N(0, σ² I).
    pub measured: Vector2<f64>,
    /// True position (m).
    pub truth: Vector2<f64>,
    /// σ of each measured coordinate (m).
    pub sigma: f64,
}

/// A wall of the a priori map, between two measured vertical edges ("the location of
/// vertical walls was calculated using this information", Castellanos et al. 1999, §2.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapWall {
    /// Identifier (index in the world's walls).
    pub id: usize,
    /// Vertical edge at the start.
    pub start_edge: usize,
    /// Vertical edge at the end.
    pub end_edge: usize,
    /// Measured start (m).
    pub start: Vector2<f64>,
    /// Measured end (m).
    pub end: Vector2<f64>,
    /// Material.
    pub surface: Surface,
}

/// The measured a priori map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasuredMap {
    /// Vertical edges.
    pub edges: Vec<MapEdge>,
    /// Walls.
    pub walls: Vec<MapWall>,
}

/// A vertical edge in view of a camera (ground truth for tests and evaluation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VisibleEdge {
    /// Map edge id.
    pub edge: usize,
    /// Image point (pixels, distorted) of the edge at the camera's height.
    pub pixel: [f64; 2],
    /// Undistorted column (pixels) — where an edge detector working on undistorted
    /// coordinates finds it.
    pub undistorted_column: f64,
    /// Horizontal distance from the camera (m).
    pub range: f64,
}

/// Everything the simulator produced, in memory.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// The scenario.
    pub scenario: Scenario,
    /// The seed.
    pub seed: u64,
    /// The true world.
    pub world: World,
    /// The measured a priori map.
    pub map: MeasuredMap,
    /// Nominal, true and odometric locations.
    pub trajectory: Trajectory,
    /// Laser location in the robot frame `x_rl`.
    pub x_rl: Location,
    /// Scans, one per step (empty when the laser is off).
    pub scans: Vec<SimScan>,
    /// The cameras (empty for a laser-only scenario).
    pub cameras: Vec<SimCamera>,
    /// Images `[step][camera]` (empty when images are off).
    pub images: Vec<Vec<GrayImage>>,
    /// Vertical edges in view `[step][camera]` (filled whenever there are cameras).
    pub visible_edges: Vec<Vec<Vec<VisibleEdge>>>,
    /// Calibration images.
    pub calibration: Vec<CalibrationShot>,
}

impl Experiment {
    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.trajectory.steps.len()
    }

    /// SHA-256 (hex) of everything simulated: trajectory, map, scans, images and calibration
    /// images, as raw little-endian numbers and pixel bytes. Same scenario and seed → same
    /// digest, whatever the thread count.
    pub fn digest(&self) -> String {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        let mut f = |v: f64| h.update(v.to_le_bytes());
        for s in &self.trajectory.steps {
            for l in [s.nominal, s.truth, s.odometry] {
                f(l.x);
                f(l.y);
                f(l.phi);
            }
        }
        for e in &self.map.edges {
            f(e.measured.x);
            f(e.measured.y);
        }
        for s in &self.scans {
            for &r in &s.ranges {
                f(r);
            }
        }
        for row in &self.images {
            for img in row {
                h.update(img.as_raw());
            }
        }
        for c in &self.calibration {
            h.update(c.image.as_raw());
        }
        format!("{:x}", h.finalize())
    }
}

/// Simulates the scenario with everything on.
///
/// # Errors
/// As [`simulate_with`].
///
/// # Example
/// ```
/// let scenario = cps_sim::Scenario::cps_lab().unwrap();
/// let exp = cps_sim::simulate_with(&scenario, 7, &cps_sim::SimOptions::laser_only()).unwrap();
/// assert!(exp.steps() >= 50 && exp.scans.len() == exp.steps());
/// ```
pub fn simulate(scenario: &Scenario, seed: u64) -> Result<Experiment> {
    simulate_with(scenario, seed, &SimOptions::default())
}

/// Simulates only the laser and the trajectory (no images, no calibration images).
///
/// # Errors
/// As [`simulate_with`].
pub fn simulate_laser_only(scenario: &Scenario, seed: u64) -> Result<Experiment> {
    simulate_with(scenario, seed, &SimOptions::laser_only())
}

/// Simulates the scenario: builds the world, measures the map, makes the trajectory, and
/// takes the scans and images the options ask for. Work is spread over rayon's threads;
/// each scan and image draws from its own seeded stream, so the result is the same for any
/// thread count.
///
/// # Errors
/// [`crate::SimError`] for an invalid scenario (bad rectangle, waypoint too close to a wall,
/// camera parameters the model rejects).
pub fn simulate_with(scenario: &Scenario, seed: u64, options: &SimOptions) -> Result<Experiment> {
    simulate_cameras(scenario, seed, options, None)
}

/// [`simulate_with`], rendering the step images of only the cameras `only` (indices in the
/// rig; `None`: all). The other cameras' images are left empty (0 × 0). Each image draws
/// from its own random stream, so the images made are exactly those of [`simulate_with`]:
/// a study that reads one camera need not render the others.
///
/// # Errors
/// As [`simulate_with`].
pub fn simulate_cameras(
    scenario: &Scenario,
    seed: u64,
    options: &SimOptions,
    only: Option<&[usize]>,
) -> Result<Experiment> {
    scenario.validate()?;
    let world = World::build(&scenario.world)?;
    let map = measure_map(&world, scenario.map.edge_sigma, seed);
    let trajectory = trajectory::build(&scenario.trajectory, &scenario.odometry, &world, seed)?;
    let l = &scenario.laser;
    let x_rl = Location::new(l.pose[0], l.pose[1], l.pose[2].to_radians());
    let scans: Vec<SimScan> = if options.laser && l.enabled {
        trajectory
            .steps
            .par_iter()
            .map(|s| {
                let mut rng = rng_for(seed, Stream::Laser, s.index as u64);
                simulate_scan(&world, l, &s.truth.compose(&x_rl), &mut rng)
            })
            .collect()
    } else {
        Vec::new()
    };
    let cameras: Vec<SimCamera> = match &scenario.cameras {
        Some(rig) => rig
            .cameras
            .iter()
            .map(|m| SimCamera::new(m, &rig.intrinsics))
            .collect::<Result<_>>()?,
        None => Vec::new(),
    };
    let need_tables = !cameras.is_empty()
        && ((options.images && scenario.render.enabled)
            || (options.calibration && scenario.calibration.enabled));
    let tables: Vec<RayTables> = if need_tables {
        cameras.par_iter().map(RayTables::new).collect()
    } else {
        Vec::new()
    };
    let n_cam = cameras.len();
    let images: Vec<Vec<GrayImage>> = if options.images && scenario.render.enabled && n_cam > 0 {
        let shader = Shader::new(&scenario.render, &world);
        let flat: Vec<GrayImage> = (0..trajectory.steps.len() * n_cam)
            .into_par_iter()
            .map(|job| {
                let (k, c) = (job / n_cam, job % n_cam);
                if only.is_some_and(|o| !o.contains(&c)) {
                    return GrayImage::new(0, 0);
                }
                let mut rng = rng_for(seed, Stream::Camera, job as u64);
                render_image(
                    &world,
                    &shader,
                    &scenario.render,
                    &cameras[c],
                    &tables[c],
                    &trajectory.steps[k].truth,
                    &mut rng,
                )
            })
            .collect();
        let mut it = flat.into_iter();
        (0..trajectory.steps.len())
            .map(|_| it.by_ref().take(n_cam).collect())
            .collect()
    } else {
        Vec::new()
    };
    let visible_edges = trajectory
        .steps
        .par_iter()
        .map(|s| {
            cameras
                .iter()
                .map(|cam| visible_edges(&world, cam, &s.truth))
                .collect()
        })
        .collect();
    let calibration = if options.calibration && scenario.calibration.enabled && n_cam > 0 {
        calibration_shots(scenario, &cameras, &tables, seed)?
    } else {
        Vec::new()
    };
    Ok(Experiment {
        scenario: scenario.clone(),
        seed,
        world,
        map,
        trajectory,
        x_rl,
        scans,
        cameras,
        images,
        visible_edges,
        calibration,
    })
}

fn measure_map(world: &World, sigma: f64, seed: u64) -> MeasuredMap {
    let mut rng = rng_for(seed, Stream::Map, 0);
    let edges: Vec<MapEdge> = world
        .edges
        .iter()
        .map(|e| {
            let n = Vector2::new(gauss(&mut rng), gauss(&mut rng)) * sigma;
            MapEdge {
                id: e.id,
                kind: e.kind,
                shape: e.shape,
                measured: e.position + n,
                truth: e.position,
                sigma,
            }
        })
        .collect();
    let walls = world
        .walls
        .iter()
        .map(|w| MapWall {
            id: w.id,
            start_edge: w.start_edge,
            end_edge: w.end_edge,
            start: edges[w.start_edge].measured,
            end: edges[w.end_edge].measured,
            surface: w.surface,
        })
        .collect();
    MeasuredMap { edges, walls }
}

/// The map's vertical edges that camera `cam` sees with the robot at `x_wr`: in front,
/// inside the image, and not hidden by a wall.
pub fn visible_edges(world: &World, cam: &SimCamera, x_wr: &Location) -> Vec<VisibleEdge> {
    let x_wc = cam.x_wc(x_wr);
    let c = x_wc.translation();
    let (w, h) = cam.size();
    let mut out = Vec::new();
    for e in &world.edges {
        let q = x_wc.inverse_transform_point(&e.position);
        if q.x < 0.1 {
            continue;
        }
        let p3 = Vector3::new(e.position.x, e.position.y, cam.height);
        let Ok(px) = cam.project_world(x_wr, &p3) else {
            continue;
        };
        if px.x < 0.0 || px.x > f64::from(w) - 1.0 || px.y < 0.0 || px.y > f64::from(h) - 1.0 {
            continue;
        }
        if !world.edge_visible_from(e.id, &c) {
            continue;
        }
        let und = cam.model.undistort_pixel(&px);
        out.push(VisibleEdge {
            edge: e.id,
            pixel: [px.x, px.y],
            undistorted_column: und.x,
            range: (e.position - c).norm(),
        });
    }
    out
}
