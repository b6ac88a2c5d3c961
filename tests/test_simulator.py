"""medic.Simulator through the Python API: boundary conditions, convergence reporting, the
analytic gradient against central differences, and errors."""

import numpy as np
import pytest

import medic
from medic.mesh import bottom_vertices, box


@pytest.fixture(scope="module")
def scene():
    mesh = box((0.03, 0.03, 0.015), cell=0.005)
    return mesh, bottom_vertices(mesh)


def top_face_near(mesh, xy):
    faces = mesh.vertices[mesh.surface_faces]
    centroids = faces.mean(axis=1)
    distance = np.linalg.norm(centroids[:, :2] - xy, axis=1)
    distance[np.abs(centroids[:, 2] - 0.015) > 1e-12] = np.inf
    return int(np.argmin(distance))


@pytest.mark.parametrize("method", ["xpbd", "newton"])
def test_push_converges_and_honours_boundary_conditions(scene, method):
    mesh, fixed = scene
    params = medic.SolverParams(method=method)
    sim = medic.Simulator(mesh, fixed, material=medic.Material(4e3, 6e3), params=params)
    assert sim.last_report is None and sim.p0 is None
    face = top_face_near(mesh, (0.012, 0.014))
    sim.couple(face)
    np.testing.assert_allclose(sim.p0, mesh.vertices[mesh.surface_faces[face]].mean(axis=0))
    np.testing.assert_array_equal(sim.coupled_vertices, np.sort(mesh.surface_faces[face]))
    push = np.array([0.0005, 0.0, -0.002])
    x = sim.solve(mesh.vertices, sim.p0 + push)
    report = sim.last_report
    assert report.converged and report.residual <= 1e-10
    assert report.method == method
    assert len(report.residual_history) == report.iterations + 1
    assert np.all(np.diff(report.time_history) >= 0)
    np.testing.assert_array_equal(x[fixed], mesh.vertices[fixed])
    coupled = sim.coupled_vertices
    np.testing.assert_allclose(x[coupled], mesh.vertices[coupled] + push, rtol=0, atol=1e-15)
    assert sim.residual(x, sim.p0 + push) == pytest.approx(report.residual, rel=1e-9)
    # Equilibrium: the reactions on prescribed vertices balance (no external load).
    g = sim.gradient(x, sim.p0 + push)
    assert np.abs(g[sim.free_vertices]).max() <= 1e-10 * sim.characteristic_force
    np.testing.assert_allclose(g[coupled].sum(0), -g[fixed].sum(0), rtol=1e-6, atol=1e-12)
    assert g[coupled].sum(0)[2] < 0  # pushing down: the tissue pushes back up on the tool


def test_contact_radius_couples_the_surface_patch(scene):
    mesh, fixed = scene
    sim = medic.Simulator(mesh, fixed)
    face = top_face_near(mesh, (0.015, 0.015))
    sim.couple(face, radius=0.006)
    centroid = mesh.vertices[mesh.surface_faces[face]].mean(axis=0)
    surface = mesh.surface_vertices
    near = surface[np.linalg.norm(mesh.vertices[surface] - centroid, axis=1) <= 0.006]
    expected = np.union1d(near, mesh.surface_faces[face])
    np.testing.assert_array_equal(sim.coupled_vertices, np.setdiff1d(expected, fixed))
    sim.uncouple()
    assert sim.coupled_vertices.size == 0 and sim.p0 is None


def test_gradient_matches_central_differences_on_free_vertices(scene):
    mesh, fixed = scene
    sim = medic.Simulator(mesh, fixed, material=medic.Material(3e3, 8e3))
    sim.couple(top_face_near(mesh, (0.012, 0.014)))
    p = sim.p0 + [0.001, -0.0005, -0.0015]
    rng = np.random.default_rng(7)
    x = mesh.vertices + rng.normal(scale=5e-4, size=mesh.vertices.shape)
    analytic = sim.gradient(x, p)
    h = 1e-7
    free = sim.free_vertices
    sample = rng.choice(free, size=20, replace=False)
    numeric = np.zeros((sample.size, 3))
    for row, v in enumerate(sample):
        for k in range(3):
            plus, minus = x.copy(), x.copy()
            plus[v, k] += h
            minus[v, k] -= h
            numeric[row, k] = (sim.energy(plus, p) - sim.energy(minus, p)) / (2 * h)
    error = np.abs(numeric - analytic[sample]).max() / np.abs(analytic[sample]).max()
    assert error <= 1e-6


def test_iteration_cap_reports_or_raises(scene):
    mesh, fixed = scene
    params = medic.SolverParams(method="xpbd", max_iterations=3)
    sim = medic.Simulator(mesh, fixed, params=params)
    sim.couple(top_face_near(mesh, (0.015, 0.015)))
    p = sim.p0 + [0, 0, -0.002]
    x = sim.solve(mesh.vertices, p)
    assert np.all(np.isfinite(x))
    assert not sim.last_report.converged and sim.last_report.iterations == 3
    sim.params = medic.SolverParams(method="xpbd", max_iterations=3, strict=True)
    with pytest.raises(medic.SolverError, match="did not converge"):
        sim.solve(mesh.vertices, p)
    assert not sim.last_report.converged


def test_warm_start_needs_fewer_iterations(scene):
    mesh, fixed = scene
    sim = medic.Simulator(mesh, fixed, params=medic.SolverParams(method="xpbd"))
    sim.couple(top_face_near(mesh, (0.015, 0.015)))
    x = sim.solve(mesh.vertices, sim.p0 + [0, 0, -0.002])
    cold = sim.last_report.iterations
    x = sim.solve(x, sim.p0 + [0, 0, -0.0022])
    assert 0 < sim.last_report.iterations < cold
    sim.solve(x, sim.p0 + [0, 0, -0.0022])
    assert sim.last_report.iterations == 0  # already at the minimum


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda sim, x, p: sim.solve(x[:-1], p), "state has"),
        (lambda sim, x, p: sim.solve(x, p[:2]), r"shape \(3\)"),
        (lambda sim, x, p: sim.solve(np.where(x > 0.01, np.nan, x), p), "non-finite"),
        (lambda sim, x, p: sim.energy(x, np.array([0, np.inf, 0])), "non-finite"),
        (lambda sim, x, p: sim.energy(np.where(x > 0.01, 1e200, x), p), "energy is not finite"),
        (lambda sim, x, p: sim.gradient(np.where(x > 0.01, 1e200, x), p), "gradient is not"),
        (lambda sim, x, p: sim.residual(np.where(x > 0.01, 1e200, x), p), "residual is not"),
        (lambda sim, x, p: sim.couple(10**6), "face 1000000 out of range"),
        (lambda sim, x, p: sim.couple(0, radius=-1.0), "radius"),
    ],
)
def test_bad_arguments_raise_parameter_error(scene, call, message):
    mesh, fixed = scene
    sim = medic.Simulator(mesh, fixed)
    with pytest.raises(medic.ParameterError, match=message):
        call(sim, mesh.vertices, np.zeros(3))


def test_bad_settings_raise_parameter_error(scene):
    mesh, fixed = scene
    with pytest.raises(medic.ParameterError, match="moduli"):
        medic.Material(-1.0, 5e3)
    with pytest.raises(medic.ParameterError, match="unknown solver method"):
        medic.SolverParams(method="magic")
    with pytest.raises(medic.ParameterError, match="tolerance"):
        medic.SolverParams(tolerance=0.0)
    with pytest.raises(medic.ParameterError, match="relaxation"):
        medic.SolverParams(relaxation=2.0)
    with pytest.raises(medic.ParameterError, match="out of range"):
        medic.Simulator(mesh, [mesh.n_vertices])
    with pytest.raises(medic.ParameterError, match="negative"):
        medic.Simulator(mesh, [-1])
    with pytest.raises(TypeError):
        medic.SolverParams(3)  # keyword-only
