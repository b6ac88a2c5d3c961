//! Per-tet shape matching (Müller et al. 2005) as an energy: for tet t with rest offsets
//! q_i = X_i − C_t, C_{t,i} = x_i − c_t − R_t q_i and E_t = ½ k_t Σ_i |C_{t,i}|², with
//! R_t = polar(A_t), A_t = Σ_i (x_i − c_t) q_iᵀ, and k_t = E_s V_t / Σ_i |q_i|².
//!
//! R_t minimises E_t over rotations, so ∂E_t/∂x_i = k_t C_{t,i} exactly (no dR/dx term).
use nalgebra::{Matrix3, Vector3};

use super::super::polar_rotation;
use crate::mesh::TetMesh;

/// One shape-matching constraint per tet.
#[derive(Debug, Clone)]
pub struct ShapeMatchingConstraints {
    /// Tets, as `TetMesh::tets`.
    pub tets: Vec<[usize; 4]>,
    /// Rest offsets q_i = X_i − C_t (m), per tet and local vertex.
    pub rest_offsets: Vec<[Vector3<f64>; 4]>,
    /// Stiffnesses k_t (N/m).
    pub stiffness: Vec<f64>,
}

impl ShapeMatchingConstraints {
    /// Rest data and stiffnesses for a mesh and a shape modulus `modulus` (Pa).
    pub fn new(mesh: &TetMesh, modulus: f64) -> Self {
        let x = mesh.vertices();
        let tets = mesh.tets().to_vec();
        let rest_offsets: Vec<[Vector3<f64>; 4]> = tets
            .iter()
            .map(|tet| {
                let centroid = tet.iter().map(|&v| x[v]).sum::<Vector3<f64>>() / 4.0;
                tet.map(|v| x[v] - centroid)
            })
            .collect();
        let stiffness = rest_offsets
            .iter()
            .enumerate()
            .map(|(t, q)| {
                let spread: f64 = q.iter().map(|qi| qi.norm_squared()).sum();
                modulus * mesh.tet_volume(t) / spread
            })
            .collect();
        Self {
            tets,
            rest_offsets,
            stiffness,
        }
    }

    /// R_t = polar(A_t) at state `x`, warm-started from the rotation `guess`.
    pub fn rotation(&self, x: &[Vector3<f64>], t: usize, guess: &Matrix3<f64>) -> Matrix3<f64> {
        let tet = &self.tets[t];
        let centroid = centroid(x, tet);
        let mut a = Matrix3::zeros();
        for (v, q) in tet.iter().zip(&self.rest_offsets[t]) {
            a += (x[*v] - centroid) * q.transpose();
        }
        polar_rotation(&a, guess)
    }

    /// The four constraint vectors C_{t,i} (m) at `x` with rotation `rotation`.
    pub fn values(
        &self,
        x: &[Vector3<f64>],
        t: usize,
        rotation: &Matrix3<f64>,
    ) -> [Vector3<f64>; 4] {
        let tet = &self.tets[t];
        let centroid = centroid(x, tet);
        let q = &self.rest_offsets[t];
        [0, 1, 2, 3].map(|i| x[tet[i]] - centroid - rotation * q[i])
    }

    /// ½ k_t Σ_i |C_{t,i}|² (J).
    pub fn energy(&self, x: &[Vector3<f64>], t: usize, rotation: &Matrix3<f64>) -> f64 {
        let sum: f64 = self
            .values(x, t, rotation)
            .iter()
            .map(|c| c.norm_squared())
            .sum();
        0.5 * self.stiffness[t] * sum
    }

    /// ∂E_t/∂x_i = k_t C_{t,i} (N) for local vertex `local`.
    pub fn gradient(
        &self,
        x: &[Vector3<f64>],
        t: usize,
        rotation: &Matrix3<f64>,
        local: usize,
    ) -> Vector3<f64> {
        let tet = &self.tets[t];
        let c = x[tet[local]] - centroid(x, tet) - rotation * self.rest_offsets[t][local];
        c * self.stiffness[t]
    }

    /// ∂²E_t/∂x_i² with R_t held fixed: k_t Σ_l (δ_li − ¼)² I = ¾ k_t I. It bounds the exact
    /// block from above (R_t minimises E_t), so Gauss–Seidel steps with it do not overshoot.
    pub fn vertex_block(&self, t: usize) -> Matrix3<f64> {
        Matrix3::identity() * (0.75 * self.stiffness[t])
    }
}

fn centroid(x: &[Vector3<f64>], tet: &[usize; 4]) -> Vector3<f64> {
    (x[tet[0]] + x[tet[1]] + x[tet[2]] + x[tet[3]]) / 4.0
}
