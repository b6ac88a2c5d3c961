"""The peers ``medic bench`` times against, apart from Newton's XPBD (:mod:`.newton_xpbd`) and
the NumPy objective (:mod:`.numpy_objective`): finite differences and the naive per-candidate
refactorization through our own solver, CHOLMOD (scikit-sparse) and Embree (embreex through
trimesh). The optional ones import their library when called."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from medic._core import Camera, Simulator, TetMesh

FD_STEP = 1e-6
"""Finite-difference step of the J_d peer (m)."""


def finite_difference_jacobian(sim: Simulator, face: int, x: np.ndarray, p: np.ndarray) -> None:
    """The peer of J_d: 6 Newton solves from the converged ``x`` at p ± h e_k (h = FD_STEP),
    each with a fresh factorization (re-coupling the face drops the stored one)."""
    for axis in range(3):
        for sign in (1.0, -1.0):
            sim.couple(face)
            sim.solve(x, p + sign * FD_STEP * np.eye(3)[axis])


def naive_candidate_jacobian(
    sim: Simulator, x: np.ndarray, rows: np.ndarray, face: int
) -> np.ndarray:
    """The peer of APS, per candidate: couple the face (dropping the stored factorization; the
    symbolic analysis is kept), J_d with a fresh factorization (single precision, then CG to a
    relative residual of 1e-6), compose with the objective's average rows ``rows`` (3, 3N)."""
    sim.couple(face, x=x)
    jd = sim.jacobian(x, sim.p0)
    return rows @ jd.reshape(-1, 3)


def cholmod_factorization(sim: Simulator, x: np.ndarray, p: np.ndarray) -> Callable[[], object]:
    """A numeric CHOLMOD factorization (symbolic analysis done once, outside) of the same
    matrix our J_d factors: the exact Hessian at ``x`` with the conditions for ``p``.

    Raises:
        ImportError: scikit-sparse is not installed (the ``bench`` extra).
    """
    try:
        import scipy.sparse as sp
        from sksparse.cholmod import analyze
    except ImportError as error:
        raise ImportError('CHOLMOD needs scikit-sparse: pip install "medic[bench]"') from error
    data, indices, indptr, n = sim.hessian(x, p)
    lower = sp.csc_matrix((data, indices, indptr), shape=(n, n))
    matrix = (lower + lower.T - sp.diags(lower.diagonal())).tocsc()
    factor = analyze(matrix)
    return lambda: factor.cholesky_inplace(matrix)


def camera_rays(camera: Camera, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Origins and unit directions (P, 3) of the rays through every ``stride``-th pixel."""
    rows, cols = np.meshgrid(
        np.arange(0, camera.height, stride), np.arange(0, camera.width, stride), indexing="ij"
    )
    pixels = np.stack([cols.ravel(), rows.ravel()], axis=1).astype(np.float64)
    return camera.rays(pixels)


class Embree:
    """First hits of rays on the surface of ``mesh`` at state ``x`` with Embree (embreex,
    through trimesh's ray module; one thread)."""

    def __init__(self, mesh: TetMesh, x: np.ndarray) -> None:
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        surface = trimesh.Trimesh(vertices=x, faces=mesh.surface_faces, process=False)
        self.intersector = RayMeshIntersector(surface)

    def hits(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, ...]:
        """(face ids, ray ids, points) of the first hits."""
        return self.intersector.intersects_id(
            origins, directions, multiple_hits=False, return_locations=True
        )

    def visible(self, origins: np.ndarray, directions: np.ndarray, n_faces: int) -> np.ndarray:
        """M^vis from these rays: faces hit first by at least one of them."""
        first = self.intersector.intersects_first(origins, directions)
        visible = np.zeros(n_faces, dtype=bool)
        visible[first[first >= 0]] = True
        return visible
