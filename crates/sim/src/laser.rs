//! The laser range finder: ray casting plus the error model of a SICK LMS-200-class sensor.
//!
//! For beam i at angle `a_i = −fov/2 + i·fov/(n−1)` in the laser frame, the true range
//! `r_i` is the distance to the first wall along the ray from the laser's origin
//! (`x_wl = x_wr ⊕ x_rl`). The measured range is, in order:
//!
//! 1. **mixed pixel**: the footprint's two edges (`a_i ± divergence/2`) are cast too; when
//!    their ranges differ by more than `mixed_pixel_jump`, with probability
//!    `mixed_pixel_probability` the beam returns `r = r_near + U(0,1) (r_far − r_near)`
//!    (the averaging of two echoes, Adams & Probert 1996);
//! 2. **spurious return**: with probability `spurious_probability`, `r = U(min_range, r_i)`;
//! 3. **noise**: `r + N(0, σ²)` (σ = `range_sigma`), quantised to `range_resolution`;
//! 4. **no return**: beyond `max_range` (or nothing hit) the scan holds `max_range`.

use nalgebra::Vector2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use cps_spmodel::Location;

use crate::rng::gauss;
use crate::scenario::LaserSpec;
use crate::world::World;

/// What happened to a beam (ground truth, not part of what a real sensor reports).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BeamKind {
    /// True range plus Gaussian noise.
    Normal,
    /// A mixed pixel between two surfaces at a depth jump.
    Mixed,
    /// A spurious return short of the true range.
    Spurious,
    /// Nothing within range: the scan holds `max_range`.
    NoReturn,
}

/// A simulated scan: what the sensor reports plus the ground truth behind each beam.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimScan {
    /// Angle of the first beam in the laser frame (rad).
    pub angle_min: f64,
    /// Angle between beams (rad).
    pub angle_increment: f64,
    /// Largest range; a beam with this value had no return (m).
    pub max_range: f64,
    /// Measured ranges (m).
    pub ranges: Vec<f64>,
    /// True range along the beam's axis (m; `f64::INFINITY` when nothing is hit).
    pub true_ranges: Vec<f64>,
    /// What each beam is.
    pub kinds: Vec<BeamKind>,
}

impl SimScan {
    /// Angle of beam `i` in the laser frame (rad).
    pub fn angle(&self, i: usize) -> f64 {
        self.angle_min + i as f64 * self.angle_increment
    }

    /// The scan as `cps_laser` takes it: sensor at `x_rl` on the robot, range σ of the
    /// configuration (no bearing noise is simulated), valid ranges `[0.02, max_range)`.
    pub fn to_laser_scan(&self, x_rl: &Location, range_sigma: f64) -> cps_laser::Scan {
        cps_laser::Scan::uniform(self.angle_min, self.angle_increment, self.ranges.clone())
            .with_sensor(*x_rl)
            .with_range_limits(0.02, self.max_range)
            .with_noise(cps_laser::NoiseModel {
                sigma_range: range_sigma,
                sigma_range_per_m: 0.0,
                sigma_bearing: 0.0,
            })
    }
}

/// Simulates one scan from the laser location `x_wl`, drawing noise from `rng`.
pub fn simulate_scan(
    world: &World,
    spec: &LaserSpec,
    x_wl: &Location,
    rng: &mut ChaCha8Rng,
) -> SimScan {
    let n = spec.beams;
    let fov = spec.fov_deg.to_radians();
    let angle_min = -fov / 2.0;
    let inc = fov / (n - 1).max(1) as f64;
    let half_div = spec.beam_divergence_deg.to_radians() / 2.0;
    let origin = x_wl.translation();
    let far = spec.max_range * 1.5 + 1.0;
    let cast = |a: f64| -> f64 {
        let (s, c) = (x_wl.phi + a).sin_cos();
        world
            .cast(&origin, &Vector2::new(c, s), far)
            .map_or(f64::INFINITY, |h| h.t)
    };
    let mut ranges = Vec::with_capacity(n);
    let mut true_ranges = Vec::with_capacity(n);
    let mut kinds = Vec::with_capacity(n);
    for i in 0..n {
        let a = angle_min + i as f64 * inc;
        let r_true = cast(a);
        // Draw the same number of variates for every beam (keeps streams aligned).
        let u_mixed: f64 = rng.random();
        let u_w: f64 = rng.random();
        let u_spur: f64 = rng.random();
        let u_spur_r: f64 = rng.random();
        let g = gauss(rng);
        let mut kind = BeamKind::Normal;
        let mut r = r_true;
        if half_div > 0.0 && spec.mixed_pixel_probability > 0.0 {
            let (rl, rr) = (cast(a - half_div), cast(a + half_div));
            let (near, far_r) = (rl.min(rr), rl.max(rr));
            if near.is_finite()
                && (far_r - near) > spec.mixed_pixel_jump
                && u_mixed < spec.mixed_pixel_probability
            {
                let far_c = far_r.min(spec.max_range);
                if far_c > near {
                    r = near + u_w * (far_c - near);
                    kind = BeamKind::Mixed;
                }
            }
        }
        if u_spur < spec.spurious_probability {
            let hi = r_true.min(spec.max_range);
            if hi > spec.min_range {
                r = spec.min_range + u_spur_r * (hi - spec.min_range);
                kind = BeamKind::Spurious;
            }
        }
        let mut out = if r.is_finite() {
            r + spec.range_sigma * g
        } else {
            f64::INFINITY
        };
        if out >= spec.max_range || !out.is_finite() {
            out = spec.max_range;
            kind = BeamKind::NoReturn;
        } else {
            out = out.max(0.0);
            if spec.range_resolution > 0.0 {
                out = (out / spec.range_resolution).round() * spec.range_resolution;
            }
        }
        ranges.push(out);
        true_ranges.push(r_true);
        kinds.push(kind);
    }
    SimScan {
        angle_min,
        angle_increment: inc,
        max_range: spec.max_range,
        ranges,
        true_ranges,
        kinds,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, rng_for};
    use crate::scenario::{AreaSpec, Scenario, WorldSpec};
    use approx::assert_abs_diff_eq;

    fn room() -> World {
        World::build(&WorldSpec {
            wall_height: 2.8,
            free: vec![AreaSpec {
                rect: [0.0, 0.0, 6.0, 4.0],
                repeat: 1,
                step: [0.0, 0.0],
            }],
            solid: vec![],
            opening: vec![],
            door: vec![],
        })
        .unwrap()
    }

    #[test]
    fn noise_free_ranges_equal_the_analytic_distance() {
        let world = room();
        let spec = LaserSpec {
            range_sigma: 0.0,
            range_resolution: 0.0,
            mixed_pixel_probability: 0.0,
            spurious_probability: 0.0,
            ..LaserSpec::default()
        };
        // robot at (2, 1.5, 30°), laser 0.2 m ahead of it
        let x_wr = Location::new(2.0, 1.5, 30f64.to_radians());
        let x_wl = x_wr.compose(&Location::new(0.2, 0.0, 0.0));
        let mut rng = rng_for(1, Stream::Laser, 0);
        let scan = simulate_scan(&world, &spec, &x_wl, &mut rng);
        assert_eq!(scan.ranges.len(), 361);
        for (i, &r) in scan.ranges.iter().enumerate() {
            let a = x_wl.phi + scan.angle(i);
            let (c, s) = (a.cos(), a.sin());
            let (o, p) = (x_wl.x, x_wl.y);
            let tx = if c > 0.0 { (6.0 - o) / c } else { -o / c };
            let ty = if s > 0.0 { (4.0 - p) / s } else { -p / s };
            assert_abs_diff_eq!(r, tx.min(ty), epsilon = 1e-9);
            assert_eq!(scan.kinds[i], BeamKind::Normal);
        }
        assert_abs_diff_eq!(scan.angle(180), 0.0, epsilon = 1e-12);
        assert_abs_diff_eq!(scan.angle_increment, 0.5f64.to_radians(), epsilon = 1e-12);
    }

    #[test]
    fn range_noise_and_outliers_match_the_configuration() {
        let sc = Scenario::cps_lab().unwrap();
        let world = World::build(&sc.world).unwrap();
        let spec = LaserSpec {
            range_resolution: 0.0,
            ..sc.laser.clone()
        };
        let (mut n, mut sum, mut sum2) = (0usize, 0.0, 0.0);
        let (mut beams, mut spurious, mut mixed) = (0usize, 0usize, 0usize);
        for k in 0..120u64 {
            let x = 1.0 + (k % 12) as f64;
            let x_wl = Location::new(x, 5.1, k as f64 * 0.7);
            let mut rng = rng_for(9, Stream::Laser, k);
            let scan = simulate_scan(&world, &spec, &x_wl, &mut rng);
            for ((&r, &t), &kind) in scan.ranges.iter().zip(&scan.true_ranges).zip(&scan.kinds) {
                beams += 1;
                match kind {
                    BeamKind::Normal => {
                        let e = r - t;
                        n += 1;
                        sum += e;
                        sum2 += e * e;
                    }
                    BeamKind::Spurious => spurious += 1,
                    BeamKind::Mixed => {
                        mixed += 1;
                        assert!(r.is_finite() && r > 0.0);
                    }
                    BeamKind::NoReturn => assert!(t > spec.max_range - 0.1 || !t.is_finite()),
                }
            }
        }
        let mean = sum / n as f64;
        let sd = (sum2 / n as f64 - mean * mean).sqrt();
        println!(
            "laser: n = {n}, mean {mean:.5}, sd {sd:.5}; spurious {spurious}/{beams}, mixed {mixed}"
        );
        // sd of the sample sd ≈ σ/√(2n) ≈ 0.3 %; allow 2 %
        assert!((sd / spec.range_sigma - 1.0).abs() < 0.02, "sd {sd}");
        assert!(
            mean.abs() < 4.0 * spec.range_sigma / (n as f64).sqrt(),
            "mean {mean}"
        );
        // spurious returns: binomial, 5σ band
        let p = spec.spurious_probability;
        let expect = p * beams as f64;
        let band = 5.0 * (expect * (1.0 - p)).sqrt();
        assert!(
            (spurious as f64 - expect).abs() < band,
            "{spurious} vs {expect}"
        );
        assert!(mixed > 0, "mixed pixels appear at depth jumps");
    }
}
