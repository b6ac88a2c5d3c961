"""Scene files: one trial's phantom, simulated world, camera, request, method and parameters.

A scene is a TOML file (``scenes/p1.toml`` … ``p3.toml`` ship the DESIGN.md §7 defaults, every key
written out). :func:`load_scene` reads one, :meth:`Scene.from_dict` validates a mapping, and
:meth:`Scene.with_overrides` derives a new scene by dotted key (parameter sweeps)::

    scene = load_scene("scenes/p1.toml").with_overrides({"params.alpha": 0.2, "world.mu": 0.5})

Units are SI — metres, pascals, seconds — and degrees only where a key's name ends in ``_deg``.
Lists of 3 numbers are world points (m). Every section is a frozen dataclass that validates itself
on construction; any unknown section or key, wrong type, wrong length, non-finite or out-of-range
value raises :class:`medic.SceneError` naming the source and the key as ``[section] key``, e.g.
``scenes/p1.toml: [params] kp: must be > 0, got -1.0``. Missing keys take the defaults below;
missing sections take all defaults, except [phantom] and [dissection], which are required.
In :meth:`Scene.from_dict` (and so in overrides) a value of ``None`` means "absent": the key takes
its default.
"""

from __future__ import annotations

import difflib
import math
import numbers
import os
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from medic._core import SceneError

__all__ = [
    "CameraSpec",
    "DissectionSpec",
    "MaterialSpec",
    "MethodSpec",
    "ParamsSpec",
    "PhantomSpec",
    "SessionSpec",
    "Scene",
    "WorldSpec",
    "load_scene",
]

Point = tuple[float, float, float]
"""A world point (m)."""
Matrix4 = tuple[tuple[float, float, float, float], ...]
"""A 4×4 rigid transform, row-major (m)."""

_GROOVE_SIZE: Point = (0.08, 0.05, 0.03)
_GROOVE_DEPTH = 0.015
_CAMERA_DISTANCE = 0.10
_CAMERA_TILT_DEG = 10.0
_RIGID_TOLERANCE = 1e-6


# --- checking helpers: one per kind of value ------------------------------------------------------


class _Bad(Exception):
    """A value failed its check; the section/key context is added by the caller."""


@dataclass(frozen=True)
class _Range:
    """An interval of the real line, written as ``"> 0"``, ``">= 0"``, ``"(0, 180]"`` …"""

    text: str
    lo: float
    lo_closed: bool
    hi: float = math.inf
    hi_closed: bool = False

    @classmethod
    def parse(cls, spec: str) -> _Range:
        if spec.startswith(">="):
            return cls(spec, float(spec[2:]), True)
        if spec.startswith(">"):
            return cls(spec, float(spec[1:]), False)
        lo, hi = spec[1:-1].split(",")
        return cls(f"in {spec}", float(lo), spec[0] == "[", float(hi), spec[-1] == "]")

    def require(self, x: float) -> None:
        above = x >= self.lo if self.lo_closed else x > self.lo
        below = x <= self.hi if self.hi_closed else x < self.hi
        if not (above and below):
            raise _Bad(f"must be {self.text}, got {x!r}")


Check = Callable[[Any], Any]


def _as_float(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _Bad(f"must be a number, got {type(value).__name__} {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise _Bad(f"must be finite, got {x!r}")
    return x


def _number(within: str | None = None) -> Check:
    """A finite int or float, stored as float, optionally inside an interval (:class:`_Range`)."""
    interval = _Range.parse(within) if within else None

    def check(value: Any) -> float:
        x = _as_float(value)
        if interval:
            interval.require(x)
        return x

    return check


def _integer(within: str = "> 0") -> Check:
    """An int (not a bool, not a float) inside an interval."""
    interval = _Range.parse(within)

    def check(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise _Bad(f"must be an integer, got {type(value).__name__} {value!r}")
        interval.require(int(value))
        return int(value)

    return check


def _numbers(length: int | None = None, each: str | None = None, *, increasing=False) -> Check:
    """A non-empty list of numbers (exactly ``length`` if given), stored as a tuple of floats."""
    element = _number(each)
    what = f"a list of {length} numbers" if length else "a non-empty list of numbers"

    def check(value: Any) -> tuple[float, ...]:
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, list | tuple):
            raise _Bad(f"must be {what}, got {type(value).__name__} {value!r}")
        if (length and len(value) != length) or not value:
            raise _Bad(f"must be {what}, got {len(value)} elements")
        out = []
        for i, item in enumerate(value):
            try:
                out.append(element(item))
            except _Bad as e:
                raise _Bad(f"element {i} {e}") from None
        if increasing and any(b <= a for a, b in zip(out, out[1:], strict=False)):
            raise _Bad(f"must be increasing, got {out}")
        return tuple(out)

    return check


_point = _numbers(3)


def _choice(*options: str) -> Check:
    """One of a few strings."""

    def check(value: Any) -> str:
        if not isinstance(value, str) or value not in options:
            expected = ", ".join(repr(o) for o in options)
            raise _Bad(f"must be one of {expected}, got {value!r}")
        return value

    return check


def _file(value: Any) -> Path:
    """An existing file, stored as an absolute path."""
    if not isinstance(value, str | os.PathLike):
        raise _Bad(f"must be a path string, got {type(value).__name__} {value!r}")
    path = Path(value).expanduser().resolve()
    if not path.is_file():
        raise _Bad(f"file not found: {path}")
    return path


def _rigid(value: Any) -> Matrix4:
    """A 4×4 rigid transform: orthonormal rotation with det +1, last row 0 0 0 1."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    shape_ok = isinstance(value, list | tuple) and len(value) == 4
    if not shape_ok or not all(isinstance(r, list | tuple) and len(r) == 4 for r in value):
        raise _Bad(f"must be a 4x4 matrix (a list of 4 lists of 4 numbers), got {value!r}")
    rows = []
    for i, row in enumerate(value):
        try:
            rows.append(tuple(_as_float(x) for x in row))
        except _Bad as e:
            raise _Bad(f"row {i} {e}") from None
    m = np.array(rows)
    rotation = m[:3, :3]
    if np.abs(m[3] - [0.0, 0.0, 0.0, 1.0]).max() > _RIGID_TOLERANCE:
        raise _Bad(f"must be rigid: last row must be 0 0 0 1, got {list(rows[3])}")
    orthogonality = np.abs(rotation.T @ rotation - np.eye(3)).max()
    det = np.linalg.det(rotation)
    if orthogonality > _RIGID_TOLERANCE or abs(det - 1.0) > _RIGID_TOLERANCE:
        raise _Bad(
            f"must be rigid: rotation must be orthonormal with det +1 within {_RIGID_TOLERANCE:g}"
            f", got max|R^T R - I| = {orthogonality:.3g}, det = {det:.6g}"
        )
    return tuple(rows)


def _key(default: Any, check: Check, *, relative: bool = False) -> Any:
    """A section key: its default (``MISSING``: required) and its check. ``relative``: a path that
    :meth:`Scene.from_dict` resolves against the scene file's directory."""
    return field(default=default, metadata={"check": check, "relative": relative})


def _plain(value: Any) -> Any:
    """A stored value as TOML-friendly data (tuples → lists, paths → strings)."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


class _Spec:
    """Shared behaviour of the section dataclasses: per-key checks, then the section's own rules."""

    _section: ClassVar[str]

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if value is None:
                continue
            try:
                value = f.metadata["check"](value)
            except _Bad as e:
                raise self._error(f.name, str(e)) from None
            object.__setattr__(self, f.name, value)
        self._check()

    def _check(self) -> None:
        """Rules across keys of one section; override per section."""

    def _error(self, key: str, message: str) -> SceneError:
        return SceneError(f"[{self._section}] {key}: {message}")

    def _default(self, key: str, value: Any) -> None:
        """Fill a key whose default depends on other keys."""
        if getattr(self, key) is None:
            object.__setattr__(self, key, value)

    def to_dict(self) -> dict[str, Any]:
        """The section as TOML-friendly data; keys holding ``None`` are left out."""
        pairs = ((f.name, getattr(self, f.name)) for f in fields(self))  # type: ignore[arg-type]
        return {name: _plain(value) for name, value in pairs if value is not None}

    @classmethod
    def _from_table(cls, table: Any, base_dir: Path) -> Any:
        if not isinstance(table, Mapping):
            raise SceneError(f"[{cls._section}]: must be a table, got {type(table).__name__}")
        known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
        for key in table:
            if key not in known:
                close = difflib.get_close_matches(str(key), known, n=1)
                hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(known)}"
                raise SceneError(f"[{cls._section}] {key}: unknown key ({hint})")
        values = {k: v for k, v in table.items() if v is not None}
        for name, f in known.items():
            if f.default is MISSING and name not in values:
                raise SceneError(f"[{cls._section}] {name}: is required")
            if f.metadata["relative"] and isinstance(values.get(name), str | os.PathLike):
                values[name] = base_dir / Path(values[name]).expanduser()
        return cls(**values)


# --- sections -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PhantomSpec(_Spec):
    """[phantom]: the tissue block the controller's model is reconstructed from (lengths in m).

    ``kind = "groove"``: the §7 V-groove block (needs ``angle_deg``; ``size`` and ``depth`` default
    to the §7 block and are ``None`` for a file). ``kind = "file"``: a mesh file (meshio: .vtu,
    .msh, .vtk) at ``path``, resolved relative to the scene file's directory and stored absolute.
    """

    _section: ClassVar[str] = "phantom"

    kind: str = _key(MISSING, _choice("groove", "file"))
    """``"groove"`` or ``"file"`` (required)."""
    angle_deg: float | None = _key(None, _number("(0, 180)"))
    """Groove opening angle (degrees), required for a groove."""
    size: Point | None = _key(None, _numbers(3, "> 0"))
    """Groove block extent x, y, z (m); default (0.08, 0.05, 0.03)."""
    depth: float | None = _key(None, _number("> 0"))
    """Groove depth below the block top (m), < size z; default 0.015."""
    path: Path | None = _key(None, _file, relative=True)
    """Mesh file, required for a file phantom."""
    fixed: str = _key("bottom", _choice("bottom"))
    """Which vertices are fixed: the ones on the table (z = 0)."""
    cell: float = _key(0.005, _number("> 0"))
    """Reconstruction grid cell away from the target (m)."""
    fine_cell: float = _key(0.0015, _number("> 0"))
    """Refined cell across the target (m), <= cell."""
    fine_width: float = _key(0.010, _number("> 0"))
    """Width of the refined band across the target (m), on each side of its line."""
    layer_cell: float = _key(0.0075, _number("> 0"))
    """Vertical spacing of the reconstructed model's cell layers (m): median height / this."""

    def _check(self) -> None:
        if self.kind == "groove":
            if self.path is not None:
                raise self._error("path", "only allowed with kind = 'file'")
            if self.angle_deg is None:
                raise self._error("angle_deg", "is required with kind = 'groove'")
            self._default("size", _GROOVE_SIZE)
            self._default("depth", _GROOVE_DEPTH)
            height, depth = self.size[2], self.depth  # type: ignore[index]
            if depth >= height:  # type: ignore[operator]
                raise self._error("depth", f"must be < size z ({height!r}), got {depth!r}")
        else:
            for key in ("angle_deg", "size", "depth"):
                if getattr(self, key) is not None:
                    raise self._error(key, "only allowed with kind = 'groove'")
            if self.path is None:
                raise self._error("path", "is required with kind = 'file'")
        if self.fine_cell > self.cell:
            raise self._error(
                "fine_cell", f"must be <= cell ({self.cell!r}), got {self.fine_cell!r}"
            )


@dataclass(frozen=True)
class WorldSpec(_Spec):
    """[world]: the simulated truth tissue, tool and timing (m, s; ``_deg`` keys in degrees)."""

    _section: ClassVar[str] = "world"

    cell: float = _key(0.0035, _number("> 0"))
    """Truth mesh cell (m)."""
    modulus_ratio_perturbation: float = _key(0.3, _number("[0, 1)"))
    """The truth's E_d/E_s ratio is multiplied by a factor drawn in [1 - a, 1 + a]."""
    stiffness_perturbation: float = _key(0.3, _number("[0, 1)"))
    """Amplitude (relative) of the smooth spatial stiffness field."""
    stiffness_wavelength: float = _key(0.04, _number("> 0"))
    """Wavelength of the stiffness field (m)."""
    mu: float = _key(0.8, _number(">= 0"))
    """Coulomb friction coefficient of the tool contact."""
    noise_sigma: float = _key(2.0, _number(">= 0"))
    """Image noise standard deviation (grey levels)."""
    camera_jitter: float = _key(0.0005, _number(">= 0"))
    """Per-trial camera position jitter amplitude (m)."""
    camera_jitter_deg: float = _key(0.5, _number(">= 0"))
    """Per-trial camera rotation jitter amplitude (degrees)."""
    tool_radius: float = _key(0.004, _number("> 0"))
    """Tool tip radius (m)."""
    tool_start: Point = _key((0.04, 0.0, 0.07), _point)
    """Initial tool tip (world m)."""
    frame_period: float = _key(0.1, _number("> 0"))
    """Virtual time between rendered frames (s)."""


@dataclass(frozen=True)
class MaterialSpec(_Spec):
    """[material]: the controller model's constraint moduli (Pa), not both zero."""

    _section: ClassVar[str] = "material"

    distance_modulus: float = _key(5000.0, _number(">= 0"))
    """Distance-constraint modulus E_d (Pa)."""
    shape_modulus: float = _key(5000.0, _number(">= 0"))
    """Shape-matching modulus E_s (Pa)."""
    volume_modulus: float = _key(0.0, _number(">= 0"))
    """Volume-constraint modulus E_v (Pa): resistance to volume change and inversion; 0 leaves
    the volume terms out (the paper's model)."""

    def _check(self) -> None:
        if self.distance_modulus == 0.0 and self.shape_modulus == 0.0:
            raise self._error("shape_modulus", "distance_modulus and shape_modulus are both 0")


@dataclass(frozen=True)
class CameraSpec(_Spec):
    """[camera]: the stereo endoscope (pixels for intrinsics, m for lengths, degrees for tilt).

    Placed either by ``look_at`` / ``distance`` / ``tilt_deg`` (``look_at`` ``None``: the midpoint
    of the dissection segment, see :attr:`Scene.look_at`; ``distance`` and ``tilt_deg`` default to
    0.10 m and 10°) or by ``pose`` (then those three are ``None``), never both.
    """

    _section: ClassVar[str] = "camera"

    width: int = _key(640, _integer())
    """Image width per eye (px)."""
    height: int = _key(480, _integer())
    """Image height per eye (px)."""
    fx: float = _key(560.0, _number("> 0"))
    """Focal length along x (px)."""
    fy: float = _key(560.0, _number("> 0"))
    """Focal length along y (px)."""
    cx: float | None = _key(None, _number())
    """Principal point x (px); ``None``: (width - 1) / 2."""
    cy: float | None = _key(None, _number())
    """Principal point y (px); ``None``: (height - 1) / 2."""
    baseline: float = _key(0.005, _number("> 0"))
    """Stereo baseline (m)."""
    look_at: Point | None = _key(None, _point)
    """Point the camera looks at (world m); ``None``: the dissection midpoint."""
    distance: float | None = _key(None, _number("> 0"))
    """Distance from ``look_at`` (m); default 0.10."""
    tilt_deg: float | None = _key(None, _number("[0, 80]"))
    """Tilt across the groove (degrees); default 10."""
    pose: Matrix4 | None = _key(None, _rigid)
    """world_from_left, 4×4 rigid (m), instead of the look-at placement."""

    def _check(self) -> None:
        if self.pose is not None:
            given = [k for k in ("look_at", "distance", "tilt_deg") if getattr(self, k) is not None]
            if given:
                raise self._error(
                    "pose", f"cannot be given together with {', '.join(given)} (one placement)"
                )
        else:
            self._default("distance", _CAMERA_DISTANCE)
            self._default("tilt_deg", _CAMERA_TILT_DEG)

    @property
    def K(self) -> np.ndarray:
        """3×3 intrinsics (px)."""
        cx = (self.width - 1) / 2 if self.cx is None else self.cx
        cy = (self.height - 1) / 2 if self.cy is None else self.cy
        return np.array([[self.fx, 0.0, cx], [0.0, self.fy, cy], [0.0, 0.0, 1.0]])

    @property
    def world_from_left(self) -> np.ndarray | None:
        """``pose`` as a 4×4 array (m), or ``None`` for the look-at placement."""
        return None if self.pose is None else np.array(self.pose)


@dataclass(frozen=True)
class DissectionSpec(_Spec):
    """[dissection]: the requested dissection segment (world m); required."""

    _section: ClassVar[str] = "dissection"

    q1: Point = _key(MISSING, _point)
    """First end point (world m)."""
    q2: Point = _key(MISSING, _point)
    """Second end point (world m), distinct from q1."""
    marker_half_width: float = _key(0.003, _number("> 0"))
    """Half-width of the painted marker band around the segment (m)."""

    def _check(self) -> None:
        if self.q1 == self.q2:
            raise self._error("q2", f"must be distinct from q1, got {list(self.q2)}")


@dataclass(frozen=True)
class MethodSpec(_Spec):
    """[method]: which controller runs the trial."""

    _section: ClassVar[str] = "method"

    name: str = _key("medic", _choice("medic", "no-aps", "hinge", "medic-regrasp"))
    """``"medic"`` (the full method), ``"no-aps"`` (fixed grasp point), ``"hinge"`` (open loop)
    or ``"medic-regrasp"`` (the full method re-running APS after a stall)."""
    fixed_point: Point | None = _key(None, _point)
    """Grasp point for ``"no-aps"`` (world m); ``None``: the loop's documented default."""

    def _check(self) -> None:
        if self.fixed_point is not None and self.name != "no-aps":
            raise self._error(
                "fixed_point", f"only allowed with name = 'no-aps', not {self.name!r}"
            )


@dataclass(frozen=True)
class ParamsSpec(_Spec):
    """[params]: controller parameters (m for lengths, degrees for ``_deg`` keys)."""

    _section: ClassVar[str] = "params"

    radii: tuple[float, ...] = _key((0.003, 0.006, 0.009), _numbers(None, "> 0", increasing=True))
    """Exposure ring radii around the target (m), increasing."""
    ks: tuple[float, ...] = _key((0.0, 0.25, 0.5, 0.75, 1.0), _numbers(None, "[0, 1]"))
    """Feature-point positions along the segment (fractions of its length, paper κ)."""
    wedge_increase_deg: float = _key(45.0, _number(">= 0"))
    """Requested wedge-angle increase (degrees)."""
    wedge_max_deg: float = _key(170.0, _number("(0, 180]"))
    """Wedge-angle cap (degrees)."""
    stretch_gamma: float = _key(1.5, _number("> 0"))
    """Stretch enforcement multiplier γ of the initial feature distances."""
    alpha: float = _key(0.1, _number(">= 0"))
    """APS weighting parameter: the shear term's weight in the APS score."""
    l_min: float | None = _key(None, _number(">= 0"))
    """APS: minimum distance of a candidate control position from the target (m); ``None``:
    the outermost of ``radii``, so the tool never presses on the ring the objective measures."""
    kp: float = _key(0.5, _number("> 0"))
    """Proportional gain of the servo law."""
    kd: float = _key(0.05, _number(">= 0"))
    """Derivative gain of the servo law."""
    weights: tuple[float, float, float] = _key((1.0, 0.5, 0.5), _numbers(3, ">= 0"))
    """Wedge, shear and stretch group weights, not all 0."""
    damping: float = _key(0.05, _number(">= 0"))
    """Damped-least-squares factor."""
    max_step: float = _key(0.0008, _number("> 0"))
    """Per-step tool displacement limit (m)."""
    steps: int = _key(40, _integer())
    """Number of control steps."""
    registration_weight: float = _key(1.0, _number(">= 0"))
    """Weight of the Chamfer registration term."""
    press_depth: float = _key(0.001, _number(">= 0"))
    """Press past the modelled surface at contact (m)."""
    approach_standoff: float = _key(0.01, _number("> 0"))
    """Stand-off before the normal approach (m); also the clearance APS requires along a
    candidate's normal."""
    friction_cone: float = _key(0.5, _number("> 0"))
    """Largest tangential/normal ratio of the tool's displacement since contact (the loop
    presses deeper to stay within it); a large value leaves the paper's rigid coupling."""
    contact_radius: float | None = _key(None, _number("> 0"))
    """Radius of the coupled patch (m); ``None``: the touched face alone."""

    def _check(self) -> None:
        if not any(self.weights):
            raise self._error("weights", "must not all be 0")


def _targets(value: Any) -> tuple[tuple[Point, Point], ...]:
    """A list of targets, each a table {q1, q2} (``[[session.targets]]``) or a pair [q1, q2]."""
    if not isinstance(value, list | tuple):
        raise _Bad(f"must be a list of targets (tables with q1 and q2), got {value!r}")
    out = []
    for i, target in enumerate(value):
        if isinstance(target, Mapping):
            if set(target) != {"q1", "q2"}:
                raise _Bad(f"target {i} must have exactly the keys q1 and q2, got {sorted(target)}")
            pair = (target["q1"], target["q2"])
        elif isinstance(target, list | tuple) and len(target) == 2:
            pair = tuple(target)
        else:
            raise _Bad(f"target {i} must be a table with q1 and q2, got {target!r}")
        try:
            q1, q2 = _point(pair[0]), _point(pair[1])
        except _Bad as e:
            raise _Bad(f"target {i}: {e}") from None
        if q1 == q2:
            raise _Bad(f"target {i}: q1 and q2 must differ")
        out.append((q1, q2))
    return tuple(out)


@dataclass(frozen=True)
class SessionSpec(_Spec):
    """[session]: consecutive requests on one tissue (``medic session``, the paper's Fig. 5):
    the targets in order (world m), and the simulated operator's cut after each request."""

    _section: ClassVar[str] = "session"

    targets: tuple[tuple[Point, Point], ...] = _key((), _targets)
    """The requests' targets (q1, q2), written as ``[[session.targets]]`` tables; default: the
    [dissection] target in three consecutive thirds."""
    cut_depth: float = _key(0.003, _number("> 0"))
    """How deep below the target the cut reaches (m)."""
    cut_width: float = _key(0.002, _number("> 0"))
    """Width of the cut across the target (m)."""

    def to_dict(self) -> dict[str, Any]:
        data = super().to_dict()
        data["targets"] = [{"q1": list(q1), "q2": list(q2)} for q1, q2 in self.targets]
        return data


_SECTIONS: dict[str, type[_Spec]] = {
    "phantom": PhantomSpec,
    "world": WorldSpec,
    "material": MaterialSpec,
    "camera": CameraSpec,
    "dissection": DissectionSpec,
    "method": MethodSpec,
    "params": ParamsSpec,
    "session": SessionSpec,
}
_REQUIRED_SECTIONS = ("phantom", "dissection")


# --- the scene ------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Scene:
    """One trial's set-up, one validated section per field. ``source`` (the file or ``"<dict>"``)
    and ``base_dir`` (for relative paths in overrides) do not take part in equality."""

    phantom: PhantomSpec
    world: WorldSpec = field(default_factory=WorldSpec)
    material: MaterialSpec = field(default_factory=MaterialSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    dissection: DissectionSpec
    method: MethodSpec = field(default_factory=MethodSpec)
    params: ParamsSpec = field(default_factory=ParamsSpec)
    session: SessionSpec = field(default_factory=SessionSpec)
    source: str = field(default="<dict>", compare=False, repr=False)
    base_dir: Path | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.session.targets:
            q1, q2 = np.array(self.dissection.q1), np.array(self.dissection.q2)
            ends = [tuple(float(v) for v in q1 + (q2 - q1) * k / 3) for k in range(4)]
            thirds = tuple(zip(ends[:-1], ends[1:], strict=True))
            object.__setattr__(self, "session", replace(self.session, targets=thirds))

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        *,
        source: str = "<dict>",
        base_dir: str | os.PathLike | None = None,
    ) -> Scene:
        """Validate a mapping of sections (as read from TOML). Relative paths resolve against
        ``base_dir`` (default: the current directory). Raises :class:`medic.SceneError`."""
        base = Path.cwd() if base_dir is None else Path(base_dir)
        try:
            if not isinstance(data, Mapping):
                raise SceneError(f"must be a mapping of sections, got {type(data).__name__}")
            for name in data:
                if name not in _SECTIONS:
                    close = difflib.get_close_matches(str(name), _SECTIONS, n=1)
                    hint = (
                        f"did you mean {close[0]!r}?" if close else f"known: {', '.join(_SECTIONS)}"
                    )
                    raise SceneError(f"[{name}]: unknown section ({hint})")
            for name in _REQUIRED_SECTIONS:
                if data.get(name) is None:
                    raise SceneError(f"[{name}]: section is required")
            sections = {
                name: spec._from_table(data[name], base)
                for name, spec in _SECTIONS.items()
                if data.get(name) is not None
            }
        except SceneError as e:
            raise SceneError(f"{source}: {e}") from None
        return cls(**sections, source=source, base_dir=base)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Every section as TOML-friendly data (``None`` keys left out);
        ``Scene.from_dict(s.to_dict()) == s``."""
        return {name: getattr(self, name).to_dict() for name in _SECTIONS}

    def with_overrides(self, overrides: Mapping[str, Any]) -> Scene:
        """A new validated scene with values replaced by dotted key, e.g.
        ``{"params.alpha": 0.2, "world.mu": 0.5}``; ``None`` removes a key (it takes its default).
        An unknown key or a bad value raises :class:`medic.SceneError`."""
        data = self.to_dict()
        for dotted, value in overrides.items():
            section, _, key = dotted.partition(".")
            if not key:
                raise SceneError(f"{self.source}: override {dotted!r}: expected 'section.key'")
            data.setdefault(section, {})[key] = value
        return Scene.from_dict(data, source=f"{self.source} (overrides)", base_dir=self.base_dir)

    @property
    def look_at(self) -> np.ndarray | None:
        """The camera's look-at point (3,) world m: [camera] look_at, or the midpoint of
        [dissection] q1 and q2; ``None`` when [camera] pose places the camera."""
        if self.camera.pose is not None:
            return None
        if self.camera.look_at is not None:
            return np.array(self.camera.look_at)
        return (np.array(self.dissection.q1) + np.array(self.dissection.q2)) / 2


def load_scene(path: str | os.PathLike) -> Scene:
    """Read and validate a TOML scene file (Python ≥ 3.11 for :mod:`tomllib`). Relative paths in
    it resolve against its directory. A missing file raises :class:`FileNotFoundError`; invalid
    TOML or content raises :class:`medic.SceneError` naming the file."""
    import tomllib

    source = os.fspath(path)
    with open(source, "rb") as f:
        try:
            data = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise SceneError(f"{source}: invalid TOML: {e}") from None
    return Scene.from_dict(data, source=source, base_dir=Path(source).parent)
