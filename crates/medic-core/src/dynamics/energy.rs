//! The elastic energy of DESIGN.md §3 (paper Eq. 1, ½ Cᵀ K C): its value, analytic gradient,
//! per-tet Hessian blocks, per-vertex Gauss–Seidel blocks, and the dimensionless residual.
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::adjacency::Adjacency;
use super::constraints::{DistanceConstraints, ShapeMatchingConstraints, VolumeConstraints};
use super::Material;
use crate::float::max_keeping_nan;
use crate::mesh::TetMesh;

/// E(x) = ½ Σ_e k_e C_e² + ½ Σ_t k_t Σ_i |C_{t,i}|² + ½ Σ_t k^v_t (V_t − V_t⁰)² over a mesh.
#[derive(Debug, Clone)]
pub struct ElasticEnergy {
    /// Edge-length terms.
    pub distance: DistanceConstraints,
    /// Per-tet shape-matching terms.
    pub shape: ShapeMatchingConstraints,
    /// Per-tet volume terms; `None` for a volume modulus of 0 (the paper's model).
    pub volume: Option<VolumeConstraints>,
    adjacency: Adjacency,
    /// Per vertex, Σ over its tets of the shape-matching block's factor ¾ k_t (N/m): the
    /// Gauss–Seidel block's constant part ([`ShapeMatchingConstraints::vertex_block`]).
    shape_block: Vec<f64>,
    /// Per edge (i, j), Σ over the tets containing it of k_t / 4 (N/m): the shape-matching
    /// gradient at R held is Σ_t k_t (x_v − c_t) − Σ_t k_t R_t q_{t,v}, and since
    /// x_v − c_t = −¼ Σ_{u ∈ t, u ≠ v} (x_u − x_v), its first part is Σ_u w_vu (x_v − x_u) over
    /// the edges at v: one neighbour per edge instead of four vertices per tet.
    shape_edge_weight: Vec<f64>,
    characteristic_force: f64,
}

impl ElasticEnergy {
    /// Builds the terms of `mesh` with `material` and a per-tet stiffness factor `scale`
    /// (dimensionless, one per tet: a spatial stiffness field), both validated by the caller.
    pub fn new(mesh: &TetMesh, material: &Material, scale: &[f64]) -> Self {
        let edge = mesh.mean_edge_length();
        let shape = ShapeMatchingConstraints::new(mesh, material.shape_modulus, scale);
        let adjacency = Adjacency::new(mesh);
        let shape_block = (0..mesh.n_vertices())
            .map(|v| {
                adjacency
                    .tets(v)
                    .iter()
                    .map(|&(t, _)| shape.vertex_block(t)[(0, 0)])
                    .sum()
            })
            .collect();
        let mut shape_edge_weight = vec![0.0; mesh.edges().len()];
        for (t, k) in shape.stiffness.iter().enumerate() {
            for e in mesh.tet_edges(t) {
                shape_edge_weight[e] += 0.25 * k;
            }
        }
        let volume = (material.volume_modulus > 0.0)
            .then(|| VolumeConstraints::new(mesh, material.volume_modulus, scale));
        Self {
            distance: DistanceConstraints::new(mesh, material.distance_modulus, scale),
            shape,
            volume,
            adjacency,
            shape_block,
            shape_edge_weight,
            characteristic_force: (material.distance_modulus
                + material.shape_modulus
                + material.volume_modulus)
                * edge
                * edge,
        }
    }

    /// F = (E_d + E_s + E_v) · L̄² (N), L̄ the mean rest edge length: the force that strains
    /// an edge by 100 %. Residuals are gradients divided by F.
    pub fn characteristic_force(&self) -> f64 {
        self.characteristic_force
    }

    /// Vertex incidence lists.
    pub(super) fn adjacency(&self) -> &Adjacency {
        &self.adjacency
    }

    /// Updates `rotations` (one per tet, used as warm starts) to polar(A_t(x)).
    pub fn update_rotations(&self, x: &[Vector3<f64>], rotations: &mut [Matrix3<f64>]) {
        rotations
            .par_iter_mut()
            .with_min_len(128)
            .enumerate()
            .for_each(|(t, r)| *r = self.shape.rotation(x, t, r));
    }

    /// Moves each of `rotations` one polar-iteration step towards polar(A_t(x))
    /// ([`super::polar_rotation_step`]): cheaper than [`ElasticEnergy::update_rotations`] and as
    /// good where A_t changes little between calls. `rest_forces` become theirs
    /// ([`ElasticEnergy::rest_forces`]).
    pub fn step_rotations(
        &self,
        x: &[Vector3<f64>],
        rotations: &mut [Matrix3<f64>],
        rest_forces: &mut [[Vector3<f64>; 4]],
    ) {
        rotations
            .par_iter_mut()
            .zip(rest_forces.par_iter_mut())
            .with_min_len(128)
            .enumerate()
            .for_each(|(t, (r, forces))| {
                *r = self.shape.rotation_step(x, t, r);
                *forces = self.shape.rest_forces(t, r);
            });
    }

    /// k_t R_t q_{t,i} per tet (N, [`ShapeMatchingConstraints::rest_forces`]): the part of the
    /// shape-matching gradient that [`ElasticEnergy::vertex_step`] takes as given while the
    /// rotations are held.
    pub fn rest_forces(&self, rotations: &[Matrix3<f64>]) -> Vec<[Vector3<f64>; 4]> {
        rotations
            .par_iter()
            .with_min_len(128)
            .enumerate()
            .map(|(t, r)| self.shape.rest_forces(t, r))
            .collect()
    }

    /// E(x) (J), with `rotations` = polar(A_t(x)).
    pub fn value(&self, x: &[Vector3<f64>], rotations: &[Matrix3<f64>]) -> f64 {
        // Per-term values in parallel, summed in a fixed order: the same for any thread count.
        let edges: Vec<f64> = (0..self.distance.edges.len())
            .into_par_iter()
            .map(|e| self.distance.energy(x, e))
            .collect();
        let tets: Vec<f64> = (0..self.shape.tets.len())
            .into_par_iter()
            .map(|t| self.tet_energy(x, t, &rotations[t]))
            .collect();
        edges.iter().sum::<f64>() + tets.iter().sum::<f64>()
    }

    /// The energy (J) of tet t's terms (shape matching, and volume where present), with
    /// `rotation` = polar(A_t(x)).
    pub fn tet_energy(&self, x: &[Vector3<f64>], t: usize, rotation: &Matrix3<f64>) -> f64 {
        let volume = self.volume.as_ref().map_or(0.0, |v| v.energy(x, t));
        self.shape.energy(x, t, rotation) + volume
    }

    /// Adds `scale` × the gradient (N) of tet t's terms to `gradient` (rows per vertex), with
    /// `rotation` = polar(A_t(x)): ∂E_t/∂x_i = k_t C_{t,i} for shape matching (R_t minimises
    /// E_t), plus the volume term's.
    pub fn add_tet_gradient(
        &self,
        x: &[Vector3<f64>],
        t: usize,
        rotation: &Matrix3<f64>,
        scale: f64,
        gradient: &mut [Vector3<f64>],
    ) {
        let tet = &self.shape.tets[t];
        let k = scale * self.shape.stiffness[t];
        for (c, &v) in self.shape.values(x, t, rotation).iter().zip(tet) {
            gradient[v] += c * k;
        }
        if let Some(volume) = &self.volume {
            for (g, &v) in volume.gradient(x, t).iter().zip(tet) {
                gradient[v] += g * scale;
            }
        }
    }

    /// The 4×4 blocks (N/m) of tet t's Hessian (shape matching with the rotation's derivative,
    /// plus the volume term), exact or, with `projected`, each term's PSD surrogate.
    pub fn tet_hessian(
        &self,
        x: &[Vector3<f64>],
        t: usize,
        rotation: &Matrix3<f64>,
        projected: bool,
    ) -> [[Matrix3<f64>; 4]; 4] {
        let mut blocks = self.shape.hessian(x, t, rotation, projected);
        if let Some(volume) = &self.volume {
            let extra = volume.hessian(x, t, projected);
            for (row, extra_row) in blocks.iter_mut().zip(&extra) {
                for (block, extra_block) in row.iter_mut().zip(extra_row) {
                    *block += extra_block;
                }
            }
        }
        blocks
    }

    /// ∂E/∂x_v (N) with the rotations held as their `rest_forces`
    /// ([`ElasticEnergy::rest_forces`]): per edge at v its distance gradient and shape-matching
    /// term, minus v's rest forces — the same sums as [`ElasticEnergy::vertex_step`]'s.
    fn vertex_gradient(
        &self,
        x: &[Vector3<f64>],
        rest_forces: &[[Vector3<f64>; 4]],
        v: usize,
    ) -> Vector3<f64> {
        let mut g = -self.rest_force_sum(rest_forces, v);
        for &(e, sign) in self.adjacency.edges(v) {
            g += self.distance.gradient(x, e) * sign + self.shape_edge_term(x, e, sign);
        }
        if let Some(volume) = &self.volume {
            for &(t, local) in self.adjacency.tets(v) {
                g += volume.vertex_gradient(x, t, local);
            }
        }
        g
    }

    /// Σ over v's tets of k_t R_t q_{t,v} (N): the rest forces acting at v.
    fn rest_force_sum(&self, rest_forces: &[[Vector3<f64>; 4]], v: usize) -> Vector3<f64> {
        self.adjacency
            .tets(v)
            .iter()
            .map(|&(t, local)| rest_forces[t][local])
            .sum()
    }

    /// The shape-matching gradient's part along edge e = (i, j) at its `sign` end:
    /// w_e (x_v − x_u), with x_v − x_u = sign · (x_i − x_j) (see `shape_edge_weight`).
    #[inline]
    fn shape_edge_term(&self, x: &[Vector3<f64>], e: usize, sign: f64) -> Vector3<f64> {
        let [i, j] = self.distance.edges[e];
        (x[i] - x[j]) * (sign * self.shape_edge_weight[e])
    }

    /// ∂E/∂x (N), one row per vertex (all vertices, constrained ones included).
    pub fn gradient(&self, x: &[Vector3<f64>], rotations: &[Matrix3<f64>]) -> Vec<Vector3<f64>> {
        let rest_forces = self.rest_forces(rotations);
        (0..x.len())
            .into_par_iter()
            .map(|v| self.vertex_gradient(x, &rest_forces, v))
            .collect()
    }

    /// The block Gauss–Seidel step of vertex v, −B⁻¹ ∂E/∂x_v with B the positive definite
    /// 3×3 block of [`DistanceConstraints::hessian_block`] (projected),
    /// [`ShapeMatchingConstraints::vertex_block`] and [`VolumeConstraints::vertex_block`] (exact:
    /// the volume is linear in each vertex), and the gradient ∂E/∂x_v (N) it came from,
    /// with the rotations held as their `rest_forces` ([`ElasticEnergy::rest_forces`]). The
    /// shape-matching part is summed over v's edges (see `shape_edge_weight`), as in
    /// [`ElasticEnergy::gradient`].
    pub fn vertex_step(
        &self,
        x: &[Vector3<f64>],
        rest_forces: &[[Vector3<f64>; 4]],
        v: usize,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let mut block = Matrix3::identity() * self.shape_block[v];
        let mut g = -self.rest_force_sum(rest_forces, v);
        for &(e, sign) in self.adjacency.edges(v) {
            let (edge_gradient, edge_block) = self.distance.gradient_and_block(x, e, true);
            g += edge_gradient * sign + self.shape_edge_term(x, e, sign);
            block += edge_block;
        }
        if let Some(volume) = &self.volume {
            for &(t, local) in self.adjacency.tets(v) {
                g += volume.vertex_gradient(x, t, local);
                block += volume.vertex_block(x, t, local);
            }
        }
        let regularised = |b: Matrix3<f64>| b + Matrix3::identity() * (1e-9 * b.trace() / 3.0);
        let cholesky = block
            .cholesky()
            .or_else(|| regularised(block).cholesky())
            .expect("vertex block is positive semi-definite with positive trace");
        (-cholesky.solve(&g), g)
    }

    /// max_v |∂E/∂x_v| / F over the vertices `free` (0 when there are none).
    pub fn residual(&self, x: &[Vector3<f64>], rotations: &[Matrix3<f64>], free: &[usize]) -> f64 {
        let rest_forces = self.rest_forces(rotations);
        free.par_iter()
            .with_min_len(128)
            .map(|&v| self.vertex_gradient(x, &rest_forces, v).norm())
            .reduce(|| 0.0, max_keeping_nan)
            / self.characteristic_force
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::mesh::box_mesh;

    fn deformed_state(mesh: &TetMesh) -> Vec<Vector3<f64>> {
        // A smooth twist and stretch plus a deterministic pseudo-random jitter (~0.3 mm).
        mesh.vertices()
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let jitter = |k: usize| ((i * 7919 + k * 104729) % 1000) as f64 / 1000.0 - 0.5;
                let angle = 8.0 * v.z;
                Vector3::new(
                    v.x * angle.cos() - v.y * angle.sin() + 6e-4 * jitter(0),
                    v.x * angle.sin() + v.y * angle.cos() + 6e-4 * jitter(1),
                    1.1 * v.z + 6e-4 * jitter(2),
                )
            })
            .collect()
    }

    fn energy_at(energy: &ElasticEnergy, x: &[Vector3<f64>]) -> f64 {
        let mut rotations = vec![Matrix3::identity(); energy.shape.tets.len()];
        energy.update_rotations(x, &mut rotations);
        energy.value(x, &rotations)
    }

    /// A 20 × 15 × 10 mm box with a spatial stiffness field (as the simulated world's truth
    /// tissue has), its energy and a deformed state (twisted, stretched, jittered ≈0.3 mm).
    pub(crate) fn deformed_box() -> (TetMesh, ElasticEnergy, Vec<Vector3<f64>>) {
        let mesh = box_mesh([0.02, 0.015, 0.01], 0.005).unwrap();
        let material = Material {
            distance_modulus: 3e3,
            shape_modulus: 7e3,
            volume_modulus: 4e3,
        };
        let field: Vec<f64> = (0..mesh.tets().len())
            .map(|t| 1.0 + 0.3 * (t as f64 * 0.7).sin())
            .collect();
        let x = deformed_state(&mesh);
        let energy = ElasticEnergy::new(&mesh, &material, &field);
        (mesh, energy, x)
    }

    /// The largest |numeric − analytic| over every coordinate, relative to the largest
    /// |analytic|, with the numeric gradient by central differences of the energy (h = 0.1 µm).
    fn relative_error_to_central_differences(
        energy: &ElasticEnergy,
        x: &[Vector3<f64>],
        analytic: &[Vector3<f64>],
    ) -> f64 {
        let h = 1e-7;
        let mut error = 0.0f64;
        let mut scale = 0.0f64;
        for v in 0..x.len() {
            for k in 0..3 {
                let (mut plus, mut minus) = (x.to_vec(), x.to_vec());
                plus[v][k] += h;
                minus[v][k] -= h;
                let numeric = (energy_at(energy, &plus) - energy_at(energy, &minus)) / (2.0 * h);
                error = error.max((numeric - analytic[v][k]).abs());
                scale = scale.max(analytic[v][k].abs());
            }
        }
        error / scale
    }

    #[test]
    fn gradient_matches_central_differences() {
        let (_, energy, x) = deformed_box();
        let mut rotations = vec![Matrix3::identity(); energy.shape.tets.len()];
        energy.update_rotations(&x, &mut rotations);
        let error =
            relative_error_to_central_differences(&energy, &x, &energy.gradient(&x, &rotations));
        println!("gradient vs central differences: relative error {error:e}");
        assert!(error <= 1e-6, "relative gradient error {error:e}");
    }

    #[test]
    fn gauss_seidel_gradient_matches_central_differences() {
        // vertex_step sums the shape-matching part over edges, not tets (shape_edge_weight).
        let (_, energy, x) = deformed_box();
        let mut rotations = vec![Matrix3::identity(); energy.shape.tets.len()];
        energy.update_rotations(&x, &mut rotations);
        let rest_forces = energy.rest_forces(&rotations);
        let swept: Vec<Vector3<f64>> = (0..x.len())
            .map(|v| energy.vertex_step(&x, &rest_forces, v).1)
            .collect();
        let error = relative_error_to_central_differences(&energy, &x, &swept);
        println!("Gauss-Seidel gradient vs central differences: relative error {error:e}");
        assert!(error <= 1e-6, "relative gradient error {error:e}");
        let gradient = energy.gradient(&x, &rotations);
        let scale = gradient.iter().map(|g| g.norm()).fold(0.0, f64::max);
        let rounding = swept
            .iter()
            .zip(&gradient)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(rounding <= 1e-12 * scale, "{rounding:e} against {scale:e}");
    }

    #[test]
    fn energy_is_invariant_under_rigid_motion() {
        let mesh = box_mesh([0.02, 0.015, 0.01], 0.005).unwrap();
        let energy = ElasticEnergy::new(&mesh, &Material::default(), &vec![1.0; mesh.tets().len()]);
        let rotation = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.2);
        let moved: Vec<Vector3<f64>> = mesh
            .vertices()
            .iter()
            .map(|v| rotation * v + Vector3::new(0.01, -0.02, 0.03))
            .collect();
        let value = energy_at(&energy, &moved);
        assert!(value.abs() <= 1e-20, "rigid motion has energy {value:e} J");
    }
}
