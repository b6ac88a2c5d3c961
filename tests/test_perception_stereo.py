"""medic.perception.StereoCamera (DESIGN.md §5): SGBM on a real rectified pair with ground truth
(Middlebury 2014 "motorcycle", shipped by scikit-image), and point clouds of rendered stereo
pairs of a deformed phantom, measured against the true surface with trimesh's closest-point
query (an independent reference)."""

import cv2
import numpy as np
import pytest
import trimesh
from skimage import data

import medic
from medic.perception import SGBMMatcher, SGBMParams, StereoCamera, segment_tissue
from medic.world import endoscope

BASELINE = 0.005
# The stereo clouds' distances to the true surface are asserted as the figure measured and
# quoted in the README plus this margin (m): the renders are seeded, so what moves them is a
# new OpenCV release (`make test-latest`), not chance.
MARGIN = 0.1e-3


def marker_band(phantom):
    c = phantom.crease[0]
    return np.array([[c[0], 0.010, c[2]], [c[0], 0.040, c[2]]])


@pytest.fixture(scope="module")
def phantom():
    return medic.mesh.groove_phantom(45.0)


@pytest.fixture(scope="module")
def deformed(phantom):
    """The P1 phantom pushed 4 mm down and 2 mm towards the groove on its left block."""
    sim = medic.Simulator(phantom.mesh, phantom.fixed)
    sim.couple(medic.mesh.nearest_surface_face(phantom.mesh, [0.015, 0.025, 0.03]))
    x = sim.solve(phantom.mesh.vertices, sim.p0 + np.array([0.002, 0.0, -0.004]))
    assert sim.last_report.converged
    return x


@pytest.fixture(scope="module")
def truth(phantom, deformed):
    return trimesh.Trimesh(deformed, phantom.mesh.surface_faces, process=False)


def render(phantom, x, left, right, seed=1):
    scene = medic.RaycastScene(phantom.mesh, x)
    renderer = medic.StereoRenderer(marker=marker_band(phantom), seed=seed)
    return renderer.render(scene, left, right)


@pytest.fixture(scope="module")
def default_view(phantom, deformed):
    """The default scene at 640 × 480: cameras, rendered frame, and the stereo camera."""
    left = endoscope(phantom.crease.mean(axis=0))
    right = left.stereo_right(BASELINE)
    frame = render(phantom, deformed, left, right)
    return left, right, frame, StereoCamera.from_cameras(left, right)


def surface_distances(truth, points, n=8000, seed=0):
    """Distances (m) from a seeded random subsample of ``points`` to the true surface."""
    rng = np.random.default_rng(seed)
    sample = points[rng.choice(len(points), size=min(n, len(points)), replace=False)]
    _, distance, _ = trimesh.proximity.closest_point(truth, sample)
    return distance


# --- a real pair with ground truth --------------------------------------------------------

# Middlebury 2014 "motorcycle", quarter size, as scikit-image ships it: focal length and
# principal points (px), baseline (m); the right principal point is cx + doffs.
MOTO_F, MOTO_CX, MOTO_CY, MOTO_DOFFS, MOTO_BASELINE = 994.978, 311.193, 254.877, 31.086, 0.193001


def motorcycle_camera(**kwargs):
    K1 = np.array([[MOTO_F, 0.0, MOTO_CX], [0.0, MOTO_F, MOTO_CY], [0.0, 0.0, 1.0]])
    K2 = K1.copy()
    K2[0, 2] += MOTO_DOFFS
    # The scene lies 2.1–5.0 m from the camera; a prior range of 1.5–10 m.
    return StereoCamera(
        K1,
        None,
        K2,
        None,
        np.eye(3),
        [-MOTO_BASELINE, 0.0, 0.0],
        (741, 500),
        np.eye(4),
        depth_range=(1.5, 10.0),
        **kwargs,
    )


def disparity_scores(estimate, truth):
    """(coverage, share of the covered pixels off by more than 2 px) over the pixels with
    ground truth."""
    valid = np.isfinite(truth)
    covered = valid & np.isfinite(estimate)
    bad = np.abs(estimate[covered] - truth[covered]) > 2.0
    return covered.sum() / valid.sum(), bad.mean()


def test_sgbm_on_the_middlebury_motorcycle_through_the_rectification():
    left, right, disparity = data.stereo_motorcycle()
    camera = motorcycle_camera()
    assert isinstance(camera.matcher, SGBMMatcher)
    estimate = camera.disparity(left, right)
    assert estimate.dtype == np.float32 and estimate.shape == disparity.shape
    # The rectification shifts both images to a common principal point (zero disparity at
    # infinity): its disparity is the benchmark's plus doffs, at the rectified left pixel.
    mx, my = camera._maps[0]
    truth = np.where(np.isfinite(disparity), disparity + MOTO_DOFFS, np.nan).astype(np.float32)
    truth = cv2.remap(truth, mx, my, cv2.INTER_NEAREST, borderValue=np.nan)
    coverage, bad = disparity_scores(estimate, truth)
    print(f"motorcycle via StereoCamera: coverage {coverage:.3f}, bad (> 2 px) {bad:.3f}")
    # The README's figures (91 %, 6.9 %), within a point.
    assert coverage >= 0.91 - 0.01
    assert bad <= 0.069 + 0.01
    # The search range came from the calibration and depth_range: f·B / (10 m, 1.5 m).
    assert camera.matcher.min_disparity == int(np.floor(MOTO_F * MOTO_BASELINE / 10.0))
    assert camera.matcher.max_disparity >= MOTO_F * MOTO_BASELINE / 1.5


def test_sgbm_on_the_middlebury_motorcycle_as_shipped():
    left, right, disparity = data.stereo_motorcycle()
    matcher = SGBMMatcher(0.0, 80.0, (741, 500))
    coverage, bad = disparity_scores(matcher(left, right), disparity)
    print(f"motorcycle, SGBM on the shipped pair: coverage {coverage:.3f}, bad {bad:.3f}")
    assert coverage >= 0.926 - 0.01  # measured 92.6 % and 5.9 %, within a point
    assert bad <= 0.059 + 0.01
    # Without the left padding OpenCV leaves the first 80 columns unmatched.
    unpadded = SGBMMatcher(0.0, 80.0, (741, 500), SGBMParams(pad=False))(left, right)
    assert np.isnan(unpadded[:, :70]).all()
    assert disparity_scores(unpadded, disparity)[0] < coverage - 0.08  # 0.82 against 0.93


# --- rendered pairs -------------------------------------------------------------------------


def test_search_range_and_parameters_follow_the_calibration(default_view):
    left, right, _, camera = default_view
    assert camera.size == (640, 480) and camera.baseline == pytest.approx(BASELINE)
    assert camera.focal_baseline == pytest.approx(560.0 * BASELINE)
    matcher = camera.matcher
    # depth_range (0.03, 0.30) m: 2.8 px·m / 0.30 m = 9.3 px to 2.8 / 0.03 = 93.3 px.
    assert matcher.min_disparity == 9 and matcher.num_disparities == 96
    assert matcher.block_size == 5 and matcher.speckle_window == 100
    big = StereoCamera.from_cameras(
        endoscope([0.04, 0.025, 0.015], width=1280, height=1024),
        endoscope([0.04, 0.025, 0.015], width=1280, height=1024).stereo_right(BASELINE),
    )
    assert big.matcher.block_size == 11 and big.matcher.speckle_window == 400
    assert big.matcher.num_disparities % 16 == 0 and big.matcher.max_disparity >= 186.6
    np.testing.assert_allclose(camera.world_from_left, left.world_from_camera)
    np.testing.assert_allclose(camera.rectified_K, left.K, atol=1e-9)


def test_point_cloud_of_the_default_scene_lies_on_the_true_surface(default_view, truth):
    _, _, frame, camera = default_view
    mask = segment_tissue(frame.left)
    points = camera.point_cloud(frame.left, frame.right, mask)
    assert points.ndim == 2 and points.shape[1] == 3
    coverage = len(points) / mask.sum()
    distance = surface_distances(truth, points)
    median, p90 = np.median(distance), np.percentile(distance, 90)
    print(
        f"640x480 at 10 cm: {len(points)} points, coverage {coverage:.3f}, median distance "
        f"{median * 1e3:.3f} mm, 90th percentile {p90 * 1e3:.3f} mm"
    )
    assert coverage >= 0.95
    assert median <= 0.30e-3 + MARGIN
    assert p90 <= 0.63e-3 + MARGIN


@pytest.mark.parametrize(("distance", "claimed"), [(0.08, 0.17e-3), (0.12, 0.41e-3)])
def test_point_cloud_at_8_and_12_cm(phantom, deformed, truth, distance, claimed):
    left = endoscope(phantom.crease.mean(axis=0), distance=distance)
    right = left.stereo_right(BASELINE)
    frame = render(phantom, deformed, left, right, seed=2)
    camera = StereoCamera.from_cameras(left, right)
    points = camera.point_cloud(frame.left, frame.right, segment_tissue(frame.left))
    median = np.median(surface_distances(truth, points))
    print(f"640x480 at {distance * 100:.0f} cm: median distance {median * 1e3:.3f} mm")
    assert median <= claimed + MARGIN


def test_point_cloud_at_1280x1024(phantom, deformed, truth):
    left = endoscope(phantom.crease.mean(axis=0), width=1280, height=1024)
    right = left.stereo_right(BASELINE)
    frame = render(phantom, deformed, left, right)
    camera = StereoCamera.from_cameras(left, right)
    points = camera.point_cloud(frame.left, frame.right, segment_tissue(frame.left))
    median = np.median(surface_distances(truth, points))
    print(f"1280x1024 at 10 cm: {len(points)} points, median distance {median * 1e3:.3f} mm")
    assert len(points) > 500_000
    assert median <= 0.17e-3 + MARGIN


def test_converging_rig_with_different_intrinsics(phantom, deformed, truth):
    """A toe-in right camera 0.4 mm off the left's x axis, with its own focal length: both
    images need a real rectification before matching, and the cloud comes back through
    world_from_left."""
    target = phantom.crease.mean(axis=0)
    left = endoscope(target)
    axes = left.world_from_camera[:3, :3]
    eye = left.centre + BASELINE * axes[:, 0] + 0.0004 * axes[:, 1]
    K2 = left.K.copy()
    K2[0, 0] = K2[1, 1] = 575.0
    right = medic.Camera.look_at(eye, target, [0.0, 1.0, 0.0], K2, 640, 480)
    frame = render(phantom, deformed, left, right)
    camera = StereoCamera.from_cameras(left, right)
    for rotation in (camera.R1, camera.R2):
        assert np.degrees(np.arccos((np.trace(rotation) - 1) / 2)) > 1.0
    tissue = segment_tissue(frame.left)
    points = camera.point_cloud(frame.left, frame.right, tissue)
    median = np.median(surface_distances(truth, points))
    print(f"converging rig: median distance {median * 1e3:.3f} mm")
    assert median <= 0.28e-3 + MARGIN
    # The mask is in the original left image: only its left half gives points there.
    half = tissue.copy()
    half[:, 320:] = False
    columns = left.project(camera.point_cloud(frame.left, frame.right, half))[:, 0]
    assert columns.max() <= 320.5 and len(columns) > 0.9 * half.sum()


def test_a_matcher_callable_with_the_true_disparity_reproduces_the_surface(default_view, truth):
    left, _, frame, camera = default_view
    # The parallel §7 rig rectifies to itself: the true disparity is f·B / depth.
    np.testing.assert_allclose(camera.R1, np.eye(3), atol=1e-12)
    exact = np.where(np.isfinite(frame.depth), camera.focal_baseline / frame.depth, np.nan)
    seen = []

    def oracle(rect_left, rect_right):
        seen.append((rect_left.shape, rect_left.dtype))
        return exact.astype(np.float32)

    oracle_camera = StereoCamera.from_cameras(left, left.stereo_right(BASELINE), matcher=oracle)
    disparity = oracle_camera.disparity(frame.left, frame.right)
    assert seen == [((480, 640, 3), np.uint8)]
    assert np.array_equal(np.isnan(disparity), ~np.isfinite(frame.depth))
    points = oracle_camera.point_cloud(frame.left, frame.right)
    assert len(points) == np.isfinite(frame.depth).sum()
    distance = surface_distances(truth, points)
    print(f"oracle disparity: max distance {distance.max():.2e} m")
    assert distance.max() < 1e-5
    # Disparities outside those of depth_range are invalid, whoever computed them.
    near = StereoCamera.from_cameras(
        left, left.stereo_right(BASELINE), matcher=oracle, depth_range=(0.03, 0.09)
    )
    clipped = near.disparity(frame.left, frame.right)
    assert np.isnan(clipped[frame.depth > 0.0901]).all()
    assert np.isfinite(clipped[frame.depth < 0.0899]).all()


def test_rectify_mask_follows_the_distortion_model():
    K = np.array([[500.0, 0.0, 322.0], [0.0, 505.0, 238.0], [0.0, 0.0, 1.0]])
    D = np.array([-0.25, 0.08, 0.001, -0.0005, 0.0])
    R = cv2.Rodrigues(np.array([0.01, -0.03, 0.005]))[0]
    camera = StereoCamera(K, D, K, D, R, [-0.005, 0.0002, 0.0001], (640, 480), np.eye(4))
    for pixel in ([150.0, 100.0], [500.0, 400.0], [320.0, 240.0]):
        mask = np.zeros((480, 640), dtype=bool)
        mask[int(pixel[1]), int(pixel[0])] = True
        rows, cols = np.nonzero(camera.rectify_mask(mask))
        expected = cv2.undistortPoints(np.array([[pixel]]), K, D, R=camera.R1, P=camera.P1).reshape(
            2
        )
        assert len(rows) >= 1
        assert np.abs(cols - expected[0]).max() <= 1.5
        assert np.abs(rows - expected[1]).max() <= 1.5


# --- errors -----------------------------------------------------------------------------------


def test_bad_images_and_masks_raise_perception_errors(default_view):
    _, _, frame, camera = default_view
    with pytest.raises(medic.PerceptionError, match="differ in size"):
        camera.disparity(frame.left, frame.right[:-1])
    with pytest.raises(medic.PerceptionError, match="calibration"):
        camera.disparity(frame.left[:-2], frame.right[:-2])
    with pytest.raises(medic.PerceptionError, match="uint8"):
        camera.disparity(frame.left.astype(np.float32), frame.right.astype(np.float32))
    with pytest.raises(medic.PerceptionError, match="no pixel"):
        camera.point_cloud(frame.left, frame.right, np.zeros((480, 640), dtype=bool))
    with pytest.raises(medic.PerceptionError, match="mask must have shape"):
        camera.point_cloud(frame.left, frame.right, np.ones((10, 10), dtype=bool))
    with pytest.raises(medic.PerceptionError, match="empty"):
        camera.points_from_disparity(np.full((480, 640), np.nan, dtype=np.float32))
    nan_camera = StereoCamera.from_cameras(
        *default_view[:2], matcher=lambda a, b: np.full(a.shape[:2], np.nan)
    )
    with pytest.raises(medic.PerceptionError, match="empty"):
        nan_camera.point_cloud(frame.left, frame.right)
    wrong = StereoCamera.from_cameras(*default_view[:2], matcher=lambda a, b: np.zeros((4, 4)))
    with pytest.raises(medic.PerceptionError, match="matcher returned shape"):
        wrong.disparity(frame.left, frame.right)
    assert not issubclass(medic.PerceptionError, ValueError)


def test_bad_calibrations_raise_value_errors():
    K = np.array([[560.0, 0.0, 319.5], [0.0, 560.0, 239.5], [0.0, 0.0, 1.0]])
    T = [-0.005, 0.0, 0.0]
    good = dict(K1=K, D1=None, K2=K, D2=None, R=np.eye(3), T=T, size=(640, 480))
    pose = np.eye(4)

    def build(**changes):
        args = {**good, **changes}
        return StereoCamera(
            args["K1"],
            args["D1"],
            args["K2"],
            args["D2"],
            args["R"],
            args["T"],
            args["size"],
            args.get("world_from_left", pose),
            **args.get("kwargs", {}),
        )

    assert build().size == (640, 480)
    bad_k = K.copy()
    bad_k[0, 0] = np.nan
    for changes, error, match in [
        (dict(K1=bad_k), medic.GeometryError, "non-finite"),
        (dict(K2=K[:2]), medic.GeometryError, "3x3"),
        (dict(K1=-K), medic.GeometryError, "focal"),
        (dict(D1=np.zeros(3)), medic.GeometryError, "coefficients"),
        (dict(R=np.diag([1.0, 1.0, -1.0])), medic.GeometryError, "rotation"),
        (dict(R=2 * np.eye(3)), medic.GeometryError, "rotation"),
        (dict(T=[0.0, 0.0, 0.0]), medic.GeometryError, "baseline"),
        (dict(T=[0.0, -0.005, 0.0]), medic.GeometryError, "vertical"),
        (dict(world_from_left=np.diag([1.0, 1.0, 2.0, 1.0])), medic.GeometryError, "rotation"),
        (dict(world_from_left=np.eye(3)), medic.GeometryError, "4x4"),
        (dict(size=(640.5, 480)), medic.ParameterError, "integers"),
        (dict(size=(0, 480)), medic.ParameterError, "at least"),
        (dict(kwargs=dict(depth_range=(0.3, 0.03))), medic.ParameterError, "near < far"),
        (dict(kwargs=dict(depth_range=(0.0001, 0.3))), medic.ParameterError, "do not fit"),
    ]:
        with pytest.raises(error, match=match):
            build(**changes)
        assert issubclass(error, ValueError)
    with pytest.raises(medic.ParameterError, match="odd"):
        SGBMParams(block_size=4)
    with pytest.raises(medic.ParameterError, match="mode"):
        SGBMParams(mode="fast")
    # A Rodrigues vector is a rotation too.
    rotated = build(R=[0.0, 0.02, 0.0])
    assert rotated.R1.shape == (3, 3)
