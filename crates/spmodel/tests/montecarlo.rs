//! Monte Carlo checks of the first-order covariance propagation: sample perturbations,
//! compose, re-centre, and compare mean and covariance with the analytic ones within
//! sampling error.

use cps_spmodel::{EntityKind, Location, UncertainLocation};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const N: usize = 20_000;

fn sample(rng: &mut ChaCha8Rng, mean: &DVector<f64>, cov: &DMatrix<f64>) -> DVector<f64> {
    let l = cov.clone().cholesky().expect("positive definite").l();
    let z = DVector::from_fn(mean.len(), |_, _| StandardNormal.sample(rng));
    mean + l * z
}

fn covariance(samples: &[DVector<f64>]) -> (DVector<f64>, DMatrix<f64>) {
    let n = samples[0].len();
    let mut m = DVector::zeros(n);
    for s in samples {
        m += s;
    }
    m /= samples.len() as f64;
    let mut c = DMatrix::zeros(n, n);
    for s in samples {
        let d = s - &m;
        c += &d * d.transpose();
    }
    c /= (samples.len() - 1) as f64;
    (m, c)
}

/// Each covariance entry within 5 standard errors (+ a small bias allowance for the
/// linearisation) of the Monte Carlo estimate.
fn assert_cov_close(mc: &DMatrix<f64>, ana: &DMatrix<f64>, rel_bias: f64) {
    let n = mc.nrows();
    for i in 0..n {
        for j in 0..n {
            let se = ((ana[(i, i)] * ana[(j, j)] + ana[(i, j)].powi(2)) / N as f64).sqrt();
            let tol = 5.0 * se + rel_bias * (ana[(i, i)] * ana[(j, j)]).sqrt();
            assert!(
                (mc[(i, j)] - ana[(i, j)]).abs() <= tol,
                "entry ({i},{j}): MC {} vs analytic {} (tol {tol})\nMC:\n{mc}\nanalytic:\n{ana}",
                mc[(i, j)],
                ana[(i, j)]
            );
        }
    }
}

fn cov_of(kind: EntityKind, scale: f64) -> DMatrix<f64> {
    let n = kind.dof();
    let a = DMatrix::from_fn(n, n, |i, j| {
        ((i * 3 + j * 7) % 5) as f64 * 0.2 + if i == j { 1.0 } else { 0.0 }
    });
    (&a * a.transpose()) * scale
}

#[test]
fn centering_matches_monte_carlo() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for kind in [EntityKind::Point, EntityKind::Edge, EntityKind::Robot] {
        let n = kind.dof();
        let phat = DVector::from_fn(n, |i, _| 0.05 * (i as f64 + 1.0));
        let c = cov_of(kind, 1e-4);
        let mut l =
            UncertainLocation::new(Location::new(2.0, -1.0, 0.7), kind, phat.clone(), c.clone())
                .unwrap();
        let before = l.clone();
        l.center();
        assert!(l.pert.iter().all(|v| *v == 0.0));
        // Samples of the true location, expressed as the new perturbation p' = B(⊖x̂' ⊕ x).
        let b = kind.binding();
        let samples: Vec<DVector<f64>> = (0..N)
            .map(|_| {
                let p = sample(&mut rng, &phat, &c);
                let x = before
                    .loc
                    .compose(&UncertainLocation::differential(kind, &p));
                &b * l.loc.relative(&x).to_vector()
            })
            .collect();
        let (m, mc) = covariance(&samples);
        for i in 0..n {
            assert!(
                m[i].abs() < 5.0 * (l.cov[(i, i)] / N as f64).sqrt() + 1e-4,
                "{kind:?} mean {m}"
            );
        }
        assert_cov_close(&mc, &l.cov, 0.02);
    }
}

#[test]
fn composition_through_uncertain_robot_matches_monte_carlo() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let x_wr = Location::new(3.0, 1.0, 0.4);
    let c_r = DMatrix::from_row_slice(3, 3, &[4e-4, 1e-4, 0.0, 1e-4, 9e-4, 2e-5, 0.0, 2e-5, 3e-4]);
    let l_wr = UncertainLocation::centered(x_wr, EntityKind::Robot, c_r.clone()).unwrap();
    for kind in [EntityKind::Point, EntityKind::Edge, EntityKind::Robot] {
        let x_re = Location::new(4.0, -2.0, 1.1);
        let c_e = cov_of(kind, 1e-4);
        let l_re = UncertainLocation::centered(x_re, kind, c_e.clone()).unwrap();
        let l_we = l_wr.compose_uncertain(&l_re, None).unwrap();
        let b = kind.binding();
        let samples: Vec<DVector<f64>> = (0..N)
            .map(|_| {
                let pr = sample(&mut rng, &DVector::zeros(3), &c_r);
                let pe = sample(&mut rng, &DVector::zeros(kind.dof()), &c_e);
                let x = x_wr
                    .compose(&UncertainLocation::differential(EntityKind::Robot, &pr))
                    .compose(&x_re)
                    .compose(&UncertainLocation::differential(kind, &pe));
                &b * l_we.loc.relative(&x).to_vector()
            })
            .collect();
        let (_, mc) = covariance(&samples);
        assert_cov_close(&mc, &l_we.cov, 0.03);
    }
}

#[test]
fn relative_location_with_cross_covariance_matches_monte_carlo() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let ek = EntityKind::Edge;
    let gk = EntityKind::Point;
    let x_we = Location::new(1.0, 2.0, -0.3);
    let x_wg = Location::new(4.0, 3.0, 0.0);
    // Joint covariance of (p_E, p_G) with correlation.
    let joint = DMatrix::from_row_slice(
        4,
        4,
        &[
            4e-4, 1e-5, 1e-4, 0.0, //
            1e-5, 1e-4, 0.0, 2e-5, //
            1e-4, 0.0, 9e-4, 1e-4, //
            0.0, 2e-5, 1e-4, 4e-4,
        ],
    );
    let le =
        UncertainLocation::centered(x_we, ek, joint.view((0, 0), (2, 2)).into_owned()).unwrap();
    let lg =
        UncertainLocation::centered(x_wg, gk, joint.view((2, 2), (2, 2)).into_owned()).unwrap();
    let cross = joint.view((0, 2), (2, 2)).into_owned();
    let rel = le.relative_to(&lg, Some(&cross)).unwrap();
    let samples: Vec<DVector<f64>> = (0..N)
        .map(|_| {
            let p = sample(&mut rng, &DVector::zeros(4), &joint);
            let de = UncertainLocation::differential(ek, &p.rows(0, 2).into_owned());
            let dg = UncertainLocation::differential(gk, &p.rows(2, 2).into_owned());
            let x = x_we.compose(&de).relative(&x_wg.compose(&dg));
            let v = rel.loc.relative(&x).to_vector();
            DVector::from_column_slice(v.as_slice())
        })
        .collect();
    let (_, mc) = covariance(&samples);
    assert_cov_close(&mc, &rel.cov, 0.03);
}
