//! Preconditioned conjugate gradients with a (possibly stale) factorization as preconditioner:
//! how the loop reuses one factorization across control steps (DESIGN.md §3 "Cost"). Several
//! right-hand sides run in lockstep so that each iteration makes one multi-column product and
//! one multi-column triangular solve.
use crate::float::max_keeping_nan;

use super::{Factorization, HessianMatrix, HessianPattern};

/// How a CG solve ended (over all right-hand sides).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CgOutcome {
    /// Iterations run (lockstep iterations, not summed over columns).
    pub iterations: usize,
    /// Largest ‖b − A x‖ / ‖b‖ over the columns at the end.
    pub relative_residual: f64,
    /// Whether every column reached the tolerance.
    pub converged: bool,
    /// Whether a direction of non-positive curvature was met (the matrix is not positive
    /// definite).
    pub indefinite: bool,
}

/// Solves A X = B for the k columns of `b` (n × k, column-major) from the initial guess in `x`
/// to relative residual `tolerance` per column within `max_iterations`, preconditioned by
/// `preconditioner`.
pub fn pcg(
    pattern: &HessianPattern,
    matrix: &HessianMatrix,
    preconditioner: &Factorization,
    b: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_iterations: usize,
) -> CgOutcome {
    let n = pattern.n_dofs();
    let k = b.len() / n;
    let norms: Vec<f64> = b.chunks_exact(n).map(|c| dot(c, c).sqrt()).collect();
    let mut r = vec![0.0; n * k];
    matrix.multiply(pattern, x, &mut r);
    for (ri, bi) in r.iter_mut().zip(b) {
        *ri = bi - *ri;
    }
    let relative = |r: &[f64], c: usize| {
        let column = &r[c * n..(c + 1) * n];
        if norms[c] == 0.0 {
            0.0
        } else {
            dot(column, column).sqrt() / norms[c]
        }
    };
    let mut active: Vec<usize> = (0..k).filter(|&c| relative(&r, c) > tolerance).collect();
    let mut z = gather(&r, &active, n);
    preconditioner.solve_in_place(&mut z);
    let mut p = z.clone();
    let mut rz: Vec<f64> = active
        .iter()
        .enumerate()
        .map(|(a, &c)| dot(&r[c * n..(c + 1) * n], &z[a * n..(a + 1) * n]))
        .collect();
    let mut outcome = CgOutcome {
        iterations: 0,
        relative_residual: 0.0,
        converged: false,
        indefinite: false,
    };
    let mut ap = vec![0.0; p.len()];
    while !active.is_empty() && outcome.iterations < max_iterations {
        ap.resize(p.len(), 0.0);
        matrix.multiply(pattern, &p, &mut ap);
        for (a, &c) in active.iter().enumerate() {
            let (pa, apa) = (&p[a * n..(a + 1) * n], &ap[a * n..(a + 1) * n]);
            let curvature = dot(pa, apa);
            if curvature <= 0.0 {
                outcome.indefinite = true;
                outcome.relative_residual = f64::INFINITY;
                return outcome;
            }
            let alpha = rz[a] / curvature;
            for i in 0..n {
                x[c * n + i] += alpha * pa[i];
                r[c * n + i] -= alpha * apa[i];
            }
        }
        outcome.iterations += 1;
        let still: Vec<usize> = (0..active.len())
            .filter(|&a| relative(&r, active[a]) > tolerance)
            .collect();
        let next: Vec<usize> = still.iter().map(|&a| active[a]).collect();
        let mut z_next = gather(&r, &next, n);
        preconditioner.solve_in_place(&mut z_next);
        let mut p_next = vec![0.0; z_next.len()];
        let mut rz_next = Vec::with_capacity(next.len());
        for (b_index, &a) in still.iter().enumerate() {
            let c = active[a];
            let zb = &z_next[b_index * n..(b_index + 1) * n];
            let value = dot(&r[c * n..(c + 1) * n], zb);
            let beta = value / rz[a];
            for i in 0..n {
                p_next[b_index * n + i] = zb[i] + beta * p[a * n + i];
            }
            rz_next.push(value);
        }
        active = next;
        p = p_next;
        rz = rz_next;
    }
    outcome.relative_residual = (0..k).map(|c| relative(&r, c)).fold(0.0, max_keeping_nan);
    outcome.converged = active.is_empty();
    outcome
}

/// The columns `columns` of `r` (n rows), contiguous.
fn gather(r: &[f64], columns: &[usize], n: usize) -> Vec<f64> {
    columns
        .iter()
        .flat_map(|&c| r[c * n..(c + 1) * n].iter().copied())
        .collect()
}

/// aᵀb.
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}
