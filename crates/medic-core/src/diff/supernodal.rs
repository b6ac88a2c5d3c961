//! A supernodal sparse Cholesky L Lᵀ = P A Pᵀ (faer's symbolic analysis: AMD ordering,
//! supernodal structure forced) whose factor — structure and values — is exposed for selected
//! inversion (DESIGN.md §3 "Many candidate faces"). The numeric factorization factors the
//! branches of the elimination tree in parallel ([`super::tree_cholesky`]) and the solves run
//! sequentially (faer); the factor is bit-for-bit the same whatever the rayon pool.
use std::borrow::Cow;
use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use super::tree_cholesky::{self, TreeSchedule};
use crate::dynamics::SolverError;

/// The symbolic analysis of a symmetric pattern: fill-reducing permutation (AMD) and the
/// supernodal structure of its Cholesky factor. Built once per pattern, shared by every numeric
/// factorization of matrices with that pattern.
#[derive(Debug, Clone)]
pub struct SupernodalSymbolic {
    inner: Arc<SymbolicCholesky<usize>>,
    /// Supernode of every (permuted) column.
    column_supernode: Arc<Vec<usize>>,
    schedule: Arc<TreeSchedule>,
}

/// The supernodal structure of L: supernode s owns the permuted columns `begin(s)..end(s)` and
/// stores a dense column-major block of `(end − begin + pattern.len()) × (end − begin)` values:
/// the diagonal block (lower triangle meaningful) over the off-diagonal rows `pattern(s)`.
#[derive(Debug, Clone, Copy)]
pub struct SupernodeLayout<'a> {
    symbolic: &'a faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky<usize>,
    column_supernode: &'a [usize],
}

impl SupernodeLayout<'_> {
    /// Number of supernodes.
    pub fn len(&self) -> usize {
        self.symbolic.n_supernodes()
    }

    /// Whether there is no supernode (a 0 × 0 matrix).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// First permuted column of supernode `s`.
    pub fn begin(&self, s: usize) -> usize {
        self.symbolic.supernode_begin()[s]
    }

    /// One past the last permuted column of supernode `s`.
    pub fn end(&self, s: usize) -> usize {
        self.symbolic.supernode_end()[s]
    }

    /// Permuted row indices of supernode `s` below its diagonal block, sorted.
    pub fn pattern(&self, s: usize) -> &[usize] {
        self.symbolic.supernode(s).pattern()
    }

    /// Where supernode `s`'s values start in the value array.
    pub fn value_offset(&self, s: usize) -> usize {
        self.symbolic.col_ptr_for_val()[s]
    }

    /// Number of values of the whole factor.
    pub fn n_values(&self) -> usize {
        self.symbolic.len_val()
    }

    /// The supernode owning permuted column `c`.
    pub fn supernode_of(&self, c: usize) -> usize {
        self.column_supernode[c]
    }
}

impl SupernodalSymbolic {
    /// Analyses the lower triangle `pattern` (compressed columns, square).
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] when faer's symbolic analysis fails (e.g. out of memory).
    pub fn new(pattern: SymbolicSparseColMatRef<'_, usize>) -> Result<Self, SolverError> {
        // faer picks the supernodal structure when flops / nnz(L) exceeds the threshold times a
        // positive factor; FORCE_SUPERNODAL (0) still leaves tiny matrices (0 flops) simplicial,
        // a negative threshold does not.
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold(-1.0),
            ..Default::default()
        };
        let inner =
            factorize_symbolic_cholesky(pattern, Side::Lower, SymmetricOrdering::Amd, params)
                .map_err(|e| {
                    SolverError::InvalidInput(format!("supernodal symbolic analysis: {e:?}"))
                })?;
        let SymbolicCholeskyRaw::Supernodal(raw) = inner.raw() else {
            return Err(SolverError::InvalidInput(
                "symbolic analysis did not produce a supernodal structure".into(),
            ));
        };
        let mut column_supernode = vec![0; raw.nrows()];
        for s in 0..raw.n_supernodes() {
            column_supernode[raw.supernode_begin()[s]..raw.supernode_end()[s]].fill(s);
        }
        let inverse = match inner.perm() {
            Some(perm) => perm.arrays().1.to_vec(),
            None => (0..raw.nrows()).collect(),
        };
        let layout = SupernodeLayout {
            symbolic: raw,
            column_supernode: &column_supernode,
        };
        let schedule = TreeSchedule::new(layout, pattern, &inverse);
        Ok(Self {
            inner: Arc::new(inner),
            column_supernode: Arc::new(column_supernode),
            schedule: Arc::new(schedule),
        })
    }

    /// Matrix dimension.
    pub fn n(&self) -> usize {
        self.inner.nrows()
    }

    /// The supernodal layout of L.
    pub fn layout(&self) -> SupernodeLayout<'_> {
        let SymbolicCholeskyRaw::Supernodal(symbolic) = self.inner.raw() else {
            unreachable!("checked supernodal at construction")
        };
        SupernodeLayout {
            symbolic,
            column_supernode: &self.column_supernode,
        }
    }

    /// The fill-reducing permutation as (forward, inverse): permuted index i holds original
    /// index `forward[i]`, original index j sits at permuted index `inverse[j]`, so that the
    /// factored matrix is Ã(i, k) = A(forward\[i\], forward\[k\]).
    pub fn permutation(&self) -> (Vec<usize>, Vec<usize>) {
        match self.inner.perm() {
            Some(perm) => {
                let (forward, inverse) = perm.arrays();
                (forward.to_vec(), inverse.to_vec())
            }
            None => ((0..self.n()).collect(), (0..self.n()).collect()),
        }
    }

    /// Number of stored values of L (the supernodal blocks, explicit zeros included).
    pub fn n_values(&self) -> usize {
        self.inner.len_val()
    }
}

/// A scalar the numeric factor can be stored in: f64 for direct solves and selected
/// inversion, f32 for a preconditioner (half the memory traffic, twice the SIMD lanes).
pub trait FactorScalar:
    faer::traits::ComplexField
    + Copy
    + Default
    + Send
    + Sync
    + std::ops::AddAssign
    + std::ops::SubAssign
{
    /// 1 in this type.
    const ONE: Self;
    /// `values` in this type: borrowed for f64 (no copy), rounded otherwise.
    fn from_f64s(values: &[f64]) -> Cow<'_, [Self]>;
    /// Runs `f` on `values` in this type (in place for f64) and stores the result in `values`.
    fn in_place(values: &mut [f64], f: impl FnOnce(&mut [Self]));
}

impl FactorScalar for f64 {
    const ONE: Self = 1.0;
    fn from_f64s(values: &[f64]) -> Cow<'_, [Self]> {
        Cow::Borrowed(values)
    }
    fn in_place(values: &mut [f64], f: impl FnOnce(&mut [Self])) {
        f(values);
    }
}

impl FactorScalar for f32 {
    const ONE: Self = 1.0;
    #[allow(clippy::cast_possible_truncation)] // rounding to f32 is the point
    fn from_f64s(values: &[f64]) -> Cow<'_, [Self]> {
        Cow::Owned(values.iter().map(|&v| v as f32).collect())
    }
    fn in_place(values: &mut [f64], f: impl FnOnce(&mut [Self])) {
        let mut rounded = Self::from_f64s(values).into_owned();
        f(&mut rounded);
        for (out, value) in values.iter_mut().zip(rounded) {
            *out = f64::from(value);
        }
    }
}

/// The numeric factor L of one matrix, on a [`SupernodalSymbolic`], with values of type `T`.
#[derive(Debug, Clone)]
pub struct SupernodalCholesky<T = f64> {
    symbolic: SupernodalSymbolic,
    values: Vec<T>,
}

impl<T: FactorScalar> SupernodalCholesky<T> {
    /// Factors `matrix` (lower triangle, the pattern `symbolic` was built from) after rounding
    /// its values to `T`.
    ///
    /// # Errors
    /// [`SolverError::NotPositiveDefinite`] when a pivot is not positive (in `T`);
    /// [`SolverError::InvalidInput`] when `matrix` does not have the analysed dimension.
    pub fn new(
        symbolic: &SupernodalSymbolic,
        matrix: SparseColMatRef<'_, usize, f64>,
    ) -> Result<Self, SolverError> {
        if matrix.nrows() != symbolic.n()
            || matrix.ncols() != symbolic.n()
            || matrix.val().len() != symbolic.schedule.n_entries()
        {
            return Err(SolverError::InvalidInput(format!(
                "matrix is {} x {} with {} entries, the symbolic analysis is for {} x {} with {}",
                matrix.nrows(),
                matrix.ncols(),
                matrix.val().len(),
                symbolic.n(),
                symbolic.n(),
                symbolic.schedule.n_entries()
            )));
        }
        let rounded = T::from_f64s(matrix.val());
        let values = tree_cholesky::factorize(symbolic.layout(), &symbolic.schedule, &rounded)?;
        Ok(Self {
            symbolic: symbolic.clone(),
            values,
        })
    }

    /// The symbolic analysis.
    pub fn symbolic(&self) -> &SupernodalSymbolic {
        &self.symbolic
    }

    /// The values of L in the layout of [`SupernodalSymbolic::layout`].
    pub fn values(&self) -> &[T] {
        &self.values
    }

    /// Overwrites the columns of `rhs` (n × k, column-major, original ordering) with A⁻¹ rhs,
    /// solved in `T`.
    pub fn solve_in_place(&self, rhs: &mut [f64]) {
        let n = self.symbolic.n();
        if n == 0 {
            return;
        }
        let k = rhs.len() / n;
        let inner = &self.symbolic.inner;
        let mut buffer = MemBuffer::new(inner.solve_in_place_scratch::<T>(k, Par::Seq));
        T::in_place(rhs, |rhs| {
            LltRef::new(inner, &self.values).solve_in_place_with_conj(
                Conj::No,
                MatMut::from_column_major_slice_mut(rhs, n, k),
                Par::Seq,
                MemStack::new(&mut buffer),
            );
        });
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use faer::sparse::{SparseColMat, Triplet};

    /// A sparse SPD matrix (lower triangle): a weighted Laplacian of an nx × ny × nz grid
    /// (axis and one diagonal links, pseudo-random weights) plus a small shift.
    pub(crate) fn grid_matrix(nx: usize, ny: usize, nz: usize) -> SparseColMat<usize, f64> {
        let n = nx * ny * nz;
        let mut seed = 12345u64;
        let mut random = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut triplets = Vec::new();
        let mut diagonal = vec![0.1; n];
        let id = |i: usize, j: usize, k: usize| (i * ny + j) * nz + k;
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let a = id(i, j, k);
                    let neighbours = [
                        (i + 1 < nx).then(|| id(i + 1, j, k)),
                        (j + 1 < ny).then(|| id(i, j + 1, k)),
                        (k + 1 < nz).then(|| id(i, j, k + 1)),
                        (i + 1 < nx && j + 1 < ny && k + 1 < nz).then(|| id(i + 1, j + 1, k + 1)),
                    ];
                    for b in neighbours.into_iter().flatten() {
                        let w = 0.5 + random();
                        triplets.push(Triplet::new(b, a, -w));
                        diagonal[a] += w;
                        diagonal[b] += w;
                    }
                }
            }
        }
        for (i, d) in diagonal.into_iter().enumerate() {
            triplets.push(Triplet::new(i, i, d));
        }
        SparseColMat::try_new_from_triplets(n, n, &triplets).unwrap()
    }

    /// Dense symmetric matrix from a lower triangle.
    pub(crate) fn dense(a: &SparseColMat<usize, f64>) -> nalgebra::DMatrix<f64> {
        let n = a.nrows();
        let mut m = nalgebra::DMatrix::zeros(n, n);
        for c in 0..n {
            for (r, &v) in a.row_idx_of_col(c).zip(a.val_of_col(c)) {
                m[(r, c)] = v;
                m[(c, r)] = v;
            }
        }
        m
    }

    #[test]
    fn solve_matches_dense() {
        let a = grid_matrix(7, 9, 1);
        let symbolic = SupernodalSymbolic::new(a.symbolic()).unwrap();
        let factor = SupernodalCholesky::<f64>::new(&symbolic, a.as_ref()).unwrap();
        let n = a.nrows();
        let b: Vec<f64> = (0..2 * n).map(|i| ((i * 7) % 11) as f64 - 5.0).collect();
        let mut x = b.clone();
        factor.solve_in_place(&mut x);
        let m = dense(&a);
        for k in 0..2 {
            let xk = nalgebra::DVector::from_column_slice(&x[k * n..(k + 1) * n]);
            let bk = nalgebra::DVector::from_column_slice(&b[k * n..(k + 1) * n]);
            assert!((&m * xk - &bk).norm() <= 1e-12 * bk.norm());
        }
        let (forward, inverse) = symbolic.permutation();
        assert!((0..n).all(|i| inverse[forward[i]] == i));
        let layout = symbolic.layout();
        assert_eq!(layout.end(layout.len() - 1), n);
    }

    /// `f()` on a rayon pool of `threads` threads.
    pub(crate) fn on_threads<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(f)
    }

    /// faer's own (sequential, left-looking) numeric factorization on the same symbolic
    /// structure: the reference for ours.
    fn faer_factor(symbolic: &SupernodalSymbolic, a: &SparseColMat<usize, f64>) -> Vec<f64> {
        use faer::linalg::cholesky::llt::factor::LltRegularization;
        let inner = &symbolic.inner;
        let mut values = vec![0.0; inner.len_val()];
        let scratch = inner.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default());
        inner
            .factorize_numeric_llt(
                &mut values,
                a.as_ref(),
                Side::Lower,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut MemBuffer::new(scratch)),
                Default::default(),
            )
            .unwrap();
        values
    }

    #[test]
    fn tree_factorization_matches_faer_and_is_the_same_for_any_thread_count() {
        let a = grid_matrix(14, 13, 12);
        let symbolic = SupernodalSymbolic::new(a.symbolic()).unwrap();
        let layout = symbolic.layout();
        // The wide-supernode path (columns updated side by side) is exercised.
        assert!((0..layout.len()).any(
            |s| layout.end(s) - layout.begin(s) >= super::tree_cholesky::DENSE_PARALLEL_COLUMNS
        ));
        let run = |threads: usize| {
            on_threads(threads, || {
                SupernodalCholesky::<f64>::new(&symbolic, a.as_ref())
                    .unwrap()
                    .values
            })
        };
        let (one, two) = (run(1), run(2));
        assert!(one
            .iter()
            .zip(&two)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
        // The same operations in the same order as faer's sequential factor: equal bit for bit.
        let reference = faer_factor(&symbolic, &a);
        let differing = one
            .iter()
            .zip(&reference)
            .filter(|(x, y)| x.to_bits() != y.to_bits())
            .count();
        assert_eq!(
            differing,
            0,
            "{differing} of {} factor entries differ",
            one.len()
        );
    }

    #[test]
    fn a_matrix_of_another_pattern_is_refused() {
        let a = grid_matrix(4, 4, 2);
        let b = grid_matrix(4, 4, 3);
        let symbolic = SupernodalSymbolic::new(a.symbolic()).unwrap();
        let err = SupernodalCholesky::<f64>::new(&symbolic, b.as_ref()).unwrap_err();
        assert!(matches!(err, SolverError::InvalidInput(_)));
    }

    #[test]
    fn single_precision_solves_to_single_precision() {
        let a = grid_matrix(9, 8, 7);
        let symbolic = SupernodalSymbolic::new(a.symbolic()).unwrap();
        let n = a.nrows();
        let b: Vec<f64> = (0..n).map(|i| ((i * 7) % 11) as f64 - 5.0).collect();
        let mut x = b.clone();
        SupernodalCholesky::<f32>::new(&symbolic, a.as_ref())
            .unwrap()
            .solve_in_place(&mut x);
        let m = dense(&a);
        let bv = nalgebra::DVector::from_column_slice(&b);
        let residual = (&m * nalgebra::DVector::from_column_slice(&x) - &bv).norm() / bv.norm();
        println!("f32 factor and solve: relative residual {residual:e}");
        // Single precision (measured 1.4e-7; 8e-7 on the 5 mm phantom's Hessian, the README's
        // figure): within 1e-6, and not to f64 round-off.
        assert!((1e-12..=1e-6).contains(&residual), "{residual:e}");
    }

    #[test]
    fn single_precision_breaks_down_where_double_does_not() {
        // [[1, 1], [1, 1 + 1e-9]]: positive definite, singular once rounded to f32.
        let triplets =
            [(0, 0, 1.0), (1, 0, 1.0), (1, 1, 1.0 + 1e-9)].map(|(r, c, v)| Triplet::new(r, c, v));
        let a = SparseColMat::try_new_from_triplets(2, 2, &triplets).unwrap();
        let symbolic = SupernodalSymbolic::new(a.symbolic()).unwrap();
        assert!(SupernodalCholesky::<f64>::new(&symbolic, a.as_ref()).is_ok());
        let err = SupernodalCholesky::<f32>::new(&symbolic, a.as_ref()).unwrap_err();
        assert!(matches!(err, SolverError::NotPositiveDefinite(_)));
    }

    #[test]
    fn a_breakdown_in_a_leaf_stops_the_parallel_factorization_with_an_error() {
        let mut a = grid_matrix(14, 13, 12);
        // Column 0 (a corner of the grid, with few neighbours) negative.
        let k = a.symbolic().col_ptr()[0];
        a.val_mut()[k] = -1.0;
        let symbolic = SupernodalSymbolic::new(a.symbolic()).unwrap();
        for threads in [1, 2] {
            let result = on_threads(threads, || {
                SupernodalCholesky::<f32>::new(&symbolic, a.as_ref())
            });
            assert!(
                matches!(result, Err(SolverError::NotPositiveDefinite(_))),
                "{threads} threads: {result:?}"
            );
        }
    }

    #[test]
    fn indefinite_matrix_is_reported() {
        let mut a = grid_matrix(4, 4, 2);
        let n = a.nrows();
        // Make the last diagonal entry negative.
        let c = n - 1;
        let k = a.symbolic().col_ptr()[c];
        a.val_mut()[k] = -1.0;
        let symbolic = SupernodalSymbolic::new(a.symbolic()).unwrap();
        let err = SupernodalCholesky::<f64>::new(&symbolic, a.as_ref()).unwrap_err();
        assert!(matches!(err, SolverError::NotPositiveDefinite(_)));
    }
}
