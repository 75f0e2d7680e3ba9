#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Hand-built scenes with a known answer, JCBB against an exhaustive search, the
//! incremental joint distance against a batch one, and the search budget.

mod common;
#[path = "../benches/common/scene.rs"]
mod scene;

use approx::assert_relative_eq;
use common::{point_scene, robot_cov, v2};
use cps_association::*;
use cps_spmodel::Location;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn all_strategies(
    model: &EntityModel,
    p: &DMatrix<f64>,
) -> (CompatibilityMatrix, Hypothesis, Hypothesis, JcbbResult) {
    let gate = ChiSquareGate::default();
    let compat = CompatibilityMatrix::compute(model, p, &gate).unwrap();
    let uc = unique_candidate(&compat, p, &gate, UniqueCandidateOptions::default()).unwrap();
    let nn = nearest_neighbour(&compat, p, &gate).unwrap();
    let jc = jcbb(&compat, p, &gate, &JcbbOptions::default()).unwrap();
    (compat, uc, nn, jc)
}

#[test]
fn unambiguous_scene_all_strategies_right() {
    let map = [
        v2(3.0, 2.0),
        v2(5.0, -1.0),
        v2(6.0, 1.5),
        v2(2.0, -2.5),
        v2(8.0, 0.0),
    ];
    let x_wr = Location::new(0.0, 0.0, 0.0);
    let x_true = Location::new(0.12, -0.08, 0.02);
    let model = point_scene(x_wr, x_true, &map, &map[..4], 0.01, 0.01);
    let p = robot_cov(0.3, 0.05);
    let (_, uc, nn, jc) = all_strategies(&model, &p);
    let truth = vec![Some(0), Some(1), Some(2), Some(3)];
    assert_eq!(uc.pairing, truth);
    assert_eq!(nn.pairing, truth);
    assert_eq!(jc.hypothesis.pairing, truth);
    assert!(jc.is_complete() && jc.hypothesis.jointly_compatible && nn.jointly_compatible);
    assert_eq!(jc.hypothesis.dim, 8);
}

/// Two map corners 10 cm apart (3 and 4); the robot is 10 cm behind its estimate, so each
/// of their observations lands on the other corner's prediction.
fn twin_corner_scene() -> (EntityModel, DMatrix<f64>) {
    let map = [
        v2(3.0, 2.0),
        v2(5.0, -1.0),
        v2(6.0, 1.5),
        v2(4.0, 0.0),
        v2(4.1, 0.0),
    ];
    let x_wr = Location::new(0.0, 0.0, 0.0);
    let x_true = Location::new(-0.1, 0.0, 0.0);
    (
        point_scene(x_wr, x_true, &map, &map, 0.01, 0.01),
        robot_cov(0.3, 0.03),
    )
}

#[test]
fn ambiguous_scene_nn_wrong_jcbb_right() {
    let (model, p) = twin_corner_scene();
    let (compat, uc, nn, jc) = all_strategies(&model, &p);
    // Both twins are individually compatible with both observations.
    for i in [3, 4] {
        assert!(compat.is_compatible(i, 3) && compat.is_compatible(i, 4));
    }
    let truth: Vec<_> = (0..5).map(Some).collect();
    assert_eq!(nn.pairing[3], Some(4), "nearest neighbour is fooled");
    assert_ne!(nn.pairing, truth);
    assert!(!nn.jointly_compatible);
    assert_eq!(jc.hypothesis.pairing, truth);
    assert!(jc.is_complete());
    // Without a state update, unique candidate leaves the twins unpaired.
    assert_eq!(uc.pairing, vec![Some(0), Some(1), Some(2), None, None]);
}

/// The paper's rounds with an EIF-like robot update in between: the first round fixes the
/// robot well enough that the twins have a single candidate each in the second.
#[test]
fn unique_candidate_rounds_with_state_update() {
    let (mut model, mut p) = twin_corner_scene();
    let gate = ChiSquareGate::default();
    let mut uc = UniqueCandidate::new(model.num_observations(), model.num_features());
    let mut sizes = Vec::new();
    loop {
        let compat =
            CompatibilityMatrix::compute_for(&model, &p, &gate, &uc.remaining_observations())
                .unwrap();
        let round = uc.round(&compat, &p, &gate).unwrap();
        if round.pairs.is_empty() {
            break;
        }
        assert!(round.jointly_compatible);
        sizes.push(round.pairs.len());
        // Implicit-measurement Kalman update of the robot with the round's pairings.
        let lins: Vec<_> = round
            .pairs
            .iter()
            .map(|&(i, j)| compat.candidate(i, j).unwrap().lin.clone())
            .collect();
        let m: usize = lins.iter().map(|l| l.dim()).sum();
        let mut h = DMatrix::zeros(m, 3);
        let mut f = DVector::zeros(m);
        let mut r = DMatrix::zeros(m, m);
        let mut o = 0;
        for l in &lins {
            let d = l.dim();
            h.view_mut((o, 0), (d, 3)).copy_from(&l.dense_h(3));
            f.rows_mut(o, d).copy_from(&l.f);
            r.view_mut((o, o), (d, d))
                .copy_from(&(&l.g * &l.c_y * l.g.transpose()));
            o += d;
        }
        let s = &h * &p * h.transpose() + r;
        let k = &p * h.transpose() * s.clone().try_inverse().unwrap();
        let dx = -(&k * &f);
        p = &p - &k * s * k.transpose();
        p = (&p + p.transpose()) * 0.5;
        model.x_wr = model.x_wr.compose(&Location::new(dx[0], dx[1], dx[2]));
    }
    assert_eq!(sizes, vec![3, 2]);
    let h = uc.hypothesis();
    assert_eq!(h.pairing, (0..5).map(Some).collect::<Vec<_>>());
    assert_eq!(h.dim, 10);
    assert!(h.jointly_compatible);
    assert!((model.x_wr.x + 0.1).abs() < 0.02);
}

/// The same rounds conditioned on the earlier pairings, without a filter in between.
#[test]
fn conditional_unique_candidate_rounds() {
    let (model, p) = twin_corner_scene();
    let gate = ChiSquareGate::default();
    let compat = CompatibilityMatrix::compute(&model, &p, &gate).unwrap();
    let opts = UniqueCandidateOptions {
        conditional: true,
        ..Default::default()
    };
    let mut uc = UniqueCandidate::with_options(5, 5, opts);
    let r1 = uc.round(&compat, &p, &gate).unwrap();
    let r2 = uc.round(&compat, &p, &gate).unwrap();
    let r3 = uc.round(&compat, &p, &gate).unwrap();
    assert_eq!((r1.pairs.len(), r2.pairs.len(), r3.pairs.len()), (3, 2, 0));
    let h = uc.hypothesis();
    assert_eq!(h.pairing, (0..5).map(Some).collect::<Vec<_>>());
    // The rounds' shares add up to the joint distance of the whole hypothesis.
    let (d2, dim) = compat.joint_d2(&p, &h.pairs()).unwrap();
    assert_relative_eq!(h.joint_d2, d2, max_relative = 1e-9);
    assert_eq!(h.dim, dim);
    let one_shot = unique_candidate(&compat, &p, &gate, opts).unwrap();
    assert_eq!(one_shot.pairing, h.pairing);
}

#[test]
fn spurious_observations_left_unpaired() {
    let map = [
        v2(3.0, 2.0),
        v2(5.0, -1.0),
        v2(6.0, 1.5),
        v2(2.0, -2.5),
        v2(4.0, 3.5),
        v2(7.0, -3.0),
    ];
    let x_wr = Location::new(0.0, 0.0, 0.0);
    let x_true = Location::new(0.05, 0.0, 0.0);
    // Real observations of features 0–3; two spurious ones 25 cm from features 4 and 5.
    let seen = [
        map[0],
        map[1],
        map[2],
        map[3],
        map[4] + v2(0.0, -0.25),
        map[5] + v2(-0.2, 0.15),
    ];
    let model = point_scene(x_wr, x_true, &map, &seen, 0.01, 0.01);
    let p = robot_cov(0.3, 0.03);
    let (compat, _, nn, jc) = all_strategies(&model, &p);
    assert!(compat.is_compatible(4, 4) && compat.is_compatible(5, 5));
    assert_eq!(nn.pairing[4], Some(4));
    assert_eq!(
        jc.hypothesis.pairing,
        vec![Some(0), Some(1), Some(2), Some(3), None, None]
    );
    assert_eq!(jc.hypothesis.unpaired(), vec![4, 5]);
}

#[test]
fn jcbb_matches_exhaustive_search_and_batch_distance() {
    let gate = ChiSquareGate::default();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut spec = scene::SceneSpec::new(6, 14);
    spec.num_clutter = 2;
    spec.twin_fraction = 0.6;
    spec.half_side = 3.0;
    let mut nontrivial = 0;
    for _ in 0..40 {
        let sc = scene::generate(&spec, &mut rng);
        let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &gate).unwrap();
        let opts = JcbbOptions {
            order: ObservationOrder::Given,
            max_nodes: None,
            max_time: None,
        };
        let jc = jcbb(&compat, &sc.p, &gate, &opts).unwrap();
        let (n_bf, d2_bf) = common::exhaustive(&compat, &sc.p, &gate);
        assert!(jc.is_complete());
        assert_eq!(jc.hypothesis.num_paired(), n_bf);
        assert_relative_eq!(
            jc.hypothesis.joint_d2,
            d2_bf,
            max_relative = 1e-8,
            epsilon = 1e-10
        );
        // The incremental D² equals the batch one.
        let (d2, dim) = compat.joint_d2(&sc.p, &jc.hypothesis.pairs()).unwrap();
        assert_relative_eq!(
            jc.hypothesis.joint_d2,
            d2,
            max_relative = 1e-8,
            epsilon = 1e-10
        );
        assert_eq!(jc.hypothesis.dim, dim);
        // The default order (which changes which prefixes are tested, so the optimum may
        // differ by a pairing) also ends with a jointly compatible hypothesis.
        let jd = jcbb(&compat, &sc.p, &gate, &JcbbOptions::default()).unwrap();
        assert!(jd.is_complete() && jd.hypothesis.jointly_compatible);
        assert!(jd.hypothesis.num_paired() + 1 >= n_bf);
        if compat.candidates.iter().any(|c| c.len() > 1) {
            nontrivial += 1;
        }
    }
    assert!(nontrivial > 20, "scenes should be ambiguous ({nontrivial})");
}

#[test]
fn budget_returns_best_so_far_and_says_so() {
    let gate = ChiSquareGate::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut spec = scene::SceneSpec::new(20, 50);
    spec.num_clutter = 5;
    let sc = scene::generate(&spec, &mut rng);
    let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &gate).unwrap();
    let full = jcbb(&compat, &sc.p, &gate, &JcbbOptions::default()).unwrap();
    assert!(full.is_complete());
    let cut = jcbb(
        &compat,
        &sc.p,
        &gate,
        &JcbbOptions {
            max_nodes: Some(10),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(cut.termination, Termination::NodeBudget);
    assert!(cut.nodes <= 11);
    assert!(cut.hypothesis.jointly_compatible);
    assert!(cut.hypothesis.num_paired() <= full.hypothesis.num_paired());
    let timed = jcbb(
        &compat,
        &sc.p,
        &gate,
        &JcbbOptions {
            max_nodes: None,
            max_time: Some(std::time::Duration::ZERO),
            ..Default::default()
        },
    )
    .unwrap();
    if full.nodes >= 128 {
        assert_eq!(timed.termination, Termination::TimeBudget);
    }
}

#[test]
fn jcbb_beats_nn_on_ambiguous_scenes() {
    let gate = ChiSquareGate::default();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut spec = scene::SceneSpec::new(12, 40);
    spec.twin_fraction = 0.5;
    spec.num_clutter = 2;
    let (mut nn_ok, mut jc_ok, mut nn_right, mut jc_right) = (0, 0, 0, 0);
    let runs = 60;
    for _ in 0..runs {
        let sc = scene::generate(&spec, &mut rng);
        let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &gate).unwrap();
        let nn = nearest_neighbour(&compat, &sc.p, &gate).unwrap();
        let jc = jcbb(&compat, &sc.p, &gate, &JcbbOptions::default()).unwrap();
        let (a, all_a) = scene::score(&nn.pairing, &sc.truth);
        let (b, all_b) = scene::score(&jc.hypothesis.pairing, &sc.truth);
        nn_right += a;
        jc_right += b;
        nn_ok += all_a as usize;
        jc_ok += all_b as usize;
    }
    eprintln!(
        "fully right: NN {nn_ok}/{runs}, JCBB {jc_ok}/{runs}; pairings right: NN {nn_right}, JCBB {jc_right}"
    );
    assert!(jc_ok > nn_ok + runs / 10);
    assert!(jc_right > nn_right);
}

#[test]
fn wrong_sizes_are_errors() {
    let (model, _) = twin_corner_scene();
    let gate = ChiSquareGate::default();
    let bad = DMatrix::<f64>::identity(4, 4);
    assert!(matches!(
        CompatibilityMatrix::compute(&model, &bad, &gate),
        Err(AssocError::DimensionMismatch { .. })
    ));
    let compat = CompatibilityMatrix::compute(&model, &robot_cov(0.3, 0.03), &gate).unwrap();
    assert!(jcbb(&compat, &bad, &gate, &JcbbOptions::default()).is_err());
    assert!(matches!(
        compat.joint_d2(&robot_cov(0.3, 0.03), &[(0, 0), (1, 0)]),
        Err(AssocError::InvalidPairing { .. })
    ));
    let mut uc = UniqueCandidate::new(2, 5);
    assert!(uc.round(&compat, &robot_cov(0.3, 0.03), &gate).is_err());
    // A tampered matrix (public fields) is reported, not a panic.
    let mut bad_compat = compat.clone();
    bad_compat.candidates[0][0].feature = 99;
    let p = robot_cov(0.3, 0.03);
    assert!(matches!(
        jcbb(&bad_compat, &p, &gate, &JcbbOptions::default()),
        Err(AssocError::InvalidPairing { .. })
    ));
    assert!(nearest_neighbour(&bad_compat, &p, &gate).is_err());
    let mut uc = UniqueCandidate::new(5, 5);
    assert!(uc.round(&bad_compat, &p, &gate).is_err());
}
