"""Property tests of the Python boundary: arrays passed to the core either work or raise an
exception of the medic tree — never a crash, a panic, a foreign exception type, or NaN in a
result.

Each property draws from three kinds of input (about half of the cases valid) and counts,
with `hypothesis.event`, which branch every case took:
- *valid*: the right shapes and dtypes with finite values, which must run through to finite
  results;
- *corrupted*: a valid input with one entry replaced by a special value of its dtype (NaN, ±inf,
  the dtype's extremes, a subnormal where the dtype keeps them);
- *arbitrary*: any shape, dtype and values.
The last two must either raise a medic error or return finite results. Each test asserts that
both the valid branch and the error branch were taken often enough to mean something.
"""

from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import medic
from medic.mesh import bottom_vertices, box

_P1 = Path(__file__).parents[1] / "scenes" / "p1.toml"
EXAMPLES = 150
SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
# Each branch must be taken by at least this many of the EXAMPLES cases (about half are drawn
# valid).
MIN_CASES = 10

VALID = "valid input: finite result"
ERROR = "bad input: medic error"
ACCEPTED = "bad input: accepted, finite result"

DTYPES = [np.float64, np.float32, np.int64, np.int32, np.uint8, np.bool_, np.complex128, np.str_]


def special_values(dtype) -> list[float]:
    """Values at the edges of a float dtype: signed zeros, ±1, the largest and the smallest
    normal magnitudes, the smallest subnormal where the dtype keeps it, NaN and ±inf."""
    info = np.finfo(dtype)
    values = [0.0, -0.0, 1.0, -1.0, float(info.max), -float(info.max), float(info.tiny)]
    subnormal = float(info.smallest_subnormal)
    if np.asarray(subnormal, dtype=dtype) != 0:
        values.append(subnormal)
    return values + [np.nan, np.inf, -np.inf]


def elements(dtype) -> st.SearchStrategy:
    """Element values representable in ``dtype``."""
    kind = np.dtype(dtype).kind
    if kind == "f":
        width = 8 * np.dtype(dtype).itemsize
        return st.one_of(st.sampled_from(special_values(dtype)), st.floats(-1.0, 1.0, width=width))
    if kind == "c":
        return st.complex_numbers(max_magnitude=1.0, allow_nan=False, width=128)
    if kind == "U":
        return st.text(alphabet="abc1.", max_size=2)
    if kind == "b":
        return st.booleans()
    return st.integers(0, 5)


def arrays(max_dims: int = 3, max_side: int = 6) -> st.SearchStrategy:
    """Arrays of any of DTYPES, 0–max_dims dimensions, values including NaN/inf and extremes."""

    def build(dtype):
        shape = hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=max_side)
        return hnp.arrays(dtype, shape, elements=elements(dtype))

    return st.sampled_from(DTYPES).flatmap(build)


def near(base: np.ndarray, spread: float) -> st.SearchStrategy:
    """``base`` plus independent offsets within ±spread, as float64 or float32."""
    offsets = hnp.arrays(np.float64, base.shape, elements=st.floats(-spread, spread))
    dtypes = st.sampled_from([np.float64, np.float32])
    return st.tuples(offsets, dtypes).map(lambda drawn: (base + drawn[0]).astype(drawn[1]))


def corrupted(valid: st.SearchStrategy) -> st.SearchStrategy:
    """A valid float array with one entry replaced by a special value of its dtype."""

    def corrupt(array: np.ndarray) -> st.SearchStrategy:
        index = st.integers(0, array.size - 1)
        value = st.sampled_from(special_values(array.dtype))
        return st.tuples(index, value).map(lambda drawn: _replaced(array, *drawn))

    return valid.flatmap(corrupt)


def _replaced(array: np.ndarray, index: int, value: float) -> np.ndarray:
    out = array.copy()
    out.flat[index] = value
    return out


def tagged(valid: st.SearchStrategy, *bad: st.SearchStrategy) -> st.SearchStrategy:
    """(is_valid, input) pairs: about half from ``valid``, the rest from ``bad``."""
    return st.booleans().flatmap(
        lambda is_valid: (valid if is_valid else st.one_of(*bad)).map(
            lambda value: (is_valid, value)
        )
    )


def assert_finite(result) -> None:
    values = result if isinstance(result, tuple) else (result,)
    for value in values:
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert np.all(np.isfinite(value)), "non-finite values returned without an error"
        if isinstance(value, float):
            assert np.isfinite(value), "a non-finite value returned without an error"


def branch(
    is_valid: bool, call: Callable[[], object], counts: Counter, raises=medic.MedicError
) -> tuple[object, Exception | None]:
    """Runs ``call`` on a valid input (it must succeed with finite results) or on a bad one
    (it must raise ``raises`` or succeed with finite results); records the branch taken and
    returns (result, error)."""
    result, error = None, None
    if is_valid:
        result = call()
        taken = VALID
    else:
        try:
            result = call()
        except raises as raised:
            error, taken = raised, ERROR
        else:
            taken = ACCEPTED
    assert_finite(result)
    event(taken)
    counts[taken] += 1
    return result, error


def assert_both_branches(counts: Counter, name: str, calls_per_case: int = 1) -> None:
    """Both the valid and the error branch were taken by at least MIN_CASES cases."""
    print(f"{name}: {dict(counts)} of {sum(counts.values())} calls")
    assert counts[VALID] >= MIN_CASES * calls_per_case, counts
    assert counts[ERROR] >= MIN_CASES * calls_per_case, counts


# --- TetMesh ------------------------------------------------------------------------------

_BOX = box((0.02, 0.02, 0.01), cell=0.005)


@pytest.mark.filterwarnings("ignore::medic.MeshWarning")  # corrupted vertices invert tets
def test_tet_mesh_accepts_or_raises_mesh_error():
    counts: Counter = Counter()
    tets = st.sampled_from([np.int64, np.int32, np.uint32]).map(_BOX.tets.astype)
    valid = st.tuples(near(_BOX.vertices, 2e-4), tets)
    bad = st.tuples(arrays(), arrays())
    broken = st.tuples(corrupted(near(_BOX.vertices, 2e-4)), tets)

    @SETTINGS
    @given(case=tagged(valid, bad, broken))
    def prop(case):
        is_valid, (vertices, tets) = case

        def construct():
            return medic.TetMesh(vertices, tets).volume()

        volume, _ = branch(is_valid, construct, counts, medic.MeshError)
        assert volume is None or volume > 0

    prop()
    assert_both_branches(counts, "TetMesh")


# --- Simulator ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def simulator():
    sim = medic.Simulator(_BOX, bottom_vertices(_BOX))
    sim.couple(int(np.argmax(_BOX.vertices[_BOX.surface_faces].mean(axis=1)[:, 2])))
    return sim


def test_simulator_calls_accept_or_raise(simulator):
    counts: Counter = Counter()
    x, p = near(_BOX.vertices, 2e-4), near(simulator.p0, 1e-3)
    valid = st.tuples(x, p)
    bad = st.tuples(arrays(max_dims=2, max_side=80), arrays(max_dims=1, max_side=4))
    calls = (simulator.solve, simulator.energy, simulator.gradient, simulator.jacobian)

    @SETTINGS
    @given(case=tagged(valid, bad, st.tuples(corrupted(x), p), st.tuples(x, corrupted(p))))
    def prop(case):
        is_valid, (x, p) = case
        for call in calls:
            branch(is_valid, lambda call=call: call(x, p), counts)

    prop()
    assert_both_branches(counts, "Simulator", calls_per_case=len(calls))


# --- Camera -------------------------------------------------------------------------------


def _rotation(quaternion: np.ndarray) -> np.ndarray:
    w, x, y, z = quaternion / np.linalg.norm(quaternion)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _pose(quaternion: np.ndarray, translation: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = _rotation(quaternion), translation
    return pose


def _intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def test_camera_accepts_or_raises():
    counts: Counter = Counter()
    quaternions = hnp.arrays(np.float64, 4, elements=st.floats(-1.0, 1.0)).filter(
        lambda q: np.linalg.norm(q) > 0.1
    )
    translations = hnp.arrays(np.float64, 3, elements=st.floats(-1.0, 1.0))
    poses = st.builds(_pose, quaternions, translations)
    focal, centre = st.floats(50.0, 2000.0), st.floats(0.0, 50.0)
    intrinsics = st.builds(_intrinsics, focal, focal, centre, centre)
    sizes = st.tuples(st.integers(1, 50), st.integers(1, 50))
    valid = st.tuples(intrinsics, poses, sizes)
    bad = st.tuples(
        arrays(max_dims=2, max_side=4),
        arrays(max_dims=2, max_side=5),
        st.tuples(st.integers(0, 50), st.integers(0, 50)),
    )
    broken = st.tuples(corrupted(intrinsics), corrupted(poses), sizes)

    def construct_and_project(K, width, height, pose):
        camera = medic.Camera(K, width, height, pose)
        return camera.project(camera.centre + camera.world_from_camera[:3, 2])

    @SETTINGS
    @given(case=tagged(valid, bad, broken))
    def prop(case):
        is_valid, (K, pose, (width, height)) = case
        branch(is_valid, lambda: construct_and_project(K, width, height, pose), counts)

    prop()
    assert_both_branches(counts, "Camera")


@pytest.mark.parametrize("bad", [np.eye(3) * 1j, np.eye(3, dtype=bool), np.full((3, 3), "a")])
def test_camera_rejects_non_real_intrinsics(bad):
    with pytest.raises(medic.GeometryError, match="K must hold real numbers"):
        medic.Camera(bad, 640, 480, np.eye(4))


# --- PointCloudObservation ----------------------------------------------------------------


def test_point_cloud_observation_accepts_or_raises(simulator):
    counts: Counter = Counter()
    faces = _BOX.surface_faces
    top = _BOX.vertices[faces].mean(axis=1)[:, 2] > 0.01 - 1e-9
    cloud = _BOX.vertices[faces[top]].mean(axis=1) + [0.0, 0.0, 5e-4]
    masks = hnp.arrays(np.bool_, len(faces), elements=st.booleans()).map(lambda m: m | top)
    valid = st.tuples(near(cloud, 1e-3), masks)
    bad = st.tuples(arrays(max_dims=2, max_side=40), arrays(max_dims=1, max_side=200))

    def observe_and_solve(points, visible):
        observation = medic.PointCloudObservation(points, visible)
        return simulator.solve(_BOX.vertices, simulator.p0, observation=observation)

    @SETTINGS
    @given(case=tagged(valid, bad, st.tuples(corrupted(near(cloud, 1e-3)), masks)))
    def prop(case):
        is_valid, (points, visible) = case
        branch(is_valid, lambda: observe_and_solve(points, visible), counts)

    prop()
    assert_both_branches(counts, "PointCloudObservation")


# --- scene files --------------------------------------------------------------------------

TOML_VALUES = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-3, 100),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=6),
    ),
    lambda inner: st.lists(inner, max_size=5),
    max_leaves=12,
)


def scene_tables():
    """Scene mappings near the valid ones: P1's keys with random values, dropped and extra
    keys, and unknown sections."""
    base = medic.scene.load_scene(_P1).to_dict()
    keys = [(section, key) for section, table in base.items() for key in table]
    return st.tuples(
        st.dictionaries(st.sampled_from(keys), TOML_VALUES, max_size=4),
        st.lists(st.sampled_from(keys), max_size=3),
        st.dictionaries(
            st.sampled_from(["params", "extra", "world"]),
            st.dictionaries(st.text(max_size=4), TOML_VALUES, max_size=2),
            max_size=2,
        ),
    ).map(lambda parts: _mutate(base, *parts))


def _mutate(base, replaced, dropped, extra):
    data = {section: dict(table) for section, table in base.items()}
    for (section, key), value in replaced.items():
        data[section][key] = value
    for section, key in dropped:
        data[section].pop(key, None)
    for section, table in extra.items():
        data.setdefault(section, {}).update(table)
    return data


def valid_scenes():
    """The P-scenes with overrides drawn inside their keys' valid ranges."""
    scenes = st.sampled_from([f"p{k}" for k in (1, 2, 3)]).map(
        lambda name: medic.scene.load_scene(_P1.with_name(f"{name}.toml"))
    )
    overrides = st.fixed_dictionaries(
        {},
        optional={
            "phantom.angle_deg": st.floats(30.0, 85.0),
            "material.distance_modulus": st.floats(1e3, 1e5),
            "world.mu": st.floats(0.1, 1.5),
            "params.steps": st.integers(1, 80),
            "params.max_step": st.floats(1e-4, 2e-3),
        },
    )
    return st.tuples(scenes, overrides).map(lambda drawn: drawn[0].with_overrides(drawn[1]))


def test_scene_builder_accepts_or_raises_scene_error():
    counts: Counter = Counter()
    from_dict = medic.scene.Scene.from_dict

    @SETTINGS
    @given(case=tagged(valid_scenes().map(lambda scene: scene.to_dict()), scene_tables()))
    def prop(case):
        is_valid, data = case
        scene, error = branch(is_valid, lambda: from_dict(data), counts, medic.SceneError)
        if error is not None:
            assert "[" in str(error)  # names the section and key
        if scene is not None:
            assert from_dict(scene.to_dict()) == scene

    prop()
    assert_both_branches(counts, "Scene")
