//! Exposure of the dissection site (DESIGN.md §4 "Dissection target", "Feature points",
//! "Observation"; paper §IV-A, Eq. 2, 5–10): the target D = (q₁, q₂) as material points, the
//! ring–surface intersection that fixes the feature points v, w of every (k, r), the
//! observation O(x) = [Θᵉ, Θˢ, Λᵛ, Λʷ] with its validity, the error 𝓔 = o* − O, and the
//! analytic sparse J_O = ∂O/∂x with the group averages used by APS.
mod error;
mod jacobian;
mod material_point;
mod objective;
mod observation;
mod params;
mod ring;
mod target;

pub use error::ExposureError;
pub use jacobian::{AverageJacobian, SparseJacobian, SparseRow};
pub use material_point::MaterialPoint;
pub use objective::{ExposureObjective, FeaturePair, PairFeatures, REFLEX_TOLERANCE};
pub use observation::{Observation, COLLAPSE_RATIO, SHEAR_MIN_SINE};
pub use params::{ExposureParams, MIN_RADIUS};
pub use ring::{CrossSection, RingCrossing, RingMiss};
pub use target::{Dissection, DEFAULT_MAX_SNAP_DISTANCE, MIN_TARGET_LENGTH};
