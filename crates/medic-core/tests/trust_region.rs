//! The Steihaug–Toint trust-region step against direct references: the Newton step from a
//! direct solve, the model value and M-norm from matrix products; Newton from a state whose
//! exact Hessian is indefinite converging to the known minimum; where the exact Hessian has no
//! Cholesky factor, the reusing solver's fresh step is the projected model's Newton step.
mod common;

use common::{coupled_box, squashed};
use medic_core::diff::{
    steihaug, Curvature, Factorization, HessianMatrix, HessianPattern, ReusingSolver,
};
use medic_core::dynamics::Simulator;
use medic_core::mesh::TetMesh;
use nalgebra::Vector3;

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

/// vᵀ A v.
fn quadratic_form(pattern: &HessianPattern, matrix: &HessianMatrix, v: &[f64]) -> f64 {
    let mut av = vec![0.0; v.len()];
    matrix.multiply(pattern, v, &mut av);
    dot(v, &av)
}

/// The Newton step −A⁻¹g of `matrix` by a direct f64 solve.
fn direct_step(pattern: &HessianPattern, matrix: &HessianMatrix, g: &[f64]) -> Vec<f64> {
    let mut step: Vec<f64> = g.iter().map(|g| -g).collect();
    Factorization::new(pattern, matrix)
        .unwrap()
        .solve_in_place(&mut step);
    step
}

/// ‖a − b‖ / ‖b‖.
fn relative_distance(a: &[f64], b: &[f64]) -> f64 {
    let gap: f64 = a.iter().zip(b).map(|(a, b)| (a - b).powi(2)).sum();
    (gap / dot(b, b)).sqrt()
}

/// The pattern and the exact and projected Hessians of `sim` at the box squashed to a third of
/// its height, where the exact one is indefinite.
fn squashed_hessians<'s>(
    sim: &'s Simulator,
    mesh: &TetMesh,
    p: &Vector3<f64>,
) -> (&'s HessianPattern, HessianMatrix, HessianMatrix) {
    let x = squashed(mesh);
    let (pattern, exact) = sim.hessian(&x, p, Curvature::Exact).unwrap();
    let (_, projected) = sim.hessian(&x, p, Curvature::Projected).unwrap();
    (pattern, exact, projected)
}

/// A deterministic gradient with every DOF non-zero (N).
fn gradient(n: usize) -> Vec<f64> {
    (0..n).map(|i| 1e-3 * (1.0 + (i % 7) as f64)).collect()
}

/// The first CG direction p with pᵀAp ≤ 0 (plain CG from 0 on A s = −1).
fn negative_curvature_direction(pattern: &HessianPattern, matrix: &HessianMatrix) -> Vec<f64> {
    let n = pattern.n_dofs();
    let mut r = vec![-1.0; n];
    let mut p = r.clone();
    let mut ap = vec![0.0; n];
    for _ in 0..n {
        matrix.multiply(pattern, &p, &mut ap);
        let curvature = dot(&p, &ap);
        if curvature <= 0.0 {
            return p;
        }
        let rr = dot(&r, &r);
        let alpha = rr / curvature;
        r.iter_mut().zip(&ap).for_each(|(r, ap)| *r -= alpha * ap);
        let beta = dot(&r, &r) / rr;
        p.iter_mut().zip(&r).for_each(|(p, r)| *p = r + beta * *p);
    }
    panic!("CG met no negative curvature");
}

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn interior_step_is_the_newton_step_and_bounded_steps_end_on_the_boundary() {
    let (mesh, mut sim, rest_p) = coupled_box();
    let p = rest_p + Vector3::new(0.0, 0.0, -0.003);
    let pushed = sim.solve(mesh.vertices(), &p).unwrap();
    let (pattern, at_rest) = sim.hessian(mesh.vertices(), &p, Curvature::Exact).unwrap();
    let (_, matrix) = sim.hessian(&pushed, &p, Curvature::Exact).unwrap();
    // The rest factor is a stale preconditioner for the pushed Hessian: CG needs iterations.
    let stale = Factorization::new(pattern, &at_rest).unwrap();
    let g = gradient(pattern.n_dofs());
    let newton = direct_step(pattern, &matrix, &g);

    let step = steihaug(pattern, &matrix, &stale, &g, f64::INFINITY, 1e-12, 200);
    assert!(step.converged && !step.on_boundary && !step.negative_curvature);
    assert!(step.iterations > 1, "{} iterations", step.iterations);
    let error = relative_distance(&step.step, &newton);
    println!("interior step vs direct Newton step: relative error {error:e}");
    assert!(error <= 1e-9, "{error:e}");
    let model = dot(&g, &step.step) + 0.5 * quadratic_form(pattern, &matrix, &step.step);
    assert!(relative(step.predicted_decrease, -model) <= 1e-9);

    // Half the Newton step's M-norm as the radius: the step lies on the boundary.
    let radius = 0.5 * quadratic_form(pattern, &at_rest, &newton).sqrt();
    let bounded = steihaug(pattern, &matrix, &stale, &g, radius, 1e-12, 200);
    assert!(bounded.on_boundary && !bounded.converged);
    let norm = quadratic_form(pattern, &at_rest, &bounded.step).sqrt();
    println!("bounded step: ‖s‖_M = {norm:e}, radius {radius:e}");
    assert!(relative(norm, radius) <= 1e-9);
    let model = dot(&g, &bounded.step) + 0.5 * quadratic_form(pattern, &matrix, &bounded.step);
    assert!(model < 0.0 && relative(bounded.predicted_decrease, -model) <= 1e-9);
    assert!(bounded.predicted_decrease < step.predicted_decrease);
}

#[test]
fn negative_curvature_is_detected_and_the_step_still_decreases_the_model() {
    let (mesh, sim, p) = coupled_box();
    let (pattern, exact, projected) = squashed_hessians(&sim, &mesh, &p);
    // The reference for indefiniteness: the exact Hessian has no Cholesky factor.
    assert!(Factorization::new(pattern, &exact).is_err());
    let preconditioner = Factorization::new(pattern, &projected).unwrap();
    let g = gradient(pattern.n_dofs());
    for radius in [f64::INFINITY, 1e-4] {
        let step = steihaug(pattern, &exact, &preconditioner, &g, radius, 1e-12, 200);
        println!(
            "radius {radius:e}: {} iterations, negative curvature {}, boundary {}",
            step.iterations, step.negative_curvature, step.on_boundary
        );
        assert!(step.negative_curvature || step.on_boundary);
        let model = dot(&g, &step.step) + 0.5 * quadratic_form(pattern, &exact, &step.step);
        assert!(model < 0.0 && relative(step.predicted_decrease, -model) <= 1e-9);
        let norm = quadratic_form(pattern, &projected, &step.step).sqrt();
        assert!(norm <= step.radius * (1.0 + 1e-9));
        if step.on_boundary {
            assert!(step.radius.is_finite() && relative(norm, step.radius) <= 1e-9);
        }
    }
}

#[test]
fn where_the_exact_hessian_has_no_factor_the_fresh_step_is_the_projected_models() {
    let (mesh, sim, p) = coupled_box();
    let (pattern, exact, projected) = squashed_hessians(&sim, &mesh, &p);
    assert!(Factorization::new(pattern, &exact).is_err());
    let g = gradient(pattern.n_dofs());
    // The reference: the projected model's Newton step by a direct f64 solve.
    let newton = direct_step(pattern, &projected, &g);
    let mut linear = ReusingSolver::default();
    let step = linear
        .trust_region_step(
            pattern,
            &exact,
            || projected.clone(),
            &g,
            f64::INFINITY,
            1e-12,
        )
        .unwrap();
    // The exact attempt and the projected factor.
    assert_eq!(linear.factorizations(), 2);
    assert!(step.converged && !step.negative_curvature && !step.on_boundary);
    let error = relative_distance(&step.step, &newton);
    println!(
        "fresh step after the breakdown vs the projected Newton step: relative error {error:e} \
         ({} CG iterations)",
        step.iterations
    );
    assert!(error <= 1e-9, "{error:e}");
    let model = dot(&g, &step.step) + 0.5 * quadratic_form(pattern, &projected, &step.step);
    assert!(relative(step.predicted_decrease, -model) <= 1e-9);
}

#[test]
fn newton_from_an_indefinite_start_reaches_the_rest_state() {
    let (mesh, mut sim, p) = coupled_box();
    // With the bottom fixed and the coupled face at rest, the rest state is the minimum (E = 0).
    let x = sim.solve(&squashed(&mesh), &p).unwrap();
    let report = sim.last_report().unwrap();
    let gap = x
        .iter()
        .zip(mesh.vertices())
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    println!(
        "{} iterations, {} factorizations, residual {:e}, max distance to rest {gap:e} m",
        report.iterations, report.factorizations, report.residual
    );
    assert!(report.converged, "{report:?}");
    assert!(gap <= 1e-7, "{gap:e} m from the rest state");
}

#[test]
fn negative_curvature_at_the_first_direction_goes_to_the_chosen_boundary() {
    let (mesh, sim, p) = coupled_box();
    let (pattern, exact, projected) = squashed_hessians(&sim, &mesh, &p);
    let preconditioner = Factorization::new(pattern, &projected).unwrap();
    let n = pattern.n_dofs();
    // A direction of negative curvature, found by plain CG on H s = −1, and the gradient
    // g = −P v that makes v the first CG direction M⁻¹(−g).
    let v = negative_curvature_direction(pattern, &exact);
    let mut g = vec![0.0; n];
    projected.multiply(pattern, &v, &mut g);
    g.iter_mut().for_each(|g| *g = -*g);
    let step = steihaug(
        pattern,
        &exact,
        &preconditioner,
        &g,
        f64::INFINITY,
        1e-12,
        200,
    );
    assert!(step.negative_curvature && step.on_boundary && step.iterations == 1);
    // No radius given: the boundary is ‖p₀‖_M = ‖v‖_P from s = 0, so s = v.
    let expected_radius = quadratic_form(pattern, &projected, &v).sqrt();
    assert!(relative(step.radius, expected_radius) <= 1e-9);
    let gap = step
        .step
        .iter()
        .zip(&v)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(gap <= 1e-9, "{gap:e}");
    let model = dot(&g, &step.step) + 0.5 * quadratic_form(pattern, &exact, &step.step);
    assert!(model < 0.0 && relative(step.predicted_decrease, -model) <= 1e-9);
}
