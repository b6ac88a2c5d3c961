//! Bindings of `medic_core::diff`'s sparse Cholesky (`SparseCholesky`): the symbolic analysis
//! and the numeric factorization that Newton, J_d and APS use, on a caller's matrix, so that it
//! can be timed and checked against another library's on the same matrix.
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use medic_core::diff::{SupernodalCholesky, SupernodalSymbolic};
use medic_core::dynamics::SolverError;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;

use crate::arrays::{self, Arg};
use crate::error::detached;

/// The numeric factor of the last matrix, in the precision it was asked for.
enum Factor {
    Double(SupernodalCholesky<f64>),
    Single(SupernodalCholesky<f32>),
}

/// Sparse Cholesky L Lᵀ = A of symmetric positive definite n × n matrices with one sparsity
/// pattern, given as its lower triangle in compressed columns (`indices`: row of each entry,
/// rows increasing within a column; `indptr`: n + 1 column starts), as `Simulator.hessian`
/// returns it. The symbolic analysis (AMD ordering, supernodes) runs once, here;
/// `factorize(data)` is the numeric factorization alone, on all of medic's threads.
#[pyclass(name = "SparseCholesky", module = "medic")]
pub struct PySparseCholesky {
    pattern: SymbolicSparseColMat<usize>,
    symbolic: SupernodalSymbolic,
    factor: Option<Factor>,
}

#[pymethods]
impl PySparseCholesky {
    #[new]
    fn new(
        py: Python<'_>,
        indices: &Bound<'_, PyAny>,
        indptr: &Bound<'_, PyAny>,
        n: usize,
    ) -> PyResult<Self> {
        let rows = arrays::indices(indices, "indices", Arg::Parameter)?;
        let starts = arrays::indices(indptr, "indptr", Arg::Parameter)?;
        lower_pattern_error(&rows, &starts, n).map_or(Ok(()), |e| Err(Arg::Parameter.err(e)))?;
        let pattern = SymbolicSparseColMat::new_checked(n, n, starts, None, rows);
        let symbolic = detached(py, || SupernodalSymbolic::new(pattern.as_ref()))?;
        Ok(Self {
            pattern,
            symbolic,
            factor: None,
        })
    }

    /// Matrix dimension n.
    #[getter]
    fn n(&self) -> usize {
        self.symbolic.n()
    }

    /// "f64" or "f32": the precision of the last factorization, None before the first.
    #[getter]
    fn precision(&self) -> Option<&'static str> {
        self.factor.as_ref().map(|f| match f {
            Factor::Double(_) => "f64",
            Factor::Single(_) => "f32",
        })
    }

    /// Factors the matrix with values `data` (one per entry of the pattern, finite), rounded to
    /// `precision` ("f64", the default, or "f32": Newton's and J_d's CG preconditioner).
    /// Raises SolverError when a pivot is not positive (the matrix is not positive definite in
    /// that precision); the previous factor is then dropped.
    #[pyo3(signature = (data, *, precision = "f64"))]
    fn factorize(
        &mut self,
        py: Python<'_>,
        data: &Bound<'_, PyAny>,
        precision: &str,
    ) -> PyResult<()> {
        let (values, shape) = arrays::reals(data, "data", Arg::Parameter)?;
        let entries = self.pattern.row_idx().len();
        if shape.len() != 1 || values.len() != entries {
            return Err(Arg::Parameter.err(format!(
                "data must hold one value per entry of the pattern ({entries}), got shape {shape:?}"
            )));
        }
        if precision != "f64" && precision != "f32" {
            return Err(Arg::Parameter.err(format!(
                "precision must be \"f64\" or \"f32\", got {precision:?}"
            )));
        }
        self.factor = None;
        let (pattern, symbolic) = (&self.pattern, &self.symbolic);
        let factor = detached(py, || -> Result<Factor, SolverError> {
            let matrix = SparseColMatRef::new(pattern.as_ref(), &values);
            Ok(if precision == "f64" {
                Factor::Double(SupernodalCholesky::new(symbolic, matrix)?)
            } else {
                Factor::Single(SupernodalCholesky::new(symbolic, matrix)?)
            })
        })?;
        self.factor = Some(factor);
        Ok(())
    }

    /// A⁻¹ b for `b` of shape (n,) or (n, k), with the last factor (to round-off in its
    /// precision). Raises SolverError before the first successful `factorize`.
    fn solve<'py>(&self, py: Python<'py>, b: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let Some(factor) = &self.factor else {
            return Err(crate::error::to_py(SolverError::NotPositiveDefinite(
                "no factor: factorize a positive definite matrix first".into(),
            )));
        };
        let (values, shape) = arrays::reals(b, "b", Arg::Parameter)?;
        let n = self.symbolic.n();
        let k = match shape.as_slice() {
            [rows] if *rows == n => 1,
            [rows, k] if *rows == n => *k,
            _ => {
                return Err(Arg::Parameter.err(format!(
                    "b must have shape ({n},) or ({n}, k), got {shape:?}"
                )))
            }
        };
        // Row-major (n, k) to column-major and back.
        let mut columns: Vec<f64> = (0..k * n).map(|i| values[(i % n) * k + i / n]).collect();
        py.detach(|| match factor {
            Factor::Double(f) => f.solve_in_place(&mut columns),
            Factor::Single(f) => f.solve_in_place(&mut columns),
        });
        let solution: Vec<f64> = (0..n * k).map(|i| columns[(i % k) * n + i / k]).collect();
        let array = PyArray1::from_vec(py, solution);
        Ok(if shape.len() == 1 {
            array.into_any()
        } else {
            array.reshape([n, k])?.into_any()
        })
    }
}

/// Why (`indices`, `indptr`) is not the lower triangle of an n × n matrix in compressed
/// columns with increasing rows, or None when it is.
fn lower_pattern_error(indices: &[usize], indptr: &[usize], n: usize) -> Option<String> {
    if indptr.len() != n + 1 || indptr[0] != 0 || indptr[n] != indices.len() {
        return Some(format!(
            "indptr must hold n + 1 = {} column starts from 0 to len(indices) = {}",
            n + 1,
            indices.len()
        ));
    }
    for column in 0..n {
        let (start, end) = (indptr[column], indptr[column + 1]);
        if start > end {
            return Some(format!("indptr decreases at column {column}"));
        }
        let rows = &indices[start..end];
        if let Some(&row) = rows.iter().find(|&&r| r < column || r >= n) {
            return Some(format!(
                "row {row} in column {column} is outside the lower triangle of {n} x {n}"
            ));
        }
        if rows.windows(2).any(|w| w[0] >= w[1]) {
            return Some(format!(
                "rows of column {column} are not strictly increasing"
            ));
        }
    }
    None
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySparseCholesky>()?;
    Ok(())
}
