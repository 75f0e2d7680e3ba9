//! Calibration error report: Willson's four statistics (`cal_eval.c` of v3.0b3) with the
//! per-point errors, and parameter standard deviations from the Jacobian at the optimum.

use nalgebra::{DMatrix, Matrix3, Rotation3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::CalibrationPoints;
use super::full::{Bundle, Free, covariance_from_jacobian};
use crate::Result;
use crate::camera::{Camera, rpy_from_rotation};

/// Statistics of error magnitudes over the points: mean, sample standard deviation (n − 1),
/// maximum, sum of squares and RMS = √(sse / n).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ErrorStats {
    /// Mean of the magnitudes.
    pub mean: f64,
    /// Sample standard deviation of the magnitudes (Willson's formula).
    pub stddev: f64,
    /// Largest magnitude.
    pub max: f64,
    /// Sum of squared magnitudes.
    pub sse: f64,
    /// Root mean square magnitude.
    pub rms: f64,
}

impl ErrorStats {
    /// The statistics of `errors` (magnitudes ≥ 0).
    pub fn from_errors(errors: impl IntoIterator<Item = f64>) -> Self {
        let mut n = 0usize;
        let (mut sum, mut sse, mut max) = (0.0, 0.0, 0.0f64);
        for e in errors {
            n += 1;
            sum += e;
            sse += e * e;
            max = max.max(e);
        }
        if n == 0 {
            return Self::default();
        }
        let nf = n as f64;
        let stddev = if n == 1 {
            0.0
        } else {
            ((sse - sum * sum / nf) / (nf - 1.0)).max(0.0).sqrt()
        };
        Self {
            mean: sum / nf,
            stddev,
            max,
            sse,
            rms: (sse / nf).sqrt(),
        }
    }
}

/// The errors of one calibration point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PointError {
    /// Projected − measured image position, distorted image plane \[pix\].
    pub distorted_px: Vector2<f64>,
    /// Magnitude of the error in the undistorted image plane \[pix\].
    pub undistorted_px: f64,
    /// Distance of the world point from the back-projected ray \[mm\].
    pub object_mm: f64,
    /// Weng's normalised calibration error of the point (dimensionless).
    pub normalized: f64,
}

/// Error report of a camera on calibration points (Willson's `cal_eval.c` definitions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorReport {
    /// Distance between the projected and the measured image point \[pix\].
    pub distorted: ErrorStats,
    /// Same in the undistorted image plane: the ideal projection vs the measured point
    /// undistorted in closed form, scaled to pixels \[pix\].
    pub undistorted: ErrorStats,
    /// Distance of closest approach between the world point and the measured point's
    /// undistorted line of sight \[mm\].
    pub object_space: ErrorStats,
    /// Weng et al. (1992) normalised calibration error: the back-projection error at the
    /// point's depth over the size of a pixel's footprint there, √12-normalised (mean).
    pub normalized_calibration_error: f64,
    /// Sample standard deviation of the normalised calibration error.
    pub normalized_calibration_error_stddev: f64,
    /// Per-point errors, in the order of the points.
    pub points: Vec<PointError>,
}

impl ErrorReport {
    /// Indices of the points whose distorted image-plane error exceeds `factor` × the RMS
    /// error (a simple outlier flag; factor ≈ 3).
    pub fn outlier_points(&self, factor: f64) -> Vec<usize> {
        let limit = factor * self.distorted.rms;
        self.points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.distorted_px.norm() > limit)
            .map(|(i, _)| i)
            .collect()
    }
}

impl ErrorReport {
    /// The report over the points of several reports (e.g. every view of a multi-view
    /// calibration): the statistics recomputed from all their points, the points in order.
    pub fn combine<'a>(reports: impl IntoIterator<Item = &'a ErrorReport>) -> ErrorReport {
        let points: Vec<PointError> = reports
            .into_iter()
            .flat_map(|r| r.points.iter().copied())
            .collect();
        let nce = ErrorStats::from_errors(points.iter().map(|p| p.normalized));
        ErrorReport {
            distorted: ErrorStats::from_errors(points.iter().map(|p| p.distorted_px.norm())),
            undistorted: ErrorStats::from_errors(points.iter().map(|p| p.undistorted_px)),
            object_space: ErrorStats::from_errors(points.iter().map(|p| p.object_mm)),
            normalized_calibration_error: nce.mean,
            normalized_calibration_error_stddev: nce.stddev,
            points,
        }
    }
}

/// A pair of estimated parameters whose correlation coefficient is large: the data
/// separate them poorly (e.g. f and Tz of a view seen nearly head-on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorrelatedPair {
    /// First parameter (a name of [`ParameterUncertainty::names`]).
    pub a: String,
    /// Second parameter.
    pub b: String,
    /// Correlation coefficient `C_ab / (σ_a σ_b)`, in \[−1, 1\].
    pub rho: f64,
}

/// Computes the error report of `camera` on `points`.
///
/// # Errors
/// [`crate::VisionError::BehindCamera`] / [`crate::VisionError::BeyondDistortionFold`]
/// when a point cannot be projected; invalid camera or points.
pub fn error_report(camera: &Camera, points: &CalibrationPoints) -> Result<ErrorReport> {
    camera.validate()?;
    points.validate(None)?;
    let s = &camera.sensor;
    let (dpx, dpy) = (s.dpx(), s.dpy());
    let fu = s.sx * camera.f / dpx;
    let fv = camera.f / dpy;
    let mut out = Vec::with_capacity(points.len());
    for (pw, obs) in points.world.iter().zip(&points.image) {
        let pc = camera.world_to_camera(pw);
        let proj = camera.project_camera_point(&pc)?;
        let distorted_px = proj - obs;
        let u1 = camera.camera_to_undistorted_sensor(&pc)?;
        let u2 = camera.pixel_to_undistorted_sensor(obs);
        let ex = s.sx * (u1.x - u2.x) / dpx;
        let ey = (u1.y - u2.y) / dpy;
        let undistorted_px = ex.hypot(ey);
        // closest approach of the line of sight (Xu, Yu, f) t to p_c
        let ray = Vector3::new(u2.x, u2.y, camera.f);
        let t = pc.coords.dot(&ray) / ray.norm_squared();
        let object_mm = (pc.coords - ray * t).norm();
        // Weng's NCE: back-projection at the true depth
        let xe = pc.z * u2.x / camera.f;
        let ye = pc.z * u2.y / camera.f;
        let nce2 = ((xe - pc.x).powi(2) + (ye - pc.y).powi(2))
            / (pc.z * pc.z * (1.0 / (fu * fu) + 1.0 / (fv * fv)) / 12.0);
        out.push(PointError {
            distorted_px,
            undistorted_px,
            object_mm,
            normalized: nce2.sqrt(),
        });
    }
    let nce = ErrorStats::from_errors(out.iter().map(|p| p.normalized));
    Ok(ErrorReport {
        distorted: ErrorStats::from_errors(out.iter().map(|p| p.distorted_px.norm())),
        undistorted: ErrorStats::from_errors(out.iter().map(|p| p.undistorted_px)),
        object_space: ErrorStats::from_errors(out.iter().map(|p| p.object_mm)),
        normalized_calibration_error: nce.mean,
        normalized_calibration_error_stddev: nce.stddev,
        points: out,
    })
}

/// Estimated parameters with their standard deviations and covariance, from
/// C = σ̂² (JᵀJ)⁻¹ at the optimum, J the Jacobian of the distorted pixel residuals and
/// σ̂² = SSE / (2n − p). Rotations are given as Willson's angles Rx, Ry, Rz \[rad\]
/// (their covariance mapped from the rotation increment through the angles' Jacobian).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterUncertainty {
    /// Parameter names: `f` \[mm\], `kappa1` \[1/mm²\], `Cx`, `Cy` \[pix\], `sx`, then per view
    /// v `Rx[v]`, `Ry[v]`, `Rz[v]` \[rad\], `Tx[v]`, `Ty[v]`, `Tz[v]` \[mm\].
    pub names: Vec<String>,
    /// The estimates, in the order of `names`.
    pub values: Vec<f64>,
    /// Their standard deviations.
    pub std: Vec<f64>,
    /// Their covariance matrix.
    pub covariance: DMatrix<f64>,
}

impl ParameterUncertainty {
    /// The standard deviation of the parameter called `name`, if estimated.
    pub fn std_of(&self, name: &str) -> Option<f64> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.std[i])
    }

    /// The pairs of parameters with `|ρ| ≥ threshold`, strongest first (`threshold` in
    /// \[0, 1\]; 0.95 is a usual flag for "not separated by the data").
    pub fn correlated_pairs(&self, threshold: f64) -> Vec<CorrelatedPair> {
        let n = self.std.len();
        let mut out = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let d = self.std[i] * self.std[j];
                if d.is_nan() || d <= 0.0 {
                    continue;
                }
                let rho = (self.covariance[(i, j)] / d).clamp(-1.0, 1.0);
                if rho.abs() >= threshold {
                    out.push(CorrelatedPair {
                        a: self.names[i].clone(),
                        b: self.names[j].clone(),
                        rho,
                    });
                }
            }
        }
        out.sort_by(|x, y| y.rho.abs().total_cmp(&x.rho.abs()));
        out
    }

    /// From a bundle covariance (intrinsics, then per view ω and T).
    pub(crate) fn from_bundle(cov: &DMatrix<f64>, cameras: &[Camera], free: Free) -> Self {
        let c0 = &cameras[0];
        let mut names: Vec<String> = vec!["f".into(), "kappa1".into()];
        let mut values = vec![c0.f, c0.kappa1];
        if free.center {
            names.extend(["Cx".into(), "Cy".into()]);
            values.extend([c0.sensor.cx, c0.sensor.cy]);
        }
        if free.sx {
            names.push("sx".into());
            values.push(c0.sensor.sx);
        }
        let ni = names.len();
        let n = cov.nrows();
        // G = blockdiag(I, J_1, I, J_2, I, …): G C Gᵀ applied block by block (O(n²), where a
        // dense product would be O(n³) in the number of views)
        let mut covariance = cov.clone();
        let multi = cameras.len() > 1;
        for (v, cam) in cameras.iter().enumerate() {
            let o = ni + 6 * v;
            let suffix = if multi {
                format!("[{v}]")
            } else {
                String::new()
            };
            let rpy = cam.rpy();
            for (k, axis) in ["Rx", "Ry", "Rz"].iter().enumerate() {
                names.push(format!("{axis}{suffix}"));
                values.push(rpy[k]);
            }
            for (k, axis) in ["Tx", "Ty", "Tz"].iter().enumerate() {
                names.push(format!("{axis}{suffix}"));
                values.push(cam.t[k]);
            }
            let jac = rpy_jacobian(&cam.r);
            let rows = jac * covariance.rows(o, 3);
            covariance.rows_mut(o, 3).copy_from(&rows);
            let cols = covariance.columns(o, 3) * jac.transpose();
            covariance.columns_mut(o, 3).copy_from(&cols);
        }
        let std = (0..n).map(|i| covariance[(i, i)].max(0.0).sqrt()).collect();
        Self {
            names,
            values,
            std,
            covariance,
        }
    }
}

/// ∂(Rx, Ry, Rz)/∂ω of rpy(exp([ω]×) R) at ω = 0 (central differences; the angles are
/// smooth away from Ry = ±90°).
fn rpy_jacobian(r: &Matrix3<f64>) -> Matrix3<f64> {
    let h = 1e-6;
    let mut jac = Matrix3::zeros();
    for k in 0..3 {
        let mut w = Vector3::zeros();
        w[k] = h;
        let p = rpy_from_rotation(&(Rotation3::from_scaled_axis(w).into_inner() * r));
        let m = rpy_from_rotation(&(Rotation3::from_scaled_axis(-w).into_inner() * r));
        for i in 0..3 {
            let mut d = p[i] - m[i];
            // unwrap across ±π
            if d > std::f64::consts::PI {
                d -= 2.0 * std::f64::consts::PI;
            } else if d < -std::f64::consts::PI {
                d += 2.0 * std::f64::consts::PI;
            }
            jac[(i, k)] = d / (2.0 * h);
        }
    }
    jac
}

/// Standard deviations of f, κ1 and Tz (the parameters the basic methods refine, the
/// others held fixed), from the pixel-error Jacobian at the basic solution.
pub(crate) fn basic_uncertainty(
    camera: &Camera,
    points: &CalibrationPoints,
) -> Option<ParameterUncertainty> {
    let free = Free {
        center: false,
        sx: false,
    };
    let views = std::slice::from_ref(points);
    let bundle = Bundle::new(std::slice::from_ref(camera), views, free);
    let (res, jac) = (bundle.residuals_now()?, bundle.jacobian_now()?);
    let m = res.len();
    if m <= 3 {
        return None;
    }
    // columns f, κ1, Tz
    let cols = [0usize, 1, 2 + 5];
    let mut js = DMatrix::zeros(m, 3);
    for (k, c) in cols.iter().enumerate() {
        js.set_column(k, &jac.column(*c));
    }
    let cov = covariance_from_jacobian(&js, res.norm_squared() / (m - 3) as f64)?;
    let std = (0..3).map(|i| cov[(i, i)].max(0.0).sqrt()).collect();
    Some(ParameterUncertainty {
        names: vec!["f".into(), "kappa1".into(), "Tz".into()],
        values: vec![camera.f, camera.kappa1, camera.t.z],
        std,
        covariance: cov,
    })
}
