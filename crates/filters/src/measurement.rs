//! Implicit measurement equations `f(x, y) = 0` and their linearisation (Castellanos,
//! Montiel, Neira, Tardós 1999, §3; the CPS paper, §3, eq. for `f_k`).
//!
//! Linearised at the estimate `(x̂, ŷ)`:
//!
//! ```text
//! f(x, y) ≈ f̂ + H (x − x̂) + G (y − ŷ),   H = ∂f/∂x,  G = ∂f/∂y,  y ~ N(ŷ, C_y)
//! ```
//!
//! which is the linear measurement `0 = f̂ + H (x − x̂) + v` with noise `v ~ N(0, G C_y Gᵀ)`:
//! innovation `ν = −f̂`, measurement matrix `H`, noise `R = G C_y Gᵀ`. An explicit linear
//! measurement `z = H x + w`, `w ~ N(0, R)` is the special case `f = H x − z`, `G = −I`.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{Result, check_cov, check_dim, check_finite};

/// One linearised implicit measurement (a pairing): `f̂`, `H`, `G` and the covariance `C_y`
/// of the observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImplicitMeasurement {
    /// The constraint value `f̂ = f(x̂, ŷ)` (m).
    pub f: DVector<f64>,
    /// `H = ∂f/∂x` at the linearisation point (m × n).
    pub h: DMatrix<f64>,
    /// `G = ∂f/∂y` (m × q).
    pub g: DMatrix<f64>,
    /// Covariance `C_y` of the observation (q × q), symmetric PSD.
    pub c_y: DMatrix<f64>,
}

impl ImplicitMeasurement {
    /// A validated measurement.
    ///
    /// # Errors
    /// Non-finite values, inconsistent sizes, or `C_y` not symmetric PSD.
    pub fn new(
        f: DVector<f64>,
        h: DMatrix<f64>,
        g: DMatrix<f64>,
        c_y: DMatrix<f64>,
    ) -> Result<Self> {
        let m = Self { f, h, g, c_y };
        m.validate(None)?;
        Ok(m)
    }

    /// The explicit linear measurement `z = H x + w`, `w ~ N(0, R)`, written implicitly
    /// (`f = H x − z`, `G = −I`, `C_y = R`) and linearised at `x̂`.
    ///
    /// # Errors
    /// As [`ImplicitMeasurement::new`].
    pub fn from_linear(
        z: &DVector<f64>,
        h: &DMatrix<f64>,
        r: &DMatrix<f64>,
        x_hat: &DVector<f64>,
    ) -> Result<Self> {
        check_dim(h.ncols(), x_hat.len(), "measurement matrix columns")?;
        check_dim(h.nrows(), z.len(), "measurement matrix rows")?;
        let f = h * x_hat - z;
        let m = z.len();
        Self::new(f, h.clone(), -DMatrix::identity(m, m), r.clone())
    }

    /// Dimension m of the constraint.
    pub fn dim(&self) -> usize {
        self.f.len()
    }

    /// The equivalent measurement noise `R = G C_y Gᵀ` (m × m).
    pub fn noise(&self) -> DMatrix<f64> {
        let mut r = &self.g * &self.c_y * self.g.transpose();
        crate::linalg::symmetrize(&mut r);
        r
    }

    /// Checks sizes and values; `n` is the state dimension if known.
    pub(crate) fn validate(&self, n: Option<usize>) -> Result<()> {
        let m = self.f.len();
        check_finite(self.f.iter(), "constraint value f")?;
        check_finite(self.h.iter(), "Jacobian H")?;
        check_finite(self.g.iter(), "Jacobian G")?;
        check_dim(self.h.nrows(), m, "rows of H")?;
        check_dim(self.g.nrows(), m, "rows of G")?;
        if let Some(n) = n {
            check_dim(self.h.ncols(), n, "columns of H")?;
        }
        check_cov(&self.c_y, self.g.ncols(), "observation covariance")
    }
}

/// A measurement model that can be linearised at any state: what the iterated filters
/// re-linearise each iteration.
///
/// Closures `Fn(&DVector<f64>) -> Result<Vec<ImplicitMeasurement>>` implement it.
pub trait ImplicitModel {
    /// The linearised measurements at state `x` (with `H` taken with respect to `x`).
    ///
    /// # Errors
    /// Whatever the model reports (e.g. a degenerate geometry).
    fn linearize(&self, x: &DVector<f64>) -> Result<Vec<ImplicitMeasurement>>;
}

impl<F> ImplicitModel for F
where
    F: Fn(&DVector<f64>) -> Result<Vec<ImplicitMeasurement>>,
{
    fn linearize(&self, x: &DVector<f64>) -> Result<Vec<ImplicitMeasurement>> {
        self(x)
    }
}

/// A batch of measurements stacked into one: `f̂` (M), `H` (M × n) and the block-diagonal
/// noise `R` (M × M), `M = Σ mᵢ`.
pub(crate) fn stack(
    meas: &[ImplicitMeasurement],
    n: usize,
) -> Result<(DVector<f64>, DMatrix<f64>, DMatrix<f64>)> {
    let total: usize = meas.iter().map(ImplicitMeasurement::dim).sum();
    let mut f = DVector::zeros(total);
    let mut h = DMatrix::zeros(total, n);
    let mut r = DMatrix::zeros(total, total);
    let mut row = 0;
    for m in meas {
        m.validate(Some(n))?;
        let d = m.dim();
        f.rows_mut(row, d).copy_from(&m.f);
        h.rows_mut(row, d).copy_from(&m.h);
        r.view_mut((row, row), (d, d)).copy_from(&m.noise());
        row += d;
    }
    Ok((f, h, r))
}
