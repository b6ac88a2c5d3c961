"""Faults injected into the simulated world mid-run (DESIGN.md §6): for each, no
command reaches the arm while the data is bad, the event is recorded, and the loop recovers when
the data returns or ends with a clear status — never a traceback out of ``Assistant.step``."""

import dataclasses

import numpy as np
import pytest

import medic
from medic.demo import builtin_scene
from medic.world import PhantomWorld


class Arm:
    """The world's arm with a servo_cp counter and an injectable TimeoutError."""

    def __init__(self, psm):
        self.psm, self.servo_calls, self.timeout = psm, 0, False
        self.clock = psm.clock

    def servo_cp(self, pose):
        if self.timeout:
            raise TimeoutError("no reply from the arm within 50 ms")
        self.servo_calls += 1
        self.psm.servo_cp(pose)

    def __getattr__(self, name):
        return getattr(self.psm, name)


def in_contact(max_held_frames=10):
    """A P1 assistant in contact after one good step."""
    scene = builtin_scene("p1")
    world = PhantomWorld(scene, seed=0)
    arm = Arm(world.psm)
    stream = medic.psm.CommandStream(arm, clock=world.clock)
    world._streams.append(stream)  # the world runs the stream's watchdog at every frame
    params = medic.AssistantParams.from_scene(scene)
    params = type(params)(**{**params.__dict__, "max_held_frames": max_held_frames})
    assistant = medic.Assistant(stream, world.stereo, params=params)
    left, right = world.frame()
    q = np.array([scene.dissection.q1, scene.dissection.q2])
    assistant.request(left, right, *world.left_camera.project(q)[:, ::-1])
    assistant.approach()
    assert assistant.step(*world.frame()).commanded
    return world, arm, assistant


def bad_steps(world, arm, assistant, n, frame=None):
    """n steps on bad data: no command, each held with a recorded hold event."""
    before = arm.servo_calls
    records = []
    for _ in range(n):
        frame_data = world.frame()
        records.append(assistant.step(*(frame(frame_data) if frame else frame_data)))
    assert arm.servo_calls == before, "a command went out from bad data"
    for r in records:
        assert r.status == "held" and not r.commanded
        assert r.events[0]["kind"] == "hold"
    return records


def recovers(world, arm, assistant):
    before = arm.servo_calls
    record = assistant.step(*world.frame())
    assert record.commanded and arm.servo_calls > before
    assert not assistant.stream.held


@pytest.fixture
def loop():
    return in_contact()


def test_all_invalid_disparity(loop, monkeypatch):
    world, arm, assistant = loop
    real = world.stereo.disparity
    monkeypatch.setattr(
        world.stereo, "disparity", lambda left, right: np.full(left.shape[:2], np.nan)
    )
    records = bad_steps(world, arm, assistant, 2)
    assert records[0].events[0]["error"] == "PerceptionError"
    monkeypatch.setattr(world.stereo, "disparity", real)
    recovers(world, arm, assistant)


def test_segmentation_loses_the_tissue(loop):
    world, arm, assistant = loop
    records = bad_steps(world, arm, assistant, 2, frame=lambda f: (0 * f[0], 0 * f[1]))
    assert "tissue" in records[0].events[0]["detail"]
    recovers(world, arm, assistant)


def test_nan_burst_in_the_point_cloud(loop, monkeypatch):
    world, arm, assistant = loop
    real = world.stereo.point_cloud

    def burst(left, right, mask=None):
        points = real(left, right, mask)
        points[: int(0.8 * len(points))] = np.nan
        return points

    monkeypatch.setattr(world.stereo, "point_cloud", burst)
    records = bad_steps(world, arm, assistant, 2)
    assert "not finite" in records[0].events[0]["detail"]
    monkeypatch.setattr(world.stereo, "point_cloud", real)
    recovers(world, arm, assistant)


def test_frames_dropped_then_returning(loop):
    world, arm, assistant = loop
    before = arm.servo_calls
    for _ in range(8):  # 0.8 s of virtual time: longer than the 0.5 s watchdog
        world.frame()
        record = assistant.step(None, None)
        assert record.events[0]["detail"] == "no frame from the camera"
    assert arm.servo_calls == before
    recovers(world, arm, assistant)


def test_frames_dropped_for_good_end_the_run():
    world, arm, assistant = in_contact(max_held_frames=3)
    for _ in range(3):
        world.frame()
        assistant.step(None, None)
    assert assistant.status == "failed" and assistant.done
    assert assistant.records[-1].events[-1]["kind"] == "failed"


def test_registration_diverging(loop, monkeypatch):
    world, arm, assistant = loop
    real = world.stereo.point_cloud
    monkeypatch.setattr(
        world.stereo, "point_cloud", lambda *a, **k: real(*a, **k) + [0.0, 0.0, 0.02]
    )
    records = bad_steps(world, arm, assistant, 1)
    assert "diverged" in records[0].events[0]["detail"]
    monkeypatch.setattr(world.stereo, "point_cloud", real)
    recovers(world, arm, assistant)


def test_solver_not_converging(loop):
    world, arm, assistant = loop
    params = assistant.simulator.params
    assistant.simulator.params = medic.SolverParams(max_iterations=1)
    records = bad_steps(world, arm, assistant, 1)
    assert "did not converge" in records[0].events[0]["detail"]
    assistant.simulator.params = params
    recovers(world, arm, assistant)


def test_solve_stopped_near_its_tolerance_is_used_and_recorded(loop):
    """A registered solve capped short of its tolerance is used when its residual is within
    accepted_residual (a recorded fall-back), and holds the frame otherwise."""
    world, arm, assistant = loop
    params = assistant.simulator.params
    assistant.simulator.params = medic.SolverParams(tolerance=1e-14, max_iterations=3)
    before = arm.servo_calls
    record = assistant.step(*world.frame())
    assert not record.solver["converged"]
    assert record.solver["residual"] <= assistant.params.accepted_residual
    assert record.commanded and arm.servo_calls > before
    assert any("solve stopped at residual" in f for f in record.fallbacks)
    assistant.params = dataclasses.replace(assistant.params, accepted_residual=1e-15)
    records = bad_steps(world, arm, assistant, 1)
    assert "did not converge" in records[0].events[0]["detail"]
    assistant.simulator.params = params


def test_psm_timeout_ends_the_run_with_the_arm_held(loop):
    world, arm, assistant = loop
    arm.timeout = True
    record = assistant.step(*world.frame())
    assert not record.commanded and record.events[0]["error"] == "RobotError"
    assert "timed out" in record.events[0]["detail"]
    assert assistant.status == "robot fault" and assistant.done
    assert assistant.stream.held


def test_tool_releasing_the_tissue_ends_the_run_as_contact_lost(loop):
    """The arm is pulled off the tissue along the contact normal behind the controller's back
    (as a slip or a bump would): once the world releases, the registered state pulls on the
    tool, the loop records it, sends nothing and ends."""
    world, arm, assistant = loop
    assistant.stream.move_to(assistant.stream.position() + 0.006 * assistant.contact_normal)
    before = arm.servo_calls
    record = assistant.step(*world.frame())
    assert any(e["kind"] == "release" for e in world.events)
    assert assistant.status == "contact lost"
    assert record.events[-1]["kind"] == "contact lost" and not record.commanded
    assert arm.servo_calls == before


def test_tool_slipping_along_the_tissue_recouples_and_servoing_goes_on(loop):
    """The arm is moved 6 mm along the groove behind the controller's back: the world's tool
    slips (its tangential load beats μ times the normal load) and presses a new face. The loop
    sees a registered state that cannot hold the contact, finds the tip still inside the tissue
    registered free, re-couples the model where the tip presses, holds that frame with a "slip"
    event, and commands again once the re-coupled model holds the contact."""
    world, arm, assistant = loop
    old_face = assistant.contact_face
    events = len(world.events)
    along = np.array([0.0, 1.0, 0.0])
    along -= (along @ assistant.contact_normal) * assistant.contact_normal
    assistant.stream.move_to(assistant.stream.position() + 0.006 * along / np.linalg.norm(along))
    before = arm.servo_calls
    record = assistant.step(*world.frame())
    assert [e["kind"] for e in world.events[events:]] == ["slip"]
    assert world.events[events]["new_face"] is not None  # the truth keeps a contact
    assert not record.commanded and arm.servo_calls == before
    slip = record.events[-1]
    assert slip["kind"] == "slip" and slip["face"] == old_face
    assert slip["tangential_load"] > assistant.params.slip_ratio * slip["normal_load"]
    assert assistant.contact_face == slip["new_face"] != old_face
    # The new contact point is where the tip presses the tissue registered free: within the
    # press depth and the 1 mm voxel of the measured tip, along the contact normal.
    offset = assistant.stream.measured_position() - np.array(slip["new_point"])
    assert 0.0 < -(offset @ assistant.contact_normal) < 0.005
    assert assistant.status == "in contact" and not assistant.done
    # The re-coupled model settles within a few frames (each held with a re-coupling of its
    # own, no command), then servoing resumes.
    for _ in range(4):
        record = assistant.step(*world.frame())
        if record.commanded:
            break
        assert arm.servo_calls == before and record.events[-1]["kind"] == "slip"
    assert record.commanded and arm.servo_calls > before
    assert assistant.status == "in contact"
