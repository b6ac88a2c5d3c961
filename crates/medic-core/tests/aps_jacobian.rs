//! J_avg of sampled APS candidates from the shared factorization and selected inversion against
//! (a) coupling the face and solving its Hessian system directly (a fresh f64 factorization)
//! composed with the objective's average rows, and (b) central differences of the converged
//! forward solve composed with the observation's group averages (paper Eq. 11), at rest and at
//! a deformed equilibrium.
mod common;

use std::sync::Arc;

use common::direct_jacobian;
use medic_core::aps::{select_assistance_position, ApsParams, CandidateJacobians};
use medic_core::dynamics::{Material, Simulator, SolverParams};
use medic_core::exposure::{Dissection, ExposureObjective, ExposureParams};
use medic_core::mesh::{groove_phantom, TetMesh};
use nalgebra::{Matrix2x3, Matrix3, Vector3};

struct Scene {
    mesh: Arc<TetMesh>,
    simulator: Simulator,
    objective: ExposureObjective,
    x0: Vec<Vector3<f64>>,
}

fn scene() -> Scene {
    let g = groove_phantom(45.0, [0.08, 0.05, 0.03], 0.015, 0.005).unwrap();
    let mesh = Arc::new(g.mesh);
    let material = Material {
        distance_modulus: 4e3,
        shape_modulus: 6e3,
        volume_modulus: 0.0,
    };
    let params = SolverParams {
        tolerance: 1e-12,
        strict: true,
        ..SolverParams::default()
    };
    let simulator = Simulator::new(mesh.clone(), &g.fixed, material, params).unwrap();
    let x0 = mesh.vertices().to_vec();
    let dissection = Dissection::new(
        mesh.clone(),
        &x0,
        Vector3::new(0.04, 0.01, 0.015),
        Vector3::new(0.04, 0.04, 0.015),
    )
    .unwrap();
    let objective = ExposureObjective::new(dissection, &x0, ExposureParams::default()).unwrap();
    Scene {
        mesh,
        simulator,
        objective,
        x0,
    }
}

/// Couples `face` at `x`, takes `Simulator::jacobian` (fresh factorization) and composes it
/// with the average rows at `x`.
fn reference(s: &Scene, x: &[Vector3<f64>], face: usize) -> Matrix2x3<f64> {
    let mut sim = s.simulator.clone();
    sim.couple(x, face, None).unwrap();
    let p0 = sim.boundary().contact_origin().unwrap();
    let jd = direct_jacobian(&sim, x, &p0);
    let average = s.objective.average_jacobian(x).unwrap();
    compose(&[&average.wedge, &average.shear], &jd)
}

fn compose(rows: &[&medic_core::exposure::SparseRow; 2], jd: &[Matrix3<f64>]) -> Matrix2x3<f64> {
    Matrix2x3::from_fn(|r, axis| {
        rows[r]
            .indices
            .iter()
            .zip(&rows[r].values)
            .map(|(&c, &v)| v * jd[c / 3][(c % 3, axis)])
            .sum()
    })
}

/// avg(Θᵉ), avg(Θˢ) over the values valid at `x`.
fn averages(objective: &ExposureObjective, x: &[Vector3<f64>]) -> [f64; 2] {
    let obs = objective.observe(x).unwrap();
    let n = objective.n_pairs();
    [0, 1].map(|g| {
        let values: Vec<f64> = (g * n..(g + 1) * n)
            .filter(|&i| obs.valid[i])
            .map(|i| obs.values[i])
            .collect();
        values.iter().sum::<f64>() / values.len() as f64
    })
}

/// Central differences of avg(Θ) ∘ f(x, ·) at p₀ with `face` coupled at `x`.
fn finite_differences(s: &Scene, x: &[Vector3<f64>], face: usize, h: f64) -> Matrix2x3<f64> {
    let mut sim = s.simulator.clone();
    sim.couple(x, face, None).unwrap();
    let p0 = sim.boundary().contact_origin().unwrap();
    let mut j = Matrix2x3::zeros();
    for axis in 0..3 {
        let mut offset = Vector3::zeros();
        offset[axis] = h;
        let plus = sim.solve(x, &(p0 + offset)).unwrap();
        let minus = sim.solve(x, &(p0 - offset)).unwrap();
        let (a, b) = (
            averages(&s.objective, &plus),
            averages(&s.objective, &minus),
        );
        for r in 0..2 {
            j[(r, axis)] = (a[r] - b[r]) / (2.0 * h);
        }
    }
    j
}

fn relative(a: &Matrix2x3<f64>, b: &Matrix2x3<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

/// `count` distinct candidates drawn with a seeded generator (a reproducible random sample).
fn sample(candidates: &[usize], count: usize, seed: u64) -> Vec<usize> {
    let mut state = seed;
    let mut picked = Vec::with_capacity(count);
    while picked.len() < count {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let face = candidates[((state >> 33) as usize) % candidates.len()];
        if !picked.contains(&face) {
            picked.push(face);
        }
    }
    picked
}

#[test]
fn sampled_candidates_match_fresh_factorizations_and_finite_differences() {
    let s = scene();
    let visible = vec![true; s.mesh.surface_faces().len()];
    let selection = select_assistance_position(
        &s.simulator,
        &s.x0,
        &s.objective,
        &visible,
        &ApsParams::default(),
    )
    .unwrap();
    let candidates: Vec<usize> = (0..visible.len())
        .filter(|&f| selection.jacobians[f].is_some())
        .collect();
    let mut faces = sample(&candidates, 8, 2024);
    if !faces.contains(&selection.face) {
        faces.push(selection.face);
    }
    let (mut worst_direct, mut worst_fd) = (0.0f64, 0.0f64);
    for &face in &faces {
        let shared = selection.jacobians[face].unwrap();
        let direct = reference(&s, &s.x0, face);
        let fd = finite_differences(&s, &s.x0, face, 1e-5);
        let (e_direct, e_fd) = (relative(&shared, &direct), relative(&shared, &fd));
        println!(
            "face {face:4}: |J_avg| = {:.3e} 1/m, vs fresh factorization {e_direct:.2e}, vs \
             finite differences {e_fd:.2e}",
            shared.norm()
        );
        worst_direct = worst_direct.max(e_direct);
        worst_fd = worst_fd.max(e_fd);
    }
    println!("worst: fresh factorization {worst_direct:.2e}, finite differences {worst_fd:.2e}");
    assert!(worst_direct <= 1e-8);
    assert!(worst_fd <= 1e-4);
}

#[test]
fn deformed_equilibrium_matches_too() {
    // Push a wall face 3 mm down and 2 mm along the crease: an equilibrium where the exact
    // Hessian's rotation terms and the shear row (zero at rest) both matter.
    let s = scene();
    let face = (0..s.mesh.surface_faces().len())
        .min_by(|&a, &b| {
            let d = |f: usize| {
                let t = s.mesh.surface_faces()[f];
                let c = (s.x0[t[0]] + s.x0[t[1]] + s.x0[t[2]]) / 3.0;
                (c - Vector3::new(0.045, 0.02, 0.025)).norm()
            };
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    let mut sim = s.simulator.clone();
    sim.couple(&s.x0, face, None).unwrap();
    let p0 = sim.boundary().contact_origin().unwrap();
    let p1 = p0 + Vector3::new(0.0, 0.002, -0.003);
    let x1 = sim.solve(&s.x0, &p1).unwrap();
    // The coupled face, re-coupled at the deformed state (its centroid is p1 there).
    let shared = CandidateJacobians::new(
        &s.simulator,
        &x1,
        &s.objective.average_jacobian(&x1).unwrap(),
    )
    .unwrap();
    let j = shared.jacobian(&s.mesh.surface_faces()[face]).unwrap();
    let direct = reference(&s, &x1, face);
    let fd = finite_differences(&s, &x1, face, 1e-5);
    let (e_direct, e_fd) = (relative(&j, &direct), relative(&j, &fd));
    println!(
        "deformed: J_avg = {j:.4}, shear row norm {:.3e} 1/m; vs fresh factorization \
         {e_direct:.2e}, vs finite differences {e_fd:.2e}",
        j.row(1).norm()
    );
    assert!(j.row(1).norm() > 1e-3 * j.norm());
    assert!(e_direct <= 1e-8);
    assert!(e_fd <= 1e-4);
    // A face touching the attachment cannot be coupled.
    let fixed_face = (0..s.mesh.surface_faces().len())
        .find(|&f| {
            s.mesh.surface_faces()[f]
                .iter()
                .any(|&v| s.simulator.boundary().is_fixed(v))
        })
        .unwrap();
    assert!(shared
        .jacobian(&s.mesh.surface_faces()[fixed_face])
        .unwrap_err()
        .contains("fixed"));
}
