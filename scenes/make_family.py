"""Writes the phantom family (DESIGN.md §8) into ``scenes/family/``: scenes next to P1–P3 on
which a change is judged to generalize. Members, each a scene file (and for the heightfield
shapes a mesh file of the truth tissue in ``scenes/family/meshes/``):

- ``angle-40`` … ``angle-85``: the §7 V-groove at every opening angle from 40° to 85° in 5°
  steps;
- ``depth-10mm``, ``depth-20mm``: a 60° groove 10 or 20 mm deep;
- ``walls-15-35``, ``walls-30-10``: walls leaning unequally (degrees from the vertical, left
  then right) into a crease 15 mm deep;
- ``lobes-60``, ``lobes-90``: two rounded lobes (circular arcs) meeting in a cleft whose walls
  open at 60° or 90°;
- ``waves-55``: a 55° groove whose whole top waves along it (2 mm, 40 mm wavelength);
- ``off-crease-60``, ``oblique-60``: a 60° groove with the target on one wall 2 mm above the
  crease, or crossing the crease at an angle (its ends 1 mm to either side);
- ``look-x-60``, ``look-y-60``, ``tilt-0-60``, ``tilt-20-60``: a 60° groove seen from the look-at
  point moved 6 mm across or 8 mm along the groove, or with the camera tilted 0° or 20°.

Units are SI; every target lies on the surface. Run from the repository root:

    python scenes/make_family.py
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import tomli_w

from medic.mesh import from_heightfield, save

FAMILY = Path(__file__).parent / "family"
SIZE = (0.08, 0.05, 0.03)
"""The block (m), as the §7 phantoms."""
CREASE_X = 0.04
TRUTH_CELL = 0.0035
"""The heightfield truth tissues' cell (m), as the groove worlds' ``[world] cell``."""
Y_ENDS = (0.01, 0.04)
"""The target's ends along the groove (m), as P1–P3."""

Profile = Callable[[np.ndarray], np.ndarray]


def v_profile(left_deg: float, right_deg: float, depth: float = 0.015) -> Profile:
    """Heights z(x) (m) of a block top with a crease ``depth`` deep at CREASE_X, its walls
    leaning ``left_deg`` and ``right_deg`` from the vertical."""
    top = SIZE[2]
    left, right = math.tan(math.radians(left_deg)), math.tan(math.radians(right_deg))

    def z(x: np.ndarray) -> np.ndarray:
        dx = x - CREASE_X
        rise = np.where(dx < 0, -dx / left, dx / right)
        return np.minimum(top, top - depth + rise)

    return z


def lobe_profile(opening_deg: float, radius: float) -> Profile:
    """Two circular lobes of ``radius`` (m) whose arcs meet at CREASE_X in a cleft opening at
    ``opening_deg``, flat at the block top beyond their crowns."""
    half = math.radians(opening_deg / 2)
    offset = radius * math.cos(half)  # the centres' distance from the cleft
    centre_z = SIZE[2] - radius

    def z(x: np.ndarray) -> np.ndarray:
        dx = np.abs(x - CREASE_X)
        arc = centre_z + np.sqrt(np.maximum(radius**2 - (dx - offset) ** 2, 0.0))
        return np.where(dx < offset, arc, SIZE[2])

    return z


def heightfield_member(
    out: Path,
    name: str,
    profile: Profile,
    breaks: list[float],
    wave: tuple[float, float] | None = None,
) -> tuple[str, Callable[[float, float], float]]:
    """Writes into ``out``/meshes the truth mesh of a top z(x, y) = profile(x) (+ wave
    amplitude · sin(2πy / λ)); vertex columns at ``breaks`` (m) keep the creases; returns the
    scene's mesh path (relative to ``out``) and z."""

    def height(x: float, y: float) -> float:
        z = float(profile(np.array([x]))[0])
        if wave is not None:
            z += wave[0] * math.sin(2 * math.pi * y / wave[1])
        return z

    grid = np.linspace(0, SIZE[0], round(SIZE[0] / TRUTH_CELL) + 1)
    # Grid columns closer than 0.3 cells to a break would leave sliver cells beside it.
    near = np.abs(grid[:, None] - np.asarray(breaks)[None, :]).min(axis=1) < 0.3 * TRUTH_CELL
    xs = np.unique(np.round(np.concatenate([grid[~near], breaks]), 9))
    ys = np.linspace(0, SIZE[1], round(SIZE[1] / (TRUTH_CELL if wave is None else 0.0025)) + 1)
    z = np.array([[height(x, y) for x in xs] for y in ys])
    mesh = from_heightfield(xs, ys, z, layers=math.ceil(SIZE[2] / TRUTH_CELL))
    path = out / "meshes" / f"{name}.vtu"
    path.parent.mkdir(parents=True, exist_ok=True)
    save(path, mesh)
    return f"meshes/{name}.vtu", height


def groove_height(angle_deg: float, depth: float = 0.015) -> Callable[[float, float], float]:
    """z(x, y) of the §7 groove of ``angle_deg`` and ``depth``."""
    half = angle_deg / 2
    profile = v_profile(half, half, depth)
    return lambda x, y: float(profile(np.array([x]))[0])


def scene(
    phantom: dict,
    height: Callable[[float, float], float],
    *,
    ends_x: tuple[float, float] = (CREASE_X, CREASE_X),
    camera: dict | None = None,
) -> dict:
    """A scene: ``phantom``, the target from (ends_x[0], 10 mm) to (ends_x[1], 40 mm) on the
    surface, and the §7 defaults for the rest."""
    q1, q2 = ((x, y, height(x, y)) for x, y in zip(ends_x, Y_ENDS, strict=True))
    data = {
        "phantom": phantom,
        "dissection": {"q1": [round(c, 6) for c in q1], "q2": [round(c, 6) for c in q2]},
    }
    if camera:
        data["camera"] = camera
    return data


def members(out: Path = FAMILY) -> dict[str, dict]:
    """Every member's scene, by name; the heightfield members' meshes are written into
    ``out``/meshes."""
    scenes = {}
    for angle in range(40, 90, 5):
        scenes[f"angle-{angle}"] = scene(
            {"kind": "groove", "angle_deg": float(angle)}, groove_height(angle)
        )
    for depth in (0.010, 0.020):
        phantom = {"kind": "groove", "angle_deg": 60.0, "depth": depth}
        scenes[f"depth-{round(depth * 1e3)}mm"] = scene(phantom, groove_height(60.0, depth))
    for left, right in ((15.0, 35.0), (30.0, 10.0)):
        name = f"walls-{left:.0f}-{right:.0f}"
        edges = [
            CREASE_X - 0.015 * math.tan(math.radians(left)),
            CREASE_X + 0.015 * math.tan(math.radians(right)),
        ]
        path, height = heightfield_member(out, name, v_profile(left, right), [CREASE_X, *edges])
        scenes[name] = scene({"kind": "file", "path": path}, height)
    for opening, radius in ((60.0, 0.014), (90.0, 0.020)):
        name = f"lobes-{opening:.0f}"
        offset = radius * math.cos(math.radians(opening / 2))
        breaks = list(CREASE_X + np.linspace(-offset, offset, 17))
        path, height = heightfield_member(out, name, lobe_profile(opening, radius), breaks)
        scenes[name] = scene({"kind": "file", "path": path}, height)
    edges = [CREASE_X + s * 0.015 * math.tan(math.radians(27.5)) for s in (-1, 1)]
    path, height = heightfield_member(
        out, "waves-55", v_profile(27.5, 27.5), [CREASE_X, *edges], wave=(0.002, 0.04)
    )
    scenes["waves-55"] = scene({"kind": "file", "path": path}, height)
    groove_60 = {"kind": "groove", "angle_deg": 60.0}
    up_wall = CREASE_X + 0.002 * math.tan(math.radians(30.0))  # 2 mm above the crease
    scenes["off-crease-60"] = scene(groove_60, groove_height(60.0), ends_x=(up_wall, up_wall))
    scenes["oblique-60"] = scene(groove_60, groove_height(60.0), ends_x=(0.039, 0.041))
    middle = (CREASE_X, 0.025, 0.015)
    looks = {
        "look-x-60": {"look_at": [middle[0] + 0.006, middle[1], middle[2]]},
        "look-y-60": {"look_at": [middle[0], middle[1] - 0.008, middle[2]]},
        "tilt-0-60": {"tilt_deg": 0.0},
        "tilt-20-60": {"tilt_deg": 20.0},
    }
    for name, camera in looks.items():
        scenes[name] = scene(groove_60, groove_height(60.0), camera=camera)
    return scenes


def main() -> None:
    FAMILY.mkdir(exist_ok=True)
    family = members()
    for name, data in family.items():
        header = f"# Phantom family member {name!r}, written by scenes/make_family.py.\n"
        (FAMILY / f"{name}.toml").write_text(header + tomli_w.dumps(data))
    print(f"wrote {len(family)} scenes into {FAMILY}")


if __name__ == "__main__":
    main()
