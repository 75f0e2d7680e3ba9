//! Geometric entities and their self-binding matrices (Tardós 1992; Castellanos et al. 1999,
//! §2.1).
//!
//! The self-binding matrix `B_E` selects the components of a differential location that the
//! entity's symmetries leave meaningful; the perturbation vector is `p_E = B_E d_E`, and
//! `d_E = B_Eᵀ p_E`:
//!
//! ```text
//! point (corner, vertical edge seen from above)  B = [1 0 0; 0 1 0]   p = (dx, dy)
//! edge  (laser segment, projection ray)          B = [0 1 0; 0 0 1]   p = (dy, dφ)
//! robot (full location)                          B = I₃               p = (dx, dy, dφ)
//! ```

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// The kind of a geometric entity, which fixes its self-binding matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum EntityKind {
    /// A point in the plane (corner, vertical edge seen from above). Symmetric under
    /// rotation about itself: `p = (dx, dy)`.
    Point,
    /// An infinite line or a segment/ray along the entity's x axis. Symmetric under
    /// translation along x: `p = (dy, dφ)`.
    Edge,
    /// A full location (robot, sensor): no symmetry, `p = (dx, dy, dφ)`.
    Robot,
}

impl EntityKind {
    /// Degrees of freedom of the perturbation vector (rows of `B`).
    pub fn dof(self) -> usize {
        self.rows().len()
    }

    /// Which components of (x, y, φ) the binding keeps.
    pub fn rows(self) -> &'static [usize] {
        match self {
            EntityKind::Point => &[0, 1],
            EntityKind::Edge => &[1, 2],
            EntityKind::Robot => &[0, 1, 2],
        }
    }

    /// The self-binding matrix `B` (dof × 3).
    pub fn binding(self) -> DMatrix<f64> {
        selection(self.rows())
    }
}

/// A selection matrix with a 1 at `(r, rows[r])`: the rows of `I₃` listed.
pub(crate) fn selection(rows: &[usize]) -> DMatrix<f64> {
    let mut b = DMatrix::zeros(rows.len(), 3);
    for (r, &c) in rows.iter().enumerate() {
        b[(r, c)] = 1.0;
    }
    b
}
