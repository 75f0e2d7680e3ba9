//! Seeded synthetic scenes shared by the benchmarks, the tests and the JCBB-vs-NN study:
//! a robot with a 0.3 m / 5° uncertainty observing point features (corners, door frames)
//! of a SLAM map whose covariance is dense (a common map error correlates all features).
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use cps_association::{EntityModel, MapFeature};
use cps_spmodel::{EntityKind, Location, UncertainLocation};
use nalgebra::{DMatrix, Matrix2, Vector2};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// What to generate.
#[derive(Debug, Clone, Copy)]
pub struct SceneSpec {
    /// Map features.
    pub num_features: usize,
    /// Features observed (the nearest to the robot).
    pub num_observed: usize,
    /// Spurious observations, uniform in the sensor's range.
    pub num_clutter: usize,
    /// Features drawn uniformly in `[−half_side, half_side]²` (m).
    pub half_side: f64,
    /// Fraction of features that get a twin 0.1–0.3 m away (door frames, corners).
    pub twin_fraction: f64,
    /// Robot σ in x and y (m).
    pub sigma_xy: f64,
    /// Robot σ in φ (rad).
    pub sigma_phi: f64,
    /// Individual feature σ (m).
    pub sigma_feature: f64,
    /// Common map-offset σ (m), correlating all features.
    pub sigma_common: f64,
    /// Observation σ (m).
    pub sigma_obs: f64,
}

impl SceneSpec {
    /// `n_obs` observations of a map of `n_feat` features at a density of one feature per
    /// 8 m², without clutter or twins.
    pub fn new(n_obs: usize, n_feat: usize) -> Self {
        Self {
            num_features: n_feat,
            num_observed: n_obs,
            num_clutter: 0,
            half_side: (n_feat as f64 * 8.0).sqrt() / 2.0,
            twin_fraction: 0.0,
            sigma_xy: 0.3,
            sigma_phi: 5f64.to_radians(),
            sigma_feature: 0.03,
            sigma_common: 0.05,
            sigma_obs: 0.03,
        }
    }
}

/// A generated scene: the model, the state covariance and the true pairing.
pub struct Scene {
    /// The association problem (state = robot + all features).
    pub model: EntityModel,
    /// State covariance (dense).
    pub p: DMatrix<f64>,
    /// The correct feature of each observation (`None` for clutter).
    pub truth: Vec<Option<usize>>,
}

/// Generates a scene.
pub fn generate<R: Rng>(spec: &SceneSpec, rng: &mut R) -> Scene {
    // True features, with twins.
    let mut truth_pts: Vec<Vector2<f64>> = Vec::with_capacity(spec.num_features);
    let n = spec.num_features;
    let mut i = 0;
    while i < n {
        let p = Vector2::new(
            rng.random_range(-spec.half_side..spec.half_side),
            rng.random_range(-spec.half_side..spec.half_side),
        );
        truth_pts.push(p);
        i += 1;
        if i < n && rng.random::<f64>() < spec.twin_fraction {
            let a: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let d: f64 = rng.random_range(0.1..0.3);
            truth_pts.push(p + Vector2::new(a.cos(), a.sin()) * d);
            i += 1;
        }
    }
    let std = Normal::new(0.0, 1.0).unwrap();
    let mut g = || std.sample(rng);
    // Map estimates: truth + common offset + individual error (consistent with P).
    let common = Vector2::new(g(), g()) * spec.sigma_common;
    let est_pts: Vec<Vector2<f64>> = truth_pts
        .iter()
        .map(|t| t + common + Vector2::new(g(), g()) * spec.sigma_feature)
        .collect();
    // Robot: estimate at the origin, truth = estimate ⊕ d_R.
    let x_wr = Location::new(0.0, 0.0, 0.0);
    let d_r = Location::new(
        g() * spec.sigma_xy,
        g() * spec.sigma_xy,
        g() * spec.sigma_phi,
    );
    let x_wr_true = x_wr.compose(&d_r);
    // Observe the nearest features.
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| {
        (truth_pts[a] - x_wr_true.translation())
            .norm()
            .total_cmp(&(truth_pts[b] - x_wr_true.translation()).norm())
    });
    let observed: Vec<usize> = order.into_iter().take(spec.num_observed).collect();
    let range = observed
        .iter()
        .map(|&j| (truth_pts[j] - x_wr_true.translation()).norm())
        .fold(1.0f64, f64::max);
    let c_obs = Matrix2::identity() * spec.sigma_obs.powi(2);
    let mut obs = Vec::new();
    let mut truth = Vec::new();
    for &j in &observed {
        let local = x_wr_true.inverse_transform_point(&truth_pts[j]);
        let z = local + Vector2::new(g(), g()) * spec.sigma_obs;
        obs.push((z, Some(j)));
    }
    for _ in 0..spec.num_clutter {
        let r = range * rng.random::<f64>().sqrt();
        let a: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        obs.push((Vector2::new(r * a.cos(), r * a.sin()), None));
    }
    // Shuffle so that clutter is not always last.
    for k in (1..obs.len()).rev() {
        let s = rng.random_range(0..=k);
        obs.swap(k, s);
    }
    let observations: Vec<UncertainLocation> = obs
        .iter()
        .map(|(z, _)| cps_spmodel::point_entity(*z, c_obs).unwrap())
        .collect();
    truth.extend(obs.iter().map(|(_, t)| *t));
    let state_dim = 3 + 2 * n;
    let features: Vec<MapFeature> = est_pts
        .iter()
        .enumerate()
        .map(|(j, p)| {
            let e = UncertainLocation::centered(
                Location::new(p.x, p.y, 0.0),
                EntityKind::Point,
                DMatrix::zeros(2, 2),
            )
            .unwrap();
            MapFeature::in_state(e, 3 + 2 * j)
        })
        .collect();
    let mut p = DMatrix::zeros(state_dim, state_dim);
    p[(0, 0)] = spec.sigma_xy.powi(2);
    p[(1, 1)] = spec.sigma_xy.powi(2);
    p[(2, 2)] = spec.sigma_phi.powi(2);
    let sc = spec.sigma_common.powi(2);
    let sf = spec.sigma_feature.powi(2);
    for a in 0..n {
        for b in 0..n {
            for c in 0..2 {
                p[(3 + 2 * a + c, 3 + 2 * b + c)] = sc + if a == b { sf } else { 0.0 };
            }
        }
    }
    let model = EntityModel::new(x_wr, Some(0), observations, features, state_dim).unwrap();
    Scene { model, p, truth }
}

/// Number of observations whose pairing equals the truth, and whether all are right.
pub fn score(pairing: &[Option<usize>], truth: &[Option<usize>]) -> (usize, bool) {
    let right = pairing.iter().zip(truth).filter(|(a, b)| a == b).count();
    (right, right == truth.len())
}
