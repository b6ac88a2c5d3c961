"""The command stream: control steps in the world frame → paced, limited servo_cp setpoints.

:class:`CommandStream` sits between the controller and a :class:`medic.psm.PSM`. Each call
(``step``, ``move_to``, ``servo``) names a tip position in the world frame (m); the stream maps it
to the arm's base frame with ``base_from_world``, keeps the tip orientation it found at the first
command, splits the motion into ``servo_cp`` setpoints no farther apart than one tick allows
(``SafetyLimits.max_tick`` and ``speed / rate_hz``), and sends them at ``rate_hz`` on its clock,
returning once the last one is sent. Every refusal holds the arm, is recorded, latches the stream
(later commands are refused until :meth:`CommandStream.resume`) and raises
:class:`medic.SafetyViolation` naming the limit (also in its ``limit`` attribute: ``"per-step"``,
``"per-tick"``, ``"speed"``, ``"workspace"``, ``"total-displacement"``, ``"watchdog"``,
``"non-finite"`` or ``"held"``). Every request, setpoint, measurement, hold and
refusal goes to the optional :class:`medic.psm.Recorder`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from medic._core import ParameterError, RobotError, SafetyViolation
from medic.psm.clock import Clock, MonotonicClock
from medic.psm.limits import SafetyLimits, Violation
from medic.psm.pose import as_pose, invert_pose
from medic.psm.protocol import PSM
from medic.psm.recorder import Recorder

__all__ = ["CommandStream"]


class CommandStream:
    """Paced, limited, recorded Cartesian position commands to one arm.

    Args:
        psm: the arm (anything implementing :class:`medic.psm.PSM`).
        limits: the safety limits (default ``SafetyLimits()``).
        rate_hz: setpoint rate (Hz); one setpoint per tick of ``1 / rate_hz`` s.
        base_from_world: pose of the world frame in the arm's base frame (4×4, m; default I).
        clock: time source for pacing and the watchdog (default: ``psm.clock`` when the arm has
            one, as :class:`medic.psm.SimulatedPSM` does, else the monotonic clock).
        recorder: where every command, measurement and refusal is logged (optional).
        speed: interpolation speed (m/s), at most ``limits.max_speed`` (default that limit).
        measure_every: read and record ``measured_cp`` after every n-th setpoint (a dVRK
            publishes its state at about 100 Hz: ``measure_every=2`` at 200 Hz avoids waiting
            for fresh state; a late tick only lowers the speed, never enlarges an increment).
    """

    def __init__(
        self,
        psm: PSM,
        *,
        limits: SafetyLimits | None = None,
        rate_hz: float = 200.0,
        base_from_world: ArrayLike | None = None,
        clock: Clock | None = None,
        recorder: Recorder | None = None,
        speed: float | None = None,
        measure_every: int = 1,
    ) -> None:
        self.psm = psm
        rate = float(rate_hz)
        if not (math.isfinite(rate) and rate > 0.0):
            raise ParameterError(f"rate_hz must be positive and finite, got {rate_hz}")
        self.rate_hz = rate
        self.period = 1.0 / rate
        """Time between setpoints (s)."""
        pose = np.eye(4) if base_from_world is None else base_from_world
        self.base_from_world = as_pose(pose, "base_from_world")
        self.world_from_base = invert_pose(self.base_from_world)
        if clock is None:
            clock = getattr(psm, "clock", None) or MonotonicClock()
        self.clock: Clock = clock
        self.recorder = recorder
        if speed is not None:
            speed = float(speed)
            if not (math.isfinite(speed) and speed > 0.0):
                raise ParameterError(f"speed must be positive and finite, got {speed}")
        self._speed = speed
        if int(measure_every) < 1:
            raise ParameterError(f"measure_every must be ≥ 1, got {measure_every}")
        self.measure_every = int(measure_every)
        self._lock = threading.RLock()
        self._limits = SafetyLimits() if limits is None else limits
        self._check_speed(self._limits)
        self._synced = False
        self._rotation = np.eye(3)
        self._p_base = np.zeros(3)
        self._held: Violation | None = None
        self._contact: np.ndarray | None = None
        self._last_activity: float | None = None
        self._last_send: float | None = None
        self._sends = 0
        self._watchdog_thread: threading.Thread | None = None
        self._watchdog_stop = threading.Event()
        describe = getattr(psm, "describe", None)
        self._record(
            "config",
            rate_hz=self.rate_hz,
            limits=self._limits.to_dict(),
            base_from_world=self.base_from_world,
            speed=self._speed,
            measure_every=self.measure_every,
            psm=describe() if callable(describe) else {"type": type(psm).__name__},
        )

    # -- state -------------------------------------------------------------------------------

    @property
    def limits(self) -> SafetyLimits:
        """The limits in force; assigning new ones records them."""
        return self._limits

    @limits.setter
    def limits(self, limits: SafetyLimits) -> None:
        """Replace the limits (recorded); ParameterError for anything but SafetyLimits or a
        speed above the new max_speed."""
        if not isinstance(limits, SafetyLimits):
            raise ParameterError("limits must be a SafetyLimits")
        self._check_speed(limits)
        with self._lock:
            self._limits = limits
            self._record("limits", limits=limits.to_dict())

    @property
    def held(self) -> bool:
        """True after a refusal, a fault, the watchdog or :meth:`stop`, until :meth:`resume`."""
        return self._held is not None

    @property
    def held_reason(self) -> str | None:
        """Why the stream holds the arm (the refusal's message), or None."""
        return None if self._held is None else self._held.message

    @property
    def contact(self) -> np.ndarray | None:
        """The contact point (3,) (m, world frame) the total-displacement limit counts from."""
        return None if self._contact is None else self._contact.copy()

    def position(self) -> np.ndarray:
        """World-frame position (m) of the last setpoint (read from the arm before the first)."""
        with self._lock:
            self._ensure_synced({"op": "position"})
            return self._to_world(self._p_base)

    def setpoint(self) -> np.ndarray:
        """The last setpoint ``base_from_tip`` (4×4, m)."""
        with self._lock:
            self._ensure_synced({"op": "setpoint"})
            return self._pose(self._p_base)

    def measured_position(self) -> np.ndarray:
        """World-frame position (m) of the arm's measured tip.

        Raises:
            RobotError: the arm failed or timed out (the arm is held).
        """
        with self._lock:
            pose = self._arm(self.psm.measured_cp, {"op": "measured_position"})
        return self._to_world(as_pose(pose, "measured_cp")[:3, 3])

    # -- commands ----------------------------------------------------------------------------

    def step(self, dp_world: ArrayLike, *, duration: float | None = None) -> np.ndarray:
        """Move the tip by ``dp_world`` (3,) (m, world frame); returns the new world position.

        ``duration`` (s) spreads the step over that time instead of moving at ``speed``; the
        per-tick and speed limits then apply to the resulting increments.

        Raises:
            SafetyViolation: any limit (per-step, per-tick, speed, workspace, total displacement,
                watchdog, non-finite, held); the arm is held.
            RobotError: the arm failed or its state is stale; the arm is held.
        """
        dp = _vector(dp_world, "dp_world")
        duration = _duration(duration)
        request = {"op": "step", "dp_world": dp, "duration": duration}
        with self._lock:
            self._begin(request, duration)
            violation = self._limits.check_step(dp)
            if violation is not None:
                self._refuse(violation, request)
            target = self._to_world(self._p_base) + dp
        return self._go(target, duration, request)

    def move_to(self, p_world: ArrayLike, *, duration: float | None = None) -> np.ndarray:
        """Move the tip to ``p_world`` (3,) (m, world frame) in paced setpoints.

        Not subject to the per-step limit (use it for the approach); every other limit applies.
        Raises as :meth:`step`.
        """
        target = _vector(p_world, "p_world")
        duration = _duration(duration)
        request = {"op": "move_to", "p_world": target, "duration": duration}
        with self._lock:
            self._begin(request, duration)
        return self._go(target, duration, request)

    def servo(self, p_world: ArrayLike) -> np.ndarray:
        """Send one setpoint at ``p_world`` (3,) (m, world frame) at the next tick.

        For callers that interpolate themselves: the per-tick and speed limits apply to the jump
        from the last setpoint. Raises as :meth:`step`.
        """
        target = _vector(p_world, "p_world")
        request = {"op": "servo", "p_world": target}
        with self._lock:
            self._begin(request, None)
            self._check_target(target, request)
        self._send(self._to_base(target), request)
        return target.copy()

    def mark_contact(self, p_world: ArrayLike | None = None) -> np.ndarray:
        """Set the contact point (m, world; default the current setpoint) and return it;
        ParameterError for a non-finite point, RobotError when the arm cannot be read."""
        with self._lock:
            if p_world is None:
                self._ensure_synced({"op": "mark_contact"})
                point = self._to_world(self._p_base)
            else:
                point = _vector(p_world, "p_world")
                if not np.all(np.isfinite(point)):
                    raise ParameterError("the contact point must be finite")
            self._contact = point
            self._record("contact", p_world=point)
            return point.copy()

    def clear_contact(self) -> None:
        """Forget the contact point (the total-displacement limit stops applying)."""
        with self._lock:
            self._contact = None
            self._record("contact", p_world=None)

    def heartbeat(self) -> None:
        """Tell the watchdog the caller is alive without moving the arm."""
        with self._lock:
            if self._held is None and self._last_activity is not None:
                self._last_activity = self.clock.now()

    def stop(self) -> None:
        """Hold the arm at once and latch the stream until :meth:`resume`; never raises a refusal.

        Safe to call from another thread (or an ``on_pose`` callback) during a step, which then
        raises :class:`medic.SafetyViolation` before its next setpoint.
        """
        with self._lock:
            self._held = Violation("stop", "stop() was called")
            self._last_activity = None
            self._record("stop")
            self._hold("stop")

    def resume(self) -> None:
        """Clear a hold: re-read the arm's setpoint and orientation, re-arm the watchdog.

        Raises RobotError when the arm cannot be read.
        """
        with self._lock:
            previous = self._held
            self._held = None
            self._synced = False
            self._record("resume", after=None if previous is None else previous.limit)
            self._ensure_synced({"op": "resume"})
            self._last_activity = self.clock.now()

    # -- watchdog ----------------------------------------------------------------------------

    def watchdog_check(self) -> bool:
        """Hold the arm if the caller has been silent longer than ``limits.watchdog``.

        Call it periodically (the simulated world does, on virtual time) or let
        :meth:`start_watchdog` run it. Returns True when it held the arm.
        """
        with self._lock:
            if self._held is not None or self._last_activity is None:
                return False
            violation = self._limits.check_watchdog(self.clock.now() - self._last_activity)
            if violation is None:
                return False
            self._latch(violation, {"op": "watchdog"})
            return True

    def start_watchdog(self, period: float | None = None) -> None:
        """Run :meth:`watchdog_check` every ``period`` s (default a quarter of the limit) on a
        daemon thread sleeping on the stream's clock: for real clocks, not virtual ones;
        ParameterError for a period that is not finite and > 0."""
        if self._watchdog_thread is not None:
            return
        if period is None:
            period = (self._limits.watchdog or 0.5) / 4.0
        period = float(period)
        if not (math.isfinite(period) and period > 0.0):
            raise ParameterError(f"watchdog period must be positive, got {period}")
        self._watchdog_stop.clear()
        thread = threading.Thread(
            target=self._watch, args=(period,), name="medic-psm-watchdog", daemon=True
        )
        self._watchdog_thread = thread
        thread.start()

    def stop_watchdog(self, timeout: float | None = None) -> None:
        """Ask the watchdog thread to end and join it (at most ``timeout`` s of real time)."""
        thread = self._watchdog_thread
        if thread is None:
            return
        self._watchdog_stop.set()
        thread.join(timeout)
        self._watchdog_thread = None

    def close(self) -> None:
        """Stop the watchdog thread (the recorder belongs to the caller and stays open)."""
        self.stop_watchdog()

    def __enter__(self) -> CommandStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _watch(self, period: float) -> None:
        while not self._watchdog_stop.is_set():
            self.clock.sleep(period)
            if self._watchdog_stop.is_set():
                break
            try:
                self.watchdog_check()
            except RobotError:
                pass  # recorded as a fault and latched by _hold

    # -- internals ---------------------------------------------------------------------------

    def _check_speed(self, limits: SafetyLimits) -> None:
        if self._speed is not None and limits.max_speed is not None:
            if self._speed > limits.max_speed:
                raise ParameterError(
                    f"speed {self._speed} m/s exceeds the speed limit {limits.max_speed} m/s"
                )

    def _increment(self) -> float:
        """Largest distance between setpoints the interpolation uses (m)."""
        candidates = []
        if self._limits.max_tick is not None:
            candidates.append(self._limits.max_tick)
        speed = self._speed if self._speed is not None else self._limits.max_speed
        if speed is not None:
            candidates.append(speed * self.period)
        if not candidates:
            raise ParameterError("the stream needs max_tick, max_speed or speed to interpolate")
        return min(candidates)

    def _begin(self, request: dict[str, Any], duration: float | None) -> None:
        """Record a request and refuse it when held, non-finite or after caller silence."""
        self._record("request", **request)
        if self._held is not None:
            self._refuse(
                Violation(
                    "held",
                    f"stream is held ({self._held.limit}: {self._held.message}); call resume()",
                ),
                request,
            )
        for name, value in request.items():
            if isinstance(value, (np.ndarray, float, int)) and not np.all(np.isfinite(value)):
                shown = np.asarray(value, dtype=float).tolist()
                message = f"non-finite command refused: {request['op']} {name} = {shown}"
                self._refuse(Violation("non-finite", message), request)
        if duration is not None and float(duration) <= 0.0:
            raise ParameterError(f"duration must be positive, got {duration}")
        if self._last_activity is not None:
            silent = self.clock.now() - self._last_activity
            violation = self._limits.check_watchdog(silent)
            if violation is not None:
                self._refuse(violation, request)
        self._ensure_synced(request)
        self._last_activity = self.clock.now()

    def _check_target(self, target: np.ndarray, request: dict[str, Any]) -> None:
        violation = self._limits.check_target(target, self._contact)
        if violation is not None:
            self._refuse(violation, request)

    def _go(
        self, target: np.ndarray, duration: float | None, request: dict[str, Any]
    ) -> np.ndarray:
        with self._lock:
            self._check_target(target, request)
            start = self._p_base.copy()
            end = self._to_base(target)
            distance = float(np.linalg.norm(end - start))
            if duration is None:
                count = math.ceil(distance / self._increment() * (1.0 - 1e-12))
            else:
                count = max(1, math.ceil(float(duration) * self.rate_hz - 1e-9))
                if distance > 0.0:
                    violation = self._limits.check_tick(distance / count, self.period)
                    if violation is not None:
                        self._refuse(violation, request)
        for k in range(1, count + 1):
            point = end if k == count else start + (end - start) * (k / count)
            self._send(point, request)
        return self._to_world(self._p_base)

    def _send(self, p_base: np.ndarray, request: dict[str, Any]) -> None:
        """Wait for the next tick, re-check the stream, send one setpoint, maybe measure."""
        if self._last_send is not None:
            self.clock.sleep(self._last_send + self.period - self.clock.now())
        with self._lock:
            if self._held is not None:
                self._refuse(
                    Violation(
                        "held",
                        f"command interrupted: stream is held ({self._held.limit}: "
                        f"{self._held.message}); call resume()",
                    ),
                    request,
                )
            now = self.clock.now()
            interval = self.period if self._last_send is None else now - self._last_send
            increment = float(np.linalg.norm(p_base - self._p_base))
            violation = self._limits.check_tick(increment, max(interval, self.period))
            if violation is not None:
                self._refuse(violation, request)
            pose = self._pose(p_base)
            self._arm(lambda: self.psm.servo_cp(pose), request)
            self._p_base = np.array(p_base, dtype=float)
            self._last_send = now
            self._last_activity = now
            self._sends += 1
            self._record("command", op="servo_cp", pose=pose, p_world=self._to_world(p_base))
            if self._sends % self.measure_every == 0:
                self._measure(request)

    def _measure(self, request: dict[str, Any]) -> None:
        pose, stamp = self._arm(self.psm.measured_cp_stamped, request)
        self._record("measurement", pose=pose, stamp=stamp, p_world=self._to_world(pose[:3, 3]))

    def _ensure_synced(self, request: dict[str, Any]) -> None:
        if self._synced:
            return
        pose = as_pose(self._arm(self.psm.setpoint_cp, request), "setpoint_cp")
        self._rotation = pose[:3, :3].copy()
        self._p_base = pose[:3, 3].copy()
        self._synced = True
        self._record("sync", pose=pose, p_world=self._to_world(self._p_base))
        self._measure(request)

    def _refuse(self, violation: Violation, request: dict[str, Any]) -> NoReturn:
        self._latch(violation, request)
        error = SafetyViolation(violation.message)
        error.limit = violation.limit
        raise error

    def _latch(self, violation: Violation, request: dict[str, Any]) -> None:
        if self._held is None:
            self._held = violation
        self._last_activity = None
        self._record("refusal", limit=violation.limit, message=violation.message, request=request)
        self._hold(violation.limit)

    def _hold(self, reason: str) -> None:
        try:
            self.psm.hold()
        except RobotError as exc:
            self._record("fault", error=str(exc), during="hold")
            raise
        self._record("command", op="hold", reason=reason)

    def _arm(self, call: Callable[[], Any], request: dict[str, Any]) -> Any:
        """``call()`` on the arm; a RobotError or a TimeoutError (as a RobotError) is a fault."""
        try:
            return call()
        except RobotError as exc:
            self._fault(exc, request)
        except TimeoutError as exc:
            self._fault(RobotError(f"the arm timed out: {exc}"), request)

    def _fault(self, error: RobotError, request: dict[str, Any]) -> NoReturn:
        """Record an arm failure, hold, latch, re-raise."""
        self._record("fault", error=str(error), request=request)
        if self._held is None:
            self._held = Violation("fault", str(error))
        self._last_activity = None
        try:
            self._hold("fault")
        except RobotError:
            pass  # already recorded; the original failure is the one to report
        raise error

    def _pose(self, p_base: np.ndarray) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, :3] = self._rotation
        pose[:3, 3] = p_base
        return pose

    def _to_base(self, p_world: np.ndarray) -> np.ndarray:
        return self.base_from_world[:3, :3] @ p_world + self.base_from_world[:3, 3]

    def _to_world(self, p_base: np.ndarray) -> np.ndarray:
        return self.world_from_base[:3, :3] @ p_base + self.world_from_base[:3, 3]

    def _record(self, kind: str, **fields: Any) -> None:
        if self.recorder is not None:
            self.recorder.write(kind, t=self.clock.now(), **fields)

    def __repr__(self) -> str:
        state = "held" if self._held is not None else "ready"
        return f"CommandStream(rate_hz={self.rate_hz:g}, {state}, sends={self._sends})"


def _vector(value: ArrayLike, name: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be 3 numbers (m): {exc}") from exc
    if array.shape != (3,):
        raise ParameterError(f"{name} must be 3 numbers (m), got shape {array.shape}")
    return array


def _duration(duration: float | None) -> float | None:
    if duration is None:
        return None
    try:
        return float(duration)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"duration must be a number of seconds: {exc}") from exc
