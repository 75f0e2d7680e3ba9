//! Trinocular use of vertical edges: matching an edge across the rig's three cameras and
//! triangulating it to a 2D point with covariance.
//!
//! # Triangulation
//!
//! Ray i (an edge entity in the robot frame: origin `oᵢ`, direction `αᵢ`, `p = (dy, dφ)`,
//! covariance `Cᵢ`) constrains the point P by its y coordinate in the ray's frame
//! (DESIGN.md: a ray–point pairing, `B = [0 1 0]`):
//!
//! ```text
//! fᵢ(P) = nᵢ·(P − oᵢ) = 0,   nᵢ = (−sin αᵢ, cos αᵢ),
//! var fᵢ = gᵢ Cᵢ gᵢᵀ,  gᵢ = [1  dᵢ],  dᵢ = (cos αᵢ, sin αᵢ)·(P − oᵢ)  (range along the ray)
//! ```
//!
//! P minimises `χ² = Σ fᵢ² / var fᵢ` (weighted linear least squares, re-weighted with the
//! ranges of the current estimate; three passes converge far below the noise), its
//! covariance is `(Σ nᵢ nᵢᵀ / var fᵢ)⁻¹`, and with m rays `χ²` follows `χ²(m − 2)` when the
//! rays meet at one point. Three edges are matched when their triangulation passes
//! `χ² < χ²₁(1 − α)` and P lies in front of every camera.
//!
//! # Matching
//!
//! Every pair (left edge, right edge) of one polarity whose rays meet in front of both
//! cameras within the range limits predicts a bearing in the centre camera; centre edges
//! within `gate_deg` of it are tried as the third ray and the triplet kept if it passes the
//! χ² test. Triplets whose edges appear in no other triplet are accepted first, then the
//! rest greedily by increasing χ², each edge used once.
//! Cost: `O(n_left · n_right · log n_centre)`.

use cps_spmodel::{Location, UncertainLocation, point_entity};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF};

use super::VerticalEdge;
use super::ray::edge_ray_in_robot;
use crate::camera::Camera;
use crate::{Result, VisionError};

/// Options of [`match_trinocular`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrinocularOptions {
    /// Significance of the χ² test: the probability of rejecting a correct triplet,
    /// in (0, 1). Default 0.05.
    pub alpha: f64,
    /// Smallest range (m) of the point in front of every camera. Default 0.2.
    pub min_range: f64,
    /// Largest range (m) from any camera. Default 30.
    pub max_range: f64,
    /// Window (degrees) around the predicted centre-camera bearing searched for the third
    /// edge, before the χ² test. Default 3.
    pub gate_deg: f64,
    /// Only edges of one polarity are matched. Default true.
    pub same_polarity: bool,
}

impl Default for TrinocularOptions {
    fn default() -> Self {
        Self {
            alpha: 0.05,
            min_range: 0.2,
            max_range: 30.0,
            gate_deg: 3.0,
            same_polarity: true,
        }
    }
}

/// One camera of the rig for matching: its edges, its calibration, its location on the
/// robot (`x_RC`, m and rad).
#[derive(Debug, Clone, Copy)]
pub struct RigView<'a> {
    /// The camera's vertical edges.
    pub edges: &'a [VerticalEdge],
    /// Its calibration (principal point, focal length).
    pub camera: &'a Camera,
    /// Its location on the robot.
    pub x_rc: Location,
}

/// A 2D point triangulated from rays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Triangulation {
    /// The point in the rays' common frame (m).
    pub point: Vector2<f64>,
    /// Its covariance (m²).
    pub cov: Matrix2<f64>,
    /// `Σ fᵢ² / var fᵢ` at the solution (dimensionless), `χ²(m − 2)` distributed.
    pub chi2: f64,
    /// Degrees of freedom of `chi2` (rays − 2).
    pub dof: usize,
    /// Range of the point along each ray (m).
    pub ranges: Vec<f64>,
}

impl Triangulation {
    /// The point as an SPmodel point entity (kind Point, `p = (dx, dy)`).
    ///
    /// # Errors
    /// An SPmodel error for a non-finite result.
    pub fn entity(&self) -> Result<UncertainLocation> {
        Ok(point_entity(self.point, self.cov)?)
    }
}

/// An edge matched across the three cameras.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrinocularEdge {
    /// Index of the edge in each view's list (left, centre, right).
    pub edges: [usize; 3],
    /// The triangulated point in the robot frame.
    pub triangulation: Triangulation,
}

/// Triangulates a point from two or more rays (edge entities in one frame).
///
/// # Errors
/// [`VisionError::DegenerateTriangulation`] with fewer than two rays, a ray that is not an
/// edge, or (nearly) parallel rays.
pub fn triangulate(rays: &[UncertainLocation]) -> Result<Triangulation> {
    if rays.len() < 2 {
        return Err(VisionError::DegenerateTriangulation {
            reason: "fewer than two rays",
        });
    }
    if rays.iter().any(|r| r.kind != cps_spmodel::EntityKind::Edge) {
        return Err(VisionError::DegenerateTriangulation {
            reason: "a ray is not an edge entity",
        });
    }
    // Rays as (origin, direction, normal); apply any estimated perturbation first.
    let geo: Vec<(Vector2<f64>, Vector2<f64>, Vector2<f64>)> = rays
        .iter()
        .map(|r| {
            let l = r.estimated_location();
            let (s, c) = l.phi.sin_cos();
            (
                Vector2::new(l.x, l.y),
                Vector2::new(c, s),
                Vector2::new(-s, c),
            )
        })
        .collect();
    let mut weights = vec![1.0; rays.len()];
    let mut point = Vector2::zeros();
    let mut info = Matrix2::zeros();
    for pass in 0..4 {
        info = Matrix2::zeros();
        let mut rhs = Vector2::zeros();
        for ((o, _, n), w) in geo.iter().zip(&weights) {
            info += n * n.transpose() * *w;
            rhs += n * (n.dot(o) * w);
        }
        let scale = info.norm().max(1e-300);
        if info.determinant().abs() < 1e-12 * scale * scale {
            return Err(VisionError::DegenerateTriangulation {
                reason: "rays are parallel",
            });
        }
        point = info
            .try_inverse()
            .ok_or(VisionError::DegenerateTriangulation {
                reason: "rays are parallel",
            })?
            * rhs;
        if pass == 3 {
            break;
        }
        for ((r, (o, d, _)), w) in rays.iter().zip(&geo).zip(weights.iter_mut()) {
            let range = d.dot(&(point - o));
            let var = ray_variance(r, range);
            *w = if var > 0.0 { 1.0 / var } else { 1e18 };
        }
    }
    let mut chi2 = 0.0;
    let mut ranges = Vec::with_capacity(rays.len());
    for ((r, (o, d, n)), w) in rays.iter().zip(&geo).zip(&weights) {
        let f = n.dot(&(point - o));
        let range = d.dot(&(point - o));
        let _ = r;
        chi2 += f * f * w;
        ranges.push(range);
    }
    let cov = info
        .try_inverse()
        .ok_or(VisionError::DegenerateTriangulation {
            reason: "rays are parallel",
        })?;
    if !(point.iter().all(|v| v.is_finite()) && cov.iter().all(|v| v.is_finite())) {
        return Err(VisionError::DegenerateTriangulation {
            reason: "non-finite solution",
        });
    }
    Ok(Triangulation {
        point,
        cov: (cov + cov.transpose()) * 0.5,
        chi2,
        dof: rays.len() - 2,
        ranges,
    })
}

/// `var f = [1 d] C [1 d]ᵀ` of a ray's point constraint at range `d`.
fn ray_variance(r: &UncertainLocation, d: f64) -> f64 {
    let c = &r.cov;
    c[(0, 0)] + 2.0 * d * c[(0, 1)] + d * d * c[(1, 1)]
}

/// Matches edges across the three views (left, centre, right) and triangulates them in the
/// robot frame (see the module docs).
///
/// # Errors
/// [`VisionError::InvalidEdgeOption`] for options out of range; the cameras' validation
/// errors; [`VisionError::NonFiniteEdgeInput`] for NaN edges.
pub fn match_trinocular(
    views: [RigView<'_>; 3],
    options: &TrinocularOptions,
) -> Result<Vec<TrinocularEdge>> {
    if !(options.alpha > 0.0 && options.alpha < 1.0) {
        return Err(VisionError::InvalidEdgeOption {
            name: "alpha",
            value: options.alpha,
        });
    }
    if !(options.min_range.is_finite()
        && options.min_range >= 0.0
        && options.max_range > options.min_range)
    {
        return Err(VisionError::InvalidEdgeOption {
            name: "max_range",
            value: options.max_range,
        });
    }
    if !(options.gate_deg.is_finite() && options.gate_deg > 0.0) {
        return Err(VisionError::InvalidEdgeOption {
            name: "gate_deg",
            value: options.gate_deg,
        });
    }
    let threshold = ChiSquared::new(1.0)
        .map_err(|_| VisionError::InvalidEdgeOption {
            name: "alpha",
            value: options.alpha,
        })?
        .inverse_cdf(1.0 - options.alpha);
    let rays: Vec<Vec<UncertainLocation>> = views
        .iter()
        .map(|v| {
            v.edges
                .iter()
                .map(|e| edge_ray_in_robot(e, v.camera, &v.x_rc))
                .collect::<Result<Vec<_>>>()
        })
        .collect::<Result<_>>()?;
    // Centre edges sorted by bearing in the centre camera's own frame.
    let mut centre: Vec<(f64, usize)> = rays[1]
        .iter()
        .enumerate()
        .map(|(k, r)| (r.loc.phi - views[1].x_rc.phi, k))
        .collect();
    centre.sort_by(|a, b| a.0.total_cmp(&b.0));
    let gate = options.gate_deg.to_radians();
    let in_range = |t: &Triangulation| {
        t.ranges
            .iter()
            .all(|&d| d >= options.min_range && d <= options.max_range)
    };
    let mut candidates: Vec<TrinocularEdge> = Vec::new();
    for (i, ri) in rays[0].iter().enumerate() {
        for (k, rk) in rays[2].iter().enumerate() {
            if options.same_polarity && views[0].edges[i].polarity != views[2].edges[k].polarity {
                continue;
            }
            let Ok(pair) = triangulate(&[ri.clone(), rk.clone()]) else {
                continue;
            };
            if !in_range(&pair) {
                continue;
            }
            // Predicted bearing in the centre camera.
            let p_c = views[1].x_rc.inverse_transform_point(&pair.point);
            if p_c.x <= 0.0 {
                continue;
            }
            let theta = p_c.y.atan2(p_c.x);
            let start = centre.partition_point(|c| c.0 < theta - gate);
            for &(t, j) in &centre[start..] {
                if t > theta + gate {
                    break;
                }
                if options.same_polarity && views[1].edges[j].polarity != views[0].edges[i].polarity
                {
                    continue;
                }
                let Ok(tri) = triangulate(&[ri.clone(), rays[1][j].clone(), rk.clone()]) else {
                    continue;
                };
                if tri.chi2 < threshold && in_range(&tri) {
                    candidates.push(TrinocularEdge {
                        edges: [i, j, k],
                        triangulation: tri,
                    });
                }
            }
        }
    }
    // Unique candidates first (triplets none of whose edges appears in another triplet, as
    // the paper's pairing does), then the rest greedily by increasing χ².
    let mut count: [Vec<u32>; 3] = [
        vec![0; rays[0].len()],
        vec![0; rays[1].len()],
        vec![0; rays[2].len()],
    ];
    for c in &candidates {
        for v in 0..3 {
            count[v][c.edges[v]] += 1;
        }
    }
    let unique = |c: &TrinocularEdge| (0..3).all(|v| count[v][c.edges[v]] == 1);
    candidates.sort_by(|a, b| {
        unique(b)
            .cmp(&unique(a))
            .then(a.triangulation.chi2.total_cmp(&b.triangulation.chi2))
    });
    let mut used: [Vec<bool>; 3] = [
        vec![false; rays[0].len()],
        vec![false; rays[1].len()],
        vec![false; rays[2].len()],
    ];
    let mut out = Vec::new();
    for c in candidates {
        if (0..3).any(|v| used[v][c.edges[v]]) {
            continue;
        }
        for v in 0..3 {
            used[v][c.edges[v]] = true;
        }
        out.push(c);
    }
    Ok(out)
}
