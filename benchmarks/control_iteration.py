"""The control iteration's cost per stage (DESIGN.md §4 budget): mean / max (ms) of
visibility, registered solve, J_d, and J_O + control over a 40-step push in the simulated P1
world, on the default model phantom and on the reconstructed model (medic.bench's push), for
each of medic.bench's world seeds and their mean; with the Newton iterations per registered
solve (of which local steps), the steps whose J_d came from the exact Hessian, and the model's
inverted tets at the end of the push.

    python benchmarks/control_iteration.py
"""

from __future__ import annotations

import numpy as np

from medic.bench.control_iteration import MODELS, SEEDS, per_stage_ms, push
from medic.mesh import inverted_tets


def main() -> None:
    print(
        "| model | seed | visibility | registered solve | J_d | J_O + control | "
        "control iteration | Newton its per solve (local steps) | steps (exact J_d) | "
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
            exact = sum(r.jacobian == "exact" for r in records)
            mesh = assistant.simulator.mesh
            print(
                f"| {model_name} | {seed} | "
                + " | ".join(f"{c.mean():.1f} / {c.max():.1f}" for c in cells)
                + f" | {iterations:.2f} ({local:.2f}) | {len(records)} ({exact}) | "
                f"{len(inverted_tets(mesh, assistant.x))} of {mesh.n_tets} |"
            )
        print(
            f"| {model_name} | mean | | {np.mean(registration):.1f} | | | {np.mean(means):.1f} "
            "| | | |"
        )


if __name__ == "__main__":
    main()
