//! The dataset's odometry error model fitted to the covariances an odometry source reports.
//!
//! [`OdometryNoise::covariance`] is linear in the squares of its six parameters,
//! `Q(u) = Σ_j θ_j M_j(u)` with `θ = (translation_per_metre², translation_floor²,
//! translation_per_radian², rotation_per_radian², rotation_per_metre², rotation_floor²)` and
//! `M_j(u)` the covariance with parameter j at 1 and the others 0. Given per-step increments
//! `u_k` and reported covariances `Q_k` (3 × 3, x, y, φ of the step's perturbation in the robot
//! frame), the fit minimises `Σ_k ‖Q_k − Σ_j θ_j M_j(u_k)‖²_F` over `θ ≥ 0` (non-negative least
//! squares, solved exactly by trying the 2⁶ sets of free parameters on the 6 × 6 normal
//! equations and keeping the best feasible one).

use cps_spmodel::Location;
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, SVector};

use crate::manifest::OdometryNoise;

const N: usize = 6;

fn with(theta: &[f64; N]) -> OdometryNoise {
    OdometryNoise {
        translation_per_metre: theta[0].sqrt(),
        translation_floor: theta[1].sqrt(),
        translation_per_radian: theta[2].sqrt(),
        rotation_per_radian: theta[3].sqrt(),
        rotation_per_metre: theta[4].sqrt(),
        rotation_floor: theta[5].sqrt(),
    }
}

fn basis(u: &Location) -> [Matrix3<f64>; N] {
    std::array::from_fn(|j| {
        let mut t = [0.0; N];
        t[j] = 1.0;
        with(&t).covariance(u)
    })
}

fn dot(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    a.component_mul(b).sum()
}

/// Result of [`fit_odometry_noise`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NoiseFit {
    /// The fitted model.
    pub noise: OdometryNoise,
    /// Steps used.
    pub samples: usize,
    /// `sqrt(Σ‖Q_k − Q̂_k‖²_F / Σ‖Q_k‖²_F)`: 0 when the reported covariances have exactly the
    /// model's form.
    pub relative_residual: f64,
}

/// Fits [`OdometryNoise`] to increments and their reported covariances (see the module docs).
///
/// Returns `None` without samples, when every covariance is zero, or when no parameter comes
/// out positive.
pub fn fit_odometry_noise(samples: &[(Location, Matrix3<f64>)]) -> Option<NoiseFit> {
    let mut a = SMatrix::<f64, N, N>::zeros();
    let mut b = SVector::<f64, N>::zeros();
    let mut c = 0.0;
    for (u, q) in samples {
        let m = basis(u);
        for i in 0..N {
            b[i] += dot(&m[i], q);
            for j in 0..N {
                a[(i, j)] += dot(&m[i], &m[j]);
            }
        }
        c += dot(q, q);
    }
    if samples.is_empty() || c <= 0.0 || !c.is_finite() {
        return None;
    }
    let mut best: Option<([f64; N], f64)> = None;
    for mask in 1u32..(1 << N) {
        let free: Vec<usize> = (0..N).filter(|j| mask & (1 << j) != 0).collect();
        let k = free.len();
        let sub = DMatrix::from_fn(k, k, |r, s| a[(free[r], free[s])]);
        let rhs = DVector::from_fn(k, |r, _| b[free[r]]);
        let Some(x) = sub.lu().solve(&rhs) else {
            continue;
        };
        if x.iter().any(|v| !v.is_finite() || *v < 0.0) {
            continue;
        }
        let mut theta = [0.0; N];
        for (r, &j) in free.iter().enumerate() {
            theta[j] = x[r];
        }
        let t = SVector::<f64, N>::from(theta);
        let resid = c - 2.0 * t.dot(&b) + t.dot(&(a * t));
        if best.is_none_or(|(_, r)| resid < r - 1e-18 * c) {
            best = Some((theta, resid));
        }
    }
    let (theta, resid) = best?;
    if theta.iter().all(|v| *v <= 0.0) {
        return None;
    }
    Some(NoiseFit {
        noise: with(&theta),
        samples: samples.len(),
        relative_residual: (resid.max(0.0) / c).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_model_from_its_own_covariances() {
        let truth = OdometryNoise {
            translation_per_metre: 0.05,
            translation_floor: 0.002,
            translation_per_radian: 0.01,
            rotation_per_radian: 0.04,
            rotation_per_metre: 0.02,
            rotation_floor: 0.003,
        };
        let samples: Vec<(Location, Matrix3<f64>)> = (0..40)
            .map(|i| {
                let f = f64::from(i);
                let u = Location::new(
                    0.05 + 0.01 * (f * 0.7).sin(),
                    0.004 * (f * 1.3).cos(),
                    0.2 * (f * 0.37).sin(),
                );
                (u, truth.covariance(&u))
            })
            .collect();
        let fit = fit_odometry_noise(&samples).unwrap();
        assert!(fit.relative_residual < 1e-6, "{fit:?}");
        let n = &fit.noise;
        for (a, b) in [
            (n.translation_per_metre, truth.translation_per_metre),
            (n.translation_floor, truth.translation_floor),
            (n.translation_per_radian, truth.translation_per_radian),
            (n.rotation_per_radian, truth.rotation_per_radian),
            (n.rotation_per_metre, truth.rotation_per_metre),
            (n.rotation_floor, truth.rotation_floor),
        ] {
            assert!((a - b).abs() < 1e-5 * b.max(1e-3), "{fit:?}");
        }
    }

    #[test]
    fn zero_covariances_give_no_model() {
        let u = Location::new(0.1, 0.0, 0.0);
        assert!(fit_odometry_noise(&[(u, Matrix3::zeros())]).is_none());
        assert!(fit_odometry_noise(&[]).is_none());
    }
}
