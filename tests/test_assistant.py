"""medic.Assistant (Algorithm 1) on the simulated P1 world: the request's perception and APS,
the approach, control steps through the command stream only, and held steps on bad data."""

import numpy as np
import pytest
import trimesh

import medic
from medic.demo import builtin_scene
from medic.psm import SafetyLimits
from medic.world import PhantomWorld

STAGES = {"perception", "visibility", "registration", "jacobian", "objective", "control"}


class CountingPSM:
    """Wraps the world's arm and counts servo_cp calls (the only way a command reaches it)."""

    def __init__(self, psm):
        self.psm, self.servo_calls = psm, 0
        self.clock = psm.clock

    def servo_cp(self, pose):
        self.servo_calls += 1
        self.psm.servo_cp(pose)

    def __getattr__(self, name):
        return getattr(self.psm, name)


def requested(steps=4):
    """A fresh P1 world and an assistant that has made its request (each test owns its own)."""
    scene = builtin_scene("p1").with_overrides({"params.steps": steps})
    world = PhantomWorld(scene, seed=0)
    arm = CountingPSM(world.psm)
    stream = medic.psm.CommandStream(arm, clock=world.clock, limits=SafetyLimits())
    params = medic.AssistantParams.from_scene(scene)
    assistant = medic.Assistant(stream, world.stereo, params=params)
    left, right = world.frame()
    q = np.array([scene.dissection.q1, scene.dissection.q2])
    pixels = world.left_camera.project(q)[:, ::-1]
    selection = assistant.request(left, right, *pixels)
    return world, arm, assistant, selection, q, (left, right)


def test_request_locates_the_target_and_selects_a_visible_face():
    world, arm, assistant, selection, q, _ = requested()
    located = assistant.dissection.points(assistant.x0)
    # The ends, where the pixels' rays meet the reconstructed model, lie 0.2 and 0.4 mm from the
    # true ones, and the wedges measured about them are 46–50° (mean 47.2°) on the 45° groove
    # (the model rounds the crease); asserted against the truth with margins of 0.2 mm and 1°.
    assert np.linalg.norm(located - q, axis=1).max() <= 0.4e-3 + 0.2e-3
    assert assistant.visible[selection.face]
    assert abs(np.nanmean(np.asarray(assistant.initial_wedge_deg, dtype=float)) - 45.0) <= 3.2
    assert arm.servo_calls == 0  # perception and APS do not move the arm


def test_aps_keeps_the_assistance_face_off_the_ring_the_objective_measures():
    world, arm, assistant, selection, q, _ = requested()
    params = assistant.params
    assert params.l_min is None and params.aps_l_min == max(params.radii) == 0.009
    assert medic.AssistantParams(l_min=0.005).aps_l_min == 0.005
    a, b = assistant.dissection.points(assistant.x0)
    centroid = assistant.assist_point_model
    t = np.clip((centroid - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    assert np.linalg.norm(centroid - (a + t * (b - a))) >= params.aps_l_min


def test_the_target_ends_are_where_the_pixels_rays_meet_the_model():
    world, arm, assistant, selection, q, _ = requested()
    located = assistant.dissection.points(assistant.x0)
    pixels = world.left_camera.project(q)
    # On the model's surface (trimesh's closest point, not the project's ray caster) ...
    surface = trimesh.Trimesh(assistant.x0, assistant.simulator.mesh.surface_faces, process=False)
    _, distance, _ = trimesh.proximity.closest_point(surface, located)
    assert distance.max() <= 1e-9
    # ... and seen at the pixels drawn (the simulated endoscope has no lens distortion).
    assert np.abs(assistant.camera.project(located) - pixels).max() <= 1e-6
    # A pixel whose ray misses the model keeps its stereo point.
    fallback = np.array([1.0, 2.0, 3.0])
    assert assistant.surface_point([-50.0, -50.0], fallback) is fallback


def test_approach_then_steps_command_only_through_the_stream():
    world, arm, assistant, *_ = requested(steps=4)
    assistant.approach()
    assert world.in_contact, "the tool reached the truth tissue"
    assert assistant.status == "in contact"
    for _ in range(3):
        before = arm.servo_calls
        record = assistant.step(*world.frame())
        assert STAGES <= set(record.timings_ms)
        assert np.linalg.norm(record.dp) <= assistant.params.max_step
        assert record.commanded == (arm.servo_calls > before)
        assert record.error_rms is not None and np.isfinite(record.error_rms)
        assert record.solver["converged"]
    assert [r.index for r in assistant.records] == [0, 1, 2]
    assert assistant.status == "in contact" and not assistant.done  # one step left


def test_a_frame_without_tissue_holds_the_arm_counts_as_a_step_and_is_recorded():
    world, arm, assistant, *_ = requested(steps=2)
    assistant.approach()
    black = np.zeros((480, 640, 3), dtype=np.uint8)
    before = arm.servo_calls
    record = assistant.step(black, black)
    assert arm.servo_calls == before
    assert record.status == "held" and not record.commanded
    assert record.events[0]["kind"] == "hold"
    assert record.events[0]["error"] == "PerceptionError"
    assert not assistant.done
    assistant.step(black, black)
    assert assistant.status == "out of steps"  # the second of two steps, both held
    assert assistant.done
    with pytest.raises(medic.MedicError):
        assistant.step(black, black)


def test_a_pixel_without_depth_is_a_perception_error():
    world, arm, assistant, selection, q, (left, right) = requested()
    points = world.stereo.point_cloud(left, right)
    with pytest.raises(medic.PerceptionError, match="no depth"):
        assistant.pixel_point(points, [-50.0, -50.0])


class _IndefiniteExactHessian:
    """A simulator stand-in whose exact J_d always fails (not PD); records what was asked."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def jacobian(self, x: np.ndarray, p: np.ndarray, curvature: str = "exact") -> np.ndarray:
        self.calls.append(curvature)
        if curvature == "exact":
            raise medic.SolverError("not positive definite")
        return np.zeros((len(x), 3, 3))


def test_exact_jacobian_is_retried_only_every_exact_jacobian_retry_steps() -> None:
    assistant = medic.Assistant.__new__(medic.Assistant)
    assistant.params = medic.AssistantParams(exact_jacobian_retry=3)
    assistant.simulator = _IndefiniteExactHessian()
    assistant._exact_jacobian_failed = None
    x, p = np.zeros((4, 3)), np.zeros(3)
    records = [medic.StepRecord(index=k, status="held") for k in range(7)]
    for record in records:
        assistant._jacobian(x, p, record)
    tried = [c for c in assistant.simulator.calls if c == "exact"]
    assert len(tried) == 3  # steps 0, 3 and 6
    assert assistant.simulator.calls.count("projected") == 7
    assert all(len(r.fallbacks) == 1 for r in records)
    assert records[5].fallbacks[0].endswith("not PD at step 3)")
