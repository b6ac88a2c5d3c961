"""Each hot path of the loop timed on a :class:`~medic.bench.case.Case`, next to its peer in the
same process run (DESIGN.md §4 budget): both sides timed by the same wall clock around the same
call from Python, called in turn, with the median and range over repeats. Medic runs on the
process's thread count (``medic.thread_count()``), and so do the peers that can: our own solver
for finite differences and the naive APS, BLAS (CHOLMOD, NumPy) through OpenBLAS's thread
count, Embree as one worker process per thread. Every function returns
:class:`~medic.bench.table.Row` s; ``quick`` skips the slow peers (Newton's XPBD, CHOLMOD) and
shortens the samples."""

from __future__ import annotations

import time

import numpy as np

import medic
from medic._core import PointCloudObservation, RaycastScene, raycast, thread_count
from medic.bench.case import STEP, Case
from medic.bench.numpy_objective import NumpyObjective
from medic.bench.peers import (
    Embree,
    camera_rays,
    cholmod_factorization,
    finite_difference_jacobian,
    naive_candidate_jacobian,
    our_factorization,
)
from medic.bench.table import Row, Timing, alternate, timing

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
    XPBD_ROUNDS alternating rounds (warp's CPU back end runs each kernel on one thread, so
    Newton runs on one thread whatever medic's count); one converged warm step (Newton, residual
    1e-10, the default) from the plain start, on its own (the amortized step with the J_d
    predictor is a row of :func:`jacobian`'s push)."""
    rows = []
    if quick:
        ours = Timing.of([_xpbd_iteration_seconds(case, repeats)])
        rows.append(Row("solve", case.label, "XPBD iteration", ours, tets=case.mesh.n_tets))
    else:
        from medic.bench.newton_xpbd import newton_xpbd_iteration_ms

        mesh = case.mesh
        ours_runs, peer_runs = [], []
        for _ in range(XPBD_ROUNDS):
            ours_runs.append(_xpbd_iteration_seconds(case, repeats))
            peer = newton_xpbd_iteration_ms(
                mesh.vertices, mesh.tets, mesh.edges, case.fixed, iterations=XPBD_ITERATIONS
            )
            peer_runs.append(peer.ms_per_iteration / 1e3)
        rows.append(
            Row(
                "solve",
                case.label,
                "XPBD iteration",
                Timing.of(ours_runs),
                "Newton SolverXPBD (CPU)",
                Timing.of(peer_runs),
                f"{peer.note} Ours and the peer alternate, {XPBD_ROUNDS} rounds; the range is "
                "over the rounds' medians.",
                tets=mesh.n_tets,
                peer_threads=1,
            )
        )
    sim = case.simulator()
    step = timing(lambda: sim.solve(case.x, case.p + STEP), repeats)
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


def _xpbd_iteration_seconds(case: Case, repeats: int) -> float:
    """Our XPBD iteration (s), measured as the peer's: the median over ``repeats`` of the slope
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
    return float(np.median(slopes))


def jacobian(case: Case, *, quick: bool, repeats: int) -> list[Row]:
    """J_d with a fresh factorization next to the finite-difference J_d (each of its solves
    factoring afresh too); J_d and the converged step per step of a push, amortized (each solve
    starts from the first-order prediction of the J_d before it: the loop's order; J_d reuses
    the last factorization as its CG preconditioner), on their own; the numeric factorization
    of the exact Hessian, ours in f64 and in f32, next to CHOLMOD's (f64) on the same matrix."""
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

    def fresh() -> None:
        sim.couple(case.face)  # drops the stored factorization
        sim.jacobian(x, point)

    ours, fd = alternate(
        fresh, lambda: finite_difference_jacobian(sim, case.face, x, point), max(1, repeats // 2)
    )
    tets = case.mesh.n_tets
    rows = [
        Row(
            "solve",
            case.label,
            f"converged 0.8 mm step, amortized over a {steps}-step push",
            Timing.of(solve_seconds, "mean"),
            note="residual 1e-10, from the J_d predictor; the range is over the push's steps",
            budget_ms=15.0,
            tets=tets,
        ),
        Row(
            "jacobian",
            case.label,
            "J_d, fresh factorization",
            ours,
            "finite differences (6 Newton solves)",
            fd,
            "the same state; both factor afresh: ours once (exact Hessian, f32 factor and CG), "
            "the peer for each of its solves (central differences, h = 1 µm)",
            tets=tets,
        ),
        Row(
            "jacobian",
            case.label,
            f"J_d per step, amortized over a {steps}-step push",
            Timing.of(seconds, "mean"),
            note="the last factorization reused as the CG preconditioner, refactorizations "
            "included; the range is over the push's steps",
            budget_ms=8.0,
            tets=tets,
        ),
    ]
    data, indices, indptr, n = sim.hessian(x, point)
    for precision in ("f64", "f32"):
        what = f"numeric factorization, exact Hessian, ours {precision}"
        factor = our_factorization(data, indices, indptr, n, precision)
        if quick:
            rows.append(Row("jacobian", case.label, what, timing(factor, repeats), tets=tets))
            continue
        ours_f, cholmod = alternate(
            factor, cholmod_factorization(data, indices, indptr, n), repeats
        )
        note = (
            "the same matrix from Python, each library's own symbolic analysis done once "
            "beforehand; CHOLMOD in f64"
            + ("" if precision == "f64" else "; ours in f32 (Newton's and J_d's preconditioner)")
        )
        rows.append(Row("jacobian", case.label, what, ours_f, "CHOLMOD", cholmod, note, tets=tets))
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

    ours_t, numpy_t = alternate(ours, numpy, 20 * repeats)
    return [
        Row(
            "exposure",
            case.label,
            "O, error and dense J_O",
            ours_t,
            "NumPy",
            numpy_t,
            "the same values, mask and J_O (equal to 1e-12: tests/test_bench_numpy_objective.py)",
            budget_ms=1.0,
            tets=case.mesh.n_tets,
        )
    ]


def ray_casting(case: Case, *, quick: bool, repeats: int) -> list[Row]:
    """A full-frame render (depth, face, barycentric and normal images) next to Embree's first
    hits with the same outputs on the same rays; M^vis at stride 4 next to Embree's first-hit
    face ids. Embree runs as one process per medic thread."""
    scene = RaycastScene(case.mesh, case.x)
    camera = case.camera
    processes = thread_count()
    note = (
        f"the same rays (generated beforehand for Embree, inside our time); Embree through "
        f"embreex's own scene in {processes} process(es), one per medic thread"
        + ("" if processes == 1 else ", results returned through pipes")
    )
    origins, directions = camera_rays(camera, 1)
    with Embree(case.mesh, case.x, origins, directions, processes=processes) as embree:
        ours, peer = alternate(lambda: scene.render(camera), embree.render, repeats)
    rows = [
        Row(
            "raycast",
            case.label,
            f"full frame {camera.width}x{camera.height}",
            ours,
            "Embree",
            peer,
            note + "; both return distance, face, barycentrics and normal per ray",
            tets=case.mesh.n_tets,
        )
    ]
    origins, directions = camera_rays(camera, VISIBILITY_STRIDE)
    with Embree(case.mesh, case.x, origins, directions, processes=processes) as embree:
        ours, peer = alternate(
            lambda: scene.visible_faces(camera, stride=VISIBILITY_STRIDE),
            embree.visible,
            5 * repeats,
        )
    rows.append(
        Row(
            "visibility",
            case.label,
            f"M^vis, stride {VISIBILITY_STRIDE}",
            ours,
            "Embree",
            peer,
            note + "; Embree returns face ids only",
            budget_ms=5.0,
            tets=case.mesh.n_tets,
        )
    )
    return rows


def aps(case: Case, *, quick: bool, repeats: int) -> list[Row]:
    """APS over every surface face at rest (factorization and selected inversion included) next
    to the naive method, a fresh factorization per candidate, timed on a seeded sample of the
    candidates (alternating with ours) and extrapolated to all of them."""
    sim = medic.Simulator(case.mesh, case.fixed)
    rest = case.mesh.vertices
    objective = case.objective()
    visible = np.ones(len(case.mesh.surface_faces), dtype=bool)
    selection = medic.select_assistance_position(sim, rest, objective, visible)
    candidates = np.flatnonzero(np.isfinite(selection.scores))
    rng = np.random.default_rng(2024)
    sample = rng.choice(candidates, size=min(4 if quick else 20, len(candidates)), replace=False)
    rows = objective.average_jacobian(rest)
    reference = medic.Simulator(case.mesh, case.fixed)

    def naive() -> None:
        for face in sample:
            naive_candidate_jacobian(reference, rest, rows, int(face))

    ours, peer = alternate(
        lambda: medic.select_assistance_position(sim, rest, objective, visible),
        naive,
        max(1, repeats // 2),
    )
    scale = len(candidates) / len(sample)
    fresh = timing(
        lambda: medic.select_assistance_position(
            medic.Simulator(case.mesh, case.fixed), rest, objective, visible
        ),
        max(1, repeats // 2),
    )
    return [
        Row(
            "aps",
            case.label,
            "all candidates",
            ours,
            "naive (a factorization per candidate)",
            Timing(peer.ms * scale, peer.low_ms * scale, peer.high_ms * scale),
            f"{len(candidates)} candidates, the same J_avg each, on a simulator built "
            f"beforehand; the peer timed on {len(sample)} of them, extrapolated",
            budget_ms=150.0,
            tets=case.mesh.n_tets,
        ),
        Row(
            "aps",
            case.label,
            "a new Simulator, then all candidates",
            fresh,
            note="what Assistant.request pays: the simulator's construction (its Hessian "
            "pattern and symbolic analysis) comes before APS",
            tets=case.mesh.n_tets,
        ),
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
            timing(lambda: model.solve(case.x, p, observation=observation), repeats),
            note=f"{len(cloud)} cloud points, one correspondence round",
            budget_ms=15.0,
            tets=case.mesh.n_tets,
        )
    ]


ALL = (solve, jacobian, exposure, ray_casting, aps, registration)
"""The stages timed on any case (the control iteration needs the simulated world)."""
