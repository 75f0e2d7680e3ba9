#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Behaviours checked against hand-computed values: the distances and covariances of small
//! problems, the unique-candidate rules one by one, JCBB on trees larger than its node and
//! time budgets, the pre-gate next to the gate, and the χ² quantile where the distribution
//! library alone is inaccurate. Each test pins a behaviour the experiments rely on (see
//! docs/testing.md: these are the tests that kill the surviving mutants).

mod common;
#[path = "../benches/common/scene.rs"]
mod scene;

use cps_association::*;
use cps_spmodel::{EntityKind, Location, UncertainLocation, point_entity};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Readings `z_i = x + c_j + noise` of a 1-D robot `x` (state index 0, H = −1) against
/// features `c_j`, each reading with variance `r`.
struct Ruler {
    z: Vec<f64>,
    c: Vec<f64>,
    r: f64,
}

impl PairingModel for Ruler {
    fn num_observations(&self) -> usize {
        self.z.len()
    }
    fn num_features(&self) -> usize {
        self.c.len()
    }
    fn state_dim(&self) -> usize {
        1
    }
    fn linearize(&self, i: usize, j: usize) -> Result<Option<Linearization>> {
        Ok(Some(Linearization {
            f: DVector::from_element(1, self.z[i] - self.c[j]),
            h: vec![StateBlock::new(0, DMatrix::from_element(1, 1, -1.0))],
            g: DMatrix::from_element(1, 1, 1.0),
            c_y: DMatrix::from_element(1, 1, self.r),
        }))
    }
}

fn p1(v: f64) -> DMatrix<f64> {
    DMatrix::from_element(1, 1, v)
}

#[test]
fn individual_distance_and_covariance_by_hand() {
    // S = H P Hᵀ + G C_y Gᵀ = 0.04 + 0.01 = 0.05; D² = 0.1² / 0.05 = 0.2.
    let m = Ruler {
        z: vec![1.1],
        c: vec![1.0, 9.0],
        r: 0.01,
    };
    let p = p1(0.04);
    let lin = m.linearize(0, 0).unwrap().unwrap();
    let s = innovation_covariance(&lin, &p, 0, 0).unwrap();
    assert!((s[(0, 0)] - 0.05).abs() < 1e-15, "S = {}", s[(0, 0)]);
    let (d2, _) = mahalanobis(&lin, &p, 0, 0).unwrap();
    assert!((d2 - 0.2).abs() < 1e-12, "D² = {d2}");
    let compat = CompatibilityMatrix::compute(&m, &p, &ChiSquareGate::default()).unwrap();
    assert!((compat.d2(0, 0).unwrap() - 0.2).abs() < 1e-12);
    // Feature 1 is 7.9 m away: D² = 62.41 / 0.05, far outside the gate.
    assert_eq!(compat.d2(0, 1), None);
    assert!(compat.is_compatible(0, 0) && !compat.is_compatible(0, 1));
    // A 2-D case with a robot term and a cross term: S = H P Hᵀ + G C Gᵀ.
    let h = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, -2.0, 0.0, 1.0, 3.0]);
    let g = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
    let lin2 = Linearization {
        f: DVector::from_vec(vec![0.3, -0.2]),
        h: vec![StateBlock::new(0, h.clone())],
        g: g.clone(),
        c_y: DMatrix::from_row_slice(2, 2, &[0.02, 0.005, 0.005, 0.03]),
    };
    let pp = DMatrix::from_row_slice(3, 3, &[0.1, 0.02, 0.0, 0.02, 0.2, 0.01, 0.0, 0.01, 0.05]);
    let want = &h * &pp * h.transpose() + &g * &lin2.c_y * g.transpose();
    let s2 = innovation_covariance(&lin2, &pp, 0, 0).unwrap();
    assert!((s2 - &want).amax() < 1e-14);
    let (d2b, _) = mahalanobis(&lin2, &pp, 0, 0).unwrap();
    let want_d2 = lin2.f.dot(&(want.try_inverse().unwrap() * &lin2.f));
    assert!((d2b - want_d2).abs() < 1e-12);
}

#[test]
fn joint_distance_by_hand() {
    // Two readings of the same robot: S_ℋ = [[P + r, P], [P, P + r]].
    let m = Ruler {
        z: vec![1.3, 2.1],
        c: vec![1.0, 2.0],
        r: 0.01,
    };
    let p = p1(0.09);
    let gate = ChiSquareGate::new(0.01).unwrap();
    let compat = CompatibilityMatrix::compute(&m, &p, &gate).unwrap();
    let (d2, dim) = compat.joint_d2(&p, &[(0, 0), (1, 1)]).unwrap();
    let s = DMatrix::from_row_slice(2, 2, &[0.1, 0.09, 0.09, 0.1]);
    let f = DVector::from_vec(vec![0.3, 0.1]);
    let want = f.dot(&(s.try_inverse().unwrap() * &f));
    assert_eq!(dim, 2);
    assert!((d2 - want).abs() < 1e-10, "{d2} vs {want}");
    // The EKF correction δ = −P Hᵀ S⁻¹ f.
    let delta = compat.state_correction(&p, &[(0, 0), (1, 1)]).unwrap();
    let ht = DMatrix::from_row_slice(1, 2, &[-1.0, -1.0]);
    let s_inv = DMatrix::from_row_slice(2, 2, &[0.1, 0.09, 0.09, 0.1])
        .try_inverse()
        .unwrap();
    let want_delta = -(&p * ht * s_inv * f)[(0, 0)];
    assert!((delta[0] - want_delta).abs() < 1e-10);
    let h = Hypothesis::from_pairs(&compat, &p, &gate, &[(0, 0), (1, 1)]).unwrap();
    assert_eq!(h.pairing, vec![Some(0), Some(1)]);
    assert!((h.joint_d2 - want).abs() < 1e-10);
    assert_eq!(
        h.jointly_compatible,
        want <= chi2_quantile(2, 0.01).unwrap()
    );
}

/// σ(S) = √(P + r) = 0.01·√2; the α = 0.05 gate accepts |f| ≤ 0.0277.
fn tight_ruler(z: Vec<f64>, c: Vec<f64>) -> (Ruler, DMatrix<f64>) {
    (Ruler { z, c, r: 1e-4 }, p1(1e-4))
}

fn rounds(m: &Ruler, p: &DMatrix<f64>, opts: UniqueCandidateOptions) -> Vec<Round> {
    let gate = ChiSquareGate::default();
    let compat = CompatibilityMatrix::compute(m, p, &gate).unwrap();
    let mut uc = UniqueCandidate::with_options(m.z.len(), m.c.len(), opts);
    let mut out = Vec::new();
    loop {
        let r = uc.round(&compat, p, &gate).unwrap();
        if r.pairs.is_empty() {
            break;
        }
        out.push(r);
    }
    out
}

#[test]
fn two_observations_sharing_their_sole_candidate_pair_neither() {
    // Both readings are compatible with feature 0 only.
    let (m, p) = tight_ruler(vec![1.0, 1.02], vec![1.01, 5.0]);
    let gate = ChiSquareGate::default();
    let compat = CompatibilityMatrix::compute(&m, &p, &gate).unwrap();
    assert_eq!(compat.candidates(0).len(), 1);
    assert_eq!(compat.candidates(1).len(), 1);
    assert!(rounds(&m, &p, UniqueCandidateOptions::default()).is_empty());
    let h = unique_candidate(&compat, &p, &gate, UniqueCandidateOptions::default()).unwrap();
    assert_eq!(h.pairing, vec![None, None]);
    // Either reading alone pairs.
    let (m1, p1) = tight_ruler(vec![1.02], vec![1.01, 5.0]);
    let r = rounds(&m1, &p1, UniqueCandidateOptions::default());
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].pairs, vec![(0, 0)]);
}

#[test]
fn require_mutual_refuses_a_feature_wanted_by_two_observations() {
    // Reading 0 sees only feature 0; reading 1 sees features 0 and 1.
    let (m, p) = tight_ruler(vec![1.0, 1.05], vec![1.025, 1.07]);
    let gate = ChiSquareGate::default();
    let compat = CompatibilityMatrix::compute(&m, &p, &gate).unwrap();
    assert_eq!(compat.candidates(0).len(), 1);
    assert_eq!(compat.candidates(1).len(), 2);
    // The paper's rule: round 1 pairs 0–0, round 2 then finds 1–1 unique.
    let r = rounds(&m, &p, UniqueCandidateOptions::default());
    assert_eq!(r.len(), 2);
    assert_eq!(r[0].pairs, vec![(0, 0)]);
    assert_eq!(r[1].pairs, vec![(1, 1)]);
    // Mutual: feature 0 is compatible with two readings, so nothing is paired.
    let mutual = UniqueCandidateOptions {
        require_mutual: true,
        ..Default::default()
    };
    assert!(rounds(&m, &p, mutual).is_empty());
    let h = unique_candidate(&compat, &p, &gate, mutual).unwrap();
    assert_eq!(h.pairing, vec![None, None]);
    let h = unique_candidate(&compat, &p, &gate, UniqueCandidateOptions::default()).unwrap();
    assert_eq!(h.pairing, vec![Some(0), Some(1)]);
}

#[test]
fn a_round_of_incompatible_pairs_is_reported_incompatible() {
    // A robot of σ 0.3 m: each reading alone is compatible (D² ≈ 1), but one says the robot
    // is 0.3 m ahead and the other 0.3 m behind — jointly impossible.
    let m = Ruler {
        z: vec![1.3, 4.7],
        c: vec![1.0, 5.0],
        r: 1e-4,
    };
    let p = p1(0.09);
    let gate = ChiSquareGate::default();
    let compat = CompatibilityMatrix::compute(&m, &p, &gate).unwrap();
    let r = rounds(&m, &p, UniqueCandidateOptions::default());
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].pairs, vec![(0, 0), (1, 1)]);
    let (d2, dim) = compat.joint_d2(&p, &[(0, 0), (1, 1)]).unwrap();
    assert_eq!(r[0].dim, dim);
    assert!((r[0].joint_d2 - d2).abs() < 1e-9);
    assert!(d2 > 100.0, "{d2}");
    assert!(!r[0].jointly_compatible);
    let h = unique_candidate(&compat, &p, &gate, UniqueCandidateOptions::default()).unwrap();
    assert!(!h.jointly_compatible);
    // The state-updating form reports the same through its accumulated hypothesis.
    let mut uc = UniqueCandidate::new(2, 2);
    uc.round(&compat, &p, &gate).unwrap();
    let acc = uc.hypothesis();
    assert!(!acc.jointly_compatible && acc.dim == 2 && (acc.joint_d2 - d2).abs() < 1e-9);
    // And a consistent pair is reported compatible.
    let ok = Ruler {
        z: vec![1.3, 5.3],
        c: vec![1.0, 5.0],
        r: 1e-4,
    };
    let compat = CompatibilityMatrix::compute(&ok, &p, &gate).unwrap();
    let h = unique_candidate(&compat, &p, &gate, UniqueCandidateOptions::default()).unwrap();
    assert!(h.jointly_compatible && h.num_paired() == 2);
}

#[test]
fn conditional_rounds_drop_candidates_that_contradict_earlier_pairings() {
    // Reading 0 pins the robot at +0.3 m. Reading 1 has two candidates at first (the
    // robot is uncertain), but given reading 0 only feature 1 (also +0.3) remains.
    let m = Ruler {
        z: vec![1.3, 5.3],
        c: vec![1.0, 5.0, 5.55],
        r: 1e-4,
    };
    let p = p1(0.09);
    let gate = ChiSquareGate::default();
    let compat = CompatibilityMatrix::compute(&m, &p, &gate).unwrap();
    assert_eq!(compat.candidates(0).len(), 1);
    assert_eq!(compat.candidates(1).len(), 2);
    let plain = unique_candidate(&compat, &p, &gate, UniqueCandidateOptions::default()).unwrap();
    assert_eq!(plain.pairing, vec![Some(0), None]);
    let cond = UniqueCandidateOptions {
        conditional: true,
        ..Default::default()
    };
    let h = unique_candidate(&compat, &p, &gate, cond).unwrap();
    assert_eq!(h.pairing, vec![Some(0), Some(1)]);
}

/// Ambiguous scenes (many twins, an uncertain robot) whose interpretation trees have
/// hundreds of nodes: backtracking must restore every candidate's conditional state.
fn big_tree_scenes() -> Vec<scene::Scene> {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut spec = scene::SceneSpec::new(8, 16);
    spec.num_clutter = 3;
    spec.twin_fraction = 1.0;
    spec.half_side = 2.0;
    spec.sigma_xy = 0.8;
    spec.sigma_phi = 12f64.to_radians();
    (0..12).map(|_| scene::generate(&spec, &mut rng)).collect()
}

#[test]
fn jcbb_on_large_trees_equals_the_exhaustive_search() {
    let gate = ChiSquareGate::default();
    let opts = JcbbOptions {
        order: ObservationOrder::Given,
        max_nodes: None,
        max_time: None,
    };
    let mut large = 0;
    for sc in big_tree_scenes() {
        let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &gate).unwrap();
        let jc = jcbb(&compat, &sc.p, &gate, &opts).unwrap();
        assert!(jc.is_complete(), "stopped after {} nodes", jc.nodes);
        let (n, d2) = common::exhaustive(&compat, &sc.p, &gate);
        assert_eq!(
            jc.hypothesis.num_paired(),
            n,
            "pairings ({} nodes)",
            jc.nodes
        );
        assert!(
            (jc.hypothesis.joint_d2 - d2).abs() <= 1e-8 * d2.max(1.0),
            "D² {} vs exhaustive {d2} ({} nodes)",
            jc.hypothesis.joint_d2,
            jc.nodes
        );
        let (bd2, dim) = compat.joint_d2(&sc.p, &jc.hypothesis.pairs()).unwrap();
        assert!((bd2 - jc.hypothesis.joint_d2).abs() <= 1e-8 * bd2.max(1.0));
        assert_eq!(dim, jc.hypothesis.dim);
        assert!(jc.hypothesis.jointly_compatible);
        if jc.nodes > 128 {
            large += 1;
        }
        // Every other order ends jointly compatible with at most one pairing fewer.
        for order in [
            ObservationOrder::FewestCandidatesFirst,
            ObservationOrder::Dynamic,
        ] {
            let o = jcbb(
                &compat,
                &sc.p,
                &gate,
                &JcbbOptions {
                    order,
                    max_nodes: None,
                    max_time: None,
                },
            )
            .unwrap();
            assert!(o.is_complete() && o.hypothesis.jointly_compatible);
            assert!(o.hypothesis.num_paired() + 1 >= n);
        }
    }
    assert!(large >= 4, "only {large} scenes with trees over 128 nodes");
}

#[test]
fn budgets_stop_exactly_where_they_say() {
    let gate = ChiSquareGate::default();
    let sc = big_tree_scenes()
        .into_iter()
        .find(|sc| {
            let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &gate).unwrap();
            let jc = jcbb(
                &compat,
                &sc.p,
                &gate,
                &JcbbOptions {
                    order: ObservationOrder::Given,
                    max_nodes: None,
                    max_time: None,
                },
            )
            .unwrap();
            jc.nodes > 200
        })
        .expect("a scene with a tree of over 200 nodes");
    let compat = CompatibilityMatrix::compute(&sc.model, &sc.p, &gate).unwrap();
    let base = JcbbOptions {
        order: ObservationOrder::Given,
        max_nodes: None,
        max_time: None,
    };
    let full = jcbb(&compat, &sc.p, &gate, &base).unwrap();
    assert_eq!(full.termination, Termination::Complete);
    // A node budget stops at the first node beyond it.
    for budget in [10u64, 64, 100] {
        let cut = jcbb(
            &compat,
            &sc.p,
            &gate,
            &JcbbOptions {
                max_nodes: Some(budget),
                ..base
            },
        )
        .unwrap();
        assert_eq!(cut.termination, Termination::NodeBudget);
        assert_eq!(cut.nodes, budget + 1);
        assert!(cut.hypothesis.jointly_compatible);
        assert!(cut.hypothesis.num_paired() <= full.hypothesis.num_paired());
    }
    // A budget the search does not reach changes nothing.
    let roomy = jcbb(
        &compat,
        &sc.p,
        &gate,
        &JcbbOptions {
            max_nodes: Some(full.nodes),
            ..base
        },
    )
    .unwrap();
    assert_eq!(roomy, full);
    // The clock is read every 64 nodes: an expired deadline stops at node 64.
    let timed = jcbb(
        &compat,
        &sc.p,
        &gate,
        &JcbbOptions {
            max_time: Some(std::time::Duration::ZERO),
            ..base
        },
    )
    .unwrap();
    assert_eq!(timed.termination, Termination::TimeBudget);
    assert_eq!(timed.nodes, 64);
    // A generous deadline is never hit.
    let slow = jcbb(
        &compat,
        &sc.p,
        &gate,
        &JcbbOptions {
            max_time: Some(std::time::Duration::from_secs(3600)),
            ..base
        },
    )
    .unwrap();
    assert_eq!(slow, full);
}

/// A point observation at `obs` (robot frame) against an a priori map point at `map` of a
/// robot at `x` with covariance `p`; `D²` by the full test.
fn point_pair(
    x: Location,
    obs: Vector2<f64>,
    map: Vector2<f64>,
    p: &DMatrix<f64>,
) -> (EntityModel, f64) {
    let o = point_entity(obs, Matrix2::identity() * 1e-6).unwrap();
    let g = point_entity(map, Matrix2::identity() * 1e-6).unwrap();
    let model = EntityModel::new(x, Some(0), vec![o], vec![MapFeature::a_priori(g)], 3).unwrap();
    let lin = model.linearize(0, 0).unwrap().unwrap();
    let (d2, _) = mahalanobis(&lin, p, 0, 0).unwrap();
    (model, d2)
}

#[test]
fn pre_gate_keeps_pairs_just_inside_the_gate() {
    // The robot's uncertainty is almost all along x (σx = 0.5 m, σy = σφ ≈ 0): S is close to
    // rank one, so the bound |f|² ≤ χ²·tr S is nearly tight, and pairs whose innovation
    // lies along x just inside the gate must pass the pre-gate.
    let gate = ChiSquareGate::default();
    let thr = gate.threshold(2);
    let p = DMatrix::from_diagonal(&DVector::from_vec(vec![0.25, 1e-8, 1e-10]));
    let x = Location::new(0.0, 0.0, 0.0);
    let mut kept_near = 0;
    for k in 0..40 {
        // Innovation along x, of D² from 0.80·χ² to 0.999·χ².
        let frac = 0.80 + 0.199 * k as f64 / 39.0;
        let dx = (frac * thr * 0.25).sqrt();
        let (model, d2) = point_pair(x, Vector2::new(2.0 + dx, 1.0), Vector2::new(2.0, 1.0), &p);
        assert!(d2 <= thr, "{d2} > {thr}");
        assert!(
            model.pre_gate(0, 0, &p, &gate),
            "pre-gate drops a compatible pair at D² = {d2:.4} (χ² {thr:.4})"
        );
        let all = model.pre_gate_all(&[0], &p, &gate);
        assert_eq!(all, vec![vec![0]]);
        if frac > 0.99 {
            kept_near += 1;
        }
        // Just outside the gate the full test rejects; the pre-gate may or may not.
        let dx_out = (1.01 * thr * 0.25).sqrt();
        let (_, d2_out) = point_pair(
            x,
            Vector2::new(2.0 + dx_out, 1.0),
            Vector2::new(2.0, 1.0),
            &p,
        );
        assert!(d2_out > thr);
    }
    assert!(kept_near >= 2);
    // Far beyond the bound, the pre-gate rejects without the full test.
    let (far, d2_far) = point_pair(x, Vector2::new(6.0, 1.0), Vector2::new(2.0, 1.0), &p);
    assert!(d2_far > 10.0 * thr);
    assert!(!far.pre_gate(0, 0, &p, &gate));
    assert_eq!(far.pre_gate_all(&[0], &p, &gate), vec![Vec::<usize>::new()]);
}

#[test]
fn pre_gate_keeps_pairs_whose_uncertainty_is_the_heading() {
    // Uncertainty in φ only: a far map point moves sideways by |t|·σφ, so the bound's
    // √(1+|t|²) column norm is what keeps the pair; the pairing is just inside the gate.
    let gate = ChiSquareGate::default();
    let thr = gate.threshold(2);
    let sphi = 3f64.to_radians();
    let p = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-10, 1e-10, sphi * sphi]));
    let x = Location::new(1.0, -2.0, 0.4);
    for dist in [2.0f64, 5.0, 10.0] {
        // The map point at `dist` ahead of the robot; the observation displaced sideways
        // by what a heading error δφ would give to first order (a rotation would add a
        // second-order radial part that no linear model explains).
        let map_r = Vector2::new(dist, 0.0);
        let map_w = x.transform_point(&map_r);
        let dphi = (0.95 * thr).sqrt() * sphi;
        let obs = Vector2::new(dist, dist * dphi);
        let (model, d2) = point_pair(x, obs, map_w, &p);
        assert!(d2 <= thr && d2 > 0.8 * thr, "D² {d2}");
        assert!(model.pre_gate(0, 0, &p, &gate), "dropped at {dist} m");
    }
}

#[test]
fn pre_gate_uses_the_a_priori_and_observation_covariances() {
    // No robot uncertainty at all: only the map point's and the observation's covariances
    // explain the innovation, and both must enter the bound.
    let gate = ChiSquareGate::default();
    let thr = gate.threshold(2);
    let p = DMatrix::zeros(3, 3);
    let x = Location::new(0.0, 0.0, 0.0);
    for (c_obs, c_map) in [(0.04, 1e-8), (1e-8, 0.04), (0.02, 0.02)] {
        let o = point_entity(
            Vector2::new(3.0 + (0.95 * thr * 0.04f64).sqrt(), 0.0),
            Matrix2::identity() * c_obs,
        )
        .unwrap();
        let g = point_entity(Vector2::new(3.0, 0.0), Matrix2::identity() * c_map).unwrap();
        let model =
            EntityModel::new(x, Some(0), vec![o], vec![MapFeature::a_priori(g)], 3).unwrap();
        let lin = model.linearize(0, 0).unwrap().unwrap();
        let (d2, _) = mahalanobis(&lin, &p, 0, 0).unwrap();
        assert!(d2 <= thr, "{d2}");
        assert!(
            model.pre_gate(0, 0, &p, &gate),
            "dropped ({c_obs}, {c_map})"
        );
    }
    // A map feature in the state: its block of P counts.
    let o = point_entity(
        Vector2::new(3.0 + (0.95 * thr * 0.04f64).sqrt(), 0.0),
        Matrix2::identity() * 1e-8,
    )
    .unwrap();
    let g = point_entity(Vector2::new(3.0, 0.0), Matrix2::identity() * 1e-8).unwrap();
    let mut p5 = DMatrix::zeros(5, 5);
    p5[(3, 3)] = 0.04;
    p5[(4, 4)] = 0.04;
    let model = EntityModel::new(x, Some(0), vec![o], vec![MapFeature::in_state(g, 3)], 5).unwrap();
    let lin = model.linearize(0, 0).unwrap().unwrap();
    let (d2, _) = mahalanobis(&lin, &p5, 0, 0).unwrap();
    assert!(d2 <= thr);
    assert!(model.pre_gate(0, 0, &p5, &gate));
}

#[test]
fn edge_pre_gate_near_the_gate() {
    // A laser segment (edge) against a map edge in the state, the innovation in the
    // edge's normal direction just inside the 2-dof gate.
    let gate = ChiSquareGate::default();
    let thr = gate.threshold(2);
    let x = Location::new(0.5, 0.2, 0.1);
    let sig = 0.02f64;
    let wall = Location::new(3.0, 0.0, std::f64::consts::FRAC_PI_2);
    let off = (0.95 * thr).sqrt() * sig * 2f64.sqrt();
    let seen = x
        .inverse()
        .compose(&Location::new(3.0 + off, 0.4, std::f64::consts::FRAC_PI_2));
    let c = DMatrix::from_diagonal(&DVector::from_vec(vec![sig * sig, 1e-8]));
    let o = UncertainLocation::centered(seen, EntityKind::Edge, c.clone()).unwrap();
    let g = UncertainLocation::centered(wall, EntityKind::Edge, c.clone()).unwrap();
    let mut p = DMatrix::zeros(5, 5);
    p.view_mut((3, 3), (2, 2)).copy_from(&c);
    let model = EntityModel::new(x, Some(0), vec![o], vec![MapFeature::in_state(g, 3)], 5).unwrap();
    let lin = model.linearize(0, 0).unwrap().unwrap();
    let (d2, _) = mahalanobis(&lin, &p, 0, 0).unwrap();
    assert!(d2 <= thr && d2 > 0.5 * thr, "D² {d2}");
    assert!(model.pre_gate(0, 0, &p, &gate));
}

#[test]
fn chi2_quantile_is_exact_where_the_library_is_not() {
    // For a small α the library inverts 1 − α, which has lost most of α's digits; the
    // Newton refinement on the survival function restores them.
    for &dof in &[1usize, 2, 3, 7, 40] {
        for &alpha in &[1e-9, 1e-12, 0.3] {
            let q = chi2_quantile(dof, alpha).unwrap();
            let chi = ChiSquared::new(dof as f64).unwrap();
            let sf = chi.sf(q);
            assert!(
                ((sf - alpha) / alpha).abs() < 1e-9,
                "dof {dof} α {alpha}: sf(q) = {sf}"
            );
        }
    }
    // Hand-checked values (tables: χ²₁,₀.₀₅ = 3.841459, χ²₂,₀.₀₅ = 5.991465,
    // χ²₃,₀.₀₁ = 11.344867).
    assert!((chi2_quantile(1, 0.05).unwrap() - 3.841_458_820_694_124).abs() < 1e-9);
    assert!((chi2_quantile(2, 0.05).unwrap() - 5.991_464_547_107_979).abs() < 1e-9);
    assert!((chi2_quantile(3, 0.01).unwrap() - 11.344_866_730_144_37).abs() < 1e-8);
    let gate = ChiSquareGate::new(0.01).unwrap();
    assert!((gate.threshold(3) - 11.344_866_730_144_37).abs() < 1e-8);
    assert!(gate.accepts(11.34, 3) && !gate.accepts(11.35, 3));
    assert!(gate.threshold(0).abs() < f64::MIN_POSITIVE);
    // Beyond the cached dimensions the threshold is computed on demand.
    let small = ChiSquareGate::with_max_dof(0.05, 2).unwrap();
    assert!((small.threshold(3) - chi2_quantile(3, 0.05).unwrap()).abs() < 1e-12);
}

#[test]
fn require_mutual_pairs_what_is_mutual_and_the_state_says_what_is_taken() {
    // Reading 0 sees only feature 0 and no other reading sees feature 0: mutual.
    // Reading 1 sees features 1 and 2 (ambiguous): left alone.
    let (m, p) = tight_ruler(vec![1.0, 3.0], vec![1.01, 3.01, 2.99]);
    let gate = ChiSquareGate::default();
    let compat = CompatibilityMatrix::compute(&m, &p, &gate).unwrap();
    assert_eq!(compat.candidates(1).len(), 2);
    let mutual = UniqueCandidateOptions {
        require_mutual: true,
        ..Default::default()
    };
    let mut uc = UniqueCandidate::with_options(2, 3, mutual);
    assert!(uc.rounds().is_empty());
    let r = uc.round(&compat, &p, &gate).unwrap();
    assert_eq!(r.pairs, vec![(0, 0)]);
    assert!(uc.feature_used(0) && !uc.feature_used(1) && !uc.feature_used(2));
    assert!(!uc.feature_used(99));
    assert_eq!(uc.remaining_observations(), vec![1]);
    assert_eq!(uc.rounds().len(), 1);
    assert_eq!(uc.rounds()[0], r);
    let again = uc.round(&compat, &p, &gate).unwrap();
    assert!(again.pairs.is_empty());
    assert_eq!(uc.rounds().len(), 1, "an empty round is not recorded");
    assert_eq!(uc.hypothesis().pairing, vec![Some(0), None]);
}

#[test]
fn conditional_rounds_test_the_increment_over_the_earlier_pairings() {
    // Reading 0 alone is compatible but far out (D² ≈ 3.5 of the 3.84 gate). Given it,
    // reading 1's candidate feature 1 adds ≈ 0.5 to the joint D² and feature 2 adds ≈ 6:
    // only feature 1 is conditionally compatible, although both are individually. The
    // test is on the increment D²(ℋ ∪ c) − D²(ℋ), not on the sum nor the ratio.
    let m = Ruler {
        z: vec![1.5916, 6.0],
        c: vec![1.0, 6.0 - 0.4349, 6.0 - 0.1948],
        r: 0.01,
    };
    let p = p1(0.09);
    let gate = ChiSquareGate::default();
    let compat = CompatibilityMatrix::compute(&m, &p, &gate).unwrap();
    assert_eq!(compat.candidates(0).len(), 1);
    assert_eq!(compat.candidates(1).len(), 2);
    let (d0, _) = compat.joint_d2(&p, &[(0, 0)]).unwrap();
    let (d01, _) = compat.joint_d2(&p, &[(0, 0), (1, 1)]).unwrap();
    let (d02, _) = compat.joint_d2(&p, &[(0, 0), (1, 2)]).unwrap();
    let thr = gate.threshold(1);
    assert!(d0 > 3.3 && d0 < thr, "D²₀ {d0}");
    assert!(d01 - d0 < 1.0 && d01 - d0 > 0.2, "increment {}", d01 - d0);
    assert!(d02 - d0 > 5.0 && d02 / d0 < thr, "increment {}", d02 - d0);
    let cond = UniqueCandidateOptions {
        conditional: true,
        ..Default::default()
    };
    let h = unique_candidate(&compat, &p, &gate, cond).unwrap();
    assert_eq!(h.pairing, vec![Some(0), Some(1)]);
    // The round's share of the joint D² is the increment.
    let mut uc = UniqueCandidate::with_options(2, 3, cond);
    uc.round(&compat, &p, &gate).unwrap();
    let r2 = uc.round(&compat, &p, &gate).unwrap();
    assert_eq!(r2.pairs, vec![(1, 1)]);
    assert!((r2.joint_d2 - (d01 - d0)).abs() < 1e-9);
    assert_eq!(r2.dim, 1);
    let plain = unique_candidate(&compat, &p, &gate, UniqueCandidateOptions::default()).unwrap();
    assert_eq!(plain.pairing, vec![Some(0), None]);
}
