//! Optimal assistance position selection, APS (paper §IV-B, Eq. 11–15, Fig. 4; DESIGN.md §3
//! "Many candidate faces"): every surface face is a candidate contact; its J_avg =
//! [∂avg(Θᵉ)/∂x; ∂avg(Θˢ)/∂x] · J_d(face) (2 × 3, per metre of end-effector motion) comes from
//! one factorization of H₀ (the exact Hessian with only the attachment fixed) and one selected
//! inversion, the score M from J_avg's singular value decomposition, and the choice is the
//! greedy argmax over the faces that are visible, at least l_min from the target segment and
//! free of the attachment. Candidates run in parallel (rayon); the result does not depend on
//! the number of threads.
mod candidates;
mod error;
mod exclusions;
mod scoring;
mod selection;

pub use candidates::{CandidateJacobians, ShareTimings};
pub use error::ApsError;
pub use exclusions::{exclude_blocked, exclusions, segment_distance, Exclusion};
pub use scoring::{score, singular_decomposition, CandidateScore, SingularDecomposition};
pub use selection::{select_assistance_position, ApsParams, ApsTimings, Selection};
