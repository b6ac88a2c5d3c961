//! J_d = dx/dp by implicit differentiation (DESIGN.md §3, paper Eq. 2–4): at an equilibrium
//! ∇_free E = 0, so H_ff dx_f/dp = −H_fc E_c with the exact Hessian; coupled rows are I, fixed
//! rows 0. Also the Schur-complement form that serves every candidate face from one
//! factorization of H₀ (attachment fixed only): dx/dp = H₀⁻¹Bᵀ (B H₀⁻¹ Bᵀ)⁻¹ E₃.
use nalgebra::{DMatrix, Matrix3};

use super::{Factorization, HessianMatrix, HessianPattern};
use crate::dynamics::SolverError;

/// Expands a DOF-ordered n × 3 column-major solution into one 3×3 block per vertex
/// (fixed vertices 0): block\[v\]\[(k, axis)\] = dx_{v,k} / dp_axis.
pub fn per_vertex(
    pattern: &HessianPattern,
    n_vertices: usize,
    columns: &[f64],
) -> Vec<Matrix3<f64>> {
    let n = pattern.n_dofs();
    (0..n_vertices)
        .map(|v| match pattern.vertex_block(v) {
            None => Matrix3::zeros(),
            Some(b) => Matrix3::from_fn(|k, axis| columns[axis * n + 3 * b + k]),
        })
        .collect()
}

/// The right-hand sides of the Jacobian system, n × 3 column-major.
pub fn jacobian_rhs(matrix: &HessianMatrix) -> Vec<f64> {
    let n = matrix.coupling_rhs.len();
    let mut rhs = vec![0.0; 3 * n];
    for (dof, row) in matrix.coupling_rhs.iter().enumerate() {
        for axis in 0..3 {
            rhs[axis * n + dof] = row[axis];
        }
    }
    rhs
}

/// H₀ (exact, nothing coupled) factored once, for the J_d of any candidate coupling.
#[derive(Debug, Clone)]
pub struct AttachmentJacobian {
    factor: Factorization,
}

impl AttachmentJacobian {
    /// Factors `matrix`, which must have been assembled with nothing coupled.
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when H₀ is not positive definite.
    pub fn new(pattern: &HessianPattern, matrix: &HessianMatrix) -> Result<Self, SolverError> {
        Ok(Self {
            factor: Factorization::new(pattern, matrix)?,
        })
    }

    /// H₀⁻¹ rhs for the k columns of `rhs` (n × k, column-major), in place.
    pub fn solve_in_place(&self, rhs: &mut [f64]) {
        self.factor.solve_in_place(rhs);
    }

    /// J_d (one 3×3 block per vertex) when `vertices` are coupled rigidly to the end effector,
    /// by the Schur identity — no refactorization.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] when no coupled vertex is free;
    /// [`SolverError::NotPositiveDefinite`] when B H₀⁻¹ Bᵀ is singular.
    pub fn candidate(
        &self,
        pattern: &HessianPattern,
        n_vertices: usize,
        vertices: &[usize],
    ) -> Result<Vec<Matrix3<f64>>, SolverError> {
        let blocks: Vec<usize> = vertices
            .iter()
            .filter_map(|&v| pattern.vertex_block(v))
            .collect();
        if blocks.is_empty() {
            return Err(SolverError::InvalidInput(
                "no free vertex among the coupled ones".into(),
            ));
        }
        let n = pattern.n_dofs();
        let m = 3 * blocks.len();
        // Y = H₀⁻¹ Bᵀ, one column per coupled DOF.
        let mut y = vec![0.0; n * m];
        for (j, b) in blocks
            .iter()
            .flat_map(|&b| (0..3).map(move |k| 3 * b + k))
            .enumerate()
        {
            y[j * n + b] = 1.0;
        }
        self.solve_in_place(&mut y);
        let dofs: Vec<usize> = blocks
            .iter()
            .flat_map(|&b| (0..3).map(move |k| 3 * b + k))
            .collect();
        let schur = DMatrix::from_fn(m, m, |i, j| y[j * n + dofs[i]]);
        let e3 = DMatrix::from_fn(m, 3, |i, axis| if i % 3 == axis { 1.0 } else { 0.0 });
        let weights = schur
            .cholesky()
            .ok_or_else(|| SolverError::NotPositiveDefinite("B H0^-1 B^T".into()))?
            .solve(&e3);
        let mut columns = vec![0.0; 3 * n];
        for axis in 0..3 {
            for j in 0..m {
                let w = weights[(j, axis)];
                if w != 0.0 {
                    for i in 0..n {
                        columns[axis * n + i] += y[j * n + i] * w;
                    }
                }
            }
        }
        Ok(per_vertex(pattern, n_vertices, &columns))
    }
}
