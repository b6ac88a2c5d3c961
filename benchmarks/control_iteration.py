"""The control iteration's cost (DESIGN.md §4 budget; issue 9): visibility + registered solve +
J_d + J_O + control per step, perception excluded, over a 40-step push in the simulated P1
world, refactorizations included — on the default model phantom (the 5 mm groove phantom given
to the Assistant as its model) and on the model the loop reconstructs. Prints mean and max per
stage (ms).

    python benchmarks/control_iteration.py
"""

from __future__ import annotations

import numpy as np

import medic
from medic.demo import builtin_scene
from medic.world import PhantomWorld

STAGES = ["visibility", "registration", "jacobian", "objective", "control"]
STEPS = 40


def push(model_name: str) -> list[medic.StepRecord]:
    """A 40-step push (stall detection off) of the full method in the P1 world."""
    scene = builtin_scene("p1").with_overrides({"params.steps": STEPS})
    world = PhantomWorld(scene, seed=0)
    params = medic.AssistantParams.from_scene(scene)
    params = type(params)(**{**params.__dict__, "stall_steps": 10 * STEPS})
    assistant = medic.Assistant(world.stream(), world.stereo, params=params)
    left, right = world.frame()
    q = np.array([scene.dissection.q1, scene.dissection.q2])
    pixels = world.left_camera.project(q)[:, ::-1]
    model = None
    if model_name == "default model phantom":
        phantom = medic.mesh.groove_phantom(scene.phantom.angle_deg, cell=0.005)
        model = (phantom.mesh, phantom.fixed)
    assistant.request(left, right, *pixels, model=model)
    assistant.approach()
    print(
        f"{model_name}: {assistant.simulator.mesh.n_vertices} vertices, "
        f"{assistant.simulator.mesh.n_tets} tets"
    )
    while not assistant.done:
        assistant.step(*world.frame())
    return assistant.records


def main() -> None:
    print("| model | stage | mean ms | max ms |")
    print("|---|---|---|---|")
    for model_name in ["default model phantom", "reconstructed P1 model"]:
        records = [r for r in push(model_name) if r.status != "held"]
        per_stage = {s: np.array([r.timings_ms[s] for r in records]) for s in STAGES}
        iteration = sum(per_stage.values())
        for stage, t in [*per_stage.items(), ("control iteration", iteration)]:
            print(f"| {model_name} | {stage} | {t.mean():.1f} | {t.max():.1f} |")
        fallbacks = sum(bool(r.fallbacks) for r in records)
        print(f"| {model_name} | steps (with a fallback) | {len(records)} ({fallbacks}) | |")


if __name__ == "__main__":
    main()
