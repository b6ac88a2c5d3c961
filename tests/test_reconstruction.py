"""medic.reconstruct (DESIGN.md §5, meshReconstruction): the tet mesh of a point cloud. From the
stereo pipeline on rendered pairs of P1 (surface distance with trimesh's closest-point query,
the initial wedge angles with medic.ExposureObjective), and from exact, noisy, holed and
rotated samples of a known surface."""

import numpy as np
import pytest
import trimesh

import medic
from medic.perception import StereoCamera, segment_tissue
from medic.reconstruction import HeightfieldFit, HeightfieldParams, fit_heightfield
from medic.world import endoscope

ANGLE = 45.0  # P1


@pytest.fixture(scope="module")
def phantom():
    return medic.mesh.groove_phantom(ANGLE)


@pytest.fixture(scope="module")
def band(phantom):
    """P1's target: the crease from y = 10 mm to y = 40 mm (also the painted band's axis)."""
    c = phantom.crease[0]
    return np.array([[c[0], 0.010, c[2]], [c[0], 0.040, c[2]]])


@pytest.fixture(scope="module")
def states(phantom):
    """Rest, and the phantom pushed 4 mm down and 2 mm towards the groove on its left block."""
    sim = medic.Simulator(phantom.mesh, phantom.fixed)
    sim.couple(medic.mesh.nearest_surface_face(phantom.mesh, [0.015, 0.025, 0.03]))
    x = sim.solve(phantom.mesh.vertices, sim.p0 + np.array([0.002, 0.0, -0.004]))
    assert sim.last_report.converged
    return {"rest": phantom.mesh.vertices, "deformed": x}


@pytest.fixture(scope="module")
def clouds(phantom, band, states):
    """The perception pipeline on one rendered 640 × 480 frame per state: tissue segmentation,
    SGBM, reprojection; with the target's world points in that state."""
    left = endoscope(phantom.crease.mean(axis=0))
    right = left.stereo_right(0.005)
    camera = StereoCamera.from_cameras(left, right)
    renderer = medic.StereoRenderer(marker=band, seed=1)
    target = medic.Dissection(phantom.mesh, phantom.mesh.vertices, *band)
    out = {}
    for name, x in states.items():
        frame = renderer.render(medic.RaycastScene(phantom.mesh, x), left, right)
        points = camera.point_cloud(frame.left, frame.right, segment_tissue(frame.left))
        out[name] = (points, target.points(x))
    return out


def top_faces(mesh, fixed):
    """Surface faces on the heightfield's top (from_heightfield puts the top layer last)."""
    top = mesh.n_vertices - len(fixed)
    return mesh.surface_faces[np.all(mesh.surface_faces >= top, axis=1)]


def sample_faces(vertices, faces, n, seed=0):
    """Area-weighted, seeded uniform samples (n, 3) on the triangles."""
    rng = np.random.default_rng(seed)
    tri = vertices[faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    k = rng.choice(len(tri), size=n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[k]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])


def rms_to(surface, points):
    _, distance, _ = trimesh.proximity.closest_point(surface, points)
    return float(np.sqrt(np.mean(distance**2))), float(distance.max())


def wedges(mesh, target):
    objective = medic.ExposureObjective(
        medic.Dissection(mesh, mesh.vertices, *target), mesh.vertices
    )
    assert objective.valid.all()
    return objective.initial_wedge_deg


def true_top_samples(phantom, x, n, seed=0):
    """Samples of the phantom's top surface (not its sides or bottom) at state x."""
    faces = phantom.mesh.surface_faces
    rest = phantom.mesh.vertices[faces]
    normal = np.cross(rest[:, 1] - rest[:, 0], rest[:, 2] - rest[:, 0])
    up = normal[:, 2] > 1e-3 * np.linalg.norm(normal, axis=1)
    return sample_faces(x, faces[up], n, seed)


# --- from the stereo pipeline ---------------------------------------------------------------


# What the README states of the stereo reconstruction (measured: surface RMS 0.16 / 0.25 mm,
# largest wedge error 0.88 / 2.01 degrees), asserted with margins of 0.1 mm and 0.5 degrees:
# the renders are seeded, so only a new OpenCV release moves them.
CLAIMED = {"rest": (0.16e-3, 0.9), "deformed": (0.25e-3, 2.0)}
RMS_MARGIN, WEDGE_MARGIN = 0.1e-3, 0.5


@pytest.mark.parametrize("state", ["rest", "deformed"])
def test_reconstruction_of_the_rendered_phantom(phantom, states, clouds, state):
    points, target = clouds[state]
    x = states[state]
    mesh, fixed = medic.reconstruct(points, target=target)
    truth = trimesh.Trimesh(x, phantom.mesh.surface_faces, process=False)
    rms, worst = rms_to(truth, sample_faces(mesh.vertices, top_faces(mesh, fixed), 8000))
    # The other way: the true top surface inside the reconstruction's footprint.
    recon = trimesh.Trimesh(mesh.vertices, mesh.surface_faces, process=False)
    samples = true_top_samples(phantom, x, 8000, seed=1)
    lo, hi = mesh.vertices[:, :2].min(axis=0), mesh.vertices[:, :2].max(axis=0)
    inside = np.all((samples[:, :2] > lo + 1e-4) & (samples[:, :2] < hi - 1e-4), axis=1)
    back, _ = rms_to(recon, samples[inside])
    measured = wedges(mesh, target)
    expected = medic.ExposureObjective(medic.Dissection(phantom.mesh, x, *target), x)
    error = measured - expected.initial_wedge_deg
    print(
        f"{state}: {mesh.n_vertices} vertices; surface RMS {rms * 1e3:.3f} mm (max "
        f"{worst * 1e3:.2f}), truth to model RMS {back * 1e3:.3f} mm; wedges "
        f"{measured.min():.1f}..{measured.max():.1f} deg (truth "
        f"{expected.initial_wedge_deg.min():.1f}..{expected.initial_wedge_deg.max():.1f}), "
        f"max |error| {np.abs(error).max():.2f} deg"
    )
    claimed_rms, claimed_wedge = CLAIMED[state]
    assert rms <= claimed_rms + RMS_MARGIN and back <= claimed_rms + RMS_MARGIN
    np.testing.assert_allclose(error, 0.0, atol=claimed_wedge + WEDGE_MARGIN)
    if state == "rest":
        np.testing.assert_allclose(measured, ANGLE, atol=claimed_wedge + WEDGE_MARGIN)
    # The bottom is on the table, fixed; the volume is the block's less the groove.
    assert np.all(mesh.vertices[fixed, 2] == 0.0) and len(fixed) == mesh.n_vertices // 7
    assert mesh.volume() == pytest.approx(phantom.mesh.volume(), rel=0.03)


def test_the_refined_grid_is_what_keeps_the_groove(clouds):
    """The same cloud on a uniform 5 mm grid (no target): the walls move by millimetres and
    the wedges are far off (DESIGN.md §5)."""
    points, target = clouds["rest"]
    refined = wedges(medic.reconstruct(points, target=target)[0], target)
    uniform_mesh, _ = medic.reconstruct(points)
    uniform = wedges(uniform_mesh, target)
    print(
        f"wedge error, refined grid {np.abs(refined - ANGLE).max():.2f} deg, uniform 5 mm "
        f"grid {np.abs(uniform - ANGLE).max():.2f} deg"
    )
    assert np.abs(uniform - ANGLE).max() > 5.0
    assert np.abs(uniform - ANGLE).max() > 3 * np.abs(refined - ANGLE).max()


def test_the_reconstructed_mesh_simulates(clouds):
    points, target = clouds["deformed"]
    mesh, fixed = medic.reconstruct(points, target=target)
    sim = medic.Simulator(mesh, fixed)
    sim.couple(medic.mesh.nearest_surface_face(mesh, [0.06, 0.025, 0.03]))
    x = sim.solve(mesh.vertices, sim.p0 + np.array([-0.001, 0.0, -0.002]))
    assert sim.last_report.converged
    assert len(medic.mesh.inverted_tets(mesh, x)) == 0


# --- from known samples -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def exact(phantom):
    """Dense noise-free samples of P1's top surface (about 20 per mm²)."""
    return true_top_samples(phantom, phantom.mesh.vertices, 80_000, seed=2)


def true_height(x):
    """P1's top (m) at x (m): 30 mm, the V from 33.79 to 46.21 mm down to 15 mm at 40 mm."""
    half = 0.015 * np.tan(np.radians(ANGLE / 2))
    return 0.03 - 0.015 * np.clip(1.0 - np.abs(x - 0.04) / half, 0.0, None)


def test_a_surface_the_grid_can_hold_is_recovered_exactly(band):
    """A tilted V with its crease on the target line: planar but for the kink on the target
    column, so a piecewise-linear surface on the refined grid holds it exactly."""
    rng = np.random.default_rng(5)
    xy = rng.uniform([0.0, 0.0], [0.08, 0.05], (60_000, 2))

    def surface(x, y):
        return 0.02 + 0.8 * np.abs(x - 0.04) + 0.1 * y

    cloud = np.column_stack([xy, surface(xy[:, 0], xy[:, 1])])
    # What is left is the binning: a bin's median height against its centroid (micrometres).
    fit = fit_heightfield(cloud, target=band)
    x, y = np.meshgrid(fit.xs + band[0, 0], fit.ys + band[0, 1])
    error = np.abs(fit.heights - surface(x, y)).max()
    print(f"tilted V: max height error {error:.2e} m")
    assert error < 2e-5
    assert fit.inlier_fraction == 1.0 and fit.rms_residual < 1e-4


def test_exact_phantom_samples(exact, band):
    fit = fit_heightfield(exact, target=band)
    x_world = fit.xs + band[0, 0]
    error = np.abs(fit.heights - true_height(x_world)[None, :]).max(axis=0)
    # Vertex columns on the crease and 1.5 mm apart across ±12 mm; rows on both target ends.
    assert fit.target_column is not None and fit.xs[fit.target_column] == 0.0
    near = np.abs(fit.xs) <= 0.012 + 1e-9
    np.testing.assert_allclose(np.diff(fit.xs[near]), 0.0015, atol=1e-12)
    for side in (fit.xs < -0.012, fit.xs > 0.012):
        assert np.diff(fit.xs[side]).max() <= 0.005 + 1e-12
    assert np.isclose(fit.ys, 0.0).any() and np.isclose(fit.ys, 0.03).any()
    # The groove edges (±6.21 mm) fall between columns: the fit cuts their corners by
    # 0.2 mm; the walls inside ±4.5 mm are within 0.1 mm.
    walls = np.abs(fit.xs) <= 0.0045 + 1e-9
    print(
        f"exact samples: max height error {error[walls].max() * 1e3:.3f} mm on the walls, "
        f"{error.max() * 1e3:.3f} mm at the groove edges"
    )
    assert error[walls].max() < 1e-4
    assert error.max() < 2.5e-4
    assert fit.inlier_fraction > 0.99
    mesh, fixed = medic.reconstruct(exact, target=band)
    np.testing.assert_allclose(wedges(mesh, band), ANGLE, atol=0.5)


def test_a_rotated_cloud_and_target_rotate_the_mesh(exact, band):
    """from_heightfield's grid is axis-aligned: for an oblique target the cloud is taken to a
    target-aligned frame and the mesh brought back, so rotating the inputs rotates the mesh."""
    angle = np.radians(30.0)
    rotation = np.array(
        [[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0, 0, 1.0]]
    )
    shift = np.array([0.013, -0.021, 0.0])
    mesh, fixed = medic.reconstruct(exact, target=band)
    turned, turned_fixed = medic.reconstruct(
        exact @ rotation.T + shift, target=band @ rotation.T + shift
    )
    np.testing.assert_array_equal(turned.tets, mesh.tets)
    np.testing.assert_array_equal(turned_fixed, fixed)
    np.testing.assert_allclose(turned.vertices, mesh.vertices @ rotation.T + shift, atol=1e-9)
    np.testing.assert_allclose(wedges(turned, band @ rotation.T + shift), ANGLE, atol=0.5)


def test_noise_outliers_and_a_hole(phantom, exact, band):
    rng = np.random.default_rng(4)
    noisy = exact + rng.normal(0.0, 0.0003, exact.shape)
    hole = np.linalg.norm(noisy[:, :2] - [0.02, 0.025], axis=1) < 0.006
    outliers = rng.uniform([0.0, 0.0, 0.0], [0.08, 0.05, 0.06], (2400, 3))  # 3 %
    cloud = np.concatenate([noisy[~hole], outliers])
    fit = fit_heightfield(cloud, target=band)
    mesh, fixed = medic.reconstruct(cloud, target=band)
    truth = trimesh.Trimesh(phantom.mesh.vertices, phantom.mesh.surface_faces, process=False)
    rms, _ = rms_to(truth, sample_faces(mesh.vertices, top_faces(mesh, fixed), 8000))
    world = fit.to_world(np.column_stack([fit.xs, np.zeros_like(fit.xs), 0 * fit.xs]))[:, 0]
    in_hole = np.abs(world - 0.02) < 0.004
    rows = np.abs(fit.ys + 0.01 - 0.025) < 0.004
    filled = fit.heights[np.ix_(rows, in_hole)]
    print(
        f"noise 0.3 mm, 3 % outliers, 6 mm hole: surface RMS {rms * 1e3:.3f} mm, inliers "
        f"{fit.inlier_fraction:.3f}, hole heights {filled.min() * 1e3:.2f}.."
        f"{filled.max() * 1e3:.2f} mm"
    )
    assert rms < 0.0003
    assert fit.inlier_fraction > 0.95
    np.testing.assert_allclose(filled, 0.03, atol=3e-4)
    np.testing.assert_allclose(wedges(mesh, band), ANGLE, atol=2.0)


def test_table_height_layers_and_frames(exact):
    mesh, fixed = medic.reconstruct(exact)
    raised, raised_fixed = medic.reconstruct(exact + [0.0, 0.0, 0.1], table_z=0.1)
    np.testing.assert_allclose(raised.vertices, mesh.vertices + [0.0, 0.0, 0.1], atol=1e-12)
    np.testing.assert_array_equal(raised_fixed, fixed)
    np.testing.assert_allclose(raised.vertices[raised_fixed, 2], 0.1)
    # Default layers: median height / cell = 30 mm / 5 mm; uniform 5 mm grid without target.
    fit = fit_heightfield(exact)
    assert mesh.n_vertices == 7 * len(fit.xs) * len(fit.ys) == 7 * len(fixed)
    assert np.diff(fit.xs).max() <= 0.0055 and fit.target_column is None
    thin, thin_fixed = medic.reconstruct(exact, layers=2, cell=0.004)
    assert thin.n_vertices == 3 * len(thin_fixed)
    # layer_cell sets the default instead: 30 mm / 7.5 mm = 4 layers, 5 vertex levels.
    coarse, coarse_fixed = medic.reconstruct(exact, layer_cell=0.0075)
    assert coarse.n_vertices == 5 * len(coarse_fixed) == 5 * len(fixed)
    # Points below the table are not tissue.
    below = np.concatenate([exact, exact[:500] * [1.0, 1.0, -1.0]])
    np.testing.assert_allclose(medic.reconstruct(below)[0].vertices, mesh.vertices, atol=2e-6)
    smooth = HeightfieldParams(bending=0.0)
    assert medic.reconstruct(exact, params=smooth)[0].n_vertices == mesh.n_vertices


def test_median_height_is_over_the_area_not_the_vertices():
    # Five columns 1 mm apart 10 mm high (dual cells spanning x = 0–7 mm), three 10 mm apart
    # 30 mm high (7–30 mm): the vertices' median is 10 mm, the area's 30 mm.
    xs = np.array([0.0, 0.001, 0.002, 0.003, 0.004, 0.01, 0.02, 0.03])
    ys = np.array([0.0, 0.01])
    heights = np.tile(np.where(xs <= 0.004, 0.01, 0.03), (2, 1))
    fit = HeightfieldFit(xs, ys, heights, np.eye(4), None, 0.0, 0, 1.0)
    assert np.median(fit.heights) == 0.01
    assert fit.median_height() == 0.03


def test_bad_input(exact, band):
    for cloud in (np.zeros((0, 3)), np.full((100, 3), np.nan)):
        with pytest.raises(medic.PerceptionError, match="empty"):
            medic.reconstruct(cloud)
    with pytest.raises(medic.PerceptionError, match="above the table"):
        medic.reconstruct(exact * [1.0, 1.0, -1.0])
    with pytest.raises(medic.PerceptionError, match="shape"):
        medic.reconstruct(exact[:, :2])
    with pytest.raises(medic.PerceptionError, match="too small"):
        medic.reconstruct(exact[:50] * [0.01, 0.01, 1.0])
    with pytest.raises(medic.GeometryError, match="horizontal"):
        medic.reconstruct(exact, target=[[0.04, 0.02, 0.01], [0.04, 0.02, 0.03]])
    with pytest.raises(medic.GeometryError, match="target"):
        medic.reconstruct(exact, target=band[0])
    with pytest.raises(medic.ParameterError, match="cell"):
        medic.reconstruct(exact, cell=0.0)
    with pytest.raises(medic.ParameterError, match="layers"):
        medic.reconstruct(exact, layers=0)
    for layer_cell in (0.0, -0.005, np.nan):
        with pytest.raises(medic.ParameterError, match="layer_cell"):
            medic.reconstruct(exact, layer_cell=layer_cell)
    with pytest.raises(medic.ParameterError, match="exceeds"):
        medic.reconstruct(exact, cell=0.0005)
    with pytest.raises(medic.ParameterError, match="bending"):
        HeightfieldParams(bending=-1.0)
    with pytest.raises(medic.ParameterError, match="table_z"):
        medic.reconstruct(exact, table_z=np.inf)
