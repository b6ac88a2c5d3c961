//! A numeric sparse Cholesky of an assembled Hessian, reusing the pattern's symbolic analysis.
//! It runs sequentially: on this project's 2-core machines faer's parallel supernodal
//! factorization was slower at the model sizes used (6.7 vs 11.9 ms at 3.4k DOFs).
use super::{HessianMatrix, HessianPattern, SupernodalCholesky};
use crate::dynamics::SolverError;

/// L Lᵀ = H̃ for one assembled matrix.
#[derive(Debug, Clone)]
pub struct Factorization {
    cholesky: SupernodalCholesky,
}

impl Factorization {
    /// Factors `matrix` (pattern `pattern`).
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when the Cholesky breaks down.
    pub fn new(pattern: &HessianPattern, matrix: &HessianMatrix) -> Result<Self, SolverError> {
        let cholesky =
            SupernodalCholesky::new(pattern.symbolic_cholesky(), matrix.as_faer(pattern))?;
        Ok(Self { cholesky })
    }

    /// Overwrites the columns of `rhs` (n × k, column-major) with H̃⁻¹ rhs.
    pub fn solve_in_place(&self, rhs: &mut [f64]) {
        self.cholesky.solve_in_place(rhs);
    }
}
