"""dx/dp at a registered state by central differences of the elastic equilibrium through it
(docs/decisions.md, "J_d at a registered state"): the loads that hold the model at the
registered state x_t, f = ∂E/∂x(x_t, p) on the free vertices, are kept as dead loads, and the
equilibrium ∂E/∂x(x, p ± h eₐ) = f is solved from x_t by Newton's method on the exact Hessian
with SciPy's sparse LU — a reference that shares neither medic's factorization nor its CG."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from medic._core import Simulator, SolverError

STEP = 1e-6
"""The end-effector offset h (m) of the central differences."""
TOLERANCE = 1e-12
"""Newton stops once the largest free-vertex force imbalance is below this (N)."""
MAX_ITERATIONS = 20


def equilibrium_jacobian(sim: Simulator, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 3, 3) dx/dp of the dead-load equilibrium through ``x`` (m) at ``p`` (m), by central
    differences; coupled rows I, fixed rows 0.

    Raises:
        SolverError: a Newton solve did not reach ``TOLERANCE`` (the equilibrium is singular).
    """
    x, p = np.asarray(x, dtype=np.float64), np.asarray(p, dtype=np.float64)
    free = np.asarray(sim.free_vertices)
    loads = sim.gradient(x, p)[free]
    jacobian = np.zeros((len(x), 3, 3))
    for axis in range(3):
        offset = np.zeros(3)
        offset[axis] = STEP
        plus = _equilibrium(sim, x, p, offset, free, loads)
        minus = _equilibrium(sim, x, p, -offset, free, loads)
        jacobian[:, :, axis] = (plus - minus) / (2 * STEP)
    jacobian[np.asarray(sim.coupled_vertices)] = np.eye(3)
    return jacobian


def _equilibrium(
    sim: Simulator,
    start: np.ndarray,
    p_start: np.ndarray,
    offset: np.ndarray,
    free: np.ndarray,
    loads: np.ndarray,
) -> np.ndarray:
    """The state x near ``start`` (coupled for ``p_start``) with ∂E/∂x_v(x, p) = loads_v on
    the free vertices, p = p_start + offset; its coupled vertices moved by ``offset``."""
    p = p_start + offset
    mobile = np.sort(np.concatenate([np.asarray(sim.coupled_vertices), free]))
    dof = np.full(len(start), -1)
    dof[mobile] = 3 * np.arange(len(mobile))
    rows = (dof[free][:, None] + np.arange(3)).ravel()
    x = start.copy()
    for _ in range(MAX_ITERATIONS):
        imbalance = sim.gradient(x, p)[free] - loads
        if np.abs(imbalance).max() <= TOLERANCE:
            x[np.asarray(sim.coupled_vertices)] += offset
            return x
        data, indices, indptr, n = sim.hessian(x, p, curvature="exact")
        lower = sp.csc_matrix((data, indices, indptr), shape=(n, n))
        hessian = (lower + lower.T - sp.diags(lower.diagonal())).tocsc()
        step = spla.spsolve(hessian[rows][:, rows].tocsc(), -imbalance.ravel())
        x[free] += step.reshape(-1, 3)
    raise SolverError(
        f"the dead-load equilibrium did not converge in {MAX_ITERATIONS} Newton iterations "
        f"(imbalance {np.abs(imbalance).max():.2e} N)"
    )
