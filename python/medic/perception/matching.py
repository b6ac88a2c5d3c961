"""Dense disparity matching of a rectified stereo pair: OpenCV's semi-global block matcher
(SGBM) with parameters scaled to the image size, and the protocol any other matcher meets.

Disparities are in pixels of the rectified left image: the left pixel (row i, column j) sees
what the right pixel (i, j − d) sees. Invalid pixels are NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from medic._core import ParameterError

__all__ = ["DisparityMatcher", "SGBMMatcher", "SGBMParams"]

REFERENCE_WIDTH = 640
"""Image width (pixels) at which the size-dependent SGBM defaults hold as stated."""

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}


@runtime_checkable
class DisparityMatcher(Protocol):
    """Anything that turns a rectified pair into a disparity map: called with the rectified
    left and right images (uint8, (H, W, 3) RGB), returns (H, W) disparities in pixels of the
    left image, non-finite where invalid."""

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class SGBMParams:
    """Settings of the default matcher (OpenCV ``StereoSGBM``). ``None`` means "scaled to the
    image": the value stated at 640 px width, scaled by width / 640 (lengths) or its square
    (areas)."""

    block_size: int | None = None
    """Odd matching window side (pixels); default 5 at 640 px width, scaled with the width."""
    p1: float = 8.0
    """Penalty for a ±1 px disparity change between neighbours: P1 = p1 · channels · block²."""
    p2: float = 32.0
    """Penalty for larger disparity jumps: P2 = p2 · channels · block² (> P1)."""
    uniqueness_ratio: int = 10
    """Per cent by which the best cost must beat the second best (0 disables)."""
    speckle_window: int | None = None
    """Largest disparity blob (pixels) treated as a speckle and invalidated; default 100 at
    640 × 480, scaled with the image area; 0 disables."""
    speckle_range: int = 2
    """Disparity variation (pixels) within a connected blob for the speckle filter."""
    disp12_max_diff: int = 1
    """Left–right consistency tolerance (pixels); negative disables the check."""
    pre_filter_cap: int = 63
    """Clip of the x-derivative prefilter."""
    mode: str = "3way"
    """``"3way"`` (OpenCV's fast 3-pass SGBM), ``"sgbm"`` (5 directions), ``"hh"`` (8
    directions, full-image memory), ``"hh4"``."""
    grayscale: bool = True
    """Match on luma instead of RGB (about 1.5× faster at the same accuracy here)."""
    pad: bool = True
    """Pad the images on the left by the largest disparity so that the first columns of the
    left image (which OpenCV leaves unmatched) are matched too."""

    def __post_init__(self) -> None:
        if self.block_size is not None and (self.block_size < 1 or self.block_size % 2 == 0):
            raise ParameterError(f"block_size must be odd and positive, got {self.block_size}")
        if not (0 < self.p1 < self.p2):
            raise ParameterError(f"need 0 < p1 < p2, got p1={self.p1}, p2={self.p2}")
        if not 0 <= self.uniqueness_ratio <= 100:
            raise ParameterError(
                f"uniqueness_ratio must be in [0, 100], got {self.uniqueness_ratio}"
            )
        if self.speckle_window is not None and self.speckle_window < 0:
            raise ParameterError(f"speckle_window must be >= 0, got {self.speckle_window}")
        if self.speckle_range < 0 or not 1 <= self.pre_filter_cap <= 63:
            raise ParameterError("need speckle_range >= 0 and pre_filter_cap in [1, 63]")
        if self.mode not in _MODES:
            raise ParameterError(f"mode must be one of {sorted(_MODES)}, got {self.mode!r}")


class SGBMMatcher:
    """OpenCV SGBM over the disparity interval [min_disparity, max_disparity] (pixels) for
    images of ``size`` = (width, height) pixels; a :class:`DisparityMatcher`.

    The search starts at floor(min_disparity) and spans a multiple of 16 disparities (OpenCV's
    requirement) covering max_disparity; results carry OpenCV's 1/16 px sub-pixel resolution.
    """

    def __init__(
        self,
        min_disparity: float,
        max_disparity: float,
        size: tuple[int, int],
        params: SGBMParams | None = None,
    ) -> None:
        if not (math.isfinite(min_disparity) and math.isfinite(max_disparity)):
            raise ParameterError("the disparity interval must be finite")
        if not min_disparity < max_disparity:
            raise ParameterError(
                f"need min_disparity < max_disparity, got {min_disparity}, {max_disparity}"
            )
        width, height = size
        self.params = params or SGBMParams()
        self.size = (int(width), int(height))
        scale = width / REFERENCE_WIDTH
        self.min_disparity = int(math.floor(min_disparity))
        span = int(math.ceil(max_disparity)) - self.min_disparity + 1
        self.num_disparities = 16 * int(math.ceil(span / 16))
        if self.min_disparity + self.num_disparities >= width:
            raise ParameterError(
                f"disparities up to {max_disparity:.0f} px do not fit a {width} px wide image: "
                "raise the near end of depth_range"
            )
        block = self.params.block_size
        if block is None:
            block = max(3, 2 * int(5 * scale / 2) + 1)
        window = self.params.speckle_window
        if window is None:
            window = round(100 * scale * scale)
        self.block_size = block
        self.speckle_window = window
        channels = 1 if self.params.grayscale else 3
        self._sgbm = cv2.StereoSGBM_create(
            minDisparity=self.min_disparity,
            numDisparities=self.num_disparities,
            blockSize=block,
            P1=int(round(self.params.p1 * channels * block * block)),
            P2=int(round(self.params.p2 * channels * block * block)),
            disp12MaxDiff=self.params.disp12_max_diff,
            preFilterCap=self.params.pre_filter_cap,
            uniquenessRatio=self.params.uniqueness_ratio,
            speckleWindowSize=window,
            speckleRange=self.params.speckle_range,
            mode=_MODES[self.params.mode],
        )

    @property
    def max_disparity(self) -> int:
        """Largest disparity searched (pixels)."""
        return self.min_disparity + self.num_disparities - 1

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """(H, W) float32 disparity (pixels) of the rectified pair, NaN where invalid."""
        if self.params.grayscale and left.ndim == 3:
            left = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
            right = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
        pad = max(self.min_disparity + self.num_disparities, 0) if self.params.pad else 0
        if pad:
            left = cv2.copyMakeBorder(left, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
            right = cv2.copyMakeBorder(right, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        raw = self._sgbm.compute(left, right)[:, pad:]
        disparity = raw.astype(np.float32) / np.float32(16.0)
        disparity[raw < 16 * self.min_disparity] = np.nan
        return disparity

    def __repr__(self) -> str:
        return (
            f"SGBMMatcher(disparities {self.min_disparity}..{self.max_disparity} px, "
            f"block {self.block_size}, size {self.size}, mode {self.params.mode!r})"
        )
