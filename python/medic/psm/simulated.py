"""A simulated PSM on an injectable clock: tick, latency and tracking error (DESIGN.md §5).

The arm runs a servo tick every ``tick`` seconds on the clock's time grid (t = k·tick). A command
takes effect at the first tick at or after ``now + latency``; each tick the reached tip position
moves a fraction ``tracking_gain`` of the way to the setpoint position plus ``tracking_offset``
(a constant error, base frame, m), and the reached rotation equals the setpoint rotation. Every
pose the arm reaches is reported to ``on_pose(base_from_tip, t)``: that is where the simulated
world plugs in. The arm advances lazily whenever it is queried or commanded, so on a
:class:`medic.psm.VirtualClock` a run depends only on the calls made and the times they were made.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from medic._core import ParameterError, RobotError
from medic.psm.clock import Clock, VirtualClock
from medic.psm.pose import as_pose, interpolate_rotation, rotation_angle

__all__ = ["SimulatedMoveHandle", "SimulatedPSM"]

PoseCallback = Callable[[np.ndarray, float], None]

_SERVO, _MOVE, _HOLD = "servo_cp", "move_cp", "hold"


class SimulatedPSM:
    """A simulated arm implementing the :class:`medic.psm.PSM` protocol.

    Args:
        on_pose: called as ``on_pose(base_from_tip, t)`` with each new pose the tip reaches
            (4×4 copy, m; t in s on ``clock``).
        base_from_tip: initial setpoint (4×4, m; default identity).
        clock: time source (default: a new :class:`VirtualClock`, exposed as ``self.clock``).
        tick: servo period (s), default 1 ms.
        latency: command latency (s) ≥ 0.
        tracking_gain: fraction in (0, 1] of the remaining position error closed per tick
            (1: each setpoint is reached at the next tick).
        tracking_offset: constant (3,) error of the reached position (m, base frame).
        max_servo_step: a ``servo_cp`` farther than this (m) from the last commanded setpoint is
            not reachable in one tick and raises :class:`medic.RobotError`; None disables.
        move_speed: ``move_cp`` linear speed (m/s).
        move_angular_speed: ``move_cp`` angular speed (rad/s).
    """

    def __init__(
        self,
        on_pose: PoseCallback | None = None,
        *,
        base_from_tip: ArrayLike | None = None,
        clock: Clock | None = None,
        tick: float = 1e-3,
        latency: float = 0.0,
        tracking_gain: float = 1.0,
        tracking_offset: ArrayLike = (0.0, 0.0, 0.0),
        max_servo_step: float | None = 1e-3,
        move_speed: float = 0.01,
        move_angular_speed: float = 0.5,
    ) -> None:
        self.on_pose = on_pose
        self.clock: Clock = VirtualClock() if clock is None else clock
        self.tick = _positive(tick, "tick")
        self.latency = _non_negative(latency, "latency")
        gain = float(tracking_gain)
        if not 0.0 < gain <= 1.0:
            raise ParameterError(f"tracking_gain must be in (0, 1], got {tracking_gain}")
        self.tracking_gain = gain
        offset = np.asarray(tracking_offset, dtype=float).reshape(-1)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ParameterError("tracking_offset must be 3 finite numbers (m)")
        self.tracking_offset = offset
        self.max_servo_step = (
            None if max_servo_step is None else _positive(max_servo_step, "max_servo_step")
        )
        self.move_speed = _positive(move_speed, "move_speed")
        self.move_angular_speed = _positive(move_angular_speed, "move_angular_speed")

        start = np.eye(4) if base_from_tip is None else as_pose(base_from_tip, "base_from_tip")
        self._lock = threading.RLock()
        self._advancing = False
        self._k = self._tick_index(self.clock.now())
        self._setpoint = start.copy()
        self._reached = start.copy()
        self._reached[:3, 3] += self.tracking_offset
        self._last_commanded = start.copy()
        self._pending: deque[tuple[float, str, np.ndarray | None, int]] = deque()
        self._trajectory: tuple[float, np.ndarray, np.ndarray, float, int] | None = None
        self._move_ids = 0
        self._pending_moves: set[int] = set()

    # -- queries -----------------------------------------------------------------------------

    def measured_cp(self) -> np.ndarray:
        """Reached ``base_from_tip`` (4×4, m) at the latest tick."""
        return self.measured_cp_stamped()[0]

    def measured_cp_stamped(self) -> tuple[np.ndarray, float]:
        """Reached ``base_from_tip`` (4×4, m) and the time of the latest tick (s)."""
        with self._lock:
            self._advance()
            return self._reached.copy(), self._k * self.tick

    def setpoint_cp(self) -> np.ndarray:
        """The setpoint ``base_from_tip`` in effect at the latest tick (4×4, m)."""
        with self._lock:
            self._advance()
            return self._setpoint.copy()

    @property
    def time(self) -> float:
        """Time of the latest simulated tick (s)."""
        return self._k * self.tick

    def describe(self) -> dict[str, Any]:
        """The arm's parameters, as recorded in logs and used by replay."""
        return {
            "type": "SimulatedPSM",
            "tick": self.tick,
            "latency": self.latency,
            "tracking_gain": self.tracking_gain,
            "tracking_offset": self.tracking_offset.tolist(),
            "max_servo_step": self.max_servo_step,
            "move_speed": self.move_speed,
            "move_angular_speed": self.move_angular_speed,
        }

    # -- commands ----------------------------------------------------------------------------

    def servo_cp(self, base_from_tip: ArrayLike) -> None:
        """Queue a setpoint (4×4, m) that takes effect after the latency.

        Raises:
            ParameterError: not a finite rigid transform.
            RobotError: farther than ``max_servo_step`` from the last commanded setpoint.
        """
        pose = as_pose(base_from_tip, "base_from_tip")
        with self._lock:
            self._advance()
            jump = float(np.linalg.norm(pose[:3, 3] - self._last_commanded[:3, 3]))
            if self.max_servo_step is not None and jump > self.max_servo_step:
                raise RobotError(
                    f"servo_cp setpoint not reachable in one tick: {jump * 1e3:.3f} mm from the "
                    f"last setpoint, more than max_servo_step {self.max_servo_step * 1e3:g} mm"
                )
            self._last_commanded = pose.copy()
            self._queue(_SERVO, pose)

    def move_cp(self, base_from_tip: ArrayLike) -> SimulatedMoveHandle:
        """Start a straight-line trajectory to ``base_from_tip`` (4×4, m) at the move speeds."""
        pose = as_pose(base_from_tip, "base_from_tip")
        with self._lock:
            self._advance()
            self._move_ids += 1
            self._last_commanded = pose.copy()
            self._pending_moves.add(self._move_ids)
            self._queue(_MOVE, pose, self._move_ids)
            return SimulatedMoveHandle(self, self._move_ids)

    def hold(self) -> None:
        """After the latency: cancel any trajectory and hold the position reached then."""
        with self._lock:
            self._advance()
            self._last_commanded = self._setpoint.copy()
            self._queue(_HOLD, None)

    # -- simulation --------------------------------------------------------------------------

    def _tick_index(self, t: float) -> int:
        return math.floor(t / self.tick + 1e-9)

    def _queue(self, op: str, pose: np.ndarray | None, move_id: int = 0) -> None:
        self._pending.append((self.clock.now() + self.latency, op, pose, move_id))

    def _move_busy(self, move_id: int) -> bool:
        with self._lock:
            self._advance()
            active = self._trajectory is not None and self._trajectory[4] == move_id
            return active or move_id in self._pending_moves

    def _settled(self) -> bool:
        target = self._setpoint[:3, 3] + self.tracking_offset
        return bool(np.array_equal(self._reached[:3, 3], target)) and bool(
            np.array_equal(self._reached[:3, :3], self._setpoint[:3, :3])
        )

    def _advance(self) -> None:
        """Run the servo ticks up to the clock's now."""
        if self._advancing:
            return
        self._advancing = True
        try:
            k_now = self._tick_index(self.clock.now())
            while self._k < k_now:
                if not self._pending and self._trajectory is None and self._settled():
                    self._k = k_now
                    break
                self._k += 1
                self._run_tick(self._k * self.tick)
        finally:
            self._advancing = False

    def _run_tick(self, t: float) -> None:
        while self._pending and self._pending[0][0] <= t + 1e-12:
            _, op, pose, move_id = self._pending.popleft()
            self._apply(op, pose, move_id, t)
        if self._trajectory is not None:
            t0, start, goal, duration, _ = self._trajectory
            s = min(1.0, (t - t0) / duration)
            self._setpoint = _blend(start, goal, s)
            if s >= 1.0:
                self._trajectory = None
        target = self._setpoint[:3, 3] + self.tracking_offset
        position = self._reached[:3, 3] + self.tracking_gain * (target - self._reached[:3, 3])
        if np.linalg.norm(target - position) < 1e-12:
            position = target
        reached = self._setpoint.copy()
        reached[:3, 3] = position
        if not np.array_equal(reached, self._reached):
            self._reached = reached
            if self.on_pose is not None:
                self.on_pose(reached.copy(), t)

    def _apply(self, op: str, pose: np.ndarray | None, move_id: int, t: float) -> None:
        if self._trajectory is not None:
            self._pending_moves.discard(self._trajectory[4])
            self._trajectory = None
        if op == _SERVO:
            assert pose is not None
            self._setpoint = pose
        elif op == _MOVE:
            assert pose is not None
            self._pending_moves.discard(move_id)
            start = self._setpoint.copy()
            distance = float(np.linalg.norm(pose[:3, 3] - start[:3, 3]))
            angle = rotation_angle(start[:3, :3].T @ pose[:3, :3])
            duration = max(distance / self.move_speed, angle / self.move_angular_speed, self.tick)
            # the trajectory's first sample is at the next tick, so start it one tick back
            self._trajectory = (t - self.tick, start, pose, duration, move_id)
        else:
            held = self._reached.copy()
            held[:3, 3] -= self.tracking_offset
            self._setpoint = held

    def __repr__(self) -> str:
        return (
            f"SimulatedPSM(tick={self.tick}, latency={self.latency}, "
            f"tracking_gain={self.tracking_gain}, t={self.time:.6f})"
        )


class SimulatedMoveHandle:
    """Handle of a :meth:`SimulatedPSM.move_cp` motion; waits on the arm's clock."""

    def __init__(self, psm: SimulatedPSM, move_id: int) -> None:
        self._psm = psm
        self._id = move_id

    def is_busy(self) -> bool:
        """True until the trajectory has ended or was cancelled by a later command."""
        return self._psm._move_busy(self._id)

    def wait(self, timeout: float | None = None) -> bool:
        """Sleep on the arm's clock, a tick at a time, until the motion ends or ``timeout`` (s)."""
        clock = self._psm.clock
        deadline = None if timeout is None else clock.now() + timeout
        while self.is_busy():
            if deadline is not None and clock.now() >= deadline:
                return False
            clock.sleep(self._psm.tick)
        return True


def _blend(start: np.ndarray, goal: np.ndarray, s: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = interpolate_rotation(start[:3, :3], goal[:3, :3], s)
    pose[:3, 3] = start[:3, 3] + s * (goal[:3, 3] - start[:3, 3])
    if s >= 1.0:
        pose = goal.copy()
    return pose


def _positive(value: float, name: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ParameterError(f"{name} must be a positive finite number, got {value}")
    return value


def _non_negative(value: float, name: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ParameterError(f"{name} must be a non-negative finite number, got {value}")
    return value
