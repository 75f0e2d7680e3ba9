//! Behaviour of entities, pairings and segments on hand-built cases.

use approx::assert_relative_eq;
use cps_spmodel::{
    EntityKind, Line, Location, Pairing, Segment, UncertainLocation, point_entity,
    point_from_entity,
};
use nalgebra::{DMatrix, Matrix2, Vector2};
use std::f64::consts::{FRAC_PI_2, PI};

#[test]
fn bindings_have_the_documented_shape() {
    let b = EntityKind::Point.binding();
    assert_eq!(
        b,
        DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    );
    let b = EntityKind::Edge.binding();
    assert_eq!(
        b,
        DMatrix::from_row_slice(2, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    );
    assert_eq!(EntityKind::Robot.binding(), DMatrix::identity(3, 3));
}

#[test]
fn consistent_entities_give_zero_constraints() {
    let x_wr = Location::new(2.0, 1.0, 0.3);
    // A wall segment seen from the robot, and the same wall in the map with its reference
    // shifted along the wall (the symmetry): edge–edge constraint is zero.
    let x_re = Location::new(3.0, 0.5, 1.2);
    let x_wg = x_wr.compose(&x_re).compose(&Location::new(-1.7, 0.0, 0.0));
    let p = Pairing::observed(&x_wr, EntityKind::Edge, &x_re, EntityKind::Edge, &x_wg).unwrap();
    assert!(p.f.norm() < 1e-12, "{}", p.f);
    // A ray through a map point.
    let x_wp = x_wr.compose(&x_re).compose(&Location::new(4.0, 0.0, 0.9));
    let p = Pairing::observed(&x_wr, EntityKind::Edge, &x_re, EntityKind::Point, &x_wp).unwrap();
    assert!(p.f.norm() < 1e-12);
    assert!(p.in_front());
    // The point behind the camera satisfies the line constraint but is not in front.
    let x_back = x_wr.compose(&x_re).compose(&Location::new(-4.0, 0.0, 0.0));
    let p = Pairing::observed(&x_wr, EntityKind::Edge, &x_re, EntityKind::Point, &x_back).unwrap();
    assert!(p.f.norm() < 1e-12);
    assert!(!p.in_front());
    // Two points with different (irrelevant) orientations.
    let x_wq = x_wr.compose(&x_re).compose(&Location::new(0.0, 0.0, 2.0));
    let p = Pairing::observed(&x_wr, EntityKind::Point, &x_re, EntityKind::Point, &x_wq).unwrap();
    assert!(p.f.norm() < 1e-12);
}

#[test]
fn inconsistent_entities_give_the_offset() {
    // Ray along world x from the origin, point 0.1 m to its left at 5 m.
    let p = Pairing::direct(
        EntityKind::Edge,
        &Location::identity(),
        EntityKind::Point,
        &Location::new(5.0, 0.1, 0.0),
    )
    .unwrap();
    assert_relative_eq!(p.f[0], 0.1, epsilon = 1e-12);
    // Edges at angle π apart are not compatible (orientation is part of the edge).
    let p = Pairing::direct(
        EntityKind::Edge,
        &Location::identity(),
        EntityKind::Edge,
        &Location::new(0.0, 0.0, PI),
    )
    .unwrap();
    assert_relative_eq!(p.f[1].abs(), PI, epsilon = 1e-12);
}

#[test]
fn mahalanobis_of_a_ray_point_pairing() {
    // Bearing σ = 0.01 rad at 5 m ⇒ σ_y ≈ 0.05 m; an offset of 0.1 m is 2σ ⇒ D² = 4.
    let p = Pairing::direct(
        EntityKind::Edge,
        &Location::identity(),
        EntityKind::Point,
        &Location::new(5.0, 0.1, 0.0),
    )
    .unwrap();
    let c_e = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1e-4]);
    let c_g = DMatrix::zeros(2, 2);
    let d2 = p.mahalanobis_independent(None, &c_g, &c_e).unwrap();
    assert_relative_eq!(
        d2,
        0.1f64.powi(2) / (5.0f64.hypot(0.1).powi(2) * 1e-4),
        epsilon = 0.05
    );
}

#[test]
fn segments_extend_and_keep_their_line() {
    let mut s = Segment::from_endpoints(
        Vector2::new(0.0, 1.0),
        Vector2::new(2.0, 1.0),
        DMatrix::identity(2, 2) * 1e-4,
    )
    .unwrap();
    assert_relative_eq!(s.length(), 2.0, epsilon = 1e-12);
    let other = Segment::from_endpoints(
        Vector2::new(1.5, 1.0),
        Vector2::new(3.5, 1.0),
        DMatrix::identity(2, 2),
    )
    .unwrap();
    s.extend_with(&other);
    assert_relative_eq!(s.length(), 3.5, epsilon = 1e-12);
    let (a, b) = s.endpoints();
    assert_relative_eq!(a, Vector2::new(0.0, 1.0), epsilon = 1e-12);
    assert_relative_eq!(b, Vector2::new(3.5, 1.0), epsilon = 1e-12);
    let cov = s.edge.cov.clone();
    s.move_reference(0.75);
    let (a2, b2) = s.endpoints();
    assert_relative_eq!(a2, a, epsilon = 1e-12);
    assert_relative_eq!(b2, b, epsilon = 1e-12);
    assert_eq!(s.edge.cov, cov);
    // endpoints in another reference
    let x_vw = Location::new(1.0, 0.0, FRAC_PI_2);
    let (av, _) = s.endpoints_in(&x_vw);
    assert_relative_eq!(av, Vector2::new(0.0, 0.0), epsilon = 1e-12);
}

#[test]
fn line_and_edge_round_trip() {
    let cov = Matrix2::new(1e-4, 2e-5, 2e-5, 3e-4);
    let line = Line {
        rho: 2.0,
        alpha: 0.4,
        cov,
    };
    for t in [-2.0, 0.0, 1.5] {
        let e = line.to_edge(t).unwrap();
        let back = Line::from_edge(&e).unwrap();
        assert_relative_eq!(back.rho, 2.0, epsilon = 1e-12);
        assert_relative_eq!(back.alpha, 0.4, epsilon = 1e-12);
        assert_relative_eq!(back.cov, cov, epsilon = 1e-15);
    }
    let neg = Line {
        rho: -1.0,
        alpha: 0.0,
        cov,
    }
    .normalized();
    assert_relative_eq!(neg.rho, 1.0);
    assert_relative_eq!(neg.alpha, PI);
}

#[test]
fn point_entity_round_trip() {
    let cov = Matrix2::new(4e-4, 1e-4, 1e-4, 2e-4);
    let e = point_entity(Vector2::new(1.0, -2.0), cov).unwrap();
    let (p, c) = point_from_entity(&e).unwrap();
    assert_relative_eq!(p, Vector2::new(1.0, -2.0));
    assert_relative_eq!(c, cov, epsilon = 1e-18);
    // rotated entity frame: the reference-frame covariance is rotated back
    let mut r = e.clone();
    r.loc.phi = 0.7;
    let (s, c_) = 0.7f64.sin_cos();
    let rot = Matrix2::new(c_, s, -s, c_); // R(−0.7)
    r.cov = nalgebra::DMatrix::from_fn(2, 2, |i, j| (rot * cov * rot.transpose())[(i, j)]);
    let (_, c2) = point_from_entity(&r).unwrap();
    assert_relative_eq!(c2, cov, epsilon = 1e-15);
}

#[test]
fn uncertain_location_serde_round_trip() {
    let e = UncertainLocation::centered(
        Location::new(1.0, 2.0, 0.5),
        EntityKind::Edge,
        DMatrix::identity(2, 2) * 1e-3,
    )
    .unwrap();
    let s = serde_json::to_string(&e).unwrap();
    let back: UncertainLocation = serde_json::from_str(&s).unwrap();
    assert_eq!(e, back);
}
