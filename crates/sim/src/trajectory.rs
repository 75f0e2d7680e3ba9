//! Trajectories: nominal commands, true motion and odometry with a wheel error model
//! (Castellanos et al. 1999, §2.3: nominal, odometric and theodolite locations per step).
//!
//! * **Nominal**: from the start, for each waypoint turn in place towards it, then move
//!   straight in equal steps of at most `step_length`. Each step's command is
//!   `(rotation, translation)`, executed rotation first.
//! * **True**: `x_wr(k) = x_nominal(k) ⊕ ε_k`, `ε_k ~ N(0, diag(σx², σy², σφ²))`
//!   independent per step (the robot does not execute commands exactly, but it is
//!   re-aimed at the plan every step, so it never drifts into a wall). `x_wr(0)` is exact.
//! * **Odometric**: the true increment `u_k = ⊖x_wr(k−1) ⊕ x_wr(k)` is split into the
//!   phases rotate `θ1 = atan2(uy, ux)`, translate `d = |(ux, uy)|`, rotate `θ2 = uφ − θ1`.
//!   Each phase moves the wheels by `(d_R, d_L)` (`±bθ/2` for a rotation, `d` for the
//!   translation); the encoders report `d̃ = d (1 + e) + n`, `n ~ N(0, σ_w² |d|)`, and the
//!   odometry integrates each phase as an arc with `Δs = (d̃_R + d̃_L)/2`,
//!   `Δθ = (d̃_R − d̃_L) / (b (1 + e_b))` (Borenstein & Feng 1996, the `UMBmark` paper).
//!   So a straight metre turns the odometric heading by `(e_R − e_L)/(b(1+e_b))` rad and a
//!   turn θ in place is reported as `θ (1 + (e_R + e_L)/2) / (1 + e_b)`.

use nalgebra::{DVector, Matrix3, Vector2};
use rand::Rng;
use serde::{Deserialize, Serialize};

use cps_spmodel::{Location, normalize_angle, numerical_jacobian};

use crate::error::{Result, SimError};
use crate::rng::{Stream, gauss, rng_for};
use crate::scenario::{OdometrySpec, TrajectorySpec};
use crate::world::World;

/// A motion command: rotate in place, then translate straight ahead.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Command {
    /// Rotation (rad), counter-clockwise positive.
    pub rotation: f64,
    /// Translation (m).
    pub translation: f64,
}

impl Command {
    /// The relative location the command produces: `(d cos θ, d sin θ, θ)`.
    pub fn increment(&self) -> Location {
        let (s, c) = self.rotation.sin_cos();
        Location::new(self.translation * c, self.translation * s, self.rotation)
    }
}

/// One step of the trajectory (step 0 is the start).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryStep {
    /// Step number.
    pub index: usize,
    /// Time (s).
    pub time: f64,
    /// The command that led here from the previous step (zero at step 0).
    pub command: Command,
    /// Nominal location `x_wr` (the commands composed from the start).
    pub nominal: Location,
    /// True location `x_wr` (what the theodolites measure).
    pub truth: Location,
    /// Odometric location `x_wr` (odometry increments composed from the true start).
    pub odometry: Location,
    /// The odometric increment from the previous step, `⊖odo(k−1) ⊕ odo(k)` (zero at step 0).
    pub odometry_increment: Location,
    /// Covariance of the odometric increment's *random* part (m², rad²), from the wheel
    /// noise `σ_w` propagated through the phases (systematic errors are not in it).
    pub odometry_increment_cov: Matrix3<f64>,
}

/// The whole trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// The steps, step 0 first.
    pub steps: Vec<TrajectoryStep>,
}

/// The nominal commands from the spec (without the start; one per step k ≥ 1).
pub fn nominal_commands(spec: &TrajectorySpec) -> Vec<Command> {
    let mut out = Vec::new();
    let mut p = Vector2::new(spec.start[0], spec.start[1]);
    let mut phi = spec.start[2].to_radians();
    for w in &spec.waypoints {
        let target = Vector2::new(w[0], w[1]);
        let leg = target - p;
        let len = leg.norm();
        if len < 1e-9 {
            continue;
        }
        let heading = leg.y.atan2(leg.x);
        let n = (len / spec.step_length - 1e-9).ceil().max(1.0) as usize;
        let d = len / n as f64;
        for k in 0..n {
            let rotation = if k == 0 {
                normalize_angle(heading - phi)
            } else {
                0.0
            };
            out.push(Command {
                rotation,
                translation: d,
            });
        }
        p = target;
        phi = heading;
    }
    out
}

/// The differential-drive odometry model of [`OdometrySpec`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdometryModel {
    /// The error model.
    pub spec: OdometrySpec,
}

/// Wheel travels of the three phases of an increment, `[(d_R, d_L); 3]` (m).
pub type PhaseWheels = [(f64, f64); 3];

impl OdometryModel {
    /// The true wheel travels of the increment `u` (rotate, translate, rotate).
    pub fn true_wheels(&self, u: &Location) -> PhaseWheels {
        let d = (u.x * u.x + u.y * u.y).sqrt();
        let (th1, th2) = if d > 1e-9 {
            let th1 = u.y.atan2(u.x);
            (th1, normalize_angle(u.phi - th1))
        } else {
            (0.0, u.phi)
        };
        let half_b = self.spec.wheel_base / 2.0;
        [
            (half_b * th1, -half_b * th1),
            (d, d),
            (half_b * th2, -half_b * th2),
        ]
    }

    /// The increment the odometry computes from measured wheel travels (each phase an arc).
    pub fn increment_from_wheels(&self, w: &PhaseWheels) -> Location {
        let v = self.increment_vector(w);
        Location::new(v[0], v[1], v[2])
    }

    /// As [`OdometryModel::increment_from_wheels`] without angle normalisation (smooth).
    fn increment_vector(&self, w: &PhaseWheels) -> [f64; 3] {
        let b = self.spec.wheel_base * (1.0 + self.spec.wheel_base_error);
        let (mut x, mut y, mut phi) = (0.0f64, 0.0f64, 0.0f64);
        for &(r, l) in w {
            let ds = 0.5 * (r + l);
            let dth = (r - l) / b;
            let (ax, ay) = if dth.abs() < 1e-12 {
                (ds, 0.0)
            } else {
                let rad = ds / dth;
                (rad * dth.sin(), rad * (1.0 - dth.cos()))
            };
            let (s, c) = phi.sin_cos();
            x += c * ax - s * ay;
            y += s * ax + c * ay;
            phi += dth;
        }
        [x, y, phi]
    }

    /// Measured wheel travels without the random part: `d (1 + e)`.
    pub fn systematic(&self, w: &PhaseWheels) -> PhaseWheels {
        let (er, el) = (self.spec.right_scale_error, self.spec.left_scale_error);
        w.map(|(r, l)| (r * (1.0 + er), l * (1.0 + el)))
    }

    /// The odometric increment of the true increment `u`: systematic error plus one draw of
    /// wheel noise from `rng`, and the covariance of its random part.
    pub fn measure(&self, u: &Location, rng: &mut impl Rng) -> (Location, Matrix3<f64>) {
        let truth = self.true_wheels(u);
        let sys = self.systematic(&truth);
        let sw = self.spec.wheel_noise;
        let mut noisy = sys;
        let mut vars = [0.0; 6];
        for (k, (&(tr, tl), m)) in truth.iter().zip(noisy.iter_mut()).enumerate() {
            vars[2 * k] = sw * sw * tr.abs();
            vars[2 * k + 1] = sw * sw * tl.abs();
            m.0 += vars[2 * k].sqrt() * rng.sample::<f64, _>(rand_distr::StandardNormal);
            m.1 += vars[2 * k + 1].sqrt() * rng.sample::<f64, _>(rand_distr::StandardNormal);
        }
        let cov = self.covariance(&sys, &vars);
        (self.increment_from_wheels(&noisy), cov)
    }

    /// `J diag(vars) Jᵀ` with J the numerical Jacobian of the increment w.r.t. the six wheel
    /// travels at `at`.
    fn covariance(&self, at: &PhaseWheels, vars: &[f64; 6]) -> Matrix3<f64> {
        let x0 = DVector::from_iterator(6, at.iter().flat_map(|&(r, l)| [r, l]));
        let f = |v: &DVector<f64>| {
            let w = [(v[0], v[1]), (v[2], v[3]), (v[4], v[5])];
            DVector::from_row_slice(&self.increment_vector(&w))
        };
        let j = numerical_jacobian(f, &x0, 1e-6);
        let mut c = Matrix3::zeros();
        for a in 0..3 {
            for b in 0..3 {
                c[(a, b)] = (0..6).map(|k| j[(a, k)] * vars[k] * j[(b, k)]).sum();
            }
        }
        c
    }
}

/// Builds the trajectory: nominal, true and odometric locations for every step.
///
/// # Errors
/// [`SimError::BadWaypoint`] when a nominal location or the path between two of them comes
/// closer than `clearance` to a wall or leaves the free space.
pub fn build(
    spec: &TrajectorySpec,
    odometry: &OdometrySpec,
    world: &World,
    seed: u64,
) -> Result<Trajectory> {
    let start = Location::new(spec.start[0], spec.start[1], spec.start[2].to_radians());
    check_point(world, spec, 0, &start.translation())?;
    // Check the legs between waypoints densely.
    let mut prev = start.translation();
    for (i, w) in spec.waypoints.iter().enumerate() {
        let p = Vector2::new(w[0], w[1]);
        let len = (p - prev).norm();
        let n = (len / 0.05).ceil().max(1.0) as usize;
        for k in 0..=n {
            let q = prev + (p - prev) * (k as f64 / n as f64);
            check_point(world, spec, i + 1, &q)?;
        }
        prev = p;
    }
    let commands = nominal_commands(spec);
    let model = OdometryModel { spec: *odometry };
    let mut place_rng = rng_for(seed, Stream::Placement, 0);
    let mut odo_rng = rng_for(seed, Stream::Odometry, 0);
    let sig = [
        spec.placement_sigma[0],
        spec.placement_sigma[1],
        spec.placement_sigma[2].to_radians(),
    ];
    let mut steps = Vec::with_capacity(commands.len() + 1);
    steps.push(TrajectoryStep {
        index: 0,
        time: 0.0,
        command: Command::default(),
        nominal: start,
        truth: start,
        odometry: start,
        odometry_increment: Location::identity(),
        odometry_increment_cov: Matrix3::zeros(),
    });
    let mut nominal = start;
    for (k, cmd) in commands.iter().enumerate() {
        let index = k + 1;
        nominal = nominal.compose(&cmd.increment());
        let eps = Location::new(
            sig[0] * gauss(&mut place_rng),
            sig[1] * gauss(&mut place_rng),
            sig[2] * gauss(&mut place_rng),
        );
        let truth = nominal.compose(&eps);
        let prev = &steps[k];
        let u_true = prev.truth.relative(&truth);
        let (u_odo, cov) = model.measure(&u_true, &mut odo_rng);
        let odometry = prev.odometry.compose(&u_odo);
        steps.push(TrajectoryStep {
            index,
            time: index as f64 * spec.time_step,
            command: *cmd,
            nominal,
            truth,
            odometry,
            odometry_increment: u_odo,
            odometry_increment_cov: cov,
        });
    }
    Ok(Trajectory { steps })
}

fn check_point(world: &World, spec: &TrajectorySpec, index: usize, p: &Vector2<f64>) -> Result<()> {
    let bad = |reason: String| SimError::BadWaypoint {
        index,
        x: p.x,
        y: p.y,
        reason,
    };
    if !world.is_free(p) {
        return Err(bad("not in free space".into()));
    }
    let c = world.clearance(p);
    if c < spec.clearance {
        return Err(bad(format!(
            "{c:.3} m from a wall, less than the clearance {:.3} m",
            spec.clearance
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    fn model(er: f64, el: f64, eb: f64, sw: f64) -> OdometryModel {
        OdometryModel {
            spec: OdometrySpec {
                wheel_base: 0.5,
                right_scale_error: er,
                left_scale_error: el,
                wheel_base_error: eb,
                wheel_noise: sw,
            },
        }
    }

    #[test]
    fn noise_free_model_is_identity() {
        let m = model(0.0, 0.0, 0.0, 0.0);
        let u = Location::new(0.4, 0.1, 0.3);
        let w = m.true_wheels(&u);
        let v = m.increment_from_wheels(&w);
        assert_abs_diff_eq!(v.x, u.x, epsilon = 1e-12);
        assert_abs_diff_eq!(v.y, u.y, epsilon = 1e-12);
        assert_abs_diff_eq!(v.phi, u.phi, epsilon = 1e-12);
    }

    #[test]
    fn straight_line_drift_matches_formula() {
        let (er, el, eb) = (0.004, -0.003, 0.01);
        let m = model(er, el, eb, 0.0);
        let l = 1.0;
        let u = Location::new(l, 0.0, 0.0);
        let mut rng = rng_for(1, Stream::Odometry, 0);
        let (v, cov) = m.measure(&u, &mut rng);
        let dth = l * (er - el) / (0.5 * (1.0 + eb));
        let ds = l * (1.0 + 0.5 * (er + el));
        assert_abs_diff_eq!(v.phi, dth, epsilon = 1e-12);
        assert_abs_diff_eq!(v.x, ds / dth * dth.sin(), epsilon = 1e-12);
        assert_abs_diff_eq!(v.y, ds / dth * (1.0 - dth.cos()), epsilon = 1e-12);
        assert_abs_diff_eq!(cov.norm(), 0.0, epsilon = 1e-18);
        // A turn in place.
        let u = Location::new(0.0, 0.0, 1.0);
        let (v, _) = m.measure(&u, &mut rng);
        assert_abs_diff_eq!(v.phi, (1.0 + 0.5 * (er + el)) / (1.0 + eb), epsilon = 1e-12);
    }

    #[test]
    fn wheel_noise_matches_the_reported_covariance() {
        // Monte Carlo NEES of the odometric increment about its systematic value: for an
        // honest covariance the mean NEES over N draws is 3 ± 3·√(2/(3N)).
        let m = model(0.004, -0.004, 0.015, 0.006);
        let n = 4000;
        for u in [
            Location::new(0.5, 0.02, 0.3),
            Location::new(0.3, -0.1, -0.8),
        ] {
            let sys = m.increment_from_wheels(&m.systematic(&m.true_wheels(&u)));
            let mut rng = rng_for(11, Stream::Odometry, 0);
            let mut nees = 0.0;
            let mut cov = Matrix3::zeros();
            for _ in 0..n {
                let (v, c) = m.measure(&u, &mut rng);
                let e = nalgebra::Vector3::new(
                    v.x - sys.x,
                    v.y - sys.y,
                    normalize_angle(v.phi - sys.phi),
                );
                nees += (e.transpose() * c.try_inverse().unwrap() * e)[0];
                cov = c;
            }
            let mean = nees / n as f64;
            let band = 4.0 * 3.0 * (2.0 / (3.0 * n as f64)).sqrt();
            println!(
                "odometry NEES {mean:.3} (band ±{band:.3}), σφ = {:.4} rad",
                cov[(2, 2)].sqrt()
            );
            assert!((mean - 3.0).abs() < band, "mean NEES {mean}");
        }
    }

    #[test]
    fn nominal_commands_reach_waypoints() {
        let spec = TrajectorySpec {
            start: [0.0, 0.0, 90.0],
            waypoints: vec![[0.0, 2.0], [3.0, 2.0]],
            step_length: 0.5,
            time_step: 1.0,
            placement_sigma: [0.0; 3],
            clearance: 0.0,
        };
        let cmds = nominal_commands(&spec);
        assert_eq!(cmds.len(), 4 + 6);
        let mut x = Location::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        for c in &cmds {
            x = x.compose(&c.increment());
        }
        assert_abs_diff_eq!(x.x, 3.0, epsilon = 1e-9);
        assert_abs_diff_eq!(x.y, 2.0, epsilon = 1e-9);
        assert_abs_diff_eq!(x.phi, 0.0, epsilon = 1e-9);
    }
}
