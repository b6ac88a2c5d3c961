//! Material points of the boundary surface (DESIGN.md §4): a surface face and barycentric
//! weights, so the point is fixed in the tissue and moves with it as the state x changes.
use nalgebra::Vector3;

use crate::mesh::TetMesh;

/// A point fixed in the material of the boundary surface: face `face` of
/// [`TetMesh::surface_faces`] and the barycentric weights of its three vertices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialPoint {
    /// Index into [`TetMesh::surface_faces`].
    pub face: usize,
    /// The face's vertex ids (as in `surface_faces()[face]`).
    pub vertices: [usize; 3],
    /// Weights of `vertices` (dimensionless, each in [0, 1], sum 1).
    pub barycentric: [f64; 3],
}

impl MaterialPoint {
    /// The point on surface face `face` of `mesh` with weights `barycentric`.
    pub fn new(mesh: &TetMesh, face: usize, barycentric: [f64; 3]) -> Self {
        Self {
            face,
            vertices: mesh.surface_faces()[face],
            barycentric,
        }
    }

    /// Position (m) at state `x` (one position per mesh vertex): Σ_j b_j x_{f_j}.
    pub fn position(&self, x: &[Vector3<f64>]) -> Vector3<f64> {
        self.vertices
            .iter()
            .zip(self.barycentric)
            .map(|(&v, b)| x[v] * b)
            .sum()
    }
}

/// Unit outward normal of surface face `face` at state `x` (zero for a degenerate triangle).
pub(crate) fn face_normal(mesh: &TetMesh, x: &[Vector3<f64>], face: usize) -> Vector3<f64> {
    let [a, b, c] = mesh.surface_faces()[face];
    (x[b] - x[a])
        .cross(&(x[c] - x[a]))
        .try_normalize(0.0)
        .unwrap_or_else(Vector3::zeros)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::box_mesh;
    use approx::assert_relative_eq;

    #[test]
    fn position_interpolates_the_face_vertices() {
        let mesh = box_mesh([0.01, 0.01, 0.01], 0.01).unwrap();
        let point = MaterialPoint::new(&mesh, 3, [0.2, 0.3, 0.5]);
        let x = mesh.vertices();
        let expected =
            x[point.vertices[0]] * 0.2 + x[point.vertices[1]] * 0.3 + x[point.vertices[2]] * 0.5;
        assert_relative_eq!(point.position(x), expected, epsilon = 1e-18);
        let n = face_normal(&mesh, x, 3);
        assert_relative_eq!(n.norm(), 1.0, epsilon = 1e-15);
    }
}
