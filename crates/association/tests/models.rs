#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The SPmodel pairing model: Jacobians against finite differences of the nonlinear
//! constraint, the block layout in the state, and the pre-gate's conservativeness.

mod common;

use approx::assert_relative_eq;
use common::entity;
use cps_association::{
    AssocError, ChiSquareGate, EntityModel, EntityModelOptions, MapFeature, PairingModel,
    innovation_covariance, mahalanobis,
};
use cps_spmodel::{EntityKind, Location, UncertainLocation, numerical_jacobian, pairing_rows};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// `d = Bᵀ p` as a location.
fn diff(kind: EntityKind, p: &[f64]) -> Location {
    UncertainLocation::differential(kind, &DVector::from_column_slice(p))
}

/// The nonlinear constraint of observation `o` seen from the robot with feature `g`, with
/// perturbations (`d_R`, `p_G`, `p_E`) applied.
fn constraint(
    x_wr: &Location,
    o: &UncertainLocation,
    g: &UncertainLocation,
    d_r: &[f64],
    p_g: &[f64],
    p_e: &[f64],
) -> DVector<f64> {
    let x_wr = x_wr.compose(&diff(EntityKind::Robot, d_r));
    let x_wg = g.loc.compose(&diff(g.kind, p_g));
    let x_re = o.loc.compose(&diff(o.kind, p_e));
    let x_eg = x_wr.compose(&x_re).relative(&x_wg).to_vector();
    let rows = pairing_rows(o.kind, g.kind).unwrap();
    DVector::from_iterator(
        rows.len(),
        rows.iter().map(|&r| {
            if r == 2 {
                cps_spmodel::normalize_angle(x_eg[r])
            } else {
                x_eg[r]
            }
        }),
    )
}

fn check_jacobians(o: UncertainLocation, g: UncertainLocation, in_state: bool) {
    let x_wr = Location::new(0.7, -0.4, 0.3);
    // State: [junk(2), robot(3), junk(1), feature(dof)] to exercise the offsets.
    let dg = g.kind.dof();
    let n = 2 + 3 + 1 + dg;
    let feature = if in_state {
        MapFeature::in_state(g.clone(), 6)
    } else {
        MapFeature::a_priori(g.clone())
    };
    let model = EntityModel::new(x_wr, Some(2), vec![o.clone()], vec![feature], n).unwrap();
    let lin = model.linearize(0, 0).unwrap().expect("pairing exists");
    let h = lin.dense_h(n);
    let (de, m) = (o.kind.dof(), lin.dim());
    // f at zero perturbation.
    let f0 = constraint(&x_wr, &o, &g, &[0.0; 3], &vec![0.0; dg], &vec![0.0; de]);
    assert_relative_eq!(lin.f, f0, epsilon = 1e-12);
    // d f / d state.
    let fx = |x: &DVector<f64>| {
        let p_g: Vec<f64> = if in_state {
            x.rows(6, dg).iter().copied().collect()
        } else {
            vec![0.0; dg]
        };
        constraint(&x_wr, &o, &g, &[x[2], x[3], x[4]], &p_g, &vec![0.0; de])
    };
    let h_num = numerical_jacobian(fx, &DVector::zeros(n), 1e-6);
    assert_relative_eq!(h, h_num, epsilon = 1e-6);
    // d f / d y, y = p_E (and p_G when the feature is outside the state).
    let ny = if in_state { de } else { de + dg };
    assert_eq!(lin.g.shape(), (m, ny));
    let fy = |y: &DVector<f64>| {
        let p_e: Vec<f64> = y.rows(0, de).iter().copied().collect();
        let p_g: Vec<f64> = if in_state {
            vec![0.0; dg]
        } else {
            y.rows(de, dg).iter().copied().collect()
        };
        constraint(&x_wr, &o, &g, &[0.0; 3], &p_g, &p_e)
    };
    let g_num = numerical_jacobian(fy, &DVector::zeros(ny), 1e-6);
    assert_relative_eq!(lin.g, g_num, epsilon = 1e-6);
    assert_eq!(lin.c_y.shape(), (ny, ny));
}

#[test]
fn point_point_jacobians() {
    let o = entity(2.0, 0.5, 0.0, EntityKind::Point, &[0.02, 0.02]);
    let g = entity(2.4, 1.6, 0.0, EntityKind::Point, &[0.01, 0.01]);
    check_jacobians(o.clone(), g.clone(), true);
    check_jacobians(o, g, false);
}

#[test]
fn ray_point_jacobians() {
    // A ray from a camera 0.2 m ahead of the robot, bearing 0.4 rad.
    let o = entity(0.2, 0.0, 0.4, EntityKind::Edge, &[0.0, 0.01]);
    let g = entity(3.0, 2.2, 0.0, EntityKind::Point, &[0.01, 0.01]);
    check_jacobians(o.clone(), g.clone(), true);
    check_jacobians(o, g, false);
}

#[test]
fn edge_edge_jacobians() {
    let o = entity(1.5, 1.0, 1.2, EntityKind::Edge, &[0.02, 0.01]);
    let g = entity(2.2, 2.1, 1.45, EntityKind::Edge, &[0.01, 0.005]);
    check_jacobians(o.clone(), g.clone(), true);
    check_jacobians(o, g, false);
}

#[test]
fn ray_point_behind_the_camera_is_impossible() {
    let o = entity(0.0, 0.0, 0.0, EntityKind::Edge, &[0.0, 0.01]);
    let behind = entity(-3.0, 0.0, 0.0, EntityKind::Point, &[0.01, 0.01]);
    let model = EntityModel::new(
        Location::identity(),
        Some(0),
        vec![o],
        vec![MapFeature::a_priori(behind)],
        3,
    )
    .unwrap();
    assert!(model.linearize(0, 0).unwrap().is_none());
    let p = common::robot_cov(0.3, 0.1);
    assert!(!model.pre_gate(0, 0, &p, &ChiSquareGate::default()));
    let lenient = model.clone().with_options(EntityModelOptions {
        require_in_front: false,
        pre_gate: false,
    });
    assert!(lenient.linearize(0, 0).unwrap().is_some());
    // (point, edge) does not pair: impossible, not an error.
    let pt = entity(1.0, 0.0, 0.0, EntityKind::Point, &[0.01, 0.01]);
    let wall = entity(1.0, 0.0, 0.0, EntityKind::Edge, &[0.01, 0.01]);
    let m2 = EntityModel::new(
        Location::identity(),
        Some(0),
        vec![pt],
        vec![MapFeature::a_priori(wall)],
        3,
    )
    .unwrap();
    assert!(m2.linearize(0, 0).unwrap().is_none());
}

#[test]
fn bad_input_is_an_error() {
    let o = entity(1.0, 0.0, 0.0, EntityKind::Point, &[0.01, 0.01]);
    let g = entity(1.0, 0.0, 0.0, EntityKind::Point, &[0.01, 0.01]);
    // Feature block beyond the state.
    let e = EntityModel::new(
        Location::identity(),
        Some(0),
        vec![o.clone()],
        vec![MapFeature::in_state(g.clone(), 2)],
        3,
    );
    assert!(matches!(e, Err(AssocError::InvalidModel { index: 0, .. })));
    // Not centred.
    let mut oc = o.clone();
    oc.pert[0] = 0.1;
    assert!(matches!(
        EntityModel::new(Location::identity(), Some(0), vec![oc], vec![], 3),
        Err(AssocError::InvalidModel { .. })
    ));
    let model = EntityModel::new(
        Location::identity(),
        Some(0),
        vec![o],
        vec![MapFeature::a_priori(g)],
        3,
    )
    .unwrap();
    let lin = model.linearize(0, 0).unwrap().unwrap();
    // NaN in P, P of the wrong size, index out of range.
    let mut p = common::robot_cov(0.3, 0.1);
    p[(1, 1)] = f64::NAN;
    assert!(matches!(
        innovation_covariance(&lin, &p, 0, 0),
        Err(AssocError::NonFinite { .. })
    ));
    let p2 = DMatrix::<f64>::identity(2, 2);
    assert!(matches!(
        innovation_covariance(&lin, &p2, 0, 0),
        Err(AssocError::BlockOutOfRange { .. }) | Err(AssocError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        model.linearize(1, 0),
        Err(AssocError::InvalidPairing { .. })
    ));
    // A singular S: everything exact.
    let exact = EntityModel::new(
        Location::identity(),
        None,
        vec![UncertainLocation::exact(
            Location::new(1.0, 0.0, 0.0),
            EntityKind::Point,
        )],
        vec![MapFeature::a_priori(UncertainLocation::exact(
            Location::new(1.0, 0.0, 0.0),
            EntityKind::Point,
        ))],
        0,
    )
    .unwrap();
    let lin = exact.linearize(0, 0).unwrap().unwrap();
    assert!(matches!(
        mahalanobis(&lin, &DMatrix::zeros(0, 0), 0, 0),
        Err(AssocError::Singular { .. })
    ));
}

fn kinds() -> impl Strategy<Value = (EntityKind, EntityKind)> {
    prop_oneof![
        Just((EntityKind::Point, EntityKind::Point)),
        Just((EntityKind::Edge, EntityKind::Point)),
        Just((EntityKind::Edge, EntityKind::Edge)),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// The pre-gate never drops a pair that passes the full gate.
    #[test]
    fn pre_gate_is_conservative(
        x_wr in cps_spmodel::strategies::location(3.0),
        (ek, gk) in kinds(),
        alpha in prop_oneof![Just(0.5), Just(0.05), Just(1e-4)],
        s_xy in 0.01f64..1.0, s_phi in 0.005f64..0.3, s_e in 0.001f64..0.2, s_g in 0.001f64..0.2,
        in_state in any::<bool>(),
        seeds in prop::collection::vec((cps_spmodel::strategies::location(6.0), cps_spmodel::strategies::small_location(1.0, 0.5)), 8),
    ) {
        let gate = ChiSquareGate::new(alpha).unwrap();
        // Observations: each map entity seen from the robot with an error; features: the map.
        let mut obs = Vec::new();
        let mut feats = Vec::new();
        for (k, (x_wg, err)) in seeds.iter().enumerate() {
            let g = UncertainLocation::centered(*x_wg, gk, DMatrix::identity(gk.dof(), gk.dof()) * s_g * s_g).unwrap();
            feats.push(if in_state { MapFeature::in_state(g, 3 + 2 * k) } else { MapFeature::a_priori(g) });
            let x_re = x_wr.relative(x_wg).compose(err);
            obs.push(UncertainLocation::centered(x_re, ek, DMatrix::identity(ek.dof(), ek.dof()) * s_e * s_e).unwrap());
        }
        let n = if in_state { 3 + 2 * seeds.len() } else { 3 };
        let model = EntityModel::new(x_wr, Some(0), obs, feats, n).unwrap();
        let mut p = DMatrix::<f64>::identity(n, n) * s_g * s_g;
        p[(0, 0)] = s_xy * s_xy; p[(1, 1)] = s_xy * s_xy; p[(2, 2)] = s_phi * s_phi;
        p[(0, 1)] = 0.3 * s_xy * s_xy; p[(1, 0)] = p[(0, 1)];
        if in_state { p[(0, 3)] = 0.2 * s_xy * s_g; p[(3, 0)] = p[(0, 3)]; }
        let all: Vec<usize> = (0..seeds.len()).collect();
        let batch = model.pre_gate_all(&all, &p, &gate);
        for (i, kept) in batch.iter().enumerate() {
            let single: Vec<usize> = (0..seeds.len()).filter(|&j| model.pre_gate(i, j, &p, &gate)).collect();
            prop_assert_eq!(kept, &single);
        }
        for i in 0..seeds.len() {
            for j in 0..seeds.len() {
                let Some(lin) = model.linearize(i, j).unwrap() else {
                    continue;
                };
                let Ok((d2, _)) = mahalanobis(&lin, &p, i, j) else { continue };
                if gate.accepts(d2, lin.dim()) {
                    prop_assert!(model.pre_gate(i, j, &p, &gate), "dropped a compatible pair: D²={d2}");
                }
            }
        }
    }
}
