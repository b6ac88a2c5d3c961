"""Tissue and marker segmentation by colour (HSV thresholds, morphology, largest component),
and the :class:`Segmenter` protocol through which a learned model (a SAM-style predictor, ...)
replaces it (DESIGN.md §5).

Images are numpy uint8 (H, W, 3) RGB; masks are (H, W) bool. Hues are in degrees [0, 360)
(a range (lo, hi) with lo > hi wraps through red at 0°), saturation and value in [0, 1].
Morphology radii are pixels at 640 px image width and scale with the width.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np
from numpy.typing import ArrayLike

from medic._core import ParameterError, PerceptionError

__all__ = [
    "MARKER_HUES",
    "CallableSegmenter",
    "ColorSegmenter",
    "MarkerParams",
    "Segmenter",
    "TissueParams",
    "check_mask",
    "segment_marker",
    "segment_tissue",
    "segment_tool",
]

REFERENCE_WIDTH = 640
"""Image width (pixels) at which the morphology radii hold as stated."""

MARKER_HUES: dict[str, tuple[float, float]] = {
    "blue": (190.0, 260.0),
    "green": (80.0, 160.0),
    "cyan": (165.0, 200.0),
    "yellow": (45.0, 70.0),
}
"""Hue ranges (degrees) of the named marker paints of :func:`segment_marker`."""


@dataclass(frozen=True)
class TissueParams:
    """Thresholds of :func:`segment_tissue` (defaults suit pink-red tissue under white light
    and grey instruments; the marker paint counts as tissue)."""

    hue_deg: tuple[float, float] = (330.0, 45.0)
    """Tissue hues (degrees; wraps through 0°: reds, pinks, oranges)."""
    min_saturation: float = 0.25
    """Minimum saturation of tissue pixels, in [0, 1]."""
    min_value: float = 0.08
    """Minimum value (brightness) of tissue pixels, in [0, 1]: darker is background."""
    marker_hue_deg: tuple[float, float] | None = MARKER_HUES["blue"]
    """Hues of marker paint counted as tissue (None: none)."""
    marker_min_saturation: float = 0.35
    """Minimum saturation of the marker paint counted as tissue, in [0, 1]."""
    tool_max_saturation: float = 0.18
    """Pixels at most this saturated (grey, metallic: instruments, specular highlights) and at
    least ``tool_min_value`` bright are tool pixels, excluded from the tissue."""
    tool_min_value: float = 0.10
    """Minimum value of tool pixels, in [0, 1]."""
    tool_margin: float = 2.0
    """Dilation (px at 640 px width) of the tool pixels before they are excluded."""
    open_radius: float = 2.0
    """Opening radius (px at 640 px width): removes specks."""
    close_radius: float = 3.0
    """Closing radius (px at 640 px width): fills pinholes and texture gaps."""
    largest_only: bool = True
    """Keep only the largest connected component (else every one of at least ``min_area``)."""
    min_area: int = 200
    """Smallest component kept (px at 640 px width, scaled with the area) when not
    ``largest_only``."""

    def __post_init__(self) -> None:
        _check_common(self)
        for name in ("tool_max_saturation", "tool_min_value", "marker_min_saturation"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ParameterError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.tool_margin < 0:
            raise ParameterError(f"tool_margin must be >= 0, got {self.tool_margin}")
        if self.marker_hue_deg is not None:
            _check_hues("marker_hue_deg", self.marker_hue_deg)


@dataclass(frozen=True)
class MarkerParams:
    """Thresholds of :func:`segment_marker` (``hue_deg`` None: taken from the colour name)."""

    hue_deg: tuple[float, float] | None = None
    """Marker hues (degrees); None: :data:`MARKER_HUES` of the ``color`` argument."""
    min_saturation: float = 0.35
    """Minimum saturation of marker pixels, in [0, 1]."""
    min_value: float = 0.08
    """Minimum value of marker pixels, in [0, 1]."""
    open_radius: float = 1.0
    """Opening radius (px at 640 px width)."""
    close_radius: float = 2.0
    """Closing radius (px at 640 px width)."""
    largest_only: bool = True
    """Keep only the largest connected component (else every one of at least ``min_area``)."""
    min_area: int = 20
    """Smallest component kept (px at 640 px width, scaled with the area) when not
    ``largest_only``."""

    def __post_init__(self) -> None:
        _check_common(self)


@runtime_checkable
class Segmenter(Protocol):
    """What the perception loop asks of a segmentation model: a tissue mask (tool pixels
    excluded) and a marker mask, each (H, W) bool for a uint8 (H, W, 3) RGB image."""

    def tissue(self, image: np.ndarray) -> np.ndarray: ...

    def marker(self, image: np.ndarray) -> np.ndarray: ...


class ColorSegmenter:
    """The default :class:`Segmenter`: :func:`segment_tissue` and :func:`segment_marker`."""

    def __init__(
        self,
        *,
        tissue: TissueParams | None = None,
        marker: MarkerParams | None = None,
        marker_color: str = "blue",
    ) -> None:
        self.tissue_params = tissue or TissueParams()
        self.marker_params = marker or MarkerParams()
        self.marker_color = marker_color
        _marker_hues(marker_color, self.marker_params)  # validates the colour name

    def tissue(self, image: np.ndarray) -> np.ndarray:
        """Tissue mask (H, W) bool; see :func:`segment_tissue`."""
        return segment_tissue(image, params=self.tissue_params)

    def marker(self, image: np.ndarray) -> np.ndarray:
        """Marker mask (H, W) bool; see :func:`segment_marker`."""
        return segment_marker(image, self.marker_color, params=self.marker_params)


class CallableSegmenter:
    """A :class:`Segmenter` from plain callables ``image -> mask`` (e.g. a wrapped learned
    predictor); the marker falls back to colour when ``marker`` is None. Results are checked
    with :func:`check_mask`; ``tool`` (optional ``image -> mask``) is removed from the tissue."""

    def __init__(
        self,
        tissue: Callable[[np.ndarray], ArrayLike],
        marker: Callable[[np.ndarray], ArrayLike] | None = None,
        *,
        tool: Callable[[np.ndarray], ArrayLike] | None = None,
        marker_color: str = "blue",
    ) -> None:
        self._tissue, self._marker, self._tool = tissue, marker, tool
        self.marker_color = marker_color

    def tissue(self, image: np.ndarray) -> np.ndarray:
        """The wrapped model's tissue mask, tool pixels removed; PerceptionError when empty."""
        mask = check_mask(self._tissue(image), image, name="tissue mask")
        if self._tool is not None:
            mask &= ~check_mask(self._tool(image), image, name="tool mask")
        if not mask.any():
            raise PerceptionError("the segmenter found no tissue in the image")
        return mask

    def marker(self, image: np.ndarray) -> np.ndarray:
        """The wrapped model's marker mask (or the colour one)."""
        if self._marker is None:
            return segment_marker(image, self.marker_color)
        return check_mask(self._marker(image), image, name="marker mask")


def check_mask(mask: ArrayLike, image: ArrayLike, *, name: str = "mask") -> np.ndarray:
    """``mask`` as (H, W) bool for ``image`` (H, W, ...).

    Raises:
        PerceptionError: another shape.
    """
    array = np.asarray(mask)
    shape = np.shape(image)[:2]
    if array.shape != shape:
        raise PerceptionError(f"{name} must have shape {shape} like the image, got {array.shape}")
    return array.astype(bool)


def segment_tool(image: ArrayLike, *, params: TissueParams | None = None) -> np.ndarray:
    """Tool pixels (H, W) bool: grey / metallic (low saturation, not dark), dilated by the
    tool margin."""
    p = params or TissueParams()
    rgb = _check_image(image)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    tool = (hsv[..., 1] <= 255.0 * p.tool_max_saturation) & (
        hsv[..., 2] >= 255.0 * p.tool_min_value
    )
    return _dilate(tool, _scaled(p.tool_margin, rgb))


def segment_tissue(
    image: ArrayLike,
    *,
    params: TissueParams | None = None,
    exclude: ArrayLike | None = None,
    **overrides: object,
) -> np.ndarray:
    """Tissue mask (H, W) bool of a uint8 (H, W, 3) RGB image: tissue-coloured pixels (and
    marker paint), minus tool pixels (:func:`segment_tool`) and ``exclude`` (H, W) (e.g. a
    tool mask from kinematics), opened and closed, largest component. Keyword ``overrides``
    replace fields of ``params`` (default :class:`TissueParams`).

    Raises:
        PerceptionError: a bad image, or no tissue found.
        ParameterError: an unknown or invalid parameter.
    """
    p = _with_overrides(params or TissueParams(), overrides)
    rgb = _check_image(image)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    colour = _colour_mask(hsv, p.hue_deg, p.min_saturation, p.min_value)
    if p.marker_hue_deg is not None:
        colour |= _colour_mask(hsv, p.marker_hue_deg, p.marker_min_saturation, p.min_value)
    removed = segment_tool(rgb, params=p)
    if exclude is not None:
        removed |= check_mask(exclude, rgb, name="exclude")
    mask = _clean(colour & ~removed, p, rgb) & ~removed
    if not mask.any():
        raise PerceptionError("no tissue found in the image")
    return mask


def segment_marker(
    image: ArrayLike,
    color: str = "blue",
    *,
    params: MarkerParams | None = None,
    **overrides: object,
) -> np.ndarray:
    """Marker-paint mask (H, W) bool of a uint8 (H, W, 3) RGB image: pixels of the named
    paint's hues (:data:`MARKER_HUES`, or ``params.hue_deg``), opened and closed, largest
    component. An image without paint gives an empty mask (its area, 0, is a measurement).
    Keyword ``overrides`` replace fields of ``params`` (default :class:`MarkerParams`).

    Raises:
        PerceptionError: a bad image.
        ParameterError: an unknown colour or an invalid parameter.
    """
    p = _with_overrides(params or MarkerParams(), overrides)
    rgb = _check_image(image)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    colour = _colour_mask(hsv, _marker_hues(color, p), p.min_saturation, p.min_value)
    return _clean(colour, p, rgb)


# --- helpers -----------------------------------------------------------------------------


def _check_image(image: ArrayLike) -> np.ndarray:
    array = np.asarray(image)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != 3:
        raise PerceptionError(
            f"images must be uint8 (H, W, 3) RGB, got {array.dtype} {array.shape}"
        )
    if array.shape[0] < 1 or array.shape[1] < 1:
        raise PerceptionError("the image is empty")
    return np.ascontiguousarray(array)


def _check_hues(name: str, hues: tuple[float, float]) -> None:
    if len(hues) != 2 or not all(np.isfinite(h) and 0.0 <= h <= 360.0 for h in hues):
        raise ParameterError(f"{name} must be (lo, hi) degrees in [0, 360], got {hues!r}")


def _check_common(p: TissueParams | MarkerParams) -> None:
    if p.hue_deg is not None:
        _check_hues("hue_deg", p.hue_deg)
    if not 0.0 <= p.min_saturation <= 1.0 or not 0.0 <= p.min_value <= 1.0:
        raise ParameterError("min_saturation and min_value must be in [0, 1]")
    if p.open_radius < 0 or p.close_radius < 0 or p.min_area < 0:
        raise ParameterError("open_radius, close_radius and min_area must be >= 0")


def _with_overrides(params, overrides: dict[str, object]):  # type: ignore[no-untyped-def]
    if not overrides:
        return params
    names = {field.name for field in dataclasses.fields(params)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ParameterError(f"unknown {type(params).__name__} fields: {unknown}")
    return dataclasses.replace(params, **overrides)


def _marker_hues(color: str, params: MarkerParams) -> tuple[float, float]:
    if params.hue_deg is not None:
        return params.hue_deg
    if color not in MARKER_HUES:
        raise ParameterError(f"unknown marker colour {color!r}; known: {sorted(MARKER_HUES)}")
    return MARKER_HUES[color]


def _colour_mask(
    hsv: np.ndarray, hues: tuple[float, float], min_saturation: float, min_value: float
) -> np.ndarray:
    hue = hsv[..., 0].astype(np.float32) * 2.0  # OpenCV's 8-bit hue is degrees / 2
    lo, hi = hues
    in_range = (hue >= lo) & (hue <= hi) if lo <= hi else (hue >= lo) | (hue <= hi)
    return in_range & (hsv[..., 1] >= 255.0 * min_saturation) & (hsv[..., 2] >= 255.0 * min_value)


def _scaled(radius: float, image: np.ndarray) -> int:
    return int(round(radius * image.shape[1] / REFERENCE_WIDTH))


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    if radius <= 0 or not mask.any():
        return mask
    return cv2.dilate(mask.astype(np.uint8), _disc(radius)) > 0


def _clean(mask: np.ndarray, p: TissueParams | MarkerParams, image: np.ndarray) -> np.ndarray:
    """Opening, closing, then the largest component (or all of at least min_area)."""
    work = mask.astype(np.uint8)
    opening, closing = _scaled(p.open_radius, image), _scaled(p.close_radius, image)
    if opening > 0:
        work = cv2.morphologyEx(work, cv2.MORPH_OPEN, _disc(opening))
    if closing > 0:
        work = cv2.morphologyEx(work, cv2.MORPH_CLOSE, _disc(closing))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(work, connectivity=8)
    if count <= 1:
        return np.zeros(mask.shape, dtype=bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    if p.largest_only:
        return labels == 1 + int(np.argmax(areas))
    scale = (image.shape[1] / REFERENCE_WIDTH) ** 2
    keep = np.flatnonzero(areas >= p.min_area * scale) + 1
    return np.isin(labels, keep)
