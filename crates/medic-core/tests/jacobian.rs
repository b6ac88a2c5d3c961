//! The exact Hessian and J_d = dx/dp against central finite differences; the Schur-identity
//! J_d of candidate faces; CG reuse; Newton against XPBD — with and without volume terms where
//! the energy matters.
mod common;

use common::{
    box_scene, centroid, coupled_box, direct_jacobian, simulator, simulator_of, squashed,
    top_face_near, MATERIALS,
};
use medic_core::diff::{Curvature, HessianMatrix, HessianPattern, ReusingSolver};
use medic_core::dynamics::constraints::{Attachment, Attachments, Disc};
use medic_core::dynamics::{Material, Method, Simulator, SolverError, JACOBIAN_TOLERANCE};
use nalgebra::{Matrix3, Vector3};

fn relative_frobenius(a: &[Matrix3<f64>], b: &[Matrix3<f64>]) -> f64 {
    let diff: f64 = a.iter().zip(b).map(|(a, b)| (a - b).norm_squared()).sum();
    let norm: f64 = b.iter().map(|b| b.norm_squared()).sum();
    (diff / norm).sqrt()
}

/// Central differences of the converged forward model: solves from `x` at p ± h e_k.
fn finite_difference_jacobian(
    sim: &mut Simulator,
    x: &[Vector3<f64>],
    p: &Vector3<f64>,
    h: f64,
) -> Vec<Matrix3<f64>> {
    let mut jacobian = vec![Matrix3::zeros(); x.len()];
    for axis in 0..3 {
        let mut offset = Vector3::zeros();
        offset[axis] = h;
        let plus = sim.solve(x, &(p + offset)).unwrap();
        assert!(sim.last_report().unwrap().residual <= 1e-10);
        let minus = sim.solve(x, &(p - offset)).unwrap();
        assert!(sim.last_report().unwrap().residual <= 1e-10);
        for v in 0..x.len() {
            let column = (plus[v] - minus[v]) / (2.0 * h);
            jacobian[v].set_column(axis, &column);
        }
    }
    jacobian
}

/// The largest |column of `matrix` − central difference (step `h`) of `gradient`| over the
/// free DOFs, relative to the largest |entry| met (0 when all are 0).
fn relative_error_to_gradient_differences(
    pattern: &HessianPattern,
    matrix: &HessianMatrix,
    x: &[Vector3<f64>],
    fixed: &[usize],
    h: f64,
    gradient: impl Fn(&[Vector3<f64>]) -> Vec<Vector3<f64>>,
) -> f64 {
    let n = pattern.n_dofs();
    let (mut error, mut scale) = (0.0f64, 0.0f64);
    let (mut unit, mut column) = (vec![0.0; n], vec![0.0; n]);
    for v in (0..x.len()).filter(|v| !fixed.contains(v)) {
        let b = pattern.vertex_block(v).unwrap();
        for k in 0..3 {
            unit.fill(0.0);
            unit[3 * b + k] = 1.0;
            matrix.multiply(pattern, &unit, &mut column);
            let (mut plus, mut minus) = (x.to_vec(), x.to_vec());
            plus[v][k] += h;
            minus[v][k] -= h;
            let (gp, gm) = (gradient(&plus), gradient(&minus));
            for u in (0..x.len()).filter(|u| !fixed.contains(u)) {
                let bu = pattern.vertex_block(u).unwrap();
                for l in 0..3 {
                    let numeric = (gp[u][l] - gm[u][l]) / (2.0 * h);
                    error = error.max((numeric - column[3 * bu + l]).abs());
                    scale = scale.max(column[3 * bu + l].abs());
                }
            }
        }
    }
    if scale == 0.0 {
        0.0
    } else {
        error / scale
    }
}

#[test]
fn exact_hessian_matches_differences_of_the_gradient() {
    for material in MATERIALS {
        exact_hessian_matches_differences_of_the_gradient_for(material);
    }
}

fn exact_hessian_matches_differences_of_the_gradient_for(material: Material) {
    let (mesh, fixed) = box_scene();
    let sim = simulator_of(&mesh, &fixed, Method::Newton, material);
    let energy = sim.energy_terms();
    let pattern = HessianPattern::new(&mesh, sim.boundary().fixed_mask()).unwrap();
    // A deformed state: twist, stretch and a deterministic jitter of ~0.4 mm.
    let x: Vec<Vector3<f64>> = mesh
        .vertices()
        .iter()
        .enumerate()
        .map(|(i, v)| {
            if fixed.contains(&i) {
                return *v;
            }
            let jitter = |k: usize| ((i * 7919 + k * 104_729) % 1000) as f64 / 1000.0 - 0.5;
            let a = 10.0 * v.z;
            Vector3::new(
                v.x * a.cos() - v.y * a.sin() + 8e-4 * jitter(0),
                v.x * a.sin() + v.y * a.cos() + 8e-4 * jitter(1),
                0.9 * v.z + 8e-4 * jitter(2),
            )
        })
        .collect();
    let rotations_at = |x: &[Vector3<f64>]| {
        let mut r = vec![Matrix3::identity(); mesh.tets().len()];
        energy.update_rotations(x, &mut r);
        r
    };
    let nothing = vec![false; x.len()];
    let matrix = HessianMatrix::assemble(
        &pattern,
        energy,
        &x,
        &rotations_at(&x),
        &nothing,
        Curvature::Exact,
    );
    let error = relative_error_to_gradient_differences(&pattern, &matrix, &x, &fixed, 1e-7, |x| {
        energy.gradient(x, &rotations_at(x))
    });
    println!("exact Hessian vs differences of the gradient ({material:?}): {error:e}");
    assert!(error <= 1e-6, "relative Hessian error {error:e}");
}

#[test]
fn attachment_terms_add_their_hessian_to_the_lower_triangle() {
    // Soft attachments on every surface face (some touch the fixed bottom): points, discs the
    // material point lies over (radius 1 m) and discs whose rim is nearest it (1 mm); the
    // assembled matrix with them minus without them against differences of their gradient.
    let (mesh, fixed) = box_scene();
    let sim = simulator(&mesh, &fixed, Method::Newton);
    let energy = sim.energy_terms();
    let pattern = HessianPattern::new(&mesh, sim.boundary().fixed_mask()).unwrap();
    let x = mesh.vertices().to_vec();
    let terms = mesh
        .surface_faces()
        .iter()
        .enumerate()
        .map(|(i, face)| Attachment {
            vertices: *face,
            barycentric: [
                0.2,
                0.3 + 0.01 * (i % 5) as f64,
                0.5 - 0.01 * (i % 5) as f64,
            ],
            target: Vector3::new(0.001, -0.002, 0.003),
            disc: [None, Some(1.0), Some(1e-3)][i % 3].map(|radius| Disc {
                normal: Vector3::new(0.3, -0.2 + 0.1 * (i % 4) as f64, 1.0).normalize(),
                radius,
            }),
            stiffness: 10.0 + (i % 3) as f64,
        })
        .collect();
    let attachments = Attachments::new(terms);
    let mut rotations = vec![Matrix3::identity(); mesh.tets().len()];
    energy.update_rotations(&x, &mut rotations);
    let nothing = vec![false; x.len()];
    let assemble = |with: Option<&Attachments>| {
        HessianMatrix::assemble_with(
            &pattern,
            energy,
            with,
            &x,
            &rotations,
            &nothing,
            Curvature::Exact,
        )
    };
    let (with, without) = (assemble(Some(&attachments)), assemble(None));
    let difference = HessianMatrix {
        values: with
            .values
            .iter()
            .zip(&without.values)
            .map(|(a, b)| a - b)
            .collect(),
        coupling_rhs: with.coupling_rhs.clone(),
    };
    let gradient = |x: &[Vector3<f64>]| {
        let mut g = vec![Vector3::zeros(); x.len()];
        attachments.add_gradient(x, &mut g);
        g
    };
    let error =
        relative_error_to_gradient_differences(&pattern, &difference, &x, &fixed, 1e-6, gradient);
    println!("attachment Hessian vs differences of their gradient: {error:e}");
    assert!(
        difference.values.iter().any(|&v| v != 0.0) && error <= 1e-8,
        "relative error {error:e}"
    );
}

#[test]
fn a_product_with_several_columns_equals_the_products_column_by_column() {
    // The multi-column product (J_d's three right-hand sides) against the single-column one
    // that the test above checks against differences of the gradient.
    let (mesh, sim, p) = coupled_box();
    let (pattern, matrix) = sim.hessian(mesh.vertices(), &p, Curvature::Exact).unwrap();
    let n = pattern.n_dofs();
    let columns: Vec<f64> = (0..3 * n).map(|i| ((i * 37) % 11) as f64 - 5.0).collect();
    let mut together = vec![0.0; 3 * n];
    matrix.multiply(pattern, &columns, &mut together);
    for c in 0..3 {
        let mut alone = vec![0.0; n];
        matrix.multiply(pattern, &columns[c * n..(c + 1) * n], &mut alone);
        assert_eq!(&together[c * n..(c + 1) * n], &alone[..], "column {c}");
    }
}

#[test]
fn jacobian_matches_finite_differences_at_rest_and_after_a_push() {
    let (mesh, fixed) = box_scene();
    let h = 1e-6; // m; the solves reach residual 1e-10, i.e. state errors ~1e-12 m
    let cases = [(0.012, 0.014), (0.02, 0.008), (0.006, 0.024)];
    for (material, (fx, fy)) in MATERIALS.iter().flat_map(|m| cases.map(|c| (*m, c))) {
        let mut sim = simulator_of(&mesh, &fixed, Method::Newton, material);
        let face = top_face_near(&mesh, fx, fy);
        sim.couple(mesh.vertices(), face, None).unwrap();
        let p0 = centroid(&mesh, face);
        let pushed_p = p0 + Vector3::new(0.001, -0.0005, -0.003);
        let pushed = sim.solve(mesh.vertices(), &pushed_p).unwrap();
        for (x, p) in [(mesh.vertices().to_vec(), p0), (pushed, pushed_p)] {
            let analytic = sim.jacobian(&x, &p).unwrap();
            let numeric = finite_difference_jacobian(&mut sim, &x, &p, h);
            let error = relative_frobenius(&analytic, &numeric);
            println!("J_d vs finite differences, face {face} ({material:?}): {error:e}");
            assert!(
                error <= 1e-4,
                "face {face}: relative Frobenius error {error:e}"
            );
            for &v in sim.boundary().coupled() {
                assert_eq!(analytic[v], Matrix3::identity());
            }
            for &v in &fixed {
                assert_eq!(analytic[v], Matrix3::zeros());
            }
        }
    }
}

#[test]
fn schur_identity_equals_direct_coupling() {
    let (mesh, fixed) = box_scene();
    let mut sim = simulator(&mesh, &fixed, Method::Newton);
    let x = mesh.vertices().to_vec();
    let h0 = sim.attachment_jacobian(&x).unwrap();
    let faces = mesh.surface_faces();
    let mut checked = 0;
    for face in (0..faces.len()).step_by(17) {
        let Ok(schur) = sim.candidate_jacobian(&h0, &x, face, None) else {
            continue; // all three vertices fixed (bottom faces)
        };
        sim.couple(&x, face, None).unwrap();
        let p0 = sim.boundary().contact_origin().unwrap();
        let direct = direct_jacobian(&sim, &x, &p0);
        let error = relative_frobenius(&schur, &direct);
        println!("Schur identity vs direct coupling, face {face}: {error:e}");
        assert!(error <= 1e-8, "face {face}: {error:e}");
        checked += 1;
    }
    assert!(checked >= 10);
}

#[test]
fn cg_with_reuse_matches_a_fresh_factorization() {
    let (mesh, fixed) = box_scene();
    let face = top_face_near(&mesh, 0.012, 0.014);
    let p0 = centroid(&mesh, face);
    let mut sim = simulator(&mesh, &fixed, Method::Newton);
    sim.couple(mesh.vertices(), face, None).unwrap();
    let mut x = mesh.vertices().to_vec();
    let mut reused = 0;
    for step in 1..=5 {
        let p = p0 + Vector3::new(0.0, 0.0, -0.0008 * step as f64);
        x = sim.solve(&x, &p).unwrap();
        let with_reuse = sim.jacobian(&x, &p).unwrap();
        let report = *sim.last_jacobian_report().unwrap();
        reused += usize::from(!report.factorized);
        let mut fresh_sim = simulator(&mesh, &fixed, Method::Newton);
        fresh_sim.couple(mesh.vertices(), face, None).unwrap();
        let fresh = direct_jacobian(&fresh_sim, &x, &p);
        let error = relative_frobenius(&with_reuse, &fresh);
        println!("CG with reuse vs fresh factorization, step {step}: {error:e} ({report:?})");
        // The relative error of the CG solution stays within its relative-residual tolerance.
        assert!(
            error <= JACOBIAN_TOLERANCE,
            "step {step}: {error:e} ({report:?})"
        );
    }
    assert!(
        reused >= 3,
        "the stale factorization was reused only {reused} times"
    );
}

#[test]
fn newton_and_xpbd_reach_the_same_state() {
    let (mesh, fixed) = box_scene();
    let face = top_face_near(&mesh, 0.012, 0.014);
    let p = centroid(&mesh, face) + Vector3::new(0.0007, 0.0004, -0.002);
    for material in MATERIALS {
        let mut xpbd = simulator_of(&mesh, &fixed, Method::Xpbd, material);
        xpbd.couple(mesh.vertices(), face, None).unwrap();
        let a = xpbd.solve(mesh.vertices(), &p).unwrap();
        assert!(xpbd.last_report().unwrap().converged);
        let mut newton_sim = simulator_of(&mesh, &fixed, Method::Newton, material);
        newton_sim.couple(mesh.vertices(), face, None).unwrap();
        let b = newton_sim.solve(mesh.vertices(), &p).unwrap();
        let report = newton_sim.last_report().unwrap();
        assert!(report.converged && report.iterations < 20, "{report:?}");
        let gap = a
            .iter()
            .zip(&b)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        println!("Newton vs XPBD ({material:?}): max vertex distance {gap:e} m");
        assert!(gap <= 1e-7, "Newton and XPBD differ by {gap:e} m");
    }
}

#[test]
fn indefinite_hessian_raises_instead_of_returning_nan() {
    let (mesh, mut sim, p) = coupled_box();
    let result = sim.jacobian(&squashed(&mesh), &p);
    assert!(
        matches!(result, Err(SolverError::NotPositiveDefinite(_))),
        "{result:?}"
    );
}

#[test]
fn non_positive_curvature_in_cg_is_reported_without_a_factorization() {
    let (mesh, sim, p) = coupled_box();
    let (pattern, at_rest) = sim.hessian(mesh.vertices(), &p, Curvature::Exact).unwrap();
    let (_, indefinite) = sim.hessian(&squashed(&mesh), &p, Curvature::Exact).unwrap();
    let rhs = || vec![1.0; pattern.n_dofs()];
    // The reference: a fresh Cholesky of the squashed Hessian breaks down.
    let mut fresh = ReusingSolver::default();
    let refused = fresh.solve(pattern, &indefinite, &mut rhs(), None, 1e-8);
    assert!(matches!(refused, Err(SolverError::NotPositiveDefinite(_))));
    assert_eq!(fresh.factorizations(), 1);
    // With the rest factor stored, CG finds the non-positive curvature and no factorization
    // is attempted.
    let mut reusing = ReusingSolver::default();
    reusing
        .solve(pattern, &at_rest, &mut rhs(), None, 1e-8)
        .unwrap();
    let result = reusing.solve(pattern, &indefinite, &mut rhs(), None, 1e-8);
    println!("{result:?}");
    assert!(
        matches!(result, Err(SolverError::NotPositiveDefinite(_))),
        "{result:?}"
    );
    assert_eq!(reusing.factorizations(), 1);
}

#[test]
fn slow_reuse_doubles_the_run_of_fresh_factorizations() {
    let (mesh, mut sim, p) = coupled_box();
    let pushed = sim
        .solve(mesh.vertices(), &(p - Vector3::new(0.0, 0.0, 2e-3)))
        .unwrap();
    let (pattern, at_rest) = sim.hessian(mesh.vertices(), &p, Curvature::Exact).unwrap();
    let (_, deformed) = sim.hessian(&pushed, &p, Curvature::Exact).unwrap();
    // Every stale solve counts as slow (it needs at least one CG iteration); the matrices
    // alternate so that the stored factor is always of the other one.
    let mut solver = ReusingSolver::default();
    solver.policy.refactor_after = 0;
    let fresh: Vec<bool> = (0..12)
        .map(|k| {
            let matrix = if k % 2 == 0 { &at_rest } else { &deformed };
            let mut rhs = vec![1.0; pattern.n_dofs()];
            solver
                .solve(pattern, matrix, &mut rhs, None, 1e-8)
                .unwrap()
                .factorized
        })
        .collect();
    // Fresh (nothing stored), stale, then fresh runs of 1, 2 and 4 between stale tries.
    let expected = [
        true, false, true, false, true, true, false, true, true, true, true, false,
    ];
    assert_eq!(fresh, expected);
}

#[test]
fn a_fresh_single_precision_factor_serves_as_preconditioner() {
    let (mesh, sim, p) = coupled_box();
    let (pattern, matrix) = sim.hessian(mesh.vertices(), &p, Curvature::Exact).unwrap();
    let b: Vec<f64> = (0..pattern.n_dofs())
        .map(|i| (i % 7) as f64 - 3.0)
        .collect();
    let mut x = b.clone();
    let mut solver = ReusingSolver::default();
    let report = solver.solve(pattern, &matrix, &mut x, None, 1e-10).unwrap();
    println!("{report:?}");
    // The f32 factor leaves about 1e-6 for CG: a few iterations reach 1e-10.
    assert!(report.factorized && (1..=4).contains(&report.cg_iterations));
    let mut ax = vec![0.0; x.len()];
    matrix.multiply(pattern, &x, &mut ax);
    let residual = ax
        .iter()
        .zip(&b)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt()
        / b.iter().map(|b| b * b).sum::<f64>().sqrt();
    assert!(residual <= 1e-10, "{residual:e}");
}
