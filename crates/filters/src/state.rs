//! Gaussian (moment) and information (canonical) states, with conversions.
//!
//! ```text
//! Gaussian:     x ~ N(x̂, P)
//! information:  Y = P⁻¹,  y = P⁻¹ x̂        (Y x̂ = y)
//! ```
//!
//! The conversions factorise with a Cholesky decomposition (nalgebra) and never form an
//! inverse by Gauss–Jordan; a matrix that is not positive definite is an error.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{FilterError, Result, check_cov, check_dim, check_finite};

/// A Gaussian state `x ~ N(mean, cov)`.
///
/// ```
/// use cps_filters::GaussianState;
/// use nalgebra::{DMatrix, DVector};
/// let g = GaussianState::new(DVector::from_vec(vec![1.0, 2.0]), DMatrix::identity(2, 2) * 4.0).unwrap();
/// let i = g.to_information().unwrap();
/// assert!((i.info_matrix[(0, 0)] - 0.25).abs() < 1e-15);
/// let back = i.to_gaussian().unwrap();
/// assert!((back.mean - g.mean).norm() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaussianState {
    /// Mean `x̂` (n).
    pub mean: DVector<f64>,
    /// Covariance `P` (n × n), symmetric positive semi-definite.
    pub cov: DMatrix<f64>,
}

/// An information state: information matrix `Y = P⁻¹` and information vector `y = P⁻¹ x̂`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InformationState {
    /// Information matrix `Y` (n × n), symmetric positive semi-definite.
    pub info_matrix: DMatrix<f64>,
    /// Information vector `y` (n).
    pub info_vector: DVector<f64>,
}

impl GaussianState {
    /// A validated Gaussian state.
    ///
    /// # Errors
    /// Non-finite mean, wrong sizes, or a covariance that is not symmetric PSD.
    pub fn new(mean: DVector<f64>, cov: DMatrix<f64>) -> Result<Self> {
        check_finite(mean.iter(), "state mean")?;
        check_cov(&cov, mean.len(), "state covariance")?;
        Ok(Self { mean, cov })
    }

    /// Dimension n of the state.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// The information form `Y = P⁻¹`, `y = P⁻¹ x̂` (Cholesky of P).
    ///
    /// # Errors
    /// [`FilterError::NotPositiveDefinite`] if P is singular.
    pub fn to_information(&self) -> Result<InformationState> {
        let chol = self
            .cov
            .clone()
            .cholesky()
            .ok_or(FilterError::NotPositiveDefinite {
                what: "state covariance",
            })?;
        let mut y_mat = chol.inverse();
        crate::linalg::symmetrize(&mut y_mat);
        let y_vec = chol.solve(&self.mean);
        Ok(InformationState {
            info_matrix: y_mat,
            info_vector: y_vec,
        })
    }

    /// The normalised estimation error squared `ε = (x − x̂)ᵀ P⁻¹ (x − x̂)` of a true value
    /// (Bar-Shalom, Li, Kirubarajan 2001, §5.4).
    ///
    /// # Errors
    /// Dimension mismatch, or a singular covariance.
    pub fn nees(&self, truth: &DVector<f64>) -> Result<f64> {
        check_dim(truth.len(), self.dim(), "true state")?;
        nees(&(truth - &self.mean), &self.cov)
    }
}

impl InformationState {
    /// A validated information state.
    ///
    /// # Errors
    /// Non-finite values, wrong sizes, or an information matrix that is not symmetric PSD.
    pub fn new(info_matrix: DMatrix<f64>, info_vector: DVector<f64>) -> Result<Self> {
        check_finite(info_vector.iter(), "information vector")?;
        check_cov(&info_matrix, info_vector.len(), "information matrix")?;
        Ok(Self {
            info_matrix,
            info_vector,
        })
    }

    /// No information at all about an `n`-dimensional state (`Y = 0`, `y = 0`).
    pub fn zero(n: usize) -> Self {
        Self {
            info_matrix: DMatrix::zeros(n, n),
            info_vector: DVector::zeros(n),
        }
    }

    /// Dimension n of the state.
    pub fn dim(&self) -> usize {
        self.info_vector.len()
    }

    /// The mean `x̂ = Y⁻¹ y`, solved with the Cholesky factor of Y.
    ///
    /// # Errors
    /// [`FilterError::NotPositiveDefinite`] if Y is singular (the state is not observable).
    pub fn mean(&self) -> Result<DVector<f64>> {
        let chol = self
            .info_matrix
            .clone()
            .cholesky()
            .ok_or(FilterError::NotPositiveDefinite {
                what: "information matrix",
            })?;
        Ok(chol.solve(&self.info_vector))
    }

    /// The moment form `P = Y⁻¹`, `x̂ = Y⁻¹ y`.
    ///
    /// # Errors
    /// [`FilterError::NotPositiveDefinite`] if Y is singular.
    pub fn to_gaussian(&self) -> Result<GaussianState> {
        let chol = self
            .info_matrix
            .clone()
            .cholesky()
            .ok_or(FilterError::NotPositiveDefinite {
                what: "information matrix",
            })?;
        let mut cov = chol.inverse();
        crate::linalg::symmetrize(&mut cov);
        let mean = chol.solve(&self.info_vector);
        Ok(GaussianState { mean, cov })
    }
}

/// NEES `eᵀ P⁻¹ e` of an error vector with covariance `P` (Cholesky solve).
///
/// # Errors
/// Dimension mismatch, non-finite input, or `P` not positive definite.
pub fn nees(error: &DVector<f64>, cov: &DMatrix<f64>) -> Result<f64> {
    check_dim(cov.nrows(), error.len(), "NEES covariance rows")?;
    check_dim(cov.ncols(), error.len(), "NEES covariance columns")?;
    check_finite(error.iter(), "NEES error")?;
    let chol = cov
        .clone()
        .cholesky()
        .ok_or(FilterError::NotPositiveDefinite {
            what: "NEES covariance",
        })?;
    Ok(error.dot(&chol.solve(error)))
}
