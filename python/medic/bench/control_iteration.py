"""The control iteration's cost (DESIGN.md §4 budget): visibility + registered solve + J_d +
J_O + control per step, perception excluded, over a 40-step push of the full method in the
simulated P1 world (stall detection off), refactorizations included — on the default model
phantom given to the Assistant as its model, and on the model the loop reconstructs — for
several world seeds: the truth's perturbation and the image noise change with the seed, and
with them how much each registered solve has to correct."""

from __future__ import annotations

import numpy as np

import medic
from medic.bench.table import Row, Timing
from medic.demo import builtin_scene
from medic.world import PhantomWorld

STAGES = ("visibility", "registration", "jacobian", "objective", "control")
"""The StepRecord timings that make up a control iteration."""
STEPS = 40
MODELS = ("default model phantom", "reconstructed P1 model")
SEEDS = (0, 1, 2, 3)
"""The world seeds of the pushes (per-seed means differ by up to 1.5×)."""


def in_contact(
    model_name: str,
    steps: int = STEPS,
    seed: int = 0,
    phantom: str = "p1",
    overrides: dict[str, object] | None = None,
) -> tuple[medic.Assistant, PhantomWorld]:
    """The full method in the world of the built-in scene ``phantom`` (P1 by default, with the
    scene ``overrides``) and ``seed``, stall detection off, with ``model_name`` (one of
    MODELS) as the controller's model: requested and approached, ready to step."""
    scene = builtin_scene(phantom).with_overrides({**(overrides or {}), "params.steps": steps})
    world = PhantomWorld(scene, seed=seed)
    params = medic.AssistantParams.from_scene(scene)
    params = type(params)(**{**params.__dict__, "stall_steps": 10 * steps})
    assistant = medic.Assistant(world.stream(), world.stereo, params=params)
    left, right = world.frame()
    q = np.array([scene.dissection.q1, scene.dissection.q2])
    pixels = world.left_camera.project(q)[:, ::-1]
    model = None
    if model_name == MODELS[0]:
        groove = medic.mesh.groove_phantom(scene.phantom.angle_deg, cell=0.005)
        model = (groove.mesh, groove.fixed)
    assistant.request(left, right, *pixels, model=model)
    assistant.approach()
    return assistant, world


def push(
    model_name: str, steps: int = STEPS, seed: int = 0
) -> tuple[medic.Assistant, list[medic.StepRecord]]:
    """A ``steps``-step push of :func:`in_contact`'s assistant; the assistant and its non-held
    records."""
    assistant, world = in_contact(model_name, steps, seed)
    while not assistant.done:
        assistant.step(*world.frame())
    return assistant, [r for r in assistant.records if r.status != "held"]


def per_stage_ms(records: list[medic.StepRecord]) -> dict[str, np.ndarray]:
    """Each stage's time per step (ms), and their sum as "control iteration"."""
    stages = {s: np.array([r.timings_ms[s] for r in records]) for s in STAGES}
    return {**stages, "control iteration": sum(stages.values())}


def control_iteration(steps: int = STEPS, seeds: tuple[int, ...] = SEEDS) -> list[Row]:
    """Two rows per model, each the mean over ``seeds`` of each push's mean and the range of
    those means: the control iteration, perception excluded (the per-seed means, the largest
    step, the registered solve's share and the exact J_d steps in the note), and the whole
    ``Assistant.step``, perception included, the world's rendering excluded (its p95 over all
    steps and the median of each stage in the note)."""
    rows = []
    for name in MODELS:
        means, registration, largest, exact, with_jd, tets = [], [], 0.0, 0, 0, 0
        step_means: list[float] = []
        step_records: list[medic.StepRecord] = []
        for seed in seeds:
            assistant, records = push(name, steps, seed)
            stages = per_stage_ms(records)
            total = stages["control iteration"]
            means.append(float(total.mean()))
            step_means.append(float(np.mean([r.timings_ms["total"] for r in records])))
            step_records += records
            registration.append(float(stages["registration"].mean()))
            largest = max(largest, float(total.max()))
            exact += sum(r.jacobian == "exact" for r in records)
            with_jd += sum(r.jacobian is not None for r in records)
            tets = assistant.simulator.mesh.n_tets
        per_seed = ", ".join(f"{m:.1f}" for m in means)
        rows.append(
            Row(
                "control_iteration",
                f"{name} ({tets} tets)",
                f"control iteration, perception excluded: mean over {len(seeds)} {steps}-step "
                f"pushes (seeds {seeds[0]}–{seeds[-1]})",
                Timing(float(np.mean(means)), min(means), max(means), "mean"),
                note=f"the range is over the seeds' means (per seed {per_seed} ms); max "
                f"{largest:.1f} ms; registered solve "
                f"{np.mean(registration):.1f} ms per step (budget 15); J_d from the exact "
                f"Hessian in {exact} of {with_jd} steps",
                budget_ms=33.0,
                tets=tets,
            )
        )
        totals = np.array([r.timings_ms["total"] for r in step_records])
        medians = {
            stage: float(np.median([r.timings_ms[stage] for r in step_records]))
            for stage in ("perception", *STAGES, "command")
        }
        breakdown = ", ".join(f"{stage} {ms:.1f}" for stage, ms in medians.items())
        rows.append(
            Row(
                "control_iteration",
                f"{name} ({tets} tets)",
                f"step, perception included: mean over the same {len(seeds)} pushes",
                Timing(float(np.mean(step_means)), min(step_means), max(step_means), "mean"),
                note=f"Assistant.step end to end, the world's rendering excluded; the range is "
                f"over the seeds' means; p95 over all {len(totals)} steps "
                f"{np.percentile(totals, 95):.1f} ms; median ms per stage: {breakdown}",
                budget_ms=33.0,
                tets=tets,
            )
        )
    return rows
