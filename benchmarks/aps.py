"""Assistance position selection over every candidate face: APS from one
factorization and one selected inversion of H0 (the factorization and the inversion timed
apart), next to the naive method — a fresh factorization per candidate: couple the face, call
Simulator.jacobian, compose with the average rows — timed on a seeded random sample of the
candidates and extrapolated to all of them, in the same run. Default model phantom (groove 45°,
5 mm cells) and the 4 mm one; target on the crease from y = 10 to 40 mm; every face visible.

    python benchmarks/aps.py [--repeats 5] [--sample 20] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import medic
from medic.bench.peers import naive_candidate_jacobian
from medic.mesh import groove_phantom


def request(cell: float):
    phantom = groove_phantom(45.0, cell=cell)
    mesh, x = phantom.mesh, phantom.mesh.vertices
    sim = medic.Simulator(mesh, phantom.fixed)
    dissection = medic.Dissection(mesh, x, [0.04, 0.01, 0.015], [0.04, 0.04, 0.015])
    objective = medic.ExposureObjective(dissection, x)
    return phantom, sim, x, objective


def measure(cell: float, repeats: int, sample: int) -> dict:
    phantom, sim, x, objective = request(cell)
    faces = phantom.mesh.surface_faces
    visible = np.ones(len(faces), dtype=bool)
    medic.select_assistance_position(sim, x, objective, visible)  # warm-up
    runs = [medic.select_assistance_position(sim, x, objective, visible) for _ in range(repeats)]
    best = min(runs, key=lambda s: s.total_seconds)
    stages = {key: float(np.median([r.timings[key] for r in runs])) for key in best.timings}
    candidates = np.flatnonzero(np.isfinite(best.scores))

    rng = np.random.default_rng(2024)
    picked = rng.choice(candidates, size=min(sample, len(candidates)), replace=False)
    rows = objective.average_jacobian(x)  # the same for every candidate: once, untimed
    reference = medic.Simulator(phantom.mesh, phantom.fixed)
    naive_seconds, errors = [], []
    for face in picked:
        start = time.perf_counter()
        j = naive_candidate_jacobian(reference, x, rows, int(face))
        naive_seconds.append(time.perf_counter() - start)
        shared = best.jacobians[face]
        errors.append(float(np.linalg.norm(shared - j) / np.linalg.norm(j)))
    per_candidate = float(np.mean(naive_seconds))
    naive_total = per_candidate * len(candidates)
    ours = stages["total"]
    return {
        "cell_mm": cell * 1e3,
        "vertices": phantom.mesh.n_vertices,
        "dofs": 3 * (phantom.mesh.n_vertices - len(phantom.fixed)),
        "surface_faces": len(faces),
        "candidates": int(len(candidates)),
        "aps_total_ms": ours * 1e3,
        "aps_total_min_ms": best.total_seconds * 1e3,
        **{f"{key}_ms": value * 1e3 for key, value in stages.items() if key != "total"},
        "naive_sample": int(len(picked)),
        "naive_per_candidate_ms": per_candidate * 1e3,
        "naive_all_s": naive_total,
        "speedup": naive_total / ours,
        "max_relative_difference": max(errors),
        "chosen_face": best.face,
        "chosen_point_mm": (best.point * 1e3).round(2).tolist(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="APS runs per model (median)")
    parser.add_argument("--sample", type=int, default=20, help="naive candidates timed")
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args()
    rows = [measure(cell, args.repeats, args.sample) for cell in (0.005, 0.004)]
    threads = os.environ.get("RAYON_NUM_THREADS", str(os.cpu_count()))
    print(f"APS on the groove phantom 45°, every face visible, {threads} rayon threads")
    print(
        f"{'cell':>4} {'DOFs':>5} {'faces':>5} {'cand':>5} | {'APS ms':>7} = {'asm':>5} "
        f"{'symb':>5} {'factor':>6} {'selinv':>6} {'solve':>5} {'cand':>5} | "
        f"{'naive ms/cand':>13} {'naive all s':>11} {'speedup':>8} | {'max rel diff':>12}"
    )
    for r in rows:
        print(
            f"{r['cell_mm']:>4.0f} {r['dofs']:>5} {r['surface_faces']:>5} {r['candidates']:>5} | "
            f"{r['aps_total_ms']:>7.1f} = {r['assembly_ms']:>5.1f} {r['symbolic_ms']:>5.1f} "
            f"{r['factorization_ms']:>6.1f} {r['inversion_ms']:>6.1f} {r['solve_ms']:>5.1f} "
            f"{r['candidates_ms']:>5.1f} | {r['naive_per_candidate_ms']:>13.1f} "
            f"{r['naive_all_s']:>11.2f} {r['speedup']:>7.0f}x | "
            f"{r['max_relative_difference']:>12.1e}"
        )
    print("APS ms: median of the runs; the stages are medians too and need not add up to it.")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=2)


if __name__ == "__main__":
    main()
