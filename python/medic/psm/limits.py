"""Safety limits of the command stream and the pure checks behind each refusal.

Lengths in metres, times in seconds; positions are in the world frame (the frame the caller
commands in, see :class:`medic.psm.CommandStream`). A check returns a :class:`Violation` naming the
limit, or None; the stream turns a violation into a held arm, a recorded refusal and a
:class:`medic.SafetyViolation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from medic._core import ParameterError

__all__ = ["SafetyLimits", "Violation"]


@dataclass(frozen=True)
class Violation:
    """A broken limit: its name (e.g. ``"per-step"``) and a message with the limit and value."""

    limit: str
    message: str


@dataclass(frozen=True)
class SafetyLimits:
    """Limits enforced on every command; None disables one.

    Attributes:
        max_step: largest displacement of one control step, ``CommandStream.step`` (m).
        max_tick: largest distance between consecutive ``servo_cp`` setpoints (m).
        max_speed: largest commanded tip speed, per tick (m/s).
        workspace: ``(lo, hi)`` corners (3,) of an axis-aligned box (m, world frame) that every
            target must stay inside.
        max_displacement: largest distance of a target from the contact point (m, world frame);
            applies once the stream has a contact point (``CommandStream.mark_contact``).
        watchdog: longest caller silence (s) before the stream holds the arm.
    """

    max_step: float | None = 0.8e-3
    max_tick: float | None = 0.2e-3
    max_speed: float | None = 0.02
    workspace: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    max_displacement: float | None = None
    watchdog: float | None = 0.5

    def __post_init__(self) -> None:
        for name in ("max_step", "max_tick", "max_speed", "max_displacement", "watchdog"):
            value = getattr(self, name)
            if value is None:
                continue
            value = float(value)
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"SafetyLimits.{name} must be positive and finite or None")
            object.__setattr__(self, name, value)
        if self.workspace is not None:
            object.__setattr__(self, "workspace", _box(self.workspace))

    def to_dict(self) -> dict[str, Any]:
        """The limits as plain JSON values (m, m/s, s)."""
        box = None if self.workspace is None else [list(c) for c in self.workspace]
        return {
            "max_step": self.max_step,
            "max_tick": self.max_tick,
            "max_speed": self.max_speed,
            "workspace": box,
            "max_displacement": self.max_displacement,
            "watchdog": self.watchdog,
        }

    def check_step(self, dp_world: np.ndarray) -> Violation | None:
        """The per-step limit on one control step ``dp_world`` (3,) (m)."""
        size = float(np.linalg.norm(dp_world))
        if self.max_step is not None and size > self.max_step:
            return Violation(
                "per-step",
                f"per-step limit {_mm(self.max_step)} mm exceeded: {size * 1e3:.2f} mm",
            )
        return None

    def check_tick(self, increment: float, interval: float) -> Violation | None:
        """Per-tick and speed limits on one setpoint ``increment`` (m) after ``interval`` (s)."""
        if self.max_tick is not None and increment > self.max_tick * (1.0 + 1e-9):
            return Violation(
                "per-tick",
                f"per-tick limit {_mm(self.max_tick)} mm exceeded: {increment * 1e3:.3f} mm",
            )
        speed = increment / interval
        if self.max_speed is not None and speed > self.max_speed * (1.0 + 1e-9):
            return Violation(
                "speed",
                f"speed limit {_mm(self.max_speed)} mm/s exceeded: {speed * 1e3:.2f} mm/s",
            )
        return None

    def check_target(
        self, p_world: np.ndarray, contact_world: np.ndarray | None
    ) -> Violation | None:
        """Workspace box and total displacement from ``contact_world`` for a target (m)."""
        if self.workspace is not None:
            lo, hi = (np.asarray(c) for c in self.workspace)
            if np.any(p_world < lo) or np.any(p_world > hi):
                return Violation(
                    "workspace",
                    f"workspace box limit exceeded: target {_mm_vec(p_world)} mm is outside "
                    f"{_mm_vec(lo)} .. {_mm_vec(hi)} mm (world frame)",
                )
        if self.max_displacement is not None and contact_world is not None:
            distance = float(np.linalg.norm(p_world - contact_world))
            if distance > self.max_displacement:
                return Violation(
                    "total-displacement",
                    f"total-displacement limit {_mm(self.max_displacement)} mm from contact "
                    f"exceeded: {distance * 1e3:.2f} mm",
                )
        return None

    def check_watchdog(self, silent_for: float) -> Violation | None:
        """The watchdog on a caller silent for ``silent_for`` (s)."""
        if self.watchdog is not None and silent_for > self.watchdog:
            return Violation(
                "watchdog",
                f"watchdog limit {self.watchdog:g} s exceeded: caller silent for "
                f"{silent_for:.3f} s",
            )
        return None


def _box(workspace: Any) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    try:
        lo, hi = (np.asarray(c, dtype=float).reshape(3) for c in workspace)
    except (TypeError, ValueError) as exc:
        raise ParameterError("SafetyLimits.workspace must be (lo, hi), two (3,) corners") from exc
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
        raise ParameterError("SafetyLimits.workspace needs finite corners with lo < hi")
    return (
        (float(lo[0]), float(lo[1]), float(lo[2])),
        (float(hi[0]), float(hi[1]), float(hi[2])),
    )


def _mm(value: float) -> str:
    return f"{value * 1e3:g}"


def _mm_vec(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v * 1e3:.2f}" for v in p) + ")"
