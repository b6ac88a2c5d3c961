//! Edge-length constraints C_e = |x_i − x_j| − L_ij with k_e = E_d · (Σ_{t∋e} V_t / 6) / L².
use nalgebra::{Matrix3, Vector3};

use crate::mesh::TetMesh;

/// One distance constraint per mesh edge.
#[derive(Debug, Clone)]
pub struct DistanceConstraints {
    /// Vertex pairs, as `TetMesh::edges`.
    pub edges: Vec<[usize; 2]>,
    /// Rest lengths L (m).
    pub rest_length: Vec<f64>,
    /// Stiffnesses k_e (N/m).
    pub stiffness: Vec<f64>,
    /// Unit rest directions (X_i − X_j)/L, used where an edge has collapsed to a point.
    pub rest_direction: Vec<Vector3<f64>>,
}

/// An edge shorter than this fraction of its rest length counts as collapsed: its direction is
/// then taken from the rest state (the energy has a cone point at zero length).
const COLLAPSED: f64 = 1e-9;

impl DistanceConstraints {
    /// Rest data and stiffnesses for a mesh and a distance modulus `modulus` (Pa) scaled per tet
    /// by `scale` (dimensionless, one per tet): each tet gives a sixth of its scaled volume to
    /// each of its six edges.
    pub fn new(mesh: &TetMesh, modulus: f64, scale: &[f64]) -> Self {
        let edges = mesh.edges().to_vec();
        let x = mesh.vertices();
        let mut volume_share = vec![0.0; edges.len()];
        for (t, factor) in scale.iter().enumerate() {
            let share = factor * mesh.tet_volume(t) / 6.0;
            for e in mesh.tet_edges(t) {
                volume_share[e] += share;
            }
        }
        let rest_length: Vec<f64> = edges.iter().map(|&[i, j]| (x[i] - x[j]).norm()).collect();
        let rest_direction = edges
            .iter()
            .zip(&rest_length)
            .map(|(&[i, j], l)| (x[i] - x[j]) / *l)
            .collect();
        let stiffness = rest_length
            .iter()
            .zip(&volume_share)
            .map(|(l, v)| modulus * v / (l * l))
            .collect();
        Self {
            edges,
            rest_length,
            stiffness,
            rest_direction,
        }
    }

    /// C_e(x) (m).
    pub fn value(&self, x: &[Vector3<f64>], e: usize) -> f64 {
        let [i, j] = self.edges[e];
        (x[i] - x[j]).norm() - self.rest_length[e]
    }

    /// ½ k C² (J).
    pub fn energy(&self, x: &[Vector3<f64>], e: usize) -> f64 {
        0.5 * self.stiffness[e] * self.value(x, e).powi(2)
    }

    /// The edge's unit direction and length (m) at `x`; a collapsed edge keeps its rest
    /// direction.
    #[inline]
    fn direction(&self, x: &[Vector3<f64>], e: usize) -> (Vector3<f64>, f64) {
        let [i, j] = self.edges[e];
        let d = x[i] - x[j];
        let length = d.norm();
        if length > COLLAPSED * self.rest_length[e] {
            (d / length, length)
        } else {
            (self.rest_direction[e], length)
        }
    }

    /// ∂(½kC²)/∂x_i (N) on the edge's first vertex; the second one gets the negative.
    pub fn gradient(&self, x: &[Vector3<f64>], e: usize) -> Vector3<f64> {
        let (n, length) = self.direction(x, e);
        self.gradient_along(e, &n, length)
    }

    /// K = ∂²(½kC²)/∂x_i² = k [n nᵀ + (1 − L/l)(I − n nᵀ)] (N/m); the edge's Hessian is
    /// [K, −K; −K, K]. With `projected`, the transverse factor is clamped at 0 (a compressed
    /// edge), which is exactly the projection of the edge Hessian onto the PSD cone.
    pub fn hessian_block(&self, x: &[Vector3<f64>], e: usize, projected: bool) -> Matrix3<f64> {
        let (n, length) = self.direction(x, e);
        self.block_along(e, &n, length, projected)
    }

    /// [`DistanceConstraints::gradient`] and [`DistanceConstraints::hessian_block`] together.
    #[inline]
    pub fn gradient_and_block(
        &self,
        x: &[Vector3<f64>],
        e: usize,
        projected: bool,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        let (n, length) = self.direction(x, e);
        (
            self.gradient_along(e, &n, length),
            self.block_along(e, &n, length, projected),
        )
    }

    #[inline]
    fn gradient_along(&self, e: usize, n: &Vector3<f64>, length: f64) -> Vector3<f64> {
        n * (self.stiffness[e] * (length - self.rest_length[e]))
    }

    #[inline]
    fn block_along(
        &self,
        e: usize,
        n: &Vector3<f64>,
        length: f64,
        projected: bool,
    ) -> Matrix3<f64> {
        let nn = n * n.transpose();
        let length = length.max(COLLAPSED * self.rest_length[e]);
        let mut transverse = 1.0 - self.rest_length[e] / length;
        if projected {
            transverse = transverse.max(0.0);
        }
        (nn + (Matrix3::identity() - nn) * transverse) * self.stiffness[e]
    }
}
