//! Per-tet shape matching (Müller et al. 2005) as an energy: for tet t with rest offsets
//! q_i = X_i − C_t, C_{t,i} = x_i − c_t − R_t q_i and E_t = ½ k_t Σ_i |C_{t,i}|², with
//! R_t = polar(A_t), A_t = Σ_i (x_i − c_t) q_iᵀ, and k_t = E_s V_t / Σ_i |q_i|².
//!
//! R_t minimises E_t over rotations, so ∂E_t/∂x_i = k_t C_{t,i} exactly (no dR/dx term). The
//! Hessian does need dR/dx: with S = Rᵀ A and G = tr(S) I − S, dR = R [ω]× where
//! ω = G⁻¹ axial(Rᵀ dA − dAᵀ R), which gives the blocks
//! ∂²E_t/∂x_i∂x_j = k_t [(δ_ij − ¼) I − P_i G⁻¹ P_jᵀ], P_i = R [q_i]×.
use nalgebra::{Matrix3, Vector3};

use super::super::symmetric_eigen::symmetric_eigen;
use super::super::{polar_rotation, polar_rotation_step};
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
    /// Rest data and stiffnesses for a mesh and a shape modulus `modulus` (Pa) scaled per tet by
    /// `scale` (dimensionless, one per tet).
    pub fn new(mesh: &TetMesh, modulus: f64, scale: &[f64]) -> Self {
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
                scale[t] * modulus * mesh.tet_volume(t) / spread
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
        polar_rotation(&self.deformation(x, t), guess)
    }

    /// One step of the polar iteration from `rotation` towards polar(A_t(x))
    /// ([`polar_rotation_step`]).
    pub fn rotation_step(
        &self,
        x: &[Vector3<f64>],
        t: usize,
        rotation: &Matrix3<f64>,
    ) -> Matrix3<f64> {
        polar_rotation_step(&self.deformation(x, t), rotation)
    }

    /// A_t = Σ_i (x_i − c_t) q_iᵀ = Σ_i x_i q_iᵀ (m²; Σ_i q_i = 0).
    #[inline]
    fn deformation(&self, x: &[Vector3<f64>], t: usize) -> Matrix3<f64> {
        let mut a = Matrix3::zeros();
        for (v, q) in self.tets[t].iter().zip(&self.rest_offsets[t]) {
            a += x[*v] * q.transpose();
        }
        a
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

    /// k_t R_t q_{t,i} (N) for the tet's four vertices: the pull of the rotated rest shape, the
    /// part of ∂E_t/∂x_i that does not depend on x while R_t is held.
    pub fn rest_forces(&self, t: usize, rotation: &Matrix3<f64>) -> [Vector3<f64>; 4] {
        let k = self.stiffness[t];
        self.rest_offsets[t].map(|q| rotation * q * k)
    }

    /// The 4×4 blocks (N/m) of the tet's Hessian at `x` with `rotation` = polar(A_t(x)),
    /// including the derivative of the rotation. With `projected`, G⁻¹ is replaced by the Z that
    /// makes the element Hessian the nearest positive semi-definite one: on the 9-dim space of
    /// non-translating motions the Hessian is k (I − Bᵀ G⁻¹ B), B = [P_1ᵀ … P_4ᵀ], whose
    /// non-trivial eigenvalues are k (1 − λ_a) with λ_a = eig(G^{-½} C G^{-½}), C = B Bᵀ =
    /// Σ(|q|² I − q qᵀ); clamping λ_a at 1 gives Z = G^{-½} V diag(min(1, 1/λ_a)) Vᵀ G^{-½}
    /// (Z = 0 where G is not positive definite, an inverted tet).
    pub fn hessian(
        &self,
        x: &[Vector3<f64>],
        t: usize,
        rotation: &Matrix3<f64>,
        projected: bool,
    ) -> [[Matrix3<f64>; 4]; 4] {
        let q = &self.rest_offsets[t];
        let s = rotation.transpose() * self.deformation(x, t);
        let s = (s + s.transpose()) * 0.5;
        let g = Matrix3::identity() * s.trace() - s;
        let z = if projected {
            projected_curvature(&g, q)
        } else {
            g.try_inverse().unwrap_or_else(Matrix3::zeros)
        };
        let p = q.map(|qi| rotation * qi.cross_matrix());
        let k = self.stiffness[t];
        let mut blocks = [[Matrix3::zeros(); 4]; 4];
        // The element Hessian is symmetric: compute j ≥ i, mirror the rest.
        for i in 0..4 {
            let pz = p[i] * z;
            for j in i..4 {
                let delta = if i == j { 0.75 } else { -0.25 };
                blocks[i][j] = (Matrix3::identity() * delta - pz * p[j].transpose()) * k;
                if j > i {
                    blocks[j][i] = blocks[i][j].transpose();
                }
            }
        }
        blocks
    }

    /// ∂²E_t/∂x_i² with R_t held fixed: k_t Σ_l (δ_li − ¼)² I = ¾ k_t I. It bounds the exact
    /// block from above (R_t minimises E_t), so Gauss–Seidel steps with it do not overshoot.
    pub fn vertex_block(&self, t: usize) -> Matrix3<f64> {
        Matrix3::identity() * (0.75 * self.stiffness[t])
    }
}

/// Z of [`ShapeMatchingConstraints::hessian`] for the projected Hessian: with G = L Lᵀ
/// (Cholesky) and C = Σ(|q_i|²I − q_i q_iᵀ), the eigenvalues λ of L⁻¹CL⁻ᵀ (those of
/// G^{-½}CG^{-½}, docs/decisions.md) above 1 are clamped to 1/λ: Z = L⁻ᵀ W Λ' Wᵀ L⁻¹ — one
/// 3×3 eigenproblem besides the Cholesky. Zero where G is not positive definite.
fn projected_curvature(g: &Matrix3<f64>, q: &[Vector3<f64>; 4]) -> Matrix3<f64> {
    let spread: Matrix3<f64> = q.iter().map(|qi| qi * qi.transpose()).sum();
    let c = Matrix3::identity() * spread.trace() - spread;
    // Fast path: λ_max ≤ 1 ⇔ G − C ⪰ 0, and then the exact Hessian is already PSD.
    let slack = Matrix3::identity() * (1e-12 * g.trace().abs());
    if (g - c + slack).cholesky().is_some() {
        return g.try_inverse().unwrap_or_else(Matrix3::zeros);
    }
    let Some(l_inv) = g.cholesky().and_then(|l| l.l().try_inverse()) else {
        return Matrix3::zeros();
    };
    let (eigenvalues, eigenvectors) = symmetric_eigen(&(l_inv * c * l_inv.transpose()));
    let clamp = eigenvalues.map(|l| if l > 1.0 { 1.0 / l } else { 1.0 });
    let w = l_inv.transpose() * eigenvectors;
    w * Matrix3::from_diagonal(&clamp) * w.transpose()
}

#[inline]
fn centroid(x: &[Vector3<f64>], tet: &[usize; 4]) -> Vector3<f64> {
    (x[tet[0]] + x[tet[1]] + x[tet[2]] + x[tet[3]]) / 4.0
}
