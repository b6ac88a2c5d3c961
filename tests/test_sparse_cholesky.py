"""medic.SparseCholesky against SciPy's sparse LU (a solver nobody here wrote) on the Hessian the
solver and J_d factor, its two precisions, and its errors."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

import medic
from medic.bench.case import default_model


@pytest.fixture(scope="module")
def hessian():
    case = default_model()
    data, indices, indptr, n = case.simulator().hessian(case.x, case.p)
    lower = sp.csc_matrix((data, indices, indptr), shape=(n, n))
    full = (lower + lower.T - sp.diags(lower.diagonal())).tocsc()
    return data, indices, indptr, n, full


def test_solves_match_scipy_in_both_precisions(hessian):
    data, indices, indptr, n, full = hessian
    cholesky = medic.SparseCholesky(indices, indptr, n)
    assert cholesky.n == n and cholesky.precision is None
    b = np.random.default_rng(0).normal(size=(n, 3))
    reference = sla.spsolve(full, b)
    # (precision, accuracy against SciPy, agreement of one column with the three-column solve)
    for precision, tolerance, rounding in (("f64", 1e-12, 1e-14), ("f32", 1e-4, 1e-6)):
        cholesky.factorize(data, precision=precision)
        assert cholesky.precision == precision
        x = cholesky.solve(b)
        assert x.shape == (n, 3)
        assert np.linalg.norm(x - reference) <= tolerance * np.linalg.norm(reference)
        column = cholesky.solve(b[:, 1])
        assert column.shape == (n,)
        assert np.allclose(column, x[:, 1], rtol=0, atol=rounding * np.abs(x).max())


def test_a_small_matrix_solves_exactly():
    # The 1-D Laplacian tridiag(-1, 2, -1) of size 4: A⁻¹ [1, 0, 0, 0] = [4, 3, 2, 1] / 5.
    indices = np.array([0, 1, 1, 2, 2, 3, 3])
    indptr = np.array([0, 2, 4, 6, 7])
    data = np.array([2.0, -1.0, 2.0, -1.0, 2.0, -1.0, 2.0])
    cholesky = medic.SparseCholesky(indices, indptr, 4)
    cholesky.factorize(data)
    assert np.allclose(cholesky.solve([1.0, 0, 0, 0]), [0.8, 0.6, 0.4, 0.2], atol=1e-15)


def test_bad_input_raises_from_the_error_tree():
    indices, indptr = np.array([0, 1, 1]), np.array([0, 2, 3])
    with pytest.raises(medic.ParameterError, match="lower triangle"):
        medic.SparseCholesky(np.array([0, 1, 0]), indptr, 2)  # row 0 in column 1
    with pytest.raises(medic.ParameterError, match="strictly increasing"):
        medic.SparseCholesky(np.array([1, 0, 1]), indptr, 2)  # column 0: rows 1, 0
    with pytest.raises(medic.ParameterError, match="column starts"):
        medic.SparseCholesky(indices, np.array([0, 2]), 2)
    cholesky = medic.SparseCholesky(indices, indptr, 2)
    with pytest.raises(medic.SolverError, match="no factor"):
        cholesky.solve([1.0, 1.0])
    with pytest.raises(medic.ParameterError, match="one value per entry"):
        cholesky.factorize([1.0, 2.0])
    with pytest.raises(medic.ParameterError, match="non-finite"):
        cholesky.factorize([1.0, np.nan, 1.0])
    with pytest.raises(medic.ParameterError, match="precision"):
        cholesky.factorize([2.0, -1.0, 2.0], precision="f16")
    cholesky.factorize([2.0, -1.0, 2.0])
    with pytest.raises(medic.ParameterError, match="shape"):
        cholesky.solve([1.0, 1.0, 1.0])
    # Indefinite ([[1, 2], [2, 1]]): the factor is dropped, solves refuse.
    with pytest.raises(medic.SolverError):
        cholesky.factorize([1.0, 2.0, 1.0])
    assert cholesky.precision is None
    with pytest.raises(medic.SolverError, match="no factor"):
        cholesky.solve([1.0, 1.0])
