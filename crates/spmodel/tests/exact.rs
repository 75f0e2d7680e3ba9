#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Hand-computed values: distances, relative locations with strongly correlated inputs,
//! and the robot term of the independent Mahalanobis distance. Tolerances elsewhere in the
//! workspace are written as `distance(..) < ε`; these tests make sure `distance` itself is
//! what it says, so those assertions cannot pass vacuously.

use cps_spmodel::*;
use nalgebra::{DMatrix, DVector, Matrix3, Vector2};
use std::f64::consts::PI;

fn close(a: f64, b: f64, eps: f64) {
    assert!((a - b).abs() <= eps, "{a} vs {b}");
}

#[test]
fn distance_and_difference_by_hand() {
    let a = Location::new(1.0, 2.0, 0.25);
    let b = Location::new(4.0, 6.0, -0.25);
    // √(3² + 4²) + |0.5|.
    close(a.distance(&b), 5.5, 1e-15);
    close(b.distance(&a), 5.5, 1e-15);
    close(a.distance(&a), 0.0, 0.0);
    // Angles wrap: 3.1 and −3.1 are 2π − 6.2 apart.
    let c = Location::new(0.0, 0.0, 3.1);
    let d = Location::new(0.0, 0.0, -3.1);
    close(c.distance(&d), 2.0 * PI - 6.2, 1e-12);
    let e = b.difference(&a);
    close(e[0], 3.0, 1e-15);
    close(e[1], 4.0, 1e-15);
    close(e[2], -0.5, 1e-15);
    let w = d.difference(&c);
    close(w[2], 2.0 * PI - 6.2, 1e-12);
    // Only the translation, or only the angle.
    close(
        Location::new(0.0, -2.0, 0.0).distance(&Location::identity()),
        2.0,
        1e-15,
    );
    close(
        Location::new(0.0, 0.0, -0.7).distance(&Location::identity()),
        0.7,
        1e-15,
    );
}

#[test]
fn compose_inverse_relative_by_hand() {
    let a = Location::new(1.0, 2.0, PI / 2.0);
    let b = Location::new(3.0, 0.0, PI / 4.0);
    // a ⊕ b: rotate (3, 0) by 90° → (0, 3), plus (1, 2).
    let ab = a.compose(&b);
    close(ab.x, 1.0, 1e-12);
    close(ab.y, 5.0, 1e-12);
    close(ab.phi, 3.0 * PI / 4.0, 1e-12);
    // ⊖a = (−Rᵀt, −φ) = (−2, 1, −90°).
    let ia = a.inverse();
    close(ia.x, -2.0, 1e-12);
    close(ia.y, 1.0, 1e-12);
    close(ia.phi, -PI / 2.0, 1e-12);
    let r = a.relative(&ab);
    assert!(r.distance(&b) < 1e-12);
    let p = a.transform_point(&Vector2::new(3.0, 0.0));
    close(p.x, 1.0, 1e-12);
    close(p.y, 5.0, 1e-12);
    let q = a.inverse_transform_point(&p);
    close(q.x, 3.0, 1e-12);
    close(q.y, 0.0, 1e-12);
    close(normalize_angle(3.0 * PI), PI, 1e-12);
    close(normalize_angle(-3.5 * PI), PI / 2.0, 1e-12);
}

fn robot(x: f64, y: f64, phi: f64, c: Matrix3<f64>) -> UncertainLocation {
    UncertainLocation::centered(
        Location::new(x, y, phi),
        EntityKind::Robot,
        DMatrix::from_fn(3, 3, |i, j| c[(i, j)]),
    )
    .unwrap()
}

#[test]
fn relative_location_of_fully_correlated_entities_is_exact() {
    // The same uncertain location twice, fully correlated (cross = C): the relative
    // location is exactly the identity, with zero covariance. Without the cross term it
    // would be 2C.
    let c = Matrix3::new(0.04, 0.01, 0.002, 0.01, 0.09, -0.003, 0.002, -0.003, 0.01);
    let a = robot(1.0, -2.0, 0.7, c);
    let cross = a.cov.clone();
    let r = a.relative_to(&a, Some(&cross)).unwrap();
    assert!(r.loc.distance(&Location::identity()) < 1e-12);
    assert!(r.cov.amax() < 1e-12, "{}", r.cov);
    let ind = a.relative_to(&a, None).unwrap();
    assert!((&ind.cov - 2.0 * &a.cov).amax() < 1e-12, "{}", ind.cov);
    // Anti-correlated (cross = −C): 4C.
    let anti = a.relative_to(&a, Some(&(-&cross))).unwrap();
    assert!((&anti.cov - 4.0 * &a.cov).amax() < 1e-12);
}

#[test]
fn relative_location_covariance_matches_the_linear_formula() {
    // Strongly correlated E and G (correlation 0.9 in every component): the covariance
    // is J_E C_E J_Eᵀ + C_G + J_E C_EG + C_GE J_Eᵀ with J_E = −J(⊖x̂_EG).
    let ce = Matrix3::new(0.04, 0.0, 0.0, 0.0, 0.04, 0.0, 0.0, 0.0, 0.01);
    let cg = ce;
    let cross = 0.9 * ce;
    let e = robot(0.5, 0.3, 0.2, ce);
    let g = robot(3.0, 1.0, -0.4, cg);
    let cross_d = DMatrix::from_fn(3, 3, |i, j| cross[(i, j)]);
    let r = e.relative_to(&g, Some(&cross_d)).unwrap();
    let x_eg = e.loc.relative(&g.loc);
    assert!(r.loc.distance(&x_eg) < 1e-15);
    let j = -differential_jacobian(&x_eg.inverse());
    let want = j * ce * j.transpose() + cg + j * cross + cross.transpose() * j.transpose();
    for i in 0..3 {
        for k in 0..3 {
            close(r.cov[(i, k)], want[(i, k)], 1e-12);
        }
    }
    // The correlation matters: independent inputs give a clearly larger covariance.
    let ind = e.relative_to(&g, None).unwrap();
    assert!(
        ind.cov.trace() > 1.5 * r.cov.trace(),
        "{} vs {}",
        ind.cov,
        r.cov
    );
    // Composition through an uncertain reference, with the same correlation.
    let l = e.compose_uncertain(&g, Some(&cross_d)).unwrap();
    let jr = differential_jacobian(&g.loc.inverse());
    let want_c = jr * ce * jr.transpose() + cg + jr * cross + cross.transpose() * jr.transpose();
    for i in 0..3 {
        for k in 0..3 {
            close(l.cov[(i, k)], want_c[(i, k)], 1e-12);
        }
    }
    assert!(l.loc.distance(&e.loc.compose(&g.loc)) < 1e-15);
}

#[test]
fn independent_mahalanobis_counts_the_robot() {
    // A ray at the camera against a map point 4 m ahead and 0.1 m to the side.
    let x_wr = Location::new(0.0, 0.0, 0.0);
    let x_re = Location::new(0.0, 0.0, 0.0);
    let x_wg = Location::new(4.0, 0.1, 0.0);
    let p = Pairing::observed(&x_wr, EntityKind::Edge, &x_re, EntityKind::Point, &x_wg).unwrap();
    assert_eq!(p.dim(), 1);
    close(p.f[0], 0.1, 1e-12);
    let c_g = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-4, 1e-4]));
    let c_e = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-6, 1e-6]));
    let c_r = DMatrix::from_diagonal(&DVector::from_vec(vec![0.01, 0.01, 0.001]));
    let s_no = (&p.h_g * &c_g * p.h_g.transpose() + &p.g_e * &c_e * p.g_e.transpose())[(0, 0)];
    let s_r = s_no + (&p.h_r * &c_r * p.h_r.transpose())[(0, 0)];
    let d2_no = p.mahalanobis_independent(None, &c_g, &c_e).unwrap();
    let d2_r = p.mahalanobis_independent(Some(&c_r), &c_g, &c_e).unwrap();
    close(d2_no, 0.01 / s_no, 1e-9 * d2_no);
    close(d2_r, 0.01 / s_r, 1e-9 * d2_r);
    // The robot's lateral σ of 0.1 m and heading σ of 1.8° at 4 m dominate: D² drops by
    // more than ten times.
    assert!(d2_r * 10.0 < d2_no, "{d2_r} vs {d2_no}");
    // Hand value of the robot term: the ray's lateral offset moves with y_R (−1) and with
    // φ_R (−x_RG = −4, plus y·… terms that vanish for a point straight ahead up to 0.1 m).
    let hr = &p.h_r;
    close(hr[(0, 1)].abs(), 1.0, 0.05);
    close(hr[(0, 2)].abs(), 4.0, 0.1);
}
