"""Timing peer for medic's quasi-static XPBD forward solve: NVIDIA Newton's ``SolverXPBD``
(warp, device ``"cpu"``) on the same tet mesh, with the same constraint count and iteration count.

It is a *timing* peer only: Newton's XPBD is a dynamic, float32 solver with its own tetrahedral
constraint, so its iterates are not compared with ours — only the wall time of one iteration.

What one iteration is on each side (DESIGN.md §3, ``dynamics/xpbd.rs``):

* medic: update every tet's rotation R_t = polar(A_t), evaluate the residual, then one
  Gauss–Seidel pass over the graph colours, each free vertex moved by a block step that sums its
  edge-distance and tet shape-matching constraint forces (float64, rayon on all cores).
* Newton: zero the particle deltas, one XPBD projection per spring (``solve_springs``), one
  two-term (deviatoric + volume) XPBD projection per tet (``solve_tetrahedra``), then
  ``apply_particle_deltas`` — Jacobi with atomic accumulation, no colouring (float32; warp runs a
  CPU kernel launch as a serial loop on one thread).

The model built here has one spring per mesh edge (rest length |X_i − X_j|, stiffness as our
k_e), one tet element per tet (re-ordered to positive volume where needed), zero mass (so zero
inverse mass) on the fixed vertices, zero gravity, no contacts (particle radius 0 disables the
particle hash grid and particle–particle contacts; no shapes, no ground) and one substep per
step. Each step runs ``iterations`` XPBD iterations from a slightly squashed state; its dt is
small enough for Newton's Jacobi iteration to stay stable (see ``DT_FACTOR``).

Requires the ``bench`` extra (``pip install "medic[bench]"``: ``newton`` with ``warp-lang``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

__all__ = ["PeerTiming", "newton_xpbd_iteration_ms"]

DENSITY = 1000.0
"""Tissue density (kg/m³) for Newton's particle masses (lumped: a quarter of each tet's mass)."""

MODULUS = 5000.0
"""Elastic modulus (Pa) for the spring stiffnesses and the tet Lamé parameters: medic's default
``Material`` (distance and shape moduli both 5 kPa). The values do not change the work done."""

DT_FACTOR = 0.1
"""Newton's step size is dt = DT_FACTOR · (shortest rest edge) · sqrt(DENSITY / MODULUS)
(≈ 0.1–0.2 ms on the 4–5 mm meshes). Newton's Jacobi XPBD diverges in the stiff regime
(k dt² ≫ m, which a quasi-static solve is): with dt from the *median* edge and factor 0.15 the
3 mm groove phantom blows up within 200 iterations, the 4 mm box at 0.7 ms within 20. The work
per iteration does not depend on dt; the final iterate is checked and reported in the note."""

SQUASH = 0.98
"""Initial state: the free vertices' heights scaled by this factor about the lowest z, so every
iteration projects violated constraints (the state is reset before each timed step)."""

NOTE = (
    "Newton {newton} 'newton.solvers.SolverXPBD' (warp {warp}) on device 'cpu', one substep per "
    "step. "
    "Equalised: the same tet mesh, one spring per mesh edge (rest length |X_i - X_j|, stiffness "
    "as medic's k_e) and one Newton tet element per tet (as many constraints as medic's distance "
    "+ shape-matching families), the same fixed vertices (zero mass, so zero inverse mass), the "
    "same iteration count per step; zero gravity, no contacts, no particle grid. "
    "Newton's step is dt = {dt:.3g} s (chosen in its stable, inertia-dominated regime: its "
    "Jacobi XPBD diverges at quasi-static stiffness); its final iterate was {state}. "
    "Differs: Newton's tet constraint is its own (two scalar XPBD constraints per tet, "
    "deviatoric trace(F^T F) - 3 and volume det F - 1, no polar decomposition) where medic "
    "does per-tet shape matching with R = polar(A) (one polar-iteration step per tet per "
    "iteration); Newton projects constraints Jacobi-style with atomic accumulation and no graph "
    "colouring, medic does vertex-block Gauss-Seidel over colours and tracks its residual (the "
    "largest gradient met in the sweep) every iteration; Newton is dynamic (integrates "
    "velocities; inertia plus compliance alpha = 1/(k dt^2)), float32, and warp runs its CPU "
    "kernels on one thread, medic is quasi-static, float64 and multithreaded (rayon). "
    "ms_per_iteration is the median slope of step time between two iteration counts "
    "(N and 2N, run back to back), so per-step work (integration, allocation, Python) is "
    "excluded; the Python launch overhead of Newton's four warp kernel launches per iteration "
    "is included."
)


@dataclass(frozen=True)
class PeerTiming:
    """Wall time of one Newton XPBD iteration on a mesh."""

    ms_per_iteration: float
    """Median wall time of one XPBD iteration (ms)."""
    iterations: int
    """XPBD iterations per timed step (the lower of the two counts timed)."""
    springs: int
    """Distance constraints (Newton springs), one per mesh edge."""
    tets: int
    """Tetrahedral elements, one per mesh tet."""
    note: str
    """What was equalised with medic's XPBD iteration and what differs."""


def _import_newton() -> tuple[ModuleType, ModuleType]:
    """The ``newton`` and ``warp`` modules."""
    try:
        import newton
        import warp as wp
    except ImportError as err:
        raise ImportError(
            'the Newton XPBD timing peer needs NVIDIA Newton and warp: pip install "medic[bench]"'
        ) from err
    if not hasattr(newton, "ModelBuilder") or not hasattr(newton, "solvers"):
        raise ImportError(
            f"'newton' imported from {getattr(newton, '__file__', '?')} is not NVIDIA Newton "
            '(a local module shadowing it?): pip install "medic[bench]"'
        )
    wp.config.quiet = True  # warp's start-up banner would interleave with the bench table
    return newton, wp


def _positive_tets(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """``tets`` with the last two vertices swapped where the signed volume is negative (Newton
    drops elements with non-positive rest volume)."""
    a, b, c, d = (vertices[tets[:, i]] for i in range(4))
    signed = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)
    out = tets.copy()
    flip = signed < 0.0
    out[flip, 2], out[flip, 3] = tets[flip, 3], tets[flip, 2]
    return out


def _tet_volumes(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Unsigned tet volumes (m³)."""
    a, b, c, d = (vertices[tets[:, i]] for i in range(4))
    return np.abs(np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)) / 6.0


def _edge_stiffness(
    vertices: np.ndarray, tets: np.ndarray, edges: np.ndarray, volumes: np.ndarray
) -> np.ndarray:
    """medic's k_e = E_d · (Σ_{t∋e} V_t / 6) / L² (N/m), for each edge."""
    n = len(vertices)
    keys = np.minimum(edges[:, 0], edges[:, 1]) * n + np.maximum(edges[:, 0], edges[:, 1])
    order = np.argsort(keys)
    share = np.zeros(len(edges))
    for a, b in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
        i, j = tets[:, a], tets[:, b]
        tet_keys = np.minimum(i, j) * n + np.maximum(i, j)
        pos = np.searchsorted(keys, tet_keys, sorter=order)
        hit = keys[order[np.minimum(pos, len(keys) - 1)]]
        if np.any(pos >= len(keys)) or np.any(hit != tet_keys):
            raise ValueError("edges must contain every tet edge")
        np.add.at(share, order[pos], volumes / 6.0)
    length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    return MODULUS * share / length**2


def _build(
    newton: ModuleType,
    vertices: np.ndarray,
    tets: np.ndarray,
    edges: np.ndarray,
    fixed: np.ndarray,
) -> Any:
    """Newton ``Model`` of the mesh on device "cpu" (springs, tets, masses; no gravity)."""
    volumes = _tet_volumes(vertices, tets)
    mass = np.zeros(len(vertices))
    np.add.at(mass, tets.reshape(-1), np.repeat(DENSITY * volumes / 4.0, 4))
    mass[fixed] = 0.0
    stiffness = _edge_stiffness(vertices, tets, edges, volumes)

    builder = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    builder.add_particles(
        pos=[tuple(p) for p in vertices.tolist()],
        vel=[(0.0, 0.0, 0.0)] * len(vertices),
        mass=mass.tolist(),
        radius=[0.0] * len(vertices),
    )
    for (i, j), ke in zip(edges.tolist(), stiffness.tolist(), strict=True):
        builder.add_spring(i, j, ke=ke, kd=0.0, control=0.0)
    # Lamé parameters of an isotropic material with Young's modulus MODULUS and ν = 0.25.
    mu = MODULUS / 2.5
    lam = MODULUS * 0.25 / (1.25 * 0.5)
    for i, j, k, m in _positive_tets(vertices, tets).tolist():
        builder.add_tetrahedron(i, j, k, m, k_mu=mu, k_lambda=lam, k_damp=0.0)
    model = builder.finalize(device="cpu")
    if model.spring_count != len(edges) or model.tet_count != len(tets):
        raise RuntimeError(
            f"Newton kept {model.spring_count} springs / {model.tet_count} tets of "
            f"{len(edges)} / {len(tets)}"
        )
    return model


def newton_xpbd_iteration_ms(
    vertices: np.ndarray,
    tets: np.ndarray,
    edges: np.ndarray,
    fixed: np.ndarray,
    *,
    iterations: int = 20,
    repeats: int = 5,
) -> PeerTiming:
    """Median wall time (ms) of one Newton ``SolverXPBD`` iteration on this mesh, on CPU.

    Args:
        vertices: (N, 3) rest positions (m), float64.
        tets: (M, 4) vertex ids; any orientation (negative ones are re-ordered for Newton).
        edges: (E, 2) vertex ids, every tet edge once (one Newton spring each).
        fixed: ids of the fixed vertices (zero inverse mass in Newton).
        iterations: XPBD iterations per step, as medic's solve runs them.
        repeats: timed steps at each of the two iteration counts (``iterations`` and twice it).

    Returns:
        A :class:`PeerTiming`; ``ms_per_iteration`` is the median over repeats of (step time at
        2·``iterations`` − step time at ``iterations``) / ``iterations``, the two steps of a
        repeat run back to back; this excludes per-step work (velocity integration, allocation,
        Python). It falls back to median step time / ``iterations`` if noise makes it
        non-positive.

    The first call in a process compiles (or loads from warp's kernel cache) Newton's kernels
    and builds the model; that is done before timing, in a warm-up step at each count.

    Raises:
        ImportError: Newton or warp is not installed (``pip install "medic[bench]"``).
        ValueError: bad shapes, an empty mesh, ids out of range, or ``edges`` missing a tet
            edge.
    """
    newton, wp = _import_newton()
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    tets = np.ascontiguousarray(tets, dtype=np.int64)
    edges = np.ascontiguousarray(edges, dtype=np.int64)
    fixed = np.unique(np.asarray(fixed, dtype=np.int64))
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices must be (N, 3), got {vertices.shape}")
    if tets.ndim != 2 or tets.shape[1] != 4 or edges.ndim != 2 or edges.shape[1] != 2:
        raise ValueError(f"tets must be (M, 4) and edges (E, 2), got {tets.shape}, {edges.shape}")
    if len(tets) == 0 or len(edges) == 0:
        raise ValueError("the mesh needs at least one tet and its edges")
    n = len(vertices)
    for name, ids in (("tets", tets), ("edges", edges), ("fixed", fixed)):
        if ids.size and (ids.min() < 0 or ids.max() >= n):
            raise ValueError(f"{name} has vertex ids outside [0, {n})")
    if iterations < 1 or repeats < 1:
        raise ValueError(f"iterations and repeats must be positive, got {iterations}, {repeats}")

    model = _build(newton, vertices, tets, edges, fixed)
    solver = newton.solvers.SolverXPBD(model, iterations=iterations)
    state_in, state_out = model.state(), model.state()
    control = model.control()

    start = vertices.copy()
    free = np.setdiff1d(np.arange(n), fixed)
    z0 = vertices[:, 2].min()
    start[free, 2] = z0 + SQUASH * (vertices[free, 2] - z0)
    lengths = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    dt = DT_FACTOR * float(lengths.min()) * np.sqrt(DENSITY / MODULUS)
    start_q = wp.array(start.astype(np.float32), dtype=wp.vec3, device="cpu")
    zero_qd = wp.zeros(n, dtype=wp.vec3, device="cpu")

    def step(count: int) -> float:
        """Wall time (s) of one step with ``count`` iterations, from the squashed state."""
        wp.copy(state_in.particle_q, start_q)
        wp.copy(state_in.particle_qd, zero_qd)
        solver.iterations = count
        wp.synchronize_device("cpu")
        t0 = time.perf_counter()
        solver.step(state_in, state_out, control, None, dt)
        wp.synchronize_device("cpu")
        return time.perf_counter() - t0

    counts = (iterations, 2 * iterations)
    for count in counts:  # warm-up: kernel compilation / cache load, first allocations
        step(count)
    times: dict[int, list[float]] = {count: [] for count in counts}
    for _ in range(repeats):  # interleaved, so drift in machine load hits both counts alike
        for count in counts:
            times[count].append(step(count))
    x = state_out.particle_q.numpy().astype(np.float64)  # after 2·iterations
    strain = np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1) / lengths - 1.0
    rms = float(np.sqrt(np.mean(strain**2)))
    start_strain = np.linalg.norm(start[edges[:, 0]] - start[edges[:, 1]], axis=1) / lengths - 1.0
    rms0 = float(np.sqrt(np.mean(start_strain**2)))
    stable = bool(np.isfinite(rms)) and rms <= 1.5 * rms0
    state = (
        f"stable (RMS edge strain {rms0:.3g} -> {rms:.3g})"
        if stable
        else f"DIVERGED (RMS edge strain {rms0:.3g} -> {rms:.3g}; the timing still holds)"
    )
    # Each repeat's two steps run back to back, so their difference sees the same machine load.
    low, high = (np.asarray(times[count]) for count in counts)
    per_iteration = float(np.median((high - low) / (counts[1] - counts[0])))
    if per_iteration <= 0.0:
        per_iteration = float(np.median(low)) / iterations
    return PeerTiming(
        ms_per_iteration=per_iteration * 1e3,
        iterations=iterations,
        springs=int(model.spring_count),
        tets=int(model.tet_count),
        note=NOTE.format(newton=newton.__version__, warp=wp.__version__, dt=dt, state=state),
    )
