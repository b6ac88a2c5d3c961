//! Numeric assembly of the Hessian into the fixed pattern, with the coupled vertices' rows and
//! columns replaced by identity (their DOFs are prescribed) and the removed coupling columns
//! kept as the right-hand side of the Jacobian system.
use faer::sparse::SparseColMatRef;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::pattern::{HessianPattern, NO_SLOT};
use crate::dynamics::ElasticEnergy;

/// Which Hessian to assemble.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Curvature {
    /// The exact Hessian (for J_d).
    Exact,
    /// Each element's Hessian projected onto the PSD cone (for Newton search directions).
    Projected,
}

/// Hessian values in the pattern's order plus what was removed for the coupled vertices.
#[derive(Debug, Clone)]
pub struct HessianMatrix {
    /// Lower-triangle values, in the pattern's order.
    pub values: Vec<f64>,
    /// −Σ_{c coupled} H_{i,c} for every DOF (3 columns, one per end-effector axis), so that
    /// dx/dp solves H̃ X = rhs with rhs = I on the coupled rows (set here too).
    pub coupling_rhs: Vec<[f64; 3]>,
}

impl HessianMatrix {
    /// Assembles the Hessian of `energy` at `x` (`rotations` = polar(A_t(x))) with the vertices
    /// `is_coupled` prescribed.
    pub fn assemble(
        pattern: &HessianPattern,
        energy: &ElasticEnergy,
        x: &[Vector3<f64>],
        rotations: &[Matrix3<f64>],
        is_coupled: &[bool],
        curvature: Curvature,
    ) -> Self {
        let projected = curvature == Curvature::Projected;
        let mut values = vec![0.0; pattern.n_entries()];
        let tets: Vec<[[Matrix3<f64>; 4]; 4]> = (0..energy.shape.tets.len())
            .into_par_iter()
            .map(|t| energy.shape.hessian(x, t, &rotations[t], projected))
            .collect();
        for (blocks, slots) in tets.iter().zip(&pattern.tet_slots) {
            for (ij, block) in blocks.iter().flatten().enumerate() {
                scatter(&mut values, &slots[ij * 9..(ij + 1) * 9], block, 1.0);
            }
        }
        let edges: Vec<Matrix3<f64>> = (0..energy.distance.edges.len())
            .into_par_iter()
            .map(|e| energy.distance.hessian_block(x, e, projected))
            .collect();
        for (e, block) in edges.iter().enumerate() {
            let slots = &pattern.edge_slots[e];
            scatter(&mut values, &slots[..9], block, 1.0);
            scatter(&mut values, &slots[9..18], block, 1.0);
            // K is symmetric, so the transposed off-diagonal block is −K as well.
            scatter(&mut values, &slots[18..], block, -1.0);
        }
        let mut matrix = Self {
            values,
            coupling_rhs: vec![[0.0; 3]; pattern.n_dofs()],
        };
        matrix.prescribe(pattern, is_coupled);
        matrix
    }

    /// The matrix as a faer view.
    pub fn as_faer<'a>(&'a self, pattern: &'a HessianPattern) -> SparseColMatRef<'a, usize, f64> {
        SparseColMatRef::new(pattern.symbolic().as_ref(), &self.values)
    }

    /// Y = H̃ X for the k columns of `x` (n × k, column-major), rows in parallel.
    pub fn multiply(&self, pattern: &HessianPattern, x: &[f64], y: &mut [f64]) {
        let n = pattern.n_dofs();
        let k = x.len() / n;
        let row_ptr = &pattern.full_row_ptr;
        let products: Vec<f64> = (0..n)
            .into_par_iter()
            .flat_map_iter(|row| {
                let entries = row_ptr[row]..row_ptr[row + 1];
                (0..k).map(move |column| {
                    let x = &x[column * n..(column + 1) * n];
                    entries
                        .clone()
                        .map(|e| {
                            self.values[pattern.full_slot[e] as usize]
                                * x[pattern.full_col[e] as usize]
                        })
                        .sum::<f64>()
                })
            })
            .collect();
        for (row, values) in products.chunks_exact(k).enumerate() {
            for (column, value) in values.iter().enumerate() {
                y[column * n + row] = *value;
            }
        }
    }

    /// Moves the coupled DOFs' columns to the right-hand side and sets their rows/columns to
    /// identity.
    fn prescribe(&mut self, pattern: &HessianPattern, is_coupled: &[bool]) {
        let mut dof_coupled = vec![false; pattern.n_dofs()];
        for (v, &coupled) in is_coupled.iter().enumerate() {
            if let (true, Some(b)) = (coupled, pattern.vertex_block(v)) {
                dof_coupled[3 * b..3 * b + 3].fill(true);
            }
        }
        let col_ptr = pattern.symbolic().col_ptr();
        let row_idx = pattern.symbolic().row_idx();
        let Self {
            values,
            coupling_rhs,
        } = self;
        for col in 0..pattern.n_dofs() {
            let entries = col_ptr[col]..col_ptr[col + 1];
            for (&row, value) in row_idx[entries.clone()].iter().zip(&mut values[entries]) {
                match (dof_coupled[row], dof_coupled[col]) {
                    (false, false) => continue,
                    (false, true) => coupling_rhs[row][col % 3] -= *value,
                    (true, false) => coupling_rhs[col][row % 3] -= *value,
                    (true, true) => {}
                }
                *value = if row == col { 1.0 } else { 0.0 };
            }
        }
        for (dof, &coupled) in dof_coupled.iter().enumerate() {
            if coupled {
                coupling_rhs[dof] = [0.0; 3];
                coupling_rhs[dof][dof % 3] = 1.0;
            }
        }
    }
}

fn scatter(values: &mut [f64], slots: &[u32], block: &Matrix3<f64>, sign: f64) {
    for r in 0..3 {
        for c in 0..3 {
            let slot = slots[r * 3 + c];
            if slot != NO_SLOT {
                values[slot as usize] += sign * block[(r, c)];
            }
        }
    }
}
