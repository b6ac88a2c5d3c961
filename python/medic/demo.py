"""``medic demo`` (preview): what the project can do so far, on the built-in P1 groove phantom.

Only the tissue model exists yet: no stereo images, APS or visual servoing. The demo couples a
face on the flat top just left of the groove, drags it away from the crease in 0.8 mm control
steps (the paper's per-step limit), solves each quasi-static equilibrium warm-started from the
last, and reports the solver's work, the reaction force, how far the groove opened and whether
any tet inverted.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from medic import Material, Simulator
from medic.mesh import groove_phantom, inverted_tets, nearest_surface_face, save

STEP = 0.8e-3
"""Per-step end-effector displacement (m), the paper's limit (§V-C)."""
STEPS = 5
ANGLE_DEG = 45.0


def groove_opening_deg(x: np.ndarray, crease: int, left: int, right: int) -> float:
    """Angle (degrees) at the crease vertex between the two groove edge vertices."""
    a, b = x[left] - x[crease], x[right] - x[crease]
    return float(np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))))


def run_demo(out: Path) -> dict:
    """Runs the preview push, prints a table, writes ``summary.json`` and the final state as
    ``pushed.vtu`` into ``out``; returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    phantom = groove_phantom(ANGLE_DEG)
    mesh = phantom.mesh
    rest = mesh.vertices
    sim = Simulator(mesh, phantom.fixed, material=Material(5e3, 5e3))

    depth, width = 0.015, 0.015 * np.tan(np.radians(ANGLE_DEG / 2))
    centre, top, mid_y = 0.04, 0.03, 0.025
    nearest = lambda p: int(np.argmin(np.linalg.norm(rest - p, axis=1)))  # noqa: E731
    crease = nearest([centre, mid_y, top - depth])
    left, right = nearest([centre - width, mid_y, top]), nearest([centre + width, mid_y, top])

    face = nearest_surface_face(mesh, [centre - width - 0.003, mid_y, top])
    sim.couple(face)
    p0 = sim.p0
    direction = np.array([-1.0, 0.0, 0.0])

    print("medic demo — PREVIEW: the tissue model alone (no perception, APS or servoing yet)")
    print(
        f"P1 groove phantom ({ANGLE_DEG:.0f}°): {mesh.n_vertices} vertices, {mesh.n_tets} tets; "
        f"dragging face {face} (top, left of the groove) away from the crease"
    )
    print(
        f"{'step':>4} {'push mm':>8} {'iters':>6} {'residual':>10} {'ms':>8} "
        f"{'reaction N':>11} {'opening °':>10}"
    )
    x = rest
    rows = []
    opening0 = groove_opening_deg(rest, crease, left, right)
    for step in range(1, STEPS + 1):
        p = p0 + direction * STEP * step
        x = sim.solve(x, p)
        report = sim.last_report
        reaction = sim.gradient(x, p)[sim.coupled_vertices].sum(axis=0)
        row = {
            "step": step,
            "push_mm": STEP * step * 1e3,
            "iterations": report.iterations,
            "converged": report.converged,
            "residual": report.residual,
            "time_ms": report.time_history[-1] * 1e3,
            "reaction_N": float(np.linalg.norm(reaction)),
            "opening_deg": groove_opening_deg(x, crease, left, right),
            "inverted_tets": int(inverted_tets(mesh, x).size),
        }
        rows.append(row)
        print(
            f"{step:>4} {row['push_mm']:>8.1f} {row['iterations']:>6} "
            f"{row['residual']:>10.2e} {row['time_ms']:>8.1f} {row['reaction_N']:>11.4f} "
            f"{row['opening_deg']:>10.2f} {row['inverted_tets']:>8}"
        )
    summary = {
        "preview": "tissue model only; the MEDiC loop is not built yet",
        "mesh": {"vertices": mesh.n_vertices, "tets": mesh.n_tets},
        "initial_opening_deg": opening0,
        "steps": rows,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    save(out / "pushed.vtu", mesh, x)
    print(f"groove opening at mid-length: {opening0:.2f}° -> {rows[-1]['opening_deg']:.2f}°")
    print(f"wrote {out / 'summary.json'} and {out / 'pushed.vtu'}")
    return summary
