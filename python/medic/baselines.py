"""The paper's baselines (§V-A) beside the full method.

* ``no-aps``: the same loop from a fixed assistance point about 1.5 cm from the target instead
  of the APS choice (:func:`default_fixed_point`, or the scene's ``fixed_point``); the
  :class:`medic.Assistant` takes it as ``assist_point``.
* ``hinge``: from the APS point, open loop — the contact point is rotated about the dissection
  line so the hinge opens by ``angle_deg`` in ``steps`` equal steps, with no visual feedback
  (:class:`HingePlan`). The opening direction is the one that widens the model's wedge.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["HingePlan", "default_fixed_point", "rotation_about"]

FIXED_POINT_OFFSET = 0.015
"""How far (m) the ``no-aps`` default point lies from the target's midpoint."""


def default_fixed_point(q1: ArrayLike, q2: ArrayLike) -> np.ndarray:
    """The ``no-aps`` default (3,) m: 1.5 cm from the target's midpoint, horizontally
    perpendicular to it, on the −x side of the line (the paper's hand-picked point "about 1.5 cm
    away"; the loop then uses the visible face nearest to it)."""
    q1, q2 = np.asarray(q1, float), np.asarray(q2, float)
    d = q2 - q1
    across = np.cross([0.0, 0.0, 1.0], d)
    across /= np.linalg.norm(across)
    if across[0] > 0:
        across = -across
    return (q1 + q2) / 2 + FIXED_POINT_OFFSET * across


def rotation_about(axis: ArrayLike, angle: float) -> np.ndarray:
    """Rotation matrix (3×3) of ``angle`` rad about the unit vector ``axis`` (Rodrigues)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


class HingePlan:
    """Open-loop hinge opening: tip positions on the arc about the line q1–q2 through
    ``start`` (3,) m, ``angle_deg`` in total, in ``steps`` equal steps, turning with ``sign``
    (+1 or −1: the right-hand sense about q2 − q1)."""

    def __init__(
        self,
        q1: ArrayLike,
        q2: ArrayLike,
        start: ArrayLike,
        *,
        angle_deg: float,
        steps: int,
        sign: float,
    ) -> None:
        self.q1 = np.asarray(q1, float)
        self.axis = np.asarray(q2, float) - self.q1
        self.start = np.asarray(start, float)
        self.angle = np.radians(angle_deg) * np.sign(sign)
        self.steps = int(steps)

    def position(self, k: int) -> np.ndarray:
        """The tip position (3,) m after ``k`` of the steps."""
        rotation = rotation_about(self.axis, self.angle * k / self.steps)
        return self.q1 + rotation @ (self.start - self.q1)

    def displacement(self, k: int) -> np.ndarray:
        """Δp (3,) m of step ``k`` (1-based)."""
        return self.position(k) - self.position(k - 1)
