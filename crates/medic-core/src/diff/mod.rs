//! Second-order machinery (DESIGN.md §3 "Deformation Jacobian", "Cost"): the sparse Hessian of
//! the energy assembled into faer with a pattern and symbolic Cholesky built once per mesh, the
//! reusable factorization with preconditioned CG and the trust-region Newton step, and
//! J_d = dx/dp by implicit differentiation.
mod assembly;
mod cg;
mod factor;
mod jacobian;
mod pattern;
mod reuse;
mod selected_inverse;
mod supernodal;
mod tree_cholesky;
mod trust_region;

pub use assembly::{Curvature, HessianMatrix};
pub use cg::{pcg, CgOutcome};
pub use factor::Factorization;
pub use jacobian::{jacobian_rhs, per_vertex, AttachmentJacobian};
pub use pattern::HessianPattern;
pub use reuse::{LinearSolveReport, ReusePolicy, ReusingSolver};
pub use selected_inverse::SelectedInverse;
pub use supernodal::{FactorScalar, SupernodalCholesky, SupernodalSymbolic, SupernodeLayout};
pub use trust_region::{steihaug, TrustRegionStep};
