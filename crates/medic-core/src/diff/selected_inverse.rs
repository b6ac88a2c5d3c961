//! Selected inversion (Takahashi's recurrence, supernodal form): every entry of Z = A⁻¹ that
//! lies in the structure of A's Cholesky factor, from one factorization (DESIGN.md §3 "Many
//! candidate faces"). APS needs the 9 × 9 block B H₀⁻¹ Bᵀ of every candidate face (paper
//! Eq. 11 through J_d); the vertices of one face share tets, so the block lies inside that
//! structure.
//!
//! With P Ã Pᵀ = L Lᵀ and, for supernode s with columns J and off-diagonal rows P (its pattern),
//! L̂_PJ = L_PJ L_JJ⁻¹, the recurrence runs from the last supernode to the first:
//!
//! Z_PJ = −Z_PP L̂_PJ,  Z_JJ = L_JJ⁻ᵀ L_JJ⁻¹ − L̂_PJᵀ Z_PJ.
//!
//! Z_PP lies in the structure of the supernodes owning P's columns (ancestors of s in the
//! elimination tree), computed before s: for column c ∈ P, the rows of P above c are in the
//! structure of column c of L, so one sorted merge per ancestor supernode maps them. Supernodes
//! at the same depth of the supernodal tree are independent and run in parallel (rayon); large
//! products are split into row chunks of a fixed size. Every dense kernel runs sequentially on
//! a decomposition that depends only on the sizes, so the result is bit-for-bit the same for any
//! number of threads.
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_inverse::invert_lower_triangular;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

use super::{SupernodalCholesky, SupernodeLayout};

/// Rows per independent chunk of the product Z_PJ = −Z_PP L̂_PJ when it is split.
const CHUNK_ROWS: usize = 48;

/// Products of at least this many multiply-adds are split into row chunks.
const SPLIT_FLOPS: usize = 1 << 18;

/// The entries of A⁻¹ on the structure of L (supernodal blocks, permuted ordering), with
/// look-ups in the original ordering.
#[derive(Debug, Clone)]
pub struct SelectedInverse {
    factor: SupernodalCholesky,
    /// Original index → permuted index.
    inverse_permutation: Vec<usize>,
    /// Z's block of every supernode, laid out as L's: (|J| + |P|) × |J| column-major, the
    /// diagonal block stored in full (both triangles).
    blocks: Vec<Vec<f64>>,
}

impl SelectedInverse {
    /// Runs the recurrence on `factor` (consumed: Z is stored beside it).
    pub fn new(factor: SupernodalCholesky) -> Self {
        let layout = factor.symbolic().layout();
        let levels = levels(&layout);
        let mut blocks: Vec<Vec<f64>> = vec![Vec::new(); layout.len()];
        for level in &levels {
            let done = &blocks;
            let computed: Vec<Vec<f64>> = level
                .par_iter()
                .map(|&s| supernode_block(&layout, factor.values(), done, s))
                .collect();
            for (&s, block) in level.iter().zip(computed) {
                blocks[s] = block;
            }
        }
        let (_, inverse_permutation) = factor.symbolic().permutation();
        Self {
            factor,
            inverse_permutation,
            blocks,
        }
    }

    /// The factorization it was computed from (for solves with the same matrix).
    pub fn factor(&self) -> &SupernodalCholesky {
        &self.factor
    }

    /// Matrix dimension.
    pub fn n(&self) -> usize {
        self.inverse_permutation.len()
    }

    /// (A⁻¹)(i, j) in the original ordering, or `None` when (i, j) is outside the structure of
    /// the factor (then it was not computed) or out of range.
    pub fn entry(&self, i: usize, j: usize) -> Option<f64> {
        let (&pi, &pj) = (
            self.inverse_permutation.get(i)?,
            self.inverse_permutation.get(j)?,
        );
        let (row, col) = (pi.max(pj), pi.min(pj));
        let layout = self.factor.symbolic().layout();
        let t = layout.supernode_of(col);
        let (begin, end) = (layout.begin(t), layout.end(t));
        let pattern = layout.pattern(t);
        let width = end - begin;
        let local = if row < end {
            row - begin
        } else {
            width + pattern.binary_search(&row).ok()?
        };
        Some(self.blocks[t][(col - begin) * (width + pattern.len()) + local])
    }

    /// The dense block (A⁻¹)(indices, indices), row-major `k × k`, or `None` when an entry is
    /// outside the structure of the factor.
    pub fn block(&self, indices: &[usize]) -> Option<Vec<f64>> {
        let k = indices.len();
        let mut out = vec![0.0; k * k];
        for a in 0..k {
            for b in 0..=a {
                let value = self.entry(indices[a], indices[b])?;
                out[a * k + b] = value;
                out[b * k + a] = value;
            }
        }
        Some(out)
    }
}

/// Supernodes grouped by depth in the supernodal elimination tree (roots first): a supernode
/// depends only on its ancestors, all at smaller depths.
fn levels(layout: &SupernodeLayout<'_>) -> Vec<Vec<usize>> {
    let n = layout.len();
    let mut depth = vec![0usize; n];
    let mut levels: Vec<Vec<usize>> = Vec::new();
    // Supernodes are in postorder: a parent has a larger index than its children.
    for s in (0..n).rev() {
        depth[s] = match layout.pattern(s).first() {
            Some(&row) => depth[layout.supernode_of(row)] + 1,
            None => 0,
        };
        if levels.len() <= depth[s] {
            levels.resize(depth[s] + 1, Vec::new());
        }
        levels[depth[s]].push(s);
    }
    for level in &mut levels {
        level.sort_unstable();
    }
    levels
}

/// Z's block of supernode `s` from L's values and the blocks of its ancestors (`done`).
fn supernode_block(
    layout: &SupernodeLayout<'_>,
    values: &[f64],
    done: &[Vec<f64>],
    s: usize,
) -> Vec<f64> {
    let (begin, end) = (layout.begin(s), layout.end(s));
    let width = end - begin;
    let pattern = layout.pattern(s);
    let p = pattern.len();
    let rows = width + p;
    let offset = layout.value_offset(s);
    let ls = MatRef::from_column_major_slice(&values[offset..offset + rows * width], rows, width);
    let (l_jj, l_pj) = ls.split_at_row(width);
    // W = L_JJ⁻¹ (lower triangular; the upper triangle stays zero).
    let mut w = Mat::<f64>::zeros(width, width);
    invert_lower_triangular(w.as_mut(), l_jj, Par::Seq);
    // L̂ = L_PJ W.
    let mut l_hat = Mat::<f64>::zeros(p, width);
    matmul(
        l_hat.as_mut(),
        Accum::Replace,
        l_pj,
        w.as_ref(),
        1.0,
        Par::Seq,
    );
    // Z_PP (p × p, both triangles) from the ancestors.
    let z_pp = gather_ancestors(layout, done, pattern);
    let z_pp = MatRef::from_column_major_slice(&z_pp, p, p);
    // Z_PJ = −Z_PP L̂.
    let mut z_pj = Mat::<f64>::zeros(p, width);
    if p * p * width >= SPLIT_FLOPS {
        let chunks: Vec<Mat<f64>> = (0..p.div_ceil(CHUNK_ROWS))
            .into_par_iter()
            .map(|c| {
                let first = c * CHUNK_ROWS;
                let count = CHUNK_ROWS.min(p - first);
                let mut out = Mat::<f64>::zeros(count, width);
                matmul(
                    out.as_mut(),
                    Accum::Replace,
                    z_pp.subrows(first, count),
                    l_hat.as_ref(),
                    -1.0,
                    Par::Seq,
                );
                out
            })
            .collect();
        for (c, chunk) in chunks.iter().enumerate() {
            z_pj.as_mut()
                .subrows_mut(c * CHUNK_ROWS, chunk.nrows())
                .copy_from(chunk.as_ref());
        }
    } else {
        matmul(
            z_pj.as_mut(),
            Accum::Replace,
            z_pp,
            l_hat.as_ref(),
            -1.0,
            Par::Seq,
        );
    }
    // Z_JJ = Wᵀ W − L̂ᵀ Z_PJ, symmetrised from its lower triangle.
    let mut z_jj = Mat::<f64>::zeros(width, width);
    matmul(
        z_jj.as_mut(),
        Accum::Replace,
        w.transpose(),
        w.as_ref(),
        1.0,
        Par::Seq,
    );
    matmul(
        z_jj.as_mut(),
        Accum::Add,
        l_hat.transpose(),
        z_pj.as_ref(),
        -1.0,
        Par::Seq,
    );
    let mut block = vec![0.0; rows * width];
    for j in 0..width {
        let column = &mut block[j * rows..(j + 1) * rows];
        for i in 0..width {
            column[i] = if i >= j { z_jj[(i, j)] } else { z_jj[(j, i)] };
        }
        for i in 0..p {
            column[width + i] = z_pj[(i, j)];
        }
    }
    block
}

/// Z(pattern, pattern) as a dense p × p column-major matrix (both triangles), read from the
/// blocks of the supernodes owning the pattern's columns.
fn gather_ancestors(
    layout: &SupernodeLayout<'_>,
    done: &[Vec<f64>],
    pattern: &[usize],
) -> Vec<f64> {
    let p = pattern.len();
    let mut z = vec![0.0; p * p];
    let mut local = Vec::with_capacity(p);
    let mut j0 = 0;
    while j0 < p {
        let t = layout.supernode_of(pattern[j0]);
        let (begin, end) = (layout.begin(t), layout.end(t));
        let width = end - begin;
        let t_pattern = layout.pattern(t);
        let t_rows = width + t_pattern.len();
        let block = &done[t];
        debug_assert_eq!(block.len(), t_rows * width, "ancestor computed first");
        // Local row in t of every pattern row from j0 on (sorted merge with t's rows).
        local.clear();
        let mut cursor = 0;
        for &row in &pattern[j0..] {
            if row < end {
                local.push(row - begin);
            } else {
                while cursor < t_pattern.len() && t_pattern[cursor] < row {
                    cursor += 1;
                }
                assert!(
                    cursor < t_pattern.len() && t_pattern[cursor] == row,
                    "selected inversion: row {row} missing from the structure of column {} \
                     (the factor's structure must be closed)",
                    pattern[j0]
                );
                local.push(width + cursor);
            }
        }
        let j1 = j0 + pattern[j0..].partition_point(|&c| c < end);
        for j in j0..j1 {
            let column = &block[(pattern[j] - begin) * t_rows..][..t_rows];
            for i in j..p {
                let value = column[local[i - j0]];
                z[j * p + i] = value;
                z[i * p + j] = value;
            }
        }
        j0 = j1;
    }
    z
}

#[cfg(test)]
mod tests {
    use super::super::supernodal::tests::{dense, grid_matrix, on_threads};
    use super::super::SupernodalSymbolic;
    use super::*;

    fn selected(nx: usize, ny: usize, nz: usize) -> (SelectedInverse, nalgebra::DMatrix<f64>) {
        let a = grid_matrix(nx, ny, nz);
        let symbolic = SupernodalSymbolic::new(a.symbolic()).unwrap();
        let factor = SupernodalCholesky::<f64>::new(&symbolic, a.as_ref()).unwrap();
        let inverse = dense(&a).try_inverse().unwrap();
        (SelectedInverse::new(factor), inverse)
    }

    #[test]
    fn matches_dense_inverse_on_the_factor_structure() {
        for (nx, ny, nz) in [(1, 1, 1), (3, 2, 1), (9, 11, 1), (20, 17, 1), (9, 8, 7)] {
            let (z, inverse) = selected(nx, ny, nz);
            let n = nx * ny * nz;
            let scale = inverse.amax();
            let (mut checked, mut worst) = (0, 0.0f64);
            for i in 0..n {
                for j in 0..n {
                    if let Some(value) = z.entry(i, j) {
                        worst = worst.max((value - inverse[(i, j)]).abs());
                        checked += 1;
                    }
                }
            }
            // Every diagonal entry and every entry of the matrix's own pattern is available.
            let a = grid_matrix(nx, ny, nz);
            for c in 0..n {
                for r in a.row_idx_of_col(c) {
                    assert!(z.entry(r, c).is_some() && z.entry(c, r).is_some());
                }
            }
            assert!(checked >= n);
            assert!(
                worst <= 1e-12 * scale,
                "{nx}x{ny}x{nz}: {worst:e} vs {scale:e}"
            );
        }
    }

    #[test]
    fn same_bits_for_any_thread_count() {
        let a = grid_matrix(16, 16, 16);
        let symbolic = SupernodalSymbolic::new(a.symbolic()).unwrap();
        let layout = symbolic.layout();
        // The split (chunked, parallel) product is exercised.
        assert!((0..layout.len()).any(|s| {
            let p = layout.pattern(s).len();
            p * p * (layout.end(s) - layout.begin(s)) >= SPLIT_FLOPS && p > CHUNK_ROWS
        }));
        let run = |threads: usize| {
            on_threads(threads, || {
                let factor = SupernodalCholesky::<f64>::new(&symbolic, a.as_ref()).unwrap();
                let z = SelectedInverse::new(factor);
                z.blocks.concat()
            })
        };
        let one = run(1);
        let two = run(2);
        assert_eq!(one.len(), two.len());
        assert!(one
            .iter()
            .zip(&two)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        // The chunked products are right too: columns of A⁻¹ by solves.
        let factor = SupernodalCholesky::<f64>::new(&symbolic, a.as_ref()).unwrap();
        let z = SelectedInverse::new(factor.clone());
        let n = a.nrows();
        let mut checked = 0;
        for j in (0..n).step_by(97) {
            let mut column = vec![0.0; n];
            column[j] = 1.0;
            factor.solve_in_place(&mut column);
            let scale = column.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (i, exact) in column.iter().enumerate() {
                if let Some(value) = z.entry(i, j) {
                    assert!((value - exact).abs() <= 1e-11 * scale, "({i}, {j})");
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000);
    }

    #[test]
    fn block_is_symmetric_and_out_of_range_is_none() {
        let (z, inverse) = selected(6, 5, 1);
        let block = z.block(&[0, 1, 6]).unwrap();
        assert_eq!(block[1], block[3]);
        assert!((block[0] - inverse[(0, 0)]).abs() <= 1e-12 * inverse.amax());
        assert!(z.entry(30, 0).is_none());
    }
}
