//! Preconditioned conjugate gradients with a (possibly stale) factorization as preconditioner:
//! how the loop reuses one factorization across control steps (DESIGN.md §3 "Cost").
use super::{Factorization, HessianMatrix, HessianPattern};

/// How a CG solve ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CgOutcome {
    /// Iterations run.
    pub iterations: usize,
    /// ‖b − A x‖ / ‖b‖ at the end.
    pub relative_residual: f64,
    /// Whether the tolerance was reached.
    pub converged: bool,
    /// Whether a direction of non-positive curvature was met (the matrix is not positive
    /// definite); the iterate is then the last good one.
    pub indefinite: bool,
}

/// Solves A x = b (A = `matrix`) from the initial guess in `x` to relative residual `tolerance`
/// within `max_iterations`, preconditioned by `preconditioner`.
pub fn pcg(
    pattern: &HessianPattern,
    matrix: &HessianMatrix,
    preconditioner: &Factorization,
    b: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_iterations: usize,
) -> CgOutcome {
    let n = b.len();
    let norm_b = dot(b, b).sqrt();
    if norm_b == 0.0 {
        x.fill(0.0);
        return CgOutcome {
            iterations: 0,
            relative_residual: 0.0,
            converged: true,
            indefinite: false,
        };
    }
    let mut ax = vec![0.0; n];
    matrix.multiply(pattern, x, &mut ax);
    let mut r: Vec<f64> = b.iter().zip(&ax).map(|(b, a)| b - a).collect();
    let mut z = r.clone();
    preconditioner.solve_in_place(&mut z, n);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut ap = vec![0.0; n];
    let mut outcome = CgOutcome {
        iterations: 0,
        relative_residual: dot(&r, &r).sqrt() / norm_b,
        converged: false,
        indefinite: false,
    };
    while outcome.relative_residual > tolerance && outcome.iterations < max_iterations {
        matrix.multiply(pattern, &p, &mut ap);
        let curvature = dot(&p, &ap);
        if curvature <= 0.0 {
            outcome.indefinite = true;
            return outcome;
        }
        let alpha = rz / curvature;
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        z.copy_from_slice(&r);
        preconditioner.solve_in_place(&mut z, n);
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
        outcome.iterations += 1;
        outcome.relative_residual = dot(&r, &r).sqrt() / norm_b;
    }
    outcome.converged = outcome.relative_residual <= tolerance;
    outcome
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}
