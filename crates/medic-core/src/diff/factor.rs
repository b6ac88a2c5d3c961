//! A numeric sparse Cholesky of an assembled Hessian, reusing the pattern's symbolic analysis.
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::Llt;
use faer::{MatMut, Side};

use super::{HessianMatrix, HessianPattern};
use crate::dynamics::SolverError;

/// L Lᵀ = H̃ for one assembled matrix.
#[derive(Debug, Clone)]
pub struct Factorization {
    llt: Llt<usize, f64>,
}

impl Factorization {
    /// Factors `matrix` (pattern `pattern`).
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when the Cholesky breaks down.
    pub fn new(pattern: &HessianPattern, matrix: &HessianMatrix) -> Result<Self, SolverError> {
        let llt = Llt::try_new_with_symbolic(
            pattern.symbolic_llt().clone(),
            matrix.as_faer(pattern),
            Side::Lower,
        )
        .map_err(|e| SolverError::NotPositiveDefinite(format!("sparse Cholesky failed: {e}")))?;
        Ok(Self { llt })
    }

    /// Overwrites the columns of `rhs` (n × k, column-major) with H̃⁻¹ rhs.
    pub fn solve_in_place(&self, rhs: &mut [f64], n: usize) {
        let k = rhs.len() / n;
        let view = MatMut::from_column_major_slice_mut(rhs, n, k);
        self.llt.solve_in_place(view);
    }
}
