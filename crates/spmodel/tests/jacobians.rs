//! Every analytic Jacobian of the crate against a central-difference numerical one,
//! run as one invariant suite over all entity kinds.

use approx::assert_relative_eq;
use cps_spmodel::{
    EntityKind, Line, Location, Pairing, UncertainLocation, differential_jacobian, j_inverse,
    j1_compose, j2_compose, numerical_jacobian, pairing_rows,
};
use nalgebra::{DMatrix, DVector, Matrix2};
use proptest::prelude::*;
use std::f64::consts::PI;

const H: f64 = 1e-6;
const EPS: f64 = 1e-6;
const KINDS: [EntityKind; 3] = [EntityKind::Point, EntityKind::Edge, EntityKind::Robot];

fn loc() -> impl Strategy<Value = Location> {
    (-10.0..10.0f64, -10.0..10.0f64, -3.0..3.0f64).prop_map(|(x, y, p)| Location::new(x, y, p))
}

fn v(l: &Location) -> DVector<f64> {
    DVector::from_vec(vec![l.x, l.y, l.phi])
}

fn lv(d: &DVector<f64>, off: usize) -> Location {
    Location::new(d[off], d[off + 1], d[off + 2])
}

/// A location as a vector whose angle is unwrapped around `reference` (so that finite
/// differences do not jump across ±π).
fn unwrapped(l: &Location, reference: f64) -> DVector<f64> {
    let phi = reference + cps_spmodel::normalize_angle(l.phi - reference);
    DVector::from_vec(vec![l.x, l.y, phi])
}

fn dmat3(m: &nalgebra::Matrix3<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(3, 3, |i, j| m[(i, j)])
}

fn assert_mat_close(a: &DMatrix<f64>, b: &DMatrix<f64>, eps: f64) {
    assert_eq!(a.shape(), b.shape());
    for (x, y) in a.iter().zip(b.iter()) {
        assert!((x - y).abs() < eps * (1.0 + y.abs()), "\n{a}\nvs\n{b}");
    }
}

proptest! {
    #[test]
    fn compose_jacobians(a in loc(), b in loc()) {
        let ref_phi = a.compose(&b).phi;
        let n1 = numerical_jacobian(|x| unwrapped(&lv(x, 0).compose(&b), ref_phi), &v(&a), H);
        let n2 = numerical_jacobian(|x| unwrapped(&a.compose(&lv(x, 0)), ref_phi), &v(&b), H);
        assert_mat_close(&dmat3(&j1_compose(&a, &b)), &n1, EPS);
        assert_mat_close(&dmat3(&j2_compose(&a, &b)), &n2, EPS);
    }

    #[test]
    fn inverse_jacobian(a in loc()) {
        let ref_phi = a.inverse().phi;
        let n = numerical_jacobian(|x| unwrapped(&lv(x, 0).inverse(), ref_phi), &v(&a), H);
        assert_mat_close(&dmat3(&j_inverse(&a)), &n, EPS);
    }

    #[test]
    fn differential_jacobian_moves_perturbations(a in loc()) {
        // d_A = x_AB ⊕ d_B ⊕ ⊖x_AB, differentiated at d_B = 0.
        let n = numerical_jacobian(
            |d| unwrapped(&a.compose(&lv(d, 0)).compose(&a.inverse()), 0.0),
            &DVector::zeros(3),
            H,
        );
        assert_mat_close(&dmat3(&differential_jacobian(&a)), &n, EPS);
        // and it is inverted by the inverse location
        let id = differential_jacobian(&a) * differential_jacobian(&a.inverse());
        assert_mat_close(&dmat3(&id), &DMatrix::identity(3, 3), 1e-9);
    }

    #[test]
    fn centering_jacobian(a in loc(), p in proptest::collection::vec(-0.3..0.3f64, 3)) {
        for kind in KINDS {
            let n = kind.dof();
            let phat = DVector::from_iterator(n, p.iter().take(n).copied());
            let b = kind.binding();
            // p' = B (⊖d̂ ⊕ Bᵀ p), as a function of p at p̂.
            let dhat = UncertainLocation::differential(kind, &phat);
            let f = |pp: &DVector<f64>| {
                let d = UncertainLocation::differential(kind, pp);
                let r = dhat.inverse().compose(&d);
                &b * unwrapped(&r, 0.0)
            };
            let num = numerical_jacobian(f, &phat, H);
            let ana = UncertainLocation::centering_jacobian(kind, &phat);
            assert_mat_close(&ana, &num, EPS);
            let _ = a;
        }
    }

    #[test]
    fn reference_change_jacobian(x_wr in loc(), x_re in loc()) {
        for rk in KINDS {
            for ek in KINDS {
                // p_E' = B_E d where x̂_WE ⊕ d = x̂_WR ⊕ B_Rᵀ p_R ⊕ x̂_RE.
                let x_we = x_wr.compose(&x_re);
                let f = |pr: &DVector<f64>| {
                    let d = UncertainLocation::differential(rk, pr);
                    let x = x_wr.compose(&d).compose(&x_re);
                    ek.binding() * unwrapped(&x_we.relative(&x), 0.0)
                };
                let num = numerical_jacobian(f, &DVector::zeros(rk.dof()), H);
                let ana = UncertainLocation::reference_change_jacobian(rk, &x_re, ek);
                assert_mat_close(&ana, &num, EPS);
            }
        }
    }

    #[test]
    fn relative_location_jacobians(x_we in loc(), x_wg in loc()) {
        for ek in KINDS {
            for gk in KINDS {
                // d_EG as a function of (p_E, p_G), via relative_to's covariance with unit
                // variances placed one at a time (the columns of the Jacobian).
                let x_eg = x_we.relative(&x_wg);
                let f = |p: &DVector<f64>| {
                    let de = UncertainLocation::differential(ek, &p.rows(0, ek.dof()).into_owned());
                    let dg = UncertainLocation::differential(gk, &p.rows(ek.dof(), gk.dof()).into_owned());
                    let x = x_we.compose(&de).relative(&x_wg.compose(&dg));
                    unwrapped(&x_eg.relative(&x), 0.0)
                };
                let num = numerical_jacobian(f, &DVector::zeros(ek.dof() + gk.dof()), H);
                // Covariance identity: with C = I, relative_to gives J Jᵀ.
                let le = UncertainLocation::centered(x_we, ek, DMatrix::identity(ek.dof(), ek.dof())).unwrap();
                let lg = UncertainLocation::centered(x_wg, gk, DMatrix::identity(gk.dof(), gk.dof())).unwrap();
                let rel = le.relative_to(&lg, None).unwrap();
                assert_mat_close(&rel.cov, &(&num * num.transpose()), 1e-5);
                assert!(rel.loc.distance(&x_eg) < 1e-12);
            }
        }
    }

    #[test]
    fn pairing_jacobians(x_wr in loc(), x_re in loc(), x_wg in loc()) {
        for ek in KINDS {
            for gk in KINDS {
                let Ok(rows) = pairing_rows(ek, gk) else { continue };
                let p = Pairing::observed(&x_wr, ek, &x_re, gk, &x_wg).unwrap();
                let (nr, ng, ne) = (3, gk.dof(), ek.dof());
                let f0 = p.f.clone();
                let f = |z: &DVector<f64>| {
                    let dr = lv(z, 0);
                    let dg = UncertainLocation::differential(gk, &z.rows(nr, ng).into_owned());
                    let de = UncertainLocation::differential(ek, &z.rows(nr + ng, ne).into_owned());
                    let x_we = x_wr.compose(&dr).compose(&x_re).compose(&de);
                    let x_eg = x_we.relative(&x_wg.compose(&dg));
                    let full = x_eg.to_vector();
                    DVector::from_iterator(rows.len(), rows.iter().enumerate().map(|(r, &c)| {
                        if c == 2 { f0[r] + cps_spmodel::normalize_angle(full[2] - f0[r]) } else { full[c] }
                    }))
                };
                let num = numerical_jacobian(f, &DVector::zeros(nr + ng + ne), H);
                assert_mat_close(&p.h_r, &num.columns(0, nr).into_owned(), EPS);
                assert_mat_close(&p.h_g, &num.columns(nr, ng).into_owned(), EPS);
                assert_mat_close(&p.g_e, &num.columns(nr + ng, ne).into_owned(), EPS);
            }
        }
    }

    #[test]
    fn line_edge_conversion_jacobian(rho in 0.1..10.0f64, alpha in -PI..PI, t in -3.0..3.0f64) {
        // Edge perturbation (dy, dφ) → line (ρ, α): J = [−1 t; 0 1].
        let line = Line { rho, alpha, cov: Matrix2::identity() };
        let e = line.to_edge(t).unwrap();
        let f = |p: &DVector<f64>| {
            let x = e.loc.compose(&UncertainLocation::differential(EntityKind::Edge, p));
            let ex = UncertainLocation::exact(x, EntityKind::Edge);
            let l = Line::from_edge(&ex).unwrap();
            DVector::from_vec(vec![l.rho, alpha + cps_spmodel::normalize_angle(l.alpha - alpha)])
        };
        let num = numerical_jacobian(f, &DVector::zeros(2), H);
        let ana = DMatrix::from_row_slice(2, 2, &[-1.0, t, 0.0, 1.0]);
        assert_mat_close(&ana, &num, EPS);
        // and the round trip of the covariance
        let back = Line::from_edge(&e).unwrap();
        assert_relative_eq!(back.rho, rho, epsilon = 1e-9);
        assert_relative_eq!(back.cov, line.cov, epsilon = 1e-9);
    }
}
