"""The loop's J_d where it is used: over 40-step pushes of the full method (reconstructed model,
stall detection off) on P1–P3 and reporting seeds, per push the steps whose J_d came from the
exact Hessian, the most inverted tets at a step, and, at 5 sampled steps, the relative
(Frobenius) error of the J_d used against central differences of the elastic equilibrium
through the registered state (medic.bench.equilibrium_jacobian; "—" where that equilibrium is
singular). ``--volume-modulus`` sets the model's E_v (Pa).

    python benchmarks/jacobian_at_registered_states.py [--seeds 1000:1004] [--volume-modulus 0]
"""

from __future__ import annotations

import argparse

import numpy as np

import medic
from medic.bench.control_iteration import MODELS, in_contact
from medic.bench.equilibrium_jacobian import equilibrium_jacobian

PHANTOMS = ("p1", "p2", "p3")
STEPS = 40
SAMPLED = (4, 12, 20, 28, 36)
"""The steps at which the J_d used is compared with central differences."""


def used_jacobian_error(assistant: medic.Assistant, record: medic.StepRecord) -> float | None:
    """The relative error of the step's J_d against the dead-load equilibrium's differences."""
    sim, x, p = assistant.simulator, assistant.x, np.asarray(record.p_model)
    used = sim.jacobian(x, p, curvature=record.jacobian)
    try:
        reference = equilibrium_jacobian(sim, x, p)
    except medic.SolverError:
        return None
    return float(np.linalg.norm(used - reference) / np.linalg.norm(reference))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1000:1004", help="first:end (end excluded)")
    parser.add_argument("--volume-modulus", type=float, default=0.0)
    args = parser.parse_args()
    first, end = (int(v) for v in args.seeds.split(":"))
    print(
        "| phantom | seed | steps | exact J_d | most inverted tets | J_d error at steps "
        f"{', '.join(map(str, SAMPLED))} | ms per step |"
    )
    print("|---|---|---|---|---|---|---|")
    for phantom in PHANTOMS:
        for seed in range(first, end):
            overrides = {"material.volume_modulus": args.volume_modulus}
            assistant, world = in_contact(MODELS[1], STEPS, seed, phantom, overrides)
            errors = []
            while not assistant.done:
                record = assistant.step(*world.frame())
                if record.index in SAMPLED and record.jacobian is not None:
                    errors.append(used_jacobian_error(assistant, record))
            records = [r for r in assistant.records if r.jacobian is not None]
            exact = sum(r.jacobian == "exact" for r in records)
            inverted = max((r.inverted_tets or 0 for r in assistant.records), default=0)
            cells = ", ".join("—" if e is None else f"{e:.1e}" for e in errors)
            per_step = np.median([r.timings_ms["total"] for r in records])
            print(
                f"| {phantom.upper()} | {seed} | {len(records)} | {exact} | {inverted} | {cells} "
                f"| {per_step:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
