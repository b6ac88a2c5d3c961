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

/// Whether this build of the core checks its debug assertions (and, set with them in the
/// workspace's `Cargo.toml`, integer overflow): on in the release profile the tests and
/// `medic bench` use, off in an optimised build without those checks.
pub const DEBUG_ASSERTIONS: bool = cfg!(debug_assertions);

/// The number of threads the core's parallel loops run on (rayon's global pool: all cores, or
/// `RAYON_NUM_THREADS` when set before the first parallel call).
pub fn thread_count() -> usize {
    rayon::current_num_threads()
}
