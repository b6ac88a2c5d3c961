//! The sparsity pattern of the Hessian over the non-fixed vertices (3 DOFs each, lower triangle,
//! compressed columns) and its symbolic Cholesky, built once per mesh and attachment; coupled
//! vertices keep their rows (set to identity at assembly) so every coupling reuses it.
use faer::sparse::linalg::solvers::SymbolicLlt;
use faer::sparse::SymbolicSparseColMat;
use faer::Side;

use crate::dynamics::SolverError;
use crate::mesh::TetMesh;

/// No value slot (an upper-triangle entry, or a fixed vertex).
pub(super) const NO_SLOT: u32 = u32::MAX;

/// Pattern, symbolic factorization and element-to-value maps.
#[derive(Debug, Clone)]
pub struct HessianPattern {
    vertex_block: Vec<Option<usize>>,
    symbolic: SymbolicSparseColMat<usize>,
    llt: SymbolicLlt<usize>,
    /// Per tet: value index of entry (r, c) of block (i, j) at `((i * 4 + j) * 9 + r * 3 + c)`.
    pub(super) tet_slots: Vec<[u32; 144]>,
    /// Per edge: blocks (a, a), (b, b) and the lower one of (a, b) / (b, a), 9 entries each.
    pub(super) edge_slots: Vec<[u32; 27]>,
    /// Per edge: whether the stored off-diagonal block is (b, a), i.e. transposed.
    pub(super) edge_transposed: Vec<bool>,
    /// Both triangles by rows, for parallel products: row starts, column of each entry, and
    /// the index of its value in the lower-triangle storage.
    pub(super) full_row_ptr: Vec<usize>,
    pub(super) full_col: Vec<u32>,
    pub(super) full_slot: Vec<u32>,
}

impl HessianPattern {
    /// Builds the pattern for `mesh` with the vertices `is_fixed` removed.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] when every vertex is fixed; factorization set-up failures.
    pub fn new(mesh: &TetMesh, is_fixed: &[bool]) -> Result<Self, SolverError> {
        let mut vertex_block = vec![None; mesh.n_vertices()];
        let mut n_blocks = 0;
        for (v, slot) in vertex_block.iter_mut().enumerate() {
            if !is_fixed[v] {
                *slot = Some(n_blocks);
                n_blocks += 1;
            }
        }
        if n_blocks == 0 {
            return Err(SolverError::InvalidInput("every vertex is fixed".into()));
        }
        let n = 3 * n_blocks;
        let mut columns: Vec<Vec<usize>> = vec![Vec::new(); n];
        for tet in mesh.tets() {
            for &a in tet {
                for &b in tet {
                    if let (Some(ra), Some(cb)) = (vertex_block[a], vertex_block[b]) {
                        if ra >= cb {
                            for c in 0..3 {
                                for r in 0..3 {
                                    if 3 * ra + r >= 3 * cb + c {
                                        columns[3 * cb + c].push(3 * ra + r);
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for mut rows in columns {
            rows.sort_unstable();
            rows.dedup();
            row_idx.extend(rows);
            col_ptr.push(row_idx.len());
        }
        let (full_row_ptr, full_col, full_slot) = both_triangles_by_rows(n, &col_ptr, &row_idx);
        let symbolic = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        let llt = SymbolicLlt::try_new(symbolic.as_ref(), Side::Lower)
            .map_err(|e| SolverError::InvalidInput(format!("symbolic factorization: {e:?}")))?;
        let mut pattern = Self {
            vertex_block,
            symbolic,
            llt,
            tet_slots: Vec::with_capacity(mesh.tets().len()),
            edge_slots: Vec::with_capacity(mesh.edges().len()),
            edge_transposed: Vec::with_capacity(mesh.edges().len()),
            full_row_ptr,
            full_col,
            full_slot,
        };
        for tet in mesh.tets() {
            let mut slots = [NO_SLOT; 144];
            for i in 0..4 {
                for j in 0..4 {
                    let block = pattern.block_slots(tet[i], tet[j]);
                    slots[(i * 4 + j) * 9..(i * 4 + j + 1) * 9].copy_from_slice(&block);
                }
            }
            pattern.tet_slots.push(slots);
        }
        for &[a, b] in mesh.edges() {
            let mut slots = [NO_SLOT; 27];
            slots[..9].copy_from_slice(&pattern.block_slots(a, a));
            slots[9..18].copy_from_slice(&pattern.block_slots(b, b));
            let transposed = pattern.vertex_block[a] < pattern.vertex_block[b];
            let (row, col) = if transposed { (b, a) } else { (a, b) };
            slots[18..].copy_from_slice(&pattern.block_slots(row, col));
            pattern.edge_slots.push(slots);
            pattern.edge_transposed.push(transposed);
        }
        Ok(pattern)
    }

    /// Number of unknowns (3 per non-fixed vertex).
    pub fn n_dofs(&self) -> usize {
        self.symbolic.nrows()
    }

    /// Block (DOF triple) index of vertex v, `None` if fixed.
    pub fn vertex_block(&self, v: usize) -> Option<usize> {
        self.vertex_block[v]
    }

    /// The compressed-column pattern (lower triangle).
    pub fn symbolic(&self) -> &SymbolicSparseColMat<usize> {
        &self.symbolic
    }

    /// The symbolic Cholesky (reference counted, cheap to clone).
    pub fn symbolic_llt(&self) -> &SymbolicLlt<usize> {
        &self.llt
    }

    /// Number of stored (lower-triangle) entries.
    pub fn n_entries(&self) -> usize {
        self.symbolic.row_idx().len()
    }

    /// Value indices of entry (r, c) of the block (rows of vertex a, columns of vertex b), or
    /// [`NO_SLOT`] where it lies in the upper triangle or a vertex is fixed.
    fn block_slots(&self, a: usize, b: usize) -> [u32; 9] {
        let mut slots = [NO_SLOT; 9];
        let (Some(ra), Some(cb)) = (self.vertex_block[a], self.vertex_block[b]) else {
            return slots;
        };
        for r in 0..3 {
            for c in 0..3 {
                let (row, col) = (3 * ra + r, 3 * cb + c);
                if row >= col {
                    slots[r * 3 + c] = self.slot(row, col) as u32;
                }
            }
        }
        slots
    }

    fn slot(&self, row: usize, col: usize) -> usize {
        let start = self.symbolic.col_ptr()[col];
        let rows = &self.symbolic.row_idx()[start..self.symbolic.col_ptr()[col + 1]];
        start + rows.binary_search(&row).expect("entry in pattern")
    }
}

/// Row-wise layout of the full symmetric matrix from its lower triangle in compressed columns:
/// entry (r, c) with r ≥ c at slot k appears in row r (column c) and, off the diagonal, in
/// row c (column r). Rows come out sorted by column.
fn both_triangles_by_rows(
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
) -> (Vec<usize>, Vec<u32>, Vec<u32>) {
    let mut rows: Vec<Vec<(u32, u32)>> = vec![Vec::new(); n];
    for col in 0..n {
        for (k, &row) in row_idx
            .iter()
            .enumerate()
            .take(col_ptr[col + 1])
            .skip(col_ptr[col])
        {
            rows[row].push((col as u32, k as u32));
            if row != col {
                rows[col].push((row as u32, k as u32));
            }
        }
    }
    let mut row_ptr = Vec::with_capacity(n + 1);
    let (mut cols, mut slots) = (Vec::new(), Vec::new());
    row_ptr.push(0);
    for mut row in rows {
        row.sort_unstable();
        for (c, k) in row {
            cols.push(c);
            slots.push(k);
        }
        row_ptr.push(cols.len());
    }
    (row_ptr, cols, slots)
}
