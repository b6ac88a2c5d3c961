//! Newton's method on the energy (DESIGN.md §3 "Forward model"), stopping at the same
//! dimensionless residual as XPBD. The search direction solves with the exact Hessian where it
//! is positive definite (quadratic convergence near the minimum) and with the per-element
//! PSD-projected Hessian where it is not; linear solves reuse the last factorization;
//! backtracking line search on E.
use std::time::Instant;

use nalgebra::{Matrix3, Vector3};

use super::constraints::Attachments;
use super::{ElasticEnergy, Method, SolveReport, SolverError, SolverParams};
use crate::diff::{Curvature, HessianMatrix, HessianPattern, ReusingSolver};

/// Relative accuracy of each Newton system (inexact Newton forcing term).
const FORCING: f64 = 1e-4;
/// Armijo constant and the most step halvings per line search.
const ARMIJO: f64 = 1e-4;
const MAX_HALVINGS: usize = 30;

/// What Newton needs besides the state: the energy, the pattern, which vertices are free and
/// coupled, and the reusable linear solver.
pub(super) struct NewtonProblem<'a> {
    pub energy: &'a ElasticEnergy,
    pub pattern: &'a HessianPattern,
    pub free: &'a [usize],
    pub is_coupled: &'a [bool],
    /// Soft attachments added to the energy (the registration's Chamfer terms), if any.
    pub attachments: Option<&'a Attachments>,
}

impl NewtonProblem<'_> {
    /// Total energy (J): elastic plus attachments.
    fn value(&self, x: &[Vector3<f64>], rotations: &[Matrix3<f64>]) -> f64 {
        self.energy.value(x, rotations) + self.attachments.map_or(0.0, |a| a.energy(x))
    }

    /// ∂(total energy)/∂x (N), one row per vertex.
    fn gradient(&self, x: &[Vector3<f64>], rotations: &[Matrix3<f64>]) -> Vec<Vector3<f64>> {
        let mut gradient = self.energy.gradient(x, rotations);
        if let Some(attachments) = self.attachments {
            attachments.add_gradient(x, &mut gradient);
        }
        gradient
    }

    /// The dimensionless residual of `gradient`: max over free vertices / F.
    fn residual(&self, gradient: &[Vector3<f64>]) -> f64 {
        self.free
            .iter()
            .map(|&v| gradient[v].norm())
            .fold(0.0, f64::max)
            / self.energy.characteristic_force()
    }
}

/// Iterates from `x` (boundary conditions applied) to the residual tolerance or the cap.
///
/// # Errors
/// [`SolverError::NotPositiveDefinite`] if the projected Hessian cannot be factored.
pub(super) fn solve(
    problem: &NewtonProblem,
    params: &SolverParams,
    linear: &mut ReusingSolver,
    x: &mut [Vector3<f64>],
    rotations: &mut [Matrix3<f64>],
) -> Result<SolveReport, SolverError> {
    let NewtonProblem {
        energy,
        pattern,
        free,
        is_coupled,
        attachments,
    } = *problem;
    let start = Instant::now();
    let mut report = SolveReport::new(Method::Newton);
    energy.update_rotations(x, rotations);
    let mut gradient = problem.gradient(x, rotations);
    let mut residual = problem.residual(&gradient);
    let mut energy_now = problem.value(x, rotations);
    report.record(residual, start.elapsed().as_secs_f64());
    let n = pattern.n_dofs();
    let factorizations_before = linear.factorizations();
    while residual > params.tolerance && report.iterations < params.max_iterations {
        let mut descent = vec![0.0; n];
        for &v in free {
            let b = pattern
                .vertex_block(v)
                .expect("free vertices are not fixed");
            for k in 0..3 {
                descent[3 * b + k] = -gradient[v][k];
            }
        }
        let mut direction = None;
        for curvature in [Curvature::Exact, Curvature::Projected] {
            let hessian = HessianMatrix::assemble_with(
                pattern,
                energy,
                attachments,
                x,
                rotations,
                is_coupled,
                curvature,
            );
            let mut step = descent.clone();
            match linear.solve(pattern, &hessian, &mut step, None, FORCING) {
                Ok(linear_report) => {
                    report.linear_iterations += linear_report.cg_iterations;
                    let slope: f64 = step.iter().zip(&descent).map(|(s, d)| -s * d).sum();
                    if slope < 0.0 {
                        direction = Some(step);
                        break;
                    }
                }
                Err(SolverError::NotPositiveDefinite(_)) if curvature == Curvature::Exact => {}
                Err(error) => return Err(error),
            }
        }
        let direction = direction.ok_or_else(|| {
            SolverError::NotPositiveDefinite(
                "no descent direction from the projected Hessian".into(),
            )
        })?;
        energy_now = line_search(problem, &gradient, &direction, energy_now, x, rotations);
        gradient = problem.gradient(x, rotations);
        residual = problem.residual(&gradient);
        report.iterations += 1;
        report.factorizations = linear.factorizations() - factorizations_before;
        report.record(residual, start.elapsed().as_secs_f64());
    }
    report.converged = residual <= params.tolerance;
    Ok(report)
}

/// Backtracking on E along `direction` (DOF order) from `x`, whose energy is `e0` (J); leaves
/// `x` and `rotations` at the accepted point and returns its energy. A slack of round-off size
/// lets the last steps near the minimum through.
fn line_search(
    problem: &NewtonProblem,
    gradient: &[Vector3<f64>],
    direction: &[f64],
    e0: f64,
    x: &mut [Vector3<f64>],
    rotations: &mut [Matrix3<f64>],
) -> f64 {
    let NewtonProblem {
        energy,
        pattern,
        free,
        ..
    } = *problem;
    let step = |v: usize| {
        let b = pattern
            .vertex_block(v)
            .expect("free vertices are not fixed");
        Vector3::new(direction[3 * b], direction[3 * b + 1], direction[3 * b + 2])
    };
    let slope: f64 = free.iter().map(|&v| gradient[v].dot(&step(v))).sum();
    let origin: Vec<Vector3<f64>> = free.iter().map(|&v| x[v]).collect();
    let mut trial_rotations = rotations.to_vec();
    let mut alpha = 1.0;
    for _ in 0..MAX_HALVINGS {
        for (&v, o) in free.iter().zip(&origin) {
            x[v] = o + step(v) * alpha;
        }
        trial_rotations.copy_from_slice(rotations);
        energy.update_rotations(x, &mut trial_rotations);
        let e = problem.value(x, &trial_rotations);
        if e <= e0 + ARMIJO * alpha * slope + 1e-13 * e0.abs() {
            rotations.copy_from_slice(&trial_rotations);
            return e;
        }
        alpha *= 0.5;
    }
    // No decrease found: stay put (the caller sees the residual unchanged and stops at the cap).
    for (&v, o) in free.iter().zip(&origin) {
        x[v] = *o;
    }
    energy.update_rotations(x, rotations);
    e0
}
