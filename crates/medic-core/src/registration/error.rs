//! Errors of the registration inputs.

/// Why an observation was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegistrationError {
    /// A weight, distance or iteration setting is out of range.
    #[error("invalid registration parameter: {0}")]
    InvalidParameter(String),
    /// The visibility mask does not fit the mesh.
    #[error("invalid visibility mask: {0}")]
    InvalidMask(String),
}
