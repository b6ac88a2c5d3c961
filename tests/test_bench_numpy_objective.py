"""medic.bench.numpy_objective: the pure-NumPy peer of the exposure objective does the
same work as ours (DESIGN.md §4 "Observation O(x)"): the same values, validity, error and J_O on
the groove phantom at rest and pushed, the same masks where rings miss, shear is masked or the
target collapses, and its J_O matches central differences of its own O."""

from __future__ import annotations

import numpy as np
import pytest

import medic
from medic.bench.numpy_objective import NumpyObjective
from medic.mesh import box, groove_phantom, nearest_surface_face

CREASE_Z = 0.015  # groove bottom of the phantom (30 mm block, 15 mm deep)


@pytest.fixture(scope="module")
def groove() -> dict[str, object]:
    """The default model phantom, a target across the crease (as benchmarks/aps.py) and the
    rest state with two Newton pushes of a coupled top face (as benchmarks/raycast.py)."""
    phantom = groove_phantom(45.0, cell=0.005)
    mesh, x0 = phantom.mesh, phantom.mesh.vertices
    dissection = medic.Dissection(mesh, x0, [0.04, 0.01, CREASE_Z], [0.04, 0.04, CREASE_Z])
    objective = medic.ExposureObjective(dissection, x0)
    sim = medic.Simulator(mesh, phantom.fixed, params=medic.SolverParams(method="newton"))
    sim.couple(nearest_surface_face(mesh, [0.026, 0.025, 0.03]))
    push = np.array([0.004, 0.0, -0.006])
    x1 = sim.solve(x0, sim.p0 + push / 2)
    x2 = sim.solve(x1, sim.p0 + push)
    return {"objective": objective, "states": {"rest": x0, "3 mm push": x1, "6 mm push": x2}}


def assert_same(objective: medic.ExposureObjective, x: np.ndarray) -> NumpyObjective:
    """The peer's values, validity, error and J_O equal ours at state x."""
    peer = NumpyObjective(objective)
    ours = objective.observe(x)
    values, valid = peer.observe(x)
    np.testing.assert_array_equal(valid, ours.valid)
    np.testing.assert_allclose(values[valid], ours.values[valid], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(values[~valid], 0.0)
    np.testing.assert_allclose(peer.error(x), objective.error(x), rtol=0, atol=1e-12)
    j_ours, j_peer = objective.jacobian(x), peer.jacobian(x)
    assert j_peer.shape == j_ours.shape == (4 * objective.n_pairs, 3 * len(x))
    scale = max(np.linalg.norm(j_ours), 1.0)
    assert np.linalg.norm(j_peer - j_ours) <= 1e-12 * scale  # measured: equal
    np.testing.assert_array_equal(j_peer[~valid], 0.0)
    return peer


@pytest.mark.parametrize("state", ["rest", "3 mm push", "6 mm push"])
def test_matches_ours_on_the_groove(groove: dict, state: str) -> None:
    objective, x = groove["objective"], groove["states"][state]
    peer = assert_same(objective, x)
    target = objective.target
    finite = np.isfinite(target)
    np.testing.assert_array_equal(np.isfinite(peer.target), finite)
    np.testing.assert_allclose(peer.target[finite], target[finite], rtol=0, atol=1e-12)
    assert peer.observe(x)[1].all()  # every value is observed here
    if state != "rest":
        assert np.abs(peer.error(x) - peer.error(groove["states"]["rest"])).max() > 1e-3


def test_jacobian_matches_central_differences(groove: dict) -> None:
    objective, x = groove["objective"], groove["states"]["6 mm push"]
    peer = NumpyObjective(objective)
    jacobian = peer.jacobian(x)
    _, valid = peer.observe(x)
    used = np.flatnonzero(np.abs(jacobian).sum(axis=0))
    ends = objective.dissection.mesh.surface_faces[objective.dissection.faces]
    picks = np.unique(np.concatenate([used[:: max(1, len(used) // 6)], 3 * ends.ravel() + 2]))
    h = 1e-7
    for column in picks:
        step = np.zeros(x.size)
        step[column] = h
        plus, valid_plus = peer.observe(x + step.reshape(x.shape))
        minus, valid_minus = peer.observe(x - step.reshape(x.shape))
        assert np.array_equal(valid_plus, valid) and np.array_equal(valid_minus, valid)
        central = (plus - minus) / (2 * h)
        error = np.abs(central - jacobian[:, column]).max()
        assert error <= 1e-7 * max(np.abs(jacobian[:, column]).max(), 1.0), (column, error)


def test_masks_match_ours() -> None:
    # Rings at k = 0 on the end face (y = 0) cut nothing: three pairs missed at the request.
    mesh = groove_phantom(45.0, cell=0.005).mesh
    x = mesh.vertices
    target = medic.Dissection(mesh, x, (0.04, 0.0, CREASE_Z), (0.04, 0.03, CREASE_Z))
    objective = medic.ExposureObjective(target, x)
    assert not objective.valid[:3].any()
    assert_same(objective, x)
    # A flat surface: every wedge is 180°, so only the shear rows are masked.
    flat = box((0.03, 0.04, 0.01), cell=0.005)
    x = flat.vertices
    target = medic.Dissection(flat, x, (0.0151, 0.011, 0.01), (0.0151, 0.037, 0.01))
    objective = medic.ExposureObjective(target, x)
    peer = assert_same(objective, x)
    np.testing.assert_array_equal(peer.observe(x)[1], np.repeat([True, False, True, True], 15))
    # A bar whose wider rings leave the surface; then every vertex at one point (collapsed).
    bar = box((0.004, 0.04, 0.004), cell=0.002)
    x = bar.vertices
    target = medic.Dissection(bar, x, (0.002, 0.01, 0.004), (0.002, 0.03, 0.004))
    objective = medic.ExposureObjective(target, x)
    np.testing.assert_array_equal(objective.valid, np.arange(15) % 3 == 0)
    assert_same(objective, x)
    peer = assert_same(objective, np.full_like(x, 0.01))
    assert not peer.observe(np.full_like(x, 0.01))[1].any()


def test_rejects_states_that_do_not_fit(groove: dict) -> None:
    objective, x = groove["objective"], groove["states"]["rest"]
    peer = NumpyObjective(objective)
    with pytest.raises(ValueError, match="shape"):
        peer.observe(x[1:])
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        peer.jacobian(bad)
