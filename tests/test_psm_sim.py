"""Clocks, pose helpers and the simulated PSM (tick, latency, tracking error, callbacks)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import medic
from medic.psm import (
    PSM,
    CommandStream,
    MonotonicClock,
    SimulatedPSM,
    VirtualClock,
    as_pose,
    interpolate_rotation,
    invert_pose,
    make_pose,
    rotation_angle,
)

START = make_pose(translation=[0.0, 0.0, -0.1])


def rotation_x(degrees):
    a = math.radians(degrees)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def moved(dx=0.0, dy=0.0, dz=0.0, rotation=None):
    pose = START.copy()
    pose[:3, 3] += (dx, dy, dz)
    if rotation is not None:
        pose[:3, :3] = rotation
    return pose


# -- clocks --------------------------------------------------------------------------------------


def test_virtual_clock_advances_only_when_told():
    clock = VirtualClock(start=2.0)
    assert clock.now() == 2.0
    clock.sleep(0.25)
    clock.sleep(-1.0)
    assert clock.now() == 2.25
    clock.advance_to(1.0)
    assert clock.now() == 2.25
    clock.advance_to(3.0)
    assert clock.now() == 3.0
    with pytest.raises(medic.ParameterError):
        clock.advance(-0.1)
    with pytest.raises(medic.ParameterError):
        clock.sleep(math.nan)


def test_monotonic_clock_never_goes_back():
    clock = MonotonicClock()
    first = clock.now()
    clock.sleep(0.0)
    assert clock.now() >= first


# -- poses ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "pose",
    [np.eye(3), np.full((4, 4), np.nan), np.diag([2.0, 1.0, 1.0, 1.0]), np.diag([-1, 1, 1, 1.0])],
)
def test_as_pose_rejects_non_rigid_input(pose):
    with pytest.raises(medic.ParameterError):
        as_pose(pose)


def test_invert_pose_and_rotation_helpers():
    a_from_b = make_pose(rotation_x(40.0), [0.1, -0.2, 0.3])
    np.testing.assert_allclose(invert_pose(a_from_b) @ a_from_b, np.eye(4), atol=1e-15)
    assert rotation_angle(rotation_x(40.0)) == pytest.approx(math.radians(40.0))
    half = interpolate_rotation(np.eye(3), rotation_x(40.0), 0.5)
    np.testing.assert_allclose(half, rotation_x(20.0), atol=1e-12)
    np.testing.assert_allclose(
        interpolate_rotation(np.eye(3), rotation_x(170), 1.0), rotation_x(170)
    )


# -- the simulated arm ---------------------------------------------------------------------------


def test_simulated_psm_is_a_psm():
    assert isinstance(SimulatedPSM(), PSM)


def test_a_setpoint_is_reached_at_the_next_tick_and_reported():
    reached = []
    sim = SimulatedPSM(lambda pose, t: reached.append((pose, t)), base_from_tip=START)
    target = moved(dx=0.5e-3)
    sim.servo_cp(target)
    np.testing.assert_allclose(sim.measured_cp(), START)  # not yet: no tick has run
    sim.clock.advance(0.001)
    pose, stamp = sim.measured_cp_stamped()
    np.testing.assert_allclose(pose, target, atol=1e-15)
    assert stamp == pytest.approx(0.001)
    assert len(reached) == 1
    np.testing.assert_allclose(reached[0][0], target, atol=1e-15)
    assert reached[0][1] == pytest.approx(0.001)
    sim.clock.advance(1.0)  # idle: nothing more is reported
    sim.measured_cp()
    assert len(reached) == 1


def test_latency_delays_commands():
    sim = SimulatedPSM(base_from_tip=START, latency=0.003)
    sim.servo_cp(moved(dx=0.5e-3))
    sim.clock.advance(0.002)
    np.testing.assert_allclose(sim.measured_cp(), START)
    np.testing.assert_allclose(sim.setpoint_cp(), START)
    sim.clock.advance(0.001)
    np.testing.assert_allclose(sim.measured_cp(), moved(dx=0.5e-3), atol=1e-15)


def test_tracking_gain_and_offset():
    offset = np.array([1e-4, 0.0, -2e-4])
    sim = SimulatedPSM(base_from_tip=START, tracking_gain=0.5, tracking_offset=offset)
    np.testing.assert_allclose(sim.measured_cp()[:3, 3], START[:3, 3] + offset)
    sim.servo_cp(moved(dx=0.8e-3))
    for k in range(1, 5):
        sim.clock.advance(0.001)
        error = moved(dx=0.8e-3)[:3, 3] + offset - sim.measured_cp()[:3, 3]
        np.testing.assert_allclose(error, [0.8e-3 * 0.5**k, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(sim.setpoint_cp(), moved(dx=0.8e-3))


def test_unreachable_servo_setpoint_is_a_robot_error():
    sim = SimulatedPSM(base_from_tip=START, max_servo_step=1e-3)
    with pytest.raises(medic.RobotError, match="not reachable in one tick"):
        sim.servo_cp(moved(dx=2e-3))
    sim.clock.advance(0.01)
    np.testing.assert_allclose(sim.measured_cp(), START)


def test_move_cp_plans_a_trajectory_and_wait_uses_the_clock():
    reached = []
    sim = SimulatedPSM(lambda p, t: reached.append(p), base_from_tip=START, move_speed=0.01)
    goal = moved(dx=5e-3, rotation=rotation_x(10.0))
    handle = sim.move_cp(goal)
    assert handle.is_busy()
    assert handle.wait(timeout=0.1) is False  # 5 mm at 10 mm/s takes 0.5 s
    assert handle.wait() is True
    assert not handle.is_busy()
    assert sim.clock.now() == pytest.approx(0.5, abs=0.002)
    np.testing.assert_allclose(sim.measured_cp(), goal, atol=1e-12)
    steps = np.linalg.norm(np.diff([p[:3, 3] for p in reached], axis=0), axis=1)
    assert steps.max() <= 0.01 * 0.001 + 1e-12  # move speed × tick
    middle = reached[len(reached) // 2]
    assert 0.0 < rotation_angle(middle[:3, :3]) < math.radians(10.0)


def test_hold_stops_a_move_where_the_arm_is():
    sim = SimulatedPSM(base_from_tip=START, move_speed=0.01)
    handle = sim.move_cp(moved(dx=5e-3))
    sim.clock.advance(0.1)
    sim.hold()
    sim.clock.advance(0.001)
    held = sim.measured_cp()
    assert 0.0 < held[0, 3] < 5e-3
    sim.clock.advance(1.0)
    np.testing.assert_allclose(sim.measured_cp(), held)
    assert not handle.is_busy()


def test_bad_simulator_parameters():
    with pytest.raises(medic.ParameterError):
        SimulatedPSM(tick=0.0)
    with pytest.raises(medic.ParameterError):
        SimulatedPSM(tracking_gain=1.5)
    with pytest.raises(medic.ParameterError):
        SimulatedPSM(latency=-1.0)


# -- the stream over the simulated arm -----------------------------------------------------------


def test_stream_uses_the_simulated_clock_and_every_pose_is_reported():
    reached = []
    sim = SimulatedPSM(lambda p, t: reached.append((p[:3, 3].copy(), t)), base_from_tip=START)
    stream = CommandStream(sim)
    assert stream.clock is sim.clock
    stream.step([0.0, 0.0, -0.8e-3])
    sim.clock.advance(0.001)
    sim.measured_cp()
    assert len(reached) == 8
    for k, (p, t) in enumerate(reached, start=1):
        np.testing.assert_allclose(p, START[:3, 3] + [0.0, 0.0, -k * 0.1e-3], atol=1e-15)
        assert t == pytest.approx((k - 1) * 0.005 + 0.001)


def test_long_approach_stays_reachable_on_the_simulated_arm():
    sim = SimulatedPSM(base_from_tip=START, max_servo_step=0.15e-3, latency=0.002)
    stream = CommandStream(sim)
    target = START[:3, 3] + [0.01, -0.005, 0.002]
    stream.move_to(target)
    sim.clock.advance(0.01)
    np.testing.assert_allclose(sim.measured_cp()[:3, 3], target, atol=1e-15)
