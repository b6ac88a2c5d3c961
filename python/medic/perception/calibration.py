"""Stereo calibration data: validation and files (OpenCV FileStorage YAML/XML, JSON).

The convention is OpenCV's (``cv2.stereoCalibrate``): ``K1``, ``K2`` are 3×3 intrinsic matrices
(pixels), ``D1``, ``D2`` distortion coefficients (0, 4, 5, 8, 12 or 14 of them), and ``R``,
``T`` take points from the left camera's frame to the right's: X_right = R · X_left + T (m).
``size`` is (width, height) in pixels and ``world_from_left`` a 4×4 rigid transform (m).

File keys (aliases in brackets): ``K1`` [``M1``, ``cameraMatrix1``], ``D1`` [``distCoeffs1``],
``K2`` [``M2``, ``cameraMatrix2``], ``D2`` [``distCoeffs2``], ``R``, ``T``, the size as ``size``
[``imageSize``] = [width, height] or ``image_width`` + ``image_height``, and optionally
``world_from_left`` (default identity) and ``depth_range`` = [near, far] (m).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from medic._core import GeometryError, ParameterError

__all__ = [
    "StereoCalibration",
    "read_calibration",
    "read_hand_eye",
    "write_calibration",
    "write_hand_eye",
]

_DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)
_ALIASES = {
    "K1": ("K1", "M1", "cameraMatrix1"),
    "D1": ("D1", "distCoeffs1"),
    "K2": ("K2", "M2", "cameraMatrix2"),
    "D2": ("D2", "distCoeffs2"),
    "R": ("R",),
    "T": ("T",),
}


@dataclass(frozen=True)
class StereoCalibration:
    """A validated stereo calibration (OpenCV convention, SI units; see the module docstring)."""

    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    size: tuple[int, int]
    world_from_left: np.ndarray
    depth_range: tuple[float, float]

    @classmethod
    def create(
        cls,
        K1: ArrayLike,
        D1: ArrayLike | None,
        K2: ArrayLike,
        D2: ArrayLike | None,
        R: ArrayLike,
        T: ArrayLike,
        size: ArrayLike,
        world_from_left: ArrayLike,
        depth_range: ArrayLike = (0.03, 0.30),
    ) -> StereoCalibration:
        """Checks and normalises the arrays (float64; D as a flat vector, five zeros for None or
        an empty one; R as 3×3, a Rodrigues 3-vector is accepted).

        Raises:
            GeometryError: a bad K, D, R, T or world_from_left (shape, non-finite, not a
                rotation / rigid transform, zero baseline).
            ParameterError: a bad size or depth_range.
        """
        return cls(
            K1=_intrinsics("K1", K1),
            D1=_distortion("D1", D1),
            K2=_intrinsics("K2", K2),
            D2=_distortion("D2", D2),
            R=_rotation("R", R),
            T=_baseline(T),
            size=_size(size),
            world_from_left=_rigid("world_from_left", world_from_left),
            depth_range=_depth_range(depth_range),
        )

    @property
    def baseline(self) -> float:
        """Distance between the camera centres (m)."""
        return float(np.linalg.norm(self.T))


def read_calibration(path: str | os.PathLike[str]) -> StereoCalibration:
    """Reads a calibration file: ``.json``, or anything OpenCV's FileStorage reads (``.yaml``,
    ``.yml``, ``.xml``). Keys as in the module docstring.

    Raises:
        OSError: the file does not exist.
        ParameterError: it cannot be parsed or a key is missing; GeometryError / ParameterError
            for bad values (see :meth:`StereoCalibration.create`).
    """
    name = os.fspath(path)
    return _from_mapping(_read_mapping(name, "calibration"), name)


def read_hand_eye(path: str | os.PathLike[str]) -> np.ndarray:
    """Reads the hand–eye calibration: the 4×4 rigid pose ``base_from_camera`` (m) of the left
    camera's frame in the arm's base frame, under that key, from ``.json`` or anything OpenCV's
    FileStorage reads.

    Raises:
        OSError: the file does not exist.
        ParameterError: it cannot be parsed or has no ``base_from_camera``.
        GeometryError: the pose is not a 4×4 rigid transform.
    """
    name = os.fspath(path)
    data = _read_mapping(name, "hand-eye")
    if "base_from_camera" not in data:
        raise ParameterError(f"hand-eye file {name!r} has no base_from_camera")
    return _rigid("base_from_camera", data["base_from_camera"])


def write_hand_eye(path: str | os.PathLike[str], base_from_camera: ArrayLike) -> None:
    """Writes ``base_from_camera`` (4×4, m) as :func:`read_hand_eye` reads it.

    Raises:
        GeometryError: not a rigid transform. ParameterError: an unknown extension.
    """
    _write_mapping(
        os.fspath(path), {"base_from_camera": _rigid("base_from_camera", base_from_camera)}
    )


def _read_mapping(name: str, what: str) -> dict[str, Any]:
    """The keys of a JSON object or an OpenCV FileStorage file."""
    if not os.path.isfile(name):
        raise FileNotFoundError(f"no {what} file {name!r}")
    if not name.lower().endswith(".json"):
        return _read_file_storage(name, what)
    try:
        with open(name, encoding="utf-8") as handle:
            data = json.load(handle)
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ParameterError(f"cannot parse {what} file {name!r}: {error}") from error
    if not isinstance(data, dict):
        raise ParameterError(f"{what} file {name!r} must hold a JSON object")
    return data


def _write_mapping(
    name: str, arrays: dict[str, np.ndarray], integers: dict[str, int] | None = None
) -> None:
    """``arrays`` (and ``integers``) as a JSON object or through OpenCV's FileStorage."""
    integers = integers or {}
    if name.lower().endswith(".json"):
        data: dict[str, Any] = {key: value.tolist() for key, value in arrays.items()}
        with open(name, "w", encoding="utf-8") as handle:
            json.dump({**data, **integers}, handle, indent=2)
        return
    if not name.lower().endswith((".yaml", ".yml", ".xml")):
        raise ParameterError(f"unknown file extension (.json, .yaml, .yml, .xml): {name!r}")
    storage = cv2.FileStorage(name, cv2.FILE_STORAGE_WRITE)
    try:
        for key, value in arrays.items():
            storage.write(key, value.reshape(1, -1) if value.ndim == 1 else value)
        for key, number in integers.items():
            storage.write(key, int(number))
    finally:
        storage.release()


def write_calibration(path: str | os.PathLike[str], calibration: StereoCalibration) -> None:
    """Writes ``calibration`` as JSON (``.json``) or through OpenCV's FileStorage (``.yaml``,
    ``.yml``, ``.xml``), with the keys :func:`read_calibration` reads.

    Raises:
        ParameterError: another extension.
    """
    arrays = {
        "K1": calibration.K1,
        "D1": calibration.D1,
        "K2": calibration.K2,
        "D2": calibration.D2,
        "R": calibration.R,
        "T": calibration.T,
        "world_from_left": calibration.world_from_left,
        "depth_range": np.asarray(calibration.depth_range, dtype=np.float64),
    }
    width, height = calibration.size
    _write_mapping(os.fspath(path), arrays, {"image_width": width, "image_height": height})


def _read_file_storage(name: str, what: str) -> dict[str, Any]:
    try:
        storage = cv2.FileStorage(name, cv2.FILE_STORAGE_READ)
    except cv2.error as error:
        raise ParameterError(f"cannot parse {what} file {name!r}: {error}") from error
    try:
        if not storage.isOpened():
            raise ParameterError(f"cannot parse {what} file {name!r}")
        root = storage.root()
        return {key: _node_value(root.getNode(key)) for key in root.keys()}
    finally:
        storage.release()


def _node_value(node: Any) -> Any:
    """A FileStorage node as numbers / nested lists / arrays."""
    if node.isMap():
        if not node.getNode("data").empty():
            return node.mat()
        return {key: _node_value(node.getNode(key)) for key in node.keys()}
    if node.isSeq():
        return [_node_value(node.at(i)) for i in range(node.size())]
    if node.isInt() or node.isReal():
        return node.real()
    return node.string()


def _from_mapping(data: dict[str, Any], name: str) -> StereoCalibration:
    values = {}
    for key, aliases in _ALIASES.items():
        found = [alias for alias in aliases if alias in data]
        if not found:
            raise ParameterError(f"calibration file {name!r} has no {key} (or {aliases[1:]})")
        values[key] = data[found[0]]
    if "size" in data or "imageSize" in data:
        size = data.get("size", data.get("imageSize"))
    elif "image_width" in data and "image_height" in data:
        size = (data["image_width"], data["image_height"])
    else:
        raise ParameterError(
            f"calibration file {name!r} has no size (or imageSize, image_width + image_height)"
        )
    return StereoCalibration.create(
        values["K1"],
        values["D1"],
        values["K2"],
        values["D2"],
        values["R"],
        values["T"],
        np.ravel(np.asarray(size, dtype=np.float64)),
        data.get("world_from_left", np.eye(4)),
        np.ravel(np.asarray(data.get("depth_range", (0.03, 0.30)), dtype=np.float64)),
    )


def _array(name: str, value: Any) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise GeometryError(f"{name} must be numeric: {error}") from error
    if not np.all(np.isfinite(array)):
        raise GeometryError(f"{name} has non-finite entries")
    return array


def _intrinsics(name: str, value: Any) -> np.ndarray:
    K = _array(name, value)
    if K.shape != (3, 3):
        raise GeometryError(f"{name} must be 3x3, got shape {K.shape}")
    if not (K[0, 0] > 0 and K[1, 1] > 0) or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise GeometryError(f"{name} must have positive focal lengths and last row [0, 0, 1]")
    if K[1, 0] != 0.0:
        raise GeometryError(f"{name} must be upper triangular")
    return K


def _distortion(name: str, value: Any) -> np.ndarray:
    D = np.zeros(0) if value is None else np.ravel(_array(name, value))
    if D.size not in _DISTORTION_LENGTHS:
        raise GeometryError(f"{name} must have 0, 4, 5, 8, 12 or 14 coefficients, got {D.size}")
    return D if D.size else np.zeros(5)


def _rotation(name: str, value: Any) -> np.ndarray:
    R = _array(name, value)
    if R.shape in ((3,), (3, 1), (1, 3)):
        R = cv2.Rodrigues(R.reshape(3, 1))[0]
    if R.shape != (3, 3):
        raise GeometryError(f"{name} must be a 3x3 rotation or a Rodrigues 3-vector")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        raise GeometryError(f"{name} is not a rotation matrix")
    return R


def _baseline(value: Any) -> np.ndarray:
    T = np.ravel(_array("T", value))
    if T.shape != (3,):
        raise GeometryError(f"T must have 3 entries (m), got {T.size}")
    if not np.linalg.norm(T) > 0:
        raise GeometryError("T must be non-zero: the cameras need a baseline")
    return T


def _rigid(name: str, value: Any) -> np.ndarray:
    pose = _array(name, value)
    if pose.shape != (4, 4):
        raise GeometryError(f"{name} must be 4x4, got shape {pose.shape}")
    if not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0]):
        raise GeometryError(f"{name} must have last row [0, 0, 0, 1]")
    _rotation(f"{name}[:3, :3]", pose[:3, :3])
    return pose


def _size(value: Any) -> tuple[int, int]:
    try:
        array = np.ravel(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError) as error:
        raise ParameterError(f"size must be (width, height): {error}") from error
    if array.shape != (2,) or not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
        raise ParameterError(f"size must be two integers (width, height), got {value!r}")
    width, height = (int(v) for v in array)
    if width < 8 or height < 8:
        raise ParameterError(f"size must be at least 8 x 8 pixels, got {width} x {height}")
    return width, height


def _depth_range(value: Any) -> tuple[float, float]:
    try:
        near, far = (float(v) for v in np.ravel(np.asarray(value, dtype=np.float64)))
    except (TypeError, ValueError) as error:
        raise ParameterError(f"depth_range must be (near, far) in m: {error}") from error
    if not (np.isfinite(near) and np.isfinite(far) and 0.0 < near < far):
        raise ParameterError(f"depth_range must satisfy 0 < near < far (m), got {value!r}")
    return near, far
