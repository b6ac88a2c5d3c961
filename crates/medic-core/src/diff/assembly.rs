//! Numeric assembly of the Hessian into the fixed pattern, with the coupled vertices' rows and
//! columns replaced by identity (their DOFs are prescribed) and the removed coupling columns
//! kept as the right-hand side of the Jacobian system.
use std::cell::RefCell;

use faer::sparse::SparseColMatRef;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::pattern::{HessianPattern, EDGE_ENTRIES, TET_BLOCKS, TET_ENTRIES};
use crate::dynamics::constraints::Attachments;
use crate::dynamics::ElasticEnergy;

thread_local! {
    /// The element blocks of the last assembly on this thread (n_tets · TET_ENTRIES +
    /// n_edges · EDGE_ENTRIES values, megabytes), kept: every entry is overwritten, so a fresh
    /// zeroed buffer per assembly only cost its memset.
    static ELEMENT_BLOCKS: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
}

/// The fewest matrix rows per rayon task of a product (a row is about 40 multiply-adds).
const ROWS_PER_TASK: usize = 512;

/// Which Hessian to assemble.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Curvature {
    /// The exact Hessian (for J_d).
    Exact,
    /// Each element's Hessian projected onto the PSD cone (Newton's preconditioner where the
    /// exact Hessian is not positive definite; the loop's J_d fall-back).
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
        Self::assemble_with(pattern, energy, None, x, rotations, is_coupled, curvature)
    }

    /// [`HessianMatrix::assemble`] with soft attachment terms added (their triangles' vertices
    /// share tets, so their blocks lie in the pattern).
    pub fn assemble_with(
        pattern: &HessianPattern,
        energy: &ElasticEnergy,
        attachments: Option<&Attachments>,
        x: &[Vector3<f64>],
        rotations: &[Matrix3<f64>],
        is_coupled: &[bool],
        curvature: Curvature,
    ) -> Self {
        let projected = curvature == Curvature::Projected;
        let n_tets = energy.shape.tets.len();
        let len = n_tets * TET_ENTRIES + energy.distance.edges.len() * EDGE_ENTRIES;
        let element_values = |buffer: &mut [f64]| {
            Self::element_values(pattern, energy, x, rotations, projected, buffer)
        };
        let mut values = ELEMENT_BLOCKS.with(|cell| match cell.try_borrow_mut() {
            Ok(mut buffer) => {
                buffer.resize(len, 0.0);
                element_values(&mut buffer[..len])
            }
            // Re-entered by a task rayon ran on this thread while it waited inside an
            // assembly: a buffer of its own.
            Err(_) => element_values(&mut vec![0.0; len]),
        });
        if let Some(attachments) = attachments {
            for (vertices, weights) in attachments.hessian_weights() {
                for (i, &a) in vertices.iter().enumerate() {
                    for (j, &b) in vertices.iter().enumerate() {
                        pattern.add_scaled_identity(&mut values, a, b, weights[i][j]);
                    }
                }
            }
            attachments.for_each_disc_block(x, |a, b, block| {
                pattern.add_block(&mut values, a, b, block);
            });
        }
        let mut matrix = Self {
            values,
            coupling_rhs: vec![[0.0; 3]; pattern.n_dofs()],
        };
        matrix.prescribe(pattern, is_coupled);
        matrix
    }

    /// The elastic Hessian's values in the pattern's order: every element's blocks written into
    /// `buffer` (all of it is overwritten), then gathered per pattern entry.
    fn element_values(
        pattern: &HessianPattern,
        energy: &ElasticEnergy,
        x: &[Vector3<f64>],
        rotations: &[Matrix3<f64>],
        projected: bool,
        buffer: &mut [f64],
    ) -> Vec<f64> {
        let n_tets = energy.shape.tets.len();
        let (tet_part, edge_part) = buffer.split_at_mut(n_tets * TET_ENTRIES);
        tet_part
            .par_chunks_mut(TET_ENTRIES)
            .enumerate()
            .for_each(|(t, out)| {
                let blocks = energy.tet_hessian(x, t, &rotations[t], projected);
                for (b, &(i, j)) in TET_BLOCKS.iter().enumerate() {
                    write_block(&mut out[b * 9..(b + 1) * 9], &blocks[i][j], 1.0);
                }
            });
        edge_part
            .par_chunks_mut(EDGE_ENTRIES)
            .enumerate()
            .for_each(|(e, out)| {
                let block = energy.distance.hessian_block(x, e, projected);
                write_block(&mut out[..9], &block, 1.0);
                write_block(&mut out[9..], &block, -1.0);
            });
        let buffer = &*buffer;
        (0..pattern.n_entries())
            .into_par_iter()
            .map(|slot| {
                pattern.gather_src[pattern.gather_ptr[slot]..pattern.gather_ptr[slot + 1]]
                    .iter()
                    .map(|&source| buffer[source as usize])
                    .sum()
            })
            .collect()
    }

    /// The matrix as a faer view.
    pub fn as_faer<'a>(&'a self, pattern: &'a HessianPattern) -> SparseColMatRef<'a, usize, f64> {
        SparseColMatRef::new(pattern.symbolic().as_ref(), &self.values)
    }

    /// Y = H̃ X for the k columns of `x` (n × k, column-major), rows in parallel, all columns
    /// in one pass over the matrix (the product is memory-bound: J_d's three columns cost
    /// little more than one).
    pub fn multiply(&self, pattern: &HessianPattern, x: &[f64], y: &mut [f64]) {
        let n = pattern.n_dofs();
        let k = x.len() / n;
        let (row_ptr, slot, col) = (&pattern.full_row_ptr, &pattern.full_slot, &pattern.full_col);
        let row_product = |row: usize, out: &mut [f64]| {
            out.fill(0.0);
            for e in row_ptr[row]..row_ptr[row + 1] {
                let (value, c) = (self.values[slot[e] as usize], col[e] as usize);
                for (j, o) in out.iter_mut().enumerate() {
                    *o += value * x[j * n + c];
                }
            }
        };
        if k == 1 {
            y.par_iter_mut()
                .with_min_len(ROWS_PER_TASK)
                .enumerate()
                .for_each(|(row, out)| row_product(row, std::slice::from_mut(out)));
            return;
        }
        let mut by_rows = vec![0.0; n * k];
        by_rows
            .par_chunks_mut(k)
            .with_min_len(ROWS_PER_TASK)
            .enumerate()
            .for_each(|(row, out)| row_product(row, out));
        for (row, values) in by_rows.chunks_exact(k).enumerate() {
            for (j, &value) in values.iter().enumerate() {
                y[j * n + row] = value;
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

/// Writes `sign · block` row-major into `out` (9 entries).
fn write_block(out: &mut [f64], block: &Matrix3<f64>, sign: f64) {
    for r in 0..3 {
        for c in 0..3 {
            out[r * 3 + c] = sign * block[(r, c)];
        }
    }
}
