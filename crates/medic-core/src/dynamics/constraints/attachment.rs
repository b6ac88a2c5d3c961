//! Soft point attachments: a material point s(x) = Σ_i b_i x_{v_i} on a surface triangle pulled
//! toward a fixed target q with stiffness k, E = ½ k |s(x) − q|² (the Chamfer terms of the
//! registration, DESIGN.md §4, with their correspondences held).
use nalgebra::Vector3;

/// One attachment: triangle vertices, barycentric weights, target (m) and stiffness (N/m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attachment {
    /// The triangle's vertices.
    pub vertices: [usize; 3],
    /// Barycentric weights of the material point (sum to 1).
    pub barycentric: [f64; 3],
    /// Where the point is pulled (m).
    pub target: Vector3<f64>,
    /// k (N/m).
    pub stiffness: f64,
}

impl Attachment {
    /// s(x) − q (m).
    pub fn offset(&self, x: &[Vector3<f64>]) -> Vector3<f64> {
        let point: Vector3<f64> = self
            .vertices
            .iter()
            .zip(&self.barycentric)
            .map(|(&v, &b)| x[v] * b)
            .sum();
        point - self.target
    }

    /// ½ k |s(x) − q|² (J).
    pub fn energy(&self, x: &[Vector3<f64>]) -> f64 {
        0.5 * self.stiffness * self.offset(x).norm_squared()
    }

    /// ∂E/∂x_{v_i} = k b_i (s − q) for local vertex i (N).
    pub fn gradient(&self, x: &[Vector3<f64>], local: usize) -> Vector3<f64> {
        self.offset(x) * (self.stiffness * self.barycentric[local])
    }
}

/// The attachment family: a list of terms, and their Hessian grouped by triangle (built once:
/// every assembly of a solve adds it).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Attachments {
    terms: Vec<Attachment>,
    hessian_weights: Vec<([usize; 3], [[f64; 3]; 3])>,
}

impl Attachments {
    /// The family of `terms`.
    pub fn new(terms: Vec<Attachment>) -> Self {
        // Sorted as contiguous (triple, index) keys: the terms' order within a triple is kept.
        let mut order: Vec<([usize; 3], usize)> = terms
            .iter()
            .enumerate()
            .map(|(t, term)| (term.vertices, t))
            .collect();
        order.sort_unstable();
        let members: Vec<usize> = order.iter().map(|&(_, t)| t).collect();
        let groups = members.chunk_by(|&a, &b| terms[a].vertices == terms[b].vertices);
        let hessian_weights = groups.map(|group| grouped_weights(&terms, group)).collect();
        Self {
            terms,
            hessian_weights,
        }
    }

    /// [`Attachments::new`] for terms on the faces of a list (`face_of[t]` < `n_faces` the
    /// face of term t, one vertex triple per face), grouped by a counting sort on the faces
    /// instead of a sort of all the terms: the same family, built in linear time.
    ///
    /// # Panics
    /// When `face_of` does not have one entry per term below `n_faces`.
    pub fn with_faces(terms: Vec<Attachment>, face_of: &[usize], n_faces: usize) -> Self {
        assert_eq!(face_of.len(), terms.len(), "one face per term");
        let mut start = vec![0; n_faces + 1];
        for &f in face_of {
            start[f + 1] += 1;
        }
        for f in 0..n_faces {
            start[f + 1] += start[f];
        }
        let mut next = start.clone();
        let mut members = vec![0; terms.len()];
        for (t, &f) in face_of.iter().enumerate() {
            members[next[f]] = t;
            next[f] += 1;
        }
        let mut faces: Vec<usize> = (0..n_faces).filter(|&f| start[f + 1] > start[f]).collect();
        faces.sort_unstable_by_key(|&f| terms[members[start[f]]].vertices);
        let hessian_weights = faces
            .iter()
            .map(|&f| grouped_weights(&terms, &members[start[f]..start[f + 1]]))
            .collect();
        Self {
            terms,
            hessian_weights,
        }
    }

    /// The terms.
    pub fn terms(&self) -> &[Attachment] {
        &self.terms
    }

    /// Whether there is no term.
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }

    /// Σ ½ k |s − q|² (J), summed in order.
    pub fn energy(&self, x: &[Vector3<f64>]) -> f64 {
        self.terms.iter().map(|a| a.energy(x)).sum()
    }

    /// The Hessian grouped by triangle: for each distinct vertex triple, w_ij = Σ k b_i b_j
    /// (N/m) over its terms, so block (i, j) of the (constant, positive semi-definite) Hessian
    /// is w_ij I. Sorted by triple.
    pub fn hessian_weights(&self) -> &[([usize; 3], [[f64; 3]; 3])] {
        &self.hessian_weights
    }

    /// Adds ∂E/∂x to `gradient` (one row per vertex, N).
    pub fn add_gradient(&self, x: &[Vector3<f64>], gradient: &mut [Vector3<f64>]) {
        for term in &self.terms {
            for (local, &v) in term.vertices.iter().enumerate() {
                gradient[v] += term.gradient(x, local);
            }
        }
    }
}

/// One group of [`Attachments::hessian_weights`]: the triple of `members` (terms of `terms`
/// sharing it, in order) and its w_ij = Σ k b_i b_j.
fn grouped_weights(terms: &[Attachment], members: &[usize]) -> ([usize; 3], [[f64; 3]; 3]) {
    let mut weights = [[0.0; 3]; 3];
    for &t in members {
        let term = &terms[t];
        for (i, row) in weights.iter_mut().enumerate() {
            for (j, w) in row.iter_mut().enumerate() {
                *w += term.stiffness * term.barycentric[i] * term.barycentric[j];
            }
        }
    }
    (terms[members[0]].vertices, weights)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grouped_weights_sum_the_terms_blocks() {
        let term = |vertices, barycentric: [f64; 3], stiffness| Attachment {
            vertices,
            barycentric,
            target: Vector3::zeros(),
            stiffness,
        };
        let attachments = Attachments::new(vec![
            term([4, 1, 2], [0.2, 0.5, 0.3], 3.0),
            term([0, 1, 2], [0.6, 0.2, 0.2], 5.0),
            term([4, 1, 2], [0.1, 0.1, 0.8], 2.0),
        ]);
        let grouped = attachments.hessian_weights();
        assert_eq!(grouped.len(), 2);
        assert_eq!(grouped[1].0, [4, 1, 2]);
        for i in 0..3 {
            for j in 0..3 {
                let block = |t: &Attachment| t.stiffness * t.barycentric[i] * t.barycentric[j];
                let expected = block(&attachments.terms()[0]) + block(&attachments.terms()[2]);
                assert!((grouped[1].1[i][j] - expected).abs() <= 1e-15);
            }
        }
    }

    #[test]
    fn grouping_by_faces_builds_the_same_family() {
        // 7 faces (two of them without terms), 60 terms in a scrambled face order; faces 1 and 5
        // share their vertices in a different order (different triples).
        let faces = [
            [3, 1, 2],
            [0, 1, 2],
            [9, 4, 5],
            [0, 1, 3],
            [2, 5, 8],
            [1, 0, 2],
            [7, 8, 6],
        ];
        let face_of: Vec<usize> = (0..60)
            .map(|t| [4, 0, 2, 5, 0, 4, 2, 6][t * 7 % 8])
            .collect();
        let terms: Vec<Attachment> = face_of
            .iter()
            .enumerate()
            .map(|(t, &f)| {
                let a = 0.1 + 0.8 * ((t * 37 % 11) as f64 / 11.0);
                let b = (1.0 - a) * ((t * 13 % 7) as f64 / 7.0);
                Attachment {
                    vertices: faces[f],
                    barycentric: [a, b, 1.0 - a - b],
                    target: Vector3::new(t as f64, 0.0, 0.0),
                    stiffness: 1.0 + t as f64,
                }
            })
            .collect();
        let sorted = Attachments::new(terms.clone());
        let counted = Attachments::with_faces(terms, &face_of, faces.len());
        assert_eq!(counted, sorted);
        assert_eq!(counted.hessian_weights().len(), 5);
    }

    #[test]
    fn gradient_and_hessian_match_central_differences() {
        let x = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.01, 0.001, 0.0),
            Vector3::new(0.002, 0.012, 0.001),
        ];
        let term = Attachment {
            vertices: [0, 1, 2],
            barycentric: [0.2, 0.5, 0.3],
            target: Vector3::new(0.004, 0.003, 0.002),
            stiffness: 40.0,
        };
        let weights = Attachments::new(vec![term]).hessian_weights()[0].1;
        let h = 1e-7;
        for v in 0..3 {
            for k in 0..3 {
                let (mut plus, mut minus) = (x.clone(), x.clone());
                plus[v][k] += h;
                minus[v][k] -= h;
                let numeric = (term.energy(&plus) - term.energy(&minus)) / (2.0 * h);
                assert!((numeric - term.gradient(&x, v)[k]).abs() <= 1e-9);
                for (u, row) in weights.iter().enumerate() {
                    let dg = (term.gradient(&plus, u) - term.gradient(&minus, u)) / (2.0 * h);
                    let mut column = Vector3::zeros();
                    column[k] = row[v];
                    assert!((dg - column).norm() <= 1e-6);
                }
            }
        }
    }
}
