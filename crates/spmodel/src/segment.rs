//! Segments (edges with an extent) and the conversions a user needs: lines in (ρ, α) form,
//! points with a 2 × 2 covariance, endpoints in any reference.
//!
//! A segment is an edge entity whose x axis runs along the segment; its extent is the pair of
//! abscissas `[start, end]` of its endpoints along that axis (so `length = end − start`).
//! Extents are not stochastic state: when a segment is re-observed, the observed endpoints
//! are projected onto its axis and the union is taken (segments grow). Moving the reference
//! along its own x axis leaves `p` and `C` unchanged (that is the edge's symmetry).
//!
//! **Line ⇄ edge.** The line `{q : q·(cos α, sin α) = ρ}` is the edge whose reference lies on
//! the line at abscissa t from the foot of the perpendicular, with `φ = α + π/2`. For a
//! perturbation `(dy, dφ)` of that edge, to first order
//!
//! ```text
//! dρ = −dy + t dφ,   dα = dφ        (J = [−1 t; 0 1])
//! ```

use nalgebra::{DMatrix, Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::{EntityKind, Location, Result, SpError, UncertainLocation};

/// An uncertain segment: an edge entity plus its extent along its own x axis.
///
/// ```
/// use cps_spmodel::{Location, Segment};
/// use nalgebra::DMatrix;
/// let mut s = Segment::new(Location::new(1.0, 0.0, 0.0), DMatrix::identity(2, 2) * 1e-4, -0.5, 0.5).unwrap();
/// assert!((s.length() - 1.0).abs() < 1e-12);
/// s.extend_with_points(&[nalgebra::Vector2::new(2.0, 0.01)]); // a point in the reference frame
/// assert!((s.end - 1.0).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// The edge entity (kind [`EntityKind::Edge`]).
    pub edge: UncertainLocation,
    /// Abscissa of the first endpoint along the edge's x axis (m).
    pub start: f64,
    /// Abscissa of the second endpoint along the edge's x axis (m), `≥ start`.
    pub end: f64,
}

impl Segment {
    /// A centred segment with edge location `loc`, 2 × 2 covariance of `(dy, dφ)` and extent.
    ///
    /// # Errors
    /// An invalid covariance or location (see [`UncertainLocation::new`]) or an extent with
    /// `end < start` or non-finite abscissas.
    pub fn new(loc: Location, cov: DMatrix<f64>, start: f64, end: f64) -> Result<Segment> {
        let edge = UncertainLocation::centered(loc, EntityKind::Edge, cov)?;
        Self::from_edge(edge, start, end)
    }

    /// A segment from an edge entity and an extent.
    ///
    /// # Errors
    /// [`SpError::InvalidExtent`], or [`SpError::DimensionMismatch`] if `edge` is not an edge.
    pub fn from_edge(edge: UncertainLocation, start: f64, end: f64) -> Result<Segment> {
        if edge.kind != EntityKind::Edge {
            return Err(SpError::DimensionMismatch {
                what: "segment entity dof",
                expected: 2,
                found: edge.kind.dof(),
            });
        }
        if !(start.is_finite() && end.is_finite()) || end < start {
            return Err(SpError::InvalidExtent { start, end });
        }
        Ok(Segment { edge, start, end })
    }

    /// A segment between two endpoints given in the reference frame, with the edge's
    /// reference at their midpoint (extent `[−L/2, L/2]`).
    ///
    /// # Errors
    /// As [`Segment::new`]; coincident endpoints give [`SpError::InvalidExtent`].
    pub fn from_endpoints(a: Vector2<f64>, b: Vector2<f64>, cov: DMatrix<f64>) -> Result<Segment> {
        let d = b - a;
        let len = d.norm();
        if len.is_nan() || len <= 0.0 {
            return Err(SpError::InvalidExtent {
                start: 0.0,
                end: len,
            });
        }
        let mid = (a + b) * 0.5;
        let loc = Location::new(mid.x, mid.y, d.y.atan2(d.x));
        Self::new(loc, cov, -0.5 * len, 0.5 * len)
    }

    /// Length of the segment (m).
    pub fn length(&self) -> f64 {
        self.end - self.start
    }

    /// Endpoints in the segment's reference frame W (the frame of `edge.loc`).
    pub fn endpoints(&self) -> (Vector2<f64>, Vector2<f64>) {
        let l = self.edge.loc;
        (
            l.transform_point(&Vector2::new(self.start, 0.0)),
            l.transform_point(&Vector2::new(self.end, 0.0)),
        )
    }

    /// Endpoints in another reference V, given `x_vw`.
    pub fn endpoints_in(&self, x_vw: &Location) -> (Vector2<f64>, Vector2<f64>) {
        let (a, b) = self.endpoints();
        (x_vw.transform_point(&a), x_vw.transform_point(&b))
    }

    /// The midpoint in the reference frame.
    pub fn midpoint(&self) -> Vector2<f64> {
        let (a, b) = self.endpoints();
        (a + b) * 0.5
    }

    /// Grows the extent to cover the projections of `points` (given in the reference frame
    /// W of the segment) onto the segment's axis. Non-finite points are ignored.
    pub fn extend_with_points(&mut self, points: &[Vector2<f64>]) {
        for p in points {
            if !(p.x.is_finite() && p.y.is_finite()) {
                continue;
            }
            let q = self.edge.loc.inverse_transform_point(p);
            self.start = self.start.min(q.x);
            self.end = self.end.max(q.x);
        }
    }

    /// Grows the extent with another segment's endpoints (both in the same reference).
    pub fn extend_with(&mut self, other: &Segment) {
        let (a, b) = other.endpoints();
        self.extend_with_points(&[a, b]);
    }

    /// Moves the edge's reference along its own x axis to abscissa `t` (e.g. to the
    /// midpoint), keeping the same line: `p` and `C` are unchanged, the extent shifts.
    pub fn move_reference(&mut self, t: f64) {
        self.edge.loc = self.edge.loc.compose(&Location::new(t, 0.0, 0.0));
        self.start -= t;
        self.end -= t;
    }
}

/// A line in normal form `q·(cos α, sin α) = ρ` with the covariance of `(ρ, α)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Line {
    /// Distance from the origin (m); may be negative only transiently, kept ≥ 0 by
    /// [`Line::normalized`].
    pub rho: f64,
    /// Direction of the normal (rad), in (−π, π].
    pub alpha: f64,
    /// Covariance of `(ρ, α)`.
    pub cov: Matrix2<f64>,
}

impl Line {
    /// The same line with `ρ ≥ 0` (flipping `α` by π if needed; the covariance of α is
    /// unchanged, the ρ row changes sign).
    pub fn normalized(&self) -> Line {
        if self.rho >= 0.0 {
            return self.clone();
        }
        let j = Matrix2::new(-1.0, 0.0, 0.0, 1.0);
        Line {
            rho: -self.rho,
            alpha: crate::normalize_angle(self.alpha + std::f64::consts::PI),
            cov: j * self.cov * j.transpose(),
        }
    }

    /// The edge entity of this line with its reference at the foot of the perpendicular
    /// shifted by `t` along the line direction `(−sin α, cos α)`.
    ///
    /// # Errors
    /// Non-finite or non-PSD input.
    pub fn to_edge(&self, t: f64) -> Result<UncertainLocation> {
        if !(self.rho.is_finite() && self.alpha.is_finite() && t.is_finite()) {
            return Err(SpError::NonFinite { what: "line" });
        }
        let (s, c) = self.alpha.sin_cos();
        let loc = Location::new(
            self.rho * c - t * s,
            self.rho * s + t * c,
            self.alpha + std::f64::consts::FRAC_PI_2,
        );
        // (dρ, dα) = J (dy, dφ) with J = [−1 t; 0 1]  ⇒  (dy, dφ) = J⁻¹ (dρ, dα), J⁻¹ = [−1 t; 0 1].
        let jinv = Matrix2::new(-1.0, t, 0.0, 1.0);
        let c2 = jinv * self.cov * jinv.transpose();
        UncertainLocation::centered(
            loc,
            EntityKind::Edge,
            DMatrix::from_fn(2, 2, |i, j| c2[(i, j)]),
        )
    }

    /// The line carried by an edge entity (its perturbation is taken at zero: centre first).
    ///
    /// # Errors
    /// [`SpError::DimensionMismatch`] if `edge` is not an edge.
    pub fn from_edge(edge: &UncertainLocation) -> Result<Line> {
        if edge.kind != EntityKind::Edge {
            return Err(SpError::DimensionMismatch {
                what: "line entity dof",
                expected: 2,
                found: edge.kind.dof(),
            });
        }
        let l = edge.loc;
        let alpha = l.phi - std::f64::consts::FRAC_PI_2;
        let (s, c) = alpha.sin_cos();
        let rho = l.x * c + l.y * s;
        let t = -l.x * s + l.y * c;
        let j = Matrix2::new(-1.0, t, 0.0, 1.0);
        let ce = Matrix2::new(
            edge.cov[(0, 0)],
            edge.cov[(0, 1)],
            edge.cov[(1, 0)],
            edge.cov[(1, 1)],
        );
        Ok(Line {
            rho,
            alpha: crate::normalize_angle(alpha),
            cov: j * ce * j.transpose(),
        })
    }
}

/// A point entity from coordinates and their 2 × 2 covariance (in the reference frame).
/// The entity's frame is aligned with the reference (φ = 0), so `C_E` equals `cov`.
///
/// # Errors
/// Non-finite or non-PSD input.
pub fn point_entity(p: Vector2<f64>, cov: Matrix2<f64>) -> Result<UncertainLocation> {
    UncertainLocation::centered(
        Location::new(p.x, p.y, 0.0),
        EntityKind::Point,
        DMatrix::from_fn(2, 2, |i, j| cov[(i, j)]),
    )
}

/// The coordinates of a point entity and their covariance in the reference frame
/// (`R(φ) C_E R(φ)ᵀ`, after applying the estimated perturbation).
///
/// # Errors
/// [`SpError::DimensionMismatch`] if `e` is not a point.
pub fn point_from_entity(e: &UncertainLocation) -> Result<(Vector2<f64>, Matrix2<f64>)> {
    if e.kind != EntityKind::Point {
        return Err(SpError::DimensionMismatch {
            what: "point entity dof",
            expected: 2,
            found: e.kind.dof(),
        });
    }
    let l = e.estimated_location();
    let (s, c) = l.phi.sin_cos();
    let r = Matrix2::new(c, -s, s, c);
    let ce = Matrix2::new(e.cov[(0, 0)], e.cov[(0, 1)], e.cov[(1, 0)], e.cov[(1, 1)]);
    Ok((l.translation(), r * ce * r.transpose()))
}
