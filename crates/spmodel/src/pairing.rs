//! Pairing constraints between a local entity E and a map entity G (Castellanos et al. 1999,
//! §3; DESIGN.md, appendix).
//!
//! A pairing states that the relative location `x_EG = ⊖x_WE ⊕ x_WG` is zero in the
//! components that both symmetries share, `f = B_EG x_EG = 0`:
//!
//! | E     | G     | constraint rows of `x_EG` | meaning                      |
//! |-------|-------|---------------------------|------------------------------|
//! | edge  | edge  | y, φ                      | collinear lines              |
//! | edge  | point | y                         | point on the line / ray      |
//! | point | point | x, y                      | same point                   |
//! | robot | any   | rows of `B_G`             | G at the robot's origin      |
//! | any   | robot | rows of `B_E`             | E at G's origin              |
//!
//! When E is observed from the robot R (`x_WE = x_WR ⊕ x_RE`), with all perturbations at
//! zero, `f ≈ f̂ + H_R p_R + H_G p_G + G_E p_E` with `f̂ = B_EG x̂_EG` and
//!
//! ```text
//! H_G = B_EG J2⊕{x̂_EG, 0} B_Gᵀ
//! G_E = −B_EG J1⊕{0, x̂_EG} B_Eᵀ
//! H_R = −B_EG J2⊕{⊖x̂_RE, x̂_RG} J1⊕{0, x̂_RG} B_Rᵀ,   x̂_RG = ⊖x̂_WR ⊕ x̂_WG
//! ```
//!
//! from `x_EG = ⊖d_E ⊕ ⊖x̂_RE ⊕ ⊖d_R ⊕ x̂_RG ⊕ d_G`. A ray–point pairing also requires the
//! point in front of the ray's origin (`x > 0` in E's frame): see [`Pairing::in_front`].

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::entity::selection;
use crate::location::{j1_compose, j2_compose};
use crate::uncertain::to_dyn;
use crate::{EntityKind, Location, Result, SpError};

/// The rows of `x_EG` constrained by a pairing of `e` with `g`.
///
/// # Errors
/// [`SpError::UnsupportedPairing`] for (point, edge): pair the edge with the point instead.
pub fn pairing_rows(e: EntityKind, g: EntityKind) -> Result<&'static [usize]> {
    use EntityKind::*;
    Ok(match (e, g) {
        (Edge, Edge) => &[1, 2],
        (Edge, Point) => &[1],
        (Point, Point) => &[0, 1],
        (Robot, k) => k.rows(),
        (k, Robot) => k.rows(),
        (Point, Edge) => return Err(SpError::UnsupportedPairing { e, g }),
    })
}

/// The pairing binding matrix `B_EG`.
///
/// # Errors
/// As [`pairing_rows`].
pub fn pairing_binding(e: EntityKind, g: EntityKind) -> Result<DMatrix<f64>> {
    Ok(selection(pairing_rows(e, g)?))
}

/// A linearised pairing: the constraint value and its Jacobians with respect to the
/// perturbations of the robot, of the map entity and of the local entity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pairing {
    /// Kind of the local (observed) entity E.
    pub e_kind: EntityKind,
    /// Kind of the map entity G.
    pub g_kind: EntityKind,
    /// The relative location `x̂_EG`.
    pub x_eg: Location,
    /// The constraint value `f̂ = B_EG x̂_EG` (dimension m).
    pub f: DVector<f64>,
    /// `∂f/∂p_R` (m × 3); zero when E is not observed from a robot.
    pub h_r: DMatrix<f64>,
    /// `∂f/∂p_G` (m × `dof_G`).
    pub h_g: DMatrix<f64>,
    /// `∂f/∂p_E` (m × `dof_E`).
    pub g_e: DMatrix<f64>,
}

impl Pairing {
    /// Pairing of E, observed from the robot at `x_wr` as `x_re`, with the map entity G at
    /// `x_wg`. All perturbations are taken at zero (centred entities).
    ///
    /// # Errors
    /// [`SpError::UnsupportedPairing`] or [`SpError::NonFinite`].
    pub fn observed(
        x_wr: &Location,
        e_kind: EntityKind,
        x_re: &Location,
        g_kind: EntityKind,
        x_wg: &Location,
    ) -> Result<Pairing> {
        if !(x_wr.is_finite() && x_re.is_finite() && x_wg.is_finite()) {
            return Err(SpError::NonFinite {
                what: "pairing locations",
            });
        }
        let b_eg = pairing_binding(e_kind, g_kind)?;
        let x_rg = x_wr.relative(x_wg);
        let x_er = x_re.inverse();
        let x_eg = x_er.compose(&x_rg);
        let f = &b_eg * x_eg.to_vector();
        let f = DVector::from_iterator(f.len(), f.iter().copied());
        let f = normalize_rows(f, pairing_rows(e_kind, g_kind)?);
        let h_g = &b_eg
            * to_dyn(&j2_compose(&x_eg, &Location::identity()))
            * g_kind.binding().transpose();
        let g_e = -(&b_eg
            * to_dyn(&j1_compose(&Location::identity(), &x_eg))
            * e_kind.binding().transpose());
        let h_r = -(&b_eg
            * to_dyn(&j2_compose(&x_er, &x_rg))
            * to_dyn(&j1_compose(&Location::identity(), &x_rg)));
        Ok(Pairing {
            e_kind,
            g_kind,
            x_eg,
            f,
            h_r,
            h_g,
            g_e,
        })
    }

    /// Pairing of two entities whose locations are both given in the same reference W
    /// (no robot in between): `x_EG = ⊖x_WE ⊕ x_WG`; `h_r` is zero.
    ///
    /// # Errors
    /// As [`Pairing::observed`].
    pub fn direct(
        e_kind: EntityKind,
        x_we: &Location,
        g_kind: EntityKind,
        x_wg: &Location,
    ) -> Result<Pairing> {
        let mut p = Pairing::observed(&Location::identity(), e_kind, x_we, g_kind, x_wg)?;
        p.h_r.fill(0.0);
        Ok(p)
    }

    /// Dimension m of the constraint.
    pub fn dim(&self) -> usize {
        self.f.len()
    }

    /// True if G lies in front of E's origin along E's x axis (`x_EG > 0`), which a
    /// ray–point pairing requires.
    pub fn in_front(&self) -> bool {
        self.x_eg.x > 0.0
    }

    /// The Mahalanobis distance `D² = fᵀ S⁻¹ f` for the innovation covariance
    /// `S = H_R C_R H_Rᵀ + H_G C_G H_Gᵀ + G_E C_E G_Eᵀ` of independent entities (the
    /// cross-covariance of R and G, if any, is the caller's: see cps-association).
    ///
    /// # Errors
    /// [`SpError::Singular`] if S is not positive definite, or a dimension mismatch.
    pub fn mahalanobis_independent(
        &self,
        c_r: Option<&DMatrix<f64>>,
        c_g: &DMatrix<f64>,
        c_e: &DMatrix<f64>,
    ) -> Result<f64> {
        let check = |m: &DMatrix<f64>, n: usize, what: &'static str| {
            if m.nrows() != n || m.ncols() != n {
                Err(SpError::DimensionMismatch {
                    what,
                    expected: n,
                    found: m.nrows(),
                })
            } else {
                Ok(())
            }
        };
        check(c_g, self.h_g.ncols(), "map covariance")?;
        check(c_e, self.g_e.ncols(), "observation covariance")?;
        let mut s = &self.h_g * c_g * self.h_g.transpose() + &self.g_e * c_e * self.g_e.transpose();
        if let Some(c_r) = c_r {
            check(c_r, 3, "robot covariance")?;
            s += &self.h_r * c_r * self.h_r.transpose();
        }
        let chol = s.cholesky().ok_or(SpError::Singular {
            what: "innovation covariance",
        })?;
        Ok(self.f.dot(&chol.solve(&self.f)))
    }
}

/// Normalises the angle rows (index 2 of `x_EG`) of a constraint vector.
fn normalize_rows(mut f: DVector<f64>, rows: &[usize]) -> DVector<f64> {
    for (r, &c) in rows.iter().enumerate() {
        if c == 2 {
            f[r] = crate::normalize_angle(f[r]);
        }
    }
    f
}
