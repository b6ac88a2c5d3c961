"""Each timing peer of ``medic bench`` run once on a tiny mesh, and checked against ours where
both compute the same thing: CHOLMOD (scikit-sparse), NVIDIA Newton's XPBD (warp, CPU) and
Embree (embreex), in one process and split over worker processes. They come with the ``bench``
extra; with MEDIC_REQUIRE_PEERS=1 (set by CI) a missing one fails instead of skipping."""

import importlib
import os

import numpy as np
import pytest

import medic
from medic.bench.case import block
from medic.bench.peers import Embree, camera_rays, cholmod_factorization, our_factorization


def _peer(module: str):
    if os.environ.get("MEDIC_REQUIRE_PEERS") == "1":
        return importlib.import_module(module)
    return pytest.importorskip(module, reason='a bench peer: pip install "medic[bench]"')


@pytest.fixture(scope="module")
def tiny():
    return block(1_000)


def test_cholmod_factors_the_matrix_ours_factors(tiny):
    cholmod = _peer("sksparse.cholmod")
    data, indices, indptr, n = tiny.simulator().hessian(tiny.x, tiny.p)
    cholmod_factorization(data, indices, indptr, n)()
    ours = medic.SparseCholesky(indices, indptr, n)
    our_factorization(data, indices, indptr, n, "f64")()  # the bench's call runs
    ours.factorize(data)
    import scipy.sparse as sp

    lower = sp.csc_matrix((data, indices, indptr), shape=(n, n))
    full = (lower + lower.T - sp.diags(lower.diagonal())).tocsc()
    b = np.random.default_rng(1).normal(size=n)
    theirs = cholmod.cholesky(full)(b)
    assert np.linalg.norm(ours.solve(b) - theirs) <= 1e-10 * np.linalg.norm(theirs)


def test_newton_xpbd_runs_on_the_same_mesh(tiny):
    _peer("newton")
    from medic.bench.newton_xpbd import newton_xpbd_iteration_ms

    mesh = tiny.mesh
    timing = newton_xpbd_iteration_ms(
        mesh.vertices, mesh.tets, mesh.edges, tiny.fixed, iterations=5, repeats=1
    )
    assert np.isfinite(timing.ms_per_iteration) and timing.ms_per_iteration > 0
    assert timing.tets == mesh.n_tets and timing.springs == len(mesh.edges)
    assert "stable" in timing.note and "DIVERGED" not in timing.note


@pytest.mark.parametrize("processes", [1, 2])
def test_embree_hits_what_our_render_hits(tiny, processes):
    _peer("embreex")
    origins, directions = camera_rays(tiny.camera, 4)
    ours = medic.RaycastScene(tiny.mesh, tiny.x).render(tiny.camera, stride=4)
    with Embree(tiny.mesh, tiny.x, origins, directions, processes=processes) as embree:
        hits = embree.render()
        visible = embree.visible()
    face = hits["primID"]
    ours_face = ours.face.ravel()
    hit = (face >= 0) & (ours_face >= 0)
    assert hit.sum() > 1000
    # Rays through a shared edge may pick either neighbour.
    assert np.mean(face[hit] == ours_face[hit]) >= 0.99
    assert np.count_nonzero((face >= 0) != (ours_face >= 0)) <= 0.01 * hit.sum()
    # Embree's distance along the unit ray against our depth along the optical axis.
    axis = tiny.camera.world_from_camera[:3, 2]
    depth = hits["tfar"][hit] * (directions[hit] @ axis)
    assert np.allclose(depth, ours.depth.ravel()[hit], rtol=1e-5)
    assert np.array_equal(visible, np.isin(np.arange(len(tiny.mesh.surface_faces)), face))
