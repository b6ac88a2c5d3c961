"""Convergence of the quasi-static solves (XPBD and Newton) on the groove phantom.

Prints, for the default model phantom (5 mm cells) and a 4 mm one and for each method, the
iterations and wall time to reach residual 1e-4, 1e-6, 1e-8 (and the 1e-10 default) for a 3 mm
push from rest and for one 0.8 mm control step warm-started from there (no Jacobian predictor:
plain warm start); then the reaction force of a 1 mm push through a 4 mm-radius contact patch
at 5, 4 and 2.5 mm cells (it should converge with refinement, since the stiffnesses are per unit
volume).

    python benchmarks/solver_convergence.py [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

import medic
from medic.mesh import groove_phantom, nearest_surface_face

THRESHOLDS = (1e-4, 1e-6, 1e-8, 1e-10)
WALL_POINT = (0.04 - 0.015 * np.tan(np.radians(22.5)) / 2, 0.025, 0.0225)
"""Middle of the left groove wall of the 45° phantom (m)."""
FLAT_POINT = (0.015, 0.025, 0.03)
"""A point on the flat top, away from the groove (m)."""


def first_reaching(report: medic.SolveReport, threshold: float) -> tuple[int, float] | None:
    """(iterations, milliseconds) at which the residual first reached ``threshold``."""
    hits = np.flatnonzero(report.residual_history <= threshold)
    if hits.size == 0:
        return None
    return int(hits[0]), float(report.time_history[hits[0]] * 1e3)


def convergence_rows(cell: float, method: str) -> list[dict]:
    phantom = groove_phantom(45.0, cell=cell)
    mesh = phantom.mesh
    sim = medic.Simulator(mesh, phantom.fixed, params=medic.SolverParams(method=method))
    sim.couple(nearest_surface_face(mesh, WALL_POINT))
    away = np.array([-1.0, 0.0, 0.0])
    rows = []
    x = mesh.vertices
    for case, push in (("3 mm push from rest", 3e-3), ("0.8 mm warm step", 3.8e-3)):
        x = sim.solve(x, sim.p0 + away * push)
        report = sim.last_report
        for threshold in THRESHOLDS:
            hit = first_reaching(report, threshold)
            rows.append(
                {
                    "cell_mm": cell * 1e3,
                    "vertices": mesh.n_vertices,
                    "method": method,
                    "case": case,
                    "residual": threshold,
                    "iterations": None if hit is None else hit[0],
                    "ms": None if hit is None else hit[1],
                }
            )
    return rows


def reaction_rows() -> list[dict]:
    rows = []
    for cell in (0.005, 0.004, 0.0025):
        phantom = groove_phantom(45.0, cell=cell)
        mesh = phantom.mesh
        sim = medic.Simulator(mesh, phantom.fixed)
        sim.couple(nearest_surface_face(mesh, FLAT_POINT), radius=4e-3)
        p = sim.p0 + [0.0, 0.0, -1e-3]
        x = sim.solve(mesh.vertices, p)
        force = -sim.gradient(x, p)[sim.coupled_vertices].sum(axis=0)
        rows.append(
            {
                "cell_mm": cell * 1e3,
                "vertices": mesh.n_vertices,
                "coupled": int(sim.coupled_vertices.size),
                "iterations": sim.last_report.iterations,
                "force_z_N": float(force[2]),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args()
    print(f"threads: {os.cpu_count()} cores; defaults: {medic.SolverParams()!r}")
    print(
        "\nIterations / ms to reach each residual (groove phantom 45°, left wall pulled along -x)"
    )
    header = f"{'cell':>5} {'verts':>6} {'method':<7} {'case':<20} "
    print(header + " ".join(f"{t:>14.0e}" for t in THRESHOLDS))
    convergence = [
        row
        for cell in (0.005, 0.004)
        for method in ("xpbd", "newton")
        for row in convergence_rows(cell, method)
    ]
    keys = ("cell_mm", "vertices", "method", "case")
    for key in dict.fromkeys(tuple(r[k] for k in keys) for r in convergence):
        cells = []
        for row in (r for r in convergence if tuple(r[k] for k in keys) == key):
            cells.append("—" if row["ms"] is None else f"{row['iterations']} / {row['ms']:.0f}")
        print(
            f"{key[0]:>5.1f} {key[1]:>6} {key[2]:<7} {key[3]:<20} "
            + " ".join(f"{c:>14}" for c in cells)
        )
    print("\nReaction force of a 1 mm push through a 4 mm-radius contact patch (flat top)")
    print(f"{'cell mm':>7} {'verts':>6} {'coupled':>7} {'iters':>6} {'F_z N':>9}")
    reactions = reaction_rows()
    for row in reactions:
        print(
            f"{row['cell_mm']:>7.1f} {row['vertices']:>6} {row['coupled']:>7} "
            f"{row['iterations']:>6} {row['force_z_N']:>9.4f}"
        )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"convergence": convergence, "reaction": reactions}, handle, indent=2)


if __name__ == "__main__":
    main()
