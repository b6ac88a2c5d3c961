//! Newton's local step (DESIGN.md §3 "Forward model"; docs/decisions.md): Newton's step on the
//! few vertices that still hold the residual, the others held. After the first full step of a
//! registered solve, tens of the model's vertices are still above the tolerance; most belong to
//! nearly inverted tets, where the exact Hessian's rotation term (G⁻¹, eigenvalues 1/(σᵢ + σⱼ))
//! changes fastest, so the full step's quadratic model served them worst. The step assembles
//! the exact Hessian of the terms touching those vertices afresh at the current state (a dense
//! block, three DOFs per vertex) and judges the step by the energy change of those terms alone:
//! its cost grows with the vertices, not with the mesh.
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use nalgebra::{Matrix3, Vector3};

use super::newton::{NewtonProblem, ACCEPT};
use super::SolverParams;
use crate::diff::Curvature;

/// A local step is tried where the residual is at most this many times the tolerance, ...
const LOCAL_REACH: f64 = 200.0;
/// ... on the vertices whose residual exceeds this share of the tolerance, ...
const LOCAL_SHARE: f64 = 0.5;
/// ... when there are at most this many of them (a dense Cholesky of 3 × as many DOFs).
const LOCAL_MAX_VERTICES: usize = 96;

/// The state after an accepted local step.
pub(super) struct LocalStep {
    /// The moved state.
    pub x: Vec<Vector3<f64>>,
    /// polar(A_t) at it (changed on the tets at the moved vertices only).
    pub rotations: Vec<Matrix3<f64>>,
    /// How much lower the total energy is (J, > 0).
    pub decrease: f64,
    /// ∂(total energy)/∂x (N) at it, one row per vertex: the gradient before, updated on the
    /// patch's terms.
    pub gradient: Vec<Vector3<f64>>,
}

/// The terms of the energy that touch a set of vertices.
struct Patch {
    /// The vertices, and each vertex's position among them (`usize::MAX`: not in the patch).
    vertices: Vec<usize>,
    index: Vec<usize>,
    tets: Vec<usize>,
    edges: Vec<usize>,
    /// The attachment terms with a vertex in the patch.
    attachments: Vec<usize>,
}

impl Patch {
    fn new(problem: &NewtonProblem, vertices: Vec<usize>, n_vertices: usize) -> Self {
        let adjacency = problem.energy.adjacency();
        let mut index = vec![usize::MAX; n_vertices];
        for (i, &v) in vertices.iter().enumerate() {
            index[v] = i;
        }
        let tets = sorted_unique(
            vertices
                .iter()
                .flat_map(|&v| adjacency.tets(v).iter().map(|&(t, _)| t)),
        );
        let edges = sorted_unique(
            vertices
                .iter()
                .flat_map(|&v| adjacency.edges(v).iter().map(|&(e, _)| e)),
        );
        let attachments = problem.attachments.map_or_else(Vec::new, |a| {
            (0..a.terms().len())
                .filter(|&t| {
                    a.terms()[t]
                        .vertices
                        .iter()
                        .any(|&v| index[v] != usize::MAX)
                })
                .collect()
        });
        Self {
            vertices,
            index,
            tets,
            edges,
            attachments,
        }
    }

    /// The Hessian (N/m) of the total energy on the patch's DOFs (vertex-major, x y z), exact
    /// or with each element's block PSD-projected.
    fn hessian(
        &self,
        problem: &NewtonProblem,
        x: &[Vector3<f64>],
        rotations: &[Matrix3<f64>],
        curvature: Curvature,
    ) -> Mat<f64> {
        let projected = curvature == Curvature::Projected;
        let n = 3 * self.vertices.len();
        let mut h = Mat::<f64>::zeros(n, n);
        let mut add = |a: usize, b: usize, block: &Matrix3<f64>| {
            let (i, j) = (self.index[a], self.index[b]);
            if i == usize::MAX || j == usize::MAX {
                return;
            }
            for r in 0..3 {
                for c in 0..3 {
                    h[(3 * i + r, 3 * j + c)] += block[(r, c)];
                }
            }
        };
        let energy = problem.energy;
        for &t in &self.tets {
            let blocks = energy.tet_hessian(x, t, &rotations[t], projected);
            let tet = &energy.shape.tets[t];
            for (i, &a) in tet.iter().enumerate() {
                for (j, &b) in tet.iter().enumerate() {
                    add(a, b, &blocks[i][j]);
                }
            }
        }
        let distance = &problem.energy.distance;
        for &e in &self.edges {
            let block = distance.hessian_block(x, e, projected);
            let [a, b] = distance.edges[e];
            add(a, a, &block);
            add(b, b, &block);
            add(a, b, &-block);
            add(b, a, &-block);
        }
        if let Some(attachments) = problem.attachments {
            for &t in &self.attachments {
                attachments.terms()[t].for_each_block(x, &mut add);
            }
        }
        h
    }

    /// Adds `sign` × the gradient (N) of the terms touching the patch at `x` to `gradient`.
    fn add_gradient(
        &self,
        problem: &NewtonProblem,
        x: &[Vector3<f64>],
        rotations: &[Matrix3<f64>],
        sign: f64,
        gradient: &mut [Vector3<f64>],
    ) {
        for &t in &self.tets {
            problem
                .energy
                .add_tet_gradient(x, t, &rotations[t], sign, gradient);
        }
        let distance = &problem.energy.distance;
        for &e in &self.edges {
            let g = distance.gradient(x, e) * sign;
            let [i, j] = distance.edges[e];
            gradient[i] += g;
            gradient[j] -= g;
        }
        if let Some(attachments) = problem.attachments {
            for &t in &self.attachments {
                let term = &attachments.terms()[t];
                for (local, &v) in term.vertices.iter().enumerate() {
                    gradient[v] += term.gradient(x, local) * sign;
                }
            }
        }
    }

    /// The total energy (J) of the terms touching the patch.
    fn energy(
        &self,
        problem: &NewtonProblem,
        x: &[Vector3<f64>],
        rotations: &[Matrix3<f64>],
    ) -> f64 {
        let shape: f64 = self
            .tets
            .iter()
            .map(|&t| problem.energy.tet_energy(x, t, &rotations[t]))
            .sum();
        let distance: f64 = self
            .edges
            .iter()
            .map(|&e| problem.energy.distance.energy(x, e))
            .sum();
        let attachments: f64 = problem.attachments.map_or(0.0, |a| {
            self.attachments
                .iter()
                .map(|&t| a.terms()[t].energy(x))
                .sum()
        });
        shape + distance + attachments
    }
}

/// The distinct items of `items`, sorted.
fn sorted_unique(items: impl Iterator<Item = usize>) -> Vec<usize> {
    let mut all: Vec<usize> = items.collect();
    all.sort_unstable();
    all.dedup();
    all
}

/// Newton's step on the free vertices whose gradient exceeds [`LOCAL_SHARE`] × tolerance × F,
/// the others held; `None` (a full step follows) where the residual is beyond [`LOCAL_REACH`]
/// × tolerance, those vertices are more than [`LOCAL_MAX_VERTICES`], or the step does not lower
/// the energy. Where the exact block is not positive definite, the PSD-projected one gives the
/// step (on the seed-1 phantom push, a full step less in one registered solve of six).
pub(super) fn local_step(
    problem: &NewtonProblem,
    params: &SolverParams,
    x: &[Vector3<f64>],
    rotations: &[Matrix3<f64>],
    gradient: &[Vector3<f64>],
    residual: f64,
) -> Option<LocalStep> {
    if residual > LOCAL_REACH * params.tolerance {
        return None;
    }
    let threshold = LOCAL_SHARE * params.tolerance * problem.energy.characteristic_force();
    let hot: Vec<usize> = problem
        .free
        .iter()
        .copied()
        .filter(|&v| gradient[v].norm() > threshold)
        .collect();
    if hot.is_empty() || hot.len() > LOCAL_MAX_VERTICES {
        return None;
    }
    let patch = Patch::new(problem, hot, x.len());
    let llt = match patch
        .hessian(problem, x, rotations, Curvature::Exact)
        .llt(Side::Lower)
    {
        Ok(llt) => llt,
        Err(_) => patch
            .hessian(problem, x, rotations, Curvature::Projected)
            .llt(Side::Lower)
            .ok()?,
    };
    let g = Mat::<f64>::from_fn(3 * patch.vertices.len(), 1, |i, _| {
        gradient[patch.vertices[i / 3]][i % 3]
    });
    let s = -llt.solve(&g);
    // The quadratic model's decrease at its minimiser: ½ gᵀ H⁻¹ g.
    let predicted = -0.5 * (0..g.nrows()).map(|i| g[(i, 0)] * s[(i, 0)]).sum::<f64>();
    let mut moved = x.to_vec();
    for (i, &v) in patch.vertices.iter().enumerate() {
        moved[v] += Vector3::new(s[(3 * i, 0)], s[(3 * i + 1, 0)], s[(3 * i + 2, 0)]);
    }
    let mut moved_rotations = rotations.to_vec();
    for &t in &patch.tets {
        moved_rotations[t] = problem.energy.shape.rotation(&moved, t, &rotations[t]);
    }
    let decrease =
        patch.energy(problem, x, rotations) - patch.energy(problem, &moved, &moved_rotations);
    if decrease <= ACCEPT * predicted {
        return None;
    }
    let mut moved_gradient = gradient.to_vec();
    patch.add_gradient(problem, x, rotations, -1.0, &mut moved_gradient);
    patch.add_gradient(problem, &moved, &moved_rotations, 1.0, &mut moved_gradient);
    Some(LocalStep {
        x: moved,
        rotations: moved_rotations,
        decrease,
        gradient: moved_gradient,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diff::HessianPattern;
    use crate::dynamics::constraints::{Attachment, Attachments};
    use crate::dynamics::energy::tests::deformed_box;
    use crate::dynamics::ElasticEnergy;
    use crate::mesh::TetMesh;

    /// [`deformed_box`] fixed at the bottom, with an attachment on every top face pulling a
    /// point of it towards a target 1 mm beside the face's first corner.
    struct Scene {
        mesh: TetMesh,
        energy: ElasticEnergy,
        pattern: HessianPattern,
        free: Vec<usize>,
        is_coupled: Vec<bool>,
        attachments: Attachments,
        x: Vec<Vector3<f64>>,
    }

    impl Scene {
        fn new() -> Self {
            let (mesh, energy, x) = deformed_box();
            let is_fixed: Vec<bool> = mesh.vertices().iter().map(|v| v.z == 0.0).collect();
            let pattern = HessianPattern::new(&mesh, &is_fixed).unwrap();
            let free = (0..mesh.n_vertices()).filter(|&v| !is_fixed[v]).collect();
            let terms = mesh
                .surface_faces()
                .iter()
                .filter(|f| f.iter().all(|&v| mesh.vertices()[v].z == 0.01))
                .map(|&f| Attachment {
                    vertices: f,
                    barycentric: [0.2, 0.3, 0.5],
                    target: mesh.vertices()[f[0]] + Vector3::new(1e-3, 0.0, 0.0),
                    disc: None,
                    stiffness: 50.0,
                })
                .collect();
            Self {
                is_coupled: vec![false; mesh.n_vertices()],
                mesh,
                energy,
                pattern,
                free,
                attachments: Attachments::new(terms),
                x,
            }
        }

        fn problem(&self) -> NewtonProblem<'_> {
            NewtonProblem {
                energy: &self.energy,
                pattern: &self.pattern,
                free: &self.free,
                is_coupled: &self.is_coupled,
                attachments: Some(&self.attachments),
            }
        }

        fn rotations(&self, x: &[Vector3<f64>]) -> Vec<Matrix3<f64>> {
            let mut rotations = vec![Matrix3::identity(); self.mesh.tets().len()];
            self.energy.update_rotations(x, &mut rotations);
            rotations
        }

        /// The state with the patch's i-th vertex moved by 0.2 mm × (d_x, d_y, i d_z).
        fn moved(&self, patch: &Patch, direction: Vector3<f64>) -> Vec<Vector3<f64>> {
            let mut moved = self.x.clone();
            for (i, &v) in patch.vertices.iter().enumerate() {
                moved[v] += Vector3::new(direction.x, direction.y, direction.z * i as f64) * 2e-4;
            }
            moved
        }

        /// A patch of free top vertices (attached and elastic terms both touch it).
        fn patch(&self) -> Patch {
            let vertices = self
                .free
                .iter()
                .copied()
                .filter(|&v| self.mesh.vertices()[v].z == 0.01)
                .take(7)
                .collect();
            Patch::new(&self.problem(), vertices, self.mesh.n_vertices())
        }
    }

    #[test]
    fn patch_hessian_matches_central_differences_of_the_gradient() {
        let scene = Scene::new();
        let problem = scene.problem();
        let patch = scene.patch();
        let hessian = patch.hessian(
            &problem,
            &scene.x,
            &scene.rotations(&scene.x),
            Curvature::Exact,
        );
        let h = 1e-7;
        let (mut error, mut scale) = (0.0f64, 0.0f64);
        for (j, &v) in patch.vertices.iter().enumerate() {
            for k in 0..3 {
                let mut plus = scene.x.clone();
                let mut minus = scene.x.clone();
                plus[v][k] += h;
                minus[v][k] -= h;
                let g_plus = problem.gradient(&plus, &scene.rotations(&plus));
                let g_minus = problem.gradient(&minus, &scene.rotations(&minus));
                for (i, &u) in patch.vertices.iter().enumerate() {
                    for r in 0..3 {
                        let numeric = (g_plus[u][r] - g_minus[u][r]) / (2.0 * h);
                        let analytic = hessian[(3 * i + r, 3 * j + k)];
                        error = error.max((numeric - analytic).abs());
                        scale = scale.max(analytic.abs());
                    }
                }
            }
        }
        println!("patch Hessian vs central differences: {error:e} of {scale:e} N/m");
        assert!(error <= 1e-6 * scale, "{error:e} of {scale:e}");
    }

    #[test]
    fn patch_gradient_update_gives_the_gradient_after_the_move() {
        let scene = Scene::new();
        let problem = scene.problem();
        let patch = scene.patch();
        let moved = scene.moved(&patch, Vector3::new(-0.4, 1.0, 0.2));
        let (before, after) = (scene.rotations(&scene.x), scene.rotations(&moved));
        let mut updated = problem.gradient(&scene.x, &before);
        patch.add_gradient(&problem, &scene.x, &before, -1.0, &mut updated);
        patch.add_gradient(&problem, &moved, &after, 1.0, &mut updated);
        let exact = problem.gradient(&moved, &after);
        let scale = exact.iter().map(|g| g.norm()).fold(0.0, f64::max);
        let error = updated
            .iter()
            .zip(&exact)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        println!("updated gradient: {error:e} of {scale:e} N");
        assert!(error <= 1e-12 * scale, "{error:e} of {scale:e}");
    }

    #[test]
    fn patch_energy_change_is_the_total_energy_change() {
        let scene = Scene::new();
        let problem = scene.problem();
        let patch = scene.patch();
        let moved = scene.moved(&patch, Vector3::new(1.0, -0.5, 0.3));
        let (before, after) = (scene.rotations(&scene.x), scene.rotations(&moved));
        let local =
            patch.energy(&problem, &moved, &after) - patch.energy(&problem, &scene.x, &before);
        let total = problem.value(&moved, &after) - problem.value(&scene.x, &before);
        println!("energy change: patch {local:e} J, total {total:e} J");
        assert!(local.abs() > 0.0);
        assert!(
            (local - total).abs() <= 1e-10 * problem.value(&scene.x, &before),
            "{local:e} against {total:e}"
        );
    }
}
