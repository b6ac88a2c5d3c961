//! Solving with an assembled Hessian while reusing the last factorization (DESIGN.md §3
//! "Cost"): preconditioned CG with the stale factor first, a fresh factorization when CG fails
//! or, for the next solve, when it needed more than a set number of iterations.
use super::{pcg, Factorization, HessianMatrix, HessianPattern};
use crate::dynamics::SolverError;

/// When to trust the stale factorization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReusePolicy {
    /// CG iterations allowed before giving up on the stale factor and refactoring.
    pub max_iterations: usize,
    /// A solve that needed more CG iterations than this refactors on the next call.
    pub refactor_after: usize,
}

impl Default for ReusePolicy {
    fn default() -> Self {
        Self {
            max_iterations: 40,
            refactor_after: 12,
        }
    }
}

/// What one reusing solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinearSolveReport {
    /// CG iterations (summed over right-hand sides).
    pub cg_iterations: usize,
    /// Whether a fresh numeric factorization was made.
    pub factorized: bool,
}

/// Holds the last factorization between solves.
#[derive(Debug, Clone, Default)]
pub struct ReusingSolver {
    factor: Option<Factorization>,
    refactor_next: bool,
    /// The policy.
    pub policy: ReusePolicy,
}

impl ReusingSolver {
    /// Drops the stored factorization (e.g. when the coupling changes).
    pub fn invalidate(&mut self) {
        self.factor = None;
    }

    /// Overwrites the k columns of `rhs` (n × k, column-major) with the solutions of
    /// `matrix` · X = rhs, each to relative residual `tolerance` when CG is used (a fresh
    /// factorization solves to round-off).
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when the fresh Cholesky fails.
    pub fn solve(
        &mut self,
        pattern: &HessianPattern,
        matrix: &HessianMatrix,
        rhs: &mut [f64],
        tolerance: f64,
    ) -> Result<LinearSolveReport, SolverError> {
        let n = pattern.n_dofs();
        let mut report = LinearSolveReport::default();
        if let (Some(factor), false) = (&self.factor, self.refactor_next) {
            let mut solution = vec![0.0; rhs.len()];
            let mut all_converged = true;
            let mut most = 0;
            for (b, x) in rhs.chunks_exact(n).zip(solution.chunks_exact_mut(n)) {
                let outcome = pcg(
                    pattern,
                    matrix,
                    factor,
                    b,
                    x,
                    tolerance,
                    self.policy.max_iterations,
                );
                report.cg_iterations += outcome.iterations;
                most = most.max(outcome.iterations);
                if !outcome.converged || outcome.indefinite {
                    all_converged = false;
                    break;
                }
            }
            if all_converged {
                rhs.copy_from_slice(&solution);
                self.refactor_next = most > self.policy.refactor_after;
                return Ok(report);
            }
        }
        let factor = Factorization::new(pattern, matrix)?;
        factor.solve_in_place(rhs, n);
        self.factor = Some(factor);
        self.refactor_next = false;
        report.factorized = true;
        Ok(report)
    }
}
