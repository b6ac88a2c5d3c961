//! Vertex → incident edges and tets, in compressed rows, for per-vertex gathers (parallel and
//! deterministic: each vertex sums its own terms in a fixed order).
use crate::mesh::TetMesh;

/// Incidence lists of a mesh.
#[derive(Debug, Clone)]
pub struct Adjacency {
    edge_start: Vec<usize>,
    /// (edge index, 1.0 if the vertex is the edge's first end else −1.0).
    edge_entries: Vec<(usize, f64)>,
    tet_start: Vec<usize>,
    /// (tet index, local vertex index in the tet).
    tet_entries: Vec<(usize, usize)>,
}

impl Adjacency {
    /// Builds the incidence lists.
    pub fn new(mesh: &TetMesh) -> Self {
        let n = mesh.n_vertices();
        let mut edges: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        for (e, &[i, j]) in mesh.edges().iter().enumerate() {
            edges[i].push((e, 1.0));
            edges[j].push((e, -1.0));
        }
        let mut tets: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
        for (t, tet) in mesh.tets().iter().enumerate() {
            for (local, &v) in tet.iter().enumerate() {
                tets[v].push((t, local));
            }
        }
        let (edge_start, edge_entries) = compress(edges);
        let (tet_start, tet_entries) = compress(tets);
        Self {
            edge_start,
            edge_entries,
            tet_start,
            tet_entries,
        }
    }

    /// Edges at vertex `v` with the sign of v's end.
    pub fn edges(&self, v: usize) -> &[(usize, f64)] {
        &self.edge_entries[self.edge_start[v]..self.edge_start[v + 1]]
    }

    /// Tets at vertex `v` with v's local index.
    pub fn tets(&self, v: usize) -> &[(usize, usize)] {
        &self.tet_entries[self.tet_start[v]..self.tet_start[v + 1]]
    }
}

fn compress<T>(rows: Vec<Vec<T>>) -> (Vec<usize>, Vec<T>) {
    let mut start = Vec::with_capacity(rows.len() + 1);
    start.push(0);
    let mut entries = Vec::new();
    for row in rows {
        entries.extend(row);
        start.push(entries.len());
    }
    (start, entries)
}
