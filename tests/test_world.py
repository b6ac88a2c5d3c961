"""The simulated world (medic.world.PhantomWorld, medic.contact): determinism per seed, the truth
material, rendering with the tool, and the unilateral Coulomb contact driven through the arm."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import medic
from medic.contact import ACCEPTED_RESIDUAL, SurfaceIndex, point_in_mesh
from medic.psm import CommandStream
from medic.scene import load_scene
from medic.world import PhantomWorld, endoscope

SCENES = Path(__file__).parents[1] / "scenes"
STEP = 0.5e-3
TOUCH_XY = (0.0213, 0.0247)
"""A point on P1's flat top left of the groove (top at z = 30 mm), away from mesh edges."""
TOP = 0.030


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCENES / "p1.toml")


@pytest.fixture(scope="module")
def first(scene):
    """Seed 0's world after its first frame, and that frame's images."""
    world = PhantomWorld(scene, seed=0)
    left, right = world.frame()
    return world, left, right


def kinds(world):
    return [event["kind"] for event in world.events]


# -- determinism and the truth material ----------------------------------------------------------


def test_same_seed_same_images_other_seed_differs(scene, first):
    world, left, right = first
    again = PhantomWorld(scene, seed=0)
    left2, right2 = again.frame()
    assert np.array_equal(left, left2) and np.array_equal(right, right2)
    assert again.modulus_factor == world.modulus_factor
    assert np.array_equal(again.stiffness_scale, world.stiffness_scale)

    other = PhantomWorld(scene, seed=1)
    left3, _ = other.frame()
    assert not np.array_equal(left, left3)
    assert other.modulus_factor != world.modulus_factor
    assert not np.allclose(
        other.left_camera.world_from_camera, world.left_camera.world_from_camera, atol=1e-9
    )
    # the modulus ratio is perturbed, its product kept
    m = scene.material
    for w in (world, other):
        ratio = w.material.distance_modulus / w.material.shape_modulus
        assert ratio == pytest.approx(m.distance_modulus / m.shape_modulus * w.modulus_factor)
        product = w.material.distance_modulus * w.material.shape_modulus
        assert product == pytest.approx(m.distance_modulus * m.shape_modulus)
        assert abs(w.modulus_factor - 1.0) <= scene.world.modulus_ratio_perturbation


def test_camera_jitter_is_bounded(scene, first):
    world, _, _ = first
    nominal = endoscope(
        scene.look_at,
        width=scene.camera.width,
        height=scene.camera.height,
        distance=scene.camera.distance,
        tilt_deg=scene.camera.tilt_deg,
        K=scene.camera.K,
    )
    jittered = world.left_camera.world_from_camera
    shift = np.linalg.norm(jittered[:3, 3] - nominal.world_from_camera[:3, 3])
    assert 0.0 < shift <= scene.world.camera_jitter + 1e-12
    turn = medic.psm.rotation_angle(nominal.world_from_camera[:3, :3].T @ jittered[:3, :3])
    assert 0.0 < turn <= np.radians(scene.world.camera_jitter_deg) + 1e-12
    assert np.allclose(
        world.right_camera.centre - world.left_camera.centre,
        scene.camera.baseline * jittered[:3, 0],
    )
    assert world.stereo.baseline == pytest.approx(scene.camera.baseline)


def test_stiffness_field_in_range_and_smooth(scene, first):
    world, _, _ = first
    b = scene.world.stiffness_perturbation
    scale = world.stiffness_scale
    assert scale.shape == (world.truth_mesh.n_tets,)
    assert np.all(scale >= 1.0 - b - 1e-12) and np.all(scale <= 1.0 + b + 1e-12)
    assert scale.max() - scale.min() > b  # it does vary (normalised to max |s| = 1)
    assert np.allclose(world.sim.stiffness_scale, scale)

    # face-adjacent tets differ little compared with the field's spread over the block
    tets = world.truth_mesh.tets
    faces = np.sort(tets[:, [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]].reshape(-1, 3), axis=1)
    owner = np.repeat(np.arange(len(tets)), 4)
    order = np.lexsort(faces.T[::-1])
    shared = np.all(faces[order][1:] == faces[order][:-1], axis=1)
    a, c = owner[order][:-1][shared], owner[order][1:][shared]
    neighbours = np.abs(scale[a] - scale[c])
    rng = np.random.default_rng(0)
    random_pairs = np.abs(
        scale[rng.integers(0, len(tets), 5000)] - scale[rng.integers(0, len(tets), 5000)]
    )
    assert neighbours.mean() < 0.2 * random_pairs.mean()
    assert neighbours.max() < 0.5 * b


def test_bad_arguments(scene):
    for seed in (-1, 1.5, "0", True):
        with pytest.raises(medic.ParameterError):
            PhantomWorld(scene, seed=seed)
    with pytest.raises(medic.SceneError):
        scene.with_overrides({"world.stiffness_perturbation": 1.0})


# -- rendering -----------------------------------------------------------------------------------


def test_initial_marker_and_tool_occlusion(scene, first):
    world, left, right = first
    assert left.dtype == np.uint8 and left.shape == (480, 640, 3) and right.shape == left.shape
    assert world.marker_pixels(left) >= 200
    initial = world.last_frame
    assert world.frame_index == 1 and world.clock.now() == pytest.approx(0.1)

    above = PhantomWorld(scene, seed=0)
    above.frame()
    tissue = above.last_frame.face >= 0
    above.stream().move_to(np.array(scene.look_at) + [0.0, 0.0, 0.02])
    left2, _ = above.frame()
    tool = above.last_frame.tool_mask
    assert (tool & tissue).sum() > 1000  # the shaft hides tissue that was visible
    assert np.all(above.last_frame.face[tool] < 0)
    assert above.marker_pixels(left2) < world.marker_pixels(left)
    assert not initial.tool_mask.any()  # the start position is out of view
    assert not above.events  # in the air: no contact


# -- contact -------------------------------------------------------------------------------------


def brute_force_face(mesh, x, y, z_hi, z_lo):
    """The surface faces whose rest triangle a vertical segment (x, y, z_hi → z_lo) enters."""
    found = []
    v = mesh.vertices
    for index, face in enumerate(mesh.surface_faces):
        a, b, c = v[face]
        normal = np.cross(b - a, c - a)
        if normal[2] <= 1e-12:  # only faces the downward segment enters
            continue
        m = np.array([[b[0] - a[0], c[0] - a[0]], [b[1] - a[1], c[1] - a[1]]])
        u, w = np.linalg.solve(m, [x - a[0], y - a[1]])
        if u < 0.0 or w < 0.0 or u + w > 1.0:
            continue
        z = a[2] + u * (b[2] - a[2]) + w * (c[2] - a[2])
        if z_lo <= z <= z_hi:
            found.append(index)
    return found


@pytest.fixture(scope="module")
def press(scene):
    """Down onto the top in 0.5 mm steps, 2 mm further, then back up past the contact height,
    one frame per step; snapshots of the world on the way."""
    world = PhantomWorld(scene, seed=0)
    stream = world.stream()
    assert isinstance(stream, CommandStream)
    start = np.array([*TOUCH_XY, TOP + 2.2e-3])
    stream.move_to(start)
    world.frame()
    snaps = {"start": start}
    for _ in range(5):  # 30.2 mm → 29.7 mm: crosses the top between the 4th and 5th step
        stream.step([0.0, 0.0, -STEP])
        world.frame()
    snaps["contact"] = dict(x=world.truth_state, tip=world.tip, events=list(world.events))
    for _ in range(4):
        stream.step([0.0, 0.0, -STEP])
        world.frame()
    snaps["pressed"] = dict(
        x=world.truth_state,
        tip=world.tip,
        face=world.contact_face,
        coupled=world.sim.coupled_vertices,
        normal_load=world.contact.normal_load,
        reaction=world.reaction,
        events=list(world.events),
    )
    for _ in range(5):  # back to 30.2 mm
        stream.step([0.0, 0.0, STEP])
        world.frame()
    snaps["released"] = dict(x=world.truth_state, events=list(world.events))
    return world, snaps


def test_contact_at_the_face_the_segment_crosses(press):
    world, snaps = press
    events = snaps["contact"]["events"]
    assert [e["kind"] for e in events] == ["contact"]
    event = events[0]
    hit = brute_force_face(
        world.truth_mesh, *TOUCH_XY, snaps["start"][2], snaps["contact"]["tip"][2]
    )
    assert hit == [event["face"]]
    assert event["point"] == pytest.approx([*TOUCH_XY, TOP], abs=1e-12)
    assert event["frame"] == 5 and 0.0 < event["t"] <= world.clock.now()
    assert snaps["pressed"]["face"] == event["face"]
    json.dumps(world.events)  # plain JSON values


def test_pressing_moves_the_tissue_with_the_tool(press):
    world, snaps = press
    before, after = snaps["contact"]["x"], snaps["pressed"]["x"]
    coupled = snaps["pressed"]["coupled"]
    assert len(coupled) == 3
    drop = before[coupled] - after[coupled]
    assert np.allclose(drop[:, 2], 2e-3, atol=1e-4)
    assert np.allclose(drop[:, :2], 0.0, atol=1e-4)
    assert snaps["contact"]["tip"][2] - snaps["pressed"]["tip"][2] == pytest.approx(2e-3)
    # the tip lies on the (translated) contact face: the surface follows the tool
    a, b, c = after[world.truth_mesh.surface_faces[snaps["pressed"]["face"]]]
    normal = np.cross(b - a, c - a)
    assert abs(normal @ (snaps["pressed"]["tip"] - a)) / np.linalg.norm(normal) < 1e-9
    assert snaps["pressed"]["normal_load"] > 0.0
    assert snaps["pressed"]["reaction"][2] < 0.0  # the tool pushes the tissue down
    assert not point_in_mesh(world.truth_mesh, after, snaps["pressed"]["tip"] + [0, 0, 1e-4])
    assert [e["kind"] for e in snaps["pressed"]["events"]] == ["contact"]


def test_pulling_back_releases_and_tissue_returns_to_rest(press):
    world, snaps = press
    assert [e["kind"] for e in snaps["released"]["events"]] == ["contact", "release"]
    release = snaps["released"]["events"][1]
    assert release["normal_load"] < 0.0 and release["point"][2] > TOP
    assert not world.in_contact and world.contact_face is None
    assert np.array_equal(world.reaction, np.zeros(3))
    rest = world.truth_mesh.vertices
    assert np.abs(snaps["released"]["x"] - rest).max() < 1e-6


def drag(scene, mu):
    world = PhantomWorld(scene.with_overrides({"world.mu": mu}), seed=0)
    stream = world.stream()
    stream.move_to([*TOUCH_XY, TOP + 0.2e-3])
    stream.move_to([*TOUCH_XY, TOP - 2e-3])
    world.frame()
    for _ in range(2):
        stream.step([STEP, 0.0, 0.0])
        world.frame()
    return world


def test_xpbd_finishes_a_truth_solve_newton_leaves_short(scene):
    """A truth solve that Newton leaves above ACCEPTED_RESIDUAL (here: capped at one iteration)
    is continued by XPBD within it; the truth simulator keeps its Newton parameters."""
    world = PhantomWorld(scene, seed=0)
    stream = world.stream()
    stream.move_to([*TOUCH_XY, TOP + 2.2e-3])
    world.frame()
    for _ in range(6):
        stream.step([0.0, 0.0, -STEP])
        world.frame()
    assert world.contact_face is not None
    capped = medic.SolverParams(max_iterations=1)
    world.sim.params = capped
    x, tip = world.truth_state, world.tip + [0.0, 0.0, -STEP]
    world.sim.solve(x, world.contact.target(tip))
    assert world.sim.last_report.residual > ACCEPTED_RESIDUAL  # Newton alone falls short
    stream.step([0.0, 0.0, -STEP])
    world.frame()  # no SolverError
    report = world.sim.last_report
    assert report.method == "xpbd" and report.residual <= ACCEPTED_RESIDUAL
    assert world.sim.params.method == "newton" and world.sim.params.max_iterations == 1
    assert np.linalg.norm(world.truth_state - x) > 1e-4  # the press moved the tissue


def test_drag_without_friction_slips_at_the_first_frame(scene):
    world = drag(scene, 0.0)
    events = world.events
    assert events[0]["kind"] == "contact"
    slips = [e for e in events if e["kind"] == "slip"]
    assert slips and slips[0]["frame"] == events[0]["frame"] == 0  # the first frame slips
    assert [e["frame"] for e in slips] == [0, 1, 2]
    assert slips[0]["normal_load"] > 0.0 and slips[0]["tangential_load"] > 0.0
    assert slips[-1]["new_face"] is not None and world.in_contact  # still pressing: re-coupled
    json.dumps(events)


def test_drag_with_high_friction_does_not_slip(scene):
    world = drag(scene, 10.0)
    assert kinds(world) == ["contact"]
    assert world.in_contact and world.contact_face == world.events[0]["face"]
    assert world.contact.tangential_load > 0.2 * world.contact.normal_load  # really dragged


def test_surface_index_matches_brute_force(first):
    world, _, _ = first
    index = SurfaceIndex(world.truth_mesh, world.truth_mesh.vertices)
    rng = np.random.default_rng(3)
    for _ in range(6):
        x, y = rng.uniform([0.002, 0.002], [0.078, 0.048])
        hits = index.segment_hits([x, y, 0.05], [x, y, 0.001])
        assert [face for _, face, _ in hits] == brute_force_face(
            world.truth_mesh, x, y, 0.05, 0.001
        )
        assert index.segment_hits([x, y, 0.001], [x, y, 0.05]) == []  # leaving: no crossing


def test_file_phantom_fixes_the_bottom(scene, tmp_path):
    groove = medic.mesh.groove_phantom(45.0, cell=0.006)
    path = tmp_path / "groove.vtu"
    medic.mesh.save(path, groove.mesh)
    keys = {"phantom.kind": "file", "phantom.path": str(path)}
    keys.update({f"phantom.{k}": None for k in ("angle_deg", "size", "depth")})
    world = PhantomWorld(scene.with_overrides(keys), seed=2)
    assert world.truth_mesh.n_vertices == groove.mesh.n_vertices
    assert np.array_equal(np.sort(world.fixed), np.sort(groove.fixed))
    left, _ = world.frame()
    assert world.marker_pixels(left) >= 200
    with pytest.raises(medic.SceneError):
        PhantomWorld(scene.with_overrides({"world.tool_start": [0.02, 0.02, 0.02]}))
