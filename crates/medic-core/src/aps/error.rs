//! Errors of APS: bad parameters or inputs, no admissible candidate, or a failure of the shared
//! factorization (H₀ not positive definite) or of the objective.
use crate::dynamics::SolverError;
use crate::exposure::ExposureError;

/// Why an assistance position could not be selected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ApsError {
    /// l_min or α out of range.
    #[error("invalid APS parameter: {0}")]
    InvalidParameter(String),
    /// A visibility mask of the wrong length, an objective on another mesh, or an objective
    /// with no valid wedge value at the state (nothing to score with).
    #[error("invalid APS input: {0}")]
    InvalidInput(String),
    /// Every face was excluded; the message counts the reasons.
    #[error("no admissible assistance position: {0}")]
    NoCandidate(String),
    /// H₀ could not be factored, or a malformed state.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// The objective could not be evaluated at the state.
    #[error(transparent)]
    Exposure(#[from] ExposureError),
}
