#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Re-linearisation: the state correction against the dense EKF formula, and the joint
//! test of the true hypothesis before and after re-linearising at the corrected state.

#[path = "../benches/common/scene.rs"]
mod scene;

use approx::assert_relative_eq;
use cps_association::*;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn truth_pairs(compat: &CompatibilityMatrix, truth: &[Option<usize>]) -> Vec<(usize, usize)> {
    truth
        .iter()
        .enumerate()
        .filter_map(|(i, t)| t.filter(|&j| compat.is_compatible(i, j)).map(|j| (i, j)))
        .collect()
}

#[test]
fn state_correction_is_the_ekf_update() {
    let gate = ChiSquareGate::default();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let sc = scene::generate(&scene::SceneSpec::new(6, 12), &mut rng);
    let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &gate).unwrap();
    let pairs = truth_pairs(&compat, &sc.truth);
    let n = sc.model.state_dim;
    let delta = compat.state_correction(&sc.p, &pairs).unwrap();
    // Dense: H (m × n), R, f; δ = −P Hᵀ (H P Hᵀ + R)⁻¹ f.
    let lins: Vec<_> = pairs
        .iter()
        .map(|&(i, j)| compat.candidate(i, j).unwrap().lin.clone())
        .collect();
    let m: usize = lins.iter().map(|l| l.dim()).sum();
    let (mut h, mut r, mut f) = (
        DMatrix::zeros(m, n),
        DMatrix::zeros(m, m),
        DVector::zeros(m),
    );
    let mut o = 0;
    for l in &lins {
        let d = l.dim();
        h.view_mut((o, 0), (d, n)).copy_from(&l.dense_h(n));
        r.view_mut((o, o), (d, d))
            .copy_from(&(&l.g * &l.c_y * l.g.transpose()));
        f.rows_mut(o, d).copy_from(&l.f);
        o += d;
    }
    let s = &h * &sc.p * h.transpose() + r;
    let dense = -(&sc.p * h.transpose() * s.try_inverse().unwrap() * f);
    assert_relative_eq!(delta, dense, epsilon = 1e-9, max_relative = 1e-7);
    assert_eq!(
        compat.state_correction(&sc.p, &[]).unwrap(),
        DVector::zeros(n)
    );
    // δ = 0 changes nothing.
    let same = Relinearized::new(sc.model.clone(), DVector::zeros(n)).unwrap();
    let c2 = CompatibilityMatrix::compute(&same, &sc.p, &gate).unwrap();
    for i in 0..compat.num_observations() {
        assert_eq!(compat.candidates(i).len(), c2.candidates(i).len());
    }
    assert!(Relinearized::new(sc.model.clone(), DVector::zeros(n + 1)).is_err());
}

#[test]
fn relinearising_restores_the_joint_test_of_the_truth() {
    let gate = ChiSquareGate::default();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut spec = scene::SceneSpec::new(15, 60);
    spec.sigma_phi = 8f64.to_radians();
    let (mut before, mut after, runs) = (0, 0, 40);
    let (mut same_lists, mut total_lists) = (0, 0);
    for _ in 0..runs {
        let sc = scene::generate(&spec, &mut rng);
        let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &gate).unwrap();
        let pairs = truth_pairs(&compat, &sc.truth);
        let (d2, dim) = compat.joint_d2(&sc.p, &pairs).unwrap();
        before += usize::from(gate.accepts(d2, dim));
        let delta = compat.state_correction(&sc.p, &pairs).unwrap();
        let relin = Relinearized::new(sc.model.shifted(&delta).unwrap(), delta).unwrap();
        let all: Vec<usize> = (0..relin.num_observations()).collect();
        let c2 = CompatibilityMatrix::compute_for(&relin, &sc.p, &gate, &all).unwrap();
        // Re-testing only the pairs kept by the prior pre-gate finds the same candidates here.
        let lists = sc.model.pre_gate_all(&all, &sc.p, &gate);
        let c3 = CompatibilityMatrix::compute_pairs(&relin, &sc.p, &gate, &all, &lists).unwrap();
        for i in &all {
            let a: Vec<usize> = c2.candidates(*i).iter().map(|c| c.feature).collect();
            let b: Vec<usize> = c3.candidates(*i).iter().map(|c| c.feature).collect();
            same_lists += usize::from(a == b);
            total_lists += 1;
        }
        let pairs2: Vec<_> = pairs
            .iter()
            .copied()
            .filter(|&(i, j)| c2.is_compatible(i, j))
            .collect();
        let (d2b, dimb) = c2.joint_d2(&sc.p, &pairs2).unwrap();
        after += usize::from(gate.accepts(d2b, dimb) && pairs2.len() == pairs.len());
    }
    eprintln!(
        "true hypothesis jointly compatible: {before}/{runs} at the prior, {after}/{runs} relinearised"
    );
    assert!(after >= before + runs / 5, "{before} → {after}");
    assert!(after as f64 >= 0.8 * runs as f64);
    assert!(
        same_lists as f64 >= 0.98 * total_lists as f64,
        "{same_lists}/{total_lists}"
    );
}

#[test]
fn relinearized_jcbb_pairs_more_correctly() {
    let gate = ChiSquareGate::default();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut spec = scene::SceneSpec::new(15, 60);
    spec.sigma_phi = 8f64.to_radians();
    spec.num_clutter = 2;
    let (mut one, mut two, runs) = (0, 0, 30);
    for _ in 0..runs {
        let sc = scene::generate(&spec, &mut rng);
        let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &gate).unwrap();
        let a = jcbb(&compat, &sc.p, &gate, &JcbbOptions::default()).unwrap();
        let b = jcbb_relinearized(&sc.model, &sc.p, &gate, &JcbbOptions::default(), 2).unwrap();
        assert!(b.result.hypothesis.num_paired() >= a.hypothesis.num_paired());
        assert!(b.result.hypothesis.jointly_compatible);
        assert_eq!(b.delta.len(), sc.model.state_dim);
        // The returned matrix holds the returned pairings.
        for (i, j) in b.result.hypothesis.pairs() {
            assert!(b.compat.is_compatible(i, j));
        }
        one += scene::score(&a.hypothesis.pairing, &sc.truth).0;
        two += scene::score(&b.result.hypothesis.pairing, &sc.truth).0;
    }
    eprintln!(
        "pairings right: JCBB {one}, re-linearised {two} of {}",
        runs * 17
    );
    assert!(two > one);
}
