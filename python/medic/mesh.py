"""Mesh generators (box, heightfield, the V-groove phantom of DESIGN.md §7) and file I/O.

All lengths are metres; the table is the plane z = 0 and generated meshes sit on it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import meshio
import numpy as np
from numpy.typing import ArrayLike

from medic import _core
from medic._core import MeshError, TetMesh

__all__ = [
    "GroovePhantom",
    "bottom_vertices",
    "box",
    "from_heightfield",
    "groove_phantom",
    "inverted_tets",
    "load",
    "nearest_surface_face",
    "save",
]


@dataclass(frozen=True)
class GroovePhantom:
    """The V-groove block: its mesh, the fixed bottom vertex ids, and the crease end points."""

    mesh: TetMesh
    fixed: np.ndarray
    """Vertex ids on the table (z = 0), int64."""
    crease: np.ndarray
    """(2, 3) end points of the crease on the surface, at y = 0 and y = size[1] (m)."""


def box(size: ArrayLike, *, cell: float) -> TetMesh:
    """Box [0, sx] × [0, sy] × [0, sz] (m) with cells of about ``cell`` m.

    Raises:
        MeshError: a non-positive or non-finite size or cell.
    """
    return _core.box_mesh(size, cell)


def from_heightfield(xs: ArrayLike, ys: ArrayLike, z: ArrayLike, *, layers: int) -> TetMesh:
    """Tet mesh of the solid 0 ≤ z ≤ z[i, j] over a rectilinear grid (m).

    ``xs`` (W,) and ``ys`` (H,) are strictly increasing, possibly non-uniform; ``z`` is (H, W)
    with row i at ``ys[i]`` and column j at ``xs[j]``; ``layers`` cell layers span each column.

    Raises:
        MeshError: bad shapes, non-increasing coordinates, heights ≤ 0, ``layers`` < 1.
    """
    if layers < 1:
        raise MeshError(f"layers must be at least 1, got {layers}")
    return _core.heightfield(xs, ys, z, layers)


def groove_phantom(
    angle_deg: float,
    *,
    size: ArrayLike = (0.08, 0.05, 0.03),
    depth: float = 0.015,
    cell: float = 0.005,
) -> GroovePhantom:
    """The V-groove phantom (DESIGN.md §7): a block with a groove along y at x = size[0] / 2,
    ``depth`` m deep with opening angle ``angle_deg``; vertex columns on the crease and on both
    groove edges keep the walls planar.

    Raises:
        MeshError: an angle outside (0°, 180°), a groove deeper or wider than the block.
    """
    mesh, fixed, crease = _core.groove_phantom(angle_deg, size, depth, cell)
    return GroovePhantom(mesh=mesh, fixed=fixed, crease=crease)


def bottom_vertices(mesh: TetMesh, *, tolerance: float = 1e-9) -> np.ndarray:
    """Ids of the vertices within ``tolerance`` m of the mesh's lowest z (the table)."""
    z = mesh.vertices[:, 2]
    return np.flatnonzero(z <= z.min() + tolerance)


def nearest_surface_face(mesh: TetMesh, point: ArrayLike, x: ArrayLike | None = None) -> int:
    """Index (into ``mesh.surface_faces``) of the face whose centroid at state ``x`` (default
    rest) is nearest ``point`` (3,) m."""
    positions = mesh.vertices if x is None else np.asarray(x, dtype=np.float64)
    centroids = positions[mesh.surface_faces].mean(axis=1)
    return int(np.argmin(np.linalg.norm(centroids - np.asarray(point, dtype=np.float64), axis=1)))


def inverted_tets(mesh: TetMesh, x: ArrayLike) -> np.ndarray:
    """Ids of the tets whose signed volume at state ``x`` (N, 3) m is not positive."""
    positions = np.asarray(x, dtype=np.float64)
    a, b, c, d = (positions[mesh.tets[:, i]] for i in range(4))
    return np.flatnonzero(np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) <= 0.0)


def load(path: str | os.PathLike[str]) -> TetMesh:
    """Reads the tetrahedra of a mesh file through meshio (.vtu, .msh, .vtk, ...).

    Raises:
        MeshError: the file has no linear tetrahedra, or meshio cannot parse it.
        OSError: the file cannot be read.
    """
    try:
        data = meshio.read(os.fspath(path))
    except (meshio.ReadError, ValueError, KeyError) as error:
        raise MeshError(f"cannot read mesh file {os.fspath(path)!r}: {error}") from error
    blocks = [block.data for block in data.cells if block.type == "tetra"]
    if not blocks:
        kinds = sorted({block.type for block in data.cells})
        raise MeshError(f"{os.fspath(path)!r} has no linear tetrahedra (cell types: {kinds})")
    return TetMesh(np.asarray(data.points, dtype=np.float64), np.concatenate(blocks))


def save(path: str | os.PathLike[str], mesh: TetMesh, x: ArrayLike | None = None) -> None:
    """Writes ``mesh`` (at state ``x`` (N, 3) m, default rest) through meshio; the format comes
    from the extension.

    Raises:
        MeshError: ``x`` has the wrong shape, or meshio does not know the extension.
    """
    points = mesh.vertices if x is None else np.asarray(x, dtype=np.float64)
    if points.shape != (mesh.n_vertices, 3):
        raise MeshError(f"x must have shape ({mesh.n_vertices}, 3), got {points.shape}")
    try:
        meshio.write_points_cells(os.fspath(path), points, [("tetra", mesh.tets)])
    except (meshio.WriteError, KeyError) as error:
        raise MeshError(f"cannot write mesh file {os.fspath(path)!r}: {error}") from error
