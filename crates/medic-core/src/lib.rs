//! medic-core: the pure-Rust core of MEDiC (paper: `shared/paper/medic.tex`).
//!
//! Tetrahedral meshes ([`mesh`]) and the quasi-static tissue model ([`dynamics`]); later modules
//! (Jacobians, exposure, ray casting, APS) build on these. All quantities are SI (metres, pascals,
//! newtons); positions are `nalgebra::Vector3<f64>` per vertex.
#![warn(missing_docs)]

pub mod aps;
pub mod diff;
pub mod dynamics;
mod error;
pub mod exposure;
pub mod mesh;
pub mod raycast;
pub mod registration;

pub use error::CoreError;
