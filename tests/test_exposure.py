"""medic.Dissection and medic.ExposureObjective (DESIGN.md §4; paper §IV-A, Eq. 5–10): ring
points against trimesh's plane cross-section, the groove's opening angle, J_O against central
differences, rigid-motion invariance, masking, errors, and J_O·J_d against the simulator."""

import numpy as np
import pytest
import trimesh
import trimesh.intersections

import medic
from medic.mesh import box, groove_phantom

CREASE_Z = 0.015  # groove bottom of the default phantom: 30 mm block, 15 mm deep
ON_ROWS = ((0.04, 0.010, CREASE_Z), (0.04, 0.040, CREASE_Z))  # k = 0, ½, 1 on 5 mm rows
OFF_ROWS = ((0.04, 0.011, CREASE_Z), (0.04, 0.037, CREASE_Z))  # no k on a vertex row


def smooth_deformation(x):
    """About 1 mm of smooth displacement (strains of a few per cent)."""
    return x + 1e-3 * np.column_stack(
        [
            np.sin(40 * x[:, 1] + 20 * x[:, 2]),
            np.cos(30 * x[:, 0]) * np.sin(50 * x[:, 2]),
            0.8 * np.sin(25 * x[:, 0] + 35 * x[:, 1]),
        ]
    )


def make_objective(mesh, x0, q1, q2, **kwargs):
    target = medic.Dissection(mesh, x0, q1, q2)
    return medic.ExposureObjective(target, x0, **kwargs)


def reference_ring_points(mesh, x, centre, normal, radius):
    """trimesh's cross-section of the surface at state x, then every crossing of its segments
    with the circle of `radius` around `centre` (deduplicated)."""
    surface = trimesh.Trimesh(vertices=x, faces=mesh.surface_faces, process=False)
    lines = trimesh.intersections.mesh_plane(surface, normal, centre)
    points = []
    for a, b in lines:
        g, e = a - centre, b - a
        qa, qb, qc = e @ e, 2 * g @ e, g @ g - radius**2
        if qa == 0.0:
            continue
        disc = qb * qb - 4 * qa * qc
        if disc < 0:
            continue
        for t in ((-qb - np.sqrt(disc)) / (2 * qa), (-qb + np.sqrt(disc)) / (2 * qa)):
            if -1e-12 <= t <= 1 + 1e-12:
                p = a + t * e
                if all(np.linalg.norm(p - q) > 1e-12 for q in points):
                    points.append(p)
    return np.array(points)


@pytest.mark.parametrize(
    ("case", "ends", "deform"),
    [
        ("planes avoid vertex rows", OFF_ROWS, False),
        ("planes through vertex rows", ON_ROWS, False),
        ("smoothly deformed", OFF_ROWS, True),
        ("smoothly deformed, rows", ON_ROWS, True),
    ],
)
@pytest.mark.parametrize("angle", [45.0, 80.0])
def test_ring_points_match_trimesh_cross_section(case, ends, deform, angle):
    phantom = groove_phantom(angle)
    mesh = phantom.mesh
    x0 = smooth_deformation(mesh.vertices) if deform else mesh.vertices
    objective = make_objective(mesh, x0, *ends)
    obs = objective.observe(x0)
    q1, q2 = objective.dissection.points(x0)
    d = (q2 - q1) / np.linalg.norm(q2 - q1)
    assert objective.valid.all()
    if ends == ON_ROWS and not deform:  # k = 0, ½, 1: the plane holds a row of vertices
        for k in (0.0, 0.5, 1.0):
            side = (x0[mesh.surface_vertices] - (q1 + k * (q2 - q1))) @ d
            assert np.sum(np.abs(side) <= 1e-15) >= 20
    worst = 0.0
    for i in range(objective.n_pairs):
        k = objective.ks[i // 3]
        radius = objective.radii[i % 3]
        centre = q1 + k * (q2 - q1)
        reference = reference_ring_points(mesh, x0, centre, d, radius)
        assert reference.shape == (2, 3), f"{case}: pair {i} has {len(reference)} crossings"
        distances = [np.linalg.norm(reference - p, axis=1) for p in (obs.v[i], obs.w[i])]
        worst = max(worst, *(dist.min() for dist in distances))
        # v and w are the two different crossings (one on each side of the line), ordered so
        # (v - c) x (w - c) points along +d.
        assert {int(np.argmin(dist)) for dist in distances} == {0, 1}
        assert np.cross(obs.v[i] - centre, obs.w[i] - centre) @ d > 0
    print(f"{case}, {angle} deg: max distance to trimesh crossings {worst:.2e} m")
    assert worst <= 1e-9


@pytest.mark.parametrize("angle", [45.0, 65.0, 80.0])
@pytest.mark.parametrize("ends", [ON_ROWS, OFF_ROWS])
def test_initial_wedge_equals_the_opening_angle(angle, ends):
    mesh = groove_phantom(angle).mesh
    objective = make_objective(mesh, mesh.vertices, *ends)
    obs = objective.observe(mesh.vertices)
    assert obs.valid.all() and objective.valid.all() and not objective.reflex.any()
    wedge = np.degrees(np.arccos(obs.values[:15]))
    print(f"{angle} deg groove: max |wedge - angle| = {np.abs(wedge - angle).max():.2e} deg")
    np.testing.assert_allclose(wedge, angle, rtol=0, atol=1.0)
    np.testing.assert_allclose(wedge, angle, rtol=0, atol=1e-9)
    np.testing.assert_allclose(obs.wedge_deg, wedge, rtol=0, atol=1e-9)
    np.testing.assert_allclose(objective.initial_wedge_deg, angle, rtol=0, atol=1e-9)
    np.testing.assert_allclose(obs.values[15:30], 1.0, atol=1e-12)  # shear: u along d
    np.testing.assert_allclose(obs.values[30:], 1.0, atol=1e-12)  # stretch: relative to x0
    radii = 0.003 * (1 + np.arange(15) % 3)
    np.testing.assert_allclose(objective.initial_lengths, np.column_stack([radii, radii]))
    target = objective.target
    np.testing.assert_allclose(
        target[:15], np.cos(np.radians(min(angle + 45.0, 170.0))), atol=1e-12
    )
    np.testing.assert_array_equal(target[15:30], 1.0)
    np.testing.assert_array_equal(target[30:], 1.5)
    np.testing.assert_allclose(objective.error(mesh.vertices), target - obs.values, atol=1e-12)


@pytest.fixture(scope="module")
def deformed_scene():
    mesh = groove_phantom(65.0).mesh
    objective = make_objective(mesh, mesh.vertices, *OFF_ROWS)
    return mesh, objective, smooth_deformation(mesh.vertices)


def test_jacobian_matches_central_differences(deformed_scene):
    mesh, objective, x = deformed_scene
    obs = objective.observe(x)
    assert obs.valid.all() and np.all(obs.values[15:30] < 1 - 1e-6)
    jacobian = objective.jacobian(x)
    assert jacobian.shape == (60, 3 * mesh.n_vertices)
    h = 1e-7
    numeric = np.zeros_like(jacobian)
    flat = x.reshape(-1).copy()
    for col in range(flat.size):
        flat[col] += h
        plus = objective.observe(flat.reshape(-1, 3)).values
        flat[col] -= 2 * h
        minus = objective.observe(flat.reshape(-1, 3)).values
        flat[col] += h
        numeric[:, col] = (plus - minus) / (2 * h)
    relative = np.linalg.norm(jacobian - numeric) / np.linalg.norm(numeric)
    worst = np.abs(jacobian - numeric).max() / np.abs(numeric).max()
    print(f"J_O vs central differences: Frobenius {relative:.2e}, max entry {worst:.2e}")
    assert relative <= 1e-6 and worst <= 1e-6
    for group in range(4):
        rows = slice(15 * group, 15 * (group + 1))
        diff = np.linalg.norm(jacobian[rows] - numeric[rows]) / np.linalg.norm(numeric[rows])
        assert diff <= 1e-6
    # Sparse: each value depends on at most four triangles (v, w, q1, q2).
    assert np.count_nonzero(jacobian, axis=1).max() <= 36


def test_csr_and_averages_agree_with_the_dense_jacobian(deformed_scene):
    mesh, objective, x = deformed_scene
    dense = objective.jacobian(x)
    data, indices, indptr, shape = objective.jacobian_csr(x)
    assert shape == dense.shape and indptr.shape == (61,) and data.shape == indices.shape
    rebuilt = np.zeros(shape)
    for row in range(shape[0]):
        span = slice(indptr[row], indptr[row + 1])
        assert np.all(np.diff(indices[span]) > 0)
        rebuilt[row, indices[span]] = data[span]
    np.testing.assert_array_equal(rebuilt, dense)
    average = objective.average_jacobian(x)
    assert average.shape == (2, 3 * mesh.n_vertices)
    np.testing.assert_allclose(average[0], dense[:15].mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(average[1], dense[15:30].mean(axis=0), rtol=0, atol=1e-12)


def test_rigid_motion_leaves_the_values_unchanged(deformed_scene):
    _, objective, x = deformed_scene
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    angle = 1.1
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rotation = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    moved = x @ rotation.T + np.array([0.12, -0.07, 0.31])
    a, b = objective.observe(x), objective.observe(moved)
    np.testing.assert_array_equal(a.valid, b.valid)
    change = np.abs(a.values - b.values).max()
    print(f"rigid motion: max |change| = {change:.2e}")
    assert change <= 1e-12
    np.testing.assert_allclose(b.v, a.v @ rotation.T + [0.12, -0.07, 0.31], atol=1e-15)


def test_rings_that_miss_are_masked_with_reasons_and_no_nan():
    # k = 0 on the end face (y = 0): that plane holds a face of the block, the whole surface
    # on one side; it cuts nothing.
    mesh = groove_phantom(45.0).mesh
    objective = make_objective(mesh, mesh.vertices, (0.04, 0.0, CREASE_Z), (0.04, 0.03, CREASE_Z))
    np.testing.assert_array_equal(objective.valid, np.arange(15) >= 3)
    assert "does not cut the surface" in objective.reasons[0]
    assert objective.reasons[3] is None
    check_masking(objective, mesh.vertices, np.arange(15) >= 3)
    # A 4 mm bar: rings of 6 and 9 mm enclose its whole cross-section (they leave the
    # surface); the 3 mm ring goes over the corner onto the sides.
    bar = box((0.004, 0.04, 0.004), cell=0.002)
    objective = make_objective(bar, bar.vertices, (0.002, 0.01, 0.004), (0.002, 0.03, 0.004))
    expected = np.arange(15) % 3 == 0
    np.testing.assert_array_equal(objective.valid, expected)
    assert "leaves the surface" in objective.reasons[1]
    obs = check_masking(objective, bar.vertices, expected)
    # v - c = (-2, 0, -√5) mm, w - c = (2, 0, -√5) mm: cos = 1/9, and reflex (a convex bar).
    np.testing.assert_allclose(obs.wedge_deg[0], np.degrees(np.arccos(1 / 9)), atol=1e-9)
    assert objective.reflex[0]
    # Every vertex at one point: masked at observation time, still no NaN.
    collapsed = np.full_like(bar.vertices, 0.01)
    obs = check_masking(objective, collapsed, np.zeros(15, dtype=bool))
    assert "target collapsed" in obs.reasons[0]


def check_masking(objective, x, pair_valid):
    obs = objective.observe(x)
    n = objective.n_pairs
    assert np.all(np.isfinite(obs.values))
    assert np.array_equal(np.isnan(obs.wedge_deg), ~pair_valid)
    for group in (0, 2, 3):
        np.testing.assert_array_equal(obs.valid[group * n : (group + 1) * n], pair_valid)
    assert not np.any(obs.valid[n : 2 * n] & ~pair_valid)
    invalid = ~obs.valid
    np.testing.assert_array_equal(obs.values[invalid], 0.0)
    np.testing.assert_array_equal(objective.error(x)[invalid], 0.0)
    np.testing.assert_array_equal(objective.jacobian(x)[invalid], 0.0)
    for i in range(n):
        assert (obs.reasons[i] is None) == bool(pair_valid[i] and obs.valid[n + i])
    return obs


def test_flat_surface_masks_only_the_shear_rows():
    mesh = box((0.03, 0.04, 0.01), cell=0.005)
    objective = make_objective(mesh, mesh.vertices, (0.0151, 0.011, 0.01), (0.0151, 0.037, 0.01))
    obs = objective.observe(mesh.vertices)
    np.testing.assert_array_equal(obs.valid, np.repeat([True, False, True, True], 15))
    np.testing.assert_allclose(obs.wedge_deg, 180.0, atol=1e-6)
    assert all("shear masked" in r for r in obs.reasons)
    np.testing.assert_array_equal(objective.average_jacobian(mesh.vertices)[1], 0.0)


def test_convex_ridge_is_flagged_reflex():
    mesh = groove_phantom(45.0).mesh
    edge = 0.04 - 0.015 * np.tan(np.radians(22.5))
    objective = make_objective(mesh, mesh.vertices, (edge, 0.011, 0.03), (edge, 0.037, 0.03))
    assert objective.reflex.all()
    np.testing.assert_allclose(objective.initial_wedge_deg, 90.0 + 22.5, atol=1e-9)


def test_target_follows_the_material():
    mesh = groove_phantom(45.0).mesh
    target = medic.Dissection(mesh, mesh.vertices, (0.04, 0.011, 0.0152), (0.04, 0.037, 0.015))
    np.testing.assert_allclose(target.snap_distances, [0.0002 * np.sin(np.radians(22.5)), 0.0])
    np.testing.assert_allclose(target.barycentric.sum(axis=1), 1.0)
    moved = smooth_deformation(mesh.vertices)
    faces = mesh.surface_faces[target.faces]
    expected = np.einsum("ij,ijk->ik", target.barycentric, moved[faces])
    np.testing.assert_allclose(target.points(moved), expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("ends", "error", "message"),
    [
        (((0.04, 0.02, CREASE_Z), (0.04, 0.02, CREASE_Z)), medic.GeometryError, "coincide"),
        (((0.04, 0.02, CREASE_Z), (0.04, 0.02, 0.06)), medic.GeometryError, "off the mesh"),
        (((0.04, 0.02, CREASE_Z), (0.5, 0.02, CREASE_Z)), medic.GeometryError, "q2 is 4.200e-1"),
        (((0.04, 0.02), (0.04, 0.03, CREASE_Z)), medic.ParameterError, r"shape \(3\)"),
    ],
)
def test_bad_targets_raise(ends, error, message):
    mesh = groove_phantom(45.0).mesh
    with pytest.raises(error, match=message) as info:
        medic.Dissection(mesh, mesh.vertices, *ends)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"radii": (0.003, 0.0)}, "radius must be finite and >= 1e-6 m"),
        ({"radii": (-0.003,)}, "radius must be finite and >= 1e-6 m"),
        ({"radii": ()}, "radii must not be empty"),
        ({"ks": []}, "ks must not be empty"),
        ({"ks": (0.0, 1.2)}, r"k must be in \[0, 1\]"),
        ({"wedge_max_deg": 200.0}, "wedge maximum"),
        ({"stretch_gamma": 0.0}, "stretch gamma"),
    ],
)
def test_bad_parameters_raise(kwargs, message):
    mesh = groove_phantom(45.0).mesh
    target = medic.Dissection(mesh, mesh.vertices, *OFF_ROWS)
    with pytest.raises(ValueError, match=message) as info:
        medic.ExposureObjective(target, mesh.vertices, **kwargs)
    assert isinstance(info.value, medic.MedicError)


def test_bad_states_raise_parameter_error(deformed_scene):
    _, objective, x = deformed_scene
    with pytest.raises(medic.ParameterError, match="the mesh has"):
        objective.observe(x[:-1])
    bad = x.copy()
    bad[5, 1] = np.nan
    with pytest.raises(medic.ParameterError, match="non-finite"):
        objective.jacobian(bad)


def test_custom_sets_change_the_layout():
    mesh = groove_phantom(65.0).mesh
    objective = make_objective(mesh, mesh.vertices, *OFF_ROWS, radii=(0.004, 0.008), ks=(0.5,))
    obs = objective.observe(mesh.vertices)
    assert objective.n_pairs == 2 and obs.values.shape == (8,) and obs.v.shape == (2, 3)
    np.testing.assert_allclose(
        np.linalg.norm(obs.v - [0.04, 0.024, CREASE_Z], axis=1), [4e-3, 8e-3]
    )
    assert objective.jacobian(mesh.vertices).shape == (8, 3 * mesh.n_vertices)


def test_chain_rule_with_the_simulator_predicts_the_change_of_o():
    """J_O·J_d against central differences of O(f(x, p)) on the groove pushed at one wall."""
    phantom = groove_phantom(65.0)
    mesh = phantom.mesh
    sim = medic.Simulator(mesh, phantom.fixed, params=medic.SolverParams(method="newton"))
    objective = make_objective(mesh, mesh.vertices, *OFF_ROWS)
    wall = medic.mesh.nearest_surface_face(mesh, (0.0325, 0.024, 0.027))
    sim.couple(wall)
    push = np.array([-0.0015, 0.0, -0.0005])  # into the left wall, away from the crease
    x = sim.solve(mesh.vertices, sim.p0 + push)
    assert sim.last_report.converged
    opened = objective.observe(x)
    assert opened.valid.all()
    assert np.all(opened.wedge_deg > objective.initial_wedge_deg)  # the groove opens
    jd = sim.jacobian(x, sim.p0 + push).reshape(-1, 3)
    predicted = objective.jacobian(x) @ jd
    h = 2e-6
    numeric = np.zeros((60, 3))
    for axis in range(3):
        offset = np.zeros(3)
        offset[axis] = h
        plus = objective.observe(sim.solve(x, sim.p0 + push + offset)).values
        minus = objective.observe(sim.solve(x, sim.p0 + push - offset)).values
        numeric[:, axis] = (plus - minus) / (2 * h)
    relative = np.linalg.norm(predicted - numeric) / np.linalg.norm(numeric)
    print(f"J_O J_d vs differences of the solve: {relative:.2e}")
    assert relative <= 1e-4


def test_overflowing_state_masks_every_pair_and_its_jacobian_rows(deformed_scene):
    """A state far outside the tissue's scale (every coordinate ×1e160: the feature vectors'
    products overflow) is not an error but unobservable: every pair masked as degenerate, and
    J_O has no entries for them (the rows agree with the mask, no NaN)."""
    _, objective, x = deformed_scene
    huge = x * 1e160
    obs = objective.observe(huge)
    assert not obs.valid.any()
    assert all("degenerate geometry" in reason for reason in obs.reasons)
    assert np.all(objective.error(huge) == 0.0)
    jacobian = objective.jacobian(huge)
    assert np.all(jacobian == 0.0)
