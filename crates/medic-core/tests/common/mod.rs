//! Shared scenario for the integration tests: a 30 × 30 × 15 mm box of 5 mm cells (648 tets)
//! fixed at the bottom, with a top face near the centre to push.
#![allow(dead_code)]
use std::sync::Arc;

use medic_core::diff::{jacobian_rhs, per_vertex, Curvature, Factorization};
use medic_core::dynamics::{Material, Method, Simulator, SolverParams};
use medic_core::mesh::{box_mesh, TetMesh};
use nalgebra::{Matrix3, Vector3};

pub const SIZE: [f64; 3] = [0.03, 0.03, 0.015];

pub fn box_scene() -> (Arc<TetMesh>, Vec<usize>) {
    let mesh = box_mesh(SIZE, 0.005).unwrap();
    let fixed = (0..mesh.n_vertices())
        .filter(|&v| mesh.vertices()[v].z == 0.0)
        .collect();
    (Arc::new(mesh), fixed)
}

/// Both forward solvers, for tests that must hold for each.
pub const METHODS: [Method; 2] = [Method::Xpbd, Method::Newton];

/// The paper's material (distance and shape matching), and the same with volume terms.
pub const MATERIALS: [Material; 2] = [
    Material {
        distance_modulus: 4e3,
        shape_modulus: 6e3,
        volume_modulus: 0.0,
    },
    Material {
        distance_modulus: 4e3,
        shape_modulus: 6e3,
        volume_modulus: 2e4,
    },
];

pub fn simulator(mesh: &Arc<TetMesh>, fixed: &[usize], method: Method) -> Simulator {
    simulator_of(mesh, fixed, method, MATERIALS[0])
}

pub fn simulator_of(
    mesh: &Arc<TetMesh>,
    fixed: &[usize],
    method: Method,
    material: Material,
) -> Simulator {
    Simulator::new(
        mesh.clone(),
        fixed,
        material,
        SolverParams::for_method(method),
    )
    .unwrap()
}

pub fn centroid(mesh: &TetMesh, face: usize) -> Vector3<f64> {
    let f = mesh.surface_faces()[face];
    let x = mesh.vertices();
    (x[f[0]] + x[f[1]] + x[f[2]]) / 3.0
}

/// The top face whose centroid is nearest `(x, y)`.
pub fn top_face_near(mesh: &TetMesh, x: f64, y: f64) -> usize {
    (0..mesh.surface_faces().len())
        .filter(|&f| (centroid(mesh, f).z - SIZE[2]).abs() < 1e-12)
        .min_by(|&a, &b| {
            let d = |f| {
                let c = centroid(mesh, f);
                (c.x - x).hypot(c.y - y)
            };
            d(a).total_cmp(&d(b))
        })
        .unwrap()
}

/// Every vertex squashed to a third of its height: edges compressed threefold, the exact
/// Hessian indefinite.
pub fn squashed(mesh: &TetMesh) -> Vec<Vector3<f64>> {
    mesh.vertices()
        .iter()
        .map(|v| Vector3::new(v.x, v.y, v.z / 3.0))
        .collect()
}

/// The test box coupled at a top face near its centre, and that face's rest centroid (m).
pub fn coupled_box() -> (Arc<TetMesh>, Simulator, Vector3<f64>) {
    let (mesh, fixed) = box_scene();
    let mut sim = simulator(&mesh, &fixed, Method::Newton);
    let face = top_face_near(&mesh, 0.015, 0.015);
    sim.couple(mesh.vertices(), face, None).unwrap();
    let p = centroid(&mesh, face);
    (mesh, sim, p)
}

/// J_d at `x` for `p` by a direct double-precision solve of the coupled exact-Hessian system:
/// the reference for the Simulator's J_d, whose CG stops at `JACOBIAN_TOLERANCE`.
pub fn direct_jacobian(sim: &Simulator, x: &[Vector3<f64>], p: &Vector3<f64>) -> Vec<Matrix3<f64>> {
    let (pattern, hessian) = sim.hessian(x, p, Curvature::Exact).unwrap();
    let mut columns = jacobian_rhs(&hessian);
    Factorization::new(pattern, &hessian)
        .unwrap()
        .solve_in_place(&mut columns);
    let mut jacobian = per_vertex(pattern, x.len(), &columns);
    for &v in sim.boundary().coupled() {
        jacobian[v] = Matrix3::identity();
    }
    jacobian
}
