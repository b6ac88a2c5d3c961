"""Assistance position selection (medic.select_assistance_position, paper §IV-B Eq. 11-15) on the
V-groove phantom: the choice, the candidates' J_avg against a fresh factorization per face and
against finite differences of the converged solve, mirror symmetry, errors."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from direct_jacobian import direct_jacobian

import medic
from medic.world import endoscope

CREASE_X = 0.04
BOTTOM = 0.015


class Scene:
    def __init__(self, angle_deg=45.0):
        self.phantom = medic.mesh.groove_phantom(angle_deg)
        self.mesh = self.phantom.mesh
        self.x = self.mesh.vertices
        self.sim = medic.Simulator(
            self.mesh, self.phantom.fixed, params=medic.SolverParams(tolerance=1e-12)
        )
        self.dissection = medic.Dissection(
            self.mesh, self.x, [CREASE_X, 0.01, BOTTOM], [CREASE_X, 0.04, BOTTOM]
        )
        self.objective = medic.ExposureObjective(self.dissection, self.x)
        self.target = self.dissection.points(self.x)

    def centroids(self, x=None):
        x = self.x if x is None else x
        return x[self.mesh.surface_faces].mean(axis=1)


@pytest.fixture(scope="module")
def scene():
    return Scene()


@pytest.fixture(scope="module")
def visible(scene):
    return medic.RaycastScene(scene.mesh, scene.x).visible_faces(
        endoscope([CREASE_X, 0.025, BOTTOM]), stride=4
    )


@pytest.fixture(scope="module")
def selection(scene, visible):
    return medic.select_assistance_position(scene.sim, scene.x, scene.objective, visible)


def segment_distance(p, q1, q2):
    d = q2 - q1
    t = np.clip(np.dot(p - q1, d) / np.dot(d, d), 0.0, 1.0)
    return float(np.linalg.norm(p - (q1 + t * d)))


def test_choice_lies_beside_the_groove_near_the_target(scene, visible, selection):
    faces = scene.mesh.surface_faces
    assert len(faces) >= 1000
    assert selection.scores.shape == (len(faces),)
    assert selection.point.shape == (3,)
    assert selection.score == np.nanmax(selection.scores)
    assert np.isfinite(selection.scores).sum() == selection.n_candidates
    assert visible[selection.face]
    np.testing.assert_allclose(selection.point, scene.centroids()[selection.face], atol=1e-15)
    distance = segment_distance(selection.point, *scene.target)
    assert 0.005 <= distance <= 0.03
    # The whole face on one side of the crease plane, its centroid off the crease.
    offset = scene.x[faces[selection.face], 0] - CREASE_X
    side = np.sign(selection.point[0] - CREASE_X)
    assert np.all(offset * side >= -1e-12)
    assert abs(selection.point[0] - CREASE_X) >= 1e-3


def test_reasons_explain_every_nan(scene, visible, selection):
    fixed = np.zeros(scene.mesh.n_vertices, dtype=bool)
    fixed[scene.phantom.fixed] = True
    touches = fixed[scene.mesh.surface_faces].any(axis=1)
    for f, (reason, score) in enumerate(zip(selection.reasons, selection.scores, strict=True)):
        assert (reason is None) == np.isfinite(score)
        if touches[f]:
            assert reason == "touches a fixed vertex"
        elif not visible[f]:
            assert reason == "not visible"
    assert set(selection.reasons) <= {None, "touches a fixed vertex", "not visible"}
    jac = selection.jacobians
    assert jac.shape == (len(visible), 2, 3)
    assert np.all(np.isnan(jac[~np.isfinite(selection.scores)]))
    sigma = selection.singular_values
    chosen = sigma[selection.face]
    assert chosen[0] >= 0 and chosen[1] >= 0


def test_timings_are_reported(selection):
    t = selection.timings
    assert set(t) == {
        "assembly",
        "symbolic",
        "factorization",
        "inversion",
        "solve",
        "candidates",
        "total",
    }
    assert selection.factorization_seconds == t["factorization"] > 0
    assert selection.inversion_seconds == t["inversion"] > 0
    assert selection.total_seconds == t["total"]
    parts = sum(v for k, v in t.items() if k != "total")
    assert parts <= t["total"]
    assert "Selection(face=" in repr(selection)


def test_larger_l_min_and_alpha(scene, visible, selection):
    wide = medic.select_assistance_position(
        scene.sim, scene.x, scene.objective, visible, l_min=0.012, alpha=0.5
    )
    assert wide.reasons.count("closer than l_min to the target segment") > 20
    assert segment_distance(wide.point, *scene.target) >= 0.012
    detail = wide.reason_details[wide.reasons.index("closer than l_min to the target segment")]
    assert "mm <" in detail


def reference_jacobian(scene, face):
    """Couple the face, J_d by a direct SciPy solve, compose with the rows."""
    sim = medic.Simulator(scene.mesh, scene.phantom.fixed)
    sim.couple(face, x=scene.x)
    jd = direct_jacobian(sim, scene.x, sim.p0)
    rows = scene.objective.average_jacobian(scene.x)
    return rows @ jd.reshape(-1, 3)


def averages(scene, x):
    obs = scene.objective.observe(x)
    n = scene.objective.n_pairs
    return np.array(
        [obs.values[g * n : (g + 1) * n][obs.valid[g * n : (g + 1) * n]].mean() for g in (0, 1)]
    )


def finite_difference_jacobian(scene, face, h=1e-5):
    sim = medic.Simulator(
        scene.mesh, scene.phantom.fixed, params=medic.SolverParams(tolerance=1e-12, strict=True)
    )
    sim.couple(face, x=scene.x)
    p0 = sim.p0
    out = np.zeros((2, 3))
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = h
        plus = averages(scene, sim.solve(scene.x, p0 + e))
        minus = averages(scene, sim.solve(scene.x, p0 - e))
        out[:, axis] = (plus - minus) / (2 * h)
    return out


def test_sampled_jacobians_match_fresh_factorizations(scene):
    every = np.ones(len(scene.mesh.surface_faces), dtype=bool)
    selection = medic.select_assistance_position(scene.sim, scene.x, scene.objective, every)
    candidates = np.flatnonzero(np.isfinite(selection.scores))
    rng = np.random.default_rng(6)
    sample = list(rng.choice(candidates, size=6, replace=False)) + [selection.face]
    errors = []
    for face in sample:
        shared = selection.jacobians[face]
        direct = reference_jacobian(scene, int(face))
        errors.append(np.linalg.norm(shared - direct) / np.linalg.norm(direct))
    assert max(errors) <= 1e-8, errors


def test_jacobians_match_finite_differences(scene):
    every = np.ones(len(scene.mesh.surface_faces), dtype=bool)
    selection = medic.select_assistance_position(scene.sim, scene.x, scene.objective, every)
    candidates = np.flatnonzero(np.isfinite(selection.scores))
    rng = np.random.default_rng(11)
    for face in [selection.face, int(rng.choice(candidates))]:
        shared = selection.jacobians[face]
        fd = finite_difference_jacobian(scene, int(face))
        assert np.linalg.norm(shared - fd) / np.linalg.norm(shared) <= 1e-4


def test_mirror_symmetric_scene_gives_mirror_symmetric_scores(scene):
    every = np.ones(len(scene.mesh.surface_faces), dtype=bool)
    selection = medic.select_assistance_position(scene.sim, scene.x, scene.objective, every)
    c = scene.centroids()
    mirrored = c * [-1.0, 1.0, 1.0] + [0.08, 0.0, 0.0]
    distance = np.linalg.norm(mirrored[:, None, :] - c[None, :, :], axis=2)
    image = distance.argmin(axis=1)
    assert distance.min(axis=1).max() < 1e-12
    a, b = selection.scores, selection.scores[image]
    assert np.array_equal(np.isnan(a), np.isnan(b))
    finite = np.isfinite(a)
    assert finite.sum() > 500
    assert np.max(np.abs(a[finite] - b[finite])) <= 1e-9 * selection.score
    assert image[selection.face] != selection.face


def test_result_does_not_depend_on_the_coupling_or_concurrent_calls(scene, visible, selection):
    sim = medic.Simulator(scene.mesh, scene.phantom.fixed)
    sim.couple(selection.face, x=scene.x)

    def run(_):
        return medic.select_assistance_position(sim, scene.x, scene.objective, visible)

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(run, range(2)))
    for result in results:
        assert result.face == selection.face
        np.testing.assert_array_equal(result.scores, selection.scores)


def test_bad_inputs(scene, visible):
    sim, x, obj = scene.sim, scene.x, scene.objective
    with pytest.raises(medic.ParameterError, match="visible"):
        medic.select_assistance_position(sim, x, obj, visible[1:])
    with pytest.raises(medic.ParameterError, match="boolean"):
        medic.select_assistance_position(sim, x, obj, visible.astype(np.int64))
    with pytest.raises(medic.ParameterError, match="l_min"):
        medic.select_assistance_position(sim, x, obj, visible, l_min=-1.0)
    with pytest.raises(medic.ParameterError, match="alpha"):
        medic.select_assistance_position(sim, x, obj, visible, alpha=float("inf"))
    with pytest.raises(medic.GeometryError, match="not visible"):
        medic.select_assistance_position(sim, x, obj, np.zeros_like(visible))
    with pytest.raises(medic.ParameterError, match="x"):
        medic.select_assistance_position(sim, x[:-1], obj, visible)
    other = Scene(65.0)
    with pytest.raises(medic.ParameterError, match="different mesh"):
        medic.select_assistance_position(sim, x, other.objective, visible)


def test_clearance_excludes_faces_the_tool_cannot_press(scene, visible, selection):
    """With a 10 mm clearance, faces whose outward normal meets the tissue sooner (walls deep in
    the groove) are excluded with their reason; the trimesh ray cast (Embree) along the same
    normals agrees on which are blocked."""
    import trimesh

    clear = medic.select_assistance_position(
        scene.sim, scene.x, scene.objective, visible, clearance=0.01
    )
    blocked = np.array([r is not None and r.startswith("approach blocked") for r in clear.reasons])
    assert blocked.any() and not blocked[clear.face]
    faces = scene.mesh.surface_faces
    surface = trimesh.Trimesh(scene.x, faces, process=False)
    candidates = np.flatnonzero(np.isfinite(selection.scores) | blocked)
    normals = surface.face_normals[candidates]
    origins = scene.centroids()[candidates] + 1e-7 * normals
    locations, rays, _ = surface.ray.intersects_location(origins, normals, multiple_hits=False)
    distance = np.full(len(candidates), np.inf)
    distance[rays] = np.linalg.norm(locations - origins[rays], axis=1)
    assert np.array_equal(blocked[candidates], distance < 0.01)
