//! The validated tetrahedral mesh: rest positions, positively oriented tets and the derived
//! topology (edges, outward surface) computed once.
use nalgebra::Vector3;

use super::surface::extract_surface;
use super::validation::validate;
use super::MeshError;

/// A validated tetrahedral mesh in its rest configuration (metres).
///
/// Every tet is positively oriented (`tet_signed_volume > 0`); tets given inverted are
/// reoriented (two indices swapped) and listed in [`TetMesh::reoriented_tets`].
#[derive(Debug, Clone)]
pub struct TetMesh {
    vertices: Vec<Vector3<f64>>,
    tets: Vec<[usize; 4]>,
    reoriented_tets: Vec<usize>,
    edges: Vec<[usize; 2]>,
    surface_faces: Vec<[usize; 3]>,
    surface_vertices: Vec<usize>,
}

/// Signed volume (m³) of the tet (a, b, c, d): positive when d lies on the side of the
/// triangle (a, b, c) that its right-hand normal points to.
pub fn tet_signed_volume(
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
    d: &Vector3<f64>,
) -> f64 {
    (b - a).cross(&(c - a)).dot(&(d - a)) / 6.0
}

impl TetMesh {
    /// Validates and builds a mesh. Tet indices are `i64` so that negative or too-large ones
    /// from user input are reported rather than wrapped.
    ///
    /// # Errors
    /// [`MeshError`] naming the first bad vertex or tet: empty input, non-finite coordinates,
    /// indices out of range, degenerate or duplicate tets, unreferenced vertices, faces shared
    /// by more than two tets.
    pub fn new(vertices: Vec<Vector3<f64>>, tets: &[[i64; 4]]) -> Result<Self, MeshError> {
        let (tets, reoriented_tets) = validate(&vertices, tets)?;
        let surface_faces = extract_surface(&tets)?;
        let edges = collect_edges(&tets);
        let mut on_surface = vec![false; vertices.len()];
        for face in &surface_faces {
            for &v in face {
                on_surface[v] = true;
            }
        }
        let surface_vertices = (0..vertices.len()).filter(|&v| on_surface[v]).collect();
        Ok(Self {
            vertices,
            tets,
            reoriented_tets,
            edges,
            surface_faces,
            surface_vertices,
        })
    }

    /// Rest positions X (metres), one per vertex.
    pub fn vertices(&self) -> &[Vector3<f64>] {
        &self.vertices
    }

    /// Tets as vertex indices, positively oriented.
    pub fn tets(&self) -> &[[usize; 4]] {
        &self.tets
    }

    /// Indices of the tets that were given inverted and have been reoriented.
    pub fn reoriented_tets(&self) -> &[usize] {
        &self.reoriented_tets
    }

    /// Unique edges `[i, j]` with `i < j`, sorted.
    pub fn edges(&self) -> &[[usize; 2]] {
        &self.edges
    }

    /// Boundary triangles, counter-clockwise seen from outside (right-hand normal outward).
    pub fn surface_faces(&self) -> &[[usize; 3]] {
        &self.surface_faces
    }

    /// Sorted indices of the vertices on the boundary surface.
    pub fn surface_vertices(&self) -> &[usize] {
        &self.surface_vertices
    }

    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.vertices.len()
    }

    /// Indices into [`TetMesh::edges`] of tet `t`'s six edges.
    pub fn tet_edges(&self, t: usize) -> [usize; 6] {
        let tet = self.tets[t];
        [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)].map(|(a, b)| {
            let key = [tet[a].min(tet[b]), tet[a].max(tet[b])];
            self.edges
                .binary_search(&key)
                .expect("every tet edge is an edge")
        })
    }

    /// Rest volume (m³) of tet `t`.
    pub fn tet_volume(&self, t: usize) -> f64 {
        let [a, b, c, d] = self.tets[t];
        let x = &self.vertices;
        tet_signed_volume(&x[a], &x[b], &x[c], &x[d])
    }

    /// Total rest volume (m³).
    pub fn volume(&self) -> f64 {
        (0..self.tets.len()).map(|t| self.tet_volume(t)).sum()
    }

    /// Mean rest edge length (m).
    pub fn mean_edge_length(&self) -> f64 {
        let total: f64 = self
            .edges
            .iter()
            .map(|&[i, j]| (self.vertices[i] - self.vertices[j]).norm())
            .sum();
        total / self.edges.len() as f64
    }
}

fn collect_edges(tets: &[[usize; 4]]) -> Vec<[usize; 2]> {
    let mut edges: Vec<[usize; 2]> = tets
        .iter()
        .flat_map(|t| {
            [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
                .map(|(a, b)| [t[a].min(t[b]), t[a].max(t[b])])
        })
        .collect();
    edges.sort_unstable();
    edges.dedup();
    edges
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn unit_tet() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
        ]
    }

    #[test]
    fn single_tet_topology() {
        let mesh = TetMesh::new(unit_tet(), &[[0, 1, 2, 3]]).unwrap();
        assert_eq!(mesh.edges().len(), 6);
        assert_eq!(mesh.surface_faces().len(), 4);
        assert_eq!(mesh.surface_vertices(), &[0, 1, 2, 3]);
        assert_relative_eq!(mesh.volume(), 1.0 / 6.0, epsilon = 1e-15);
    }

    #[test]
    fn inverted_tet_is_reoriented_and_reported() {
        let mesh = TetMesh::new(unit_tet(), &[[0, 2, 1, 3]]).unwrap();
        assert_eq!(mesh.reoriented_tets(), &[0]);
        assert!(mesh.tet_volume(0) > 0.0);
    }

    #[test]
    fn surface_normals_point_outward() {
        let mesh = TetMesh::new(unit_tet(), &[[0, 1, 2, 3]]).unwrap();
        let centroid = Vector3::new(0.25, 0.25, 0.25);
        for f in mesh.surface_faces() {
            let x = mesh.vertices();
            let n = (x[f[1]] - x[f[0]]).cross(&(x[f[2]] - x[f[0]]));
            assert!(n.dot(&(x[f[0]] - centroid)) > 0.0);
        }
    }
}
