//! The crate-wide error: one variant per module's own `thiserror` enum, so a binding can map
//! every core failure to its exception in one place.
use crate::aps::ApsError;
use crate::control::ControlError;
use crate::dynamics::SolverError;
use crate::exposure::ExposureError;
use crate::mesh::MeshError;
use crate::raycast::RaycastError;
use crate::registration::RegistrationError;

/// Any failure of the core, tagged by the module that raised it.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// Invalid mesh input or generator arguments.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// Invalid solver input, parameters, or a strict solve that did not converge.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// Invalid dissection target, exposure parameters or state.
    #[error(transparent)]
    Exposure(#[from] ExposureError),
    /// Invalid camera, pose, state, mask or renderer settings for ray casting.
    #[error(transparent)]
    Raycast(#[from] RaycastError),
    /// Invalid APS parameters or inputs, or no admissible assistance position.
    #[error(transparent)]
    Aps(#[from] ApsError),
    /// Invalid registration observation or settings.
    #[error(transparent)]
    Registration(#[from] RegistrationError),
    /// Invalid control parameters or inputs.
    #[error(transparent)]
    Control(#[from] ControlError),
}
