//! Per-tet volume constraints (the XPBD volume constraint of Macklin et al. 2016):
//! C_t = V_t(x) − V_t⁰ with k_t = E_v / V_t⁰, so E_t = ½ k_t C_t² = ½ E_v V_t⁰ (J_t − 1)²,
//! J_t = V_t / V_t⁰ — the energy of a volume change per unit rest volume, which the distance and
//! shape-matching terms lack: without it a pushed tet inverts at little cost.
//!
//! With a = x₁ − x₀, b = x₂ − x₀, c = x₃ − x₀ and V = a·(b × c) / 6, the gradient is
//! ∂V/∂x₁ = (b × c)/6, ∂V/∂x₂ = (c × a)/6, ∂V/∂x₃ = (a × b)/6, ∂V/∂x₀ = −(the three); V is
//! linear in each vertex, so its Hessian has zero diagonal blocks and off-diagonal blocks
//! ∂²V/∂x₁∂x₂ = −[c]×/6, ∂²V/∂x₁∂x₃ = [b]×/6, ∂²V/∂x₂∂x₃ = −[a]×/6 (those with x₀ follow from
//! ∂/∂x₀ = −Σ ∂/∂x_i). The energy's Hessian is k (∇V ∇Vᵀ + C ∇²V).
use nalgebra::{Matrix3, Vector3};

use crate::mesh::TetMesh;

/// One volume constraint per tet.
#[derive(Debug, Clone)]
pub struct VolumeConstraints {
    /// Tets, as `TetMesh::tets`.
    pub tets: Vec<[usize; 4]>,
    /// Rest volumes V⁰ (m³).
    pub rest_volume: Vec<f64>,
    /// Stiffnesses k_t = E_v / V_t⁰ (N/m⁵, so that ½ k C² is in J).
    pub stiffness: Vec<f64>,
}

impl VolumeConstraints {
    /// Rest data and stiffnesses for a mesh and a volume modulus `modulus` (Pa) scaled per tet
    /// by `scale` (dimensionless, one per tet).
    pub fn new(mesh: &TetMesh, modulus: f64, scale: &[f64]) -> Self {
        let tets = mesh.tets().to_vec();
        let rest_volume: Vec<f64> = (0..tets.len()).map(|t| mesh.tet_volume(t)).collect();
        let stiffness = rest_volume
            .iter()
            .zip(scale)
            .map(|(v, s)| s * modulus / v)
            .collect();
        Self {
            tets,
            rest_volume,
            stiffness,
        }
    }

    /// The signed volume V_t(x) (m³): positive for the rest orientation.
    pub fn volume(&self, x: &[Vector3<f64>], t: usize) -> f64 {
        let [a, b, c] = self.edges(x, t);
        a.dot(&b.cross(&c)) / 6.0
    }

    /// C_t(x) = V_t(x) − V_t⁰ (m³).
    pub fn value(&self, x: &[Vector3<f64>], t: usize) -> f64 {
        self.volume(x, t) - self.rest_volume[t]
    }

    /// ½ k C² (J).
    pub fn energy(&self, x: &[Vector3<f64>], t: usize) -> f64 {
        0.5 * self.stiffness[t] * self.value(x, t).powi(2)
    }

    /// ∂(½kC²)/∂x_i (N) for the tet's four vertices.
    pub fn gradient(&self, x: &[Vector3<f64>], t: usize) -> [Vector3<f64>; 4] {
        let force = self.stiffness[t] * self.value(x, t);
        self.volume_gradient(x, t).map(|g| g * force)
    }

    /// ∂(½kC²)/∂x_v (N) for the tet's local vertex `local` alone.
    pub fn vertex_gradient(&self, x: &[Vector3<f64>], t: usize, local: usize) -> Vector3<f64> {
        let [a, b, c] = self.edges(x, t);
        let force = self.stiffness[t] * (a.dot(&b.cross(&c)) / 6.0 - self.rest_volume[t]);
        let g = match local {
            1 => b.cross(&c),
            2 => c.cross(&a),
            3 => a.cross(&b),
            _ => -(b.cross(&c) + c.cross(&a) + a.cross(&b)),
        };
        g * (force / 6.0)
    }

    /// The 3×3 block ∂²(½kC²)/∂x_v² of local vertex `local`: k ∇_vV ∇_vVᵀ (V is linear in each
    /// vertex), positive semi-definite.
    pub fn vertex_block(&self, x: &[Vector3<f64>], t: usize, local: usize) -> Matrix3<f64> {
        let g = self.volume_gradient(x, t)[local];
        g * g.transpose() * self.stiffness[t]
    }

    /// The 4×4 blocks (N/m) of the tet's Hessian k (∇V ∇Vᵀ + C ∇²V). With `projected`, the
    /// Gauss–Newton part k ∇V ∇Vᵀ alone: positive semi-definite (though not the nearest such
    /// matrix), as Newton's preconditioner and the loop's fall-back need.
    pub fn hessian(&self, x: &[Vector3<f64>], t: usize, projected: bool) -> [[Matrix3<f64>; 4]; 4] {
        let k = self.stiffness[t];
        let g = self.volume_gradient(x, t);
        let gauss_newton = g.map(|gi| g.map(|gj| gi * gj.transpose() * k));
        if projected {
            return gauss_newton;
        }
        let curvature = volume_curvature(&self.edges(x, t));
        let kc = k * self.value(x, t);
        std::array::from_fn(|i| std::array::from_fn(|j| gauss_newton[i][j] + curvature[i][j] * kc))
    }

    /// ∂V/∂x_i (m²) for the tet's four vertices.
    fn volume_gradient(&self, x: &[Vector3<f64>], t: usize) -> [Vector3<f64>; 4] {
        let [a, b, c] = self.edges(x, t);
        let (g1, g2, g3) = (b.cross(&c) / 6.0, c.cross(&a) / 6.0, a.cross(&b) / 6.0);
        [-(g1 + g2 + g3), g1, g2, g3]
    }

    /// a = x₁ − x₀, b = x₂ − x₀, c = x₃ − x₀ (m).
    #[inline]
    fn edges(&self, x: &[Vector3<f64>], t: usize) -> [Vector3<f64>; 3] {
        let [v0, v1, v2, v3] = self.tets[t];
        [x[v1] - x[v0], x[v2] - x[v0], x[v3] - x[v0]]
    }
}

/// The blocks ∂²V/∂x_i∂x_j (m) of a tet with edges [a, b, c] from its vertex 0.
fn volume_curvature(&[a, b, c]: &[Vector3<f64>; 3]) -> [[Matrix3<f64>; 4]; 4] {
    let h12 = -c.cross_matrix() / 6.0;
    let h13 = b.cross_matrix() / 6.0;
    let h23 = -a.cross_matrix() / 6.0;
    let (h21, h31, h32) = (h12.transpose(), h13.transpose(), h23.transpose());
    // ∂/∂x₀ = −(∂/∂x₁ + ∂/∂x₂ + ∂/∂x₃), and ∂²V/∂x_i² = 0.
    let h01 = -(h21 + h31);
    let h02 = -(h12 + h32);
    let h03 = -(h13 + h23);
    let h00 = -(h01 + h02 + h03);
    let zero = Matrix3::zeros();
    [
        [h00, h01, h02, h03],
        [h01.transpose(), zero, h12, h13],
        [h02.transpose(), h21, zero, h23],
        [h03.transpose(), h31, h32, zero],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::box_mesh;

    /// A 10 mm box with its vertices moved by a smooth shear and a jitter (~0.3 mm).
    fn deformed() -> (VolumeConstraints, Vec<Vector3<f64>>) {
        let mesh = box_mesh([0.01, 0.01, 0.01], 0.005).unwrap();
        let scale: Vec<f64> = (0..mesh.tets().len())
            .map(|t| 1.0 + 0.2 * (t as f64).sin())
            .collect();
        let constraints = VolumeConstraints::new(&mesh, 2e4, &scale);
        let x = mesh
            .vertices()
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let jitter = |k: usize| ((i * 7919 + k * 104729) % 1000) as f64 / 1000.0 - 0.5;
                Vector3::new(
                    v.x + 0.3 * v.z + 6e-4 * jitter(0),
                    v.y + 6e-4 * jitter(1),
                    0.8 * v.z + 6e-4 * jitter(2),
                )
            })
            .collect();
        (constraints, x)
    }

    #[test]
    fn gradient_and_hessian_match_central_differences() {
        let (constraints, x) = deformed();
        let h = 1e-7;
        for t in [0, 3, 7] {
            let tet = constraints.tets[t];
            let gradient = constraints.gradient(&x, t);
            let hessian = constraints.hessian(&x, t, false);
            let (mut g_error, mut g_scale, mut h_error, mut h_scale) =
                (0.0f64, 0.0f64, 0.0f64, 0.0f64);
            for j in 0..4 {
                for a in 0..3 {
                    let (mut plus, mut minus) = (x.clone(), x.clone());
                    plus[tet[j]][a] += h;
                    minus[tet[j]][a] -= h;
                    let numeric =
                        (constraints.energy(&plus, t) - constraints.energy(&minus, t)) / (2.0 * h);
                    g_error = g_error.max((numeric - gradient[j][a]).abs());
                    g_scale = g_scale.max(gradient[j][a].abs());
                    let (gp, gm) = (
                        constraints.gradient(&plus, t),
                        constraints.gradient(&minus, t),
                    );
                    for i in 0..4 {
                        let column = (gp[i] - gm[i]) / (2.0 * h);
                        for b in 0..3 {
                            h_error = h_error.max((column[b] - hessian[i][j][(b, a)]).abs());
                            h_scale = h_scale.max(hessian[i][j][(b, a)].abs());
                        }
                    }
                }
            }
            assert!(
                g_error <= 1e-6 * g_scale,
                "tet {t}: gradient {:e}",
                g_error / g_scale
            );
            assert!(
                h_error <= 1e-6 * h_scale,
                "tet {t}: Hessian {:e}",
                h_error / h_scale
            );
            for (local, expected) in gradient.iter().enumerate() {
                let single = constraints.vertex_gradient(&x, t, local);
                assert!((single - expected).norm() <= 1e-12 * g_scale);
            }
        }
    }

    #[test]
    fn rest_state_has_no_energy_and_a_rank_one_hessian() {
        let mesh = box_mesh([0.01, 0.01, 0.01], 0.005).unwrap();
        let constraints = VolumeConstraints::new(&mesh, 2e4, &vec![1.0; mesh.tets().len()]);
        let x = mesh.vertices();
        for t in 0..mesh.tets().len() {
            assert!(constraints.volume(x, t) > 0.0);
            assert!(constraints.energy(x, t).abs() <= 1e-30);
            // At rest C = 0: the exact Hessian is its Gauss–Newton part.
            let (exact, projected) = (
                constraints.hessian(x, t, false),
                constraints.hessian(x, t, true),
            );
            for i in 0..4 {
                for j in 0..4 {
                    assert!((exact[i][j] - projected[i][j]).abs().max() <= 1e-18);
                }
            }
        }
    }

    #[test]
    fn an_inverted_tet_costs_its_rest_volume_squared() {
        // Mirroring a tet through a face plane flips the sign of V: C = −2 V⁰.
        let mesh = box_mesh([0.005, 0.005, 0.005], 0.005).unwrap();
        let constraints = VolumeConstraints::new(&mesh, 1e4, &vec![1.0; mesh.tets().len()]);
        let mirrored: Vec<Vector3<f64>> = mesh
            .vertices()
            .iter()
            .map(|v| Vector3::new(v.x, v.y, -v.z))
            .collect();
        for t in 0..mesh.tets().len() {
            let rest = constraints.rest_volume[t];
            assert!((constraints.volume(&mirrored, t) + rest).abs() <= 1e-12 * rest);
            let expected = 0.5 * 1e4 / rest * (2.0 * rest).powi(2);
            assert!((constraints.energy(&mirrored, t) - expected).abs() <= 1e-9 * expected);
        }
    }
}
