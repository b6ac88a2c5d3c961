"""Point-cloud thinning before registration: one point per occupied voxel."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from medic._core import ParameterError

__all__ = ["voxel_downsample"]


def voxel_downsample(points: ArrayLike, voxel: float) -> np.ndarray:
    """The centroid of the points in each occupied cube of edge ``voxel`` (m) of a grid aligned
    with the world axes and anchored at the cloud's lowest corner: (Q, 3) m, Q ≤ P, rows
    ordered by voxel. Non-finite points are dropped.

    Raises:
        ParameterError: ``voxel`` not finite and > 0, or ``points`` not (P, 3).
    """
    if not (np.isfinite(voxel) and voxel > 0):
        raise ParameterError(f"voxel must be finite and > 0 m, got {voxel}")
    cloud = np.asarray(points, dtype=np.float64)
    if cloud.ndim != 2 or cloud.shape[1] != 3:
        raise ParameterError(f"points must be (P, 3), got shape {cloud.shape}")
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    if len(cloud) == 0:
        return cloud.reshape(0, 3)
    keys = np.floor((cloud - cloud.min(axis=0)) / voxel).astype(np.int64)
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, weights=cloud[:, k]) for k in range(3)], axis=1)
    return sums / counts[:, None]
