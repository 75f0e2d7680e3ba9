//! Invalid input returns the documented error, never a panic.

use cps_spmodel::{
    EntityKind, Line, Location, Pairing, Segment, SpError, UncertainLocation, point_entity,
};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

#[test]
fn nan_location_is_rejected() {
    let r = UncertainLocation::centered(
        Location::new(f64::NAN, 0.0, 0.0),
        EntityKind::Point,
        DMatrix::identity(2, 2),
    );
    assert_eq!(r.unwrap_err(), SpError::NonFinite { what: "location" });
}

#[test]
fn wrong_covariance_size_is_rejected() {
    let r = UncertainLocation::centered(
        Location::identity(),
        EntityKind::Robot,
        DMatrix::identity(2, 2),
    );
    assert!(matches!(
        r,
        Err(SpError::DimensionMismatch {
            expected: 3,
            found: 2,
            ..
        })
    ));
}

#[test]
fn wrong_perturbation_size_is_rejected() {
    let r = UncertainLocation::new(
        Location::identity(),
        EntityKind::Edge,
        DVector::zeros(3),
        DMatrix::identity(2, 2),
    );
    assert!(matches!(
        r,
        Err(SpError::DimensionMismatch {
            what: "perturbation",
            ..
        })
    ));
}

#[test]
fn asymmetric_covariance_is_rejected() {
    let c = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
    let r = UncertainLocation::centered(Location::identity(), EntityKind::Point, c);
    assert!(matches!(r, Err(SpError::NotSymmetric { .. })));
}

#[test]
fn indefinite_covariance_is_rejected() {
    let c = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    let r = UncertainLocation::centered(Location::identity(), EntityKind::Point, c);
    assert!(matches!(r, Err(SpError::NotPositiveSemiDefinite { .. })));
}

#[test]
fn infinite_covariance_is_rejected() {
    let c = DMatrix::from_row_slice(2, 2, &[f64::INFINITY, 0.0, 0.0, 1.0]);
    let r = UncertainLocation::centered(Location::identity(), EntityKind::Edge, c);
    assert!(matches!(r, Err(SpError::NonFinite { .. })));
    assert!(point_entity(Vector2::new(0.0, f64::NAN), Matrix2::identity()).is_err());
}

#[test]
fn point_edge_pairing_is_unsupported() {
    let r = Pairing::direct(
        EntityKind::Point,
        &Location::identity(),
        EntityKind::Edge,
        &Location::identity(),
    );
    assert!(matches!(r, Err(SpError::UnsupportedPairing { .. })));
}

#[test]
fn nan_pairing_is_rejected() {
    let r = Pairing::direct(
        EntityKind::Edge,
        &Location::new(f64::NAN, 0.0, 0.0),
        EntityKind::Edge,
        &Location::identity(),
    );
    assert!(matches!(r, Err(SpError::NonFinite { .. })));
}

#[test]
fn singular_innovation_is_reported() {
    let p = Pairing::direct(
        EntityKind::Point,
        &Location::identity(),
        EntityKind::Point,
        &Location::new(1.0, 0.0, 0.0),
    )
    .unwrap();
    let z = DMatrix::zeros(2, 2);
    assert!(matches!(
        p.mahalanobis_independent(None, &z, &z),
        Err(SpError::Singular { .. })
    ));
}

#[test]
fn bad_extents_are_rejected() {
    let c = DMatrix::identity(2, 2);
    assert!(matches!(
        Segment::new(Location::identity(), c.clone(), 1.0, 0.0),
        Err(SpError::InvalidExtent { .. })
    ));
    assert!(Segment::new(Location::identity(), c.clone(), f64::NAN, 0.0).is_err());
    assert!(Segment::from_endpoints(Vector2::new(1.0, 1.0), Vector2::new(1.0, 1.0), c).is_err());
}

#[test]
fn line_with_nan_is_rejected() {
    let l = Line {
        rho: f64::NAN,
        alpha: 0.0,
        cov: Matrix2::identity(),
    };
    assert!(l.to_edge(0.0).is_err());
}
