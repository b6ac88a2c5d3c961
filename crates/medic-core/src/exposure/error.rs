//! Errors of the exposure module: a bad dissection target, bad objective parameters, or a state
//! that does not fit the mesh. A ring that misses the surface is not an error (the pair is
//! masked with its reason, [`super::RingMiss`]).

/// Why a dissection target, an exposure objective or an evaluation was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExposureError {
    /// The two end points of the target (after snapping to the surface) coincide.
    #[error(
        "dissection end points coincide: |q2 - q1| = {length:.3e} m after snapping to the \
         surface (minimum {minimum:.0e} m)"
    )]
    CoincidentTarget {
        /// Distance (m) between the snapped end points.
        length: f64,
        /// The smallest accepted length (m).
        minimum: f64,
    },
    /// An end point is farther from the tissue surface than the accepted snapping distance.
    #[error(
        "dissection end point q{end} is {distance:.3e} m from the tissue surface (at most \
         {max_distance:.3e} m accepted): the target is off the mesh"
    )]
    OffSurface {
        /// Which end point: 1 or 2.
        end: usize,
        /// Its distance (m) to the closest surface point.
        distance: f64,
        /// The accepted maximum (m).
        max_distance: f64,
    },
    /// An end point is NaN or infinite.
    #[error("dissection end point q{end} has a non-finite coordinate")]
    NonFiniteTarget {
        /// Which end point: 1 or 2.
        end: usize,
    },
    /// An objective parameter is out of range (radii, ks, wedge angles, γ, snapping distance).
    #[error("invalid exposure parameter: {0}")]
    InvalidParameter(String),
    /// A state x has the wrong number of vertices or a non-finite coordinate.
    #[error("invalid state: {0}")]
    InvalidState(String),
}
