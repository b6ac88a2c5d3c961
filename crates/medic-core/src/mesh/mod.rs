//! Tetrahedral meshes: validation, surface extraction and the generators of the phantoms
//! (box, heightfield, V-groove; DESIGN.md §7).
mod error;
mod generators;
mod surface;
mod tet_mesh;
mod validation;

pub use error::MeshError;
pub use generators::{box_mesh, groove_phantom, heightfield, GroovePhantom, Heightfield};
pub use tet_mesh::{tet_signed_volume, TetMesh};
