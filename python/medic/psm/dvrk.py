"""Adapter from the dVRK Python client (crtk conventions) to the :class:`medic.psm.PSM` protocol.

The client is imported lazily, only when a :class:`DvrkPSM` is built without an explicit
``client``: ``crtk`` (crtk_python_client) and ``dvrk`` (dvrk_python), both from a sourced dVRK ROS
workspace, plus ``PyKDL``. Calls map 1:1 to the client's ``measured_cp`` / ``setpoint_cp`` (a
PyKDL frame and a timestamp, ``TimeoutError`` when stale), ``servo_cp``, ``move_cp`` (a handle
with ``wait()``) and ``hold``; poses are ``base_from_tip`` in the arm's base frame (or the camera
when the arm's base frame is set to it), metres.
"""

from __future__ import annotations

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
        ral: the crtk ROS abstraction layer (``crtk.ral("node_name")``); unused with ``client``.
        arm: arm name, e.g. ``"PSM1"``.
        client: an already built client object (``dvrk.psm(ral, arm)`` or a test double with the
            same methods); when given, nothing is imported.
        kdl: the PyKDL module (or a stand-in with ``Frame``, ``Rotation``, ``Vector``); default
            imported on first use.
        expected_interval: the client's expected state period (s); the arm publishes at ~100 Hz.

    Raises:
        RobotError: ``crtk`` / ``dvrk`` / ``PyKDL`` are not installed, naming what to install.
    """

    def __init__(
        self,
        ral: Any = None,
        arm: str = "PSM1",
        *,
        client: Any = None,
        kdl: Any = None,
        expected_interval: float = 0.01,
    ) -> None:
        self.arm = str(arm)
        if client is None:
            try:
                import crtk  # noqa: F401
                import dvrk
            except ImportError as exc:
                raise RobotError(f"{_INSTALL} (import failed: {exc})") from exc
            self._kdl = import_kdl() if kdl is None else kdl
            try:
                client = dvrk.psm(ral, self.arm, expected_interval=expected_interval)
            except Exception as exc:
                raise RobotError(f"could not connect to the dVRK arm {self.arm}: {exc}") from exc
        else:
            self._kdl = kdl
        self.client = client
        """The wrapped crtk client (for enable, home, jaw and other calls not mapped here)."""

    def _frame_module(self) -> Any:
        if self._kdl is None:
            self._kdl = import_kdl()
        return self._kdl

    def _call(self, name: str, **kwargs: Any) -> Any:
        try:
            return getattr(self.client, name)(**kwargs)
        except TimeoutError as exc:
            raise RobotError(f"{self.arm} {name} is stale: {exc}") from exc
        except Exception as exc:
            raise RobotError(f"{self.arm} {name} failed: {exc}") from exc

    def _read(self, name: str, *, stamped: bool = False) -> tuple[np.ndarray, float | None]:
        result = self._call(name)
        if stamped and not _is_pair(result):
            # crtk ≤ 1.2 returns the frame alone unless asked for `extra`
            result = self._call(name, extra=True)
        stamp: float | None = None
        if _is_pair(result):
            result, stamp = result
            stamp = float(stamp)
            if not math.isfinite(stamp):
                raise RobotError(f"{self.arm} {name} returned a non-finite timestamp")
        try:
            return pose_from_kdl(result), stamp
        except Exception as exc:
            raise RobotError(f"{self.arm} {name} returned an invalid frame: {exc}") from exc

    def measured_cp(self) -> np.ndarray:
        """Measured ``base_from_tip`` (4×4, m). Raises RobotError when stale."""
        return self._read("measured_cp")[0]

    def measured_cp_stamped(self) -> tuple[np.ndarray, float]:
        """Measured ``base_from_tip`` (4×4, m) and the client's timestamp (s, ROS time).

        Works with clients returning ``(frame, t)`` and with older ones that return the frame
        alone unless called with ``extra=True``. Raises RobotError when stale or unstamped.
        """
        pose, stamp = self._read("measured_cp", stamped=True)
        if stamp is None:
            raise RobotError(f"{self.arm} measured_cp gave no timestamp")
        return pose, stamp

    def setpoint_cp(self) -> np.ndarray:
        """Setpoint ``base_from_tip`` (4×4, m). Raises RobotError when stale."""
        return self._read("setpoint_cp")[0]

    def servo_cp(self, base_from_tip: ArrayLike) -> None:
        """Send one setpoint (4×4, m) via the client's ``servo_cp``; RobotError if it fails."""
        frame = pose_to_kdl(as_pose(base_from_tip, "base_from_tip"), self._frame_module())
        try:
            self.client.servo_cp(frame)
        except Exception as exc:
            raise RobotError(f"{self.arm} servo_cp failed: {exc}") from exc

    def move_cp(self, base_from_tip: ArrayLike) -> DvrkMoveHandle:
        """Start the arm's planned trajectory to ``base_from_tip`` (4×4, m); RobotError if the
        client fails."""
        frame = pose_to_kdl(as_pose(base_from_tip, "base_from_tip"), self._frame_module())
        try:
            handle = self.client.move_cp(frame)
        except Exception as exc:
            raise RobotError(f"{self.arm} move_cp failed: {exc}") from exc
        return DvrkMoveHandle(handle, self.arm)

    def hold(self) -> None:
        """Hold the arm where it is (client ``hold``); RobotError if the client fails."""
        try:
            self.client.hold()
        except Exception as exc:
            raise RobotError(f"{self.arm} hold failed: {exc}") from exc

    def describe(self) -> dict[str, Any]:
        """What logs record about this arm."""
        return {"type": "DvrkPSM", "arm": self.arm}

    def __repr__(self) -> str:
        return f"DvrkPSM(arm={self.arm!r})"


def _is_pair(value: Any) -> bool:
    return isinstance(value, (tuple, list)) and len(value) == 2


class DvrkMoveHandle:
    """Wraps the client's move handle (``wait(is_busy=False, timeout=30.0)``)."""

    def __init__(self, handle: Any, arm: str) -> None:
        self._handle = handle
        self._arm = arm
        self._done = False

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the move ends or ``timeout`` (s, default the client's); True if it ended.
        RobotError if the client fails."""
        try:
            result = self._handle.wait() if timeout is None else self._handle.wait(timeout=timeout)
        except Exception as exc:
            raise RobotError(f"{self._arm} move_cp wait failed: {exc}") from exc
        self._done = result is None or bool(result)
        return self._done

    def is_busy(self) -> bool:
        """True while the move runs (the client's ``is_busy`` when it has one); RobotError if
        the client fails."""
        busy = getattr(self._handle, "is_busy", None)
        if busy is None:
            return not self._done
        try:
            return bool(busy())
        except Exception as exc:
            raise RobotError(f"{self._arm} move_cp is_busy failed: {exc}") from exc
