"""The peers ``medic bench`` times against, apart from Newton's XPBD (:mod:`.newton_xpbd`) and
the NumPy objective (:mod:`.numpy_objective`): finite differences and the naive per-candidate
refactorization through our own solver, CHOLMOD (scikit-sparse) and Embree (embreex). The
optional ones import their library when called."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from medic._core import Camera, Simulator, SparseCholesky, TetMesh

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


def our_factorization(
    data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, n: int, precision: str
) -> Callable[[], object]:
    """Our numeric factorization of that matrix in ``precision`` ("f64" or "f32"; symbolic
    analysis done once, outside), called from Python as CHOLMOD's is."""
    cholesky = SparseCholesky(indices, indptr, n)
    return lambda: cholesky.factorize(data, precision=precision)


def cholmod_factorization(
    data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, n: int
) -> Callable[[], object]:
    """CHOLMOD's numeric factorization (scikit-sparse, double precision, its own supernodal
    analysis done once, outside) of the full symmetric matrix with lower triangle
    (data, indices, indptr); it uses as many BLAS threads as OpenBLAS is given.

    Raises:
        ImportError: scikit-sparse is not installed (the ``bench`` extra).
    """
    try:
        import scipy.sparse as sp
        from sksparse.cholmod import analyze
    except ImportError as error:
        raise ImportError('CHOLMOD needs scikit-sparse: pip install "medic[bench]"') from error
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
    """First hits of fixed rays (origins, directions (P, 3)) on the surface of ``mesh`` at state
    ``x`` with Embree, through embreex's own scene (its cheapest path: ``EmbreeScene.run``
    loops over the rays on one thread and holds the GIL). With ``processes`` > 1 the rays are
    split over that many worker processes, each with its own scene (started and warmed here,
    outside any timing; the results come back through pipes). Use as a context manager, or
    call :meth:`close`."""

    def __init__(
        self,
        mesh: TetMesh,
        x: np.ndarray,
        origins: np.ndarray,
        directions: np.ndarray,
        *,
        processes: int = 1,
    ) -> None:
        triangles = np.asarray(x, dtype=np.float32)[mesh.surface_faces]
        rays = (np.asarray(origins, np.float32), np.asarray(directions, np.float32))
        self.n_faces = len(mesh.surface_faces)
        bounds = np.linspace(0, len(rays[0]), processes + 1).astype(int)
        self.chunks = list(zip(bounds[:-1], bounds[1:], strict=True))
        self.pool: ProcessPoolExecutor | None = None
        self.local: dict[str, Any] | None = None
        """This process's scene and rays, when it casts them itself."""
        if processes == 1:
            self.local = _embree_state(triangles, *rays)
        else:
            self.pool = ProcessPoolExecutor(
                processes,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_embree_init,
                initargs=(triangles, *rays),
            )
            self.render()

    def _map(self, task: Callable[..., Any]) -> list[Any]:
        if self.pool is None:
            return [task(*self.chunks[0], self.local)]
        starts, stops = zip(*self.chunks, strict=True)
        return list(self.pool.map(task, starts, stops))

    def render(self) -> dict[str, np.ndarray]:
        """Distance, face, barycentric (u, v) and geometric normal of every ray's first hit
        (embreex's ``output=1``; face -1 for a miss): what our full-frame render returns."""
        parts = self._map(_embree_render)
        return {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}

    def visible(self) -> np.ndarray:
        """M^vis from the rays: faces hit first by at least one of them (ids only)."""
        visible = np.zeros(self.n_faces, dtype=bool)
        for faces in self._map(_embree_first_faces):
            visible[faces] = True
        return visible

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()
            self.pool = None

    def __enter__(self) -> Embree:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


_EMBREE: dict[str, Any] = {}
"""A worker process's Embree scene and rays (set by :func:`_embree_init`)."""


def _embree_state(triangles: np.ndarray, origins: np.ndarray, directions: np.ndarray) -> dict:
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, triangles)
    return {"scene": scene, "origins": origins, "directions": directions}


def _embree_init(triangles: np.ndarray, origins: np.ndarray, directions: np.ndarray) -> None:
    _EMBREE.update(_embree_state(triangles, origins, directions))


def _embree_render(start: int, stop: int, state: dict | None = None) -> dict[str, np.ndarray]:
    state = _EMBREE if state is None else state
    o, d = state["origins"][start:stop], state["directions"][start:stop]
    return state["scene"].run(o, d, output=1)


def _embree_first_faces(start: int, stop: int, state: dict | None = None) -> np.ndarray:
    state = _EMBREE if state is None else state
    o, d = state["origins"][start:stop], state["directions"][start:stop]
    faces = state["scene"].run(o, d)
    return np.unique(faces[faces >= 0])
