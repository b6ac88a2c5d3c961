"""Fake ``crtk`` and ``dvrk`` modules, one profile per client generation, for testing
:class:`medic.psm.DvrkPSM` without ROS, and the frames they carry: real PyKDL where it is
installed, else a stand-in with ``M[i, j]`` and ``p[i]``.

Their classes take the real signatures, listed in :data:`REAL_SIGNATURES` as read from the
sources (dvrk_python 2.4.0 at 759534c and 2.3.0 at 4e89fc4, ``src/dvrk/psm.py`` and
``arm.py``; crtk_python_client 1.4.0 at ac13118 and 1.3.1 at a8e3111, ``src/crtk/utils.py``,
``ral_ros1.py``, ``ral_ros2.py`` and ``wait_move_handle.py``), so that a keyword the real
client lacks fails here as it would on the arm. They behave as those sources do where the
adapter depends on it: 2.4 stamps invalid data 0 and raises ``TimeoutError`` only after
``connection_timeout`` without a message; 2.3 raises ``RuntimeWarning`` once the data is older
than ``age`` (default ``expected_interval``); on ROS 2 no message arrives before
``ral.spin()``; the arm drops commands unless it is enabled and homed; a move handle's
``wait`` returns False at its timeout and ``is_busy`` raises ``RuntimeWarning`` past it.
"""

from __future__ import annotations

import inspect
from types import ModuleType, SimpleNamespace
from typing import Any

# -- a PyKDL stand-in, for where PyKDL cannot be installed --------------------------------------


class FakeVector:
    def __init__(self, x=0.0, y=0.0, z=0.0):
        self._v = [float(x), float(y), float(z)]

    def __getitem__(self, i):
        return self._v[i]


class FakeRotation:
    def __init__(self, *values):
        values = values or (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        assert len(values) == 9
        self._m = [float(v) for v in values]

    def __getitem__(self, index):
        i, j = index
        return self._m[3 * i + j]


class FakeFrame:
    def __init__(self, rotation=None, vector=None):
        self.M = FakeRotation() if rotation is None else rotation
        self.p = FakeVector() if vector is None else vector


FAKE_KDL = SimpleNamespace(Frame=FakeFrame, Rotation=FakeRotation, Vector=FakeVector)


try:
    import PyKDL as KDL  # Debian's python3-pykdl, linked into the venv by `make develop`
except ImportError:
    KDL = FAKE_KDL

REAL_KDL = KDL is not FAKE_KDL
"""Whether the frames are real PyKDL frames (the tests say which ran)."""


def frame(pose: Any) -> Any:
    """A KDL frame of a 4×4 pose (m), built element by element (not through medic)."""
    rotation = KDL.Rotation(*(float(v) for v in pose[:3, :3].ravel()))
    return KDL.Frame(rotation, KDL.Vector(*(float(v) for v in pose[:3, 3])))


EPOCH = 1.7e9
"""ROS time (s) at the fake clock's zero: valid stamps are never 0."""

_NO_DEFAULT = inspect.Parameter.empty

_SHARED_SIGNATURES = {
    "psm.servo_cp": (("setpoint", _NO_DEFAULT),),
    "psm.move_cp": (("goal", _NO_DEFAULT),),
    "psm.hold": (),
    "psm.operating_state": (("extra", None),),
    "psm.is_homed": (("extra", None),),
    "psm.check_connections": (("timeout", 5.0),),
    "wait_move_handle.wait": (("is_busy", False), ("timeout", 30.0)),
    "wait_move_handle.is_busy": (("timeout", 30.0),),
    "ral.now": (),
    "ral.to_sec": (("t", _NO_DEFAULT),),
    "ral.spin": (),
    "ral.create_child": (("child_namespace", _NO_DEFAULT),),
    "ral.check_connections": (("timeout_seconds", 5.0), ("check_children", True)),
    "ral.subscriber": (
        ("topic", _NO_DEFAULT),
        ("msg_type", _NO_DEFAULT),
        ("callback", _NO_DEFAULT),
        ("queue_size", 10),
        ("latch", False),
        ("args", _NO_DEFAULT),
        ("kwargs", _NO_DEFAULT),
    ),
}
"""What both generations take alike."""

_OLD_READ = (("age", None), ("wait", None), ("extra", None))

REAL_SIGNATURES: dict[str, dict[str, tuple[tuple[str, Any], ...]]] = {
    "2.4": {
        "psm": (("ral", _NO_DEFAULT), ("arm_name", _NO_DEFAULT), ("connection_timeout", 5.0)),
        "psm.measured_cp": (("wait_timeout", None),),
        "psm.setpoint_cp": (("wait_timeout", None),),
        **_SHARED_SIGNATURES,
    },
    "2.3": {
        "psm": (("ral", _NO_DEFAULT), ("arm_name", _NO_DEFAULT), ("expected_interval", 0.01)),
        "psm.measured_cp": _OLD_READ,
        "psm.setpoint_cp": _OLD_READ,
        **_SHARED_SIGNATURES,
    },
}
"""Per profile, each callable's parameters (name, default) after ``self``."""


def parameters(function: Any) -> tuple[tuple[str, Any], ...]:
    """(name, default) of each parameter of a callable (bound methods without ``self``)."""
    return tuple((p.name, p.default) for p in inspect.signature(function).parameters.values())


class Ral:
    """``crtk.ral`` on a settable clock: ``t`` s after :data:`EPOCH`. ``ros2``: messages
    arrive only after :meth:`spin`; ``connected`` False: :meth:`check_connections` times out."""

    def __init__(self, node_name: str = "medic", *, ros2: bool = False) -> None:
        self.t = 0.0
        self.ros2 = ros2
        self.spun = False
        self.connected = True
        self.subscriptions: list[tuple[str, Any, Any]] = []

    def now(self) -> float:
        return EPOCH + self.t

    def to_sec(self, t):
        return float(t)

    def spin(self):
        self.spun = True

    def create_child(self, child_namespace):
        return self

    def subscriber(self, topic, msg_type, callback, queue_size=10, latch=False, *args, **kwargs):
        """Keeps the subscription; :meth:`publish` delivers to it (once spun, on ROS 2)."""
        self.subscriptions.append((topic, msg_type, callback))
        return topic

    def publish(self, topic, message):
        """``message`` to the subscribers of ``topic``, as the ROS client would call them."""
        if self.receiving:
            for subscribed, _, callback in self.subscriptions:
                if subscribed == topic:
                    callback(message)

    def check_connections(self, timeout_seconds=5.0, check_children=True):
        if not self.connected or (self.ros2 and not self.spun):
            raise TimeoutError(f"timeout after {timeout_seconds} seconds waiting for connections")

    @property
    def receiving(self) -> bool:
        """Whether messages reach the client's callbacks."""
        return self.connected and (self.spun or not self.ros2)


class WaitMoveHandle:
    """``crtk.wait_move_handle`` of a move that ends after ``duration`` s of the ral's clock
    (never, for None)."""

    def __init__(self, ral: Ral, duration: float | None) -> None:
        self._ral, self._start, self._duration = ral, ral.t, duration

    def _ended(self) -> bool:
        return self._duration is not None and self._ral.t - self._start >= self._duration

    def wait(self, is_busy=False, timeout=30.0):
        if self._ended():
            return True
        self._ral.t = max(self._ral.t, self._start + timeout)  # blocks until the timeout
        return self._ended()

    def is_busy(self, timeout=30.0):
        if self._ral.t - self._start > timeout:
            raise RuntimeWarning("is_busy() called after timeout")
        return not self._ended()


class _Arm:
    """What both generations share: the state, the commands and the operating state."""

    start_frame: Any = None
    """The frame a new arm stands at (set per module by :func:`modules`)."""

    def __init__(self, ral: Ral, arm_name: str) -> None:
        self.ral, self.name = ral, arm_name
        self.frame = self.start_frame
        self.state, self.homed = "ENABLED", True
        self.frozen_at: float | None = None
        """The ral time (s after EPOCH) the stream froze at; None while it publishes."""
        self.invalid = False
        """2.4: the arm publishes stamp 0 (invalid data, e.g. before homing)."""
        self.move_duration: float | None = 0.0
        self.received: list[tuple[str, Any]] = []
        """Commands the arm acted on; dropped ones (not enabled and homed) are not here."""

    def _latest(self) -> tuple[Any, float]:
        """The last message: its frame and its age-bearing stamp (ral time)."""
        if not self.ral.receiving:
            raise TimeoutError("no data received yet")
        t = self.ral.t if self.frozen_at is None else self.frozen_at
        return self.frame, 0.0 if self.invalid else EPOCH + t

    def _accepts(self) -> bool:
        return self.state == "ENABLED" and self.homed

    def servo_cp(self, setpoint):
        if self._accepts():
            self.frame = setpoint
            self.received.append(("servo_cp", setpoint))

    def move_cp(self, goal):
        if self._accepts():
            self.frame = goal
            self.received.append(("move_cp", goal))
        return WaitMoveHandle(self.ral, self.move_duration)

    def hold(self):
        if self._accepts():
            self.received.append(("hold", None))

    def operating_state(self, extra=None):
        return self.state

    def is_homed(self, extra=None):
        return self.homed

    def check_connections(self, timeout=5.0):
        self.ral.check_connections(timeout)


class Psm24(_Arm):
    """``dvrk.psm`` of dvrk_python 2.4 over crtk 1.4."""

    def __init__(self, ral, arm_name, connection_timeout=5.0):
        super().__init__(ral.create_child(arm_name), arm_name)
        self.connection_timeout = connection_timeout

    def _read(self):
        frame, stamp = self._latest()
        if self.frozen_at is not None and self.ral.t - self.frozen_at > self.connection_timeout:
            limit = self.connection_timeout
            raise TimeoutError(f"last data received more than {limit} seconds ago")
        return frame, stamp

    def measured_cp(self, wait_timeout=None):
        return self._read()

    def setpoint_cp(self, wait_timeout=None):
        return self._read()


class Psm23(_Arm):
    """``dvrk.psm`` of dvrk_python 2.3 over crtk 1.3."""

    def __init__(self, ral, arm_name, expected_interval=0.01):
        super().__init__(ral.create_child(arm_name), arm_name)
        self.expected_interval = expected_interval

    def _read(self, age, extra):
        age = self.expected_interval if age is None else age
        frame, stamp = self._latest()
        if self.ral.now() - stamp > age:
            raise RuntimeWarning(f"unable to get measured_cp (/{self.name}/measured_cp)")
        return [frame, stamp] if extra else frame

    def measured_cp(self, age=None, wait=None, extra=None):
        return self._read(age, extra)

    def setpoint_cp(self, age=None, wait=None, extra=None):
        return self._read(age, extra)


def modules(profile: str, start_frame: Any) -> tuple[ModuleType, ModuleType]:
    """The fake ``crtk`` and ``dvrk`` modules of ``profile`` ("2.4" or "2.3"); new arms stand
    at ``start_frame`` (a PyKDL frame)."""
    psm = type("psm", ({"2.4": Psm24, "2.3": Psm23}[profile],), {"start_frame": start_frame})
    crtk = ModuleType("crtk")
    crtk.ral = Ral  # type: ignore[attr-defined]
    crtk.wait_move_handle = WaitMoveHandle  # type: ignore[attr-defined]
    dvrk = ModuleType("dvrk")
    dvrk.psm = psm  # type: ignore[attr-defined]
    return crtk, dvrk
