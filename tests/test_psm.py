"""CommandStream and DvrkPSM against a fake crtk client (both client generations are in
tests/test_psm_dvrk.py).

The fake has the dVRK Python client's method names and return shapes: ``measured_cp()`` and
``setpoint_cp()`` return ``(frame, timestamp)`` and raise ``TimeoutError`` when stale,
``servo_cp(frame)``, ``move_cp(frame)`` returns a handle with ``wait()``, ``hold()``. Frames are the
PyKDL stand-in of tests/dvrk_clients.py (``M[i, j]``, ``p[i]``). Everything runs on a virtual clock.
"""

from __future__ import annotations

import math
import sys
import threading
from types import SimpleNamespace

import numpy as np
import pytest
from dvrk_clients import EPOCH, FAKE_KDL, FakeFrame, FakeRotation, FakeVector

import medic
from medic.psm import (
    PSM,
    CommandStream,
    DvrkPSM,
    Recorder,
    SafetyLimits,
    VirtualClock,
    make_pose,
    pose_from_kdl,
    pose_to_kdl,
    read_log,
)

# -- a PyKDL stand-in and a fake crtk client -----------------------------------------------------


def frame_to_array(frame):
    """The fake's own conversion (independent of medic.psm.pose_from_kdl)."""
    pose = np.eye(4)
    pose[:3, :3] = np.array(frame.M._m).reshape(3, 3)
    pose[:3, 3] = frame.p._v
    return pose


def array_to_frame(pose):
    return FakeFrame(FakeRotation(*pose[:3, :3].ravel()), FakeVector(*pose[:3, 3]))


class FakeMoveHandle:
    def __init__(self, arm):
        self._arm = arm

    def wait(self, is_busy=False, timeout=30.0):
        self._arm.calls.append(("wait", timeout))
        return True


class ClockRal:
    """The part of ``crtk.ral`` the adapter uses, on a medic clock (ROS time = EPOCH + t)."""

    def __init__(self, clock):
        self.clock = clock

    def now(self):
        return EPOCH + self.clock.now()

    def to_sec(self, t):
        return float(t)


class FakeCrtkPSM:
    """``dvrk.psm(ral, "PSM1")`` of dvrk_python 2.4 (the signatures of tests/dvrk_clients.py),
    enabled and homed, tracking instantly and recording every call."""

    def __init__(self, clock, start):
        self.clock = clock
        self._setpoint = array_to_frame(start)
        self._measured = array_to_frame(start)
        self.stale = False
        self.calls = []  # ("servo_cp", pose, t) | ("move_cp", pose, t) | ("hold", t) | ...
        self.on_servo = None

    def measured_cp(self, wait_timeout=None):
        if self.stale:
            raise TimeoutError("last data received more than 5.0 seconds ago")
        return self._measured, EPOCH + self.clock.now()

    def setpoint_cp(self, wait_timeout=None):
        if self.stale:
            raise TimeoutError("last data received more than 5.0 seconds ago")
        return self._setpoint, EPOCH + self.clock.now()

    def operating_state(self, extra=None):
        return "ENABLED"

    def is_homed(self, extra=None):
        return True

    def servo_cp(self, frame):
        assert isinstance(frame, FakeFrame)
        self.calls.append(("servo_cp", frame_to_array(frame), self.clock.now()))
        self._setpoint = frame
        self._measured = frame
        if self.on_servo is not None:
            self.on_servo(len(self.servos()))

    def move_cp(self, frame):
        self.calls.append(("move_cp", frame_to_array(frame), self.clock.now()))
        self._setpoint = frame
        self._measured = frame
        return FakeMoveHandle(self)

    def hold(self):
        self.calls.append(("hold", self.clock.now()))
        self._setpoint = self._measured

    def servos(self):
        return [c for c in self.calls if c[0] == "servo_cp"]

    def holds(self):
        return [c for c in self.calls if c[0] == "hold"]


def rotation_z(degrees):
    a = math.radians(degrees)
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0, 0, 1]])


START = make_pose(rotation_z(30.0), [0.01, 0.02, -0.10])


@pytest.fixture
def rig(tmp_path):
    """A virtual clock, the fake client, the adapter over it and a recorder."""
    clock = VirtualClock()
    client = FakeCrtkPSM(clock, START)
    psm = DvrkPSM(ClockRal(clock), client=client, kdl=FAKE_KDL)
    recorder = Recorder(tmp_path / "psm.jsonl", clock=clock)
    yield SimpleNamespace(clock=clock, client=client, psm=psm, recorder=recorder, tmp=tmp_path)
    recorder.close()


def make_stream(rig, **kwargs):
    return CommandStream(rig.psm, clock=rig.clock, recorder=rig.recorder, **kwargs)


def refusals(rig):
    return read_log(rig.recorder.path).of_kind("refusal")


# -- the adapter ---------------------------------------------------------------------------------


def test_dvrk_adapter_maps_calls_one_to_one(rig):
    psm = rig.psm
    assert isinstance(psm, PSM)
    rig.clock.advance(1.5)
    pose, stamp = psm.measured_cp_stamped()
    np.testing.assert_allclose(pose, START, atol=1e-15)
    assert stamp == EPOCH + 1.5
    np.testing.assert_allclose(psm.setpoint_cp(), START, atol=1e-15)
    target = make_pose(rotation_z(10.0), [0.0, 0.01, -0.09])
    psm.servo_cp(target)
    assert rig.client.calls[-1][0] == "servo_cp"
    np.testing.assert_allclose(rig.client.calls[-1][1], target, atol=1e-15)
    handle = psm.move_cp(START)
    assert handle.wait(timeout=2.0) is True
    assert rig.client.calls[-1] == ("wait", 2.0)
    assert handle.is_busy() is False
    psm.hold()
    assert rig.client.calls[-1][0] == "hold"
    assert psm.describe() == {"type": "DvrkPSM", "arm": "PSM1"}


def test_dvrk_adapter_turns_stale_data_into_robot_error(rig):
    rig.client.stale = True
    with pytest.raises(medic.RobotError, match="measured_cp is stale"):
        rig.psm.measured_cp()
    with pytest.raises(medic.RobotError, match="setpoint_cp is stale"):
        rig.psm.setpoint_cp()


def test_dvrk_adapter_rejects_bad_poses(rig):
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(medic.ParameterError):
        rig.psm.servo_cp(bad)
    assert rig.client.calls == []


def test_missing_dvrk_client_names_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "crtk", None)
    monkeypatch.setitem(sys.modules, "dvrk", None)
    with pytest.raises(medic.RobotError, match=r"crtk.*dvrk") as info:
        DvrkPSM(object(), "PSM1")
    assert "install" in str(info.value)


def test_missing_pykdl_names_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "PyKDL", None)
    with pytest.raises(medic.RobotError, match="PyKDL"):
        pose_to_kdl(np.eye(4))


def test_kdl_converters_round_trip():
    frame = pose_to_kdl(START, FAKE_KDL)
    np.testing.assert_allclose(frame_to_array(frame), START, atol=1e-15)
    np.testing.assert_allclose(pose_from_kdl(frame), START, atol=1e-15)


# -- the setpoint sequence -----------------------------------------------------------------------


def test_step_sends_the_exact_interpolated_setpoint_sequence(rig):
    stream = make_stream(rig)
    stream.step([0.8e-3, 0.0, 0.0])
    servos = rig.client.servos()
    # default limits: max_tick 0.2 mm, max_speed 20 mm/s at 200 Hz → 0.1 mm per tick, 8 ticks
    assert len(servos) == 8
    for k, (_, pose, t) in enumerate(servos, start=1):
        expected = START.copy()
        expected[0, 3] += k * 0.1e-3
        np.testing.assert_allclose(pose, expected, rtol=0.0, atol=1e-15)
        assert t == pytest.approx((k - 1) * 0.005, abs=1e-12)
    np.testing.assert_allclose(stream.position(), START[:3, 3] + [0.8e-3, 0.0, 0.0], atol=1e-15)


def test_each_increment_is_reachable_within_one_tick(rig):
    stream = make_stream(rig)
    dp = np.array([0.15e-3, -0.2e-3, 0.05e-3])  # 0.255 mm → 3 increments of 0.085 mm
    stream.step(dp)
    stream.step(-dp)
    servos = rig.client.servos()
    assert len(servos) == 6
    positions = [START[:3, 3]] + [pose[:3, 3] for _, pose, _ in servos]
    for k in range(3):
        np.testing.assert_allclose(positions[k + 1], START[:3, 3] + dp * (k + 1) / 3, atol=1e-15)
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    times = np.array([t for _, _, t in servos])
    assert np.all(steps <= 0.1e-3 + 1e-15)
    # paced across calls too: one setpoint per 5 ms tick, never two in one tick
    np.testing.assert_allclose(np.diff(times), 0.005, atol=1e-12)


def test_orientation_is_kept_fixed(rig):
    stream = make_stream(rig)
    stream.move_to(START[:3, 3] + [1e-3, 2e-3, -1e-3])
    for _, pose, _ in rig.client.servos():
        np.testing.assert_allclose(pose[:3, :3], START[:3, :3], atol=1e-15)


def test_step_with_a_duration_spreads_the_increments(rig):
    stream = make_stream(rig)
    stream.step([0.0, 0.4e-3, 0.0], duration=0.05)  # 10 ticks of 0.04 mm
    servos = rig.client.servos()
    assert len(servos) == 10
    np.testing.assert_allclose(servos[0][1][1, 3] - START[1, 3], 0.04e-3, atol=1e-15)


def test_every_command_and_measurement_is_recorded(rig):
    stream = make_stream(rig)
    stream.step([0.8e-3, 0.0, 0.0])
    log = read_log(rig.recorder.path)
    kinds = [r["kind"] for r in log]
    assert kinds[0] == "config"
    assert kinds.count("command") == 8
    assert kinds.count("measurement") == 9  # one at sync, one per setpoint
    assert "sync" in kinds and "request" in kinds
    commands = log.of_kind("command")
    np.testing.assert_allclose(commands[-1]["pose"], rig.client.servos()[-1][1], atol=1e-15)
    times = [r["t"] for r in log]
    assert times == sorted(times)


# -- each limit ----------------------------------------------------------------------------------


def assert_refused(rig, stream, limit, call, match):
    sent = len(rig.client.servos())
    holds = len(rig.client.holds())
    with pytest.raises(medic.SafetyViolation, match=match) as info:
        call()
    assert info.value.limit == limit
    assert len(rig.client.servos()) == sent, "a refused command must send nothing"
    assert len(rig.client.holds()) == holds + 1, "the arm is held on refusal"
    assert stream.held
    assert refusals(rig)[-1]["limit"] == limit
    return info.value


def test_per_step_limit(rig):
    stream = make_stream(rig)
    error = assert_refused(
        rig, stream, "per-step", lambda: stream.step([1.2e-3, 0, 0]), "per-step limit"
    )
    assert str(error) == "per-step limit 0.8 mm exceeded: 1.20 mm"


def test_per_tick_limit(rig):
    stream = make_stream(rig)
    # 0.8 mm in 2 ticks = 0.4 mm per tick > 0.2 mm
    error = assert_refused(
        rig,
        stream,
        "per-tick",
        lambda: stream.step([0.8e-3, 0, 0], duration=0.01),
        "per-tick limit 0.2 mm exceeded",
    )
    assert "0.400 mm" in str(error)


def test_per_tick_limit_on_a_raw_servo(rig):
    stream = make_stream(rig, limits=SafetyLimits(max_speed=None))
    stream.servo(START[:3, 3] + [0.2e-3, 0, 0])
    assert_refused(
        rig,
        stream,
        "per-tick",
        lambda: stream.servo(START[:3, 3] + [0.5e-3, 0, 0]),
        "per-tick limit 0.2 mm exceeded: 0.300 mm",
    )


def test_speed_limit(rig):
    stream = make_stream(rig, limits=SafetyLimits(max_tick=1e-3))
    # 0.8 mm in 4 ticks of 5 ms = 40 mm/s > 20 mm/s
    assert_refused(
        rig,
        stream,
        "speed",
        lambda: stream.step([0.8e-3, 0, 0], duration=0.02),
        r"speed limit 20 mm/s exceeded: 40.00 mm/s",
    )


def test_speed_limit_on_a_raw_servo(rig):
    stream = make_stream(rig)
    stream.servo(START[:3, 3] + [0.1e-3, 0, 0])  # 20 mm/s: at the limit
    assert_refused(
        rig,
        stream,
        "speed",
        lambda: stream.servo(START[:3, 3] + [0.25e-3, 0, 0]),  # 0.15 mm in 5 ms
        "speed limit 20 mm/s exceeded: 30.00 mm/s",
    )


def test_workspace_box(rig):
    p = START[:3, 3]
    box = (p - 1e-3, p + [0.5e-3, 1e-3, 1e-3])
    stream = make_stream(rig, limits=SafetyLimits(workspace=box))
    stream.step([0.5e-3, 0, 0])
    assert_refused(
        rig, stream, "workspace", lambda: stream.step([0.1e-3, 0, 0]), "workspace box limit"
    )


def test_total_displacement_from_contact(rig):
    stream = make_stream(rig, limits=SafetyLimits(max_displacement=1.5e-3))
    # no contact point yet: the limit does not apply
    stream.step([0.8e-3, 0, 0])
    stream.step([0.8e-3, 0, 0])
    contact = stream.mark_contact()
    np.testing.assert_allclose(contact, START[:3, 3] + [1.6e-3, 0, 0], atol=1e-15)
    stream.step([0.0, 0.8e-3, 0])
    stream.step([0.0, 0.6e-3, 0])
    error = assert_refused(
        rig,
        stream,
        "total-displacement",
        lambda: stream.step([0.0, 0.2e-3, 0]),
        "total-displacement limit 1.5 mm from contact exceeded: 1.60 mm",
    )
    assert "contact" in str(error)


def test_limits_default_as_the_issue_states():
    limits = SafetyLimits()
    assert limits.max_step == 0.8e-3
    assert limits.max_tick is not None and limits.max_speed is not None
    assert limits.workspace is None and limits.max_displacement is None


def test_bad_limits_are_parameter_errors():
    with pytest.raises(medic.ParameterError):
        SafetyLimits(max_step=-1.0)
    with pytest.raises(medic.ParameterError):
        SafetyLimits(workspace=((0, 0, 0), (0, 1, 1)))


# -- non-finite commands, hold latch, resume -----------------------------------------------------


@pytest.mark.parametrize(
    "call",
    [
        lambda s: s.step([math.nan, 0.0, 0.0]),
        lambda s: s.step([0.0, math.inf, 0.0]),
        lambda s: s.move_to([0.0, 0.0, -math.inf]),
        lambda s: s.servo([math.nan, math.nan, math.nan]),
        lambda s: s.step([1e-4, 0.0, 0.0], duration=math.nan),
    ],
)
def test_non_finite_commands_are_refused_and_the_arm_held(rig, call):
    stream = make_stream(rig)
    assert_refused(rig, stream, "non-finite", lambda: call(stream), "non-finite command refused")
    log = read_log(rig.recorder.path)
    assert log.of_kind("refusal")[-1]["request"]["op"] in ("step", "move_to", "servo")


def test_a_refusal_latches_until_resume(rig):
    stream = make_stream(rig)
    with pytest.raises(medic.SafetyViolation):
        stream.step([2e-3, 0, 0])
    error = assert_refused(
        rig, stream, "held", lambda: stream.step([1e-4, 0, 0]), "held.*per-step.*resume"
    )
    assert "per-step" in str(error)
    stream.resume()
    assert not stream.held
    stream.step([1e-4, 0, 0])
    np.testing.assert_allclose(rig.client.servos()[-1][1][:3, 3], START[:3, 3] + [1e-4, 0, 0])


def test_stale_arm_state_holds_and_raises_robot_error(rig):
    stream = make_stream(rig)
    stream.step([1e-4, 0, 0])
    rig.client.stale = True
    with pytest.raises(medic.RobotError, match="stale"):
        stream.step([1e-4, 0, 0])
    assert stream.held
    assert rig.client.calls[-1][0] == "hold"
    assert read_log(rig.recorder.path).of_kind("fault")


# -- watchdog ------------------------------------------------------------------------------------


def test_watchdog_refuses_and_holds_when_the_caller_was_stale(rig):
    stream = make_stream(rig, limits=SafetyLimits(watchdog=0.5))
    stream.step([1e-4, 0, 0])
    rig.clock.advance(0.6)
    assert_refused(
        rig,
        stream,
        "watchdog",
        lambda: stream.step([1e-4, 0, 0]),
        "watchdog limit 0.5 s exceeded: caller silent for 0.600 s",
    )


def test_watchdog_check_holds_a_stale_caller(rig):
    stream = make_stream(rig, limits=SafetyLimits(watchdog=0.5))
    assert stream.watchdog_check() is False  # not armed before the first command
    stream.step([1e-4, 0, 0])
    rig.clock.advance(0.4)
    assert stream.watchdog_check() is False
    rig.clock.advance(0.2)
    holds = len(rig.client.holds())
    assert stream.watchdog_check() is True
    assert len(rig.client.holds()) == holds + 1
    assert stream.held and "watchdog" in stream.held_reason
    assert refusals(rig)[-1]["limit"] == "watchdog"
    assert_refused(rig, stream, "held", lambda: stream.step([1e-4, 0, 0]), "watchdog")


def test_heartbeat_keeps_the_watchdog_quiet(rig):
    stream = make_stream(rig, limits=SafetyLimits(watchdog=0.5))
    stream.step([1e-4, 0, 0])
    for _ in range(5):
        rig.clock.advance(0.4)
        stream.heartbeat()
        assert stream.watchdog_check() is False
    stream.step([1e-4, 0, 0])
    assert not stream.held


class LockstepClock:
    """Virtual time for a background thread: its sleep blocks until the test releases it."""

    def __init__(self):
        self.t = 0.0
        self.asleep = threading.Semaphore(0)
        self.wake = threading.Semaphore(0)
        self.free = False

    def now(self):
        return self.t

    def sleep(self, seconds):
        if threading.current_thread() is threading.main_thread():
            self.t += max(0.0, seconds)
        elif not self.free:
            self.asleep.release()
            self.wake.acquire()


def test_watchdog_thread_holds_a_stale_caller(tmp_path):
    clock = LockstepClock()
    client = FakeCrtkPSM(clock, START)
    stream = CommandStream(DvrkPSM(ClockRal(clock), client=client, kdl=FAKE_KDL), clock=clock)
    stream.step([1e-4, 0, 0])
    stream.start_watchdog(period=0.1)
    try:
        assert clock.asleep.acquire(timeout=30)
        clock.t += 0.3
        clock.wake.release()
        assert clock.asleep.acquire(timeout=30)  # one check done, asleep again
        assert not stream.held
        clock.t += 0.3  # 0.6 s of silence > 0.5 s
        clock.wake.release()
        assert clock.asleep.acquire(timeout=30)
        assert stream.held
        assert client.calls[-1][0] == "hold"
    finally:
        clock.free = True
        clock.wake.release()
        thread = stream._watchdog_thread
        stream.stop_watchdog(timeout=30)
    assert thread is not None and not thread.is_alive()


# -- stop ----------------------------------------------------------------------------------------


def test_stop_holds_at_once_and_latches(rig):
    stream = make_stream(rig)
    stream.step([1e-4, 0, 0])
    stream.stop()
    assert rig.client.calls[-1][0] == "hold"
    assert stream.held
    assert_refused(rig, stream, "held", lambda: stream.step([1e-4, 0, 0]), "stop")
    stream.resume()
    stream.step([1e-4, 0, 0])


def test_stop_during_a_step_interrupts_it(rig):
    stream = make_stream(rig)
    rig.client.on_servo = lambda count: stream.stop() if count == 3 else None
    with pytest.raises(medic.SafetyViolation, match="interrupted.*stop") as info:
        stream.step([0.8e-3, 0, 0])
    assert info.value.limit == "held"
    assert len(rig.client.servos()) == 3
    assert rig.client.calls[-1][0] == "hold"


# -- frames --------------------------------------------------------------------------------------


def test_world_commands_become_base_frame_setpoints(rig):
    base_from_world = make_pose(rotation_z(90.0), [0.1, 0.0, 0.05])
    stream = make_stream(rig, base_from_world=base_from_world)
    start_world = stream.position()
    np.testing.assert_allclose(
        base_from_world[:3, :3] @ start_world + base_from_world[:3, 3], START[:3, 3], atol=1e-15
    )
    stream.step([0.3e-3, 0.0, 0.0])  # world +x is base +y under a 90° turn about z
    servos = rig.client.servos()
    assert len(servos) == 3
    for k, (_, pose, _) in enumerate(servos, start=1):
        np.testing.assert_allclose(pose[:3, 3], START[:3, 3] + [0.0, k * 0.1e-3, 0.0], atol=1e-15)
    target_world = start_world + [0.3e-3, 0.5e-3, -0.2e-3]
    stream.move_to(target_world)
    final = rig.client.servos()[-1][1]
    np.testing.assert_allclose(
        final[:3, 3], base_from_world[:3, :3] @ target_world + base_from_world[:3, 3], atol=1e-15
    )
    np.testing.assert_allclose(stream.position(), target_world, atol=1e-15)
    np.testing.assert_allclose(stream.measured_position(), target_world, atol=1e-15)


def test_workspace_box_is_in_the_world_frame(rig):
    base_from_world = make_pose(rotation_z(90.0), [0.1, 0.0, 0.05])
    world = CommandStream(rig.psm, clock=rig.clock, base_from_world=base_from_world).position()
    box = (world - 1e-3, world + [0.2e-3, 1e-3, 1e-3])
    stream = make_stream(rig, base_from_world=base_from_world, limits=SafetyLimits(workspace=box))
    stream.step([0.0, 0.5e-3, 0.0])  # world +y: inside the box
    assert_refused(rig, stream, "workspace", lambda: stream.step([0.3e-3, 0, 0]), "world frame")
