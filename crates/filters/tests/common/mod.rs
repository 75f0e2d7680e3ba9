//! A small seeded SPmap simulation shared by the integration tests: a robot driving a
//! circle among point and edge (infinite line) features, with odometry and observations
//! drawn from exactly the noise models the filter assumes.
#![allow(
    dead_code,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::needless_range_loop
)]

use cps_filters::{Extent, ObservedEntity, PairingObs, SpMap};
use cps_spmodel::{EntityKind, Location};
use nalgebra::{DMatrix, Matrix2, Matrix3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Samples `N(0, C)` for a small covariance (Cholesky of C + tiny jitter).
pub fn sample(rng: &mut ChaCha8Rng, c: &DMatrix<f64>) -> nalgebra::DVector<f64> {
    let n = c.nrows();
    let l = (c + DMatrix::identity(n, n) * 1e-300)
        .cholesky()
        .expect("covariance")
        .l();
    let z = nalgebra::DVector::from_fn(n, |_, _| StandardNormal.sample(rng));
    l * z
}

/// The differential location `Bᵀ p` of a perturbation.
pub fn diff(kind: EntityKind, p: &nalgebra::DVector<f64>) -> Location {
    cps_spmodel::UncertainLocation::differential(kind, p)
}

/// The perturbation `p` with `x_true = x_hat ⊕ Bᵀ p` (to first order along an edge's axis).
pub fn entity_error(
    kind: EntityKind,
    x_hat: &Location,
    x_true: &Location,
) -> nalgebra::DVector<f64> {
    let rel = x_hat.relative(x_true);
    match kind {
        EntityKind::Point => nalgebra::DVector::from_vec(vec![rel.x, rel.y]),
        EntityKind::Edge => {
            let dphi = rel.phi;
            nalgebra::DVector::from_vec(vec![rel.y - rel.x * dphi.tan(), dphi])
        }
        EntityKind::Robot => nalgebra::DVector::from_vec(vec![rel.x, rel.y, rel.phi]),
    }
}

/// Noise settings of the simulation.
#[derive(Clone, Debug)]
pub struct SimConfig {
    pub n_points: usize,
    pub n_edges: usize,
    pub steps: usize,
    pub q: Matrix3<f64>,
    pub c_point: Matrix2<f64>,
    pub c_edge: Matrix2<f64>,
    pub range: f64,
    pub odometry: Location,
    pub form: cps_filters::CovarianceForm,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            n_points: 10,
            n_edges: 10,
            steps: 50,
            q: Matrix3::from_diagonal(&Vector3::new(
                0.01f64.powi(2),
                0.01f64.powi(2),
                0.004f64.powi(2),
            )),
            c_point: Matrix2::from_diagonal(&Vector2::new(0.03f64.powi(2), 0.03f64.powi(2))),
            c_edge: Matrix2::from_diagonal(&Vector2::new(0.02f64.powi(2), 0.01f64.powi(2))),
            range: 7.0,
            odometry: Location::new(0.3, 0.0, 0.1),
            form: cps_filters::CovarianceForm::Symmetric,
        }
    }
}

/// The world: true feature locations.
pub struct World {
    pub features: Vec<(EntityKind, Location)>,
}

impl World {
    pub fn random(cfg: &SimConfig, rng: &mut ChaCha8Rng) -> World {
        // The robot circles around (0, 3) with radius 3.
        let mut features = Vec::new();
        for _ in 0..cfg.n_points {
            let a: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let r: f64 = rng.random_range(1.0..6.0);
            features.push((
                EntityKind::Point,
                Location::new(r * a.cos(), 3.0 + r * a.sin(), 0.0),
            ));
        }
        for _ in 0..cfg.n_edges {
            let a: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let r: f64 = rng.random_range(4.0..7.0);
            // A wall tangent to the circle of radius r, facing the centre.
            features.push((
                EntityKind::Edge,
                Location::new(
                    r * a.cos(),
                    3.0 + r * a.sin(),
                    a + std::f64::consts::FRAC_PI_2,
                ),
            ));
        }
        World { features }
    }

    /// The true location of feature `i` relative to the robot at `x_wr` (edges moved to
    /// the foot of the perpendicular from the robot), or None if out of range.
    pub fn relative(&self, i: usize, x_wr: &Location, range: f64) -> Option<Location> {
        let (kind, x_wg) = self.features[i];
        let mut x_rg = x_wr.relative(&x_wg);
        if kind == EntityKind::Edge {
            let (s, c) = x_rg.phi.sin_cos();
            let t = -(x_rg.x * c + x_rg.y * s);
            x_rg = x_rg.compose(&Location::new(t, 0.0, 0.0));
        } else {
            x_rg.phi = 0.0;
        }
        (x_rg.translation().norm() < range).then_some(x_rg)
    }
}

/// One noisy observation of a true relative location.
pub fn observe(
    cfg: &SimConfig,
    kind: EntityKind,
    x_re_true: &Location,
    rng: &mut ChaCha8Rng,
) -> ObservedEntity {
    let c = if kind == EntityKind::Point {
        cfg.c_point
    } else {
        cfg.c_edge
    };
    let c = DMatrix::from_fn(2, 2, |i, j| c[(i, j)]);
    let p = sample(rng, &c);
    let x_re = x_re_true.compose(&diff(kind, &p).inverse());
    let extent = (kind == EntityKind::Edge).then(|| Extent::new(-1.0, 1.0).unwrap());
    ObservedEntity::new(x_re, kind, c, extent).unwrap()
}

/// The outcome of one simulated run.
pub struct Run {
    /// Robot NEES after each step 1..=steps.
    pub robot_nees: Vec<f64>,
    /// Final NEES of each feature (in world order) that made it into the map.
    pub feature_nees: Vec<Option<f64>>,
    pub map: SpMap,
    pub x_true: Location,
}

pub fn nees3(map: &SpMap, x_true: &Location) -> f64 {
    let e = entity_error(EntityKind::Robot, &map.robot(), x_true);
    cps_filters::nees(&e, &DMatrix::from_fn(3, 3, |i, j| map.robot_cov()[(i, j)])).unwrap()
}

/// Runs the SPmap on a seeded simulation with known data association.
pub fn run(cfg: &SimConfig, seed: u64) -> Run {
    run_with(cfg, seed, |_, _| {})
}

/// As [`run`], calling `hook(map, step)` after each step's update.
pub fn run_with(cfg: &SimConfig, seed: u64, mut hook: impl FnMut(&SpMap, usize)) -> Run {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let world = World::random(cfg, &mut ChaCha8Rng::seed_from_u64(1000 + seed));
    let mut x_true = Location::identity();
    let mut map = SpMap::new(Location::identity(), Matrix3::zeros())
        .unwrap()
        .with_options(cps_filters::SpMapOptions {
            covariance_form: cfg.form,
        });
    let mut index: Vec<Option<usize>> = vec![None; world.features.len()];
    let q_dyn = DMatrix::from_fn(3, 3, |i, j| cfg.q[(i, j)]);
    let mut robot_nees = Vec::new();
    for step in 0..=cfg.steps {
        if step > 0 {
            let d_u = sample(&mut rng, &q_dyn);
            let d_u = Location::new(d_u[0], d_u[1], d_u[2]);
            // The true motion is the odometry composed with its error.
            let u_hat = cfg.odometry;
            x_true = x_true.compose(&u_hat.compose(&d_u));
            map.predict(u_hat, cfg.q).unwrap();
        }
        let mut pairings = Vec::new();
        let mut new = Vec::new();
        for i in 0..world.features.len() {
            let Some(x_re) = world.relative(i, &x_true, cfg.range) else {
                continue;
            };
            let obs = observe(cfg, world.features[i].0, &x_re, &mut rng);
            match index[i] {
                Some(g) => pairings.push(PairingObs {
                    feature: g,
                    observed: obs,
                }),
                None => new.push((i, obs)),
            }
        }
        map.update(&pairings).unwrap();
        if !new.is_empty() {
            let obs: Vec<_> = new.iter().map(|(_, o)| o.clone()).collect();
            let range = map.add_features(&obs).unwrap();
            for ((i, _), g) in new.iter().zip(range) {
                index[*i] = Some(g);
            }
        }
        if step > 0 {
            robot_nees.push(nees3(&map, &x_true));
        }
        hook(&map, step);
    }
    let feature_nees = index
        .iter()
        .enumerate()
        .map(|(i, g)| {
            g.map(|g| {
                let f = map.feature(g).unwrap();
                let e = entity_error(f.kind, &f.loc, &world.features[i].1);
                cps_filters::nees(&e, &map.feature_cov(g).unwrap()).unwrap()
            })
        })
        .collect();
    Run {
        robot_nees,
        feature_nees,
        map,
        x_true,
    }
}
