//! 2D locations `x = (x, y, φ)`: composition ⊕, inversion ⊖ and their Jacobians
//! (Tardós 1992; Castellanos, Montiel, Neira, Tardós 1999, §2).
//!
//! ```text
//! x1 ⊕ x2 = ( x1 + x2 cos φ1 − y2 sin φ1,  y1 + x2 sin φ1 + y2 cos φ1,  φ1 + φ2 )
//! ⊖x      = ( −x cos φ − y sin φ,  x sin φ − y cos φ,  −φ )
//!
//! J1⊕{x1,x2} = [1 0 −x2 s1 − y2 c1;  0 1 x2 c1 − y2 s1;  0 0 1]
//! J2⊕{x1,x2} = [c1 −s1 0;  s1 c1 0;  0 0 1]
//! J⊖{x}      = [−c −s  x s − y c;  s −c  x c + y s;  0 0 −1]
//! ```
//!
//! Angles are kept in (−π, π]; units are metres and radians.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Normalises an angle to the interval (−π, π].
///
/// Non-finite input is returned unchanged (NaN stays NaN), so that validation further up
/// can report it.
///
/// ```
/// use cps_spmodel::normalize_angle;
/// use std::f64::consts::PI;
/// assert!((normalize_angle(3.0 * PI) - PI).abs() < 1e-12);
/// assert!((normalize_angle(-PI) - PI).abs() < 1e-12);
/// assert!((normalize_angle(-0.5) + 0.5).abs() < 1e-15);
/// ```
pub fn normalize_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    if a > -PI && a <= PI {
        return a;
    }
    let mut r = a.rem_euclid(2.0 * PI); // [0, 2π)
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

/// A location (pose) of a frame B relative to a frame A: `x_AB = (x, y, φ)`.
///
/// Name variables by their frames, in the SPmodel's order: `x_wr.compose(&x_re)` is `x_we`.
///
/// ```
/// use cps_spmodel::Location;
/// let x_wr = Location::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
/// let x_re = Location::new(1.0, 0.0, 0.0);
/// let x_we = x_wr.compose(&x_re);
/// assert!((x_we.x - 1.0).abs() < 1e-12 && (x_we.y - 3.0).abs() < 1e-12);
/// let back = x_we.compose(&x_re.inverse());
/// assert!(back.distance(&x_wr) < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Location {
    /// x coordinate (m).
    pub x: f64,
    /// y coordinate (m).
    pub y: f64,
    /// Orientation φ (rad), in (−π, π].
    pub phi: f64,
}

impl Default for Location {
    fn default() -> Self {
        Self::identity()
    }
}

impl Location {
    /// A location with its angle normalised to (−π, π].
    pub fn new(x: f64, y: f64, phi: f64) -> Self {
        Self {
            x,
            y,
            phi: normalize_angle(phi),
        }
    }

    /// The identity location (0, 0, 0).
    pub const fn identity() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            phi: 0.0,
        }
    }

    /// From a 3-vector (x, y, φ); the angle is normalised.
    pub fn from_vector(v: &Vector3<f64>) -> Self {
        Self::new(v[0], v[1], v[2])
    }

    /// As a 3-vector (x, y, φ).
    pub fn to_vector(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.phi)
    }

    /// True if all three components are finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.phi.is_finite()
    }

    /// The translation part (x, y).
    pub fn translation(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }

    /// Composition `self ⊕ other`: `x_AB ⊕ x_BC = x_AC`.
    pub fn compose(&self, other: &Location) -> Location {
        let (s, c) = self.phi.sin_cos();
        Location::new(
            self.x + other.x * c - other.y * s,
            self.y + other.x * s + other.y * c,
            self.phi + other.phi,
        )
    }

    /// Inversion `⊖self`: `⊖x_AB = x_BA`.
    pub fn inverse(&self) -> Location {
        let (s, c) = self.phi.sin_cos();
        Location::new(-self.x * c - self.y * s, self.x * s - self.y * c, -self.phi)
    }

    /// Relative location `⊖self ⊕ other`: given `x_WA` and `x_WB`, returns `x_AB`.
    pub fn relative(&self, other: &Location) -> Location {
        self.inverse().compose(other)
    }

    /// Transforms a point given in this location's frame into the reference frame:
    /// `p_A = R(φ) p_B + t` for `self = x_AB`.
    pub fn transform_point(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.phi.sin_cos();
        Vector2::new(self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }

    /// Transforms a point given in the reference frame into this location's frame (the
    /// inverse of [`Location::transform_point`]).
    pub fn inverse_transform_point(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.phi.sin_cos();
        let dx = p.x - self.x;
        let dy = p.y - self.y;
        Vector2::new(c * dx + s * dy, -s * dx + c * dy)
    }

    /// Euclidean distance of the translations plus the absolute angle difference
    /// (a convenience for tests and reports; not a metric on SE(2)).
    pub fn distance(&self, other: &Location) -> f64 {
        (self.x - other.x).hypot(self.y - other.y) + normalize_angle(self.phi - other.phi).abs()
    }

    /// Difference `self − other` as a 3-vector with the angle normalised (an error vector
    /// in the reference frame, as used for NEES against ground truth).
    pub fn difference(&self, other: &Location) -> Vector3<f64> {
        Vector3::new(
            self.x - other.x,
            self.y - other.y,
            normalize_angle(self.phi - other.phi),
        )
    }
}

/// Jacobian of `x1 ⊕ x2` with respect to `x1`: J1⊕{x1, x2}.
pub fn j1_compose(x1: &Location, x2: &Location) -> Matrix3<f64> {
    let (s1, c1) = x1.phi.sin_cos();
    Matrix3::new(
        1.0,
        0.0,
        -x2.x * s1 - x2.y * c1,
        0.0,
        1.0,
        x2.x * c1 - x2.y * s1,
        0.0,
        0.0,
        1.0,
    )
}

/// Jacobian of `x1 ⊕ x2` with respect to `x2`: J2⊕{x1, x2} (depends on φ1 only).
pub fn j2_compose(x1: &Location, _x2: &Location) -> Matrix3<f64> {
    let (s1, c1) = x1.phi.sin_cos();
    Matrix3::new(c1, -s1, 0.0, s1, c1, 0.0, 0.0, 0.0, 1.0)
}

/// Jacobian of `⊖x` with respect to `x`: J⊖{x}.
pub fn j_inverse(x: &Location) -> Matrix3<f64> {
    let (s, c) = x.phi.sin_cos();
    Matrix3::new(
        -c,
        -s,
        x.x * s - x.y * c,
        s,
        -c,
        x.x * c + x.y * s,
        0.0,
        0.0,
        -1.0,
    )
}

/// The Jacobian that moves a differential location from frame B to frame A, given `x_AB`:
/// for a small `d_B` (a perturbation expressed in B), the same perturbation expressed in A is
/// `d_A = J d_B`, where `x_AB ⊕ d_B = d_A ⊕ x_AB`.
///
/// ```text
/// J = J1⊕{x_AB, ⊖x_AB} J2⊕{x_AB, 0}  =  [c −s  y;  s c  −x;  0 0 1]
/// ```
///
/// This is the 2D adjoint of `x_AB`. Its inverse is `differential_jacobian(&x_AB.inverse())`.
pub fn differential_jacobian(x_ab: &Location) -> Matrix3<f64> {
    let (s, c) = x_ab.phi.sin_cos();
    Matrix3::new(c, -s, x_ab.y, s, c, -x_ab.x, 0.0, 0.0, 1.0)
}

/// Central-difference Jacobian of a vector function, for tests of analytic Jacobians.
///
/// `f` maps an `n`-vector to an `m`-vector; the result is `m × n`. Angle-valued outputs
/// should be normalised by `f` itself (differences are taken raw).
pub fn numerical_jacobian<F>(f: F, x: &nalgebra::DVector<f64>, h: f64) -> nalgebra::DMatrix<f64>
where
    F: Fn(&nalgebra::DVector<f64>) -> nalgebra::DVector<f64>,
{
    let f0 = f(x);
    let mut jac = nalgebra::DMatrix::zeros(f0.len(), x.len());
    for k in 0..x.len() {
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[k] += h;
        xm[k] -= h;
        let fp = f(&xp);
        let fm = f(&xm);
        for r in 0..f0.len() {
            jac[(r, k)] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    jac
}
