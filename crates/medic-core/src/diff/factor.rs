//! A numeric sparse Cholesky of an assembled Hessian, reusing the pattern's symbolic analysis:
//! in f64 for direct solves, or in f32 as a CG preconditioner (DESIGN.md §3 "Cost": 1.3–1.5×
//! faster to factor, solves to about 1e-6 relative, so CG reaches 1e-6 in one iteration).
//! The numeric factorization factors the elimination tree's branches in parallel
//! ([`SupernodalCholesky`]); faer's own parallel mode was slower on this project's 2-core
//! machines at the model sizes used (6.7 vs 11.9 ms at 3.4k DOFs).
use super::{HessianMatrix, HessianPattern, SupernodalCholesky};
use crate::dynamics::SolverError;

/// L Lᵀ = H̃ for one assembled matrix.
#[derive(Debug, Clone)]
pub struct Factorization {
    cholesky: Cholesky,
}

#[derive(Debug, Clone)]
enum Cholesky {
    Double(SupernodalCholesky<f64>),
    Single(SupernodalCholesky<f32>),
}

impl Factorization {
    /// Factors `matrix` (pattern `pattern`) in f64, for direct solves.
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when the Cholesky breaks down.
    pub fn new(pattern: &HessianPattern, matrix: &HessianMatrix) -> Result<Self, SolverError> {
        let cholesky =
            SupernodalCholesky::new(pattern.symbolic_cholesky(), matrix.as_faer(pattern))?;
        Ok(Self {
            cholesky: Cholesky::Double(cholesky),
        })
    }

    /// Factors `matrix` in f32 to precondition CG, or in f64 where the f32 Cholesky breaks down
    /// (a matrix too ill-conditioned for single precision).
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when the f64 Cholesky breaks down too.
    pub fn preconditioner(
        pattern: &HessianPattern,
        matrix: &HessianMatrix,
    ) -> Result<Self, SolverError> {
        match Self::single(pattern, matrix) {
            Err(SolverError::NotPositiveDefinite(_)) => Self::new(pattern, matrix),
            result => result,
        }
    }

    /// Factors `matrix` in f32 only: for a caller with a positive definite alternative to
    /// fall back on, which an f64 attempt on a matrix that is most likely indefinite (its f32
    /// Cholesky broke down) would only delay by a factorization.
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when the f32 Cholesky breaks down.
    pub fn single(pattern: &HessianPattern, matrix: &HessianMatrix) -> Result<Self, SolverError> {
        let cholesky =
            SupernodalCholesky::new(pattern.symbolic_cholesky(), matrix.as_faer(pattern))?;
        Ok(Self {
            cholesky: Cholesky::Single(cholesky),
        })
    }

    /// Whether [`Factorization::solve_in_place`] solves to f64 round-off (else to about 1e-6
    /// relative: a preconditioner).
    pub fn is_direct(&self) -> bool {
        matches!(self.cholesky, Cholesky::Double(_))
    }

    /// Overwrites the columns of `rhs` (n × k, column-major) with H̃⁻¹ rhs.
    pub fn solve_in_place(&self, rhs: &mut [f64]) {
        match &self.cholesky {
            Cholesky::Double(cholesky) => cholesky.solve_in_place(rhs),
            Cholesky::Single(cholesky) => cholesky.solve_in_place(rhs),
        }
    }
}
