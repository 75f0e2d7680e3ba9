//! Noise-free ray casting in a world of line segments, for tests, benchmarks and examples
//! (a small helper, written here because the geometry is a dozen lines; `cps-sim` builds
//! full scenarios). Add noise to the returned ranges with your own seeded RNG.

use cps_spmodel::Location;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::scan::Scan;

/// A wall (or any vertical planar surface) seen from above: a segment with an identifier.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// First endpoint in the world frame (m).
    pub a: Vector2<f64>,
    /// Second endpoint in the world frame (m).
    pub b: Vector2<f64>,
    /// Identifier reported with each hit.
    pub id: usize,
}

/// A world of walls.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct World {
    /// The walls.
    pub walls: Vec<Wall>,
}

impl World {
    /// Adds a wall from `a` to `b` with the next free id; returns the id.
    pub fn add_wall(&mut self, a: Vector2<f64>, b: Vector2<f64>) -> usize {
        let id = self.walls.len();
        self.walls.push(Wall { a, b, id });
        id
    }

    /// Adds a closed polygon (one wall per edge); returns the ids.
    pub fn add_polygon(&mut self, vertices: &[Vector2<f64>]) -> Vec<usize> {
        let n = vertices.len();
        (0..n)
            .map(|i| self.add_wall(vertices[i], vertices[(i + 1) % n]))
            .collect()
    }

    /// Adds an axis-aligned rectangle rotated by `phi` about its centre; returns the ids.
    pub fn add_box(&mut self, center: Vector2<f64>, w: f64, h: f64, phi: f64) -> Vec<usize> {
        let l = Location::new(center.x, center.y, phi);
        let v: Vec<Vector2<f64>> = [(-w, -h), (w, -h), (w, h), (-w, h)]
            .iter()
            .map(|&(x, y)| l.transform_point(&Vector2::new(0.5 * x, 0.5 * y)))
            .collect();
        self.add_polygon(&v)
    }

    /// The nearest hit of the ray from `o` along unit direction `u`: (range, wall id).
    pub fn cast(&self, o: &Vector2<f64>, u: &Vector2<f64>) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for w in &self.walls {
            let d = w.b - w.a;
            let den = u.x * d.y - u.y * d.x;
            if den.abs() < 1e-15 {
                continue;
            }
            let ao = w.a - o;
            let t = (ao.x * d.y - ao.y * d.x) / den;
            let s = (ao.x * u.y - ao.y * u.x) / den;
            if t > 1e-9 && (0.0..=1.0).contains(&s) && best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, w.id));
            }
        }
        best
    }

    /// Casts every beam of `template` (its angles and sensor location) from the robot at
    /// `x_wr`, writing exact ranges into the returned scan (`max_range` where nothing is hit
    /// within range) and the id of the wall each beam hit.
    pub fn scan(&self, x_wr: &Location, template: &Scan) -> (Scan, Vec<Option<usize>>) {
        let x_ws = x_wr.compose(&template.x_rs);
        let o = x_ws.translation();
        let mut scan = template.clone();
        let mut ids = Vec::with_capacity(template.len());
        for i in 0..template.len() {
            let th = x_ws.phi + template.angle(i);
            let u = Vector2::new(th.cos(), th.sin());
            match self.cast(&o, &u) {
                Some((r, id)) if r < template.max_range => {
                    scan.ranges[i] = r;
                    ids.push(Some(id));
                }
                _ => {
                    scan.ranges[i] = template.max_range;
                    ids.push(None);
                }
            }
        }
        (scan, ids)
    }
}
