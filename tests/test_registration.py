"""Registered solves (Simulator.solve with a PointCloudObservation): Chamfer terms in both
directions, correspondences recomputed per outer iteration."""

import numpy as np
import pytest

import medic
from medic.mesh import groove_phantom, nearest_surface_face
from medic.world import endoscope


def surface_cloud(mesh: medic.TetMesh, x: np.ndarray, camera: medic.Camera) -> np.ndarray:
    """The surface points of state ``x`` seen through every 4th pixel (exact, no stereo)."""
    hits = medic.raycast(mesh, x, camera, stride=4)
    seen = hits.face >= 0
    corners = x[mesh.surface_faces[hits.face[seen]]]
    return np.einsum("pi,pij->pj", hits.barycentric[seen], corners)


@pytest.fixture(scope="module")
def pushed_truth():
    """The groove phantom with a top face pushed 5 mm down — a push the model is not told of."""
    phantom = groove_phantom(45.0)
    mesh = phantom.mesh
    truth = medic.Simulator(mesh, phantom.fixed)
    truth.couple(nearest_surface_face(mesh, [0.025, 0.025, 0.03]), radius=4e-3)
    x_truth = truth.solve(mesh.vertices, truth.p0 + [0.0, 0.0, -0.005])
    camera = endoscope([0.04, 0.025, 0.015])
    return phantom, x_truth, surface_cloud(mesh, x_truth, camera), camera


def surface_distance(mesh: medic.TetMesh, x: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    """Distance (m) of each cloud point to the surface of state ``x``, by trimesh."""
    import trimesh

    surface = trimesh.Trimesh(x, mesh.surface_faces, process=False)
    return trimesh.proximity.closest_point(surface, cloud)[1]


def rms(a: np.ndarray) -> float:
    """Root mean square of the rows' norms."""
    return float(np.sqrt(np.mean(np.sum(a**2, axis=1))))


def registered(pushed_truth, *, surfels: bool):
    """The model registered to the pushed truth's cloud (10 outer iterations at most)."""
    phantom, _, cloud, camera = pushed_truth
    mesh = phantom.mesh
    model = medic.Simulator(mesh, phantom.fixed)
    visible = medic.visible_faces(mesh, mesh.vertices, camera)
    observation = medic.PointCloudObservation(cloud, visible, weight=1.0, surfels=surfels)
    x = model.solve(mesh.vertices, np.zeros(3), observation=observation)
    return model, observation, x


# The README's figures, per pairing: the registered surface's mean distance to the cloud (m)
# and the drop of the RMS vertex error (0.426 mm undeformed), asserted within 0.01 mm and 20 %.
CLAIMED = {True: (0.009e-3, 6.2), False: (0.038e-3, 1.84)}


@pytest.mark.parametrize("surfels", [True, False])
def test_registration_recovers_an_unmodelled_push(pushed_truth, surfels):
    phantom, x_truth, cloud, _ = pushed_truth
    mesh = phantom.mesh
    model, observation, x = registered(pushed_truth, surfels=surfels)
    report = model.last_registration_report
    assert not report.fell_back and report.outer_iterations >= 2
    assert report.model_to_cloud > 0 and report.cloud_to_model == observation.points.shape[0]
    # The registered surface lies on the cloud (independent check with trimesh).
    fit_before = surface_distance(mesh, mesh.vertices, cloud).mean()
    fit_after = surface_distance(mesh, x, cloud).mean()
    print(f"cloud to surface: {fit_before * 1e3:.3f} mm -> {fit_after * 1e3:.3f} mm")
    claimed_fit, claimed_drop = CLAIMED[surfels]
    assert fit_after <= claimed_fit + 0.01e-3
    # Vertex error. Surfels let the fit slide along the observed surface, so the elastic
    # energy places it (0.069 mm). Pairs with the cloud's discrete points pin it along the
    # surface instead (0.231 mm; the loop's setting, for speed).
    before, after = rms(mesh.vertices - x_truth), rms(x - x_truth)
    print(f"RMS vertex error: undeformed {before * 1e3:.3f} mm, registered {after * 1e3:.3f} mm")
    assert before / after >= 0.8 * claimed_drop
    # Every outer iteration lowers the total energy: Newton lowers it for fixed pairs, and
    # re-pairing lowers it again (nearest points or surfels; held pairs: docs/decisions.md).
    energy = report.total_energy
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])
    assert model.last_report.converged


def test_surfels_recover_the_tangential_motion(pushed_truth):
    """On the visible vertices, the error along the surface (which the cloud's geometry
    observes only through the elastic energy) falls with surfels far below the points'."""
    phantom, x_truth, _, camera = pushed_truth
    mesh = phantom.mesh
    import trimesh

    normals = trimesh.Trimesh(x_truth, mesh.surface_faces, process=False).vertex_normals
    seen = np.unique(mesh.surface_faces[medic.visible_faces(mesh, mesh.vertices, camera)])
    along = {}
    for surfels in (False, True):
        _, _, x = registered(pushed_truth, surfels=surfels)
        error = (x - x_truth)[seen]
        across = np.sum(error * normals[seen], axis=1)
        along[surfels] = rms(error - across[:, None] * normals[seen])
        print(
            f"surfels={surfels}: along {along[surfels] * 1e3:.3f} mm, across "
            f"{np.sqrt(np.mean(across**2)) * 1e3:.3f} mm"
        )
    # The README's 0.13 against 0.46 mm (a ratio of 0.28), within 0.07.
    assert along[True] <= 0.35 * along[False]


def test_no_points_fall_back_to_the_prediction(pushed_truth):
    phantom, _, _, camera = pushed_truth
    mesh = phantom.mesh
    model = medic.Simulator(mesh, phantom.fixed)
    visible = medic.visible_faces(mesh, mesh.vertices, camera)
    empty = medic.PointCloudObservation(np.zeros((0, 3)), visible)
    x = model.solve(mesh.vertices, np.zeros(3), observation=empty)
    assert model.last_registration_report.fell_back
    np.testing.assert_allclose(x, mesh.vertices, atol=1e-12)


def test_non_finite_points_are_dropped_and_counted(pushed_truth):
    phantom, _, cloud, camera = pushed_truth
    mesh = phantom.mesh
    burst = cloud.copy()
    burst[::10] = np.nan
    visible = medic.visible_faces(mesh, mesh.vertices, camera)
    observation = medic.PointCloudObservation(burst, visible)
    assert observation.dropped == len(cloud[::10])
    model = medic.Simulator(mesh, phantom.fixed)
    x = model.solve(mesh.vertices, np.zeros(3), observation=observation)
    assert np.all(np.isfinite(x))
    assert model.last_registration_report.dropped_points == observation.dropped


def test_bad_observations_raise(pushed_truth):
    phantom, _, cloud, camera = pushed_truth
    mesh = phantom.mesh
    visible = medic.visible_faces(mesh, mesh.vertices, camera)
    with pytest.raises(medic.ParameterError, match="weight"):
        medic.PointCloudObservation(cloud, visible, weight=-1.0)
    with pytest.raises(medic.ParameterError, match="boolean"):
        medic.PointCloudObservation(cloud, visible.astype(int))
    short = medic.PointCloudObservation(cloud, visible[:-1])
    model = medic.Simulator(mesh, phantom.fixed)
    with pytest.raises(medic.ParameterError, match="visible has"):
        model.solve(mesh.vertices, np.zeros(3), observation=short)
    model.params = medic.SolverParams(method="xpbd")
    with pytest.raises(medic.ParameterError, match="newton"):
        model.solve(mesh.vertices, np.zeros(3), observation=short)


@pytest.mark.parametrize("surfels", [False, True])
def test_registered_jacobian_matches_central_differences_of_the_held_solve(pushed_truth, surfels):
    """The model coupled at a face the truth's push did not touch, pushed 1 mm and registered:
    J_d of the registered problem against central differences of the registered solve with
    its correspondences held, converged tightly."""
    phantom, _, cloud, camera = pushed_truth
    mesh = phantom.mesh
    params = medic.SolverParams(method="newton", tolerance=1e-12, max_iterations=100)
    model = medic.Simulator(mesh, phantom.fixed, params=params)
    model.couple(nearest_surface_face(mesh, [0.06, 0.02, 0.03]))
    visible = medic.visible_faces(mesh, mesh.vertices, camera)
    observation = medic.PointCloudObservation(cloud, visible, surfels=surfels)
    p = model.p0 + [0.0005, 0.0, -0.001]
    x = model.solve(mesh.vertices, p, observation=observation)
    assert model.last_report.converged
    analytic = model.jacobian(x, p, registered=True)
    np.testing.assert_allclose(model.solve(x, p, hold_correspondences=True), x, atol=1e-12)
    # 0.1 µm: a surfel term whose point lies within a micrometre of its disc's rim changes its
    # curvature there (the terms are C¹), so wider steps straddle it (6 % off at 1 µm).
    h = 1e-7
    numeric = np.zeros_like(analytic)
    for axis in range(3):
        step = np.eye(3)[axis] * h
        plus = model.solve(x, p + step, hold_correspondences=True)
        minus = model.solve(x, p - step, hold_correspondences=True)
        numeric[:, :, axis] = (plus - minus) / (2 * h)
    error = np.linalg.norm(analytic - numeric) / np.linalg.norm(numeric)
    elastic = model.jacobian(x, p, curvature="projected")
    print(
        f"surfels={surfels}: registered J_d vs central differences {error:.2e}; the elastic "
        f"J_d is {np.linalg.norm(elastic - numeric) / np.linalg.norm(numeric):.2f} away"
    )
    assert error <= 1e-5
    np.testing.assert_array_equal(analytic[model.coupled_vertices], np.eye(3)[None].repeat(3, 0))


def test_registered_jacobian_needs_a_registered_solve(pushed_truth):
    phantom, _, _, _ = pushed_truth
    model = medic.Simulator(phantom.mesh, phantom.fixed)
    model.couple(nearest_surface_face(phantom.mesh, [0.06, 0.02, 0.03]))
    with pytest.raises(medic.ParameterError, match="no registered solve"):
        model.jacobian(phantom.mesh.vertices, model.p0, registered=True)
    with pytest.raises(medic.ParameterError, match="no registered solve"):
        model.solve(phantom.mesh.vertices, model.p0, hold_correspondences=True)
    with pytest.raises(medic.ParameterError, match="exact curvature"):
        model.jacobian(phantom.mesh.vertices, model.p0, curvature="projected", registered=True)
