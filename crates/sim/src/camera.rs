//! The camera rig: each camera's Tsai model (from `cps_vision::camera`) with its mounting
//! on the robot, and the conversions to the dataset's camera description.
//!
//! Frames: the robot frame R has x forward, y left, z up, origin on the floor. A camera
//! C is mounted at `(x, y)` on the robot, at height `h`, its optical axis horizontal along
//! yaw ψ. Tsai's camera frame has x right, y down, z forward, so the rotation robot →
//! camera has the rows `x_C = (sin ψ, −cos ψ, 0)`, `y_C = (0, 0, −1)`, `z_C = (cos ψ, sin ψ, 0)`
//! and `p_C = R (p_R − c_R)`, `T = −R c_R`.

use nalgebra::{Matrix3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use cps_spmodel::Location;
use cps_vision::camera::{Camera, SensorConstants};

use crate::error::{Result, SimError};
use crate::scenario::{CameraMount, IntrinsicsSpec};

/// One camera of the simulated rig.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SimCamera {
    /// Name (`left`, `central`, `right`).
    pub name: String,
    /// The intrinsics it was built from.
    pub intrinsics: IntrinsicsSpec,
    /// Camera location in the robot frame (m, m, rad): the optical axis along φ.
    pub x_rc: Location,
    /// Height of the optical centre above the floor (m).
    pub height: f64,
    /// The Tsai model with the **robot frame (in mm)** as its world frame.
    pub model: Camera,
}

/// Rotation robot → camera for a horizontal optical axis along yaw ψ.
pub fn rotation_robot_to_camera(yaw: f64) -> Matrix3<f64> {
    let (s, c) = yaw.sin_cos();
    Matrix3::new(s, -c, 0.0, 0.0, 0.0, -1.0, c, s, 0.0)
}

impl SimCamera {
    /// Builds a camera from its mounting and the rig's default intrinsics.
    ///
    /// # Errors
    /// [`SimError::Camera`] when the vision crate rejects the parameters.
    pub fn new(mount: &CameraMount, rig: &IntrinsicsSpec) -> Result<Self> {
        let k = mount.intrinsics.clone().unwrap_or_else(|| rig.clone());
        let x_rc = Location::new(mount.pose[0], mount.pose[1], mount.pose[2].to_radians());
        let err = |e: cps_vision::VisionError| SimError::Camera {
            camera: mount.name.clone(),
            message: e.to_string(),
        };
        let sensor = SensorConstants::new(
            f64::from(k.width),
            f64::from(k.width),
            k.dx,
            k.dy,
            k.cx,
            k.cy,
            k.sx,
        )
        .map_err(err)?;
        let r = rotation_robot_to_camera(x_rc.phi);
        let c_mm = Vector3::new(x_rc.x, x_rc.y, mount.height) * 1000.0;
        let t = -(r * c_mm);
        let model = Camera::new(sensor, k.f, k.kappa1, r, t).map_err(err)?;
        Ok(Self {
            name: mount.name.clone(),
            intrinsics: k,
            x_rc,
            height: mount.height,
            model,
        })
    }

    /// Image width and height (pixels).
    pub fn size(&self) -> (u32, u32) {
        (self.intrinsics.width, self.intrinsics.height)
    }

    /// The camera's location in the world when the robot is at `x_wr`.
    pub fn x_wc(&self, x_wr: &Location) -> Location {
        x_wr.compose(&self.x_rc)
    }

    /// Projects a world point `(x, y, z)` (m) into the image (pixels, with distortion) when
    /// the robot is at `x_wr`.
    ///
    /// # Errors
    /// [`SimError::Camera`] when the point is behind the camera.
    pub fn project_world(&self, x_wr: &Location, p_w: &Vector3<f64>) -> Result<Point2<f64>> {
        let q = x_wr.inverse_transform_point(&nalgebra::Vector2::new(p_w.x, p_w.y));
        let p_r = Point3::new(q.x * 1000.0, q.y * 1000.0, p_w.z * 1000.0);
        self.model.project(&p_r).map_err(|e| SimError::Camera {
            camera: self.name.clone(),
            message: e.to_string(),
        })
    }

    /// The dataset's description of this camera (its true calibration).
    pub fn to_dataset(&self, pixel_sigma: f64) -> cps_dataset::CameraSensor {
        let r = &self.model.r;
        let t = self.model.t / 1000.0;
        let k = &self.intrinsics;
        cps_dataset::CameraSensor {
            name: self.name.clone(),
            width: k.width,
            height: k.height,
            pixel_format: "gray8".into(),
            model: cps_dataset::TsaiCamera {
                rotation: [
                    [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
                    [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
                    [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
                ],
                translation: [t.x, t.y, t.z],
                f: k.f,
                kappa1: k.kappa1,
                cx: k.cx,
                cy: k.cy,
                sx: k.sx,
                dx: k.dx,
                dy: k.dy,
            },
            pixel_sigma,
        }
    }
}
