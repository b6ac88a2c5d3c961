"""The PSM protocol: the crtk command names over 4×4 numpy poses (DESIGN.md §5).

Poses are ``base_from_tip`` (the tool tip in the arm's base frame, or in the camera frame when the
arm's base frame is set to the camera), 4×4 float64, metres. Anything with these methods can be
driven by :class:`medic.psm.CommandStream`: :class:`medic.psm.SimulatedPSM`,
:class:`medic.psm.DvrkPSM`, or a user's own adapter.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["PSM", "MoveHandle"]


@runtime_checkable
class MoveHandle(Protocol):
    """What ``move_cp`` returns: a planned motion that can be waited for."""

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the motion ends or ``timeout`` (s) passes; True when it ended."""
        ...

    def is_busy(self) -> bool:
        """True while the motion is still running."""
        ...


@runtime_checkable
class PSM(Protocol):
    """A patient-side manipulator with crtk-style Cartesian commands.

    Errors: stale state or a failed command raise :class:`medic.RobotError`; a pose that is not a
    finite rigid transform raises :class:`medic.ParameterError`.
    """

    def measured_cp(self) -> np.ndarray:
        """Measured ``base_from_tip`` (4×4, m)."""
        ...

    def measured_cp_stamped(self) -> tuple[np.ndarray, float]:
        """Measured ``base_from_tip`` (4×4, m) and the time it was measured (s, arm's clock)."""
        ...

    def setpoint_cp(self) -> np.ndarray:
        """Current setpoint ``base_from_tip`` (4×4, m)."""
        ...

    def servo_cp(self, base_from_tip: ArrayLike) -> None:
        """Stream one setpoint; it must be reachable within one arm tick."""
        ...

    def move_cp(self, base_from_tip: ArrayLike) -> MoveHandle:
        """Plan and start a trajectory to ``base_from_tip``; returns a handle to wait on."""
        ...

    def hold(self) -> None:
        """Stop and hold the current position."""
        ...
