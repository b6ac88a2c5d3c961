//! Newton's method on the energy (DESIGN.md §3 "Forward model"), stopping at the same
//! dimensionless residual as XPBD: a trust-region method on the exact Hessian, each step by
//! Steihaug–Toint CG preconditioned with the last factorization (of the exact Hessian where it
//! is positive definite, else of the per-element PSD-projected one, and the step that makes
//! that factor is then the projected model's). Where the exact Hessian is
//! positive definite and the region large, the step is the Newton step (quadratic
//! convergence); where it is indefinite, CG stops at non-positive curvature (or follows it to
//! the boundary from the first direction) and the region adapts to how well the model predicts
//! the energy — a projected-Newton line search instead crept along such directions (≈4e-8 J per
//! step, DESIGN.md §3). Where few vertices still hold the residual (after the first full step
//! of a registered solve, typically), the next steps are local ones on those vertices alone
//! ([`local_step`]), up to [`LOCAL_RUN`] in a row.
use std::time::Instant;

use nalgebra::{Matrix3, Vector3};

use super::constraints::Attachments;
use super::local_step::local_step;
use super::{ElasticEnergy, Method, SolveReport, SolverError, SolverParams};
use crate::diff::{Curvature, HessianMatrix, HessianPattern, ReusingSolver};
use crate::float::max_keeping_nan;

/// Relative accuracy of each Newton system (inexact Newton forcing term) far from the
/// tolerance; see [`forcing`].
const FORCING: f64 = 1e-4;
/// The loosest relative accuracy of a Newton system.
const MAX_FORCING: f64 = 0.1;
/// How far below the residual tolerance the linear part of the next residual is aimed.
const FORCING_MARGIN: f64 = 0.1;
/// A step is accepted when the actual decrease is at least this fraction of the predicted one.
pub(super) const ACCEPT: f64 = 1e-4;
/// Below this ratio of actual to predicted decrease the radius shrinks to a quarter of the
/// step; above `EXPAND` (with the step on the boundary) it doubles.
const SHRINK: f64 = 0.25;
const EXPAND: f64 = 0.75;
/// The most rejected steps in a row before the solve stops where it is.
const MAX_REJECTIONS: usize = 30;
/// Relative round-off slack on energy comparisons, which lets the last steps near the minimum
/// through.
const ENERGY_SLACK: f64 = 1e-13;
/// The most local steps ([`local_step`]) in a row before a full step.
const LOCAL_RUN: usize = 4;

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
    pub(super) fn value(&self, x: &[Vector3<f64>], rotations: &[Matrix3<f64>]) -> f64 {
        self.energy.value(x, rotations) + self.attachments.map_or(0.0, |a| a.energy(x))
    }

    /// ∂(total energy)/∂x (N), one row per vertex.
    pub(super) fn gradient(
        &self,
        x: &[Vector3<f64>],
        rotations: &[Matrix3<f64>],
    ) -> Vec<Vector3<f64>> {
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
            .fold(0.0, max_keeping_nan)
            / self.energy.characteristic_force()
    }
}

/// Iterates from `x` (boundary conditions applied; `rotations` = polar(A_t(x)), as the caller's
/// start leaves them) to the residual tolerance or the cap; returns the report and the total
/// energy (J) at the start and at the end.
///
/// # Errors
/// [`SolverError::NotPositiveDefinite`] if the projected Hessian cannot be factored.
pub(super) fn solve(
    problem: &NewtonProblem,
    params: &SolverParams,
    linear: &mut ReusingSolver,
    x: &mut [Vector3<f64>],
    rotations: &mut [Matrix3<f64>],
) -> Result<(SolveReport, [f64; 2]), SolverError> {
    let NewtonProblem {
        energy,
        pattern,
        free,
        is_coupled,
        attachments,
    } = *problem;
    let start = Instant::now();
    let mut report = SolveReport::new(Method::Newton);
    let mut gradient = problem.gradient(x, rotations);
    let mut residual = problem.residual(&gradient);
    let mut energy_now = problem.value(x, rotations);
    let energy_start = energy_now;
    report.record(residual, start.elapsed().as_secs_f64());
    let factorizations_before = linear.factorizations();
    let mut radius = f64::INFINITY;
    let assemble = |x: &[Vector3<f64>], rotations: &[Matrix3<f64>], curvature| {
        HessianMatrix::assemble_with(
            pattern,
            energy,
            attachments,
            x,
            rotations,
            is_coupled,
            curvature,
        )
    };
    let mut local_run = 0;
    while residual > params.tolerance && report.iterations < params.max_iterations {
        let local = (local_run < LOCAL_RUN)
            .then(|| local_step(problem, params, x, rotations, &gradient, residual))
            .flatten();
        if let Some(step) = local {
            report.local_steps += 1;
            local_run += 1;
            x.copy_from_slice(&step.x);
            rotations.copy_from_slice(&step.rotations);
            energy_now -= step.decrease;
            gradient = step.gradient;
        } else {
            local_run = 0;
            let gradient_dofs = in_dof_order(pattern, free, &gradient);
            let hessian = assemble(x, rotations, Curvature::Exact);
            let mut accepted = None;
            for _ in 0..MAX_REJECTIONS {
                let step = linear.trust_region_step(
                    pattern,
                    &hessian,
                    || assemble(x, rotations, Curvature::Projected),
                    &gradient_dofs,
                    radius,
                    forcing(residual, params.tolerance),
                )?;
                report.linear_iterations += step.iterations;
                radius = step.radius;
                let trial = Trial::new(problem, x, rotations, &step.step);
                let slack = ENERGY_SLACK * energy_now.abs();
                let predicted = step.predicted_decrease.max(slack).max(f64::MIN_POSITIVE);
                let ratio = (energy_now - trial.energy + slack) / predicted;
                if ratio < SHRINK {
                    radius = SHRINK * step.norm;
                } else if ratio > EXPAND && step.on_boundary {
                    radius *= 2.0;
                }
                if ratio > ACCEPT {
                    accepted = Some(trial);
                    break;
                }
            }
            let Some(trial) = accepted else {
                // No decrease found: stay put (the caller sees the residual unchanged).
                break;
            };
            energy_now = trial.accept(x, rotations);
            gradient = problem.gradient(x, rotations);
        }
        residual = problem.residual(&gradient);
        report.iterations += 1;
        report.factorizations = linear.factorizations() - factorizations_before;
        report.record(residual, start.elapsed().as_secs_f64());
    }
    report.converged = residual <= params.tolerance;
    Ok((report, [energy_start, energy_now]))
}

/// The free vertices' rows of `per_vertex` as one vector in DOF order (zero elsewhere).
fn in_dof_order(pattern: &HessianPattern, free: &[usize], per_vertex: &[Vector3<f64>]) -> Vec<f64> {
    let mut dofs = vec![0.0; pattern.n_dofs()];
    for &v in free {
        let b = pattern
            .vertex_block(v)
            .expect("free vertices are not fixed");
        dofs[3 * b..3 * b + 3].copy_from_slice(per_vertex[v].as_slice());
    }
    dofs
}

/// The forcing term η of a Newton system at dimensionless residual `residual`: after the step
/// the linear part of the residual is about η · residual, and the step's quadratic remainder
/// is far smaller near the solution, so η need only bring it `FORCING_MARGIN` below the
/// tolerance — never tighter than `FORCING` (a step far from the tolerance, whose remainder
/// dominates anyway) nor looser than `MAX_FORCING` (an inexact-Newton choice in the spirit of
/// Eisenstat & Walker, SIAM J. Sci. Comput. 17(1), 1996). A step from a stale
/// preconditioner then stops a few CG iterations earlier on the last Newton iteration.
fn forcing(residual: f64, tolerance: f64) -> f64 {
    (FORCING_MARGIN * tolerance / residual).clamp(FORCING, MAX_FORCING)
}

/// x + s over the free vertices with its rotations and energy, not yet accepted.
struct Trial<'a> {
    free: &'a [usize],
    x: Vec<Vector3<f64>>,
    rotations: Vec<Matrix3<f64>>,
    energy: f64,
}

impl<'a> Trial<'a> {
    /// Evaluates the state `x` moved by `step` (DOF order) on the free vertices.
    fn new(
        problem: &NewtonProblem<'a>,
        x: &[Vector3<f64>],
        rotations: &[Matrix3<f64>],
        step: &[f64],
    ) -> Self {
        let mut moved = x.to_vec();
        for &v in problem.free {
            let b = problem
                .pattern
                .vertex_block(v)
                .expect("free vertices are not fixed");
            moved[v] += Vector3::new(step[3 * b], step[3 * b + 1], step[3 * b + 2]);
        }
        let mut moved_rotations = rotations.to_vec();
        problem
            .energy
            .update_rotations(&moved, &mut moved_rotations);
        let energy = problem.value(&moved, &moved_rotations);
        Self {
            free: problem.free,
            x: moved,
            rotations: moved_rotations,
            energy,
        }
    }

    /// Moves `x` and `rotations` to the trial point; returns its energy (J).
    fn accept(self, x: &mut [Vector3<f64>], rotations: &mut [Matrix3<f64>]) -> f64 {
        for &v in self.free {
            x[v] = self.x[v];
        }
        rotations.copy_from_slice(&self.rotations);
        self.energy
    }
}
