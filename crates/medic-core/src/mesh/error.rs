//! Errors raised while building or validating a tetrahedral mesh.

/// Why a mesh (or a generator's arguments) was rejected. Messages name the first offending
/// vertex or tet so the user can find it in their file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// No vertices or no tets.
    #[error("mesh has no {what}")]
    Empty {
        /// "vertices" or "tets".
        what: &'static str,
    },
    /// An array argument has the wrong shape or type (raised by bindings and generators).
    #[error("{0}")]
    InvalidArgument(String),
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFinite {
        /// Index of the first bad vertex.
        vertex: usize,
    },
    /// A tet refers to a vertex that does not exist.
    #[error("tet {tet} refers to vertex {index}, but there are only {n_vertices} vertices")]
    IndexOutOfRange {
        /// Index of the first bad tet.
        tet: usize,
        /// The offending vertex index.
        index: i64,
        /// Number of vertices.
        n_vertices: usize,
    },
    /// A tet repeats a vertex or has (nearly) zero volume.
    #[error(
        "tet {tet} is degenerate: volume {volume:.3e} m^3 is {relative:.3e} of a regular tet \
         with its mean edge length (minimum {min_relative:.0e})"
    )]
    DegenerateTet {
        /// Index of the first bad tet.
        tet: usize,
        /// Its signed volume in m³.
        volume: f64,
        /// |volume| relative to a regular tet of the same mean edge length.
        relative: f64,
        /// The threshold below which a tet is degenerate.
        min_relative: f64,
    },
    /// Two tets have the same four vertices.
    #[error("tet {tet} duplicates tet {first} (same four vertices)")]
    DuplicateTet {
        /// Index of the later copy.
        tet: usize,
        /// Index of the first occurrence.
        first: usize,
    },
    /// A vertex is used by no tet.
    #[error("vertex {vertex} is not used by any tet")]
    UnreferencedVertex {
        /// Index of the first unused vertex.
        vertex: usize,
    },
    /// A triangle is shared by more than two tets (the mesh is not a manifold volume).
    #[error("face ({a}, {b}, {c}) of tet {tet} is shared by more than two tets")]
    NonManifoldFace {
        /// The tet where the third use was found.
        tet: usize,
        /// Face vertex.
        a: usize,
        /// Face vertex.
        b: usize,
        /// Face vertex.
        c: usize,
    },
}
