//! Scan matching: point-to-line ICP between two scans, with an optional Gaussian prior on
//! the relative location and the covariance of the result.
//!
//! The relative location `x_ab` of scan B's robot frame in scan A's is found by Gauss–Newton
//! on the perturbation `d` of the current estimate (`x_ab = x̂_ab ⊕ d`, the SPmodel
//! convention), minimising
//!
//! ```text
//! Σᵢ ρ_H( nⱼᵢ · (x_ab ⊕ pᵢ − qⱼᵢ) ) / σ²  +  (⊖x₀ ⊕ x_ab)ᵀ Q₀⁻¹ (⊖x₀ ⊕ x_ab)
//! ```
//!
//! where `pᵢ` are B's points, `qⱼᵢ` the nearest point of A (within a correspondence distance
//! that shrinks over the iterations), `nⱼᵢ` A's local surface normal there (principal
//! direction of A's neighbouring points in scan order), `ρ_H` the Huber loss (weights
//! `min(1, c/|r|)`), and `(x₀, Q₀)` the optional prior — typically the odometric increment,
//! which keeps the unconstrained direction of a corridor where odometry puts it instead of
//! letting it slide (Censi 2008, "An ICP variant using a point-to-line metric", ICRA; Lu &
//! Milios 1997 for the point-to-line information).
//!
//! The residual's Jacobian with respect to `d` is `nᵀ R(φ̂) [I₂ | p⊥]`, `p⊥ = (−p_y, p_x)`.
//! The covariance of the result is the inverse of the Gauss–Newton information,
//! `C = (Σ wᵢ JᵢᵀJᵢ / σ̂² + J₀ᵀ Q₀⁻¹ J₀)⁻¹`, with `σ̂² = max(σ², Σ wᵢ rᵢ² / (Σ wᵢ − 3))`
//! estimated from the final residuals. It is the covariance of `d`, the perturbation in B's
//! frame, as the SPmodel and the filters expect. The information form treats the residuals
//! as independent; they are not quite (the same wall texture, range biases), so a user
//! fusing the result should scale it ([`IcpOptions::covariance_scale`]).
//!
//! Nearest neighbours are found exactly without a k-d tree: A's points are sorted by their
//! bearing from A's origin, and any point within distance `d` of a query `q` (|q| > d) lies
//! within `asin(d/|q|)` of `q`'s bearing, so a binary search gives the window to scan. That
//! is the classic scan-order trick of laser scan matchers and needs no allocation per
//! query; written here because the well-kept k-d tree crates would add a dependency for a
//! 2D search the scan order already solves.

use cps_spmodel::{Location, j2_compose, normalize_angle};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::{LaserError, Result};

/// Options of the scan matcher. Defaults suit indoor scans of a SICK-class scanner
/// (1–2 cm range noise, 0.5–1° beams).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcpOptions {
    /// Most Gauss–Newton iterations (≥ 1).
    pub max_iterations: usize,
    /// Correspondence distance (m) of the first iteration (> 0).
    pub max_distance: f64,
    /// Correspondence distance (m) the iterations shrink to (0 < `min_distance` ≤
    /// `max_distance`); the factor per iteration is [`IcpOptions::shrink`].
    pub min_distance: f64,
    /// Factor by which the correspondence distance shrinks per iteration (in (0, 1]).
    pub shrink: f64,
    /// Huber threshold (m) of the point-to-line residuals (> 0).
    pub huber: f64,
    /// Floor (m) on the residual σ used for the covariance (> 0).
    pub sigma: f64,
    /// Scale applied to the result's covariance for the residuals' correlation (≥ 1 in
    /// practice; 1 = the plain information-form covariance).
    pub covariance_scale: f64,
    /// Fewest correspondences for a result.
    pub min_matches: usize,
    /// Points farther than this from their scan's origin are not used (m).
    pub max_range: f64,
    /// Radius (m) of the neighbourhood (in scan order) whose points give a reference
    /// point's normal.
    pub normal_radius: f64,
    /// Largest gap (m) between consecutive points of one neighbourhood.
    pub max_neighbour_gap: f64,
    /// A normal is kept only if the neighbourhood's smaller/larger spread ratio
    /// `λ_min/λ_max` is below this (it is a line, not a corner or clutter).
    pub max_planarity: f64,
    /// Use every n-th point of the current scan (≥ 1).
    pub stride: usize,
    /// Convergence: translation step (m) …
    pub tolerance_translation: f64,
    /// … and rotation step (rad) below which the iterations stop (once the correspondence
    /// distance has shrunk to `min_distance`).
    pub tolerance_rotation: f64,
}

impl Default for IcpOptions {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            max_distance: 0.5,
            min_distance: 0.1,
            shrink: 0.7,
            huber: 0.03,
            sigma: 0.01,
            covariance_scale: 1.0,
            min_matches: 30,
            max_range: 30.0,
            normal_radius: 0.2,
            max_neighbour_gap: 0.25,
            max_planarity: 0.1,
            stride: 1,
            tolerance_translation: 1e-5,
            tolerance_rotation: 1e-6,
        }
    }
}

impl IcpOptions {
    /// Checks every option against its documented range.
    ///
    /// # Errors
    /// [`LaserError::InvalidOption`] naming the first bad option.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: f64| Err(LaserError::InvalidOption { name, value });
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.max_iterations == 0 {
            return bad("max_iterations", 0.0);
        }
        if !pos(self.max_distance) {
            return bad("max_distance", self.max_distance);
        }
        if !pos(self.min_distance) || self.min_distance > self.max_distance {
            return bad("min_distance", self.min_distance);
        }
        if !pos(self.shrink) || self.shrink > 1.0 {
            return bad("shrink", self.shrink);
        }
        if !pos(self.huber) {
            return bad("huber", self.huber);
        }
        if !pos(self.sigma) {
            return bad("sigma", self.sigma);
        }
        if !pos(self.covariance_scale) {
            return bad("covariance_scale", self.covariance_scale);
        }
        if self.min_matches < 3 {
            return bad("min_matches", self.min_matches as f64);
        }
        if !pos(self.max_range) {
            return bad("max_range", self.max_range);
        }
        if !pos(self.normal_radius) {
            return bad("normal_radius", self.normal_radius);
        }
        if !pos(self.max_neighbour_gap) {
            return bad("max_neighbour_gap", self.max_neighbour_gap);
        }
        if !pos(self.max_planarity) || self.max_planarity > 1.0 {
            return bad("max_planarity", self.max_planarity);
        }
        if self.stride == 0 {
            return bad("stride", 0.0);
        }
        if !(self.tolerance_translation.is_finite() && self.tolerance_translation >= 0.0) {
            return bad("tolerance_translation", self.tolerance_translation);
        }
        if !(self.tolerance_rotation.is_finite() && self.tolerance_rotation >= 0.0) {
            return bad("tolerance_rotation", self.tolerance_rotation);
        }
        Ok(())
    }
}

/// A reference scan prepared for matching: its points that have a reliable normal, sorted
/// by bearing from the scan's origin.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ReferenceScan {
    bearing: Vec<f64>,
    points: Vec<Vector2<f64>>,
    normals: Vec<Vector2<f64>>,
}

impl ReferenceScan {
    /// Prepares the points of a scan, in scan order (as [`crate::Scan::points_into`] gives
    /// them, positions in the robot frame), for matching.
    ///
    /// # Errors
    /// [`LaserError::InvalidOption`] for bad options, [`LaserError::InvalidScanParameter`]
    /// for a non-finite point.
    pub fn new(points: &[Vector2<f64>], opts: &IcpOptions) -> Result<Self> {
        opts.validate()?;
        if let Some(p) = points
            .iter()
            .find(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(LaserError::InvalidScanParameter {
                name: "point",
                value: if p.x.is_finite() { p.y } else { p.x },
            });
        }
        let r2 = opts.normal_radius * opts.normal_radius;
        let g2 = opts.max_neighbour_gap * opts.max_neighbour_gap;
        let mut items: Vec<(f64, Vector2<f64>, Vector2<f64>)> = Vec::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            if p.norm() > opts.max_range {
                continue;
            }
            // The neighbourhood in scan order: contiguous, within the radius.
            let mut lo = i;
            while lo > 0
                && (points[lo - 1] - points[lo]).norm_squared() <= g2
                && (points[lo - 1] - p).norm_squared() <= r2
            {
                lo -= 1;
            }
            let mut hi = i;
            while hi + 1 < points.len()
                && (points[hi + 1] - points[hi]).norm_squared() <= g2
                && (points[hi + 1] - p).norm_squared() <= r2
            {
                hi += 1;
            }
            if hi - lo < 2 {
                continue;
            }
            let nb = &points[lo..=hi];
            let mean = nb.iter().sum::<Vector2<f64>>() / nb.len() as f64;
            let c = nb.iter().fold(Matrix2::zeros(), |c, q| {
                let d = q - mean;
                c + d * d.transpose()
            });
            // Closed-form eigen decomposition of the symmetric 2 × 2 spread.
            let (a, b, d) = (c[(0, 0)], c[(0, 1)], c[(1, 1)]);
            let tr = a + d;
            let disc = ((a - d) * (a - d) * 0.25 + b * b).sqrt();
            let (l_max, l_min) = (0.5 * tr + disc, 0.5 * tr - disc);
            if l_max <= 0.0 || l_min / l_max > opts.max_planarity {
                continue;
            }
            // Direction of the larger spread; the normal is perpendicular to it.
            let dir = if b.abs() > 1e-300 {
                Vector2::new(l_max - d, b)
            } else if a >= d {
                Vector2::new(1.0, 0.0)
            } else {
                Vector2::new(0.0, 1.0)
            };
            let n = dir.norm();
            if n <= 0.0 || !n.is_finite() {
                continue;
            }
            let normal = Vector2::new(-dir.y, dir.x) / n;
            items.push((p.y.atan2(p.x), *p, normal));
        }
        items.sort_by(|x, y| x.0.total_cmp(&y.0));
        Ok(Self {
            bearing: items.iter().map(|t| t.0).collect(),
            points: items.iter().map(|t| t.1).collect(),
            normals: items.iter().map(|t| t.2).collect(),
        })
    }

    /// Number of points with a normal.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True if no point has a normal.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest reference point within `dmax` of `q`: (index, squared distance).
    fn nearest(&self, q: &Vector2<f64>, dmax: f64) -> Option<(usize, f64)> {
        let r = q.norm();
        let mut best: Option<(usize, f64)> = None;
        let d2max = dmax * dmax;
        let mut scan = |range: std::ops::Range<usize>| {
            for j in range {
                let d2 = (self.points[j] - q).norm_squared();
                if d2 <= d2max && best.is_none_or(|(_, b)| d2 < b) {
                    best = Some((j, d2));
                }
            }
        };
        if r <= dmax {
            scan(0..self.points.len());
            return best;
        }
        let theta = q.y.atan2(q.x);
        let half = (dmax / r).asin();
        let (lo, hi) = (theta - half, theta + half);
        let idx = |t: f64| self.bearing.partition_point(|&b| b < t);
        let pi = std::f64::consts::PI;
        if lo < -pi {
            scan(idx(lo + 2.0 * pi)..self.points.len());
            scan(0..idx(hi));
        } else if hi > pi {
            scan(idx(lo)..self.points.len());
            scan(0..idx(hi - 2.0 * pi));
        } else {
            scan(idx(lo)..idx(hi));
        }
        best
    }
}

/// The result of a scan match.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IcpResult {
    /// The current scan's robot frame in the reference scan's robot frame.
    pub x_ab: Location,
    /// Covariance of the perturbation `d` of `x_ab = x̂_ab ⊕ d` (in the current frame),
    /// scaled by [`IcpOptions::covariance_scale`], prior included.
    pub cov: Matrix3<f64>,
    /// Correspondences in the last iteration.
    pub matches: usize,
    /// Weighted RMS point-to-line residual of the last iteration (m).
    pub rms: f64,
    /// Iterations run.
    pub iterations: usize,
    /// True if the step fell below the tolerances before `max_iterations`.
    pub converged: bool,
}

/// Point-to-line ICP with reusable buffers (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct ScanMatcher {
    opts: IcpOptions,
    current: Vec<Vector2<f64>>,
}

impl ScanMatcher {
    /// A matcher with validated options.
    ///
    /// # Errors
    /// [`LaserError::InvalidOption`] naming the first bad option.
    pub fn new(opts: IcpOptions) -> Result<Self> {
        opts.validate()?;
        Ok(Self {
            opts,
            current: Vec::new(),
        })
    }

    /// The options.
    pub fn options(&self) -> &IcpOptions {
        &self.opts
    }

    /// Aligns the points of the current scan (robot frame) to the reference, starting from
    /// `initial` (the current frame in the reference frame). With `prior = Some(Q₀)`,
    /// `initial` is also the prior mean, with covariance `Q₀` of its perturbation in the
    /// current frame (the filters' convention for an odometric increment).
    ///
    /// # Errors
    /// [`LaserError::ScanMatch`] if fewer than [`IcpOptions::min_matches`] correspondences
    /// are found or the information is singular (and no prior makes it regular);
    /// [`LaserError::InvalidScanParameter`] for non-finite input.
    pub fn align(
        &mut self,
        reference: &ReferenceScan,
        points: &[Vector2<f64>],
        initial: &Location,
        prior: Option<&Matrix3<f64>>,
    ) -> Result<IcpResult> {
        if !initial.is_finite() {
            return Err(LaserError::InvalidScanParameter {
                name: "initial",
                value: f64::NAN,
            });
        }
        let prior_inv = match prior {
            Some(q) => {
                let q = (q + q.transpose()) * 0.5;
                match q.try_inverse() {
                    Some(i) if i.iter().all(|v| v.is_finite()) => Some(i),
                    _ => {
                        return Err(LaserError::ScanMatch {
                            reason: "the prior covariance is singular".into(),
                        });
                    }
                }
            }
            None => None,
        };
        let o = &self.opts;
        self.current.clear();
        for p in points.iter().step_by(o.stride) {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(LaserError::InvalidScanParameter {
                    name: "point",
                    value: f64::NAN,
                });
            }
            if p.norm() <= o.max_range {
                self.current.push(*p);
            }
        }
        let mut x = *initial;
        let mut dmax = o.max_distance;
        let mut converged = false;
        let mut iterations = 0;
        let mut info;
        let (mut matches, mut sw, mut swr2);
        loop {
            iterations += 1;
            let (s, c) = x.phi.sin_cos();
            let mut h = Matrix3::<f64>::zeros();
            let mut g = Vector3::<f64>::zeros();
            matches = 0;
            sw = 0.0;
            swr2 = 0.0;
            for p in &self.current {
                let q = Vector2::new(x.x + c * p.x - s * p.y, x.y + s * p.x + c * p.y);
                let Some((j, _)) = reference.nearest(&q, dmax) else {
                    continue;
                };
                let n = reference.normals[j];
                let r = n.dot(&(q - reference.points[j]));
                // nᵀ R(φ̂) [I | p⊥]: the normal in the current frame, and its moment.
                let nl = Vector2::new(c * n.x + s * n.y, -s * n.x + c * n.y);
                let jr = Vector3::new(nl.x, nl.y, nl.y * p.x - nl.x * p.y);
                let w = if r.abs() <= o.huber {
                    1.0
                } else {
                    o.huber / r.abs()
                };
                h += jr * jr.transpose() * w;
                g += jr * (w * r);
                matches += 1;
                sw += w;
                swr2 += w * r * r;
            }
            if matches < o.min_matches {
                return Err(LaserError::ScanMatch {
                    reason: format!(
                        "{matches} correspondences within {dmax:.3} m, at least {} needed",
                        o.min_matches
                    ),
                });
            }
            let s2 = o.sigma * o.sigma;
            let mut a = h / s2;
            let mut b = g / s2;
            if let (Some(qi), Some(x0)) = (&prior_inv, prior.map(|_| initial)) {
                // e = ⊖x₀ ⊕ x̂ ⊕ d ≈ e₀ + J d, J = J2⊕{e₀, 0}.
                let e0 = x0.relative(&x);
                let jp = j2_compose(&e0, &Location::identity());
                let ev = Vector3::new(e0.x, e0.y, e0.phi);
                a += jp.transpose() * qi * jp;
                b += jp.transpose() * qi * ev;
            }
            let Some(ai) = a.try_inverse() else {
                return Err(LaserError::ScanMatch {
                    reason: "the point-to-line information is singular".into(),
                });
            };
            let step = -(ai * b);
            if !step.iter().all(|v| v.is_finite()) {
                return Err(LaserError::ScanMatch {
                    reason: "non-finite Gauss–Newton step".into(),
                });
            }
            x = x.compose(&Location::new(step.x, step.y, step.z));
            x.phi = normalize_angle(x.phi);
            info = h;
            let small = step.x.hypot(step.y) < o.tolerance_translation
                && step.z.abs() < o.tolerance_rotation;
            if dmax <= o.min_distance && small {
                converged = true;
                break;
            }
            if iterations >= o.max_iterations {
                break;
            }
            dmax = (dmax * o.shrink).max(o.min_distance);
        }
        let dof = (sw - 3.0).max(1.0);
        let s2 = (swr2 / dof).max(o.sigma * o.sigma);
        let mut a = info / s2;
        if let Some(qi) = &prior_inv {
            let e0 = initial.relative(&x);
            let jp = j2_compose(&e0, &Location::identity());
            a += jp.transpose() * qi * jp;
        }
        let cov = a.try_inverse().ok_or_else(|| LaserError::ScanMatch {
            reason: "the point-to-line information is singular".into(),
        })? * o.covariance_scale;
        let cov = (cov + cov.transpose()) * 0.5;
        Ok(IcpResult {
            x_ab: x,
            cov,
            matches,
            rms: (swr2 / sw.max(1e-300)).sqrt(),
            iterations,
            converged,
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::Scan;
    use crate::synthetic::World;
    use approx::assert_abs_diff_eq;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn room() -> World {
        let mut w = World::default();
        w.add_polygon(&[
            Vector2::new(0.0, 0.0),
            Vector2::new(8.0, 0.0),
            Vector2::new(8.0, 5.0),
            Vector2::new(3.0, 5.0),
            Vector2::new(3.0, 3.5),
            Vector2::new(0.0, 3.5),
        ]);
        w.add_polygon(&[
            Vector2::new(5.0, 1.5),
            Vector2::new(5.6, 1.5),
            Vector2::new(5.6, 2.1),
            Vector2::new(5.0, 2.1),
        ]);
        w
    }

    fn points(w: &World, x: &Location, sigma: f64, rng: &mut ChaCha8Rng) -> Vec<Vector2<f64>> {
        let template = Scan::uniform(
            -std::f64::consts::FRAC_PI_2,
            0.5f64.to_radians(),
            vec![0.0; 361],
        )
        .with_range_limits(0.05, 30.0);
        let (mut scan, _) = w.scan(x, &template);
        let noise = Normal::new(0.0, sigma).unwrap();
        for r in &mut scan.ranges {
            if *r < 30.0 {
                *r += noise.sample(rng);
            }
        }
        scan.points().unwrap().iter().map(|p| p.pos).collect()
    }

    #[test]
    fn recovers_a_known_motion() {
        let w = room();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let xa = Location::new(1.5, 1.5, 0.2);
        let xb = Location::new(1.9, 1.7, 0.35);
        let pa = points(&w, &xa, 0.005, &mut rng);
        let pb = points(&w, &xb, 0.005, &mut rng);
        let truth = xa.relative(&xb);
        let r = ReferenceScan::new(&pa, &IcpOptions::default()).unwrap();
        let mut m = ScanMatcher::new(IcpOptions::default()).unwrap();
        // Start 10 cm and 3° off.
        let init = truth.compose(&Location::new(0.1, -0.05, 0.05));
        let res = m.align(&r, &pb, &init, None).unwrap();
        assert!(res.converged, "{res:?}");
        assert_abs_diff_eq!(res.x_ab.x, truth.x, epsilon = 0.01);
        assert_abs_diff_eq!(res.x_ab.y, truth.y, epsilon = 0.01);
        assert_abs_diff_eq!(res.x_ab.phi, truth.phi, epsilon = 0.003);
    }

    #[test]
    fn reported_covariance_is_consistent() {
        // NEES of the match over noisy scans against χ²(3): mean inside a loose 99 % band.
        let w = room();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut m = ScanMatcher::new(IcpOptions {
            sigma: 1e-4,
            ..IcpOptions::default()
        })
        .unwrap();
        let runs = 200;
        let mut sum = 0.0;
        for k in 0..runs {
            let xa = Location::new(1.2 + 0.01 * k as f64, 1.4, 0.1);
            let xb = xa.compose(&Location::new(0.3, 0.05, 0.08));
            let pa = points(&w, &xa, 0.01, &mut rng);
            let pb = points(&w, &xb, 0.01, &mut rng);
            let r = ReferenceScan::new(&pa, &IcpOptions::default()).unwrap();
            let truth = xa.relative(&xb);
            let res = m.align(&r, &pb, &truth, None).unwrap();
            // d = ⊖x̂ ⊕ x_true in the current frame.
            let d = res.x_ab.relative(&truth);
            let e = Vector3::new(d.x, d.y, d.phi);
            sum += (e.transpose() * res.cov.try_inverse().unwrap() * e)[(0, 0)];
        }
        let anees = sum / runs as f64;
        // Both scans are noisy and the reference normals come from noisy points: the
        // information form is optimistic by a modest factor, never by an order of magnitude.
        assert!(anees > 1.5 && anees < 12.0, "ANEES {anees}");
    }

    #[test]
    fn prior_holds_a_corridor() {
        // Two parallel walls: the along-corridor direction is unobservable; with a prior it
        // stays at the prior mean and its variance is the prior's.
        let mut w = World::default();
        w.add_wall(Vector2::new(-20.0, -1.0), Vector2::new(20.0, -1.0));
        w.add_wall(Vector2::new(-20.0, 1.0), Vector2::new(20.0, 1.0));
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let xa = Location::new(0.0, 0.0, 0.0);
        let xb = Location::new(0.5, 0.1, 0.02);
        let pa = points(&w, &xa, 0.003, &mut rng);
        let pb = points(&w, &xb, 0.003, &mut rng);
        let r = ReferenceScan::new(&pa, &IcpOptions::default()).unwrap();
        let mut m = ScanMatcher::new(IcpOptions::default()).unwrap();
        let init = Location::new(0.4, 0.05, 0.0);
        let q = Matrix3::from_diagonal(&Vector3::new(0.01, 0.01, 0.001));
        let res = m.align(&r, &pb, &init, Some(&q)).unwrap();
        let truth = xa.relative(&xb);
        assert_abs_diff_eq!(res.x_ab.y, truth.y, epsilon = 0.01);
        assert_abs_diff_eq!(res.x_ab.phi, truth.phi, epsilon = 0.005);
        // Along the corridor: the prior's mean and σ (0.1 m), not the truth.
        assert_abs_diff_eq!(res.x_ab.x, 0.4, epsilon = 0.02);
        assert!(res.cov[(0, 0)] > 0.5 * 0.01, "{:?}", res.cov);
        // Without a prior the problem is singular or far less certain along x than across.
        match m.align(&r, &pb, &init, None) {
            Err(LaserError::ScanMatch { .. }) => {}
            Ok(res) => assert!(
                res.cov[(0, 0)] > 0.01 && res.cov[(0, 0)] > 100.0 * res.cov[(1, 1)],
                "{:?}",
                res.cov
            ),
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn nearest_is_exact() {
        let w = room();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let pa = points(&w, &Location::new(2.0, 1.0, -0.3), 0.003, &mut rng);
        let r = ReferenceScan::new(&pa, &IcpOptions::default()).unwrap();
        for k in 0..400 {
            let t = k as f64 * 0.05;
            let q = Vector2::new(3.0 * t.cos() + 0.5 * (3.0 * t).sin(), 2.0 * t.sin());
            for dmax in [0.05, 0.3, 1.0, 5.0] {
                let brute = (0..r.len())
                    .map(|j| (j, (r.points[j] - q).norm_squared()))
                    .filter(|(_, d2)| *d2 <= dmax * dmax)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                assert_eq!(r.nearest(&q, dmax).map(|b| b.1), brute.map(|b| b.1));
            }
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(
            ScanMatcher::new(IcpOptions {
                min_distance: 2.0,
                ..IcpOptions::default()
            })
            .is_err()
        );
        let o = IcpOptions::default();
        assert!(ReferenceScan::new(&[Vector2::new(f64::NAN, 0.0)], &o).is_err());
        let r = ReferenceScan::new(&[], &o).unwrap();
        assert!(r.is_empty());
        let mut m = ScanMatcher::new(o).unwrap();
        let pts = vec![Vector2::new(1.0, 0.0); 50];
        assert!(matches!(
            m.align(&r, &pts, &Location::identity(), None),
            Err(LaserError::ScanMatch { .. })
        ));
        let sing = Matrix3::zeros();
        assert!(
            m.align(&r, &pts, &Location::identity(), Some(&sing))
                .is_err()
        );
        assert!(
            m.align(&r, &pts, &Location::new(f64::NAN, 0.0, 0.0), None)
                .is_err()
        );
    }
}
