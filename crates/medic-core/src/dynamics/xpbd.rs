//! Quasi-static XPBD (DESIGN.md §3): the constraints of [`super::constraints`] in compliance
//! form (α = 1/k, multiplier λ = −C/α, so the force on a vertex is Σ λ ∇C), iterated as
//! parallel Gauss–Seidel over graph colours until the free vertices are in equilibrium.
//!
//! Each iteration first updates every tet's rotation R_t = polar(A_t) (and checks the residual
//! there), then visits the colours in order with the rotations held: for every free vertex of a
//! colour (in parallel) it sums the constraint forces and their 3×3 stiffness block B and moves
//! the vertex by ω B⁻¹ Σ λ ∇C — a block successive-over-relaxation step on E. Its fixed point is exactly ∇_free E = 0 — unlike
//! per-constraint projection with a mass (proximal) term, whose fixed points are biased by that
//! term — so the solve reaches the minimum to the residual tolerance, not an iteration count.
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
    let mut residual = energy.residual(x, rotations, free);
    report.record(residual, start.elapsed().as_secs_f64());
    while residual > params.tolerance && report.iterations < params.max_iterations {
        sweep(energy, colouring, params.relaxation, x, rotations);
        energy.update_rotations(x, rotations);
        residual = energy.residual(x, rotations, free);
        report.iterations += 1;
        report.record(residual, start.elapsed().as_secs_f64());
    }
    report.converged = residual <= params.tolerance;
    report
}

/// One Gauss–Seidel pass over all colours, each step scaled by `relaxation` (SOR).
fn sweep(
    energy: &ElasticEnergy,
    colouring: &Colouring,
    relaxation: f64,
    x: &mut [Vector3<f64>],
    rotations: &[Matrix3<f64>],
) {
    for vertices in &colouring.vertices {
        let steps: Vec<Vector3<f64>> = vertices
            .par_iter()
            .with_min_len(MIN_VERTICES_PER_TASK)
            .map(|&v| energy.vertex_step(x, rotations, v))
            .collect();
        for (&v, step) in vertices.iter().zip(steps) {
            x[v] += step * relaxation;
        }
    }
}
