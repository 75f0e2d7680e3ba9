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

#[path = "../benches/common/scene.rs"]
mod scene;

/// The joint distance of the true hypothesis, correlated through the robot and the common
/// map error, follows χ²(dim): about α of the true hypotheses fail the joint gate.
#[test]
fn joint_test_of_true_hypotheses_rejects_alpha() {
    use cps_association::CompatibilityMatrix;
    use rand::SeedableRng;
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut spec = scene::SceneSpec::new(6, 20);
    // Small errors: the linear regime, where the χ² law is exact.
    spec.sigma_xy = 0.05;
    spec.sigma_phi = 0.5f64.to_radians();
    let wide = ChiSquareGate::new(1e-12).unwrap();
    let gate = ChiSquareGate::new(0.05).unwrap();
    let trials = 1500;
    let (mut rejected, mut sum_ratio) = (0usize, 0.0);
    for _ in 0..trials {
        let sc = scene::generate(&spec, &mut rng);
        let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &wide).unwrap();
        let pairs: Vec<(usize, usize)> = sc
            .truth
            .iter()
            .enumerate()
            .filter_map(|(i, t)| t.map(|j| (i, j)))
            .collect();
        let (d2, dim) = compat.joint_d2(&sc.p, &pairs).unwrap();
        assert_eq!(dim, 12);
        sum_ratio += d2 / dim as f64;
        rejected += usize::from(!gate.accepts(d2, dim));
    }
    let rate = rejected as f64 / trials as f64;
    let sd = (0.05f64 * 0.95 / trials as f64).sqrt();
    assert!(
        (rate - 0.05).abs() < 4.0 * sd + 0.003,
        "joint rejection rate {rate}"
    );
    // E[D²/dim] = 1 with sd √(2/dim)/√N.
    let mean = sum_ratio / trials as f64;
    assert!(
        (mean - 1.0).abs() < 4.0 * (2.0f64 / 12.0).sqrt() / (trials as f64).sqrt() + 0.01,
        "mean D²/dim {mean}"
    );
}
