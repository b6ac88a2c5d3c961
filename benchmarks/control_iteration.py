"""The control iteration's cost per stage (DESIGN.md §4 budget; issue 9): mean and max (ms) of
visibility, registered solve, J_d, J_O and control over a 40-step push in the simulated P1
world, on the default model phantom and on the reconstructed model (medic.bench's push); with
the Newton iterations per registered solve and the model's inverted tets at the end of the push
(the exact Hessian there is not positive definite, so J_d takes the PSD-projected one).

    python benchmarks/control_iteration.py
"""

from __future__ import annotations

import numpy as np

import medic
from medic.bench.control_iteration import MODELS, per_stage_ms, push


def inverted_tets(mesh: medic.TetMesh, x: np.ndarray) -> int:
    """Tets of `mesh` whose signed volume at state `x` (m) has the opposite sign to rest."""

    def signed_volumes(points: np.ndarray) -> np.ndarray:
        p = points[mesh.tets]
        return np.einsum(
            "ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0]
        )

    return int(np.sum(signed_volumes(np.asarray(mesh.vertices)) * signed_volumes(x) < 0))


def main() -> None:
    print("| model | stage | mean ms | max ms |")
    print("|---|---|---|---|")
    for model_name in MODELS:
        assistant, records = push(model_name)
        for stage, t in per_stage_ms(records).items():
            print(f"| {model_name} | {stage} | {t.mean():.1f} | {t.max():.1f} |")
        fallbacks = sum(bool(r.fallbacks) for r in records)
        print(f"| {model_name} | steps (with a fallback) | {len(records)} ({fallbacks}) | |")
        iterations = np.mean([r.solver["iterations"] for r in records])
        print(f"| {model_name} | Newton iterations per registered solve | {iterations:.2f} | |")
        mesh = assistant.simulator.mesh
        inverted = inverted_tets(mesh, assistant.x)
        print(f"| {model_name} | inverted tets at the end | {inverted} of {mesh.n_tets} | |")


if __name__ == "__main__":
    main()
