//! The sparsity pattern of the Hessian over the non-fixed vertices (3 DOFs each, lower triangle,
//! compressed columns) and its symbolic Cholesky, built once per mesh and attachment; coupled
//! vertices keep their rows (set to identity at assembly) so every coupling reuses it.
use faer::sparse::SymbolicSparseColMat;
use nalgebra::Matrix3;

use super::SupernodalSymbolic;
use crate::dynamics::SolverError;
use crate::mesh::TetMesh;

/// No value slot (an upper-triangle entry, or a fixed vertex).
const NO_SLOT: u32 = u32::MAX;
/// The (i, j), i ≤ j, local vertex pairs of a tet whose 3×3 blocks the assembly buffer holds
/// (the element Hessian is symmetric: block (j, i) is the transpose of block (i, j)).
pub(super) const TET_BLOCKS: [(usize, usize); 10] = [
    (0, 0),
    (0, 1),
    (0, 2),
    (0, 3),
    (1, 1),
    (1, 2),
    (1, 3),
    (2, 2),
    (2, 3),
    (3, 3),
];
/// Entries of one tet's upper blocks in the assembly buffer.
pub(super) const TET_ENTRIES: usize = 9 * TET_BLOCKS.len();
/// Entries of one edge in the assembly buffer: its block K, then −K.
pub(super) const EDGE_ENTRIES: usize = 18;

/// Pattern, symbolic factorization and element-to-value maps.
#[derive(Debug, Clone)]
pub struct HessianPattern {
    vertex_block: Vec<Option<usize>>,
    symbolic: SymbolicSparseColMat<usize>,
    cholesky: SupernodalSymbolic,
    /// Assembly by gathering, so that it runs in parallel and sums in a fixed order: value
    /// slot s is the sum of the element contributions `gather_src[gather_ptr[s]..gather_ptr[s + 1]]`,
    /// indices into a flat buffer of [`TET_ENTRIES`] entries per tet (entry (r, c) of the
    /// b-th block of [`TET_BLOCKS`] at b·9 + r·3 + c) followed by [`EDGE_ENTRIES`] per edge
    /// (K, then −K).
    pub(super) gather_ptr: Vec<usize>,
    pub(super) gather_src: Vec<u32>,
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
        let cholesky = SupernodalSymbolic::new(symbolic.as_ref())?;
        let mut pattern = Self {
            vertex_block,
            symbolic,
            cholesky,
            gather_ptr: Vec::new(),
            gather_src: Vec::new(),
            full_row_ptr,
            full_col,
            full_slot,
        };
        // (slot, buffer index) for every stored contribution, then grouped by slot.
        let mut pairs: Vec<(u32, u32)> = Vec::new();
        for (t, tet) in mesh.tets().iter().enumerate() {
            for (b, &(i, j)) in TET_BLOCKS.iter().enumerate() {
                let base = t * TET_ENTRIES + b * 9;
                // Block (i, j) as stored, and block (j, i) as its transpose: entry (r, c) of
                // block (j, i) is entry (c, r) of block (i, j).
                let mirrors = if i == j { 1 } else { 2 };
                for (row, col, transposed) in
                    [(i, j, false), (j, i, true)].into_iter().take(mirrors)
                {
                    for (entry, &slot) in pattern.block_slots(tet[row], tet[col]).iter().enumerate()
                    {
                        if slot != NO_SLOT {
                            let source = if transposed {
                                (entry % 3) * 3 + entry / 3
                            } else {
                                entry
                            };
                            pairs.push((slot, (base + source) as u32));
                        }
                    }
                }
            }
        }
        let edge_base = mesh.tets().len() * TET_ENTRIES;
        for (e, &[a, b]) in mesh.edges().iter().enumerate() {
            let base = edge_base + e * EDGE_ENTRIES;
            let lower = if pattern.vertex_block[a] < pattern.vertex_block[b] {
                (b, a)
            } else {
                (a, b)
            };
            // K on both diagonal blocks; −K (symmetric, so also its transpose) off the diagonal.
            for (block, offset) in [((a, a), 0), ((b, b), 0), (lower, 9)] {
                for (entry, &slot) in pattern.block_slots(block.0, block.1).iter().enumerate() {
                    if slot != NO_SLOT {
                        pairs.push((slot, (base + offset + entry) as u32));
                    }
                }
            }
        }
        pairs.sort_unstable();
        pattern.gather_ptr = vec![0; pattern.n_entries() + 1];
        for &(slot, _) in &pairs {
            pattern.gather_ptr[slot as usize + 1] += 1;
        }
        for s in 0..pattern.n_entries() {
            pattern.gather_ptr[s + 1] += pattern.gather_ptr[s];
        }
        pattern.gather_src = pairs.into_iter().map(|(_, source)| source).collect();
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

    /// The symbolic supernodal Cholesky (AMD ordering), reused by every factorization.
    pub fn symbolic_cholesky(&self) -> &SupernodalSymbolic {
        &self.cholesky
    }

    /// Number of stored (lower-triangle) entries.
    pub fn n_entries(&self) -> usize {
        self.symbolic.row_idx().len()
    }

    /// Adds w I to the block (rows of vertex a, columns of vertex b) of `values` where it lies
    /// in the lower triangle (nothing on fixed vertices), so adding both (a, b) and (b, a) of a
    /// symmetric term fills its lower triangle once. Only the three diagonal entries are looked
    /// up (an attachment's Hessian blocks are multiples of I).
    pub(super) fn add_scaled_identity(&self, values: &mut [f64], a: usize, b: usize, w: f64) {
        let (Some(ra), Some(cb)) = (self.vertex_block[a], self.vertex_block[b]) else {
            return;
        };
        if ra >= cb {
            for r in 0..3 {
                values[self.slot(3 * ra + r, 3 * cb + r)] += w;
            }
        }
    }

    /// Adds `block` (rows of vertex a, columns of vertex b) to `values` where it lies in the
    /// lower triangle (nothing on fixed vertices), as [`HessianPattern::add_scaled_identity`]
    /// does: for a symmetric term whose (b, a) block is the transpose, add both.
    pub(super) fn add_block(&self, values: &mut [f64], a: usize, b: usize, block: &Matrix3<f64>) {
        for (entry, &slot) in self.block_slots(a, b).iter().enumerate() {
            if slot != NO_SLOT {
                values[slot as usize] += block[(entry / 3, entry % 3)];
            }
        }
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
