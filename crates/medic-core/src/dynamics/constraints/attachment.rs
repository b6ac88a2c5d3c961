//! Soft attachments: a material point s(x) = Σ_i b_i x_{v_i} on a surface triangle pulled onto
//! a fixed target — a point q, or a flat disc D (a surfel of the cloud) — with stiffness k,
//! E = ½ k dist(s(x), target)² (the Chamfer terms of the registration, DESIGN.md §4, with their
//! correspondences held).
use nalgebra::{Matrix3, Vector3};

/// A flat disc target: the attachment's `target` is its centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    /// Unit normal.
    pub normal: Vector3<f64>,
    /// Radius (m, ≥ 0).
    pub radius: f64,
}

impl Disc {
    /// `point` − (the point of the disc centred at `centre` nearest it) (m).
    pub fn offset(&self, centre: &Vector3<f64>, point: &Vector3<f64>) -> Vector3<f64> {
        self.offset_and_rim(centre, point).0
    }

    /// The offset, and where the rim is nearest `point` the in-plane direction u from the
    /// centre and ρ = |in-plane offset| (m).
    fn offset_and_rim(
        &self,
        centre: &Vector3<f64>,
        point: &Vector3<f64>,
    ) -> (Vector3<f64>, Option<(Vector3<f64>, f64)>) {
        let d = point - centre;
        let across = self.normal * self.normal.dot(&d);
        let along = d - across;
        let rho = along.norm();
        if rho <= self.radius {
            (across, None)
        } else {
            let u = along / rho;
            (across + u * (rho - self.radius), Some((u, rho)))
        }
    }
}

/// One attachment: triangle vertices, barycentric weights, target (m) and stiffness (N/m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attachment {
    /// The triangle's vertices.
    pub vertices: [usize; 3],
    /// Barycentric weights of the material point (sum to 1).
    pub barycentric: [f64; 3],
    /// Where the point is pulled (m): the target point, or the disc's centre.
    pub target: Vector3<f64>,
    /// The disc the point is pulled onto; `None`: the target point itself.
    pub disc: Option<Disc>,
    /// k (N/m).
    pub stiffness: f64,
}

impl Attachment {
    /// s(x) − (the target's point nearest s(x)) (m).
    pub fn offset(&self, x: &[Vector3<f64>]) -> Vector3<f64> {
        self.offset_and_rim(x).0
    }

    /// The offset, and the rim direction and distance where a disc's rim is nearest s(x).
    fn offset_and_rim(&self, x: &[Vector3<f64>]) -> (Vector3<f64>, Option<(Vector3<f64>, f64)>) {
        let point: Vector3<f64> = self
            .vertices
            .iter()
            .zip(&self.barycentric)
            .map(|(&v, &b)| x[v] * b)
            .sum();
        match &self.disc {
            None => (point - self.target, None),
            Some(disc) => disc.offset_and_rim(&self.target, &point),
        }
    }

    /// ½ k dist(s(x), target)² (J).
    pub fn energy(&self, x: &[Vector3<f64>]) -> f64 {
        0.5 * self.stiffness * self.offset(x).norm_squared()
    }

    /// ∂E/∂x_{v_i} = k b_i (s − nearest target point) for local vertex i (N).
    pub fn gradient(&self, x: &[Vector3<f64>], local: usize) -> Vector3<f64> {
        self.offset(x) * (self.stiffness * self.barycentric[local])
    }

    /// ∂²E/∂s² (N/m), positive semi-definite: k I for a point; for a disc k n nᵀ where s lies
    /// over it, and k (n nᵀ + u uᵀ + (1 − r/ρ)(I − n nᵀ − u uᵀ)) where its rim is nearest.
    /// Block (i, j) of the Hessian in x is b_i b_j times it.
    pub fn curvature(&self, x: &[Vector3<f64>]) -> Matrix3<f64> {
        let Some(disc) = &self.disc else {
            return Matrix3::identity() * self.stiffness;
        };
        let across = disc.normal * disc.normal.transpose();
        let curvature = match self.offset_and_rim(x).1 {
            None => across,
            Some((u, rho)) => {
                let radial = u * u.transpose();
                let tangential = Matrix3::identity() - across - radial;
                across + radial + tangential * (1.0 - disc.radius / rho)
            }
        };
        curvature * self.stiffness
    }

    /// Calls `add(a, b, block)` with every block (N/m) of this term's Hessian at `x`:
    /// b_i b_j × [`Attachment::curvature`] for each pair (a, b) of its vertices.
    pub fn for_each_block(
        &self,
        x: &[Vector3<f64>],
        mut add: impl FnMut(usize, usize, &Matrix3<f64>),
    ) {
        let curvature = self.curvature(x);
        for (i, &a) in self.vertices.iter().enumerate() {
            for (j, &b) in self.vertices.iter().enumerate() {
                add(
                    a,
                    b,
                    &(curvature * (self.barycentric[i] * self.barycentric[j])),
                );
            }
        }
    }
}

/// The attachment family: a list of terms, the point terms' (constant) Hessian grouped by
/// triangle (built once: every assembly of a solve adds it), and which terms are discs (their
/// Hessian depends on the state).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Attachments {
    terms: Vec<Attachment>,
    hessian_weights: Vec<([usize; 3], [[f64; 3]; 3])>,
    discs: Vec<usize>,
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
        Self::with_weights(terms, hessian_weights)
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
        Self::with_weights(terms, hessian_weights)
    }

    /// The family of `terms`, their point terms' grouped weights given.
    fn with_weights(
        terms: Vec<Attachment>,
        hessian_weights: Vec<([usize; 3], [[f64; 3]; 3])>,
    ) -> Self {
        let discs = (0..terms.len())
            .filter(|&t| terms[t].disc.is_some())
            .collect();
        Self {
            terms,
            hessian_weights,
            discs,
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

    /// Σ ½ k dist(s, target)² (J), summed in order.
    pub fn energy(&self, x: &[Vector3<f64>]) -> f64 {
        self.terms.iter().map(|a| a.energy(x)).sum()
    }

    /// The point terms' Hessian grouped by triangle: for each distinct vertex triple, w_ij =
    /// Σ k b_i b_j (N/m) over its point terms, so block (i, j) of their (constant, positive
    /// semi-definite) Hessian is w_ij I. Sorted by triple.
    pub fn hessian_weights(&self) -> &[([usize; 3], [[f64; 3]; 3])] {
        &self.hessian_weights
    }

    /// Calls `add(a, b, block)` with every block (N/m) of the disc terms' Hessian at `x`:
    /// b_i b_j × [`Attachment::curvature`] for each pair (a, b) of a term's vertices.
    pub fn for_each_disc_block(
        &self,
        x: &[Vector3<f64>],
        mut add: impl FnMut(usize, usize, &Matrix3<f64>),
    ) {
        for &t in &self.discs {
            let term = &self.terms[t];
            term.for_each_block(x, &mut add);
        }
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
/// sharing it, in order) and its point terms' w_ij = Σ k b_i b_j.
fn grouped_weights(terms: &[Attachment], members: &[usize]) -> ([usize; 3], [[f64; 3]; 3]) {
    let mut weights = [[0.0; 3]; 3];
    for &t in members {
        let term = &terms[t];
        if term.disc.is_some() {
            continue;
        }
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
            disc: None,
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
                    disc: None,
                    stiffness: 1.0 + t as f64,
                }
            })
            .collect();
        let sorted = Attachments::new(terms.clone());
        let counted = Attachments::with_faces(terms, &face_of, faces.len());
        assert_eq!(counted, sorted);
        assert_eq!(counted.hessian_weights().len(), 5);
    }

    /// A triangle and a term on it: a point target, or a disc of the given radius (m) whose
    /// normal is tilted from z; the material point lies 5.5 mm from the centre in the disc's
    /// plane.
    fn triangle_term(radius: Option<f64>) -> (Vec<Vector3<f64>>, Attachment) {
        let x = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.01, 0.001, 0.0),
            Vector3::new(0.002, 0.012, 0.001),
        ];
        let term = Attachment {
            vertices: [0, 1, 2],
            barycentric: [0.2, 0.5, 0.3],
            target: Vector3::new(0.001, 0.002, 0.004),
            disc: radius.map(|radius| Disc {
                normal: Vector3::new(0.2, -0.1, 1.0).normalize(),
                radius,
            }),
            stiffness: 40.0,
        };
        (x, term)
    }

    /// The term's Hessian blocks (N/m) at `x`.
    fn hessian(term: &Attachment, x: &[Vector3<f64>]) -> [[Matrix3<f64>; 3]; 3] {
        let mut blocks = [[Matrix3::zeros(); 3]; 3];
        term.for_each_block(x, |a, b, block| blocks[a][b] += block);
        blocks
    }

    #[test]
    fn gradient_and_hessian_match_central_differences() {
        // A point; a 1 cm disc the material point lies over; a 2 mm one whose rim is nearest.
        for radius in [None, Some(0.01), Some(0.002)] {
            let (x, term) = triangle_term(radius);
            let blocks = hessian(&term, &x);
            let h = 1e-8;
            for v in 0..3 {
                for k in 0..3 {
                    let (mut plus, mut minus) = (x.clone(), x.clone());
                    plus[v][k] += h;
                    minus[v][k] -= h;
                    let numeric = (term.energy(&plus) - term.energy(&minus)) / (2.0 * h);
                    let analytic = term.gradient(&x, v)[k];
                    assert!((numeric - analytic).abs() <= 1e-7 * analytic.abs().max(1e-3));
                    for (u, row) in blocks.iter().enumerate() {
                        let dg = (term.gradient(&plus, u) - term.gradient(&minus, u)) / (2.0 * h);
                        assert!((dg - row[v].column(k)).norm() <= 4e-5, "radius {radius:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_point_terms_grouped_weights_give_its_hessian() {
        let (x, term) = triangle_term(None);
        let weights = Attachments::new(vec![term]).hessian_weights()[0].1;
        let blocks = hessian(&term, &x);
        for i in 0..3 {
            for j in 0..3 {
                assert!((blocks[i][j] - Matrix3::identity() * weights[i][j]).norm() <= 1e-12);
            }
        }
    }

    #[test]
    fn a_disc_pulls_only_across_itself_where_the_point_lies_over_it_and_is_a_point_at_radius_0() {
        let (x, over) = triangle_term(Some(0.01));
        let normal = over.disc.unwrap().normal;
        let offset = over.offset(&x);
        assert!(offset.cross(&normal).norm() <= 1e-15);
        assert!((over.curvature(&x) - normal * normal.transpose() * 40.0).norm() <= 1e-12);
        let (x, point) = triangle_term(Some(0.0));
        let plain = Attachment {
            disc: None,
            ..point
        };
        assert!((point.offset(&x) - plain.offset(&x)).norm() <= 1e-15);
        assert!((point.curvature(&x) - plain.curvature(&x)).norm() <= 1e-12);
    }
}
