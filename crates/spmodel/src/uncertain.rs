//! Uncertain locations `L_WE = (x̂_WE, p̂_E, C_E, B_E)` (Castellanos et al. 1999, §2.2).
//!
//! The true location is `x_WE = x̂_WE ⊕ B_Eᵀ p_E` with `p_E ~ N(p̂_E, C_E)`.
//!
//! **Centering** folds the estimate of the perturbation into the location:
//!
//! ```text
//! d̂ = B_Eᵀ p̂_E,   x̂_WE ← x̂_WE ⊕ d̂,   p̂_E ← 0,
//! C_E ← K C_E Kᵀ,  K = B_E J2⊕{⊖d̂, d̂} B_Eᵀ
//! ```
//!
//! (from `B_Eᵀ p'_E = ⊖d̂ ⊕ B_Eᵀ p_E`, linearised at `p_E = p̂_E`).
//!
//! **Change of reference** through an uncertain location (`L_WR ⊕ L_RE`, e.g. robot and a
//! feature seen from it):
//!
//! ```text
//! x̂_WE = x̂_WR ⊕ x̂_RE,   p_E' ≈ B_E J_{ER} B_Rᵀ p_R + p_E,   J_{ER} = differential_jacobian(⊖x̂_RE)
//! ```
//!
//! with the covariance propagated through `[B_E J_{ER} B_Rᵀ  I]`, cross-covariance included.

use nalgebra::{DMatrix, DVector, Matrix3};
use serde::{Deserialize, Serialize};

use crate::location::{differential_jacobian, j2_compose};
use crate::{EntityKind, Location, Result, SpError};

/// Relative tolerance for the symmetry and PSD checks of covariances.
const COV_TOL: f64 = 1e-9;

/// Checks that `c` is a finite, symmetric, positive semi-definite `n × n` matrix.
///
/// # Errors
/// [`SpError::DimensionMismatch`], [`SpError::NonFinite`], [`SpError::NotSymmetric`] or
/// [`SpError::NotPositiveSemiDefinite`].
pub fn validate_covariance(c: &DMatrix<f64>, n: usize) -> Result<()> {
    if c.nrows() != n || c.ncols() != n {
        return Err(SpError::DimensionMismatch {
            what: "covariance",
            expected: n,
            found: if c.nrows() != n { c.nrows() } else { c.ncols() },
        });
    }
    if c.iter().any(|v| !v.is_finite()) {
        return Err(SpError::NonFinite { what: "covariance" });
    }
    let scale = c.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    let mut asym = 0.0f64;
    for i in 0..n {
        for j in (i + 1)..n {
            asym = asym.max((c[(i, j)] - c[(j, i)]).abs());
        }
    }
    if asym > COV_TOL * scale {
        return Err(SpError::NotSymmetric {
            max_asymmetry: asym,
        });
    }
    if n > 0 {
        let sym = (c + c.transpose()) * 0.5;
        let eig = sym.symmetric_eigenvalues();
        let min = eig.iter().fold(f64::INFINITY, |m, v| m.min(*v));
        if min < -COV_TOL * scale {
            return Err(SpError::NotPositiveSemiDefinite {
                min_eigenvalue: min,
            });
        }
    }
    Ok(())
}

/// An uncertain location of an entity E relative to a reference W.
///
/// ```
/// use cps_spmodel::{EntityKind, Location, UncertainLocation};
/// use nalgebra::{DMatrix, DVector};
/// // A wall seen 2 m ahead, with 1 cm / 1° uncertainty across and in angle.
/// let c = DMatrix::from_diagonal(&DVector::from_vec(vec![0.01f64.powi(2), 0.0175f64.powi(2)]));
/// let wall = UncertainLocation::new(
///     Location::new(2.0, 0.0, std::f64::consts::FRAC_PI_2),
///     EntityKind::Edge,
///     DVector::zeros(2),
///     c,
/// ).unwrap();
/// assert_eq!(wall.kind, EntityKind::Edge);
/// assert_eq!(wall.cov.nrows(), 2);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UncertainLocation {
    /// Estimated location `x̂_WE`.
    pub loc: Location,
    /// Entity kind; fixes the binding `B_E`.
    pub kind: EntityKind,
    /// Estimated perturbation `p̂_E` (dof).
    pub pert: DVector<f64>,
    /// Covariance `C_E` of the perturbation (dof × dof).
    pub cov: DMatrix<f64>,
}

impl UncertainLocation {
    /// Builds and validates an uncertain location.
    ///
    /// # Errors
    /// Non-finite numbers, a perturbation or covariance of the wrong size, or a covariance
    /// that is not symmetric positive semi-definite.
    pub fn new(
        loc: Location,
        kind: EntityKind,
        pert: DVector<f64>,
        cov: DMatrix<f64>,
    ) -> Result<Self> {
        if !loc.is_finite() {
            return Err(SpError::NonFinite { what: "location" });
        }
        if pert.len() != kind.dof() {
            return Err(SpError::DimensionMismatch {
                what: "perturbation",
                expected: kind.dof(),
                found: pert.len(),
            });
        }
        if pert.iter().any(|v| !v.is_finite()) {
            return Err(SpError::NonFinite {
                what: "perturbation",
            });
        }
        validate_covariance(&cov, kind.dof())?;
        Ok(Self {
            loc,
            kind,
            pert,
            cov,
        })
    }

    /// A centred uncertain location (`p̂ = 0`) with covariance `cov`.
    ///
    /// # Errors
    /// As [`UncertainLocation::new`].
    pub fn centered(loc: Location, kind: EntityKind, cov: DMatrix<f64>) -> Result<Self> {
        Self::new(loc, kind, DVector::zeros(kind.dof()), cov)
    }

    /// A location known exactly (zero covariance).
    pub fn exact(loc: Location, kind: EntityKind) -> Self {
        let n = kind.dof();
        Self {
            loc,
            kind,
            pert: DVector::zeros(n),
            cov: DMatrix::zeros(n, n),
        }
    }

    /// The binding matrix `B_E`.
    pub fn binding(&self) -> DMatrix<f64> {
        self.kind.binding()
    }

    /// The differential location `d = Bᵀ p` of a perturbation vector.
    pub fn differential(kind: EntityKind, p: &DVector<f64>) -> Location {
        let mut v = [0.0; 3];
        for (r, &c) in kind.rows().iter().enumerate() {
            v[c] = p[r];
        }
        Location::new(v[0], v[1], v[2])
    }

    /// The location with the estimated perturbation applied: `x̂ ⊕ Bᵀ p̂`.
    pub fn estimated_location(&self) -> Location {
        self.loc.compose(&Self::differential(self.kind, &self.pert))
    }

    /// The Jacobian `K = B J2⊕{⊖d̂, d̂} Bᵀ` that maps the covariance when centering.
    pub fn centering_jacobian(kind: EntityKind, p: &DVector<f64>) -> DMatrix<f64> {
        let d = Self::differential(kind, p);
        let j = j2_compose(&d.inverse(), &d);
        let b = kind.binding();
        &b * to_dyn(&j) * b.transpose()
    }

    /// Centering: folds `p̂` into `x̂` and transforms `C` (see the module docs).
    pub fn center(&mut self) {
        let k = Self::centering_jacobian(self.kind, &self.pert);
        self.loc = self.estimated_location();
        self.cov = &k * &self.cov * k.transpose();
        symmetrize(&mut self.cov);
        self.pert.fill(0.0);
    }

    /// The same entity seen from another reference V, given the exact `x_VW`:
    /// `x̂_VE = x_VW ⊕ x̂_WE`; `p̂` and `C` are unchanged (they live in E's own frame).
    pub fn in_reference(&self, x_vw: &Location) -> UncertainLocation {
        UncertainLocation {
            loc: x_vw.compose(&self.loc),
            ..self.clone()
        }
    }

    /// Composition through an uncertain reference: `L_WE = L_WR ⊕ L_RE`, where `self` is
    /// `L_WR` and `cross` is the covariance between `p_R` (rows) and `p_E` (columns), or
    /// `None` for independent locations. Both inputs must be centred (`p̂ = 0`); the result
    /// is centred.
    ///
    /// # Errors
    /// [`SpError::DimensionMismatch`] if `cross` has the wrong size.
    pub fn compose_uncertain(
        &self,
        l_re: &UncertainLocation,
        cross: Option<&DMatrix<f64>>,
    ) -> Result<UncertainLocation> {
        let (nr, ne) = (self.kind.dof(), l_re.kind.dof());
        let j_r = Self::reference_change_jacobian(self.kind, &l_re.loc, l_re.kind);
        let mut cov = &j_r * &self.cov * j_r.transpose() + &l_re.cov;
        if let Some(x) = cross {
            if x.nrows() != nr || x.ncols() != ne {
                return Err(SpError::DimensionMismatch {
                    what: "cross-covariance",
                    expected: nr * ne,
                    found: x.nrows() * x.ncols(),
                });
            }
            let t = &j_r * x;
            cov += &t + t.transpose();
        }
        symmetrize(&mut cov);
        Ok(UncertainLocation {
            loc: self.loc.compose(&l_re.loc),
            kind: l_re.kind,
            pert: DVector::zeros(ne),
            cov,
        })
    }

    /// Jacobian of `p_E'` (E's perturbation relative to W) with respect to the reference's
    /// perturbation `p_R`, for `x_WE = x̂_WR ⊕ B_Rᵀp_R ⊕ x̂_RE ⊕ B_Eᵀp_E`:
    /// `B_E J_{ER} B_Rᵀ` with `J_{ER} = differential_jacobian(⊖x̂_RE)`; with respect to
    /// `p_E` it is the identity.
    pub fn reference_change_jacobian(
        ref_kind: EntityKind,
        x_re: &Location,
        kind: EntityKind,
    ) -> DMatrix<f64> {
        let j = differential_jacobian(&x_re.inverse());
        kind.binding() * to_dyn(&j) * ref_kind.binding().transpose()
    }

    /// The relative uncertain location `L_EG` of two entities given their uncertain
    /// locations in a common reference W and the cross-covariance `C_EG` (rows `p_E`,
    /// columns `p_G`; `None` if independent). Both must be centred.
    ///
    /// The result is a full location (kind [`EntityKind::Robot`]) with
    /// `x̂_EG = ⊖x̂_WE ⊕ x̂_WG` and `d_EG ≈ −J_{GE} B_Eᵀ p_E + B_Gᵀ p_G`, where
    /// `J_{GE} = differential_jacobian(⊖x̂_EG)`.
    ///
    /// # Errors
    /// [`SpError::DimensionMismatch`] if `cross` has the wrong size.
    pub fn relative_to(
        &self,
        other: &UncertainLocation,
        cross: Option<&DMatrix<f64>>,
    ) -> Result<UncertainLocation> {
        let x_eg = self.loc.relative(&other.loc);
        let j_e = -(to_dyn(&differential_jacobian(&x_eg.inverse())) * self.binding().transpose());
        let j_g = other.binding().transpose();
        let mut cov = &j_e * &self.cov * j_e.transpose() + &j_g * &other.cov * j_g.transpose();
        if let Some(x) = cross {
            if x.nrows() != self.kind.dof() || x.ncols() != other.kind.dof() {
                return Err(SpError::DimensionMismatch {
                    what: "cross-covariance",
                    expected: self.kind.dof() * other.kind.dof(),
                    found: x.nrows() * x.ncols(),
                });
            }
            let t = &j_e * x * j_g.transpose();
            cov += &t + t.transpose();
        }
        symmetrize(&mut cov);
        Ok(UncertainLocation {
            loc: x_eg,
            kind: EntityKind::Robot,
            pert: DVector::zeros(3),
            cov,
        })
    }

    /// The 3 × 3 covariance of the full differential location `d = Bᵀ p` (rank-deficient
    /// for points and edges).
    pub fn full_covariance(&self) -> Matrix3<f64> {
        let b = self.binding();
        let c = b.transpose() * &self.cov * b;
        Matrix3::from_fn(|i, j| c[(i, j)])
    }
}

/// Converts a fixed 3 × 3 matrix to a dynamic one.
pub(crate) fn to_dyn(m: &Matrix3<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(3, 3, |i, j| m[(i, j)])
}

/// Replaces `m` by `(m + mᵀ)/2`.
pub fn symmetrize(m: &mut DMatrix<f64>) {
    let n = m.nrows().min(m.ncols());
    for i in 0..n {
        for j in (i + 1)..n {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}
