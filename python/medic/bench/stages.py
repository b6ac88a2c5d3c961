"""Each hot path of the loop timed on a :class:`~medic.bench.case.Case`, next to its peer in the
same run (DESIGN.md §4 budget). Every function returns :class:`~medic.bench.table.Row`
s; ``quick`` skips the slow peers (Newton's XPBD, CHOLMOD) and shortens the samples."""

from __future__ import annotations

import time

import numpy as np

import medic
from medic._core import PointCloudObservation, RaycastScene, raycast
from medic.bench.case import STEP, Case
from medic.bench.numpy_objective import NumpyObjective
from medic.bench.peers import (
    Embree,
    camera_rays,
    cholmod_factorization,
    finite_difference_jacobian,
    naive_candidate_jacobian,
)
from medic.bench.table import Row, median_ms

XPBD_ITERATIONS = 50
XPBD_ROUNDS = 5
"""Alternating rounds of ours and Newton's XPBD timing: this VM's speed drifts by ±25 % over
minutes, so the two are sampled in turn and compared by their medians."""
PUSH_STEPS = 40
"""Steps of the push over which J_d and the control iteration are amortized (DESIGN.md §4)."""
DRAG_RADIUS = 2.5e-3
"""The push drags the contact around a circle of this radius (m) in 0.8 mm chords."""
VISIBILITY_STRIDE = 4


def solve(case: Case, *, quick: bool, repeats: int) -> list[Row]:
    """One XPBD iteration (the slope between XPBD_ITERATIONS and twice as many fixed iterations
    of a warm 0.8 mm step) next to Newton's SolverXPBD on the same mesh, the two timed in
    XPBD_ROUNDS alternating rounds; one converged warm step (Newton, residual
    1e-10, the default) from the plain start, on its own (the amortized step with the J_d
    predictor is a row of :func:`jacobian`'s push)."""
    rows = []
    if quick:
        ours = _xpbd_iteration_ms(case, repeats)
        rows.append(Row("solve", case.label, "XPBD iteration", ours, tets=case.mesh.n_tets))
    else:
        from medic.bench.newton_xpbd import newton_xpbd_iteration_ms

        mesh = case.mesh
        ours_runs, peer_runs = [], []
        for _ in range(XPBD_ROUNDS):
            ours_runs.append(_xpbd_iteration_ms(case, repeats))
            peer = newton_xpbd_iteration_ms(
                mesh.vertices, mesh.tets, mesh.edges, case.fixed, iterations=XPBD_ITERATIONS
            )
            peer_runs.append(peer.ms_per_iteration)
        rows.append(
            Row(
                "solve",
                case.label,
                "XPBD iteration",
                float(np.median(ours_runs)),
                "Newton SolverXPBD (CPU)",
                float(np.median(peer_runs)),
                f"{peer.note} Ours and the peer alternate, {XPBD_ROUNDS} rounds, medians "
                f"(ours {', '.join(f'{t:.3f}' for t in ours_runs)}; the peer "
                f"{', '.join(f'{t:.3f}' for t in peer_runs)} ms).",
                tets=mesh.n_tets,
            )
        )
    sim = case.simulator()
    step = median_ms(lambda: sim.solve(case.x, case.p + STEP), repeats)
    rows.append(
        Row(
            "solve",
            case.label,
            "converged 0.8 mm warm step (Newton)",
            step,
            note="residual 1e-10, fresh factorizations included (no J_d predictor)",
            tets=case.mesh.n_tets,
        )
    )
    return rows


def _xpbd_iteration_ms(case: Case, repeats: int) -> float:
    """Our XPBD iteration (ms), measured as the peer's: the median over ``repeats`` of the slope
    of solve time between XPBD_ITERATIONS and twice as many, the two solves run back to back so
    that both see the same machine load."""

    def seconds(sim: medic.Simulator) -> float:
        start = time.perf_counter()
        sim.solve(case.x, case.p + STEP)
        return time.perf_counter() - start

    short, long = (
        case.simulator("xpbd", max_iterations=n, tolerance=1e-300)
        for n in (XPBD_ITERATIONS, 2 * XPBD_ITERATIONS)
    )
    seconds(short), seconds(long)  # warm-up
    slopes = [(seconds(long) - seconds(short)) / XPBD_ITERATIONS for _ in range(repeats)]
    return float(np.median(slopes) * 1e3)


def jacobian(case: Case, *, quick: bool, repeats: int) -> list[Row]:
    """J_d per step amortized over a push (factorization reuse and refactorizations included)
    next to the finite-difference J_d; the converged step of the same push (each solve starts
    from the first-order prediction of the J_d before it: the loop's order); a fresh numeric
    factorization next to CHOLMOD's."""
    sim = case.simulator()
    x, p = case.x, case.p
    steps = PUSH_STEPS // 4 if quick else PUSH_STEPS
    solve_seconds, seconds = [], []
    for point in _drag(p, steps):
        start = time.perf_counter()
        x = sim.solve(x, point)
        solve_seconds.append(time.perf_counter() - start)
        start = time.perf_counter()
        sim.jacobian(x, point)
        seconds.append(time.perf_counter() - start)
    amortized = float(np.mean(seconds) * 1e3)
    fd = median_ms(
        lambda: finite_difference_jacobian(sim, case.face, x, point), max(1, repeats // 2)
    )
    rows = [
        Row(
            "solve",
            case.label,
            f"converged 0.8 mm step, mean over a {steps}-step push",
            float(np.mean(solve_seconds) * 1e3),
            note=f"residual 1e-10, from the J_d predictor; max {max(solve_seconds) * 1e3:.1f} ms",
            budget_ms=15.0,
            tets=case.mesh.n_tets,
        ),
        Row(
            "jacobian",
            case.label,
            f"J_d per step, mean over a {steps}-step push",
            amortized,
            "finite differences (6 Newton solves)",
            fd,
            "the same state; the peer refactors for each solve, ours reuses the last "
            "factorization as a CG preconditioner (refactorizations included in the mean)",
            budget_ms=8.0,
            tets=case.mesh.n_tets,
        ),
    ]
    fresh = []
    for _ in range(repeats):
        sim.couple(case.face)
        sim.jacobian(x, point)
        fresh.append(sim.last_jacobian_report.factorization_seconds)
    ours = float(np.median(fresh) * 1e3)
    what = "numeric factorization, exact Hessian (ours single precision)"
    if quick:
        rows.append(Row("jacobian", case.label, what, ours, tets=case.mesh.n_tets))
    else:
        cholmod = median_ms(cholmod_factorization(sim, x, point), repeats)
        note = (
            "the same matrix, symbolic analysis reused by both; ours in f32 (the preconditioner "
            "Newton and J_d make), CHOLMOD in f64 (ours in f64: cargo bench --bench jacobian)"
        )
        rows.append(
            Row("jacobian", case.label, what, ours, "CHOLMOD", cholmod, note, tets=case.mesh.n_tets)
        )
    return rows


def _drag(p: np.ndarray, steps: int) -> list[np.ndarray]:
    """End-effector positions dragging the contact from p around a circle in 0.8 mm chords."""
    delta = 2 * np.arcsin(np.linalg.norm(STEP) / (2 * DRAG_RADIUS))
    return [
        p + DRAG_RADIUS * np.array([np.cos(k * delta) - 1, np.sin(k * delta), 0.0])
        for k in range(1, steps + 1)
    ]


def exposure(case: Case, *, quick: bool, repeats: int) -> list[Row]:
    """The observation O, the error and the dense J_O at the pushed state, next to the pure
    NumPy implementation of the same evaluation."""
    objective = case.objective()
    peer = NumpyObjective(objective)
    x = case.x

    def ours() -> None:
        objective.observe(x)
        objective.error(x)
        objective.jacobian(x)

    def numpy() -> None:
        peer.observe(x)
        peer.error(x)
        peer.jacobian(x)

    n = 20 * repeats
    return [
        Row(
            "exposure",
            case.label,
            "O, error and dense J_O",
            median_ms(ours, n),
            "NumPy",
            median_ms(numpy, n),
            "the same values, mask and J_O (equal to 1e-12: tests/test_bench_numpy_objective.py)",
            budget_ms=1.0,
            tets=case.mesh.n_tets,
        )
    ]


def ray_casting(case: Case, *, quick: bool, repeats: int) -> list[Row]:
    """A full-frame render (depth, face, barycentric and normal images) next to Embree's first
    hits with points on the same rays; M^vis at stride 4 next to Embree's first-hit faces."""
    scene = RaycastScene(case.mesh, case.x)
    camera = case.camera
    embree = Embree(case.mesh, case.x)
    origins, directions = camera_rays(camera, 1)
    note = (
        "the same rays (generated beforehand for Embree, inside our time); Embree runs on "
        "one thread, medic on all cores"
    )
    rows = [
        Row(
            "raycast",
            case.label,
            f"full frame {camera.width}x{camera.height}",
            median_ms(lambda: scene.render(camera), repeats),
            "Embree (trimesh)",
            median_ms(lambda: embree.hits(origins, directions), repeats),
            note + "; ours also returns barycentrics and normals",
            tets=case.mesh.n_tets,
        )
    ]
    origins, directions = camera_rays(camera, VISIBILITY_STRIDE)
    n_faces = len(case.mesh.surface_faces)
    rows.append(
        Row(
            "visibility",
            case.label,
            f"M^vis, stride {VISIBILITY_STRIDE}",
            median_ms(lambda: scene.visible_faces(camera, stride=VISIBILITY_STRIDE), 5 * repeats),
            "Embree (trimesh)",
            median_ms(lambda: embree.visible(origins, directions, n_faces), 5 * repeats),
            note,
            budget_ms=5.0,
            tets=case.mesh.n_tets,
        )
    )
    return rows


def aps(case: Case, *, quick: bool, repeats: int) -> list[Row]:
    """APS over every surface face at rest (factorization and selected inversion included) next
    to the naive method, a fresh factorization per candidate, timed on a seeded sample of the
    candidates and extrapolated to all of them."""
    sim = medic.Simulator(case.mesh, case.fixed)
    rest = case.mesh.vertices
    objective = case.objective()
    visible = np.ones(len(case.mesh.surface_faces), dtype=bool)
    selections = []

    def ours() -> None:
        selections.append(medic.select_assistance_position(sim, rest, objective, visible))

    ours_ms = median_ms(ours, max(1, repeats // 2))
    candidates = np.flatnonzero(np.isfinite(selections[-1].scores))
    rng = np.random.default_rng(2024)
    sample = rng.choice(candidates, size=min(4 if quick else 20, len(candidates)), replace=False)
    rows = objective.average_jacobian(rest)
    reference = medic.Simulator(case.mesh, case.fixed)
    start = time.perf_counter()
    for face in sample:
        naive_candidate_jacobian(reference, rest, rows, int(face))
    per_candidate = (time.perf_counter() - start) / len(sample)
    return [
        Row(
            "aps",
            case.label,
            "all candidates",
            ours_ms,
            "naive (a factorization per candidate)",
            per_candidate * len(candidates) * 1e3,
            f"{len(candidates)} candidates, the same J_avg each; the peer timed on "
            f"{len(sample)} of them, extrapolated",
            budget_ms=150.0,
            tets=case.mesh.n_tets,
        )
    ]


def registration(case: Case, *, quick: bool, repeats: int) -> list[Row]:
    """One registered 0.8 mm step (one correspondence round to the cloud's points, as the loop
    runs it) to the exact surface points a truth that took the same step shows the endoscope
    at stride 4."""
    truth = case.simulator()
    p = case.p + STEP
    x_truth = truth.solve(case.x, p)
    hits = raycast(case.mesh, x_truth, case.camera, stride=VISIBILITY_STRIDE)
    seen = hits.face >= 0
    corners = x_truth[case.mesh.surface_faces[hits.face[seen]]]
    cloud = np.einsum("pi,pij->pj", hits.barycentric[seen], corners)
    visible = RaycastScene(case.mesh, case.x).visible_faces(case.camera, stride=VISIBILITY_STRIDE)
    observation = PointCloudObservation(cloud, visible, max_outer_iterations=1, surfels=False)
    model = case.simulator()
    return [
        Row(
            "registration",
            case.label,
            "registered 0.8 mm step",
            median_ms(lambda: model.solve(case.x, p, observation=observation), repeats),
            note=f"{len(cloud)} cloud points, one correspondence round",
            budget_ms=15.0,
            tets=case.mesh.n_tets,
        )
    ]


ALL = (solve, jacobian, exposure, ray_casting, aps, registration)
"""The stages timed on any case (the control iteration needs the simulated world)."""
