"""Tissue model from a point cloud (meshReconstruction, DESIGN.md §5): a heightfield over the
table fitted to the cloud, then a tet mesh of the solid under it with the bottom fixed.

Frames. The table is the plane z = ``table_z`` of the world frame (DESIGN.md §7: z = 0, z up).
The heightfield lives on a rectilinear grid in a *grid frame*: the world frame shifted down to
the table, or, given a dissection target (q1, q2), the frame with x across the target, y along
its horizontal direction and the origin under q1 — so the grid has a vertex column on the
target line, rows at both of its ends, and ``fine_cell`` columns within ``fine_width`` of it
(:func:`medic.mesh.from_heightfield` builds axis-aligned grids: the mesh is built in the grid
frame and its vertices are carried to the world frame).

Fit. The points are binned into sub-cells that never straddle a grid line, each bin keeping its
median height (binning; the first outlier rejection). The vertex heights are the weighted
least-squares fit of the mesh's own piecewise-linear top surface (the triangles of
``from_heightfield``) to the bins, with a small membrane term (fills holes) and a bending term
(smoothing: each vertex against the line through its two neighbours, across and along).
Bending is robust: a first fit without it finds the kinks, and any kink taller than
``kink_height`` (a crease, a groove edge) is exempt (Tukey's biweight), as is the target
column; so stereo ripples are flattened and creases survive. Bins far off the surface are
rejected the same way (``outlier_distance``), over a few re-weighted solves.

Limitation: a heightfield has no overhangs (a fold, an undercut); load a mesh file
(:func:`medic.mesh.load`) for those. The footprint is the grid-frame bounding rectangle of the
cloud (its central 99.8 %); grid cells without points are filled by the regularisers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from medic._core import GeometryError, ParameterError, PerceptionError, TetMesh
from medic.mesh import from_heightfield

__all__ = [
    "MAX_NODES",
    "HeightfieldFit",
    "HeightfieldParams",
    "fit_heightfield",
    "heightfield_mesh",
    "reconstruct",
]

MAX_NODES = 4000
"""Largest grid (vertex columns) fitted: the normal equations are solved densely."""


@dataclass(frozen=True)
class HeightfieldParams:
    """Tuning of the heightfield fit (weights are relative to the mean data weight per grid
    vertex, so they do not depend on the number of points)."""

    smoothing: float = 1e-4
    """Membrane (∫|∇h|²) weight: fills cells without points; larger flattens slopes."""
    bending: float = 10.0
    """Weight of the robust bending term (vertex against its neighbours' line)."""
    kink_height: float = 0.001
    """Kinks taller than this (m: vertex off its neighbours' line) are kept, not smoothed."""
    outlier_distance: float = 0.002
    """Bins off the surface by more than this (m), or 4.685 robust standard deviations if
    that is more, are rejected."""
    min_height: float = 0.001
    """Heights are clamped to at least this (m): mesh columns must be positive."""
    iterations: int = 4
    """Re-weighted solves (the first without bending)."""

    def __post_init__(self) -> None:
        for name in ("smoothing", "kink_height", "outlier_distance", "min_height"):
            _check_positive(name, getattr(self, name))
        if not (np.isfinite(self.bending) and self.bending >= 0):
            raise ParameterError(f"bending must be >= 0 and finite, got {self.bending}")
        if self.iterations < 1:
            raise ParameterError(f"iterations must be at least 1, got {self.iterations}")


@dataclass(frozen=True)
class HeightfieldFit:
    """A heightfield fitted to a cloud, in its grid frame (m)."""

    xs: np.ndarray
    """(W,) column x coordinates in the grid frame, increasing (m)."""
    ys: np.ndarray
    """(H,) row y coordinates in the grid frame, increasing (m)."""
    heights: np.ndarray
    """(H, W) top heights above the table (m), row i at ys[i], column j at xs[j]."""
    world_from_grid: np.ndarray
    """4×4 rigid transform from the grid frame (table at z = 0) to the world frame (m)."""
    target_column: int | None
    """Index into ``xs`` of the column on the target line (None without a target)."""
    rms_residual: float
    """RMS height residual (m) of the inlier bins, weighted by their point counts."""
    n_points: int
    """Points used (finite, above the table, inside the footprint)."""
    inlier_fraction: float
    """Share of the used points in bins kept by the outlier rejection."""

    def median_height(self) -> float:
        """The median of the heights over the footprint's area (m): each vertex weighted by
        its dual cell (half the spacing to each neighbour), so a refined band does not count
        more than the rest of the tissue."""

        def dual(ticks: np.ndarray) -> np.ndarray:
            edges = np.concatenate([ticks[:1], (ticks[1:] + ticks[:-1]) / 2, ticks[-1:]])
            return np.diff(edges)

        heights = self.heights.ravel()
        order = np.argsort(heights)
        area = np.cumsum(np.outer(dual(self.ys), dual(self.xs)).ravel()[order])
        return float(heights[order][np.searchsorted(area, area[-1] / 2)])

    def to_world(self, local: ArrayLike) -> np.ndarray:
        """(N, 3) grid-frame points to world points (m)."""
        pose = self.world_from_grid
        return np.asarray(local, dtype=np.float64) @ pose[:3, :3].T + pose[:3, 3]

    def to_grid(self, points: ArrayLike) -> np.ndarray:
        """(N, 3) world points to grid-frame points (m)."""
        pose = self.world_from_grid
        return (np.asarray(points, dtype=np.float64) - pose[:3, 3]) @ pose[:3, :3]

    def height_at(self, x: ArrayLike, y: ArrayLike) -> np.ndarray:
        """Height above the table (m) of the mesh's top surface at grid-frame (x, y) (m); NaN
        outside the grid."""
        x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
        out = np.full(x.shape, np.nan)
        inside = (x >= self.xs[0]) & (x <= self.xs[-1]) & (y >= self.ys[0]) & (y <= self.ys[-1])
        nodes, weights = _surface_basis(self.xs, self.ys, x[inside], y[inside])
        out[inside] = (self.heights.ravel()[nodes] * weights).sum(axis=1)
        return out


def reconstruct(
    points: ArrayLike,
    *,
    table_z: float | None = None,
    cell: float = 0.005,
    target: ArrayLike | None = None,
    fine_cell: float = 0.0015,
    fine_width: float = 0.012,
    layers: int | None = None,
    layer_cell: float | None = None,
    params: HeightfieldParams | None = None,
) -> tuple[TetMesh, np.ndarray]:
    """Tet mesh (world frame, m) of the tissue seen as the world point cloud ``points`` (P, 3)
    m, and the ids of its bottom vertices (on the table: the ones to fix).

    Args:
        table_z: height of the table plane in the world frame (m); None: 0 (DESIGN.md §7).
        cell: grid spacing (m) away from the target (along it too).
        target: (2, 3) world points q1, q2 of the dissection target: the grid is aligned with
            the horizontal direction of q1 → q2 and refined across it.
        fine_cell: spacing (m) across the target within ``fine_width`` of its line.
        fine_width: distance (m) from the target line, on each side, that is refined.
        layers: vertical cell layers of every column; None: the median height over the
            footprint (:meth:`HeightfieldFit.median_height`) / ``layer_cell``, rounded (at
            least 1).
        layer_cell: the vertical spacing (m) that sets the default ``layers``; None: ``cell``.
        params: fit tuning (default :class:`HeightfieldParams`).

    Raises:
        PerceptionError: no finite point above the table, or a cloud too small for a grid.
        GeometryError: a bad target (shape, non-finite, vertical, zero length).
        ParameterError: a non-positive or non-finite cell, fine_cell, fine_width,
            layer_cell or table_z, ``layers`` < 1, or a grid of more than :data:`MAX_NODES`
            vertex columns.
    """
    if layer_cell is not None:
        _check_positive("layer_cell", layer_cell)
    fit = fit_heightfield(
        points,
        table_z=table_z,
        cell=cell,
        target=target,
        fine_cell=fine_cell,
        fine_width=fine_width,
        params=params,
    )
    if layers is None:
        spacing = cell if layer_cell is None else layer_cell
        layers = max(1, int(round(fit.median_height() / spacing)))
    return heightfield_mesh(fit, layers=layers)


def heightfield_mesh(fit: HeightfieldFit, *, layers: int) -> tuple[TetMesh, np.ndarray]:
    """The tet mesh of a fitted heightfield in the world frame (m), and its bottom vertex ids.

    Raises:
        ParameterError: ``layers`` < 1.
    """
    if layers < 1:
        raise ParameterError(f"layers must be at least 1, got {layers}")
    local = from_heightfield(fit.xs, fit.ys, fit.heights, layers=layers)
    fixed = np.arange(len(fit.xs) * len(fit.ys), dtype=np.int64)  # from_heightfield: bottom first
    return TetMesh(fit.to_world(local.vertices), local.tets), fixed


def fit_heightfield(
    points: ArrayLike,
    *,
    table_z: float | None = None,
    cell: float = 0.005,
    target: ArrayLike | None = None,
    fine_cell: float = 0.0015,
    fine_width: float = 0.012,
    params: HeightfieldParams | None = None,
) -> HeightfieldFit:
    """The heightfield of :func:`reconstruct` (same arguments and errors)."""
    p = params or HeightfieldParams()
    for name, value in (("cell", cell), ("fine_cell", fine_cell), ("fine_width", fine_width)):
        _check_positive(name, value)
    table = 0.0 if table_z is None else float(table_z)
    if not np.isfinite(table):
        raise ParameterError(f"table_z must be finite, got {table_z}")
    world_from_grid, length = _grid_frame(target, table)
    local = _local_points(points, world_from_grid)
    lo = np.quantile(local[:, :2], 0.001, axis=0)
    hi = np.quantile(local[:, :2], 0.999, axis=0)
    spacing = min(cell, fine_cell) if target is not None else cell
    if np.any(hi - lo < 2 * spacing):
        raise PerceptionError(
            f"the cloud spans {(hi - lo) * 1e3} mm: too small for a grid of {spacing} m"
        )
    local = local[np.all((local[:, :2] >= lo) & (local[:, :2] <= hi), axis=1)]
    if target is None:
        xs, ys = _uniform_ticks(lo[0], hi[0], cell), _uniform_ticks(lo[1], hi[1], cell)
        column = None
    else:
        xs = _refined_ticks(lo[0], hi[0], cell, fine_cell, fine_width)
        step = length / max(1, int(np.ceil(length / cell - 1e-9)))
        rows = step * np.arange(np.floor(lo[1] / step), np.ceil(hi[1] / step) + 1)
        ys = _clip_ticks(rows, lo[1], hi[1], step)
        on_line = np.flatnonzero(np.abs(xs) < 1e-12)
        column = int(on_line[0]) if len(on_line) else None
    if len(xs) * len(ys) > MAX_NODES:
        raise ParameterError(
            f"a {len(xs)} x {len(ys)} grid exceeds {MAX_NODES} vertex columns: "
            "raise cell or fine_cell"
        )
    bins = _bin_medians(local, xs, ys, spacing / 3)
    heights, rms, inliers = _fit(xs, ys, bins, p, column)
    return HeightfieldFit(
        xs=xs,
        ys=ys,
        heights=np.maximum(heights, p.min_height),
        world_from_grid=world_from_grid,
        target_column=column,
        rms_residual=rms,
        n_points=len(local),
        inlier_fraction=inliers,
    )


# --- grid ----------------------------------------------------------------------------------


def _check_positive(name: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(f"{name} must be positive and finite, got {value}")


def _grid_frame(target: ArrayLike | None, table: float) -> tuple[np.ndarray, float]:
    """world_from_grid and the target's horizontal length (0 without a target)."""
    pose = np.eye(4)
    pose[2, 3] = table
    if target is None:
        return pose, 0.0
    q = np.asarray(target, dtype=np.float64)
    if q.shape != (2, 3) or not np.all(np.isfinite(q)):
        raise GeometryError(f"target must be two finite world points, shape (2, 3), got {q.shape}")
    along = q[1, :2] - q[0, :2]
    length = float(np.linalg.norm(along))
    if not length > 1e-3 * float(np.linalg.norm(q[1] - q[0])) or length == 0.0:
        raise GeometryError("the target must have a horizontal extent (it is vertical or empty)")
    along /= length
    pose[:2, 0] = [along[1], -along[0]]  # x across, y along: x × y = +z
    pose[:2, 1] = along
    pose[:2, 3] = q[0, :2]
    return pose, length


def _local_points(points: ArrayLike, world_from_grid: np.ndarray) -> np.ndarray:
    cloud = np.asarray(points, dtype=np.float64)
    if cloud.ndim != 2 or cloud.shape[1] != 3:
        raise PerceptionError(f"points must have shape (P, 3), got {cloud.shape}")
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    if len(cloud) == 0:
        raise PerceptionError("the point cloud is empty (or all non-finite)")
    local = (cloud - world_from_grid[:3, 3]) @ world_from_grid[:3, :3]
    local = local[local[:, 2] > 0.0]
    if len(local) < 16:
        raise PerceptionError(f"only {len(local)} points above the table: too few to reconstruct")
    return local


def _uniform_ticks(lo: float, hi: float, cell: float) -> np.ndarray:
    return np.linspace(lo, hi, max(1, int(round((hi - lo) / cell))) + 1)


def _refined_ticks(lo: float, hi: float, cell: float, fine: float, width: float) -> np.ndarray:
    """Columns across the target: ``fine`` spacing within ``width`` of 0, ``cell`` beyond."""
    n = int(np.floor(width / fine + 1e-9))
    edge = n * fine
    inner = fine * np.arange(-n, n + 1)
    reach = max(abs(lo), abs(hi)) - edge
    outer = edge + cell * np.arange(1, max(0, int(np.ceil(reach / cell)) + 1) + 1)
    ticks = np.concatenate([-outer[::-1], inner, outer])
    spacing = np.where(np.abs(ticks) <= edge + 1e-12, fine, cell)
    return _clip_ticks(ticks, lo, hi, spacing)


def _clip_ticks(ticks: np.ndarray, lo: float, hi: float, spacing: float | np.ndarray) -> np.ndarray:
    """The ticks inside (lo, hi) by more than half their spacing, plus lo and hi."""
    gap = 0.5 * np.broadcast_to(spacing, ticks.shape)
    keep = (ticks > lo + gap) & (ticks < hi - gap)
    return np.concatenate([[lo], ticks[keep], [hi]])


# --- fit -----------------------------------------------------------------------------------


def _sub_ticks(ticks: np.ndarray, size: float) -> np.ndarray:
    """Bin edges: each grid interval split into pieces of about ``size``."""
    parts = [
        np.linspace(a, b, max(1, int(round((b - a) / size))) + 1)[:-1]
        for a, b in zip(ticks[:-1], ticks[1:], strict=True)
    ]
    return np.concatenate([*parts, ticks[-1:]])


def _bin_medians(local: np.ndarray, xs: np.ndarray, ys: np.ndarray, size: float) -> np.ndarray:
    """(B, 4) bins: centroid x, centroid y, median height, point count."""
    bx, by = _sub_ticks(xs, size), _sub_ticks(ys, size)
    col = np.clip(np.searchsorted(bx, local[:, 0], side="right") - 1, 0, len(bx) - 2)
    row = np.clip(np.searchsorted(by, local[:, 1], side="right") - 1, 0, len(by) - 2)
    key = row * (len(bx) - 1) + col
    order = np.lexsort((local[:, 2], key))
    key, ordered = key[order], local[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    low, high = starts + (counts - 1) // 2, starts + counts // 2
    median = 0.5 * (ordered[low, 2] + ordered[high, 2])
    cx = np.add.reduceat(ordered[:, 0], starts) / counts
    cy = np.add.reduceat(ordered[:, 1], starts) / counts
    return np.column_stack([cx, cy, median, counts.astype(np.float64)])


def _surface_basis(
    xs: np.ndarray, ys: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Node ids (K, 3) and weights (K, 3) of the top-surface triangle above each (x, y).

    from_heightfield mirrors each cell's Kuhn subdivision on odd indices, so the top of cell
    (row i, column j) is split along its diagonal (0, 0)–(1, 1) when i + j is even, else along
    (1, 0)–(0, 1) (cell coordinates s along x, t along y).
    """
    nx = len(xs)
    j = np.clip(np.searchsorted(xs, x, side="right") - 1, 0, nx - 2)
    i = np.clip(np.searchsorted(ys, y, side="right") - 1, 0, len(ys) - 2)
    s = np.clip((x - xs[j]) / (xs[j + 1] - xs[j]), 0.0, 1.0)
    t = np.clip((y - ys[i]) / (ys[i + 1] - ys[i]), 0.0, 1.0)
    n00, n10 = i * nx + j, i * nx + j + 1
    n01, n11 = n00 + nx, n10 + nx
    even, lower, below = ((i + j) % 2 == 0)[:, None], (s >= t)[:, None], (s + t <= 1.0)[:, None]
    nodes = np.where(
        even,
        np.where(lower, np.column_stack([n00, n10, n11]), np.column_stack([n00, n01, n11])),
        np.where(below, np.column_stack([n00, n10, n01]), np.column_stack([n11, n01, n10])),
    )
    weights = np.where(
        even,
        np.where(lower, np.column_stack([1 - s, s - t, t]), np.column_stack([1 - t, t - s, s])),
        np.where(
            below,
            np.column_stack([1 - s - t, s, t]),
            np.column_stack([s + t - 1, 1 - s, 1 - t]),
        ),
    )
    return nodes, weights


def _quadratic(ids: np.ndarray, coeff: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """Dense (N, N) Σ_t w_t c_t c_tᵀ over the rows t of (ids, coeff), each c_t on nodes ids_t."""
    k = ids.shape[1]
    rows = np.repeat(ids, k, axis=1).ravel()
    cols = np.tile(ids, (1, k)).ravel()
    values = np.einsum("ti,tj->tij", coeff, coeff).reshape(len(ids), k * k) * weights[:, None]
    return np.bincount(rows * n + cols, weights=values.ravel(), minlength=n * n).reshape(n, n)


def _membrane(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Dense (N, N) Σ_edges (dual length / length)(h_a − h_b)², the grid's ∫|∇h|²."""
    nx, ny = len(xs), len(ys)
    dx, dy = np.diff(xs), np.diff(ys)
    dual_x = np.r_[dx[0] / 2, (dx[:-1] + dx[1:]) / 2, dx[-1] / 2]
    dual_y = np.r_[dy[0] / 2, (dy[:-1] + dy[1:]) / 2, dy[-1] / 2]
    grid = np.arange(nx * ny, dtype=np.int64).reshape(ny, nx)
    ids = np.concatenate(
        [
            np.stack([grid[:, :-1].ravel(), grid[:, 1:].ravel()], axis=1),
            np.stack([grid[:-1, :].ravel(), grid[1:, :].ravel()], axis=1),
        ]
    )
    weights = np.concatenate(
        [(dual_y[:, None] / dx[None, :]).ravel(), (dual_x[None, :] / dy[:, None]).ravel()]
    )
    coeff = np.tile([1.0, -1.0], (len(ids), 1))
    return _quadratic(ids, coeff, weights, nx * ny)


def _bending_triples(
    xs: np.ndarray, ys: np.ndarray, free_column: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """Node ids (T, 3) and coefficients (T, 3) of the bending residuals (m): each interior
    vertex's height minus the line through its two neighbours, along x (except on column
    ``free_column``) and along y."""
    nx, ny = len(xs), len(ys)
    grid = np.arange(nx * ny, dtype=np.int64).reshape(ny, nx)
    ids, coeffs = [], []
    for lines, ticks, free in ((grid, xs, free_column), (grid.T, ys, None)):
        inner = np.arange(1, len(ticks) - 1)
        inner = inner[inner != free]
        a, b = ticks[inner] - ticks[inner - 1], ticks[inner + 1] - ticks[inner]
        coeff = np.column_stack([-b / (a + b), np.ones_like(a), -a / (a + b)])
        triple = np.stack([lines[:, inner - 1], lines[:, inner], lines[:, inner + 1]], axis=2)
        ids.append(triple.reshape(-1, 3))
        coeffs.append(np.tile(coeff, (lines.shape[0], 1)))
    return np.concatenate(ids), np.concatenate(coeffs)


def _tukey(u: np.ndarray) -> np.ndarray:
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)


def _fit(
    xs: np.ndarray,
    ys: np.ndarray,
    bins: np.ndarray,
    p: HeightfieldParams,
    free_column: int | None,
) -> tuple[np.ndarray, float, float]:
    """Robust weighted least squares of the vertex heights: (H, W) heights (m), the RMS
    residual of the inlier bins (m) and the inliers' share of the points."""
    n = len(xs) * len(ys)
    nodes, basis = _surface_basis(xs, ys, bins[:, 0], bins[:, 1])
    z, count = bins[:, 2], bins[:, 3]
    scale = count.sum() / n  # mean data weight per vertex
    membrane = _membrane(xs, ys) * (p.smoothing * scale)
    triples, coeff = _bending_triples(xs, ys, free_column)
    bend = np.zeros(len(triples))  # the first solve finds the kinks to keep
    robust = np.ones_like(z)
    for _ in range(p.iterations):
        w = count * robust
        normal = _quadratic(nodes, basis, w, n) + membrane + _quadratic(triples, coeff, bend, n)
        rhs = np.bincount(nodes.ravel(), weights=(basis * (w * z)[:, None]).ravel(), minlength=n)
        heights = np.linalg.solve(normal, rhs)
        kink = (heights[triples] * coeff).sum(axis=1)
        bend = p.bending * scale * _tukey(kink / p.kink_height)
        residual = z - (heights[nodes] * basis).sum(axis=1)
        sigma = 1.4826 * float(np.median(np.abs(residual)))
        robust = _tukey(residual / max(4.685 * sigma, p.outlier_distance))
    keep = robust > 0
    rms = float(np.sqrt(np.average(residual[keep] ** 2, weights=count[keep])))
    return heights.reshape(len(ys), len(xs)), rms, float(count[keep].sum() / count.sum())
