//! Odometric prediction of the robot location (Castellanos et al. 1999, §4.1; the CPS paper,
//! §4: `x_WRk = x_WRk−1 ⊕ x_Rk−1Rk`).
//!
//! The robot is `x_WR = x̂_WR ⊕ d_R` with `d_R ~ N(0, C_R)` (a perturbation in the robot's
//! own frame), the odometry `x_Rk−1Rk = û ⊕ d_u`, `d_u ~ N(0, Q)` (Q in the new robot frame).
//! Then `x̂_WRk = x̂_WRk−1 ⊕ û` and, to first order,
//!
//! ```text
//! d_Rk = F d_Rk−1 + d_u,   F = J⊕-adjoint(⊖û) = differential_jacobian(⊖û) = J2⊕{⊖û, d} J1⊕{d, û}|d=0
//! C_R ← F C_R Fᵀ + Q,      C_RM ← F C_RM   (the map blocks do not change)
//! ```

use cps_spmodel::Location;
use nalgebra::{DMatrix, Matrix3};

use crate::error::{FilterError, Result, check_cov};

/// The Jacobian `F = ∂d_Rk/∂d_Rk−1` of the odometric prediction for displacement `u`.
pub fn odometry_jacobian(u: &Location) -> Matrix3<f64> {
    cps_spmodel::differential_jacobian(&u.inverse())
}

/// Validates an odometry reading and its covariance.
pub(crate) fn check_odometry(u: &Location, q: &Matrix3<f64>) -> Result<()> {
    if !u.is_finite() {
        return Err(FilterError::NonFinite { what: "odometry" });
    }
    check_cov(&to_dyn3(q), 3, "odometry covariance Q")
}

/// Predicts the robot alone: returns `(x̂_WR ⊕ û, F C_R Fᵀ + Q)`.
///
/// # Errors
/// Non-finite input, or `C_R`/`Q` not symmetric PSD.
///
/// ```
/// use cps_filters::predict_robot;
/// use cps_spmodel::Location;
/// use nalgebra::Matrix3;
/// let (x, c) = predict_robot(&Location::identity(), &Matrix3::zeros(),
///     &Location::new(1.0, 0.0, 0.1), &(Matrix3::identity() * 1e-4)).unwrap();
/// assert!((x.x - 1.0).abs() < 1e-12 && (c[(2, 2)] - 1e-4).abs() < 1e-15);
/// ```
pub fn predict_robot(
    x_wr: &Location,
    c_r: &Matrix3<f64>,
    u: &Location,
    q: &Matrix3<f64>,
) -> Result<(Location, Matrix3<f64>)> {
    if !x_wr.is_finite() {
        return Err(FilterError::NonFinite {
            what: "robot location",
        });
    }
    check_cov(&to_dyn3(c_r), 3, "robot covariance")?;
    check_odometry(u, q)?;
    let f = odometry_jacobian(u);
    let c = f * c_r * f.transpose() + q;
    Ok((x_wr.compose(u), sym3(&c)))
}

/// A fixed 3 × 3 as a dynamic matrix.
pub(crate) fn to_dyn3(m: &Matrix3<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(3, 3, |i, j| m[(i, j)])
}

/// `(m + mᵀ)/2`.
pub(crate) fn sym3(m: &Matrix3<f64>) -> Matrix3<f64> {
    (m + m.transpose()) * 0.5
}
