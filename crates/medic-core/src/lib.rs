//! medic-core: the pure-Rust core of MEDiC (paper: `shared/paper/medic.tex`).
//!
//! Tetrahedral meshes ([`mesh`]), the quasi-static tissue model ([`dynamics`]), its derivatives
//! ([`diff`]), the exposure objective ([`exposure`]), ray casting ([`raycast`]), assistance
//! position selection ([`aps`]), registration ([`registration`]) and the servoing law
//! ([`control`]). All quantities are SI (metres, pascals,
//! newtons); positions are `nalgebra::Vector3<f64>` per vertex.
#![warn(missing_docs)]

pub mod aps;
pub mod control;
pub mod diff;
pub mod dynamics;
mod error;
pub mod exposure;
mod float;
pub mod mesh;
mod parallel;
pub mod raycast;
pub mod registration;

pub use error::CoreError;
