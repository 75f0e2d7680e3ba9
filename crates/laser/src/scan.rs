//! Range scans, their beam geometry and noise model, and their conversion to points with
//! covariance.
//!
//! Beam `i` has bearing `θᵢ` in the sensor frame S (counter-clockwise, x forward) and range
//! `rᵢ`. With the sensor at `x_rs = (a, b, ψ)` on the robot, the point in the robot frame R is
//!
//! ```text
//! p = (a, b) + r·u,   u = (cos(ψ+θ), sin(ψ+θ)),   v = (−sin(ψ+θ), cos(ψ+θ))
//! C_p = σᵣ(r)² u uᵀ + (r σθ)² v vᵀ,   σᵣ(r) = σᵣ₀ + kᵣ·r
//! ```
//!
//! (first-order propagation of independent range and bearing noise; Castellanos & Tardós
//! 1996 §3; Pfister et al. 2003 §II).

use cps_spmodel::Location;
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::{LaserError, Result};

/// Bearings of the beams in the sensor frame (rad, counter-clockwise, x forward).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum BeamAngles {
    /// `θᵢ = start + i·increment`, `increment > 0`.
    Uniform {
        /// Bearing of beam 0 (rad).
        start: f64,
        /// Angle between consecutive beams (rad, > 0).
        increment: f64,
    },
    /// One bearing per beam, strictly increasing (rad).
    Explicit(Vec<f64>),
}

/// Range and bearing noise of a scanner (standard deviations).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseModel {
    /// Range noise at zero range, σᵣ₀ (m, ≥ 0). SICK LMS-200: about 0.01.
    pub sigma_range: f64,
    /// Growth of the range noise with range, kᵣ (m per m, ≥ 0): σᵣ(r) = σᵣ₀ + kᵣ·r.
    pub sigma_range_per_m: f64,
    /// Bearing noise σθ (rad, ≥ 0): beam pointing jitter.
    pub sigma_bearing: f64,
}

impl Default for NoiseModel {
    /// A SICK LMS-200 class scanner: σᵣ = 1 cm, no range growth, σθ = 0.0005 rad.
    fn default() -> Self {
        Self {
            sigma_range: 0.01,
            sigma_range_per_m: 0.0,
            sigma_bearing: 0.0005,
        }
    }
}

impl NoiseModel {
    /// Range standard deviation at range `r` (m).
    #[inline]
    pub fn sigma_range_at(&self, r: f64) -> f64 {
        self.sigma_range + self.sigma_range_per_m * r
    }

    /// Covariance of the point at range `r` along the unit beam direction `(c, s)`
    /// (in the frame the direction is expressed in).
    #[inline]
    pub fn point_covariance(&self, r: f64, c: f64, s: f64) -> Matrix2<f64> {
        let sr = self.sigma_range_at(r);
        let vr = sr * sr;
        let st = r * self.sigma_bearing;
        let vt = st * st;
        let cxx = vr * c * c + vt * s * s;
        let cyy = vr * s * s + vt * c * c;
        let cxy = (vr - vt) * c * s;
        Matrix2::new(cxx, cxy, cxy, cyy)
    }
}

/// One range scan of a 2D scanner mounted on a robot.
///
/// A beam is *valid* when its range is finite, `≥ min_range` and `< max_range`; a range at or
/// beyond `max_range` means "no return". Invalid beams are dropped (and counted) before
/// segmentation, never turned into points.
///
/// ```
/// use cps_laser::Scan;
/// let s = Scan::uniform(-std::f64::consts::FRAC_PI_2, 0.5f64.to_radians(), vec![2.0; 361]);
/// assert_eq!(s.len(), 361);
/// assert!((s.angle(360) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    /// Bearings of the beams in the sensor frame.
    pub angles: BeamAngles,
    /// Measured ranges (m), one per beam.
    pub ranges: Vec<f64>,
    /// Smallest valid range (m); shorter readings are dropped.
    pub min_range: f64,
    /// Maximum range (m); readings at or beyond it mean "no return" and are dropped.
    pub max_range: f64,
    /// Location of the sensor S in the robot frame R, `x_rs`.
    pub x_rs: Location,
    /// Noise model of the ranges and bearings.
    pub noise: NoiseModel,
}

impl Scan {
    /// A scan with uniform bearings, the sensor at the robot origin, range limits
    /// `[0.02, 80)` m (SICK LMS-200) and the default noise model.
    pub fn uniform(start: f64, increment: f64, ranges: Vec<f64>) -> Scan {
        Scan {
            angles: BeamAngles::Uniform { start, increment },
            ranges,
            min_range: 0.02,
            max_range: 80.0,
            x_rs: Location::identity(),
            noise: NoiseModel::default(),
        }
    }

    /// The same scan with the sensor at `x_rs` on the robot.
    pub fn with_sensor(mut self, x_rs: Location) -> Scan {
        self.x_rs = x_rs;
        self
    }

    /// The same scan with another noise model.
    pub fn with_noise(mut self, noise: NoiseModel) -> Scan {
        self.noise = noise;
        self
    }

    /// The same scan with range limits `[min_range, max_range)`.
    pub fn with_range_limits(mut self, min_range: f64, max_range: f64) -> Scan {
        self.min_range = min_range;
        self.max_range = max_range;
        self
    }

    /// Number of beams (valid or not).
    pub fn len(&self) -> usize {
        self.ranges.len()
    }

    /// True when the scan has no beams.
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    /// Bearing of beam `i` in the sensor frame (rad). For explicit angles an index out of
    /// range gives NaN.
    pub fn angle(&self, i: usize) -> f64 {
        match &self.angles {
            BeamAngles::Uniform { start, increment } => start + i as f64 * increment,
            BeamAngles::Explicit(a) => a.get(i).copied().unwrap_or(f64::NAN),
        }
    }

    /// True when range `r` is a valid return for this scan.
    #[inline]
    pub fn is_valid_range(&self, r: f64) -> bool {
        r.is_finite() && r >= self.min_range && r < self.max_range
    }

    /// Number of valid beams.
    pub fn valid_count(&self) -> usize {
        self.ranges
            .iter()
            .filter(|&&r| self.is_valid_range(r))
            .count()
    }

    /// Checks the scan's structure: angles finite and strictly increasing, as many explicit
    /// angles as ranges, range limits and noise finite and non-negative, sensor location
    /// finite. Range values themselves are not checked (invalid ones are dropped).
    ///
    /// # Errors
    /// [`LaserError::LengthMismatch`], [`LaserError::InvalidAngles`] or
    /// [`LaserError::InvalidScanParameter`].
    pub fn validate(&self) -> Result<()> {
        match &self.angles {
            BeamAngles::Uniform { start, increment } => {
                if !start.is_finite() {
                    return Err(LaserError::InvalidAngles {
                        index: 0,
                        reason: "start angle is not finite",
                    });
                }
                if !(increment.is_finite() && *increment > 0.0) {
                    return Err(LaserError::InvalidAngles {
                        index: 0,
                        reason: "increment must be finite and > 0",
                    });
                }
            }
            BeamAngles::Explicit(a) => {
                if a.len() != self.ranges.len() {
                    return Err(LaserError::LengthMismatch {
                        angles: a.len(),
                        ranges: self.ranges.len(),
                    });
                }
                for (i, t) in a.iter().enumerate() {
                    if !t.is_finite() {
                        return Err(LaserError::InvalidAngles {
                            index: i,
                            reason: "angle is not finite",
                        });
                    }
                    if i > 0 && *t <= a[i - 1] {
                        return Err(LaserError::InvalidAngles {
                            index: i,
                            reason: "angles must be strictly increasing",
                        });
                    }
                }
            }
        }
        let checks: [(&'static str, f64); 5] = [
            ("min_range", self.min_range),
            ("max_range", self.max_range),
            ("noise.sigma_range", self.noise.sigma_range),
            ("noise.sigma_range_per_m", self.noise.sigma_range_per_m),
            ("noise.sigma_bearing", self.noise.sigma_bearing),
        ];
        for (name, value) in checks {
            if !(value.is_finite() && value >= 0.0) {
                return Err(LaserError::InvalidScanParameter { name, value });
            }
        }
        if self.max_range <= self.min_range {
            return Err(LaserError::InvalidScanParameter {
                name: "max_range",
                value: self.max_range,
            });
        }
        if self.noise.sigma_range <= 0.0 {
            return Err(LaserError::InvalidScanParameter {
                name: "noise.sigma_range",
                value: self.noise.sigma_range,
            });
        }
        if !self.x_rs.is_finite() {
            return Err(LaserError::InvalidScanParameter {
                name: "x_rs",
                value: f64::NAN,
            });
        }
        Ok(())
    }

    /// The valid beams as points in the robot frame with their covariances, appended to
    /// `out` (cleared first). Returns the number of dropped (invalid) beams.
    ///
    /// # Errors
    /// As [`Scan::validate`].
    pub fn points_into(&self, out: &mut Vec<ScanPoint>) -> Result<usize> {
        self.points_counted(out).map(|d| d.total())
    }

    /// As [`Scan::points_into`], returning the dropped beams by reason.
    ///
    /// # Errors
    /// As [`Scan::validate`].
    pub fn points_counted(&self, out: &mut Vec<ScanPoint>) -> Result<DropCounts> {
        self.validate()?;
        out.clear();
        out.reserve(self.ranges.len());
        let (sp, cp) = self.x_rs.phi.sin_cos();
        let (ox, oy) = (self.x_rs.x, self.x_rs.y);
        let mut dropped = DropCounts::default();
        match &self.angles {
            BeamAngles::Uniform { start, increment } => {
                // Rotate the beam direction incrementally (one sin_cos per scan, not per beam);
                // re-anchored every 64 beams to bound the round-off.
                let (sd, cd) = increment.sin_cos();
                let (mut s, mut c) = (0.0, 1.0);
                for (i, &r) in self.ranges.iter().enumerate() {
                    if i % 64 == 0 {
                        (s, c) = (self.x_rs.phi + start + i as f64 * increment).sin_cos();
                    }
                    if self.is_valid_range(r) {
                        out.push(self.make_point(i, r, start + i as f64 * increment, c, s, ox, oy));
                    } else {
                        dropped.count(r, self.max_range);
                    }
                    let cn = c * cd - s * sd;
                    s = s * cd + c * sd;
                    c = cn;
                }
            }
            BeamAngles::Explicit(a) => {
                for (i, (&r, &t)) in self.ranges.iter().zip(a.iter()).enumerate() {
                    if self.is_valid_range(r) {
                        let (st, ct) = t.sin_cos();
                        let (s, c) = (sp * ct + cp * st, cp * ct - sp * st);
                        out.push(self.make_point(i, r, t, c, s, ox, oy));
                    } else {
                        dropped.count(r, self.max_range);
                    }
                }
            }
        }
        Ok(dropped)
    }

    /// The valid beams as points in the robot frame (see [`Scan::points_into`]).
    ///
    /// # Errors
    /// As [`Scan::validate`].
    pub fn points(&self) -> Result<Vec<ScanPoint>> {
        let mut v = Vec::new();
        self.points_into(&mut v)?;
        Ok(v)
    }

    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn make_point(&self, i: usize, r: f64, t: f64, c: f64, s: f64, ox: f64, oy: f64) -> ScanPoint {
        ScanPoint {
            beam: i,
            range: r,
            bearing: t,
            pos: Vector2::new(ox + r * c, oy + r * s),
            cov: self.noise.point_covariance(r, c, s),
        }
    }
}

/// The invalid beams of a scan, by reason (see [`Scan::is_valid_range`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DropCounts {
    /// Readings at or beyond the maximum range (including +∞): the scanner's "no return".
    pub no_return: usize,
    /// Readings below the minimum range (zero and negative readings included).
    pub too_short: usize,
    /// NaN readings.
    pub not_a_number: usize,
}

impl DropCounts {
    /// All dropped beams.
    pub fn total(&self) -> usize {
        self.no_return + self.too_short + self.not_a_number
    }

    #[inline]
    fn count(&mut self, r: f64, max_range: f64) {
        if r.is_nan() {
            self.not_a_number += 1;
        } else if r >= max_range {
            self.no_return += 1;
        } else {
            self.too_short += 1;
        }
    }
}

/// A valid beam as a point in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScanPoint {
    /// Index of the beam in the scan.
    pub beam: usize,
    /// Measured range (m).
    pub range: f64,
    /// Bearing in the sensor frame (rad).
    pub bearing: f64,
    /// Position in the robot frame (m).
    pub pos: Vector2<f64>,
    /// Covariance of `pos` (m²), from the noise model.
    pub cov: Matrix2<f64>,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn incremental_rotation_matches_direct() {
        let ranges: Vec<f64> = (0..361).map(|i| 1.0 + 0.01 * i as f64).collect();
        let s =
            Scan::uniform(-1.5, 0.0087, ranges.clone()).with_sensor(Location::new(0.2, -0.1, 0.3));
        let pts = s.points().unwrap();
        let e = Scan {
            angles: BeamAngles::Explicit((0..361).map(|i| -1.5 + 0.0087 * i as f64).collect()),
            ..s.clone()
        };
        let q = e.points().unwrap();
        for (a, b) in pts.iter().zip(q.iter()) {
            assert_relative_eq!(a.pos, b.pos, epsilon = 1e-12);
            assert_relative_eq!(a.cov, b.cov, epsilon = 1e-15);
        }
    }

    #[test]
    fn invalid_beams_are_dropped_and_counted() {
        let s = Scan::uniform(
            0.0,
            0.01,
            vec![1.0, f64::NAN, 80.0, 81.91, 0.0, f64::INFINITY, 2.0],
        );
        let p = s.points().unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(s.valid_count(), 2);
        let mut v = Vec::new();
        assert_eq!(s.points_into(&mut v).unwrap(), 5);
        assert_eq!(v[1].beam, 6);
        let d = s.points_counted(&mut v).unwrap();
        assert_eq!((d.no_return, d.too_short, d.not_a_number), (3, 1, 1));
        // An 8 m scanner whose no-return code is 8.000: the code itself is dropped.
        let s =
            Scan::uniform(0.0, 0.01, vec![7.999, 8.0, 8.0, -1.0, 0.0]).with_range_limits(0.02, 8.0);
        let d = s.points_counted(&mut v).unwrap();
        assert_eq!((v.len(), d.no_return, d.too_short), (1, 2, 2));
    }

    #[test]
    fn covariance_is_range_along_beam() {
        let n = NoiseModel {
            sigma_range: 0.02,
            sigma_range_per_m: 0.0,
            sigma_bearing: 0.0,
        };
        let c = n.point_covariance(3.0, 0.0, 1.0);
        assert_relative_eq!(c[(1, 1)], 4e-4, epsilon = 1e-15);
        assert_relative_eq!(c[(0, 0)], 0.0, epsilon = 1e-15);
    }

    #[test]
    fn bad_structure_is_an_error() {
        let mut s = Scan::uniform(0.0, 0.01, vec![1.0; 3]);
        s.angles = BeamAngles::Explicit(vec![0.0, 0.1]);
        assert!(matches!(
            s.validate(),
            Err(LaserError::LengthMismatch {
                angles: 2,
                ranges: 3
            })
        ));
        s.angles = BeamAngles::Explicit(vec![0.0, 0.1, 0.1]);
        assert!(matches!(
            s.validate(),
            Err(LaserError::InvalidAngles { index: 2, .. })
        ));
        s.angles = BeamAngles::Uniform {
            start: 0.0,
            increment: f64::NAN,
        };
        assert!(s.validate().is_err());
        let s = Scan::uniform(0.0, 0.01, vec![1.0; 3]).with_range_limits(1.0, 0.5);
        assert!(matches!(
            s.validate(),
            Err(LaserError::InvalidScanParameter { .. })
        ));
    }
}
