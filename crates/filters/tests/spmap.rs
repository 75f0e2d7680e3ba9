//! The SPmap: equivalence with a dense EKF, the Jacobians of prediction and feature
//! addition against numerical ones, re-observation, long-run positive definiteness,
//! feature removal, extents, serialisation and bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use approx::assert_relative_eq;
use common::{SimConfig, run, run_with};
use cps_filters::{
    CovarianceForm, Extent, FilterError, GaussianState, ImplicitMeasurement, ObservedEntity,
    PairingObs, SpMap, SpMapOptions, ekf_predict, ekf_update, odometry_jacobian,
};
use cps_spmodel::{EntityKind, Location, UncertainLocation, numerical_jacobian};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector2, Vector3};
use proptest::prelude::*;

fn q() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1e-3, 2e-3, 5e-4))
}

/// A small map with correlated robot and features, and a batch of pairings for it.
fn small_map() -> (SpMap, Vec<PairingObs>) {
    let cfg = SimConfig {
        steps: 8,
        ..SimConfig::default()
    };
    let r = run(&cfg, 3);
    let map = r.map;
    // Re-observe three features, slightly off their estimates.
    let obs = [0usize, 3, map.len() - 1]
        .iter()
        .enumerate()
        .map(|(k, &g)| {
            let f = map.feature(g).unwrap();
            let x_re =
                map.robot()
                    .relative(&f.loc)
                    .compose(&Location::new(0.02 * k as f64, -0.01, 0.005));
            let c = DMatrix::identity(2, 2) * 1e-3;
            PairingObs {
                feature: g,
                observed: ObservedEntity::new(x_re, f.kind, c, None).unwrap(),
            }
        })
        .collect();
    (map, obs)
}

#[test]
fn update_equals_dense_ekf_then_centering() {
    let (map, obs) = small_map();
    let n = map.state_dim();
    // The dense EKF with the full H.
    let meas: Vec<_> = obs
        .iter()
        .map(|o| {
            let p = map.pairing(o).unwrap();
            let off = map.feature_offset(o.feature).unwrap();
            let mut h = DMatrix::zeros(p.dim(), n);
            h.columns_mut(0, 3).copy_from(&p.h_r);
            h.columns_mut(off, p.h_g.ncols()).copy_from(&p.h_g);
            ImplicitMeasurement::new(p.f.clone(), h, p.g_e.clone(), o.observed.cov.clone()).unwrap()
        })
        .collect();
    let mut dense = GaussianState::new(DVector::zeros(n), map.covariance().clone()).unwrap();
    let rep_dense = ekf_update(&mut dense, &meas, CovarianceForm::Joseph).unwrap();
    // Centre every block with cps-spmodel's own centering.
    let mut jac = DMatrix::zeros(n, n);
    let mut robot =
        UncertainLocation::centered(map.robot(), EntityKind::Robot, DMatrix::zeros(3, 3)).unwrap();
    robot.pert = dense.mean.rows(0, 3).into_owned();
    jac.view_mut((0, 0), (3, 3))
        .copy_from(&UncertainLocation::centering_jacobian(
            EntityKind::Robot,
            &robot.pert,
        ));
    let robot_loc = robot.estimated_location();
    let mut locs = Vec::new();
    for (i, f) in map.features().iter().enumerate() {
        let off = map.feature_offset(i).unwrap();
        let d = f.kind.dof();
        let p = dense.mean.rows(off, d).into_owned();
        jac.view_mut((off, off), (d, d))
            .copy_from(&UncertainLocation::centering_jacobian(f.kind, &p));
        locs.push(f.loc.compose(&UncertainLocation::differential(f.kind, &p)));
    }
    let expected = &jac * &dense.cov * jac.transpose();
    for form in [CovarianceForm::Symmetric, CovarianceForm::Joseph] {
        let mut m = map.clone().with_options(SpMapOptions {
            covariance_form: form,
        });
        let rep = m.update(&obs).unwrap();
        assert_eq!(rep.dim, rep_dense.dim);
        assert_relative_eq!(rep.mahalanobis2, rep_dense.mahalanobis2, epsilon = 1e-9);
        assert!(m.robot().distance(&robot_loc) < 1e-12);
        for (i, l) in locs.iter().enumerate() {
            assert!(m.feature(i).unwrap().loc.distance(l) < 1e-12);
        }
        assert_relative_eq!(m.covariance(), &expected, epsilon = 1e-12);
        assert_eq!(
            m.covariance(),
            m.covariance().transpose(),
            "exactly symmetric"
        );
    }
    // The joint innovation is the one the update used.
    let inn = map.joint_innovation(&obs).unwrap();
    assert_relative_eq!(inn.mahalanobis2, rep_dense.mahalanobis2, epsilon = 1e-9);
    let one = map.innovation(&obs[0]).unwrap();
    let joint_one = map.joint_innovation(&obs[..1]).unwrap();
    assert_relative_eq!(one.s, joint_one.s, epsilon = 1e-15);
}

#[test]
fn prediction_touches_only_robot_rows_and_equals_dense() {
    let (map, _) = small_map();
    let n = map.state_dim();
    let u = Location::new(0.4, 0.1, -0.2);
    let mut m = map.clone();
    m.predict(u, q()).unwrap();
    let mut f = DMatrix::identity(n, n);
    let fr = odometry_jacobian(&u);
    f.view_mut((0, 0), (3, 3))
        .copy_from(&DMatrix::from_fn(3, 3, |i, j| fr[(i, j)]));
    let mut qf = DMatrix::zeros(n, n);
    qf.view_mut((0, 0), (3, 3))
        .copy_from(&DMatrix::from_fn(3, 3, |i, j| q()[(i, j)]));
    let mut dense = GaussianState::new(DVector::zeros(n), map.covariance().clone()).unwrap();
    ekf_predict(&mut dense, DVector::zeros(n), &f, &qf).unwrap();
    assert_relative_eq!(m.covariance(), &dense.cov, epsilon = 1e-14);
    assert_eq!(
        m.covariance().view((3, 3), (n - 3, n - 3)),
        map.covariance().view((3, 3), (n - 3, n - 3))
    );
    assert!(m.robot().distance(&map.robot().compose(&u)) < 1e-15);
}

proptest! {
    /// F = ∂d_Rk/∂d_Rk−1 for x̂ ⊕ d ⊕ û = (x̂ ⊕ û) ⊕ d_Rk.
    #[test]
    fn odometry_jacobian_matches_numerical(
        x in cps_spmodel::strategies::location(5.0),
        u in cps_spmodel::strategies::location(1.0),
    ) {
        let x_new = x.compose(&u);
        let g = |d: &DVector<f64>| {
            let r = x_new.relative(&x.compose(&Location::new(d[0], d[1], d[2])).compose(&u));
            DVector::from_vec(vec![r.x, r.y, r.phi])
        };
        let num = numerical_jacobian(g, &DVector::zeros(3), 1e-6);
        let f = odometry_jacobian(&u);
        for i in 0..3 {
            for j in 0..3 {
                prop_assert!((num[(i, j)] - f[(i, j)]).abs() < 1e-6, "{num} vs {f}");
            }
        }
    }

    /// The cross-covariance of a new feature: p_G = J_GR d_R + p_E, checked numerically.
    #[test]
    fn new_feature_covariance_matches_numerical_jacobian(
        x_wr in cps_spmodel::strategies::location(5.0),
        x_re in cps_spmodel::strategies::location(4.0),
        edge in any::<bool>(),
    ) {
        let kind = if edge { EntityKind::Edge } else { EntityKind::Point };
        let c_r = Matrix3::new(4e-3, 1e-3, 2e-4, 1e-3, 3e-3, -1e-4, 2e-4, -1e-4, 1e-3);
        let mut map = SpMap::new(x_wr, c_r).unwrap();
        let c_e = DMatrix::from_row_slice(2, 2, &[2e-3, 5e-4, 5e-4, 1e-3]);
        let g = map.add_feature(&ObservedEntity::new(x_re, kind, c_e.clone(), None).unwrap()).unwrap();
        let x_wg = map.feature(g).unwrap().loc;
        prop_assert!(x_wg.distance(&x_wr.compose(&x_re)) < 1e-12);
        // p_G as a function of (d_R, p_E).
        let fun = |v: &DVector<f64>| {
            let d_r = Location::new(v[0], v[1], v[2]);
            let d_e = UncertainLocation::differential(kind, &v.rows(3, 2).into_owned());
            let x_true = x_wr.compose(&d_r).compose(&x_re).compose(&d_e);
            common::entity_error(kind, &x_wg, &x_true)
        };
        let j = numerical_jacobian(fun, &DVector::zeros(5), 1e-6);
        let mut c = DMatrix::zeros(5, 5);
        c.view_mut((0, 0), (3, 3)).copy_from(&DMatrix::from_fn(3, 3, |i, k| c_r[(i, k)]));
        c.view_mut((3, 3), (2, 2)).copy_from(&c_e);
        let c_gg = &j * &c * j.transpose();
        let c_rg = DMatrix::from_fn(3, 3, |i, k| c_r[(i, k)]) * j.columns(0, 3).transpose();
        prop_assert!((map.feature_cov(g).unwrap() - &c_gg).abs().max() < 1e-8);
        prop_assert!((map.robot_feature_cross(g).unwrap() - &c_rg).abs().max() < 1e-8);
    }
}

#[test]
fn reobserving_a_feature_reduces_uncertainty_of_correlated_features() {
    let c = Matrix2::identity() * 1e-4;
    // The world frame is the initial robot frame: A is seen from an exactly known pose.
    let mut map = SpMap::new(Location::identity(), Matrix3::zeros()).unwrap();
    let a = map
        .add_feature(&ObservedEntity::point(Vector2::new(2.0, 1.0), c).unwrap())
        .unwrap();
    // The robot drifts, then sees a wall B: B inherits (and correlates with) the drift.
    for _ in 0..5 {
        map.predict(Location::new(0.3, 0.0, 0.05), q()).unwrap();
    }
    let wall = ObservedEntity::new(
        Location::new(0.0, -2.0, 0.0),
        EntityKind::Edge,
        DMatrix::from_fn(2, 2, |i, j| c[(i, j)]),
        None,
    )
    .unwrap();
    let b = map.add_feature(&wall).unwrap();
    assert!(map.robot_feature_cross(b).unwrap().abs().max() > 1e-4);
    map.predict(Location::new(0.1, 0.0, 0.0), q() * 1e-2)
        .unwrap();
    let cb_before = map.feature_cov(b).unwrap();
    let cr_before = map.robot_cov();
    // See A again, only A: the robot is corrected, and B through its correlation.
    let x_re = map.robot().relative(&map.feature(a).unwrap().loc);
    let obs = PairingObs {
        feature: a,
        observed: ObservedEntity::point(x_re.translation(), c).unwrap(),
    };
    map.update(&[obs]).unwrap();
    let cb_after = map.feature_cov(b).unwrap();
    let ratio = cb_after.determinant() / cb_before.determinant();
    eprintln!("det C_B after / before: {ratio:.3}");
    assert!(ratio < 0.5, "{ratio}");
    assert!(cb_after.trace() < cb_before.trace());
    // The reduction is a positive semi-definite decrease.
    let dec = (&cb_before - &cb_after).symmetric_eigenvalues();
    assert!(dec.iter().all(|v| *v > -1e-15), "{dec}");
    assert!(map.robot_cov().trace() < cr_before.trace());
}

#[test]
fn covariance_stays_symmetric_positive_definite_through_1000_updates() {
    for form in [CovarianceForm::Symmetric, CovarianceForm::Joseph] {
        let cfg = SimConfig {
            steps: 1000,
            n_points: 6,
            n_edges: 6,
            form,
            ..SimConfig::default()
        };
        let mut worst = f64::INFINITY;
        let mut updates = 0;
        run_with(&cfg, 11, |map, step| {
            let c = map.covariance();
            assert_eq!(c, c.transpose(), "asymmetric at step {step}");
            if !map.is_empty() && step > 0 {
                updates += 1;
                let scale = c.diagonal().max();
                let min = c.clone().symmetric_eigenvalues().min() / scale;
                worst = worst.min(min);
                assert!(min > 0.0, "not positive definite at step {step}: {min:e}");
                assert!(c.clone().cholesky().is_some());
            }
        });
        assert!(updates >= 1000);
        eprintln!("{form:?}: smallest relative eigenvalue over 1000 updates: {worst:e}");
    }
}

#[test]
fn removing_a_feature_marginalises_it() {
    let (map, obs) = small_map();
    let mut m = map.clone();
    let i = 2;
    let off = map.feature_offset(i).unwrap();
    let d = map.feature(i).unwrap().kind.dof();
    let removed = m.remove_feature(i).unwrap();
    assert_eq!(&removed, map.feature(i).unwrap());
    assert_eq!(m.len(), map.len() - 1);
    let expected = map
        .covariance()
        .clone()
        .remove_rows(off, d)
        .remove_columns(off, d);
    assert_eq!(m.covariance(), expected);
    assert_eq!(m.feature(i).unwrap(), map.feature(i + 1).unwrap());
    assert_eq!(m.feature_cov(i).unwrap(), map.feature_cov(i + 1).unwrap());
    // Pairings shift with the indices and still work.
    let shifted: Vec<_> = obs
        .into_iter()
        .filter(|o| o.feature != i)
        .map(|mut o| {
            if o.feature > i {
                o.feature -= 1;
            }
            o
        })
        .collect();
    m.update(&shifted).unwrap();
    assert!(matches!(
        m.remove_feature(m.len()),
        Err(FilterError::FeatureIndex { .. })
    ));
}

#[test]
fn segment_extent_grows_on_reobservation() {
    let mut map = SpMap::new(Location::identity(), Matrix3::identity() * 1e-6).unwrap();
    let c = DMatrix::identity(2, 2) * 1e-4;
    // A wall along x at y = 2, seen over x ∈ [−1, 1].
    let wall = ObservedEntity::new(
        Location::new(0.0, 2.0, 0.0),
        EntityKind::Edge,
        c.clone(),
        Some(Extent::new(-1.0, 1.0).unwrap()),
    )
    .unwrap();
    let g = map.add_feature(&wall).unwrap();
    map.predict(Location::new(2.0, 0.0, 0.0), Matrix3::identity() * 1e-6)
        .unwrap();
    // Seen again from x = 2 over its local [−0.5, 1.5] (world x ∈ [1.5, 3.5]).
    let again = ObservedEntity::new(
        Location::new(0.0, 2.0, 0.0),
        EntityKind::Edge,
        c,
        Some(Extent::new(-0.5, 1.5).unwrap()),
    )
    .unwrap();
    map.update(&[PairingObs {
        feature: g,
        observed: again,
    }])
    .unwrap();
    let e = map.feature(g).unwrap().extent.unwrap();
    assert_relative_eq!(e.start, -1.0, epsilon = 1e-3);
    assert_relative_eq!(e.end, 3.5, epsilon = 1e-2);
    let seg = map.segment(g).unwrap();
    assert_relative_eq!(seg.length(), 4.5, epsilon = 1e-2);
    // A cps_spmodel::Segment seen from the robot becomes an observation with its extent.
    let local = cps_spmodel::Segment::from_endpoints(
        Vector2::new(-1.0, 2.0),
        Vector2::new(2.0, 2.0),
        DMatrix::identity(2, 2) * 1e-4,
    )
    .unwrap();
    let obs = ObservedEntity::from_segment(&local).unwrap();
    assert_eq!(obs.kind, EntityKind::Edge);
    assert_relative_eq!(obs.extent.unwrap().length(), 3.0, epsilon = 1e-12);
    map.update(&[PairingObs {
        feature: g,
        observed: obs,
    }])
    .unwrap();
    let e = map.feature(g).unwrap().extent.unwrap();
    assert!(e.end > 3.9 && e.start < -1.0 + 1e-3, "{e:?}");
}

#[test]
fn serde_round_trip_and_validation() {
    let (map, _) = small_map();
    let json = serde_json::to_string(&map).unwrap();
    let back: SpMap = serde_json::from_str(&json).unwrap();
    assert_eq!(back.len(), map.len());
    assert_relative_eq!(back.covariance(), map.covariance(), epsilon = 1e-12);
    for i in 0..map.len() {
        assert_eq!(
            back.feature_offset(i).unwrap(),
            map.feature_offset(i).unwrap()
        );
    }
    // A covariance of the wrong size is rejected.
    let mut data: cps_filters::SpMapData = map.clone().into();
    data.features.pop();
    let bad = serde_json::to_string(&data).unwrap();
    assert!(serde_json::from_str::<SpMap>(&bad).is_err());
}

#[test]
fn bad_input_is_a_typed_error_and_leaves_the_map_unchanged() {
    let (mut map, obs) = small_map();
    let before = map.clone();
    assert!(matches!(
        map.predict(Location::new(f64::NAN, 0.0, 0.0), q()),
        Err(FilterError::NonFinite { .. })
    ));
    let non_psd = Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    assert!(matches!(
        map.predict(Location::identity(), non_psd),
        Err(FilterError::InvalidCovariance { .. })
    ));
    // Wrong covariance size for a point.
    assert!(matches!(
        ObservedEntity::new(
            Location::identity(),
            EntityKind::Point,
            DMatrix::identity(3, 3),
            None
        ),
        Err(FilterError::DimensionMismatch { .. })
    ));
    let mut wrong = obs[0].clone();
    wrong.observed.cov = DMatrix::identity(3, 3);
    assert!(matches!(
        map.update(&[obs[1].clone(), wrong]),
        Err(FilterError::DimensionMismatch { .. })
    ));
    let mut nan = obs[0].clone();
    nan.observed.x_re.y = f64::NAN;
    assert!(matches!(
        map.update(&[nan]),
        Err(FilterError::NonFinite { .. })
    ));
    let mut far = obs[0].clone();
    far.feature = 10_000;
    assert!(matches!(
        map.update(&[far]),
        Err(FilterError::FeatureIndex { .. })
    ));
    // A point observation paired with an edge feature is unsupported.
    let edge = (0..map.len())
        .find(|&i| map.feature(i).unwrap().kind == EntityKind::Edge)
        .unwrap();
    let pe = PairingObs {
        feature: edge,
        observed: ObservedEntity::point(Vector2::new(1.0, 0.0), Matrix2::identity() * 1e-4)
            .unwrap(),
    };
    assert!(matches!(map.update(&[pe]), Err(FilterError::Spmodel(_))));
    assert!(matches!(
        map.add_feature(&ObservedEntity {
            x_re: Location::identity(),
            kind: EntityKind::Robot,
            cov: DMatrix::identity(3, 3),
            extent: None,
        }),
        Err(FilterError::UnsupportedFeatureKind { .. })
    ));
    assert!(matches!(
        Extent::new(1.0, 0.0),
        Err(FilterError::Spmodel(
            cps_spmodel::SpError::InvalidExtent { .. }
        ))
    ));
    // Zero noise on an exactly known map and robot: S singular.
    let mut exact = SpMap::new(Location::identity(), Matrix3::zeros()).unwrap();
    let z = DMatrix::zeros(2, 2);
    let g = exact
        .add_feature(
            &ObservedEntity::new(
                Location::new(1.0, 0.0, 0.0),
                EntityKind::Point,
                z.clone(),
                None,
            )
            .unwrap(),
        )
        .unwrap();
    let o = PairingObs {
        feature: g,
        observed: ObservedEntity::new(Location::new(1.0, 0.0, 0.0), EntityKind::Point, z, None)
            .unwrap(),
    };
    assert!(matches!(
        exact.update(&[o]),
        Err(FilterError::NotPositiveDefinite { .. })
    ));
    assert_eq!(map, before);
}
