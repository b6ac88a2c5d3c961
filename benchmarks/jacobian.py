"""Factorization, J_d and the converged control step on the groove phantom: our sparse
Cholesky (f32 and f64) next to CHOLMOD's on the same matrix, J_d and the forward solve amortized
over a 40-step push with factorization reuse, and a fresh J_d next to the finite-difference
Jacobian (6 Newton solves, each with a fresh factorization). Each comparison alternates the two
sides under the same clock; run with RAYON_NUM_THREADS and OPENBLAS_NUM_THREADS equal.

    python benchmarks/jacobian.py [--json FILE]

Needs scikit-sparse (CHOLMOD) for the peer column: `pip install scikit-sparse scipy` with
Debian's libsuitesparse-dev and libopenblas-dev installed.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import medic
from medic.bench.peers import (
    cholmod_factorization,
    finite_difference_jacobian,
    our_factorization,
)
from medic.bench.table import alternate
from medic.mesh import groove_phantom, nearest_surface_face

STEPS = 40
STEP = 0.8e-3
RADIUS = 2.5e-3
"""The end effector drags the contact face around a 2.5 mm circle in 0.8 mm chords (m)."""


def drag_scene(cell: float) -> tuple[medic.Simulator, medic.TetMesh, int]:
    phantom = groove_phantom(45.0, cell=cell)
    mesh = phantom.mesh
    sim = medic.Simulator(mesh, phantom.fixed)
    half_width = 0.015 * np.tan(np.radians(22.5))
    face = nearest_surface_face(mesh, [0.04 - half_width - 0.003, 0.025, 0.03])
    sim.couple(face)
    return sim, mesh, face


def path(p0: np.ndarray) -> list[np.ndarray]:
    delta = 2 * np.arcsin(STEP / (2 * RADIUS))
    return [
        p0 + RADIUS * np.array([np.cos(k * delta) - 1, np.sin(k * delta), 0.0])
        for k in range(STEPS + 1)
    ]


def measure(cell: float) -> dict:
    sim, mesh, face = drag_scene(cell)
    points = path(sim.p0)
    x = mesh.vertices
    solve_s, jacobian_s, factorizations, cg = [], [], 0, 0
    for p in points[1:]:
        start = time.perf_counter()
        x = sim.solve(x, p)
        solve_s.append(time.perf_counter() - start)
        assert sim.last_report.converged
        factorizations += sim.last_report.factorizations
        start = time.perf_counter()
        sim.jacobian(x, p)
        jacobian_s.append(time.perf_counter() - start)
        factorizations += int(sim.last_jacobian_report.factorized)
        cg += sim.last_jacobian_report.cg_iterations
    p = points[-1]

    # Like for like, each pair timed in turn by the same clock around a Python call: the numeric
    # factorization of the exact Hessian at x (each library's symbolic analysis done once), ours
    # in f32 (the preconditioner J_d and Newton make) and in f64, against CHOLMOD's (f64); J_d
    # with a fresh factorization against the finite differences (each solve factoring afresh).
    data, indices, indptr, n = sim.hessian(x, p)
    cholmod = cholmod_factorization(data, indices, indptr, n)
    f32, cholmod_t = alternate(our_factorization(data, indices, indptr, n, "f32"), cholmod, 5)
    f64, _ = alternate(our_factorization(data, indices, indptr, n, "f64"), cholmod, 5)

    def fresh() -> None:
        sim.couple(face)  # drops the stored factorization
        sim.jacobian(x, p)

    fresh_t, fd = alternate(fresh, lambda: finite_difference_jacobian(sim, face, x, p), 3)
    return {
        "cell_mm": cell * 1e3,
        "vertices": mesh.n_vertices,
        "dofs": n,
        "factorization_f32_ms": f32.ms,
        "factorization_f64_ms": f64.ms,
        "cholmod_ms": cholmod_t.ms,
        "step_mean_ms": float(np.mean(solve_s)) * 1e3,
        "step_max_ms": float(np.max(solve_s)) * 1e3,
        "jacobian_mean_ms": float(np.mean(jacobian_s)) * 1e3,
        "jacobian_max_ms": float(np.max(jacobian_s)) * 1e3,
        "factorizations_in_40_steps": factorizations,
        "jacobian_cg_iterations": cg,
        "fresh_jacobian_ms": fresh_t.ms,
        "fd_jacobian_ms": fd.ms,
        "fd_over_fresh_jacobian": fd.ms / fresh_t.ms,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args()
    rows = [measure(0.005), measure(0.004)]
    print("Groove phantom 45°, contact on the flat top dragged around a 2.5 mm circle, 40 × 0.8 mm")
    print(
        f"{'cell':>5} {'DOFs':>5} | {'f32':>5} {'f64':>5} {'CHOLMOD':>8} | "
        f"{'step ms mean/max':>16} | {'J_d ms mean/max':>15} | {'fresh J_d':>9} {'FD J':>6} "
        f"{'FD/J':>5} | {'factorizations':>14}"
    )
    for r in rows:
        print(
            f"{r['cell_mm']:>5.1f} {r['dofs']:>5} | {r['factorization_f32_ms']:>5.1f} "
            f"{r['factorization_f64_ms']:>5.1f} {r['cholmod_ms']:>8.1f} | "
            f"{r['step_mean_ms']:>7.1f} / {r['step_max_ms']:>6.1f} | "
            f"{r['jacobian_mean_ms']:>6.1f} / {r['jacobian_max_ms']:>6.1f} | "
            f"{r['fresh_jacobian_ms']:>9.1f} {r['fd_jacobian_ms']:>6.1f} "
            f"{r['fd_over_fresh_jacobian']:>5.1f} | {r['factorizations_in_40_steps']:>14}"
        )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=2)


if __name__ == "__main__":
    main()
