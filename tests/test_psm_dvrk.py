"""DvrkPSM against fake crtk/dvrk modules with the real signatures of both client generations
(tests/dvrk_clients.py): construction, stamps, staleness, ROS 2 spinning, the operating state
and move timeouts. Frames are real PyKDL where it is installed (CI requires it), else the
stand-in of tests/dvrk_clients.py."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from dvrk_clients import (
    EPOCH,
    KDL,
    REAL_KDL,
    REAL_SIGNATURES,
    Ral,
    WaitMoveHandle,
    frame,
    modules,
    parameters,
)
from scipy.spatial.transform import Rotation
from test_psm import START

import medic
from medic.psm import CommandStream, DvrkPSM, VirtualClock, pose_from_kdl, pose_to_kdl

PROFILES = ["2.4", "2.3"]


def test_frames_are_real_pykdl_where_required_and_convert_as_quaternions_say():
    import os

    if os.environ.get("MEDIC_REQUIRE_PYKDL") == "1":
        assert REAL_KDL, "MEDIC_REQUIRE_PYKDL=1 but PyKDL is not importable"
    print(f"frames: {'PyKDL ' + KDL.__file__ if REAL_KDL else 'the PyKDL stand-in'}")
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_quat(q).as_matrix()  # SciPy's (x, y, z, w)
        pose[:3, 3] = rng.uniform(-0.1, 0.1, 3)
        converted = pose_to_kdl(pose, KDL)
        np.testing.assert_allclose(pose_from_kdl(converted), pose, atol=1e-12)
        np.testing.assert_allclose(pose_from_kdl(frame(pose)), pose, atol=1e-12)
        if REAL_KDL:
            got = np.array(converted.M.GetQuaternion())  # PyKDL's (x, y, z, w)
            assert min(np.abs(got - q).max(), np.abs(got + q).max()) <= 1e-12


@pytest.fixture(params=PROFILES)
def profile(request, monkeypatch):
    """The profile's fake modules installed as ``crtk`` and ``dvrk``."""
    crtk, dvrk = modules(request.param, frame(START))
    monkeypatch.setitem(sys.modules, "crtk", crtk)
    monkeypatch.setitem(sys.modules, "dvrk", dvrk)
    return request.param


def connect(ral=None, **kwargs):
    """A DvrkPSM built the way a user builds it: from a ral and the arm's name."""
    ral = Ral() if ral is None else ral
    ral.t = 1.0
    return ral, DvrkPSM(ral, "PSM2", kdl=KDL, **kwargs)


@pytest.mark.parametrize("name", PROFILES)
def test_the_fakes_take_the_real_clients_signatures(name):
    real = REAL_SIGNATURES[name]
    crtk, dvrk = modules(name, frame(START))
    ral = Ral()
    arm = dvrk.psm(ral, "PSM1")
    handle = WaitMoveHandle(ral, 0.0)
    owners = {"psm": arm, "wait_move_handle": handle, "ral": ral}
    assert parameters(dvrk.psm) == real["psm"]
    for key, expected in real.items():
        if "." in key:
            owner, method = key.split(".")
            assert parameters(getattr(owners[owner], method)) == expected, key


def test_a_keyword_the_real_client_lacks_fails_as_on_the_arm():
    # The adapter's former call: dvrk_python 2.4 has no expected_interval.
    _, dvrk = modules("2.4", frame(START))
    with pytest.raises(TypeError, match="expected_interval"):
        dvrk.psm(Ral(), "PSM1", expected_interval=0.01)
    arm = dvrk.psm(Ral(), "PSM1")
    with pytest.raises(TypeError, match="age"):
        arm.measured_cp(age=0.01, wait=0.05, extra=True)


def test_both_generations_read_and_command(profile):
    ral, psm = connect()
    pose, stamp = psm.measured_cp_stamped()
    np.testing.assert_allclose(pose, START, atol=1e-15)
    assert stamp == EPOCH + 1.0
    np.testing.assert_allclose(psm.setpoint_cp(), START, atol=1e-15)
    target = START.copy()
    target[0, 3] += 1e-4
    psm.servo_cp(target)
    assert [kind for kind, _ in psm.client.received] == ["servo_cp"]
    np.testing.assert_allclose(psm.measured_cp(), target, atol=1e-15)
    assert psm.move_cp(START).wait(timeout=2.0) is True
    psm.hold()
    assert [kind for kind, _ in psm.client.received] == ["servo_cp", "move_cp", "hold"]


def test_a_stamp_of_zero_is_invalid_data(profile):
    _, psm = connect()
    psm.client.invalid = True  # 2.4 stamps it 0; 2.3 has no such stamp, its age is then huge
    with pytest.raises(medic.RobotError, match="stamp 0" if profile == "2.4" else "stale"):
        psm.measured_cp()
    with pytest.raises(medic.RobotError, match="stamp 0" if profile == "2.4" else "stale"):
        psm.measured_cp_stamped()


def test_a_frozen_stream_is_stale_well_under_the_clients_five_seconds(profile):
    ral, psm = connect()
    psm.client.frozen_at = ral.t
    ral.t += 0.04
    psm.measured_cp()  # 40 ms: within max_age
    ral.t += 0.03
    with pytest.raises(medic.RobotError, match="stale"):
        psm.measured_cp()
    with pytest.raises(medic.RobotError, match="stale"):
        psm.setpoint_cp()


def test_ros2_needs_spin_and_the_adapter_spins(profile):
    ral = Ral(ros2=True)
    assert not ral.receiving
    with pytest.raises(TimeoutError, match="no data"):
        modules(profile, frame(START))[1].psm(ral, "PSM2").measured_cp()
    _, psm = connect(ral)
    assert ral.spun
    np.testing.assert_allclose(psm.measured_cp(), START, atol=1e-15)


def test_topics_that_do_not_connect_are_a_robot_error(profile):
    ral = Ral()
    ral.connected = False
    with pytest.raises(medic.RobotError, match="did not connect within 0.5 s"):
        connect(ral, connection_timeout=0.5)


def test_no_ral_is_a_clear_robot_error(profile):
    with pytest.raises(medic.RobotError, match=r"crtk\.ral"):
        DvrkPSM(None, "PSM2", kdl=KDL)


@pytest.mark.parametrize(("state", "homed"), [("DISABLED", True), ("ENABLED", False)])
def test_commands_to_an_arm_not_enabled_and_homed_raise_instead_of_being_dropped(
    profile, state, homed
):
    _, psm = connect()
    psm.client.state, psm.client.homed = state, homed
    for command in (lambda: psm.servo_cp(START), lambda: psm.move_cp(START), psm.hold):
        with pytest.raises(medic.RobotError, match="enable and home"):
            command()
    assert psm.client.received == []
    # Through the command stream: refused before anything reaches the arm.
    stream = CommandStream(psm, clock=VirtualClock())
    with pytest.raises(medic.RobotError):
        stream.step([1e-4, 0.0, 0.0])
    assert psm.client.received == []


def test_a_move_that_times_out_is_a_robot_error(profile):
    ral, psm = connect()
    psm.client.move_duration = None  # never ends
    handle = psm.move_cp(START)
    with pytest.raises(medic.RobotError, match="did not finish within 2.0 s"):
        handle.wait(timeout=2.0)
    ral.t += 30.0
    with pytest.raises(medic.RobotError, match="is_busy"):
        handle.is_busy()
