"""Property tests of the Python boundary (issue 12's hypothesis part): arrays of random shapes,
dtypes and values passed to the core either work or raise an exception of the medic tree —
never a crash, a panic, a foreign exception type, or NaN in a result."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import medic
from medic.mesh import bottom_vertices, box

_P1 = Path(__file__).parents[1] / "scenes" / "p1.toml"
SETTINGS = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

DTYPES = st.sampled_from(
    [np.float64, np.float32, np.int64, np.int32, np.uint8, np.bool_, np.complex128, np.str_]
)
SPECIAL = st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e-300, 1e300, np.nan, np.inf, -np.inf])


def arrays(max_dims: int = 3, max_side: int = 6):
    """Arrays of any of DTYPES, 0–max_dims dimensions, values including NaN/inf and extremes."""

    def build(dtype):
        shape = hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=max_side)
        if np.dtype(dtype).kind == "f":
            elements = st.one_of(SPECIAL, st.floats(-1.0, 1.0, width=32))
        elif np.dtype(dtype).kind == "c":
            elements = st.complex_numbers(max_magnitude=1.0, allow_nan=False, width=128)
        elif np.dtype(dtype).kind == "U":
            elements = st.text(alphabet="abc1.", max_size=2)
        elif np.dtype(dtype).kind == "b":
            elements = st.booleans()
        else:
            elements = st.integers(0, 5)
        return hnp.arrays(dtype, shape, elements=elements)

    return DTYPES.flatmap(build)


def finite_or_raises(call):
    """Runs `call`; an exception must come from the medic tree; arrays returned are finite."""
    try:
        result = call()
    except medic.MedicError:
        return None
    values = result if isinstance(result, tuple) else (result,)
    for value in values:
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert np.all(np.isfinite(value)), "non-finite values returned without an error"
    return result


@SETTINGS
@given(vertices=arrays(), tets=arrays())
def test_tet_mesh_accepts_or_raises_mesh_error(vertices, tets):
    try:
        mesh = medic.TetMesh(vertices, tets)
    except medic.MeshError:
        return
    assert np.all(np.isfinite(mesh.vertices))
    assert mesh.volume() > 0


@pytest.fixture(scope="module")
def simulator():
    mesh = box((0.02, 0.02, 0.01), cell=0.005)
    sim = medic.Simulator(mesh, bottom_vertices(mesh))
    sim.couple(int(np.argmax(mesh.vertices[mesh.surface_faces].mean(axis=1)[:, 2])))
    return sim


@SETTINGS
@given(x=arrays(max_dims=2, max_side=80), p=arrays(max_dims=1, max_side=4))
def test_simulator_calls_accept_or_raise(simulator, x, p):
    for call in (simulator.solve, simulator.energy, simulator.gradient, simulator.jacobian):
        finite_or_raises(lambda call=call: call(x, p))


@SETTINGS
@given(
    K=arrays(max_dims=2, max_side=4),
    pose=arrays(max_dims=2, max_side=5),
    size=st.tuples(st.integers(0, 50), st.integers(0, 50)),
)
def test_camera_accepts_or_raises(K, pose, size):
    finite_or_raises(lambda: medic.Camera(K, size[0], size[1], pose))


@SETTINGS
@given(points=arrays(max_dims=2, max_side=40), visible=arrays(max_dims=1, max_side=200))
def test_point_cloud_observation_accepts_or_raises(simulator, points, visible):
    try:
        observation = medic.PointCloudObservation(points, visible)
    except medic.MedicError:
        return
    mesh = simulator.mesh
    finite_or_raises(lambda: simulator.solve(mesh.vertices, simulator.p0, observation=observation))


@pytest.mark.parametrize("bad", [np.eye(3) * 1j, np.eye(3, dtype=bool), np.full((3, 3), "a")])
def test_camera_rejects_non_real_intrinsics(bad):
    with pytest.raises(medic.GeometryError, match="K must hold real numbers"):
        medic.Camera(bad, 640, 480, np.eye(4))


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


@SETTINGS
@given(data=scene_tables())
def test_scene_builder_accepts_or_raises_scene_error(data):
    try:
        scene = medic.scene.Scene.from_dict(data)
    except medic.SceneError as error:
        assert "[" in str(error)  # names the section and key
        return
    assert medic.scene.Scene.from_dict(scene.to_dict()) == scene
