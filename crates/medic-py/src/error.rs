//! The one mapping from core errors to Python exceptions, and the wrapper that runs core calls
//! without the GIL and turns a Rust panic into `MedicError` instead of a crash.
use std::panic::{catch_unwind, AssertUnwindSafe};

use medic_core::aps::ApsError;
use medic_core::dynamics::SolverError;
use medic_core::exposure::ExposureError;
use medic_core::raycast::RaycastError;
use medic_core::CoreError;
use pyo3::prelude::*;

use crate::exceptions::{GEOMETRY_ERROR, MEDIC_ERROR, MESH_ERROR, PARAMETER_ERROR, SOLVER_ERROR};

/// The exception for a core error.
pub fn to_py(error: impl Into<CoreError>) -> PyErr {
    let error = error.into();
    let message = error.to_string();
    match error {
        CoreError::Mesh(_) => MESH_ERROR.err(message),
        CoreError::Solver(SolverError::InvalidParameter(_) | SolverError::InvalidInput(_)) => {
            PARAMETER_ERROR.err(message)
        }
        CoreError::Solver(
            SolverError::NotConverged { .. } | SolverError::NotPositiveDefinite(_),
        ) => SOLVER_ERROR.err(message),
        CoreError::Exposure(
            ExposureError::CoincidentTarget { .. }
            | ExposureError::OffSurface { .. }
            | ExposureError::NonFiniteTarget { .. },
        ) => GEOMETRY_ERROR.err(message),
        CoreError::Exposure(
            ExposureError::InvalidParameter(_) | ExposureError::InvalidState(_),
        ) => PARAMETER_ERROR.err(message),
        CoreError::Raycast(
            RaycastError::InvalidCamera(_)
            | RaycastError::InvalidPose(_)
            | RaycastError::InvalidState(_)
            | RaycastError::InvalidMask(_)
            | RaycastError::InvalidArgument(_),
        ) => GEOMETRY_ERROR.err(message),
        CoreError::Aps(ApsError::InvalidParameter(_) | ApsError::InvalidInput(_)) => {
            PARAMETER_ERROR.err(message)
        }
        CoreError::Aps(ApsError::NoCandidate(_)) => GEOMETRY_ERROR.err(message),
        CoreError::Aps(ApsError::Solver(inner)) => to_py(inner),
        CoreError::Registration(_) | CoreError::Control(_) => PARAMETER_ERROR.err(message),
        CoreError::Aps(ApsError::Exposure(inner)) => to_py(inner),
    }
}

/// Runs `f` with the GIL released; a core error or a panic becomes a Python exception.
pub fn detached<T, E, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    T: Send,
    E: Into<CoreError> + Send,
    F: FnOnce() -> Result<T, E> + Send,
{
    match py.detach(|| catch_unwind(AssertUnwindSafe(f))) {
        Ok(result) => result.map_err(to_py),
        Err(panic) => {
            let detail = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(MEDIC_ERROR.err(format!("internal error in medic core: {detail}")))
        }
    }
}
