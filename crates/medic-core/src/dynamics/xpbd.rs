//! Quasi-static XPBD (DESIGN.md §3): the constraints of [`super::constraints`] in compliance
//! form (α = 1/k, multiplier λ = −C/α, so the force on a vertex is Σ λ ∇C), iterated as
//! parallel Gauss–Seidel over graph colours until the free vertices are in equilibrium.
//!
//! Each iteration visits the colours in order with the rotations R_t held: for every free
//! vertex of a colour (in parallel) it sums the constraint forces and their 3×3 stiffness block
//! B and moves the vertex by ω B⁻¹ Σ λ ∇C — a block successive-over-relaxation step on E. Then
//! every R_t takes one polar-iteration step towards polar(A_t) (quadratically convergent, so the
//! rotations track A_t as the iteration settles). The residual each iteration records is the
//! sweep's own: the largest |∂E/∂x_v| / F met as each vertex was visited, so no separate
//! gradient pass; once it is below the tolerance (or at the cap) the true residual, with the
//! converged rotations, decides and is recorded. The fixed point is exactly
//! ∇_free E = 0 — unlike per-constraint projection with a mass (proximal) term, whose fixed
//! points are biased by that term — so the solve reaches the minimum to the residual tolerance,
//! not an iteration count.
use std::time::Instant;

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::colouring::Colouring;
use super::{ElasticEnergy, Method, SolveReport, SolverParams};

/// The fewest vertex steps per rayon task (a step takes about a microsecond: smaller tasks
/// cost more to hand to another thread than they save).
const MIN_VERTICES_PER_TASK: usize = 16;

/// Iterates from `x` (boundary conditions already applied) until the residual over `free` is at
/// or below the tolerance or the cap is reached. `rotations` are warm starts, updated in place.
pub(super) fn solve(
    energy: &ElasticEnergy,
    colouring: &Colouring,
    free: &[usize],
    params: &SolverParams,
    x: &mut [Vector3<f64>],
    rotations: &mut [Matrix3<f64>],
) -> SolveReport {
    let start = Instant::now();
    let mut report = SolveReport::new(Method::Xpbd);
    energy.update_rotations(x, rotations);
    let mut rest_forces = energy.rest_forces(rotations);
    let mut residual = energy.residual(x, rotations, free);
    report.record(residual, start.elapsed().as_secs_f64());
    while residual > params.tolerance && report.iterations < params.max_iterations {
        let largest_gradient = sweep(energy, colouring, params.relaxation, x, &rest_forces);
        energy.step_rotations(x, rotations, &mut rest_forces);
        residual = largest_gradient / energy.characteristic_force();
        if residual <= params.tolerance || report.iterations + 1 == params.max_iterations {
            // The last entry is the residual itself, with the converged rotations.
            energy.update_rotations(x, rotations);
            residual = energy.residual(x, rotations, free);
        }
        report.iterations += 1;
        report.record(residual, start.elapsed().as_secs_f64());
    }
    report.converged = residual <= params.tolerance;
    report
}

/// One Gauss–Seidel pass over all colours, each step scaled by `relaxation` (SOR); returns the
/// largest |∂E/∂x_v| (N) met, each at the moment its vertex was visited.
fn sweep(
    energy: &ElasticEnergy,
    colouring: &Colouring,
    relaxation: f64,
    x: &mut [Vector3<f64>],
    rest_forces: &[[Vector3<f64>; 4]],
) -> f64 {
    let mut largest: f64 = 0.0;
    for vertices in &colouring.vertices {
        let steps: Vec<(Vector3<f64>, Vector3<f64>)> = vertices
            .par_iter()
            .with_min_len(MIN_VERTICES_PER_TASK)
            .map(|&v| energy.vertex_step(x, rest_forces, v))
            .collect();
        for (&v, (step, gradient)) in vertices.iter().zip(steps) {
            x[v] += step * relaxation;
            largest = largest.max(gradient.norm());
        }
    }
    largest
}
