//! Solving with an assembled Hessian while reusing the last factorization (DESIGN.md §3
//! "Cost"): preconditioned CG with the stale factor first, a fresh factorization when CG fails
//! or, for the next solves, when it needed more than a set number of iterations — one fresh
//! factorization after a slow reuse; after a reuse that needed more than twice that number,
//! twice as many as after the last such one (up to [`MAX_FRESH_RUN`]), so a sequence of
//! matrices that the previous factor never serves (the loop's J_d at successive registered
//! states) stops paying for the failed reuse. A
//! direction of non-positive curvature met by CG proves the matrix is not positive definite:
//! that is reported at once, without the factorization that would fail. Newton's trust-region
//! steps reuse the factorization the same way as their preconditioner.
use std::time::Instant;

use super::{pcg, steihaug, Factorization, HessianMatrix, HessianPattern, TrustRegionStep};
use crate::dynamics::SolverError;

/// The most solves in a row that factor afresh without trying the stale factor.
pub const MAX_FRESH_RUN: usize = 16;

/// When to trust the stale factorization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReusePolicy {
    /// CG iterations allowed before giving up on the stale factor and refactoring.
    pub max_iterations: usize,
    /// A solve that needed more CG iterations than this refactors on the next call(s).
    pub refactor_after: usize,
}

impl Default for ReusePolicy {
    fn default() -> Self {
        Self {
            max_iterations: 40,
            refactor_after: 3,
        }
    }
}

/// What one reusing solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinearSolveReport {
    /// CG iterations (right-hand sides run in lockstep).
    pub cg_iterations: usize,
    /// Whether a fresh numeric factorization was made.
    pub factorized: bool,
    /// Wall time (s) of the fresh numeric factorization (0 when none).
    pub factorization_seconds: f64,
    /// Wall time (s) of the whole solve, CG and factorization included.
    pub seconds: f64,
}

/// Holds the last factorization between solves.
#[derive(Debug, Clone)]
pub struct ReusingSolver {
    factor: Option<Factorization>,
    /// Solves still to factor afresh before the stale factor is tried again.
    fresh_run: usize,
    /// The length of the next fresh run after a slow reuse (doubles while reuse stays slow).
    next_fresh_run: usize,
    factorizations: usize,
    /// The policy.
    pub policy: ReusePolicy,
}

impl Default for ReusingSolver {
    fn default() -> Self {
        Self {
            factor: None,
            fresh_run: 0,
            next_fresh_run: 1,
            factorizations: 0,
            policy: ReusePolicy::default(),
        }
    }
}

impl ReusingSolver {
    /// Fresh factorizations attempted so far (failed ones included; a single-precision
    /// attempt and the double-precision one that replaces it when it breaks down count once).
    pub fn factorizations(&self) -> usize {
        self.factorizations
    }

    /// Drops the stored factorization (e.g. when the coupling changes).
    pub fn invalidate(&mut self) {
        self.factor = None;
    }

    /// Makes the next solve factor afresh, for a matrix known to have changed more than a
    /// stale factor preconditions well.
    pub fn refactor_next(&mut self) {
        self.fresh_run = self.fresh_run.max(1);
    }

    /// The stored factor, unless this solve is to factor afresh.
    fn stale(&mut self) -> Option<&Factorization> {
        if self.fresh_run > 0 {
            self.fresh_run -= 1;
            return None;
        }
        self.factor.as_ref()
    }

    /// Records how many CG iterations a reuse of the stale factor took (`None`: it failed): up
    /// to `refactor_after`, reuse goes on; up to twice that, the next solve factors afresh;
    /// beyond (or failed), the next run of fresh solves is twice the last such run.
    fn reused(&mut self, iterations: Option<usize>) {
        let limit = self.policy.refactor_after;
        match iterations {
            Some(n) if n <= limit => self.next_fresh_run = 1,
            Some(n) if n <= 2 * limit => {
                self.fresh_run = 1;
                self.next_fresh_run = 1;
            }
            _ => {
                self.fresh_run = self.next_fresh_run;
                self.next_fresh_run = (2 * self.next_fresh_run).min(MAX_FRESH_RUN);
            }
        }
    }

    /// Overwrites the k columns of `rhs` (n × k, column-major) with the solutions of
    /// `matrix` · X = rhs, each to relative residual `tolerance` by CG preconditioned with the
    /// stale factor, else with a fresh single-precision one (else, where CG on that does not
    /// converge, by a direct double-precision solve). `guess` (same layout) starts CG near the
    /// answer, e.g. the previous control step's solution.
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when CG meets non-positive curvature or the fresh
    /// Cholesky fails.
    pub fn solve(
        &mut self,
        pattern: &HessianPattern,
        matrix: &HessianMatrix,
        rhs: &mut [f64],
        guess: Option<&[f64]>,
        tolerance: f64,
    ) -> Result<LinearSolveReport, SolverError> {
        let start = Instant::now();
        let mut report = LinearSolveReport::default();
        let max_iterations = self.policy.max_iterations;
        let mut iterate = |factor: &Factorization, rhs: &mut [f64]| {
            let mut solution = guess.map_or_else(|| vec![0.0; rhs.len()], <[f64]>::to_vec);
            let outcome = pcg(
                pattern,
                matrix,
                factor,
                rhs,
                &mut solution,
                tolerance,
                max_iterations,
            );
            report.cg_iterations += outcome.iterations;
            if outcome.indefinite {
                return Err(SolverError::NotPositiveDefinite(format!(
                    "CG met a direction of non-positive curvature after {} iterations",
                    outcome.iterations
                )));
            }
            if outcome.converged {
                rhs.copy_from_slice(&solution);
            }
            Ok(outcome.converged.then_some(outcome.iterations))
        };
        if let Some(factor) = self.stale() {
            let iterations = iterate(factor, rhs)?;
            self.reused(iterations);
            if iterations.is_some() {
                report.seconds = start.elapsed().as_secs_f64();
                return Ok(report);
            }
        }
        let factor_start = Instant::now();
        self.factorizations += 1;
        let mut factor = Factorization::preconditioner(pattern, matrix)?;
        report.factorization_seconds = factor_start.elapsed().as_secs_f64();
        report.factorized = true;
        let solved = !factor.is_direct() && iterate(&factor, rhs)?.is_some();
        if !solved {
            if !factor.is_direct() {
                self.factorizations += 1;
                factor = Factorization::new(pattern, matrix)?;
            }
            factor.solve_in_place(rhs);
        }
        self.factor = Some(factor);
        report.seconds = start.elapsed().as_secs_f64();
        Ok(report)
    }

    /// The trust-region Newton step for the model with gradient `gradient` (DOF order) and
    /// Hessian `matrix` within M-norm radius `radius` ([`steihaug`]), preconditioned by the
    /// stored factorization while it serves (a usable step within the policy's iterations). A
    /// fresh preconditioner is the single-precision Cholesky of `matrix`; where that breaks
    /// down (not positive definite), it is that of `positive_definite()` (the PSD-projected
    /// Hessian; in double precision where single breaks down), and this step is that of the
    /// projected model (on the exact one, preconditioned by the projected factor, CG took
    /// 4–8 iterations and the steps were predicted worse: docs/decisions.md).
    /// The fresh step is returned wherever CG stopped (every CG iterate lowers the model).
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when neither matrix can be factored.
    pub fn trust_region_step(
        &mut self,
        pattern: &HessianPattern,
        matrix: &HessianMatrix,
        positive_definite: impl FnOnce() -> HessianMatrix,
        gradient: &[f64],
        radius: f64,
        tolerance: f64,
    ) -> Result<TrustRegionStep, SolverError> {
        let max_iterations = self.policy.max_iterations;
        let step = |model: &HessianMatrix, factor: &Factorization| {
            steihaug(
                pattern,
                model,
                factor,
                gradient,
                radius,
                tolerance,
                max_iterations,
            )
        };
        if let Some(factor) = self.stale() {
            let reused = step(matrix, factor);
            if reused.is_usable() {
                self.reused(Some(reused.iterations));
                return Ok(reused);
            }
            self.reused(None);
        }
        self.factorizations += 1;
        let (factor, fresh) = match Factorization::single(pattern, matrix) {
            Err(SolverError::NotPositiveDefinite(_)) => {
                self.factorizations += 1;
                let projected = positive_definite();
                let factor = Factorization::preconditioner(pattern, &projected)?;
                let fresh = step(&projected, &factor);
                (factor, fresh)
            }
            result => {
                let factor = result?;
                let fresh = step(matrix, &factor);
                (factor, fresh)
            }
        };
        self.factor = Some(factor);
        Ok(fresh)
    }
}
