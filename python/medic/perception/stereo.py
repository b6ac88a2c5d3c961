"""The calibrated stereo endoscope: rectification, disparity, and the point cloud of what the
left camera sees, in the world frame (DESIGN.md §5).

Conventions (DESIGN.md §2): images are uint8 (H, W, 3) RGB; sizes are (width, height); pixel
(row i, column j) is centred at (u, v) = (j, i); the calibration follows OpenCV (see
:mod:`medic.perception.calibration`); lengths are metres.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import cv2
import numpy as np
from numpy.typing import ArrayLike

from medic._core import Camera, GeometryError, PerceptionError
from medic.perception.calibration import StereoCalibration, read_calibration, write_calibration
from medic.perception.matching import SGBMMatcher, SGBMParams

__all__ = ["StereoCamera"]

Matcher = Callable[[np.ndarray, np.ndarray], np.ndarray]


class StereoCamera:
    """A calibrated stereo pair (OpenCV convention: X_right = R · X_left + T, m) whose left
    camera sits at ``world_from_left`` (4×4, m).

    The rectification (``cv2.stereoRectify`` with zero disparity at infinity, ``alpha`` as
    there: -1 keeps OpenCV's default scaling, 0 only valid pixels, 1 every source pixel) and its
    maps are computed once. Disparities searched are those of depths in ``depth_range`` = (near,
    far) (m, along the rectified left camera's axis); the default ``matcher`` is
    :class:`~medic.perception.matching.SGBMMatcher` over that interval with ``sgbm`` settings
    (default :class:`~medic.perception.matching.SGBMParams`), or any callable
    ``(left_rectified, right_rectified) -> (H, W) disparity`` (px, non-finite where invalid).

    Raises:
        GeometryError: bad calibration arrays, or a vertical stereo rig (the matcher needs
            horizontal epipolar lines).
        ParameterError: a bad size or depth_range, or SGBM settings out of range.
    """

    def __init__(
        self,
        K1: ArrayLike,
        D1: ArrayLike | None,
        K2: ArrayLike,
        D2: ArrayLike | None,
        R: ArrayLike,
        T: ArrayLike,
        size: ArrayLike,
        world_from_left: ArrayLike,
        *,
        depth_range: ArrayLike = (0.03, 0.30),
        matcher: Matcher | None = None,
        sgbm: SGBMParams | None = None,
        alpha: float = -1.0,
    ) -> None:
        self.calibration = StereoCalibration.create(
            K1, D1, K2, D2, R, T, size, world_from_left, depth_range
        )
        cal = self.calibration
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            cal.K1,
            cal.D1,
            cal.K2,
            cal.D2,
            cal.size,
            cal.R,
            cal.T.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=float(alpha),
        )
        if abs(P2[1, 3]) > abs(P2[0, 3]):
            raise GeometryError("vertical stereo rigs are not supported: T must be mostly along x")
        self.R1, self.R2, self.P1, self.P2, self.Q = R1, R2, P1, P2, Q
        self._maps = [
            cv2.initUndistortRectifyMap(K, D, Rk, Pk[:, :3], cal.size, cv2.CV_32FC1)
            for K, D, Rk, Pk in ((cal.K1, cal.D1, R1, P1), (cal.K2, cal.D2, R2, P2))
        ]
        near, far = cal.depth_range
        self.min_disparity = self.focal_baseline / far
        """Smallest disparity considered (px): that of the far end of depth_range."""
        self.max_disparity = self.focal_baseline / near
        """Largest disparity considered (px): that of the near end of depth_range."""
        self.matcher: Matcher = matcher or SGBMMatcher(
            self.min_disparity, self.max_disparity, cal.size, sgbm
        )
        world_from_rectified = cal.world_from_left.copy()
        world_from_rectified[:3, :3] = cal.world_from_left[:3, :3] @ R1.T
        self.world_from_rectified = world_from_rectified
        """Pose (4×4, m) of the rectified left camera: the frame of ``cv2.reprojectImageTo3D``."""

    # --- construction -------------------------------------------------------------------

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], **kwargs: object) -> StereoCamera:
        """A camera from a YAML / XML (OpenCV FileStorage) or JSON calibration file (keys in
        :mod:`medic.perception.calibration`); ``kwargs`` go to the constructor and override
        the file's ``depth_range``."""
        cal = read_calibration(path)
        kwargs.setdefault("depth_range", cal.depth_range)
        return cls(
            cal.K1, cal.D1, cal.K2, cal.D2, cal.R, cal.T, cal.size, cal.world_from_left, **kwargs
        )  # type: ignore[arg-type]

    @classmethod
    def from_cameras(cls, left: Camera, right: Camera, **kwargs: object) -> StereoCamera:
        """The distortion-free rig of two :class:`medic.Camera` (e.g. ``left`` and
        ``left.stereo_right(baseline)`` of the simulated endoscope).

        Raises:
            GeometryError: cameras of different sizes (and as :class:`StereoCamera`).
        """
        if left.size != right.size:
            raise GeometryError(f"camera sizes differ: {left.size} and {right.size}")
        right_from_left = np.linalg.inv(right.world_from_camera) @ left.world_from_camera
        return cls(
            left.K,
            None,
            right.K,
            None,
            right_from_left[:3, :3],
            right_from_left[:3, 3],
            left.size,
            left.world_from_camera,
            **kwargs,  # type: ignore[arg-type]
        )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Writes the calibration (``.json``, ``.yaml``, ``.yml`` or ``.xml``)."""
        write_calibration(path, self.calibration)

    # --- properties ---------------------------------------------------------------------

    @property
    def size(self) -> tuple[int, int]:
        """Image size (width, height) in pixels."""
        return self.calibration.size

    @property
    def world_from_left(self) -> np.ndarray:
        """Pose of the (unrectified) left camera, 4×4, m."""
        return self.calibration.world_from_left.copy()

    @property
    def depth_range(self) -> tuple[float, float]:
        """(near, far) depths considered (m)."""
        return self.calibration.depth_range

    @property
    def baseline(self) -> float:
        """Distance between the camera centres (m)."""
        return self.calibration.baseline

    @property
    def rectified_K(self) -> np.ndarray:
        """Intrinsics (3×3, px) of the rectified left image."""
        return self.P1[:, :3].copy()

    @property
    def focal_baseline(self) -> float:
        """Rectified focal length × baseline (px · m): depth = focal_baseline / disparity."""
        return float(abs(self.P2[0, 3]))

    # --- images -------------------------------------------------------------------------

    def rectify(self, left: ArrayLike, right: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """The rectified pair (bilinear resampling; black outside the source images).

        Raises:
            PerceptionError: images of different sizes, not the calibrated size, or not uint8
                (H, W, 3) / (H, W).
        """
        left_image, right_image = self._check_pair(left, right)
        return tuple(  # type: ignore[return-value]
            cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            for image, (mx, my) in zip((left_image, right_image), self._maps, strict=True)
        )

    def rectify_mask(self, mask: ArrayLike) -> np.ndarray:
        """A mask (H, W) of the original left image carried into the rectified left image
        (nearest neighbour: each rectified pixel takes the mask at its source pixel).

        Raises:
            PerceptionError: a mask of another size.
        """
        array = np.asarray(mask)
        width, height = self.size
        if array.shape != (height, width):
            raise PerceptionError(
                f"mask must have shape ({height}, {width}) like the images, got {array.shape}"
            )
        mx, my = self._maps[0]
        source = array.astype(bool).astype(np.uint8)
        return cv2.remap(source, mx, my, cv2.INTER_NEAREST, borderValue=0) > 0

    def disparity(self, left: ArrayLike, right: ArrayLike) -> np.ndarray:
        """(H, W) float32 disparity (px) of the rectified left image, NaN where the matcher
        found none or outside the disparities of ``depth_range``.

        Raises:
            PerceptionError: bad images, or a matcher result of the wrong shape.
        """
        rect_left, rect_right = self.rectify(left, right)
        result = np.asarray(self.matcher(rect_left, rect_right), dtype=np.float32)
        if result.shape != rect_left.shape[:2]:
            raise PerceptionError(
                f"the matcher returned shape {result.shape}, expected {rect_left.shape[:2]}"
            )
        result = result.copy()
        with np.errstate(invalid="ignore"):
            outside = ~((result >= self.min_disparity) & (result <= self.max_disparity))
        result[outside] = np.nan
        return result

    def points_from_disparity(
        self, disparity: ArrayLike, mask: ArrayLike | None = None
    ) -> np.ndarray:
        """(P, 3) world points (m) of the finite disparities (px, rectified left image), in
        row-major pixel order, limited to ``mask`` (H, W) of the ORIGINAL left image if given.

        Raises:
            PerceptionError: a disparity of the wrong shape, a mask with no pixel set, or no
                valid disparity left (an empty cloud).
        """
        disp = np.asarray(disparity, dtype=np.float32)
        width, height = self.size
        if disp.shape != (height, width):
            raise PerceptionError(
                f"disparity must have shape ({height}, {width}), got {disp.shape}"
            )
        valid = np.isfinite(disp)
        if mask is not None:
            rectified = self.rectify_mask(mask)
            if not rectified.any():
                raise PerceptionError("the mask selects no pixel of the rectified left image")
            valid &= rectified
        if not valid.any():
            raise PerceptionError("no valid disparity: the point cloud would be empty")
        camera = cv2.reprojectImageTo3D(np.where(valid, disp, 0.0).astype(np.float32), self.Q)
        points = camera[valid].astype(np.float64)
        points = points[np.all(np.isfinite(points), axis=1)]
        if len(points) == 0:
            raise PerceptionError("no finite point: the point cloud would be empty")
        pose = self.world_from_rectified
        # einsum, not matmul: a BLAS call here leaves its threads spinning against SGBM's.
        return np.einsum("ij,pj->pi", pose[:3, :3], points) + pose[:3, 3]

    def point_cloud(
        self, left: ArrayLike, right: ArrayLike, mask: ArrayLike | None = None
    ) -> np.ndarray:
        """(P, 3) world points (m) seen by the left camera: rectify, match, reproject with Q,
        then ``world_from_left``; invalid disparities dropped. ``mask`` (H, W) bool selects
        pixels of the ORIGINAL left image (e.g. a tissue segmentation).

        Raises:
            PerceptionError: images of different sizes or not the calibrated size, a mask with
                no pixel set, or an empty cloud.
        """
        return self.points_from_disparity(self.disparity(left, right), mask)

    def _check_pair(self, left: ArrayLike, right: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        images = [np.asarray(left), np.asarray(right)]
        if images[0].shape != images[1].shape:
            raise PerceptionError(
                f"left and right images differ in size: {images[0].shape} and {images[1].shape}"
            )
        width, height = self.size
        for name, image in zip(("left", "right"), images, strict=True):
            if image.dtype != np.uint8 or image.ndim not in (2, 3):
                raise PerceptionError(
                    f"the {name} image must be uint8 (H, W, 3) or (H, W), got "
                    f"{image.dtype} {image.shape}"
                )
            if image.ndim == 3 and image.shape[2] != 3:
                raise PerceptionError(f"the {name} image must have 3 channels (RGB)")
            if image.shape[:2] != (height, width):
                raise PerceptionError(
                    f"the {name} image is {image.shape[1]} x {image.shape[0]}, the calibration "
                    f"{width} x {height}"
                )
        return np.ascontiguousarray(images[0]), np.ascontiguousarray(images[1])

    def __repr__(self) -> str:
        width, height = self.size
        return (
            f"StereoCamera({width}x{height}, baseline {self.baseline * 1e3:.2f} mm, "
            f"depths {self.depth_range[0]:.3f}..{self.depth_range[1]:.3f} m)"
        )
