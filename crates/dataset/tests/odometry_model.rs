//! The odometry error model (`OdometryNoise::covariance`) against sampling: motions drawn
//! from the rotate–arc–rotate model it states, composed exactly, have the covariance it
//! reports (so the Jacobian, the arc's lateral term, the frame change and the handling of
//! backward motion and rotations in place are all checked at once).

use cps_dataset::OdometryNoise;
use cps_spmodel::{Location, normalize_angle};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

fn noise() -> OdometryNoise {
    OdometryNoise {
        translation_per_metre: 0.01,
        translation_floor: 0.0005,
        translation_per_radian: 0.003,
        rotation_per_radian: 0.01,
        rotation_per_metre: 0.02,
        rotation_floor: 0.001,
    }
}

/// One motion drawn from the model's error sources around `u`, composed exactly.
fn sample(u: &Location, n: &OdometryNoise, rng: &mut impl Rng) -> Location {
    let mut g = || rng.sample::<f64, _>(StandardNormal);
    let d = u.x.hypot(u.y);
    let (d1, sign) = if d > 1e-3 {
        let d1 = u.y.atan2(u.x);
        if d1.abs() > std::f64::consts::FRAC_PI_2 {
            (normalize_angle(d1 + std::f64::consts::PI), -1.0)
        } else {
            (d1, 1.0)
        }
    } else {
        (0.0, 1.0)
    };
    let d2 = normalize_angle(u.phi - d1);
    let sf = n.rotation_floor / std::f64::consts::SQRT_2;
    let e1 = ((n.rotation_per_radian * d1).powi(2) + sf * sf).sqrt() * g();
    let e2 = ((n.rotation_per_radian * d2).powi(2) + sf * sf).sqrt() * g();
    let ed = n.translation_per_metre * d * g();
    let eps = n.rotation_per_metre * d * g();
    // The translation: an arc of signed length L turning by ε.
    let l = sign * (d + ed);
    let (ax, ay) = if eps.abs() < 1e-12 {
        (l, 0.0)
    } else {
        (l * eps.sin() / eps, l * (1.0 - eps.cos()) / eps)
    };
    let h = d1 + e1;
    let (s, c) = h.sin_cos();
    // Isotropic x, y errors: the floor and the displacements while turning.
    let sxy = (n.translation_floor.powi(2)
        + (n.translation_per_radian * d1).powi(2)
        + (n.translation_per_radian * d2).powi(2))
    .sqrt();
    let x = c * ax - s * ay + sxy * g();
    let y = s * ax + c * ay + sxy * g();
    Location::new(x, y, h + eps + d2 + e2)
}

/// The sample covariance of `d_u = ⊖û ⊕ u`, whitened by the model's covariance: its
/// eigenvalues (all 1 for a perfect model).
fn whitened_eigenvalues(
    u: &Location,
    n: &OdometryNoise,
    samples: usize,
    seed: u64,
) -> Vector3<f64> {
    let q = n.covariance(u);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut s = Matrix3::zeros();
    for _ in 0..samples {
        let du = u.relative(&sample(u, n, &mut rng));
        let e = Vector3::new(du.x, du.y, du.phi);
        s += e * e.transpose();
    }
    s /= samples as f64;
    let l = q
        .cholesky()
        .expect("the model's covariance is positive definite")
        .l();
    let li = l.try_inverse().expect("invertible Cholesky factor");
    SymmetricEigen::new(li * s * li.transpose()).eigenvalues
}

#[test]
fn sampled_motions_have_the_reported_covariance() {
    let n = noise();
    let cases = [
        ("straight", Location::new(0.6, 0.0, 0.0)),
        (
            "turn then drive",
            Location::new(0.0, 0.55, std::f64::consts::FRAC_PI_2),
        ),
        (
            "drive then turn",
            Location::new(0.5, 0.0, -std::f64::consts::FRAC_PI_2),
        ),
        ("diagonal", Location::new(0.4, 0.3, 0.2)),
        ("backwards", Location::new(-0.5, 0.05, 0.1)),
        ("rotation in place", Location::new(0.0, 0.0, 1.2)),
    ];
    // 40 000 samples: each whitened variance is within ≈ 2.5 % (3.5σ) of 1; the model is
    // linearised, so the noise above is kept at realistic, small values.
    for (i, (name, u)) in cases.iter().enumerate() {
        let ev = whitened_eigenvalues(u, &n, 40_000, 7 + i as u64);
        for v in ev.iter() {
            assert!(
                (0.96..=1.04).contains(v),
                "{name}: whitened sample covariance eigenvalues {ev:?}"
            );
        }
    }
}

#[test]
fn a_straight_step_has_the_stated_heading_variance() {
    let n = noise();
    let d = 0.6;
    let q = n.covariance(&Location::new(d, 0.0, 0.0));
    let want = (n.rotation_per_metre * d).powi(2) + n.rotation_floor.powi(2);
    assert!((q[(2, 2)] - want).abs() < 1e-15, "{} vs {want}", q[(2, 2)]);
    // The arc: the lateral error is d/2 per radian of heading error, fully correlated with it
    // but for the floors.
    let lateral = (0.5 * d * n.rotation_per_metre * d).powi(2)
        + (d * n.rotation_floor).powi(2) / 2.0
        + n.translation_floor.powi(2);
    assert!(
        (q[(1, 1)] - lateral).abs() < 1e-12,
        "{} vs {lateral}",
        q[(1, 1)]
    );
    let along = (n.translation_per_metre * d).powi(2) + n.translation_floor.powi(2);
    assert!((q[(0, 0)] - along).abs() < 1e-15);
}

proptest! {
    #[test]
    fn covariance_is_symmetric_positive_definite(
        x in -2.0f64..2.0, y in -2.0f64..2.0, phi in -3.1f64..3.1,
    ) {
        let q = noise().covariance(&Location::new(x, y, phi));
        prop_assert!((q - q.transpose()).abs().max() < 1e-15);
        prop_assert!(q.iter().all(|v| v.is_finite()));
        let ev = SymmetricEigen::new(q).eigenvalues;
        prop_assert!(ev.min() > 0.0, "eigenvalues {ev:?}");
    }
}
