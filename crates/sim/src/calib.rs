//! Calibration images (Castellanos et al. 1999, §2.1): the square-grid pattern at known
//! locations in front of each camera (Tsai 1987), and the laser–camera target — a board
//! with a dark vertical stripe that the laser sees as a segment and the cameras as two
//! vertical edges (the paper's Fig. 2).
//!
//! Both are rendered in a calibration room (a plain 11 × 8 m room, robot at its origin,
//! facing +x): the room with the wall renderer of [`crate::render`], the board on top of it
//! by ray tracing with 4 × 4 samples per pixel.

use image::GrayImage;
use nalgebra::{Matrix3, Point2, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use cps_spmodel::Location;
use cps_vision::camera::rotation_from_rpy;

use crate::camera::{SimCamera, rotation_robot_to_camera};
use crate::error::Result;
use crate::laser::{SimScan, simulate_scan};
use crate::render::{RayTables, Shader, blur, render_intensity, to_gray};
use crate::rng::{Stream, rng_for};
use crate::scenario::{AreaSpec, GridSpec, Scenario, SolidSpec, Surface, WorldSpec};
use crate::world::World;

/// Width (m) of the laser–camera board.
pub const LASER_TARGET_WIDTH: f64 = 1.2;
/// Height (m) of the laser–camera board (standing on the floor).
pub const LASER_TARGET_HEIGHT: f64 = 1.8;
/// Width (m) of the dark stripe in the middle of the board.
pub const LASER_TARGET_STRIPE: f64 = 0.2;
/// Thickness (m) of the board (what the laser sees is its front face).
const LASER_TARGET_THICKNESS: f64 = 0.03;

/// A rigid 3D transform `p_A = R p_B + t` (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose3 {
    /// Rotation B → A.
    pub rotation: Matrix3<f64>,
    /// Origin of B in A (m).
    pub translation: Vector3<f64>,
}

impl Pose3 {
    /// Applies the transform.
    pub fn transform(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// As the dataset's type.
    pub fn to_dataset(&self) -> cps_dataset::Pose3 {
        let r = &self.rotation;
        cps_dataset::Pose3 {
            rotation: [
                [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
                [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
                [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
            ],
            translation: [self.translation.x, self.translation.y, self.translation.z],
        }
    }
}

/// What a calibration image shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CalibrationTarget {
    /// The square grid at its `index`-th position for this camera.
    Grid {
        /// Position index (0, 1, 2).
        index: usize,
        /// The pattern.
        grid: GridSpec,
    },
    /// The laser–camera target.
    LaserCamera,
}

/// One calibration image with the pattern's known location.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CalibrationShot {
    /// Camera name.
    pub camera: String,
    /// What is in view.
    pub target: CalibrationTarget,
    /// The pattern frame P in the robot frame R. Grid: origin at the centre of square
    /// (0, 0), x along the columns, y along the rows, z out of the printed face (the
    /// dataset's convention). Laser target: origin on the floor at the stripe's centre line,
    /// x along the board (to the robot's right), z up.
    pub x_rp: Pose3,
    /// The image.
    #[serde(skip)]
    pub image: GrayImage,
    /// The scan taken with the laser–camera target (`None` for grid images).
    pub laser: Option<SimScan>,
}

fn calibration_room(board: Option<[f64; 4]>) -> Result<World> {
    World::build(&WorldSpec {
        wall_height: 2.8,
        free: vec![AreaSpec {
            rect: [-3.0, -4.0, 8.0, 4.0],
            repeat: 1,
            step: [0.0, 0.0],
        }],
        solid: board
            .map(|rect| SolidSpec {
                rect,
                repeat: 1,
                step: [0.0, 0.0],
                surface: Surface::Column,
            })
            .into_iter()
            .collect(),
        opening: vec![],
        door: vec![],
    })
}

/// Where the square-grid pattern is, for position `p` = `[x, y, z, roll°, pitch°, yaw°]` of
/// its centre in the camera frame.
fn grid_pose(camera: &SimCamera, grid: &GridSpec, p: &[f64; 6]) -> Pose3 {
    // Pattern axes in the camera frame when it faces the camera: x right, y up, z towards
    // the camera.
    let face = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let r_cp = face * rotation_from_rpy(p[3].to_radians(), p[4].to_radians(), p[5].to_radians());
    let centre = Vector3::new(
        (grid.squares_x as f64 - 1.0) / 2.0 * grid.spacing,
        (grid.squares_y as f64 - 1.0) / 2.0 * grid.spacing,
        0.0,
    );
    let t_cp = Vector3::new(p[0], p[1], p[2]) - r_cp * centre;
    let r_rc = rotation_robot_to_camera(camera.x_rc.phi).transpose(); // camera → robot
    let c_r = Vector3::new(camera.x_rc.x, camera.x_rc.y, camera.height);
    Pose3 {
        rotation: r_rc * r_cp,
        translation: r_rc * t_cp + c_r,
    }
}

/// Intensity (0..1) of the square grid at pattern coordinates (u, v) (m), `None` off the board.
fn grid_shade(grid: &GridSpec, u: f64, v: f64) -> Option<f64> {
    let p = grid.spacing;
    let (umax, vmax) = (grid.squares_x as f64 * p, grid.squares_y as f64 * p);
    if u < -p || v < -p || u > umax || v > vmax {
        return None;
    }
    let (j, i) = ((u / p).round(), (v / p).round());
    let inside = j >= 0.0
        && i >= 0.0
        && j < grid.squares_x as f64
        && i < grid.squares_y as f64
        && (u - j * p).abs() < grid.square_size / 2.0
        && (v - i * p).abs() < grid.square_size / 2.0;
    Some(if inside { 0.08 } else { 0.85 })
}

/// The pixels `(columns, rows)` (half-open ranges) that can see the part `extent =
/// [u0, v0, u1, v1]` (m, pattern coordinates) of the board at `x_rp`: the bounding box of
/// its outline's image (128 points a side), widened by 2 pixels. `None` if part of the
/// outline is behind the camera (then every pixel is traced).
fn board_window(
    camera: &SimCamera,
    x_rp: &Pose3,
    extent: [f64; 4],
) -> Option<(std::ops::Range<usize>, std::ops::Range<usize>)> {
    const N: usize = 128;
    let [u0, v0, u1, v1] = extent;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for side in 0..4 {
        for k in 0..=N {
            let t = k as f64 / N as f64;
            let (u, v) = match side {
                0 => (u0 + t * (u1 - u0), v0),
                1 => (u1, v0 + t * (v1 - v0)),
                2 => (u1 - t * (u1 - u0), v1),
                _ => (u0, v1 - t * (v1 - v0)),
            };
            let p = x_rp.transform(&Vector3::new(u, v, 0.0));
            let px = camera.project_world(&Location::identity(), &p).ok()?;
            lo = [lo[0].min(px.x), lo[1].min(px.y)];
            hi = [hi[0].max(px.x), hi[1].max(px.y)];
        }
    }
    let (w, h) = (
        camera.intrinsics.width as usize,
        camera.intrinsics.height as usize,
    );
    let range = |a: f64, b: f64, n: usize| {
        let a = (a - 2.0).floor().clamp(0.0, n as f64) as usize;
        let b = ((b + 2.0).ceil() + 1.0).clamp(0.0, n as f64) as usize;
        a..b.max(a)
    };
    Some((range(lo[0], hi[0], w), range(lo[1], hi[1], h)))
}

/// Ray traces a planar board over the room's intensities: `shade(u, v)` gives the board's
/// intensity at its own coordinates (`None` off the board, which lies inside `extent`,
/// `[u0, v0, u1, v1]` in m). Only the pixels of [`board_window`] are traced (the others
/// cannot see the board), each with 4 × 4 rays.
fn overlay_board(
    buf: &mut [f32],
    camera: &SimCamera,
    x_rp: &Pose3,
    extent: [f64; 4],
    shade: &(dyn Fn(f64, f64) -> Option<f64> + Sync),
) {
    let w = camera.intrinsics.width as usize;
    let h = camera.intrinsics.height as usize;
    let r_cr = rotation_robot_to_camera(camera.x_rc.phi); // robot → camera
    let c_r = Vector3::new(camera.x_rc.x, camera.x_rc.y, camera.height);
    let n = x_rp.rotation.column(2).into_owned();
    const SS: usize = 4;
    let (cols, rows) = board_window(camera, x_rp, extent).unwrap_or((0..w, 0..h));
    buf.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        if !rows.contains(&j) {
            return;
        }
        for (i, px) in row.iter_mut().enumerate().take(cols.end).skip(cols.start) {
            let mut acc = 0.0;
            let mut hits = 0usize;
            for sj in 0..SS {
                for si in 0..SS {
                    let u = i as f64 - 0.5 + (si as f64 + 0.5) / SS as f64;
                    let v = j as f64 - 0.5 + (sj as f64 + 0.5) / SS as f64;
                    let d_c = camera.model.back_project(&Point2::new(u, v)).into_inner();
                    let d_r = r_cr.transpose() * d_c;
                    let denom = d_r.dot(&n);
                    if denom.abs() < 1e-12 {
                        continue;
                    }
                    let t = (x_rp.translation - c_r).dot(&n) / denom;
                    if t <= 0.0 {
                        continue;
                    }
                    let q = x_rp.rotation.transpose() * (c_r + d_r * t - x_rp.translation);
                    if let Some(s) = shade(q.x, q.y) {
                        acc += s;
                        hits += 1;
                    }
                }
            }
            if hits > 0 {
                let f = hits as f64 / (SS * SS) as f64;
                *px = (f * (acc / hits as f64) + (1.0 - f) * f64::from(*px)) as f32;
            }
        }
    });
}

/// Renders every calibration image of the scenario.
///
/// # Errors
/// Only from building the calibration room (never with valid constants).
pub fn calibration_shots(
    scenario: &Scenario,
    cameras: &[SimCamera],
    tables: &[RayTables],
    seed: u64,
) -> Result<Vec<CalibrationShot>> {
    let spec = &scenario.calibration;
    let render = &scenario.render;
    let room = calibration_room(None)?;
    let shader = Shader::new(render, &room);
    let x_wr = Location::identity();
    // Laser–camera target: the board's front face at x = d, across y ∈ [−W/2, W/2].
    let d = spec.laser_target_distance;
    let board_rect = [
        d,
        -LASER_TARGET_WIDTH / 2.0,
        d + LASER_TARGET_THICKNESS,
        LASER_TARGET_WIDTH / 2.0,
    ];
    let room_with_board = calibration_room(Some(board_rect))?;
    let laser = if scenario.laser.enabled {
        let l = &scenario.laser;
        let x_rl = Location::new(l.pose[0], l.pose[1], l.pose[2].to_radians());
        let mut rng = rng_for(seed, Stream::Calibration, 1_000_000);
        Some(simulate_scan(&room_with_board, l, &x_rl, &mut rng))
    } else {
        None
    };
    // x along the board towards the robot's right (−y), z up, y = z × x away from the robot.
    let target_pose = Pose3 {
        rotation: Matrix3::new(0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        translation: Vector3::new(d, 0.0, 0.0),
    };
    let mut jobs: Vec<(usize, CalibrationTarget, Pose3)> = Vec::new();
    for (ci, cam) in cameras.iter().enumerate() {
        for (k, p) in spec.grid_positions.iter().enumerate() {
            jobs.push((
                ci,
                CalibrationTarget::Grid {
                    index: k,
                    grid: spec.grid.clone(),
                },
                grid_pose(cam, &spec.grid, p),
            ));
        }
        jobs.push((ci, CalibrationTarget::LaserCamera, target_pose));
    }
    // The room seen by each camera (the same under every board).
    let rooms: Vec<Vec<f32>> = cameras
        .par_iter()
        .zip(tables)
        .map(|(cam, t)| render_intensity(&room, &shader, cam, t, &x_wr))
        .collect();
    let shots = jobs
        .into_par_iter()
        .enumerate()
        .map(|(n, (ci, target, x_rp))| {
            let cam = &cameras[ci];
            let (w, h) = (
                cam.intrinsics.width as usize,
                cam.intrinsics.height as usize,
            );
            let mut buf = rooms[ci].clone();
            match &target {
                CalibrationTarget::Grid { grid, .. } => {
                    let g = grid.clone();
                    let p = g.spacing;
                    let extent = [-p, -p, g.squares_x as f64 * p, g.squares_y as f64 * p];
                    overlay_board(&mut buf, cam, &x_rp, extent, &move |u, v| {
                        grid_shade(&g, u, v)
                    });
                }
                CalibrationTarget::LaserCamera => {
                    // The board's face in a frame B with x along the board, y up, z towards
                    // the robot: B = P rotated so that its x–y plane is the face.
                    let board = Pose3 {
                        rotation: Matrix3::new(0.0, 0.0, -1.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
                        translation: x_rp.translation,
                    };
                    let half = LASER_TARGET_WIDTH / 2.0;
                    let extent = [-half, 0.0, half, LASER_TARGET_HEIGHT];
                    overlay_board(&mut buf, cam, &board, extent, &move |u, v| {
                        if u.abs() <= half && (0.0..=LASER_TARGET_HEIGHT).contains(&v) {
                            Some(if u.abs() < LASER_TARGET_STRIPE / 2.0 {
                                0.1
                            } else {
                                0.85
                            })
                        } else {
                            None
                        }
                    });
                }
            }
            blur(&mut buf, w, h, render.blur_sigma);
            let mut rng = rng_for(seed, Stream::Calibration, n as u64);
            let image = to_gray(&buf, w, h, render.noise_sigma, &mut rng);
            CalibrationShot {
                camera: cam.name.clone(),
                laser: matches!(target, CalibrationTarget::LaserCamera)
                    .then(|| laser.clone())
                    .flatten(),
                target,
                x_rp,
                image,
            }
        })
        .collect();
    Ok(shots)
}
