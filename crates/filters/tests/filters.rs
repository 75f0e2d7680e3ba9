//! The generic EKF and EIF: against a linear Kalman filter, against each other on a
//! nonlinear problem, the iterated variant, state conversions and bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use approx::assert_relative_eq;
use cps_filters::{
    CovarianceForm, FilterError, GaussianState, ImplicitMeasurement, InformationState,
    IteratedOptions, eif_update, eif_update_iterated, ekf_predict, ekf_update,
};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_spd(rng: &mut ChaCha8Rng, n: usize, scale: f64) -> DMatrix<f64> {
    let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
    (&a * a.transpose() + DMatrix::identity(n, n) * 0.1) * scale
}

fn random_vec(rng: &mut ChaCha8Rng, n: usize) -> DVector<f64> {
    DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0))
}

/// The textbook linear Kalman filter with explicit inverses.
fn textbook_kf(
    x: &DVector<f64>,
    p: &DMatrix<f64>,
    z: &DVector<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> (DVector<f64>, DMatrix<f64>) {
    let s = h * p * h.transpose() + r;
    let k = p * h.transpose() * s.try_inverse().unwrap();
    let x1 = x + &k * (z - h * x);
    let n = x.len();
    let p1 = (DMatrix::identity(n, n) - &k * h) * p;
    (x1, p1)
}

#[test]
fn ekf_and_eif_equal_linear_kalman_filter() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..20 {
        let n = 5;
        let x = random_vec(&mut rng, n);
        let p = random_spd(&mut rng, n, 1.0);
        // Three measurements of two rows each, stacked for the textbook filter.
        let hs: Vec<DMatrix<f64>> = (0..3)
            .map(|_| DMatrix::from_fn(2, n, |_, _| rng.random_range(-1.0..1.0)))
            .collect();
        let rs: Vec<DMatrix<f64>> = (0..3).map(|_| random_spd(&mut rng, 2, 0.1)).collect();
        let zs: Vec<DVector<f64>> = (0..3).map(|_| random_vec(&mut rng, 2)).collect();
        let mut h = DMatrix::zeros(6, n);
        let mut r = DMatrix::zeros(6, 6);
        let mut z = DVector::zeros(6);
        for i in 0..3 {
            h.rows_mut(2 * i, 2).copy_from(&hs[i]);
            r.view_mut((2 * i, 2 * i), (2, 2)).copy_from(&rs[i]);
            z.rows_mut(2 * i, 2).copy_from(&zs[i]);
        }
        let (x_kf, p_kf) = textbook_kf(&x, &p, &z, &h, &r);
        let meas: Vec<_> = (0..3)
            .map(|i| ImplicitMeasurement::from_linear(&zs[i], &hs[i], &rs[i], &x).unwrap())
            .collect();
        for form in [CovarianceForm::Joseph, CovarianceForm::Symmetric] {
            let mut g = GaussianState::new(x.clone(), p.clone()).unwrap();
            let rep = ekf_update(&mut g, &meas, form).unwrap();
            assert_eq!(rep.dim, 6);
            assert_relative_eq!(g.mean, x_kf, epsilon = 1e-9);
            assert_relative_eq!(g.cov, p_kf, epsilon = 1e-9);
            assert_eq!(g.cov, g.cov.transpose());
        }
        let mut info = GaussianState::new(x.clone(), p.clone())
            .unwrap()
            .to_information()
            .unwrap();
        eif_update(&mut info, &x, &meas).unwrap();
        let g = info.to_gaussian().unwrap();
        assert_relative_eq!(g.mean, x_kf, epsilon = 1e-9);
        assert_relative_eq!(g.cov, p_kf, epsilon = 1e-9);
        // Sequential EKF updates give the same as the batch.
        let mut seq = GaussianState::new(x.clone(), p.clone()).unwrap();
        for i in 0..3 {
            let m = ImplicitMeasurement::from_linear(&zs[i], &hs[i], &rs[i], &seq.mean).unwrap();
            ekf_update(&mut seq, &[m], CovarianceForm::Joseph).unwrap();
        }
        assert_relative_eq!(seq.mean, x_kf, epsilon = 1e-9);
        assert_relative_eq!(seq.cov, p_kf, epsilon = 1e-9);
    }
}

/// Range-and-bearing to known landmarks, written implicitly `f = h(x) − z` with `G = −I`.
fn range_bearing(
    x: &DVector<f64>,
    zs: &[(f64, f64, f64, f64)],
    r: &DMatrix<f64>,
) -> Vec<ImplicitMeasurement> {
    zs.iter()
        .map(|&(lx, ly, rho, theta)| {
            let (dx, dy) = (lx - x[0], ly - x[1]);
            let q = dx * dx + dy * dy;
            let d = q.sqrt();
            let f = DVector::from_vec(vec![
                d - rho,
                cps_spmodel::normalize_angle(dy.atan2(dx) - x[2] - theta),
            ]);
            let h = DMatrix::from_row_slice(2, 3, &[-dx / d, -dy / d, 0.0, dy / q, -dx / q, -1.0]);
            ImplicitMeasurement::new(f, h, -DMatrix::identity(2, 2), r.clone()).unwrap()
        })
        .collect()
}

#[test]
fn ekf_and_eif_agree_after_one_nonlinear_update() {
    let x0 = DVector::from_vec(vec![0.1, -0.2, 0.05]);
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.04, 0.04, 0.01]));
    let r = DMatrix::from_diagonal(&DVector::from_vec(vec![0.01, 0.001]));
    let zs = [
        (3.0, 1.0, 3.1, 0.35),
        (-1.0, 4.0, 4.0, 1.8),
        (2.0, -2.0, 2.9, -0.8),
    ];
    let meas = range_bearing(&x0, &zs, &r);
    let mut g = GaussianState::new(x0.clone(), p0.clone()).unwrap();
    ekf_update(&mut g, &meas, CovarianceForm::Joseph).unwrap();
    let mut info = GaussianState::new(x0.clone(), p0.clone())
        .unwrap()
        .to_information()
        .unwrap();
    eif_update(&mut info, &x0, &meas).unwrap();
    let e = info.to_gaussian().unwrap();
    assert_relative_eq!(g.mean, e.mean, epsilon = 1e-9);
    assert_relative_eq!(g.cov, e.cov, epsilon = 1e-9);
    // The plain EIF through the iterated entry point is the same.
    let model = |x: &DVector<f64>| Ok(range_bearing(x, &zs, &r));
    let prior = GaussianState::new(x0.clone(), p0.clone())
        .unwrap()
        .to_information()
        .unwrap();
    let single = eif_update_iterated(&prior, &x0, &model, &IteratedOptions::single()).unwrap();
    assert_eq!(single.iterations, 1);
    assert_relative_eq!(single.state.mean, g.mean, epsilon = 1e-9);
}

#[test]
fn iterated_eif_converges_to_the_map_estimate() {
    let x0 = DVector::from_vec(vec![0.3, -0.3, 0.2]);
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.25, 0.25, 0.1]));
    let r = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-4, 1e-5]));
    // Exact measurements from the true state (0, 0, 0).
    let lm = [(3.0, 1.0), (-1.0, 4.0), (2.0, -2.0), (-3.0, -1.0)];
    let zs: Vec<_> = lm
        .iter()
        .map(|&(x, y): &(f64, f64)| (x, y, x.hypot(y), y.atan2(x)))
        .collect();
    let model = |x: &DVector<f64>| Ok(range_bearing(x, &zs, &r));
    let prior = GaussianState::new(x0.clone(), p0.clone())
        .unwrap()
        .to_information()
        .unwrap();
    let it = eif_update_iterated(&prior, &x0, &model, &IteratedOptions::default()).unwrap();
    assert!(
        it.iterations > 1 && it.iterations <= 10,
        "{} iterations",
        it.iterations
    );
    assert!(it.state.mean.norm() < 1e-3, "{}", it.state.mean);
    let single = eif_update_iterated(&prior, &x0, &model, &IteratedOptions::single()).unwrap();
    assert!(single.state.mean.norm() > it.state.mean.norm());
    // Stationarity of the MAP cost at the result: Y₀ (x − x₀) + Σ Hᵀ S⁻¹ f = 0.
    let meas = range_bearing(&it.state.mean, &zs, &r);
    let mut grad = &prior.info_matrix * (&it.state.mean - &x0);
    for m in &meas {
        grad += m.h.transpose() * m.noise().try_inverse().unwrap() * &m.f;
    }
    assert!(grad.norm() < 1e-4, "gradient {grad}");
    // Too few iterations: the error carries the best estimate.
    let tight = IteratedOptions {
        max_iterations: 2,
        tolerance: 0.0,
    };
    match eif_update_iterated(&prior, &x0, &model, &tight) {
        Err(FilterError::NotConverged {
            iterations,
            estimate,
            ..
        }) => {
            assert_eq!(iterations, 2);
            assert_eq!(estimate.dim(), 3);
        }
        other => panic!("expected NotConverged, got {other:?}"),
    }
}

#[test]
fn prediction_propagates_covariance() {
    let mut g = GaussianState::new(DVector::zeros(2), DMatrix::identity(2, 2)).unwrap();
    let f = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
    let q = DMatrix::identity(2, 2) * 0.5;
    ekf_predict(&mut g, DVector::from_vec(vec![1.0, 2.0]), &f, &q).unwrap();
    assert_relative_eq!(
        g.cov,
        DMatrix::from_row_slice(2, 2, &[2.5, 1.0, 1.0, 1.5]),
        epsilon = 1e-15
    );
    let bad_q = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
    let before = g.clone();
    assert!(matches!(
        ekf_predict(&mut g, DVector::zeros(2), &f, &bad_q),
        Err(FilterError::InvalidCovariance { .. })
    ));
    assert_eq!(g, before);
}

#[test]
fn bad_input_is_a_typed_error() {
    let nan = DVector::from_vec(vec![f64::NAN, 0.0]);
    assert!(matches!(
        GaussianState::new(nan, DMatrix::identity(2, 2)),
        Err(FilterError::NonFinite { .. })
    ));
    let non_psd = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    assert!(matches!(
        GaussianState::new(DVector::zeros(2), non_psd),
        Err(FilterError::InvalidCovariance { .. })
    ));
    assert!(matches!(
        GaussianState::new(DVector::zeros(2), DMatrix::identity(3, 3)),
        Err(FilterError::DimensionMismatch { .. })
    ));
    let mut g = GaussianState::new(DVector::zeros(2), DMatrix::identity(2, 2)).unwrap();
    // H with the wrong number of columns.
    let m = ImplicitMeasurement::new(
        DVector::zeros(1),
        DMatrix::zeros(1, 3),
        -DMatrix::identity(1, 1),
        DMatrix::identity(1, 1),
    )
    .unwrap();
    assert!(matches!(
        ekf_update(&mut g, &[m], CovarianceForm::Joseph),
        Err(FilterError::DimensionMismatch { .. })
    ));
    // NaN in f.
    assert!(matches!(
        ImplicitMeasurement::new(
            DVector::from_vec(vec![f64::NAN]),
            DMatrix::zeros(1, 2),
            -DMatrix::identity(1, 1),
            DMatrix::identity(1, 1),
        ),
        Err(FilterError::NonFinite { .. })
    ));
    // Singular innovation covariance: no prior uncertainty, no noise.
    let mut exact = GaussianState::new(DVector::zeros(2), DMatrix::zeros(2, 2)).unwrap();
    let m = ImplicitMeasurement::new(
        DVector::from_vec(vec![1.0]),
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        -DMatrix::identity(1, 1),
        DMatrix::zeros(1, 1),
    )
    .unwrap();
    let before = exact.clone();
    assert!(matches!(
        ekf_update(&mut exact, std::slice::from_ref(&m), CovarianceForm::Joseph),
        Err(FilterError::NotPositiveDefinite { .. })
    ));
    assert_eq!(exact, before);
    let mut info = InformationState::zero(2);
    assert!(matches!(
        eif_update(&mut info, &DVector::zeros(2), &[m]),
        Err(FilterError::NotPositiveDefinite { .. })
    ));
    assert!(matches!(
        InformationState::zero(2).to_gaussian(),
        Err(FilterError::NotPositiveDefinite { .. })
    ));
}

proptest! {
    #[test]
    fn information_round_trip(seed in 0u64..1000, n in 1usize..6) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let g = GaussianState::new(random_vec(&mut rng, n), random_spd(&mut rng, n, 2.0)).unwrap();
        let i = g.to_information().unwrap();
        prop_assert!((&i.info_matrix * &g.mean - &i.info_vector).norm() < 1e-9);
        let back = i.to_gaussian().unwrap();
        prop_assert!((back.mean - &g.mean).norm() < 1e-9);
        prop_assert!((back.cov - &g.cov).norm() < 1e-9 * g.cov.norm());
    }

    #[test]
    fn joseph_and_symmetric_forms_agree(seed in 0u64..1000) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = 6;
        let x = random_vec(&mut rng, n);
        let p = random_spd(&mut rng, n, 1.0);
        let h = DMatrix::from_fn(3, n, |_, _| rng.random_range(-1.0..1.0));
        let m = ImplicitMeasurement::from_linear(&random_vec(&mut rng, 3), &h, &random_spd(&mut rng, 3, 0.01), &x).unwrap();
        let mut a = GaussianState::new(x.clone(), p.clone()).unwrap();
        let mut b = a.clone();
        ekf_update(&mut a, std::slice::from_ref(&m), CovarianceForm::Joseph).unwrap();
        ekf_update(&mut b, &[m], CovarianceForm::Symmetric).unwrap();
        prop_assert!((&a.mean - &b.mean).norm() < 1e-9);
        prop_assert!((&a.cov - &b.cov).norm() < 1e-9);
        prop_assert!(a.cov.clone().cholesky().is_some());
    }
}
