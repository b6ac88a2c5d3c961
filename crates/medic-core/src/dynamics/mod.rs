//! Quasi-static tissue model (DESIGN.md §3, paper §III Eq. 1): the elastic energy of distance
//! and shape-matching constraints, boundary conditions (attachment and end-effector coupling),
//! and the forward solve `x_t = f(x_{t-1}, p_t)`.
mod adjacency;
mod boundary;
mod colouring;
pub mod constraints;
mod energy;
mod error;
mod local_step;
mod material;
mod newton;
mod params;
mod polar;
mod simulator;
mod symmetric_eigen;
mod xpbd;

pub use boundary::Boundary;
pub use energy::ElasticEnergy;
pub use error::SolverError;
pub use material::Material;
pub use params::{Method, SolveReport, SolverParams};
pub use polar::{polar_rotation, polar_rotation_step};
pub use simulator::{Simulator, JACOBIAN_TOLERANCE, OUTER_TOLERANCE};
pub(crate) use symmetric_eigen::symmetric_eigen;
