"""Figures of a dissection-assistance request.

:func:`aps_heatmap` draws the APS scores M (paper Eq. 14) on the tissue surface as the camera
sees it, with the chosen assistance point and the dissection target marked — the paper's
Fig. 4. Matplotlib is imported when a figure is drawn, not when ``medic`` is imported.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medic._core import Camera, Dissection, ParameterError, RaycastScene, Selection, TetMesh

__all__ = ["Heatmap", "aps_heatmap", "marker_outline", "servo_curves"]


@dataclass(frozen=True)
class Heatmap:
    """What :func:`aps_heatmap` drew (images at the render stride, row-major)."""

    path: Path
    """The PNG written."""
    scores: NDArray[np.float64]
    """(h, w) score M (1/m) of the face each sampled pixel sees; NaN for the background and
    for excluded faces."""
    face: NDArray[np.int64]
    """(h, w) surface face each sampled pixel sees, -1 for the background."""
    stride: int
    """Pixel stride: element (a, b) is pixel (a * stride, b * stride)."""
    point_pixel: NDArray[np.float64]
    """(2,) image point (u, v) in pixels of the chosen assistance point."""
    target_pixels: NDArray[np.float64] | None
    """(2, 2) image points (u, v) of q1, q2, or None without a target."""


def _target_points(target: Dissection | ArrayLike | None, x: NDArray[np.float64]):
    if target is None:
        return None
    if isinstance(target, Dissection):
        return target.points(x)
    points = np.asarray(target, dtype=np.float64)
    if points.shape != (2, 3) or not np.all(np.isfinite(points)):
        raise ParameterError(f"target must be finite (2, 3) end points (m), got {points.shape}")
    return points


def aps_heatmap(
    path: str | os.PathLike[str],
    selection: Selection,
    mesh: TetMesh,
    x: ArrayLike,
    camera: Camera,
    *,
    target: Dissection | ArrayLike | None = None,
    stride: int = 1,
    cmap: str = "inferno",
    title: str | None = None,
    dpi: int = 100,
) -> Heatmap:
    """Writes a PNG of the APS scores on the surface of ``mesh`` at state ``x`` (N, 3) m seen
    through ``camera`` (paper Fig. 4), and returns what it drew.

    Each face the camera sees is coloured by its score M in ``selection`` (``cmap``, scaled
    from the lowest to the highest score drawn; colour bar in 1/m); excluded faces are shaded
    grey by their facing ratio, the background is white. A star marks the chosen point
    ``selection.point``, a cyan line the target ``target`` (a :class:`medic.Dissection`, whose
    end points are taken at ``x``, or (2, 3) points in metres). ``stride`` samples every
    stride-th pixel; the figure keeps the camera's image size at ``dpi``.

    Raises:
        ParameterError: ``selection`` does not score this mesh's faces, a bad ``target``,
            ``stride`` < 1 or ``dpi`` < 1.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    positions = np.asarray(x, dtype=np.float64)
    scores = np.asarray(selection.scores)
    n_faces = len(mesh.surface_faces)
    if scores.shape != (n_faces,):
        raise ParameterError(
            f"selection has {scores.shape[0]} scores, the mesh has {n_faces} surface faces"
        )
    if stride < 1 or dpi < 1:
        raise ParameterError(f"stride and dpi must be >= 1, got {stride} and {dpi}")
    ends = _target_points(target, positions)

    render = RaycastScene(mesh, positions).render(camera, stride=stride)
    face = np.asarray(render.face)
    hit = face >= 0
    pixel_scores = np.full(face.shape, np.nan)
    pixel_scores[hit] = scores[face[hit]]

    # Grey shading of every hit by how squarely it faces the camera (excluded faces stay grey).
    h, w = face.shape
    jj, ii = np.meshgrid(np.arange(w) * stride, np.arange(h) * stride)
    pixels = np.stack([jj.ravel(), ii.ravel()], axis=1).astype(np.float64)
    _, directions = camera.rays(pixels)
    normals = np.asarray(render.normal).reshape(-1, 3)
    facing = np.abs(np.einsum("ij,ij->i", np.nan_to_num(normals), directions)).reshape(h, w)
    base = np.ones((h, w, 3))
    base[hit] = (0.35 + 0.5 * facing[hit])[:, None]

    finite = np.isfinite(pixel_scores)
    lo, hi = (
        (float(np.min(pixel_scores[finite])), float(np.max(pixel_scores[finite])))
        if finite.any()
        else (0.0, 1.0)
    )
    if hi <= lo:
        hi = lo + 1.0

    width_px, height_px = camera.size
    figure = Figure(figsize=(1.25 * width_px / dpi, height_px / dpi), dpi=dpi)
    FigureCanvasAgg(figure)
    axes = figure.add_axes((0.0, 0.0, 0.8, 1.0))
    extent = (-0.5 * stride, (w - 0.5) * stride, (h - 0.5) * stride, -0.5 * stride)
    axes.imshow(base, extent=extent, interpolation="nearest")
    image = axes.imshow(
        np.ma.masked_invalid(pixel_scores),
        extent=extent,
        interpolation="nearest",
        cmap=cmap,
        vmin=lo,
        vmax=hi,
    )
    point_pixel = np.asarray(camera.project(np.asarray(selection.point)), dtype=np.float64)
    axes.plot(
        *point_pixel,
        marker="*",
        markersize=16,
        markerfacecolor="lime",
        markeredgecolor="black",
        linestyle="none",
        label="assistance point",
    )
    target_pixels = None
    if ends is not None:
        target_pixels = np.asarray(camera.project(ends), dtype=np.float64)
        axes.plot(
            target_pixels[:, 0],
            target_pixels[:, 1],
            color="cyan",
            linewidth=3,
            label="dissection target",
        )
    axes.set_xlim(-0.5, width_px - 0.5)
    axes.set_ylim(height_px - 0.5, -0.5)
    axes.set_axis_off()
    axes.legend(loc="lower left", fontsize=8)
    if title is not None:
        # Inside the axes, so the image keeps its one-to-one pixel mapping.
        axes.text(0.01, 0.99, title, transform=axes.transAxes, va="top", fontsize=11)
    colorbar_axes = figure.add_axes((0.84, 0.1, 0.03, 0.8))
    colorbar = figure.colorbar(image, cax=colorbar_axes)
    colorbar.set_label("APS score M (1/m)")

    out = Path(path)
    figure.savefig(out, dpi=dpi)
    return Heatmap(
        path=out,
        scores=pixel_scores,
        face=face,
        stride=stride,
        point_pixel=point_pixel,
        target_pixels=target_pixels,
    )


def marker_outline(path: str | os.PathLike[str], image: ArrayLike) -> int:
    """Writes ``image`` (H, W, 3) uint8 RGB as a PNG with the blue marker's segmentation
    (:func:`medic.perception.segment_marker`) outlined in yellow; returns its pixel count."""
    import cv2

    from medic.perception import segment_marker

    picture = np.ascontiguousarray(np.asarray(image, dtype=np.uint8))
    mask = segment_marker(picture)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outlined = cv2.drawContours(picture.copy(), contours, -1, (255, 255, 0), 1)
    cv2.imwrite(os.fspath(path), cv2.cvtColor(outlined, cv2.COLOR_RGB2BGR))
    return int(mask.sum())


def servo_curves(path: str | os.PathLike[str], records: list, *, dpi: int = 100) -> None:
    """Writes a PNG of the RMS weighted error and the mean wedge angle (degrees) per control
    step of ``records`` (:class:`medic.assistant.StepRecord`); held steps are gaps."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    steps = [r.index for r in records]
    error = [np.nan if r.error_rms is None else r.error_rms for r in records]
    wedge = [np.nan if r.wedge_mean_deg is None else r.wedge_mean_deg for r in records]
    figure = Figure(figsize=(6.4, 3.2), dpi=dpi)
    FigureCanvasAgg(figure)
    left, right = figure.subplots(1, 2)
    left.plot(steps, error, "o-", markersize=3)
    left.set(xlabel="control step", ylabel="RMS weighted error", title="error")
    right.plot(steps, wedge, "o-", markersize=3, color="tab:orange")
    right.set(xlabel="control step", ylabel="mean wedge angle (°)", title="wedge")
    figure.tight_layout()
    figure.savefig(os.fspath(path))
