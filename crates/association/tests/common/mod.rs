//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use cps_association::{EntityModel, MapFeature};
use cps_spmodel::{EntityKind, Location, UncertainLocation, point_entity};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

/// Robot covariance diag(σxy², σxy², σφ²).
pub fn robot_cov(sigma_xy: f64, sigma_phi: f64) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_vec(vec![
        sigma_xy * sigma_xy,
        sigma_xy * sigma_xy,
        sigma_phi * sigma_phi,
    ]))
}

/// A localisation scene (monocular-EIF style: the state is the robot only) with a priori
/// map points of σ `sigma_map` and point observations of σ `sigma_obs`, seen from the
/// true robot `x_wr_true` while the estimate is `x_wr`.
pub fn point_scene(
    x_wr: Location,
    x_wr_true: Location,
    map: &[Vector2<f64>],
    observed: &[Vector2<f64>],
    sigma_map: f64,
    sigma_obs: f64,
) -> EntityModel {
    let c_obs = Matrix2::identity() * sigma_obs * sigma_obs;
    let c_map = Matrix2::identity() * sigma_map * sigma_map;
    let observations = observed
        .iter()
        .map(|w| point_entity(x_wr_true.inverse_transform_point(w), c_obs).unwrap())
        .collect();
    let features = map
        .iter()
        .map(|m| MapFeature::a_priori(point_entity(*m, c_map).unwrap()))
        .collect();
    EntityModel::new(x_wr, Some(0), observations, features, 3).unwrap()
}

/// A centred entity.
pub fn entity(x: f64, y: f64, phi: f64, kind: EntityKind, sigmas: &[f64]) -> UncertainLocation {
    let c = DMatrix::from_diagonal(&DVector::from_iterator(
        sigmas.len(),
        sigmas.iter().map(|s| s * s),
    ));
    UncertainLocation::centered(Location::new(x, y, phi), kind, c).unwrap()
}

pub fn v2(x: f64, y: f64) -> Vector2<f64> {
    Vector2::new(x, y)
}

/// Exhaustive search with JCBB's definition (every prefix, in observation order, jointly
/// compatible; most pairings, then smallest D²): (pairings, D²) of the optimum.
pub fn exhaustive(
    compat: &cps_association::CompatibilityMatrix,
    p: &DMatrix<f64>,
    gate: &cps_association::ChiSquareGate,
) -> (usize, f64) {
    fn rec(
        i: usize,
        compat: &cps_association::CompatibilityMatrix,
        p: &DMatrix<f64>,
        gate: &cps_association::ChiSquareGate,
        pairs: &mut Vec<(usize, usize)>,
        best: &mut (usize, f64),
    ) {
        if i == compat.num_observations() {
            let (d2, _) = compat.joint_d2(p, pairs).unwrap();
            if pairs.len() > best.0 || (pairs.len() == best.0 && d2 < best.1) {
                *best = (pairs.len(), d2);
            }
            return;
        }
        rec(i + 1, compat, p, gate, pairs, best);
        for c in compat.candidates(i) {
            if pairs.iter().any(|&(_, j)| j == c.feature) {
                continue;
            }
            pairs.push((i, c.feature));
            let (d2, dim) = compat.joint_d2(p, pairs).unwrap();
            if gate.accepts(d2, dim) {
                rec(i + 1, compat, p, gate, pairs, best);
            }
            pairs.pop();
        }
    }
    let mut best = (0, f64::INFINITY);
    rec(0, compat, p, gate, &mut Vec::new(), &mut best);
    if best.0 == 0 {
        best.1 = 0.0;
    }
    best
}
