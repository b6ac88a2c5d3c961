"""Simulator.jacobian (J_d = dx/dp) and the Schur-identity candidate Jacobians through the
Python API, against central differences of the converged solve."""

import numpy as np
import pytest
from direct_jacobian import direct_jacobian

import medic
from medic.bench.equilibrium_jacobian import equilibrium_jacobian
from medic.mesh import bottom_vertices, box, nearest_surface_face


@pytest.fixture(scope="module")
def scene():
    mesh = box((0.03, 0.03, 0.015), cell=0.005)
    return mesh, bottom_vertices(mesh)


def test_jacobian_matches_finite_differences_of_the_solve(scene):
    mesh, fixed = scene
    sim = medic.Simulator(mesh, fixed, material=medic.Material(4e3, 6e3))
    assert sim.params.method == "newton"
    sim.couple(nearest_surface_face(mesh, (0.012, 0.014, 0.015)))
    p = sim.p0 + [0.0005, 0.0, -0.002]
    x = sim.solve(mesh.vertices, p)
    jacobian = sim.jacobian(x, p)
    assert jacobian.shape == (mesh.n_vertices, 3, 3)
    np.testing.assert_array_equal(
        jacobian[sim.coupled_vertices], np.broadcast_to(np.eye(3), (3, 3, 3))
    )
    np.testing.assert_array_equal(jacobian[fixed], 0.0)
    h = 1e-6  # m; solves converge to residual 1e-10
    numeric = np.zeros_like(jacobian)
    for axis in range(3):
        step = np.eye(3)[axis] * h
        plus = sim.solve(x, p + step)
        minus = sim.solve(x, p - step)
        numeric[:, :, axis] = (plus - minus) / (2 * h)
    error = np.linalg.norm(jacobian - numeric) / np.linalg.norm(numeric)
    assert error <= 1e-4


@pytest.mark.parametrize("volume_modulus", [0.0, 5e3])
def test_jacobian_away_from_equilibrium_is_that_of_the_dead_load_equilibrium(scene, volume_modulus):
    """At a state held off the elastic equilibrium (a pushed equilibrium moved by a smooth
    0.2 mm field, as a registration moves it), J_d from the exact Hessian is the derivative of
    the equilibrium under the loads that hold that state: central differences of that
    equilibrium, solved with SciPy (medic.bench.equilibrium_jacobian)."""
    mesh, fixed = scene
    material = medic.Material(4e3, 6e3, volume_modulus=volume_modulus)
    sim = medic.Simulator(mesh, fixed, material=material)
    sim.couple(nearest_surface_face(mesh, (0.012, 0.014, 0.015)))
    p = sim.p0 + [0.0005, 0.0, -0.002]
    x = sim.solve(mesh.vertices, p)
    free = sim.free_vertices
    x[free] += 2e-4 * np.sin(mesh.vertices[free] * [200.0, 150.0, 300.0])
    assert np.abs(sim.gradient(x, p)[free]).max() > 1e-3  # well off equilibrium
    analytic = sim.jacobian(x, p)
    numeric = equilibrium_jacobian(sim, x, p)
    error = np.linalg.norm(analytic - numeric) / np.linalg.norm(numeric)
    print(f"E_v {volume_modulus:g} Pa: J_d vs the dead-load equilibrium's differences {error:.1e}")
    assert error <= 1e-5


def test_candidate_jacobian_equals_coupling_the_face(scene):
    mesh, fixed = scene
    sim = medic.Simulator(mesh, fixed)
    h0 = sim.attachment_jacobian()
    for point in ((0.012, 0.014, 0.015), (0.0, 0.02, 0.01), (0.025, 0.03, 0.005)):
        face = nearest_surface_face(mesh, point)
        schur = sim.candidate_jacobian(h0, face)
        sim.couple(face)
        direct = direct_jacobian(sim, mesh.vertices, sim.p0)
        assert np.linalg.norm(schur - direct) <= 1e-8 * np.linalg.norm(direct)


def test_not_positive_definite_raises_solver_error(scene):
    mesh, fixed = scene
    sim = medic.Simulator(mesh, fixed)
    sim.couple(nearest_surface_face(mesh, (0.015, 0.015, 0.015)))
    squashed = mesh.vertices * [1.0, 1.0, 1.0 / 3.0]
    with pytest.raises(medic.SolverError, match="not positive definite"):
        sim.jacobian(squashed, sim.p0)


def test_jacobian_needs_a_coupling(scene):
    mesh, fixed = scene
    sim = medic.Simulator(mesh, fixed)
    with pytest.raises(medic.ParameterError, match="nothing is coupled"):
        sim.jacobian(mesh.vertices, np.zeros(3))


def test_newton_reports_its_linear_work(scene):
    mesh, fixed = scene
    sim = medic.Simulator(mesh, fixed)
    sim.couple(nearest_surface_face(mesh, (0.015, 0.015, 0.015)))
    x = sim.solve(mesh.vertices, sim.p0 + [0, 0, -0.002])
    first = sim.last_report
    assert first.method == "newton" and first.converged and first.factorizations >= 1
    sim.solve(x, sim.p0 + [0, 0, -0.0028])
    warm = sim.last_report
    assert warm.converged and warm.iterations <= 5
    assert warm.factorizations + warm.linear_iterations > 0
