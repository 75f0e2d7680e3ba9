//! `map.json`: the a priori map — vertical edges (points with measured uncertainty) and walls.

use cps_spmodel::{Segment, UncertainLocation, point_entity};
use nalgebra::{DMatrix, Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// Kind of a vertical edge of the map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EdgeKind {
    /// A concave corner (two walls meeting, seen from inside the room).
    ConcaveCorner,
    /// A convex corner (a wall's end jutting into free space).
    ConvexCorner,
    /// A door frame (the jamb's edge; doors sit in a recess).
    DoorFrame,
    /// A landmark that is not part of a wall (e.g. an MRCLAM barcoded cylinder).
    Landmark,
}

impl EdgeKind {
    /// Concave or convex corner.
    pub fn is_corner(self) -> bool {
        matches!(self, EdgeKind::ConcaveCorner | EdgeKind::ConvexCorner)
    }
}

/// A vertical edge of the map, a point of the floor plan, as measured (e.g. by theodolite).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerticalEdge {
    /// Identifier, unique in the map (landmark measurements refer to it).
    pub id: u32,
    /// Kind of edge.
    pub kind: EdgeKind,
    /// Measured position (x, y) in the world frame W (m).
    pub position: [f64; 2],
    /// Covariance of the measured position in W (m², symmetric positive semi-definite).
    pub covariance: [[f64; 2]; 2],
    /// The true position when known and different from `position` (a simulation knows it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_position: Option<[f64; 2]>,
    /// Barcode number of an MRCLAM landmark.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub barcode: Option<u32>,
}

impl VerticalEdge {
    /// The measured position as a vector (m).
    pub fn point(&self) -> Vector2<f64> {
        Vector2::new(self.position[0], self.position[1])
    }

    /// The covariance as a matrix (m²).
    pub fn cov(&self) -> Matrix2<f64> {
        let c = &self.covariance;
        Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1])
    }

    /// The edge as an SPmodel point entity relative to W.
    ///
    /// # Errors
    /// Non-finite values or a covariance that is not PSD.
    pub fn entity(&self) -> cps_spmodel::Result<UncertainLocation> {
        point_entity(self.point(), self.cov())
    }
}

/// A wall of the map: a segment of the floor plan between two endpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// Identifier, unique among the walls.
    pub id: u32,
    /// First endpoint (x, y) in W (m).
    pub start: [f64; 2],
    /// Second endpoint (x, y) in W (m).
    pub end: [f64; 2],
    /// Covariance of the wall's (dy, dφ) in its own frame (m², m·rad, rad²), i.e. of the
    /// SPmodel edge entity at the midpoint; zero when the wall is known exactly.
    #[serde(default)]
    pub covariance: [[f64; 2]; 2],
}

impl Wall {
    /// The wall as an SPmodel segment (reference at the midpoint, extent ±L/2).
    ///
    /// # Errors
    /// Coincident endpoints, non-finite values, a bad covariance.
    pub fn segment(&self) -> cps_spmodel::Result<Segment> {
        let c = &self.covariance;
        Segment::from_endpoints(
            Vector2::new(self.start[0], self.start[1]),
            Vector2::new(self.end[0], self.end[1]),
            DMatrix::from_row_slice(2, 2, &[c[0][0], c[0][1], c[1][0], c[1][1]]),
        )
    }

    /// Length (m).
    pub fn length(&self) -> f64 {
        (self.end[0] - self.start[0]).hypot(self.end[1] - self.start[1])
    }
}

/// The a priori map (`map.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Map {
    /// Vertical edges: corners, door frames, landmarks.
    #[serde(default)]
    pub vertical_edges: Vec<VerticalEdge>,
    /// Walls.
    #[serde(default)]
    pub walls: Vec<Wall>,
}

impl Map {
    /// The vertical edge with identifier `id`.
    pub fn edge(&self, id: u32) -> Option<&VerticalEdge> {
        self.vertical_edges.iter().find(|e| e.id == id)
    }

    /// Whether the map is empty (a log without an a priori map).
    pub fn is_empty(&self) -> bool {
        self.vertical_edges.is_empty() && self.walls.is_empty()
    }
}
