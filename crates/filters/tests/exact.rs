#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The filters against hand-computed values and against a dense reference: the EKF and EIF
//! on small linear problems (textbook formulas with explicit inverses), the iterated EIF's
//! convergence and its failure, and every SPmap operation (prediction, feature addition,
//! joint update with re-centring, removal) against the same operations written densely on
//! the whole perturbation vector.

use cps_filters::*;
use cps_spmodel::{EntityKind, Location, UncertainLocation, differential_jacobian};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector2};

fn max_abs(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    assert_eq!(a.shape(), b.shape());
    (a - b).amax()
}

#[test]
fn ekf_update_is_the_textbook_update() {
    // x ~ N(m, P) in 2-D; two scalar readings z = H x + w.
    let m = DVector::from_vec(vec![1.0, -2.0]);
    let p = DMatrix::from_row_slice(2, 2, &[0.5, 0.1, 0.1, 0.3]);
    let h = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, -1.0, 0.5]);
    let r = DMatrix::from_row_slice(2, 2, &[0.04, 0.0, 0.0, 0.09]);
    let z = DVector::from_vec(vec![-2.5, -1.9]);
    let s = &h * &p * h.transpose() + &r;
    let s_inv = s.clone().try_inverse().unwrap();
    let k = &p * h.transpose() * &s_inv;
    let innov = &z - &h * &m;
    let want_m = &m + &k * &innov;
    let want_p = &p - &k * &s * k.transpose();
    let want_d2 = innov.dot(&(&s_inv * &innov));
    for form in [CovarianceForm::Symmetric, CovarianceForm::Joseph] {
        let mut st = GaussianState::new(m.clone(), p.clone()).unwrap();
        // As two separate measurements in one batch.
        let meas: Vec<_> = (0..2)
            .map(|i| {
                ImplicitMeasurement::from_linear(
                    &DVector::from_element(1, z[i]),
                    &h.rows(i, 1).into_owned(),
                    &DMatrix::from_element(1, 1, r[(i, i)]),
                    &m,
                )
                .unwrap()
            })
            .collect();
        let rep = ekf_update(&mut st, &meas, form).unwrap();
        assert_eq!(rep.dim, 2);
        assert!((rep.mahalanobis2 - want_d2).abs() < 1e-10, "{form:?}");
        assert!((&st.mean - &want_m).amax() < 1e-12, "{form:?} mean");
        assert!(max_abs(&st.cov, &want_p) < 1e-12, "{form:?} cov");
    }
    // No measurement: nothing changes.
    let mut st = GaussianState::new(m.clone(), p.clone()).unwrap();
    let rep = ekf_update(&mut st, &[], CovarianceForm::Symmetric).unwrap();
    assert_eq!(rep.dim, 0);
    assert!(st.mean == m && st.cov == p);
}

#[test]
fn ekf_predict_is_f_p_ft_plus_q() {
    let p = DMatrix::from_row_slice(2, 2, &[0.5, 0.1, 0.1, 0.3]);
    let f = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
    let q = DMatrix::from_row_slice(2, 2, &[0.01, 0.0, 0.0, 0.02]);
    let mut st = GaussianState::new(DVector::zeros(2), p.clone()).unwrap();
    let new_mean = DVector::from_vec(vec![3.0, 4.0]);
    ekf_predict(&mut st, new_mean.clone(), &f, &q).unwrap();
    assert_eq!(st.mean, new_mean);
    assert!(max_abs(&st.cov, &(&f * &p * f.transpose() + &q)) < 1e-15);
}

#[test]
fn information_form_round_trip_and_nees() {
    let m = DVector::from_vec(vec![1.0, -2.0, 0.5]);
    let p = DMatrix::from_row_slice(3, 3, &[0.5, 0.1, 0.0, 0.1, 0.3, 0.05, 0.0, 0.05, 0.2]);
    let g = GaussianState::new(m.clone(), p.clone()).unwrap();
    let info = g.to_information().unwrap();
    let y = p.clone().try_inverse().unwrap();
    assert!(max_abs(&info.info_matrix, &y) < 1e-12);
    assert!((&info.info_vector - &y * &m).amax() < 1e-12);
    let back = info.to_gaussian().unwrap();
    assert!((&back.mean - &m).amax() < 1e-12);
    assert!(max_abs(&back.cov, &p) < 1e-12);
    // NEES = eᵀ P⁻¹ e by hand.
    let truth = DVector::from_vec(vec![1.5, -2.0, 0.0]);
    let e = &m - &truth;
    let want = e.dot(&(&y * &e));
    assert!((g.nees(&truth).unwrap() - want).abs() < 1e-12);
    assert!((nees(&e, &p).unwrap() - want).abs() < 1e-12);
}

#[test]
fn eif_equals_ekf_on_a_linear_problem() {
    let m = DVector::from_vec(vec![1.0, -2.0]);
    let p = DMatrix::from_row_slice(2, 2, &[0.5, 0.1, 0.1, 0.3]);
    let h = DMatrix::from_row_slice(1, 2, &[1.0, 2.0]);
    let r = DMatrix::from_element(1, 1, 0.04);
    let z = DVector::from_element(1, -2.5);
    let meas = ImplicitMeasurement::from_linear(&z, &h, &r, &m).unwrap();
    // Information added: Hᵀ R⁻¹ H and Hᵀ R⁻¹ (H x_lin − f).
    let prior = GaussianState::new(m.clone(), p.clone())
        .unwrap()
        .to_information()
        .unwrap();
    let mut info = prior.clone();
    eif_update(&mut info, &m, std::slice::from_ref(&meas)).unwrap();
    let add = h.transpose() * &h / 0.04;
    assert!(max_abs(&(&info.info_matrix - &prior.info_matrix), &add) < 1e-9);
    let add_v = h.transpose() * (&h * &m - &meas.f) / 0.04;
    assert!((&info.info_vector - &prior.info_vector - add_v).amax() < 1e-9);
    let post = info.to_gaussian().unwrap();
    let mut ekf = GaussianState::new(m.clone(), p.clone()).unwrap();
    ekf_update(&mut ekf, &[meas], CovarianceForm::Joseph).unwrap();
    assert!((&post.mean - &ekf.mean).amax() < 1e-10);
    assert!(max_abs(&post.cov, &ekf.cov) < 1e-10);
}

#[test]
fn iterated_eif_converges_to_the_map_estimate_or_says_it_did_not() {
    // A range reading of a 2-D position: f(x) = |x − b| − ρ, G = −1.
    // The prior is long in x and short in y, so the correction leaves the line of sight
    // and the range circle's curvature matters.
    let b = DVector::from_vec(vec![3.0, 3.0]);
    let rho = 3.5;
    let sigma2 = 1e-4;
    let model = |x: &DVector<f64>| -> Result<Vec<ImplicitMeasurement>> {
        let d = x - &b;
        let n = d.norm();
        Ok(vec![ImplicitMeasurement::new(
            DVector::from_element(1, n - rho),
            DMatrix::from_row_slice(1, 2, &[d[0] / n, d[1] / n]),
            DMatrix::from_element(1, 1, -1.0),
            DMatrix::from_element(1, 1, sigma2),
        )?])
    };
    let prior_m = DVector::from_vec(vec![0.0, 0.0]);
    let prior_p = DMatrix::from_row_slice(2, 2, &[0.25, 0.0, 0.0, 0.0025]);
    let prior = GaussianState::new(prior_m.clone(), prior_p.clone())
        .unwrap()
        .to_information()
        .unwrap();
    let opts = IteratedOptions {
        max_iterations: 20,
        tolerance: 1e-10,
    };
    let r = eif_update_iterated(&prior, &prior_m, &model, &opts).unwrap();
    assert!(r.iterations >= 2 && r.iterations < 20, "{}", r.iterations);
    assert!(r.last_step < 1e-10);
    // At the MAP estimate the gradient of the cost vanishes:
    // P⁻¹ (x − m) + Hᵀ σ⁻² f(x) = 0.
    let x = &r.state.mean;
    let f = model(x).unwrap();
    let grad = prior_p.clone().try_inverse().unwrap() * (x - &prior_m)
        + f[0].h.transpose() * (f[0].f[0] / sigma2);
    assert!(grad.amax() < 1e-6, "gradient {grad}");
    // The range constraint is nearly met (σ = 1 cm, prior σ = 0.5 m).
    assert!(f[0].f[0].abs() < 1e-3);
    // One plain EIF step is not at the optimum: with one iteration and no tolerance it
    // reports that it did not converge, with its estimate.
    let one = IteratedOptions {
        max_iterations: 1,
        tolerance: 0.0,
    };
    match eif_update_iterated(&prior, &prior_m, &model, &one) {
        Err(FilterError::NotConverged {
            iterations,
            estimate,
            ..
        }) => {
            assert_eq!(iterations, 1);
            let off = (&estimate.mean - x).norm();
            assert!(off > 1e-3, "one step is already {off} from the optimum");
        }
        other => panic!("expected NotConverged, got {other:?}"),
    }
}

// ---- the SPmap against a dense reference ----

/// The dense reference state: robot and features, the full covariance.
#[derive(Clone)]
struct Dense {
    locs: Vec<(EntityKind, Location)>,
    cov: DMatrix<f64>,
}

impl Dense {
    fn offsets(&self) -> Vec<usize> {
        let mut o = Vec::new();
        let mut k = 0;
        for (kind, _) in &self.locs {
            o.push(k);
            k += kind.dof();
        }
        o
    }

    fn predict(&mut self, u: &Location, q: &Matrix3<f64>) {
        let n = self.cov.nrows();
        let f = differential_jacobian(&u.inverse());
        let mut j = DMatrix::identity(n, n);
        j.view_mut((0, 0), (3, 3)).copy_from(&f);
        let mut qd = DMatrix::zeros(n, n);
        qd.view_mut((0, 0), (3, 3)).copy_from(q);
        self.cov = &j * &self.cov * j.transpose() + qd;
        self.locs[0].1 = self.locs[0].1.compose(u);
    }

    fn add(&mut self, o: &ObservedEntity) {
        let n = self.cov.nrows();
        let dof = o.kind.dof();
        let j = UncertainLocation::reference_change_jacobian(EntityKind::Robot, &o.x_re, o.kind);
        // p_G = J p_R + p_E: the new rows are [J 0 … | I].
        let mut t = DMatrix::zeros(n + dof, n + dof);
        t.view_mut((0, 0), (n, n))
            .copy_from(&DMatrix::identity(n, n));
        t.view_mut((n, 0), (dof, 3)).copy_from(&j);
        let mut big = DMatrix::zeros(n + dof, n + dof);
        big.view_mut((0, 0), (n, n)).copy_from(&self.cov);
        let mut tc = &t * &big * t.transpose();
        let mut blk = tc.view((n, n), (dof, dof)).into_owned();
        blk += &o.cov;
        tc.view_mut((n, n), (dof, dof)).copy_from(&blk);
        self.cov = tc;
        let robot = self.locs[0].1;
        self.locs.push((o.kind, robot.compose(&o.x_re)));
    }

    /// One joint update with pairings (feature index, observation), then re-centring.
    fn update(&mut self, obs: &[(usize, ObservedEntity)]) -> f64 {
        let n = self.cov.nrows();
        let offs = self.offsets();
        let robot = self.locs[0].1;
        let mut rows_f = Vec::new();
        let mut rows_h: Vec<DMatrix<f64>> = Vec::new();
        let mut noises = Vec::new();
        for (g, o) in obs {
            let (gk, gl) = self.locs[g + 1];
            let p = cps_spmodel::Pairing::observed(&robot, o.kind, &o.x_re, gk, &gl).unwrap();
            let m = p.dim();
            let mut h = DMatrix::zeros(m, n);
            h.view_mut((0, 0), (m, 3)).copy_from(&p.h_r);
            h.view_mut((0, offs[g + 1]), (m, gk.dof()))
                .copy_from(&p.h_g);
            rows_h.push(h);
            rows_f.extend(p.f.iter().copied());
            noises.push(&p.g_e * &o.cov * p.g_e.transpose());
        }
        let total = rows_f.len();
        let f = DVector::from_vec(rows_f);
        let mut h = DMatrix::zeros(total, n);
        let mut r = DMatrix::zeros(total, total);
        let mut row = 0;
        for (hh, rr) in rows_h.iter().zip(&noises) {
            let m = hh.nrows();
            h.view_mut((row, 0), (m, n)).copy_from(hh);
            r.view_mut((row, row), (m, m)).copy_from(rr);
            row += m;
        }
        let s = &h * &self.cov * h.transpose() + &r;
        let s_inv = s.clone().try_inverse().unwrap();
        let k = &self.cov * h.transpose() * &s_inv;
        let delta = -(&k * &f);
        let c1 = &self.cov - &k * &s * k.transpose();
        // Re-centre every entity: x ← x ⊕ Bᵀp, C ← J C Jᵀ with J the centering Jacobians.
        let mut j = DMatrix::zeros(n, n);
        for (b, (kind, loc)) in self.locs.iter_mut().enumerate() {
            let (o, d) = (offs[b], kind.dof());
            let p = delta.rows(o, d).into_owned();
            *loc = loc.compose(&UncertainLocation::differential(*kind, &p));
            j.view_mut((o, o), (d, d))
                .copy_from(&UncertainLocation::centering_jacobian(*kind, &p));
        }
        self.cov = &j * c1 * j.transpose();
        f.dot(&(&s_inv * &f))
    }
}

fn compare(map: &SpMap, d: &Dense, what: &str) {
    assert!(map.robot().distance(&d.locs[0].1) < 1e-10, "{what}: robot");
    assert_eq!(map.len() + 1, d.locs.len());
    for (i, (kind, loc)) in d.locs.iter().enumerate().skip(1) {
        let f = map.feature(i - 1).unwrap();
        assert_eq!(f.kind, *kind);
        assert!(f.loc.distance(loc) < 1e-10, "{what}: feature {}", i - 1);
    }
    let err = max_abs(&map.covariance(), &d.cov);
    assert!(err < 1e-10, "{what}: covariance off by {err}");
    // The accessors read the same blocks.
    let offs = d.offsets();
    assert!(
        max_abs(
            &DMatrix::from_fn(3, 3, |i, j| map.robot_cov()[(i, j)]),
            &d.cov.view((0, 0), (3, 3)).into_owned()
        ) < 1e-10
    );
    for i in 0..map.len() {
        let (o, k) = (offs[i + 1], d.locs[i + 1].0.dof());
        assert!(
            max_abs(
                &map.feature_cov(i).unwrap(),
                &d.cov.view((o, o), (k, k)).into_owned()
            ) < 1e-10
        );
        assert!(
            max_abs(
                &map.robot_feature_cross(i).unwrap(),
                &d.cov.view((0, o), (3, k)).into_owned()
            ) < 1e-10
        );
        for j in 0..map.len() {
            let (oj, kj) = (offs[j + 1], d.locs[j + 1].0.dof());
            assert!(
                max_abs(
                    &map.feature_cross(i, j).unwrap(),
                    &d.cov.view((o, oj), (k, kj)).into_owned()
                ) < 1e-10
            );
        }
    }
}

fn edge_obs(x: f64, y: f64, phi: f64) -> ObservedEntity {
    ObservedEntity::new(
        Location::new(x, y, phi),
        EntityKind::Edge,
        DMatrix::from_row_slice(2, 2, &[4e-4, 1e-5, 1e-5, 1e-4]),
        Some(Extent::new(-0.5, 0.5).unwrap()),
    )
    .unwrap()
}

#[test]
fn spmap_equals_the_dense_reference() {
    for form in [CovarianceForm::Symmetric, CovarianceForm::Joseph] {
        let c_r0 = Matrix3::new(1e-3, 2e-4, 0.0, 2e-4, 2e-3, 1e-4, 0.0, 1e-4, 5e-4);
        let mut map = SpMap::new(Location::new(1.0, 2.0, 0.3), c_r0)
            .unwrap()
            .with_options(SpMapOptions {
                covariance_form: form,
            });
        let mut d = Dense {
            locs: vec![(EntityKind::Robot, Location::new(1.0, 2.0, 0.3))],
            cov: DMatrix::from_fn(3, 3, |i, j| c_r0[(i, j)]),
        };
        let c = Matrix2::new(4e-4, 1e-4, 1e-4, 9e-4);
        let obs = [
            ObservedEntity::point(Vector2::new(3.0, 1.0), c).unwrap(),
            edge_obs(2.0, -1.0, 1.2),
            ObservedEntity::point(Vector2::new(-1.0, 4.0), c).unwrap(),
        ];
        let range = map.add_features(&obs).unwrap();
        assert_eq!(range, 0..3);
        for o in &obs {
            d.add(o);
        }
        compare(&map, &d, "added");
        let q = Matrix3::new(4e-4, 0.0, 1e-5, 0.0, 1e-4, 0.0, 1e-5, 0.0, 3e-4);
        let u = Location::new(0.8, 0.1, 0.2);
        map.predict(u, q).unwrap();
        d.predict(&u, &q);
        compare(&map, &d, "predicted");
        // The features seen again, slightly off (the robot drifted): a joint update.
        let r = map.robot();
        let seen = |g: usize, off: Vector2<f64>, dphi: f64| -> ObservedEntity {
            let f = map.feature(g).unwrap();
            let x_re = r.relative(&f.loc);
            let x = Location::new(x_re.x + off.x, x_re.y + off.y, x_re.phi + dphi);
            match f.kind {
                EntityKind::Point => ObservedEntity::point(x.translation(), c).unwrap(),
                _ => edge_obs(x.x, x.y, x.phi),
            }
        };
        let pairs = vec![
            (0, seen(0, Vector2::new(0.03, -0.02), 0.0)),
            (1, seen(1, Vector2::new(-0.02, 0.01), 0.01)),
            (2, seen(2, Vector2::new(0.01, 0.04), 0.0)),
        ];
        let pobs: Vec<PairingObs> = pairs
            .iter()
            .map(|(g, o)| PairingObs {
                feature: *g,
                observed: o.clone(),
            })
            .collect();
        let joint = map.joint_innovation(&pobs).unwrap();
        let single = map.innovation(&pobs[1]).unwrap();
        let d2 = d.clone().update(&pairs[1..2]);
        assert!(
            (single.mahalanobis2 - d2).abs() < 1e-8 * d2.max(1.0),
            "{form:?}"
        );
        let rep = map.update(&pobs).unwrap();
        let d2 = d.update(&pairs);
        assert_eq!(rep.dim, 6);
        assert!((rep.mahalanobis2 - d2).abs() < 1e-8 * d2.max(1.0));
        assert!((joint.mahalanobis2 - d2).abs() < 1e-8 * d2.max(1.0));
        compare(&map, &d, "updated");
        // Removing a feature marginalises it: the others keep their blocks.
        let removed = map.remove_feature(1).unwrap();
        assert_eq!(removed.kind, EntityKind::Edge);
        let keep: Vec<usize> = (0..5).chain(7..d.cov.nrows()).collect();
        d.cov = d.cov.select_rows(&keep).select_columns(&keep);
        d.locs.remove(2);
        compare(&map, &d, "removed");
    }
}

#[test]
fn spmap_prediction_and_addition_by_hand() {
    // From the origin with zero covariance: after u with Q, C_R = Q exactly; a point added
    // at p has covariance J Q Jᵀ + C_E with J the reference change of a point.
    let mut map = SpMap::new(Location::identity(), Matrix3::zeros()).unwrap();
    let q = Matrix3::new(1e-4, 0.0, 0.0, 0.0, 2e-4, 0.0, 0.0, 0.0, 1e-4);
    map.predict(Location::new(1.0, 0.0, 0.0), q).unwrap();
    assert!((map.robot_cov() - q).amax() < 1e-18);
    let c = Matrix2::new(1e-4, 0.0, 0.0, 1e-4);
    let g = map
        .add_feature(&ObservedEntity::point(Vector2::new(2.0, 0.0), c).unwrap())
        .unwrap();
    // A point 2 m ahead: its x follows x_R, its y follows y_R + 2 φ_R.
    let want = Matrix2::new(1e-4 + 1e-4, 0.0, 0.0, 1e-4 + 2e-4 + 4.0 * 1e-4);
    let got = map.feature_cov(g).unwrap();
    assert!((got[(0, 0)] - want[(0, 0)]).abs() < 1e-15);
    assert!((got[(1, 1)] - want[(1, 1)]).abs() < 1e-15);
    assert!(got[(0, 1)].abs() < 1e-18);
    let cross = map.robot_feature_cross(g).unwrap();
    assert!((cross[(0, 0)] - 1e-4).abs() < 1e-15);
    assert!((cross[(1, 1)] - 2e-4).abs() < 1e-15);
    assert!((cross[(2, 1)] - 2e-4).abs() < 1e-15);
    assert!(
        map.feature(g)
            .unwrap()
            .loc
            .distance(&Location::new(3.0, 0.0, 0.0))
            < 1e-12
    );
}
