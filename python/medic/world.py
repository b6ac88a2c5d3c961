"""The simulated world's fixed set-up (DESIGN.md §7). For now: the stereo endoscope's left eye."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from medic._core import Camera

__all__ = ["endoscope"]


def endoscope(
    target: ArrayLike,
    *,
    width: int = 640,
    height: int = 480,
    distance: float = 0.10,
    tilt_deg: float = 10.0,
) -> Camera:
    """The §7 endoscope's left eye: ``distance`` m from ``target`` (3,) m, looking down, tilted
    ``tilt_deg`` across the groove (the eye moves toward +x), image rows along world −y;
    f = 560 px at 640 px width (the same field of view at any size), principal point centred."""
    f = 560.0 * width / 640
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    target = np.asarray(target, dtype=np.float64)
    tilt = np.radians(tilt_deg)
    eye = target + distance * np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    return Camera.look_at(eye, target, [0.0, 1.0, 0.0], K, width, height)
