"""Adapter from the dVRK Python client (crtk conventions) to the :class:`medic.psm.PSM` protocol.

The client is imported lazily, only when a :class:`DvrkPSM` is built without an explicit
``client``: ``crtk`` (crtk_python_client) and ``dvrk`` (dvrk_python), both from a sourced dVRK ROS
workspace, plus ``PyKDL``. Two client generations are supported, told apart by their signatures:

- dvrk_python 2.4 / crtk 1.4: ``psm(ral, arm_name, connection_timeout=5.0)``;
  ``measured_cp(wait_timeout=None)`` returns ``(frame, stamp)``, stamp 0 when the data is
  invalid, and raises ``TimeoutError`` only after ``connection_timeout`` without a message.
- dvrk_python 2.3 / crtk 1.3: ``psm(ral, arm_name, expected_interval=0.01)``;
  ``measured_cp(age=None, wait=None, extra=None)`` returns the frame (``[frame, stamp]`` with
  ``extra``) and raises ``RuntimeWarning`` once the data is older than ``age``.

Either way the adapter reads once, rejects a zero stamp and compares the stamp with
``ral.now()`` itself (``max_age``); it spins the ROS abstraction layer (ROS 2 runs callbacks
only then), checks its connections, and streams commands only to an arm that is enabled and
homed (the arm drops them otherwise). Every failure is a :class:`medic.RobotError`. Poses are
``base_from_tip`` in the arm's base frame (or the camera when the arm's base frame is set to
it), metres.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from medic._core import RobotError
from medic.psm.pose import as_pose, import_kdl, pose_from_kdl, pose_to_kdl

__all__ = ["DvrkMoveHandle", "DvrkPSM"]

_INSTALL = (
    "DvrkPSM needs the dVRK Python client: install crtk_python_client (module `crtk`) and "
    "dvrk_python (module `dvrk`) from the dVRK ROS workspace (https://dvrk.readthedocs.io), "
    "source its setup script, and make PyKDL (python3-pykdl) importable"
)


class DvrkPSM:
    """A dVRK PSM through its crtk Python client.

    Args:
        ral: the crtk ROS abstraction layer (``crtk.ral("node_name")``); its ``now``/``to_sec``
            date the data, so it is needed with ``client`` too.
        arm: arm name, e.g. ``"PSM1"``.
        client: an already built client object (``dvrk.psm(ral, arm)`` or a test double with the
            same methods); when given, nothing is imported, spun or connected.
        kdl: the PyKDL module (or a stand-in with ``Frame``, ``Rotation``, ``Vector``); default
            imported on first use.
        connection_timeout: how long (s) the client waits for its topics to connect, and the
            2.4 client's own staleness limit; default 5 s, the client's.
        read_timeout: how long (s) one read waits for a message; default 0.05 s.
        max_age: the oldest (s, ROS time) a measurement or setpoint may be; default 0.05 s
            (5 periods of the arm's 100 Hz state).

    Raises:
        RobotError: no ``ral``; ``crtk`` / ``dvrk`` / ``PyKDL`` not installed (naming what to
            install); a client that cannot be built or whose topics do not connect in time.
    """

    def __init__(
        self,
        ral: Any,
        arm: str = "PSM1",
        *,
        client: Any = None,
        kdl: Any = None,
        connection_timeout: float = 5.0,
        read_timeout: float = 0.05,
        max_age: float = 0.05,
    ) -> None:
        self.arm = str(arm)
        self.read_timeout = float(read_timeout)
        self.max_age = float(max_age)
        if ral is None:
            raise RobotError(
                f"DvrkPSM({self.arm!r}) needs the crtk ROS abstraction layer: "
                "ral = crtk.ral('node_name'), then DvrkPSM(ral, arm)"
            )
        self.ral = ral
        if client is None:
            try:
                import crtk  # noqa: F401
                import dvrk
            except ImportError as exc:
                raise RobotError(f"{_INSTALL} (import failed: {exc})") from exc
            self._kdl = import_kdl() if kdl is None else kdl
            client = _connect(dvrk.psm, ral, self.arm, connection_timeout)
        else:
            self._kdl = kdl
        self.client = client
        """The wrapped crtk client (for enable, home, jaw and other calls not mapped here)."""
        self._new_reads = "wait_timeout" in _parameters(client.measured_cp)

    def _frame_module(self) -> Any:
        if self._kdl is None:
            self._kdl = import_kdl()
        return self._kdl

    def _read(self, name: str) -> tuple[np.ndarray, float]:
        """One read of ``name`` with its stamp checked: not 0 (invalid), finite and at most
        ``max_age`` old against ``ral.now()``."""
        method = getattr(self.client, name)
        try:
            if self._new_reads:
                result = method(wait_timeout=self.read_timeout)
            else:
                result = method(age=self.max_age, wait=self.read_timeout, extra=True)
            frame, stamp = result
            stamp = float(stamp)
            now = float(self.ral.to_sec(self.ral.now()))
        except (TimeoutError, RuntimeWarning) as exc:
            raise RobotError(f"{self.arm} {name} is stale: {exc}") from exc
        except Exception as exc:
            raise RobotError(f"{self.arm} {name} failed: {exc}") from exc
        if stamp == 0.0:
            raise RobotError(
                f"{self.arm} {name} is invalid (stamp 0: the arm is not ready, e.g. not homed)"
            )
        if not math.isfinite(stamp):
            raise RobotError(f"{self.arm} {name} returned a non-finite timestamp")
        if now - stamp > self.max_age:
            raise RobotError(
                f"{self.arm} {name} is stale: measured {now - stamp:.3f} s ago "
                f"(max_age {self.max_age} s)"
            )
        try:
            return pose_from_kdl(frame), stamp
        except Exception as exc:
            raise RobotError(f"{self.arm} {name} returned an invalid frame: {exc}") from exc

    def _ready(self, command: str) -> None:
        """The arm accepts ``command`` only when enabled and homed (else it drops it)."""
        try:
            state, homed = self.client.operating_state(), self.client.is_homed()
        except Exception as exc:
            raise RobotError(f"{self.arm} operating state unavailable: {exc}") from exc
        if state != "ENABLED" or not homed:
            raise RobotError(
                f"{self.arm} {command} refused: the arm is {state}"
                f"{'' if homed else ' and not homed'} (enable and home it first)"
            )

    def measured_cp(self) -> np.ndarray:
        """Measured ``base_from_tip`` (4×4, m). Raises RobotError when stale or invalid."""
        return self._read("measured_cp")[0]

    def measured_cp_stamped(self) -> tuple[np.ndarray, float]:
        """Measured ``base_from_tip`` (4×4, m) and its timestamp (s, ROS time). Raises
        RobotError when stale or invalid."""
        return self._read("measured_cp")

    def setpoint_cp(self) -> np.ndarray:
        """Setpoint ``base_from_tip`` (4×4, m). Raises RobotError when stale or invalid."""
        return self._read("setpoint_cp")[0]

    def servo_cp(self, base_from_tip: ArrayLike) -> None:
        """Send one setpoint (4×4, m) via the client's ``servo_cp``; RobotError if the arm is not
        enabled and homed or the client fails."""
        frame = pose_to_kdl(as_pose(base_from_tip, "base_from_tip"), self._frame_module())
        self._ready("servo_cp")
        try:
            self.client.servo_cp(frame)
        except Exception as exc:
            raise RobotError(f"{self.arm} servo_cp failed: {exc}") from exc

    def move_cp(self, base_from_tip: ArrayLike) -> DvrkMoveHandle:
        """Start the arm's planned trajectory to ``base_from_tip`` (4×4, m); RobotError if the
        arm is not enabled and homed or the client fails."""
        frame = pose_to_kdl(as_pose(base_from_tip, "base_from_tip"), self._frame_module())
        self._ready("move_cp")
        try:
            handle = self.client.move_cp(frame)
        except Exception as exc:
            raise RobotError(f"{self.arm} move_cp failed: {exc}") from exc
        return DvrkMoveHandle(handle, self.arm)

    def hold(self) -> None:
        """Hold the arm where it is (client ``hold``); RobotError if the arm is not enabled and
        homed or the client fails."""
        self._ready("hold")
        try:
            self.client.hold()
        except Exception as exc:
            raise RobotError(f"{self.arm} hold failed: {exc}") from exc

    def describe(self) -> dict[str, Any]:
        """What logs record about this arm."""
        return {"type": "DvrkPSM", "arm": self.arm}

    def __repr__(self) -> str:
        return f"DvrkPSM(arm={self.arm!r})"


def _parameters(function: Any) -> set[str]:
    """The names a callable takes (empty when it has no inspectable signature)."""
    try:
        return set(inspect.signature(function).parameters)
    except (TypeError, ValueError):
        return set()


def _connect(psm_class: Any, ral: Any, arm: str, connection_timeout: float) -> Any:
    """``dvrk.psm`` built with the keyword its version takes, the layer spun (ROS 2 runs
    callbacks only then) and the topics checked within ``connection_timeout`` (s)."""
    names = _parameters(psm_class)
    try:
        if "connection_timeout" in names:  # dvrk_python 2.4
            client = psm_class(ral, arm, connection_timeout=connection_timeout)
        else:  # 2.3: its own expected_interval default (the arm's 10 ms)
            client = psm_class(ral, arm)
    except Exception as exc:
        raise RobotError(f"could not build the dVRK client for {arm}: {exc}") from exc
    try:
        ral.spin()
        ral.check_connections(connection_timeout)
    except TimeoutError as exc:
        raise RobotError(
            f"the dVRK arm {arm} did not connect within {connection_timeout} s: {exc} "
            "(is the dVRK console running, and the arm name right?)"
        ) from exc
    except Exception as exc:
        raise RobotError(f"could not connect to the dVRK arm {arm}: {exc}") from exc
    return client


class DvrkMoveHandle:
    """Wraps the client's move handle (``wait(is_busy=False, timeout=30.0)``,
    ``is_busy(timeout=30.0)``)."""

    def __init__(self, handle: Any, arm: str) -> None:
        self._handle = handle
        self._arm = arm
        self._done = False

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the move ends (True); ``timeout`` (s) defaults to the client's 30 s.

        Raises:
            RobotError: the move did not end within the timeout (the client returns False), or
                the client fails.
        """
        try:
            result = self._handle.wait() if timeout is None else self._handle.wait(timeout=timeout)
        except Exception as exc:
            raise RobotError(f"{self._arm} move_cp wait failed: {exc}") from exc
        if result is False:
            limit = "the client's timeout" if timeout is None else f"{timeout} s"
            raise RobotError(f"{self._arm} move_cp did not finish within {limit}")
        self._done = True
        return True

    def is_busy(self) -> bool:
        """True while the move runs (the client's ``is_busy`` when it has one); RobotError if
        the client fails, including its ``RuntimeWarning`` when asked past its timeout."""
        busy = getattr(self._handle, "is_busy", None)
        if busy is None:
            return not self._done
        try:
            return bool(busy())
        except Exception as exc:
            raise RobotError(f"{self._arm} move_cp is_busy failed: {exc}") from exc
