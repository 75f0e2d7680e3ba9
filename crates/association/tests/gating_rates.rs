#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Statistical test of the individual gate: with noise consistent with the covariances,
//! a fraction ≈ α of the true pairings is rejected (and `D²` has mean ≈ m), for the
//! point–point, ray–point and edge–edge pairings, with the feature in the state (SLAM)
//! and outside it (a priori map).

use cps_association::{ChiSquareGate, EntityModel, MapFeature, PairingModel, mahalanobis};
use cps_spmodel::{EntityKind, Location, UncertainLocation};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A sample of `p ~ N(0, diag(σ²))`, as the differential location `Bᵀp`, inverted: the
/// estimate is `x̂ = x ⊕ ⊖(Bᵀp)` so that `x = x̂ ⊕ Bᵀp` exactly.
fn perturb(x: &Location, kind: EntityKind, sig: &[f64], rng: &mut ChaCha8Rng) -> Location {
    let n = Normal::new(0.0, 1.0).unwrap();
    let p = DVector::from_iterator(sig.len(), sig.iter().map(|s| s * n.sample(rng)));
    x.compose(&UncertainLocation::differential(kind, &p).inverse())
}

fn diag(sig: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_iterator(
        sig.len(),
        sig.iter().map(|s| s * s),
    ))
}

/// Rejection rate and mean D² of true pairings over `trials` seeded trials.
fn rates(
    ek: EntityKind,
    gk: EntityKind,
    in_state: bool,
    alpha: f64,
    trials: usize,
    seed: u64,
) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let gate = ChiSquareGate::new(alpha).unwrap();
    let s_r = [0.05, 0.05, 0.02];
    let s_e: Vec<f64> = match ek {
        EntityKind::Point => vec![0.02, 0.02],
        _ => vec![0.02, 0.01],
    };
    let s_g: Vec<f64> = match gk {
        EntityKind::Point => vec![0.02, 0.02],
        _ => vec![0.02, 0.01],
    };
    let (mut rejected, mut sum) = (0usize, 0.0);
    for t in 0..trials {
        let a = t as f64 * 0.37;
        let x_wr_true = Location::new(a.cos(), a.sin(), 0.3 * a);
        let x_wg_true = match gk {
            EntityKind::Point => Location::new(3.0 + a.sin(), 2.0 * a.cos(), 0.0),
            _ => Location::new(2.0 + a.sin(), 1.0, 1.2 + 0.2 * a.cos()),
        };
        // The true observation: for a ray, the ray from the robot through the point; for
        // a point or an edge, the feature itself seen from the robot.
        let x_rg = x_wr_true.relative(&x_wg_true);
        let x_re_true = match (ek, gk) {
            (EntityKind::Edge, EntityKind::Point) => Location::new(0.0, 0.0, x_rg.y.atan2(x_rg.x)),
            _ => x_rg,
        };
        let x_wr = perturb(&x_wr_true, EntityKind::Robot, &s_r, &mut rng);
        let x_wg = perturb(&x_wg_true, gk, &s_g, &mut rng);
        let x_re = perturb(&x_re_true, ek, &s_e, &mut rng);
        let o = UncertainLocation::centered(x_re, ek, diag(&s_e)).unwrap();
        let g = UncertainLocation::centered(x_wg, gk, diag(&s_g)).unwrap();
        let (feature, n) = if in_state {
            (MapFeature::in_state(g, 3), 5)
        } else {
            (MapFeature::a_priori(g), 3)
        };
        let model = EntityModel::new(x_wr, Some(0), vec![o], vec![feature], n).unwrap();
        let mut p = DMatrix::zeros(n, n);
        p.view_mut((0, 0), (3, 3)).copy_from(&diag(&s_r));
        if in_state {
            p.view_mut((3, 3), (2, 2)).copy_from(&diag(&s_g));
        }
        let lin = model.linearize(0, 0).unwrap().unwrap();
        let (d2, _) = mahalanobis(&lin, &p, 0, 0).unwrap();
        sum += d2;
        if !gate.accepts(d2, lin.dim()) {
            rejected += 1;
        }
    }
    (rejected as f64 / trials as f64, sum / trials as f64)
}

fn check(ek: EntityKind, gk: EntityKind, m: f64, seed: u64) {
    let trials = 4000;
    for in_state in [false, true] {
        for alpha in [0.05, 0.01] {
            let (rate, mean) = rates(ek, gk, in_state, alpha, trials, seed);
            // Binomial standard deviation; 4σ plus a little linearisation slack.
            let sd = (alpha * (1.0 - alpha) / trials as f64).sqrt();
            assert!(
                (rate - alpha).abs() < 4.0 * sd + 0.002,
                "{ek:?}-{gk:?} in_state={in_state} α={alpha}: rejected {rate}"
            );
            // Mean of χ²(m) is m, its sd √(2m/N).
            assert!(
                (mean - m).abs() < 4.0 * (2.0 * m / trials as f64).sqrt() + 0.02,
                "mean D² {mean}"
            );
        }
    }
}

#[test]
fn point_point_rejects_alpha() {
    check(EntityKind::Point, EntityKind::Point, 2.0, 1);
}

#[test]
fn ray_point_rejects_alpha() {
    check(EntityKind::Edge, EntityKind::Point, 1.0, 2);
}

#[test]
fn edge_edge_rejects_alpha() {
    check(EntityKind::Edge, EntityKind::Edge, 2.0, 3);
}
