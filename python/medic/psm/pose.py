"""Rigid poses as 4×4 numpy arrays (metres), and converters to and from PyKDL frames.

A pose named ``a_from_b`` maps coordinates in frame b to frame a: ``x_a = a_from_b @ x_b`` for
homogeneous points; ``base_from_tip`` is the tool tip in the arm's base frame (crtk ``_cp``),
``base_from_world`` the world (table / phantom) frame in the arm's base frame.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from medic._core import ParameterError, RobotError

__all__ = [
    "as_pose",
    "import_kdl",
    "interpolate_rotation",
    "invert_pose",
    "make_pose",
    "pose_from_kdl",
    "pose_to_kdl",
    "rotation_angle",
]

_ORTHONORMAL_TOL = 1e-6


def make_pose(
    rotation: ArrayLike | None = None, translation: ArrayLike | None = None
) -> np.ndarray:
    """4×4 pose from a 3×3 ``rotation`` (default I) and a (3,) ``translation`` (m, default 0)."""
    pose = np.eye(4)
    if rotation is not None:
        pose[:3, :3] = np.asarray(rotation, dtype=float).reshape(3, 3)
    if translation is not None:
        pose[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return as_pose(pose)


def as_pose(pose: ArrayLike, name: str = "pose") -> np.ndarray:
    """``pose`` as a new float64 (4, 4) array, checked to be a finite rigid transform.

    Raises:
        ParameterError: wrong shape, non-finite entries, a bottom row other than (0, 0, 0, 1), or a
            rotation block that is not orthonormal with determinant +1 (tolerance 1e-6).
    """
    try:
        array = np.array(pose, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a 4×4 array of numbers: {exc}") from exc
    if array.shape != (4, 4):
        raise ParameterError(f"{name} must be 4×4, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"{name} has non-finite entries")
    if not np.allclose(array[3], (0.0, 0.0, 0.0, 1.0), rtol=0.0, atol=1e-12):
        raise ParameterError(f"{name} bottom row must be (0, 0, 0, 1), got {array[3].tolist()}")
    rotation = array[:3, :3]
    error = np.abs(rotation.T @ rotation - np.eye(3)).max()
    if error > _ORTHONORMAL_TOL or np.linalg.det(rotation) < 0.0:
        raise ParameterError(f"{name} rotation block is not a rotation (|RᵀR − I| = {error:.2e})")
    return array


def invert_pose(a_from_b: ArrayLike) -> np.ndarray:
    """``b_from_a`` for a rigid ``a_from_b`` (exact transpose-based inverse)."""
    pose = as_pose(a_from_b, "a_from_b")
    inverse = np.eye(4)
    inverse[:3, :3] = pose[:3, :3].T
    inverse[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return inverse


def rotation_angle(rotation: ArrayLike) -> float:
    """Angle (rad, in [0, π]) of a 3×3 rotation, e.g. of ``R_a.T @ R_b`` for their difference."""
    r = np.asarray(rotation, dtype=float)
    cosine = (np.trace(r) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, cosine)))


def interpolate_rotation(r0: ArrayLike, r1: ArrayLike, s: float) -> np.ndarray:
    """Rotation a fraction ``s`` ∈ [0, 1] of the way from ``r0`` to ``r1`` (slerp, shortest arc)."""
    q0 = _quaternion(np.asarray(r0, dtype=float))
    q1 = _quaternion(np.asarray(r1, dtype=float))
    if np.dot(q0, q1) < 0.0:
        q1 = -q1
    cosine = min(1.0, float(np.dot(q0, q1)))
    angle = math.acos(cosine)
    if angle < 1e-9:
        q = q0 + s * (q1 - q0)
    else:
        q = (math.sin((1.0 - s) * angle) * q0 + math.sin(s * angle) * q1) / math.sin(angle)
    return _rotation(q / np.linalg.norm(q))


def _quaternion(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    trace = np.trace(r)
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(0.0, 1.0 + r[i, i] - r[j, j] - r[k, k]))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def import_kdl() -> Any:
    """The ``PyKDL`` module, imported on first use.

    Raises:
        RobotError: PyKDL is not installed (it comes with ROS: ``python3-pykdl`` on Ubuntu, or the
            ``orocos-kdl`` / ``python_orocos_kdl`` package of the ROS distribution).
    """
    try:
        import PyKDL
    except ImportError as exc:
        raise RobotError(
            "PyKDL is not installed: install the ROS package python3-pykdl "
            "(apt install python3-pykdl, or ros-<distro>-python-orocos-kdl) "
            "to convert poses for the dVRK client"
        ) from exc
    return PyKDL


def pose_from_kdl(frame: Any) -> np.ndarray:
    """4×4 pose (m) from a ``PyKDL.Frame`` (or any object with ``M[i, j]`` and ``p[i]``)."""
    pose = np.eye(4)
    for i in range(3):
        for j in range(3):
            pose[i, j] = frame.M[i, j]
        pose[i, 3] = frame.p[i]
    return as_pose(pose, "frame")


def pose_to_kdl(pose: ArrayLike, kdl: Any = None) -> Any:
    """A ``PyKDL.Frame`` from a 4×4 pose (m); ``kdl`` is the PyKDL module (default: imported).

    Raises:
        ParameterError: ``pose`` is not a finite rigid transform.
        RobotError: PyKDL is needed and not installed.
    """
    array = as_pose(pose)
    kdl = import_kdl() if kdl is None else kdl
    rotation = kdl.Rotation(*(float(v) for v in array[:3, :3].ravel()))
    return kdl.Frame(rotation, kdl.Vector(*(float(v) for v in array[:3, 3])))
