//! Errors of the tissue model and its solvers.

/// Why a simulation call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolverError {
    /// A material or solver parameter is out of range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// A state, end-effector position or index argument is malformed (shape, NaN, range).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// A Hessian that should be positive definite is not (its Cholesky failed).
    #[error("not positive definite: {0}")]
    NotPositiveDefinite(String),
    /// `strict` solve hit the iteration cap before the residual reached the tolerance.
    #[error(
        "solver did not converge: residual {residual:.3e} > tolerance {tolerance:.1e} after \
         {iterations} iterations"
    )]
    NotConverged {
        /// Iterations run.
        iterations: usize,
        /// Final dimensionless residual.
        residual: f64,
        /// Requested tolerance.
        tolerance: f64,
    },
}
