//! The robot EIF against an a priori map (the monocular experiment): Monte Carlo NEES of the
//! iterated EIF, equality of the plain EIF with the EKF, rounds, and bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use approx::assert_relative_eq;
use cps_filters::{
    CovarianceForm, FilterError, GaussianState, ImplicitMeasurement, IteratedOptions,
    MapPairingObs, ObservedEntity, RobotEif, ekf_update,
};
use cps_spmodel::{EntityKind, Location, UncertainLocation};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const SIGMA_THETA: f64 = 0.004; // rad
const SIGMA_MAP: f64 = 0.01; // m
/// The camera on the robot: 20 cm ahead of its origin.
const X_RC: Location = Location {
    x: 0.2,
    y: 0.0,
    phi: 0.0,
};

fn p0() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(
        0.08f64.powi(2),
        0.08f64.powi(2),
        0.03f64.powi(2),
    ))
}

/// A scene: the true robot, its prior estimate, and rays to the map corners in front.
fn scene(seed: u64) -> (Location, RobotEif, Vec<MapPairingObs>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x_true = Location::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-0.5..0.5),
    );
    let d = common::sample(&mut rng, &DMatrix::from_fn(3, 3, |i, j| p0()[(i, j)]));
    // x_true = x̂ ⊕ d.
    let x_hat = x_true.compose(&Location::new(d[0], d[1], d[2]).inverse());
    let eif = RobotEif::new(x_hat, p0()).unwrap();
    let n_map = Normal::new(0.0, SIGMA_MAP).unwrap();
    let n_theta = Normal::new(0.0, SIGMA_THETA).unwrap();
    let x_wc = x_true.compose(&X_RC);
    let mut obs = Vec::new();
    for k in 0..8 {
        // Corners on a wall 4–6 m ahead of the true robot, spread across the view.
        let along = -2.5 + 5.0 * k as f64 / 7.0;
        let p_true =
            x_true.transform_point(&nalgebra::Vector2::new(rng.random_range(4.0..6.0), along));
        let p_map = p_true - nalgebra::Vector2::new(n_map.sample(&mut rng), n_map.sample(&mut rng));
        let q = x_wc.inverse_transform_point(&p_true);
        let theta = q.y.atan2(q.x) + n_theta.sample(&mut rng);
        let c_e = DMatrix::from_diagonal(&DVector::from_vec(vec![0.0, SIGMA_THETA.powi(2)]));
        obs.push(MapPairingObs {
            observed: ObservedEntity::new(
                X_RC.compose(&Location::new(0.0, 0.0, theta)),
                EntityKind::Edge,
                c_e,
                None,
            )
            .unwrap(),
            map: UncertainLocation::centered(
                Location::new(p_map.x, p_map.y, 0.0),
                EntityKind::Point,
                DMatrix::identity(2, 2) * SIGMA_MAP.powi(2),
            )
            .unwrap(),
        });
    }
    (x_true, eif, obs)
}

fn nees(eif: &RobotEif, x_true: &Location) -> f64 {
    let e = common::entity_error(EntityKind::Robot, &eif.robot(), x_true);
    cps_filters::nees(&e, &DMatrix::from_fn(3, 3, |i, j| eif.cov()[(i, j)])).unwrap()
}

#[test]
fn iterated_eif_nees_inside_chi2_bounds() {
    const RUNS: u64 = 100;
    let (mut it_sum, mut single_sum, mut iters) = (0.0, 0.0, 0);
    for seed in 0..RUNS {
        let (x_true, eif, obs) = scene(seed);
        for k in &obs {
            assert!(eif.pairing(k).unwrap().in_front());
        }
        let mut it = eif.clone();
        let rep = it.update(&obs, &IteratedOptions::default()).unwrap();
        iters += rep.iterations;
        it_sum += nees(&it, &x_true);
        let mut single = eif.clone();
        single.update(&obs, &IteratedOptions::single()).unwrap();
        single_sum += nees(&single, &x_true);
    }
    let (it_mean, single_mean) = (it_sum / RUNS as f64, single_sum / RUNS as f64);
    eprintln!(
        "robot EIF NEES over {RUNS} runs: iterated {it_mean:.3} (mean {:.1} iterations), single {single_mean:.3}; band [2.54, 3.50]",
        iters as f64 / RUNS as f64
    );
    assert!((2.54..=3.50).contains(&it_mean), "iterated NEES {it_mean}");
}

#[test]
fn plain_eif_equals_ekf_on_the_robot() {
    let (_, eif, obs) = scene(5);
    // EKF on the robot perturbation, with the same linearisation at d = 0.
    let meas: Vec<_> = obs
        .iter()
        .map(|o| {
            let p = eif.pairing(o).unwrap();
            let mut g = DMatrix::zeros(1, 4);
            g.columns_mut(0, 2).copy_from(&p.g_e);
            g.columns_mut(2, 2).copy_from(&p.h_g);
            let mut c = DMatrix::zeros(4, 4);
            c.view_mut((0, 0), (2, 2)).copy_from(&o.observed.cov);
            c.view_mut((2, 2), (2, 2)).copy_from(&o.map.cov);
            ImplicitMeasurement::new(p.f.clone(), p.h_r.clone(), g, c).unwrap()
        })
        .collect();
    let mut g = GaussianState::new(
        DVector::zeros(3),
        DMatrix::from_fn(3, 3, |i, j| p0()[(i, j)]),
    )
    .unwrap();
    ekf_update(&mut g, &meas, CovarianceForm::Joseph).unwrap();
    let mut robot = eif.robot_entity();
    robot.cov = g.cov.clone();
    robot.pert = g.mean.clone();
    robot.center();
    let mut single = eif.clone();
    let rep = single.update(&obs, &IteratedOptions::single()).unwrap();
    assert_eq!(rep.iterations, 1);
    assert!(single.robot().distance(&robot.loc) < 1e-9);
    assert_relative_eq!(
        DMatrix::from_fn(3, 3, |i, j| single.cov()[(i, j)]),
        robot.cov,
        epsilon = 1e-12
    );
    // The innovation test agrees with the EKF's S.
    let inn = eif.innovation(&obs[0]).unwrap();
    let s = &meas[0].h * DMatrix::from_fn(3, 3, |i, j| p0()[(i, j)]) * meas[0].h.transpose()
        + meas[0].noise();
    assert_relative_eq!(inn.s, s, epsilon = 1e-15);
}

#[test]
fn rounds_equal_one_batch() {
    let (_, eif, obs) = scene(9);
    let mut all = eif.clone();
    all.update(&obs, &IteratedOptions::default()).unwrap();
    let mut rounds = eif.clone();
    rounds
        .update(&obs[..3], &IteratedOptions::default())
        .unwrap();
    rounds
        .update(&obs[3..], &IteratedOptions::default())
        .unwrap();
    // Same up to the linearisation of the first round (far below the posterior σ).
    let sigma = all.cov().trace().sqrt();
    assert!(
        all.robot().distance(&rounds.robot()) < 0.05 * sigma,
        "{:?} {:?}",
        all.robot(),
        rounds.robot()
    );
    assert!((all.cov() - rounds.cov()).abs().max() < 1e-2 * all.cov().abs().max());
    assert!(rounds.cov().trace() < eif.cov().trace());
    // An empty round is a no-op.
    let before = rounds.clone();
    let rep = rounds.update(&[], &IteratedOptions::default()).unwrap();
    assert_eq!(rep.pairings, 0);
    assert_eq!(rounds, before);
}

#[test]
fn localizer_bad_input() {
    let (_, mut eif, obs) = scene(1);
    let before = eif.clone();
    let mut nan = obs[0].clone();
    nan.map.loc.x = f64::NAN;
    assert!(matches!(
        eif.update(&[nan], &IteratedOptions::default()),
        Err(FilterError::NonFinite { .. })
    ));
    let mut bad = obs[0].clone();
    bad.map.cov = DMatrix::from_row_slice(2, 2, &[1.0, 3.0, 3.0, 1.0]);
    assert!(matches!(
        eif.update(&[bad], &IteratedOptions::default()),
        Err(FilterError::InvalidCovariance { .. })
    ));
    // A point observation against a map edge is not a supported pairing.
    let mut pe = obs[0].clone();
    pe.observed = ObservedEntity::point(
        nalgebra::Vector2::new(3.0, 0.0),
        nalgebra::Matrix2::identity() * 1e-4,
    )
    .unwrap();
    pe.map = UncertainLocation::exact(Location::new(3.0, 0.0, 0.0), EntityKind::Edge);
    assert!(matches!(
        eif.update(&[pe], &IteratedOptions::default()),
        Err(FilterError::Spmodel(_))
    ));
    // Zero noise everywhere: S singular.
    let mut exact = obs[0].clone();
    exact.observed.cov = DMatrix::zeros(2, 2);
    exact.map.cov = DMatrix::zeros(2, 2);
    assert!(matches!(
        eif.update(&[exact], &IteratedOptions::default()),
        Err(FilterError::NotPositiveDefinite { .. })
    ));
    assert!(matches!(
        RobotEif::new(
            Location::identity(),
            Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0)
        ),
        Err(FilterError::InvalidCovariance { .. })
    ));
    assert!(matches!(
        eif.predict(Location::new(0.0, f64::INFINITY, 0.0), Matrix3::identity()),
        Err(FilterError::NonFinite { .. })
    ));
    assert_eq!(eif, before);
}
