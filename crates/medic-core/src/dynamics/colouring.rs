//! Greedy graph colouring of the free vertices: two vertices of one tet never share a colour,
//! so all vertices of a colour can be updated at once (parallel Gauss–Seidel) and the result
//! does not depend on the number of threads.
use super::adjacency::Adjacency;
use crate::mesh::TetMesh;

/// Free vertices grouped by colour, with the tets each colour touches.
#[derive(Debug, Clone, Default)]
pub struct Colouring {
    /// Vertices of each colour, ascending.
    pub vertices: Vec<Vec<usize>>,
    /// Tets with a vertex of each colour, ascending (a tet has at most one per colour).
    pub tets: Vec<Vec<usize>>,
}

impl Colouring {
    /// Colours `free` (ascending) in index order with the smallest colour unused by coloured
    /// neighbours.
    pub fn new(mesh: &TetMesh, adjacency: &Adjacency, free: &[usize]) -> Self {
        let mut colour: Vec<Option<usize>> = vec![None; mesh.n_vertices()];
        let mut colouring = Self::default();
        let mut taken = Vec::new();
        for &v in free {
            taken.clear();
            for &(t, _) in adjacency.tets(v) {
                taken.extend(mesh.tets()[t].iter().filter_map(|&u| colour[u]));
            }
            let c = (0..)
                .find(|c| !taken.contains(c))
                .expect("a free colour exists");
            colour[v] = Some(c);
            if c == colouring.vertices.len() {
                colouring.vertices.push(Vec::new());
                colouring.tets.push(Vec::new());
            }
            colouring.vertices[c].push(v);
            colouring.tets[c].extend(adjacency.tets(v).iter().map(|&(t, _)| t));
        }
        for tets in &mut colouring.tets {
            tets.sort_unstable();
        }
        colouring
    }
}
