//! Errors of the camera, the ray-casting scene and the simulated endoscope renderer.

/// Why a camera, a scene update, a query or a renderer setting was rejected. A camera that sees
/// nothing is not an error: its queries return empty results.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RaycastError {
    /// Intrinsics or image size that do not describe an OpenCV pinhole camera.
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
    /// A pose (`world_from_camera`, look-at arguments) that is not a finite rigid transform.
    #[error("invalid pose: {0}")]
    InvalidPose(String),
    /// A deformed state `x` of the wrong length or with non-finite coordinates.
    #[error("invalid state: {0}")]
    InvalidState(String),
    /// A segmentation mask whose size does not match the camera image.
    #[error("invalid mask: {0}")]
    InvalidMask(String),
    /// Any other malformed argument: stride, pixel, texture, shading, noise or occluder settings.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}
