"""The control iteration's cost per stage (DESIGN.md §4 budget; issue 9): mean / max (ms) of
visibility, registered solve, J_d, and J_O + control over a 40-step push in the simulated P1
world, on the default model phantom and on the reconstructed model (medic.bench's push), for
each of medic.bench's world seeds and their mean; with the Newton iterations per registered
solve (of which local steps) and the model's inverted tets at the end of the push (the exact
Hessian there is not positive definite, so J_d takes the PSD-projected one).

    python benchmarks/control_iteration.py
"""

from __future__ import annotations

import numpy as np

import medic
from medic.bench.control_iteration import MODELS, SEEDS, per_stage_ms, push


def inverted_tets(mesh: medic.TetMesh, x: np.ndarray) -> int:
    """Tets of `mesh` whose signed volume at state `x` (m) has the opposite sign to rest."""

    def signed_volumes(points: np.ndarray) -> np.ndarray:
        p = points[mesh.tets]
        return np.einsum(
            "ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0]
        )

    return int(np.sum(signed_volumes(np.asarray(mesh.vertices)) * signed_volumes(x) < 0))


def main() -> None:
    print(
        "| model | seed | visibility | registered solve | J_d | J_O + control | "
        "control iteration | Newton its per solve (local steps) | steps (J_d fall-back) | "
        "inverted tets at the end |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for model_name in MODELS:
        means, registration = [], []
        for seed in SEEDS:
            assistant, records = push(model_name, seed=seed)
            t = per_stage_ms(records)
            j_o = t["objective"] + t["control"]
            cells = [t["visibility"], t["registration"], t["jacobian"], j_o, t["control iteration"]]
            means.append(t["control iteration"].mean())
            registration.append(t["registration"].mean())
            iterations = np.mean([r.solver["iterations"] for r in records])
            local = np.mean([r.solver["local_steps"] for r in records])
            fallbacks = sum(bool(r.fallbacks) for r in records)
            mesh = assistant.simulator.mesh
            print(
                f"| {model_name} | {seed} | "
                + " | ".join(f"{c.mean():.1f} / {c.max():.1f}" for c in cells)
                + f" | {iterations:.2f} ({local:.2f}) | {len(records)} ({fallbacks}) | "
                f"{inverted_tets(mesh, assistant.x)} of {mesh.n_tets} |"
            )
        print(
            f"| {model_name} | mean | | {np.mean(registration):.1f} | | | {np.mean(means):.1f} "
            "| | | |"
        )


if __name__ == "__main__":
    main()
