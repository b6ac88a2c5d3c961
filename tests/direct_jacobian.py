"""J_d = dx/dp by a direct sparse solve in SciPy (SuperLU) of medic's assembled Hessian (itself
checked against finite differences): a reference that shares neither medic's factorization nor
its CG (``Simulator.jacobian`` stops CG at a relative residual of 1e-6)."""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import medic


def direct_jacobian(sim: medic.Simulator, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 3, 3) dx/dp at ``x`` (which must already satisfy the coupling for ``p``):
    −H_ff⁻¹ H_fc E with H the Hessian of an uncoupled copy of ``sim``, f the free DOFs, c the
    coupled ones; coupled rows I, fixed rows 0."""
    coupled, free = np.asarray(sim.coupled_vertices), np.asarray(sim.free_vertices)
    mobile = np.sort(np.concatenate([coupled, free]))
    fixed = np.setdiff1d(np.arange(sim.mesh.n_vertices), mobile)
    uncoupled = medic.Simulator(
        sim.mesh,
        fixed,
        material=sim.material,
        params=sim.params,
        stiffness_scale=sim.stiffness_scale,
    )
    data, indices, indptr, n = uncoupled.hessian(x, p)
    lower = sp.csc_matrix((data, indices, indptr), shape=(n, n))
    hessian = (lower + lower.T - sp.diags(lower.diagonal())).tocsc()
    dof = {v: 3 * i for i, v in enumerate(mobile)}
    f = np.array([dof[v] + k for v in free for k in range(3)])
    c = np.array([dof[v] + k for v in coupled for k in range(3)])
    selector = np.tile(np.eye(3), (len(coupled), 1))  # E: every coupled vertex moves with p
    rhs = -(hessian[f][:, c] @ selector)
    solution = spla.spsolve(hessian[f][:, f].tocsc(), rhs)
    jacobian = np.zeros((sim.mesh.n_vertices, 3, 3))
    jacobian[free] = solution.reshape(len(free), 3, 3)
    jacobian[coupled] = np.eye(3)
    return jacobian
