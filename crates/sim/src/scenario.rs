//! The scenario file: a TOML description of the world, the trajectory, the odometry error
//! model, the sensors and the rendering, read with serde.
//!
//! Every section and field has a default that matches the CPS experiment (Castellanos et al.
//! 1999, §2): a SICK LMS-200-class laser (180°, 0.5°, σ = 1 cm), three cameras with a Tsai
//! model, a Labmate-like differential drive. Angles in the file are in **degrees** (fields
//! named `*_deg`); lengths in metres. See `data/scenarios/cps-lab.toml` for a commented example.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};

/// A complete scenario: world, trajectory, odometry, sensors, rendering, calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (used in the dataset manifest).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// The building: free areas, solids, openings and doors.
    pub world: WorldSpec,
    /// How the a priori map is "measured" (theodolite-like noise).
    #[serde(default)]
    pub map: MapSpec,
    /// The nominal trajectory and how the true motion departs from it.
    pub trajectory: TrajectorySpec,
    /// The odometry error model.
    #[serde(default)]
    pub odometry: OdometrySpec,
    /// The laser range finder.
    #[serde(default)]
    pub laser: LaserSpec,
    /// The camera rig; `None` (no `[cameras]` section) means a laser-only scenario.
    #[serde(default)]
    pub cameras: Option<CameraRigSpec>,
    /// Image formation (shading, texture, blur, noise).
    #[serde(default)]
    pub render: RenderSpec,
    /// Calibration images (grid pattern per camera, laser–camera target).
    #[serde(default)]
    pub calibration: CalibrationSpec,
}

impl Scenario {
    /// Parses a scenario from TOML text. `origin` names the source in error messages.
    ///
    /// # Errors
    /// [`SimError::Parse`] with the parser's line and column, or [`SimError::InvalidParameter`]
    /// from [`Scenario::validate`].
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self> {
        let s: Scenario = toml::from_str(text).map_err(|e| SimError::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })?;
        s.validate()?;
        Ok(s)
    }

    /// Reads and parses a scenario file.
    ///
    /// # Errors
    /// [`SimError::Io`] when the file cannot be read, else as [`Scenario::from_toml_str`].
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// The default CPS-like lab scenario shipped in `data/scenarios/cps-lab.toml` (embedded
    /// in the crate at build time).
    ///
    /// # Errors
    /// Only if the embedded file were invalid (a test guards against it).
    pub fn cps_lab() -> Result<Self> {
        Self::from_toml_str(CPS_LAB_TOML, Path::new("data/scenarios/cps-lab.toml"))
    }

    /// The large building-floor scenario of `data/scenarios/building-floor.toml` (laser only).
    ///
    /// # Errors
    /// Only if the embedded file were invalid (a test guards against it).
    pub fn building_floor() -> Result<Self> {
        Self::from_toml_str(
            BUILDING_FLOOR_TOML,
            Path::new("data/scenarios/building-floor.toml"),
        )
    }

    /// Checks ranges of the numeric parameters (geometry is checked when the world is built).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the first offending field.
    pub fn validate(&self) -> Result<()> {
        let w = &self.world;
        positive("world.wall_height", w.wall_height)?;
        nonneg("map.edge_sigma", self.map.edge_sigma)?;
        let t = &self.trajectory;
        positive("trajectory.step_length", t.step_length)?;
        positive("trajectory.time_step", t.time_step)?;
        nonneg("trajectory.clearance", t.clearance)?;
        for (i, v) in t.placement_sigma.iter().enumerate() {
            nonneg(&format!("trajectory.placement_sigma[{i}]"), *v)?;
        }
        for v in t.start {
            finite("trajectory.start", v)?;
        }
        if t.waypoints.is_empty() {
            return Err(invalid(
                "trajectory.waypoints",
                "[]",
                "at least one waypoint",
            ));
        }
        let o = &self.odometry;
        positive("odometry.wheel_base", o.wheel_base)?;
        nonneg("odometry.wheel_noise", o.wheel_noise)?;
        for (n, v) in [
            ("odometry.right_scale_error", o.right_scale_error),
            ("odometry.left_scale_error", o.left_scale_error),
            ("odometry.wheel_base_error", o.wheel_base_error),
        ] {
            finite(n, v)?;
            if v.abs() >= 0.5 {
                return Err(invalid(n, &v.to_string(), "must be within ±0.5"));
            }
        }
        let l = &self.laser;
        if l.beams < 2 {
            return Err(invalid("laser.beams", &l.beams.to_string(), "at least 2"));
        }
        positive("laser.fov_deg", l.fov_deg)?;
        if l.fov_deg > 360.0 {
            return Err(invalid(
                "laser.fov_deg",
                &l.fov_deg.to_string(),
                "at most 360",
            ));
        }
        nonneg("laser.range_sigma", l.range_sigma)?;
        positive("laser.max_range", l.max_range)?;
        nonneg("laser.min_range", l.min_range)?;
        nonneg("laser.range_resolution", l.range_resolution)?;
        nonneg("laser.beam_divergence_deg", l.beam_divergence_deg)?;
        nonneg("laser.mixed_pixel_jump", l.mixed_pixel_jump)?;
        probability("laser.mixed_pixel_probability", l.mixed_pixel_probability)?;
        probability("laser.spurious_probability", l.spurious_probability)?;
        for v in l.pose {
            finite("laser.pose", v)?;
        }
        if let Some(c) = &self.cameras {
            if c.cameras.is_empty() {
                return Err(invalid("cameras.camera", "[]", "at least one camera"));
            }
            c.intrinsics.validate("cameras.intrinsics")?;
            for (i, cam) in c.cameras.iter().enumerate() {
                if let Some(k) = &cam.intrinsics {
                    k.validate(&format!("cameras.camera[{i}].intrinsics"))?;
                }
                positive(&format!("cameras.camera[{i}].height"), cam.height)?;
                if cam.height >= w.wall_height {
                    return Err(invalid(
                        &format!("cameras.camera[{i}].height"),
                        &cam.height.to_string(),
                        "must be below the ceiling",
                    ));
                }
                for v in cam.pose {
                    finite(&format!("cameras.camera[{i}].pose"), v)?;
                }
            }
        }
        let r = &self.render;
        nonneg("render.blur_sigma", r.blur_sigma)?;
        nonneg("render.noise_sigma", r.noise_sigma)?;
        nonneg("render.texture_amplitude", r.texture_amplitude)?;
        for (n, v) in [
            ("render.wall_albedo", r.wall_albedo),
            ("render.door_albedo", r.door_albedo),
            ("render.column_albedo", r.column_albedo),
            ("render.floor_albedo", r.floor_albedo),
            ("render.ceiling_albedo", r.ceiling_albedo),
            ("render.ambient", r.ambient),
            ("render.diffuse", r.diffuse),
        ] {
            probability(n, v)?;
        }
        let cal = &self.calibration;
        positive("calibration.grid.square_size", cal.grid.square_size)?;
        positive("calibration.grid.spacing", cal.grid.spacing)?;
        if cal.grid.squares_x == 0 || cal.grid.squares_y == 0 {
            return Err(invalid(
                "calibration.grid",
                "0",
                "at least one square per side",
            ));
        }
        if cal.grid.square_size >= cal.grid.spacing {
            return Err(invalid(
                "calibration.grid.square_size",
                &cal.grid.square_size.to_string(),
                "must be smaller than the spacing",
            ));
        }
        for (i, p) in cal.grid_positions.iter().enumerate() {
            for v in p {
                finite(&format!("calibration.grid_positions[{i}]"), *v)?;
            }
            if p[2] <= 0.1 {
                return Err(invalid(
                    &format!("calibration.grid_positions[{i}][2]"),
                    &p[2].to_string(),
                    "the pattern must be in front of the camera (z > 0.1 m)",
                ));
            }
        }
        positive(
            "calibration.laser_target_distance",
            cal.laser_target_distance,
        )?;
        Ok(())
    }
}

/// The default lab scenario's text (embedded `data/scenarios/cps-lab.toml`).
pub const CPS_LAB_TOML: &str = include_str!("../../../data/scenarios/cps-lab.toml");
/// The building-floor scenario's text (embedded `data/scenarios/building-floor.toml`).
pub const BUILDING_FLOOR_TOML: &str = include_str!("../../../data/scenarios/building-floor.toml");

fn invalid(name: &str, value: &str, reason: &str) -> SimError {
    SimError::InvalidParameter {
        name: name.to_string(),
        value: value.to_string(),
        reason: reason.to_string(),
    }
}

fn finite(name: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(name, &v.to_string(), "must be finite"))
    }
}

fn positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(name, &v.to_string(), "must be finite and > 0"))
    }
}

fn nonneg(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(name, &v.to_string(), "must be finite and ≥ 0"))
    }
}

fn probability(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(name, &v.to_string(), "must be in [0, 1]"))
    }
}

/// Which side of a door recess holds the door leaf.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// +y.
    North,
    /// −y.
    South,
    /// +x.
    East,
    /// −x.
    West,
}

/// The material of a solid, which sets its shade in the images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Surface {
    /// Painted wall (light).
    #[default]
    Wall,
    /// Door leaf (dark).
    Door,
    /// Column, cabinet or other solid (a little darker than walls).
    Column,
}

/// An axis-aligned rectangle `[x0, y0, x1, y1]` (m), optionally repeated `repeat` times
/// with offset `step = [dx, dy]` (m) between copies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AreaSpec {
    /// `[x0, y0, x1, y1]` with x0 < x1, y0 < y1 (m).
    pub rect: [f64; 4],
    /// Number of copies (≥ 1).
    #[serde(default = "one")]
    pub repeat: usize,
    /// Offset between copies (m).
    #[serde(default)]
    pub step: [f64; 2],
}

/// A solid block (column, cabinet) painted over free space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolidSpec {
    /// `[x0, y0, x1, y1]` (m).
    pub rect: [f64; 4],
    /// Number of copies (≥ 1).
    #[serde(default = "one")]
    pub repeat: usize,
    /// Offset between copies (m).
    #[serde(default)]
    pub step: [f64; 2],
    /// Its material.
    #[serde(default = "column")]
    pub surface: Surface,
}

/// A closed door: a recess (free space) cut into a wall, with the door leaf on side `leaf`.
/// The recess corners are door-frame vertical edges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DoorSpec {
    /// The recess `[x0, y0, x1, y1]` (m): door width × recess depth.
    pub rect: [f64; 4],
    /// Number of copies (≥ 1).
    #[serde(default = "one")]
    pub repeat: usize,
    /// Offset between copies (m).
    #[serde(default)]
    pub step: [f64; 2],
    /// Side of the recess where the (dark) leaf is.
    pub leaf: Side,
    /// Thickness of the leaf painted into the wall behind the recess (m).
    #[serde(default = "leaf_thickness")]
    pub leaf_thickness: f64,
}

fn one() -> usize {
    1
}
fn column() -> Surface {
    Surface::Column
}
fn leaf_thickness() -> f64 {
    0.04
}

/// The building, as painted rectangles on an everywhere-solid plane, in this order:
/// `free` (rooms, corridors), `solid` (columns, cabinets), `opening` (doorways: free, their
/// corners are door frames), `door` (closed doors: a recess plus a dark leaf).
/// Walls are the boundaries between free and solid; vertical edges are where they turn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    /// Floor-to-ceiling height (m), same for every wall.
    #[serde(default = "wall_height")]
    pub wall_height: f64,
    /// Free areas.
    #[serde(default)]
    pub free: Vec<AreaSpec>,
    /// Solids painted over free space.
    #[serde(default)]
    pub solid: Vec<SolidSpec>,
    /// Doorways (free; corners are door frames).
    #[serde(default)]
    pub opening: Vec<AreaSpec>,
    /// Closed doors with recess.
    #[serde(default)]
    pub door: Vec<DoorSpec>,
}

fn wall_height() -> f64 {
    2.8
}

/// How the a priori map is measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapSpec {
    /// σ of the theodolite measurement of each vertical edge, per coordinate (m); the paper's
    /// theodolites give about 1 mm.
    pub edge_sigma: f64,
}

impl Default for MapSpec {
    fn default() -> Self {
        Self { edge_sigma: 0.001 }
    }
}

/// The nominal trajectory: from `start`, for each waypoint turn in place towards it and move
/// straight to it in equal steps no longer than `step_length`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySpec {
    /// Start `[x, y, φ_deg]` (m, m, degrees).
    pub start: [f64; 3],
    /// Waypoints `[x, y]` (m).
    pub waypoints: Vec<[f64; 2]>,
    /// Longest translation of one step (m).
    #[serde(default = "step_length")]
    pub step_length: f64,
    /// Time between steps (s).
    #[serde(default = "time_step")]
    pub time_step: f64,
    /// σ of the true location about the nominal one at each step, `[σx, σy, σφ_deg]`
    /// (m, m, degrees), independent per step (the robot's controller does not follow the
    /// commands exactly, but it is re-aimed at the plan at every step).
    #[serde(default = "placement_sigma")]
    pub placement_sigma: [f64; 3],
    /// Smallest distance from the path to any wall (m), checked when the world is built.
    #[serde(default = "clearance")]
    pub clearance: f64,
}

fn step_length() -> f64 {
    0.5
}
fn time_step() -> f64 {
    2.0
}
fn placement_sigma() -> [f64; 3] {
    [0.02, 0.02, 0.5]
}
fn clearance() -> f64 {
    0.3
}

/// Odometry error model of a differential drive (Borenstein & Feng 1996): each wheel's
/// measured travel is `d_meas = d_true (1 + e) + n`, `n ~ N(0, σ_w² |d_true|)`, and the
/// odometry assumes a wheel base `b (1 + e_b)` while the true one is `b`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometrySpec {
    /// True wheel base b (m); the Labmate's is about 0.53 m.
    pub wheel_base: f64,
    /// Systematic scale error of the right wheel `e_R` (dimensionless, e.g. 0.004 = +0.4 %).
    pub right_scale_error: f64,
    /// Systematic scale error of the left wheel `e_L` (dimensionless).
    pub left_scale_error: f64,
    /// Relative error of the wheel base the odometry assumes, `e_b` (dimensionless).
    pub wheel_base_error: f64,
    /// Random wheel-travel noise `σ_w` (m/√m): variance `σ_w²` per metre of travel.
    pub wheel_noise: f64,
}

impl Default for OdometrySpec {
    fn default() -> Self {
        Self {
            wheel_base: 0.53,
            right_scale_error: 0.003,
            left_scale_error: -0.002,
            wheel_base_error: 0.01,
            wheel_noise: 0.006,
        }
    }
}

/// The laser range finder (SICK LMS-200 class).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LaserSpec {
    /// Simulate scans at all.
    pub enabled: bool,
    /// Laser frame in the robot frame `[x, y, φ_deg]` (m, m, degrees).
    pub pose: [f64; 3],
    /// Number of beams, evenly spread over the field of view, both ends included (361).
    pub beams: usize,
    /// Field of view (degrees, 180), centred on the laser's x axis.
    pub fov_deg: f64,
    /// σ of the additive Gaussian range noise (m, 0.01).
    pub range_sigma: f64,
    /// Largest range (m); beyond it, or with no surface, the scan holds `max_range` (no return).
    pub max_range: f64,
    /// Smallest range (m) of spurious returns.
    pub min_range: f64,
    /// Range quantum (m, 0.001 = mm mode); 0 disables quantisation.
    pub range_resolution: f64,
    /// Full beam divergence (degrees): the footprint's edges decide mixed pixels.
    pub beam_divergence_deg: f64,
    /// Range difference across the footprint above which a beam may be a mixed pixel (m).
    pub mixed_pixel_jump: f64,
    /// Probability that a beam straddling a depth jump returns a mixed range (uniformly
    /// between the two surfaces) instead of the near or far one.
    pub mixed_pixel_probability: f64,
    /// Probability per beam of a spurious return (uniform in `[min_range, true range]`).
    pub spurious_probability: f64,
}

impl Default for LaserSpec {
    fn default() -> Self {
        Self {
            enabled: true,
            pose: [0.2, 0.0, 0.0],
            beams: 361,
            fov_deg: 180.0,
            range_sigma: 0.01,
            max_range: 30.0,
            min_range: 0.1,
            range_resolution: 0.001,
            beam_divergence_deg: 0.25,
            mixed_pixel_jump: 0.1,
            mixed_pixel_probability: 0.5,
            spurious_probability: 0.002,
        }
    }
}

/// Tsai camera intrinsics (Tsai 1987, §II): focal length f, radial distortion κ1, pixel
/// pitch dx, dy, horizontal scale sx, principal point (Cx, Cy), image size.
/// `Xu = Xd (1 + κ1 r²)`, `r² = Xd² + Yd²` (mm), `u = sx Xd / dx + Cx`, `v = Yd / dy + Cy`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IntrinsicsSpec {
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Focal length f (mm).
    pub f: f64,
    /// Radial distortion κ1 (mm⁻²).
    pub kappa1: f64,
    /// Horizontal pixel pitch dx (mm/pixel).
    pub dx: f64,
    /// Vertical pixel pitch dy (mm/pixel).
    pub dy: f64,
    /// Horizontal scale factor sx (dimensionless, ≈ 1).
    pub sx: f64,
    /// Principal point column Cx (pixels).
    pub cx: f64,
    /// Principal point row Cy (pixels).
    pub cy: f64,
}

impl Default for IntrinsicsSpec {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
            f: 6.0,
            kappa1: 0.004,
            dx: 0.0127,
            dy: 0.0127,
            sx: 1.0,
            cx: 255.5,
            cy: 255.5,
        }
    }
}

impl IntrinsicsSpec {
    fn validate(&self, name: &str) -> Result<()> {
        if self.width < 16 || self.height < 16 {
            return Err(invalid(
                &format!("{name}.width/height"),
                &format!("{}x{}", self.width, self.height),
                "at least 16 × 16",
            ));
        }
        positive(&format!("{name}.f"), self.f)?;
        positive(&format!("{name}.dx"), self.dx)?;
        positive(&format!("{name}.dy"), self.dy)?;
        positive(&format!("{name}.sx"), self.sx)?;
        finite(&format!("{name}.kappa1"), self.kappa1)?;
        finite(&format!("{name}.cx"), self.cx)?;
        finite(&format!("{name}.cy"), self.cy)?;
        if self.kappa1 < 0.0 {
            return Err(invalid(
                &format!("{name}.kappa1"),
                &self.kappa1.to_string(),
                "the renderer needs κ1 ≥ 0 (barrel distortion)",
            ));
        }
        Ok(())
    }
}

/// One camera of the rig. Optical axes are horizontal (no tilt, no roll).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    /// Name (`left`, `central`, `right`).
    pub name: String,
    /// Camera location in the robot frame `[x, y, yaw_deg]`: the optical axis points along
    /// yaw (m, m, degrees).
    pub pose: [f64; 3],
    /// Height of the optical centre above the floor (m).
    pub height: f64,
    /// Intrinsics of this camera, if they differ from the rig's.
    #[serde(default)]
    pub intrinsics: Option<IntrinsicsSpec>,
}

/// The trinocular rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraRigSpec {
    /// Intrinsics shared by the cameras (each may override them).
    #[serde(default)]
    pub intrinsics: IntrinsicsSpec,
    /// The cameras; the one named `central` is the monocular camera of the paper's §3.
    #[serde(rename = "camera")]
    pub cameras: Vec<CameraMount>,
}

/// Image formation parameters. Intensities are in [0, 1] before quantisation to 8 bits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderSpec {
    /// Render the per-step images at all (calibration images are controlled separately).
    pub enabled: bool,
    /// Albedo of walls.
    pub wall_albedo: f64,
    /// Albedo of door leaves (darker than walls).
    pub door_albedo: f64,
    /// Albedo of columns and cabinets.
    pub column_albedo: f64,
    /// Albedo of the floor.
    pub floor_albedo: f64,
    /// Albedo of the ceiling.
    pub ceiling_albedo: f64,
    /// Ambient light fraction (0..1).
    pub ambient: f64,
    /// Diffuse (Lambertian) light fraction (0..1), from azimuth `light_azimuth_deg`.
    pub diffuse: f64,
    /// Direction the light comes from, in the world frame (degrees).
    pub light_azimuth_deg: f64,
    /// Relative amplitude of the smooth surface texture (0 = flat shading).
    pub texture_amplitude: f64,
    /// Gaussian blur σ (pixels, 0 = none), applied before noise.
    pub blur_sigma: f64,
    /// Gaussian sensor noise σ (grey levels of 255).
    pub noise_sigma: f64,
}

impl Default for RenderSpec {
    fn default() -> Self {
        Self {
            enabled: true,
            wall_albedo: 0.78,
            door_albedo: 0.3,
            column_albedo: 0.62,
            floor_albedo: 0.4,
            ceiling_albedo: 0.85,
            ambient: 0.5,
            diffuse: 0.5,
            light_azimuth_deg: 35.0,
            texture_amplitude: 0.04,
            blur_sigma: 0.7,
            noise_sigma: 2.0,
        }
    }
}

/// A square-grid calibration pattern: `squares_x × squares_y` black squares of side
/// `square_size`, centres `spacing` apart, on a white board (Castellanos et al. 1999, Fig. 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridSpec {
    /// Squares along the pattern's x axis.
    pub squares_x: usize,
    /// Squares along the pattern's y axis.
    pub squares_y: usize,
    /// Side of a square (m).
    pub square_size: f64,
    /// Distance between neighbouring square centres (m).
    pub spacing: f64,
}

impl Default for GridSpec {
    fn default() -> Self {
        Self {
            squares_x: 7,
            squares_y: 7,
            square_size: 0.05,
            spacing: 0.1,
        }
    }
}

/// Calibration data to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationSpec {
    /// Render calibration images at all.
    pub enabled: bool,
    /// The grid pattern.
    pub grid: GridSpec,
    /// Pattern locations in each camera's frame, `[x, y, z, roll_deg, pitch_deg, yaw_deg]`
    /// (Tsai camera frame: x right, y down, z forward; angles about the pattern's own axes).
    /// The paper uses three positions per camera.
    pub grid_positions: Vec<[f64; 6]>,
    /// Distance (m) in front of the robot of the laser–camera target's vertical edge.
    pub laser_target_distance: f64,
}

impl Default for CalibrationSpec {
    fn default() -> Self {
        Self {
            enabled: true,
            grid: GridSpec::default(),
            grid_positions: vec![
                [0.0, 0.0, 0.9, 0.0, 0.0, 0.0],
                [0.0, 0.0, 1.1, 0.0, 0.0, 0.0],
                [0.0, 0.0, 1.3, 0.0, 0.0, 0.0],
            ],
            laser_target_distance: 2.0,
        }
    }
}
