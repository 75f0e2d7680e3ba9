//! Cameras, image references (`images.csv`) and calibration images (`calibration.json`).

use serde::{Deserialize, Serialize};

/// The camera model stored in the manifest: Tsai's parameters (see [`TsaiCamera`]),
/// convertible to and from `cps-vision`'s [`cps_vision::camera::Camera`].
pub type CameraModel = TsaiCamera;

/// Tsai's camera model (Tsai 1987, §II): a rigid transform from the robot frame R to the
/// camera frame C, a pinhole of focal length f, radial distortion κ1, and the pixel grid.
///
/// A point `p_R` (m) maps to `p_C = R·p_R + T`; undistorted sensor coordinates
/// `(Xu, Yu) = f·(x_C/z_C, y_C/z_C)` (mm); distorted (Xd, Yd) with Xu = Xd(1 + κ1 r²),
/// r² = Xd² + Yd²; pixels u = sx·Xd/dx + cx, v = Yd/dy + cy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TsaiCamera {
    /// Rotation R (row-major 3 × 3) from the robot frame R (x forward, y left, z up) to the
    /// camera frame C (x right, y down, z along the optical axis).
    pub rotation: [[f64; 3]; 3],
    /// Translation T (**m**): the robot origin in the camera frame C (x right, y down,
    /// z along the optical axis). `cps-vision` uses mm: see [`TsaiCamera::to_vision`].
    pub translation: [f64; 3],
    /// Effective focal length f (mm).
    pub f: f64,
    /// Radial distortion κ1 (1/mm²).
    pub kappa1: f64,
    /// Principal point, column (px).
    pub cx: f64,
    /// Principal point, row (px).
    pub cy: f64,
    /// Horizontal scale factor sx (unitless, ≈ 1).
    pub sx: f64,
    /// Centre-to-centre distance of the sensor elements along x (mm/px).
    pub dx: f64,
    /// Centre-to-centre distance of the sensor elements along y (mm/px).
    pub dy: f64,
}

impl TsaiCamera {
    /// The `cps-vision` camera for images `width` pixels wide, with Ncx = Nfx = `width`
    /// (so that d'x = `dx`) and the translation converted to **millimetres** (the vision
    /// crate's unit, Willson's convention): project robot-frame points given in mm.
    ///
    /// # Errors
    /// The vision crate's validation (non-finite or non-positive parameters, R not a
    /// rotation).
    pub fn to_vision(&self, width: u32) -> cps_vision::Result<cps_vision::camera::Camera> {
        let n = f64::from(width.max(1));
        let sensor = cps_vision::camera::SensorConstants::new(
            n, n, self.dx, self.dy, self.cx, self.cy, self.sx,
        )?;
        let r = nalgebra::Matrix3::from_fn(|i, j| self.rotation[i][j]);
        let t = nalgebra::Vector3::from(self.translation) * 1000.0;
        cps_vision::camera::Camera::new(sensor, self.f, self.kappa1, r, t)
    }

    /// The stored parameters of a `cps-vision` camera whose world frame is the robot frame
    /// in mm (translation converted to m; `dx` becomes d'x = dx·Ncx/Nfx).
    pub fn from_vision(c: &cps_vision::camera::Camera) -> TsaiCamera {
        let r = &c.r;
        TsaiCamera {
            rotation: [
                [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
                [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
                [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
            ],
            translation: [c.t.x / 1000.0, c.t.y / 1000.0, c.t.z / 1000.0],
            f: c.f,
            kappa1: c.kappa1,
            cx: c.sensor.cx,
            cy: c.sensor.cy,
            sx: c.sensor.sx,
            dx: c.sensor.dpx(),
            dy: c.sensor.dpy(),
        }
    }
}

/// A camera of the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraSensor {
    /// Unique name, used in `images.csv` and `calibration.json` (e.g. `"central"`).
    pub name: String,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Pixel format of the image files: `"gray8"` or `"rgb8"`.
    #[serde(default = "gray8")]
    pub pixel_format: String,
    /// Calibration (intrinsics and the robot → camera transform).
    pub model: CameraModel,
    /// σ of an edge's image column (px), for the projection rays' uncertainty.
    #[serde(default)]
    pub pixel_sigma: f64,
}

impl CameraSensor {
    /// This camera as a `cps-vision` camera (robot frame in mm; see
    /// [`TsaiCamera::to_vision`]).
    ///
    /// # Errors
    /// As [`TsaiCamera::to_vision`].
    pub fn vision_camera(&self) -> cps_vision::Result<cps_vision::camera::Camera> {
        self.model.to_vision(self.width)
    }
}

fn gray8() -> String {
    "gray8".to_owned()
}

/// One image of one camera at one step (a row of `images.csv`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageRecord {
    /// Step index (0-based).
    pub step: usize,
    /// Camera name (one of the manifest's cameras).
    pub camera: String,
    /// Path of the PNG file, relative to the dataset directory, with `/` separators.
    pub path: String,
}

impl ImageRecord {
    /// The conventional relative path of a step's image: `images/<camera>/<step:04>.png`.
    pub fn conventional_path(camera: &str, step: usize) -> String {
        format!("images/{camera}/{step:04}.png")
    }
}

/// A rigid 3D transform `p_A = R·p_B + t` (frame B in frame A).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pose3 {
    /// Rotation (row-major 3 × 3).
    pub rotation: [[f64; 3]; 3],
    /// Translation (m).
    pub translation: [f64; 3],
}

impl Pose3 {
    /// The identity transform.
    pub fn identity() -> Self {
        Pose3 {
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation: [0.0; 3],
        }
    }

    /// Applies the transform to a point.
    pub fn transform(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }
}

/// A calibration target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
pub enum CalibrationPattern {
    /// A planar grid of dark squares on a light background (Tsai's pattern). The pattern
    /// frame P has its origin at the centre of square (0, 0), x along the columns, y along
    /// the rows, z out of the printed face; square (i, j) has its centre at
    /// `(j·pitch, i·pitch, 0)`.
    SquareGrid {
        /// Number of rows of squares.
        rows: usize,
        /// Number of columns of squares.
        cols: usize,
        /// Side of a square (m).
        square: f64,
        /// Distance between centres of neighbouring squares (m).
        pitch: f64,
    },
    /// The laser–camera target: a planar board the laser sees as a segment and the
    /// cameras as a dark vertical stripe of known width. Frame P: origin at the stripe's
    /// centre line on the floor, x along the board, z up.
    LaserCameraTarget {
        /// Width of the board (m).
        width: f64,
        /// Height of the board (m).
        height: f64,
        /// Width of the dark vertical stripe in its middle (m).
        stripe_width: f64,
    },
}

/// One calibration image with the pattern's known location.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationImage {
    /// Camera name.
    pub camera: String,
    /// PNG path, relative to the dataset directory.
    pub path: String,
    /// The pattern in view.
    pub pattern: CalibrationPattern,
    /// The pattern frame P in the robot frame R (`p_R = R·p_P + t`), as measured.
    pub x_rp: Pose3,
    /// Known 3D points of the pattern in the robot frame R (m), e.g. the square corners,
    /// in the order the pattern's docs define. May be empty when `pattern` defines them.
    #[serde(default)]
    pub points: Vec<[f64; 3]>,
    /// For the laser–camera target: the laser scan taken with the image (ranges in m,
    /// geometry of the manifest's laser).
    #[serde(default)]
    pub laser_ranges: Option<Vec<f64>>,
}
