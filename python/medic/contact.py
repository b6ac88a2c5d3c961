"""Unilateral contact with Coulomb friction between the simulated tool tip and the truth tissue
(DESIGN.md §5, simulated world only; the controller's model keeps the paper's rigid coupling).

The model, as :class:`ContactModel` runs it (lengths m, forces N, time s):

* **Touch.** While free, every tip position the arm reaches (each servo tick) is tested: the
  segment from the previous tip position to the new one against the surface triangles at the
  current truth state (axis-aligned box reject, then vectorised Möller–Trumbore), counting only
  crossings *into* the tissue (against the outward normal). The first crossing couples that face
  (``Simulator.couple(face, x=x)``, so p0 is its centroid) and remembers the crossing point c;
  from then on the coupled vertices follow the tip: p = p0 + (tip − c). Event ``"contact"``.
* **Loads.** After each frame's solve, f = Σ ``Simulator.gradient(x, p)`` over the coupled
  vertices is the force the tool applies to the tissue; with n the contact face's outward unit
  normal at the current state, the normal load is N = −f·n and the tangential load
  T = |f − (f·n) n|.
* **Release.** N < 0 (the tool pulls): uncouple and re-solve free. Event ``"release"``.
* **Slip.** T > μ·N: uncouple and re-solve free; then, if the tip lies inside the tissue, re-couple
  at the first face crossed by the segment from tip + n·d to the tip (d = ``probe_depth``, 5 mm;
  failing that, the entering crossing nearest the tip on the segment from tip + n·1 m), with
  p0 and c reset at the relaxed state, and solve again. Event ``"slip"`` (N, T, and
  ``new_face`` / ``new_point``, None when the tip came free). At most one release or slip per
  frame; a tip left inside the tissue without a face stays free until it leaves and re-enters.

Events are plain dicts (JSON-serialisable: str, int, float, lists) with ``kind``, ``t`` (s, the
world's virtual clock), ``frame`` (the index of the frame that first shows the event), ``face``
(index into ``mesh.surface_faces``) and ``point`` (3 floats, m: the crossing for "contact",
the tip for "release" and "slip"); "release" and "slip" add ``normal_load``,
``tangential_load`` (N) and ``force`` (3 floats, N).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from medic._core import ParameterError, Simulator, SolverError, SolverParams, TetMesh

__all__ = ["ContactModel", "SurfaceIndex", "point_in_mesh", "pressed_face"]

_EPS = 1e-14
ACCEPTED_RESIDUAL = 1e-4
"""The largest truth-solve residual accepted (dimensionless: 1e-4 of the characteristic edge
force leaves displacements of about 1e-4 cell, well under a pixel of the endoscope)."""
XPBD_ITERATIONS = 2000
"""The cap of the XPBD solve that continues a truth solve Newton left above
ACCEPTED_RESIDUAL."""


class SurfaceIndex:
    """The surface triangles of ``mesh`` at state ``x`` (N, 3) m, for segment queries."""

    def __init__(self, mesh: TetMesh, x: ArrayLike) -> None:
        self.faces = mesh.surface_faces
        positions = np.asarray(x, dtype=np.float64)
        self.triangles = positions[self.faces]
        """(F, 3, 3) corner positions (m)."""
        self.lo = self.triangles.min(axis=1)
        self.hi = self.triangles.max(axis=1)
        cross = np.cross(
            self.triangles[:, 1] - self.triangles[:, 0], self.triangles[:, 2] - self.triangles[:, 0]
        )
        self.normals = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), _EPS)
        """(F, 3) outward unit normals."""

    def segment_hits(
        self, a: ArrayLike, b: ArrayLike, *, entering: bool = True
    ) -> list[tuple[float, int, np.ndarray]]:
        """Crossings of the segment a → b (3,) m with the surface, as (t ∈ [0, 1], face, point)
        sorted by t then face; ``entering`` keeps only crossings against the outward normal."""
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        pad = 1e-12
        candidates = np.flatnonzero(np.all((self.hi >= lo - pad) & (self.lo <= hi + pad), axis=1))
        if candidates.size == 0:
            return []
        tri = self.triangles[candidates]
        d = b - a
        e1 = tri[:, 1] - tri[:, 0]
        e2 = tri[:, 2] - tri[:, 0]
        pvec = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pvec)  # = −d·(e1 × e2): > 0 when entering
        scale = np.linalg.norm(d) * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
        ok = det > 1e-12 * scale if entering else np.abs(det) > 1e-12 * scale
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tvec = a - tri[:, 0]
        u = np.einsum("ij,ij->i", tvec, pvec) * inv
        qvec = np.cross(tvec, e1)
        v = (qvec @ d) * inv
        t = np.einsum("ij,ij->i", e2, qvec) * inv
        hit = ok & (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0) & (t >= 0.0) & (t <= 1.0)
        order = sorted(zip(t[hit].tolist(), candidates[hit].tolist(), strict=True))
        return [(ti, fi, a + ti * d) for ti, fi in order]


def point_in_mesh(
    mesh: TetMesh, x: ArrayLike, point: ArrayLike, *, tolerance: float = 1e-12
) -> bool:
    """True when ``point`` (3,) m lies in a tet of ``mesh`` at state ``x`` (N, 3) m."""
    positions = np.asarray(x, dtype=np.float64)
    p = np.asarray(point, dtype=np.float64)
    corners = positions[mesh.tets]  # (T, 4, 3)
    inside_box = np.all(
        (corners.min(axis=1) <= p + tolerance) & (corners.max(axis=1) >= p - tolerance), axis=1
    )
    candidates = corners[inside_box]
    if candidates.shape[0] == 0:
        return False
    m = np.transpose(candidates[:, 1:] - candidates[:, :1], (0, 2, 1))  # columns b−a, c−a, d−a
    rhs = (p - candidates[:, 0])[:, :, None]
    good = np.abs(np.linalg.det(m)) > _EPS**2
    if not good.any():
        return False
    lam = np.linalg.solve(m[good], rhs[good])[:, :, 0]
    return bool(np.any(np.all(lam >= -1e-9, axis=1) & (lam.sum(axis=1) <= 1.0 + 1e-9)))


def pressed_face(
    mesh: TetMesh, x: ArrayLike, tip: ArrayLike, n: ArrayLike, *, probe_depth: float
) -> tuple[int, np.ndarray] | None:
    """The face a tool tip (3,) m inside the tissue at state ``x`` presses, and the point where
    it does: the first face crossed by the segment from tip + n·``probe_depth`` to the tip (n
    the contact's outward unit normal; failing that, the entering crossing nearest the tip on
    the segment from tip + n·1 m). None when the tip is not inside the tissue."""
    tip = np.asarray(tip, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    if not point_in_mesh(mesh, x, tip):
        return None
    surface = SurfaceIndex(mesh, x)
    hits = surface.segment_hits(tip + probe_depth * n, tip)
    if hits:
        _, face, point = hits[0]
        return face, point
    far = surface.segment_hits(tip + n, tip)  # deeper than the probe
    if not far:
        return None
    _, face, point = far[-1]
    return face, point


class ContactModel:
    """The tool–tissue contact of the simulated world (module docstring: the model).

    Args:
        sim: the truth tissue's simulator (its coupling is driven by this object).
        x: the current truth state (N, 3) m.
        mu: Coulomb friction coefficient ≥ 0.
        probe_depth: d (m) of the slip re-coupling probe.
    """

    def __init__(
        self, sim: Simulator, x: ArrayLike, *, mu: float, probe_depth: float = 0.005
    ) -> None:
        mu = float(mu)
        if not (np.isfinite(mu) and mu >= 0.0):
            raise ParameterError(f"mu must be a finite number ≥ 0, got {mu}")
        probe_depth = float(probe_depth)
        if not (np.isfinite(probe_depth) and probe_depth > 0.0):
            raise ParameterError(f"probe_depth must be positive (m), got {probe_depth}")
        self.sim = sim
        self.mesh = sim.mesh
        self.mu = mu
        self.probe_depth = probe_depth
        self.events: list[dict[str, Any]] = []
        self.face: int | None = None
        """The coupled surface face, or None when free."""
        self.point: np.ndarray | None = None
        """Where the tip crossed the surface when the current contact began (3,) m."""
        self.reaction = np.zeros(3)
        """Force the tool applies to the tissue at the last frame (3,) N (0 when free)."""
        self.normal_load = 0.0
        self.tangential_load = 0.0
        self.update(x)

    @property
    def in_contact(self) -> bool:
        """True while a face is coupled to the tool."""
        return self.face is not None

    def update(self, x: ArrayLike) -> None:
        """Takes ``x`` (N, 3) m as the current truth state (the surface the probes test)."""
        self.x = np.array(x, dtype=np.float64)
        self.surface = SurfaceIndex(self.mesh, self.x)

    def target(self, tip: ArrayLike) -> np.ndarray:
        """The end-effector position p (3,) m that drives the coupled set for ``tip``."""
        tip = np.asarray(tip, dtype=np.float64)
        if self.face is None or self.point is None:
            return tip.copy()
        p0 = self.sim.p0
        assert p0 is not None
        return p0 + (tip - self.point)

    def probe(self, previous: ArrayLike, tip: ArrayLike, *, t: float, frame: int) -> bool:
        """Tests the tip's move ``previous`` → ``tip`` (3,) m; couples the face it enters (if
        free). Returns True when a contact began."""
        if self.face is not None:
            return False
        hits = self.surface.segment_hits(previous, tip)
        if not hits:
            return False
        _, face, point = hits[0]
        self._couple(face, point)
        self._event("contact", t, frame, face=face, point=point)
        return True

    def solve(self, tip: ArrayLike, *, t: float, frame: int) -> np.ndarray:
        """One frame: solves the truth state for ``tip`` (3,) m warm-started from the current
        one, then applies release and slip; returns (and keeps) the new state (N, 3) m."""
        tip = np.asarray(tip, dtype=np.float64)
        x = self._solve(self.x, self.target(tip))
        if self.face is None:
            self._loads(x, tip)
            self.update(x)
            return x
        face, point = self.face, self.point
        assert point is not None
        n = self._normal(x, face)
        f, normal, tangential = self._loads(x, tip, n)
        loads = {"normal_load": normal, "tangential_load": tangential, "force": f}
        if normal < 0.0:
            x = self._release(x, tip)
            self._event("release", t, frame, face=face, point=tip, **loads)
        elif tangential > self.mu * normal:
            x = self._release(x, tip)
            self.update(x)
            new_face = self._recouple(tip, n)
            if new_face is not None:
                x = self._solve(x, self.target(tip))
                self._loads(x, tip)
            self._event(
                "slip",
                t,
                frame,
                face=face,
                point=tip,
                new_face=new_face,
                new_point=self.point,
                **loads,
            )
        self.update(x)
        return x

    # -- internals ---------------------------------------------------------------------------

    def _solve(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The truth state for end-effector position ``p`` from ``x``: the simulator's solve,
        accepted short of its tolerance down to ACCEPTED_RESIDUAL (Newton can stall near
        1e-5 at a hard press, e.g. P1 no-aps seed 7). Above it XPBD continues from Newton's
        state, a descent method on the same energy that converges where Newton's trust region
        creeps (P1 no-aps seed 8 once: residual 1.7e-3 after 200 Newton iterations; XPBD
        reached 1e-4 in 33 iterations and 5e-11 in 638). Still above it: a SolverError."""
        x = self.sim.solve(x, p)
        report = self.sim.last_report
        if not report.converged and report.residual > ACCEPTED_RESIDUAL:
            newton = self.sim.params
            self.sim.params = SolverParams(
                method="xpbd", max_iterations=XPBD_ITERATIONS, tolerance=newton.tolerance
            )
            try:
                x = self.sim.solve(x, p)
            finally:
                self.sim.params = newton
            report = self.sim.last_report
        if not report.converged and report.residual > ACCEPTED_RESIDUAL:
            raise SolverError(
                f"the truth solve did not converge: residual {report.residual:.3e} > "
                f"{ACCEPTED_RESIDUAL:.0e} after {report.iterations} iterations"
            )
        return x

    def _couple(self, face: int, point: np.ndarray) -> None:
        self.sim.couple(int(face), x=self.x)
        self.face = int(face)
        self.point = np.array(point, dtype=np.float64)

    def _release(self, x: np.ndarray, tip: np.ndarray) -> np.ndarray:
        self.sim.uncouple()
        self.face = None
        self.point = None
        x = self._solve(x, tip)
        self._loads(x, tip)
        return x

    def _recouple(self, tip: np.ndarray, n: np.ndarray) -> int | None:
        pressed = pressed_face(self.mesh, self.x, tip, n, probe_depth=self.probe_depth)
        if pressed is None:
            return None
        self._couple(*pressed)
        return self.face

    def _normal(self, x: np.ndarray, face: int) -> np.ndarray:
        a, b, c = x[self.mesh.surface_faces[face]]
        cross = np.cross(b - a, c - a)
        return cross / np.linalg.norm(cross)

    def _loads(
        self, x: np.ndarray, tip: np.ndarray, n: np.ndarray | None = None
    ) -> tuple[list[float], float, float]:
        if self.face is None:
            self.reaction = np.zeros(3)
            self.normal_load = self.tangential_load = 0.0
            return [0.0, 0.0, 0.0], 0.0, 0.0
        if n is None:
            n = self._normal(x, self.face)
        gradient = self.sim.gradient(x, self.target(tip))
        f = gradient[self.sim.coupled_vertices].sum(axis=0)
        fn = float(f @ n)
        self.reaction = f
        self.normal_load = -fn
        self.tangential_load = float(np.linalg.norm(f - fn * n))
        return f.tolist(), self.normal_load, self.tangential_load

    def _event(self, kind: str, t: float, frame: int, **fields: Any) -> None:
        event: dict[str, Any] = {"kind": kind, "t": float(t), "frame": int(frame)}
        for key, value in fields.items():
            if isinstance(value, np.ndarray):
                value = [float(v) for v in value]
            elif isinstance(value, (float, np.floating)):
                value = float(value)
            elif isinstance(value, (int, np.integer)):
                value = int(value)
            event[key] = value
        self.events.append(event)
