"""One trial of one method on one scene in the simulated world (``medic run``, ``medic demo``).

The operator's request is the scene's target (q1, q2) projected into the first left image (the
pixels a surgeon would draw). The controller side sees only images, the calibration and the
arm's measured pose; the world's truth state is read for nothing but the ground-truth events.

Metric (paper §V-A): ρ = blue marker pixels in the final left image / in the first one
(:func:`medic.perception.segment_marker` on the rendered images); success ρ > 1.25; a trial
whose first image has fewer than 200 marker pixels is invalid.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path
from typing import Any

import numpy as np

from medic._core import MedicError, ParameterError
from medic.assistant import Assistant, AssistantParams, StepRecord
from medic.baselines import HingePlan, default_fixed_point
from medic.psm import Recorder, SafetyLimits
from medic.recording import RerunRecording
from medic.scene import Scene
from medic.world import PhantomWorld

__all__ = ["MIN_MARKER_PIXELS", "SUCCESS_RHO", "assist", "run_session", "run_trial"]

SUCCESS_RHO = 1.25
"""ρ above which a trial succeeds (paper §V-A)."""
MIN_MARKER_PIXELS = 200
"""Fewest marker pixels in the first image for a valid trial (DESIGN.md §7)."""
REGRASP_BELOW = 0.5
"""``medic-regrasp`` re-grasps after a stall only when the mean wedge angle rose by less than
this fraction of ``wedge_increase_deg``."""
HINGE_ANGLE_DEG = 45.0
"""Total opening of the ``hinge`` baseline (paper §V-A)."""


def run_trial(
    scene: Scene, *, seed: int = 0, out: Path | None = None, rerun: Path | None = None
) -> dict[str, Any]:
    """Runs ``scene`` with its method and ``seed``; returns the result (and writes
    ``result.json``, the PSM log and the figures into ``out`` when given, and a rerun recording
    of every frame to ``rerun``)."""
    world, assistant = _set_up(scene, seed, out)
    q = np.array([scene.dissection.q1, scene.dissection.q2])
    recording = None if rerun is None else RerunRecording(rerun)
    try:
        result = assist(world, assistant, scene, q, out, recording)
    finally:
        assistant.stream.close()
        if recording is not None:
            recording.close()
    return result


def run_session(
    scene: Scene, *, requests: int, seed: int = 0, out: Path | None = None
) -> list[dict[str, Any]]:
    """``requests`` consecutive requests on one tissue (the paper's real-tissue session,
    Fig. 5; Algorithm 1's outer loop): for each of the scene's ``[session]`` targets in turn the
    marker is painted along it, the full request runs (fresh reconstruction, APS, approach,
    servoing), then the tool releases and the simulated operator cuts along the target
    (:meth:`medic.world.PhantomWorld.cut`). Returns one result per request (and writes them into
    ``out/request_<k>/`` with ``session.json`` when given).

    Raises:
        ParameterError: more requests than the scene has targets.
    """
    targets = scene.session.targets
    if not 1 <= requests <= len(targets):
        raise ParameterError(
            f"requests must be in 1..{len(targets)} (the scene's [session] targets), got {requests}"
        )
    world, assistant = _set_up(scene, seed, out)
    results = []
    for k, target in enumerate(targets[:requests], start=1):
        q = np.array(target)
        world.mark_target(*q)
        sub = None if out is None else Path(out) / f"request_{k}"
        result = assist(world, assistant, scene, q, sub)
        assistant.release()
        world.frame()  # the truth sees the tool leave (a release, or it was already free)
        result["cut_tets"] = world.cut(
            *q, depth=scene.session.cut_depth, width=scene.session.cut_width
        )
        result["request"] = k
        results.append(result)
    assistant.stream.close()
    if out is not None:
        slim = [{k: v for k, v in r.items() if k != "records"} for r in results]
        (Path(out) / "session.json").write_text(json.dumps(slim, indent=2))
    return results


def _set_up(scene: Scene, seed: int, out: Path | None) -> tuple[PhantomWorld, Assistant]:
    """The world of ``seed`` and the assistant of the scene's method on a recorded stream."""
    world = PhantomWorld(scene, seed=seed)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    recorder = None if out is None else Recorder(Path(out) / "psm.jsonl")
    stream = world.stream(limits=SafetyLimits(max_step=scene.params.max_step), recorder=recorder)
    assist_point = None
    if scene.method.name == "no-aps":
        fixed = scene.method.fixed_point
        q = (scene.dissection.q1, scene.dissection.q2)
        assist_point = default_fixed_point(*q) if fixed is None else np.asarray(fixed)
    params = AssistantParams.from_scene(scene)
    return world, Assistant(stream, world.stereo, params=params, assist_point=assist_point)


def assist(
    world: PhantomWorld,
    assistant: Assistant,
    scene: Scene,
    q: np.ndarray,
    out: Path | None,
    recording: RerunRecording | None = None,
) -> dict[str, Any]:
    """One request for the target ``q`` (2, 3) m with the scene's method, from the first frame
    to the final one; returns its result (and writes it into ``out``, and every frame into
    ``recording``)."""
    method, params = scene.method.name, assistant.params
    stream = assistant.stream
    events_start = len(world.events)

    def log(left: np.ndarray, right: np.ndarray) -> None:
        if recording is not None:
            recording.frame(assistant, left, right)

    left, right = world.frame()
    first = left
    marker_initial = world.marker_pixels(left)
    pixels = world.left_camera.project(q)[:, ::-1]  # (row, column): what the surgeon draws
    selection = assistant.request(left, right, pixels[0], pixels[1])
    if recording is not None:
        recording.request(assistant)
    log(left, right)
    assistant.approach()
    events_seen = len(world.events)
    if method == "hinge":
        plan = _hinge_plan(assistant, params)
        for k in range(1, params.steps + 1):
            stream.step(assistant.inside_friction_cone(plan.displacement(k)))
            left, right = world.frame()
            log(left, right)
        assistant.status = "out of steps"
    else:
        while True:
            while not assistant.done:
                left, right = world.frame()
                record = assistant.step(left, right)
                log(left, right)
                record.events.extend(world.events[events_seen:])
                events_seen = len(world.events)
            if not (method == "medic-regrasp" and _can_regrasp(assistant, params)):
                break
            try:
                assistant.regrasp()
                assistant.approach()
            except MedicError as error:
                # The tool is lifted and the model released: the trial ends there.
                assistant.records[-1].events.append(
                    {"kind": "regrasp failed", "detail": f"{type(error).__name__}: {error}"}
                )
                break
    left, right = world.frame()
    log(left, right)
    marker_final = world.marker_pixels(left)
    valid = marker_initial >= MIN_MARKER_PIXELS
    rho = marker_final / marker_initial if marker_initial else float("nan")
    records = assistant.records
    wedges = [r.wedge_mean_deg for r in records if r.wedge_mean_deg is not None]
    result = {
        "scene": scene.source,
        "method": method,
        "seed": world.seed,
        "rho": rho,
        "success": bool(valid and rho > SUCCESS_RHO),
        "valid": bool(valid),
        "marker_pixels_initial": marker_initial,
        "marker_pixels_final": marker_final,
        "assist_point": assistant.assist_point_model.tolist(),
        "assist_face": int(assistant.assist_face),
        "aps_score": float(selection.score),
        "steps": len(records) if method != "hinge" else params.steps,
        "grasps": assistant.grasps,
        "status": assistant.status,
        "converged": assistant.status == "converged",
        "wedge_deg_initial": _mean(assistant.initial_wedge_deg),
        "wedge_deg_final": wedges[-1] if wedges else None,
        "timings_ms": _median_timings(records),
        "step_ms": _step_ms(records),
        "jacobian_steps": sum(r.jacobian is not None for r in records),
        "exact_jacobian_steps": sum(r.jacobian == "exact" for r in records),
        "max_inverted_tets": max((r.inverted_tets or 0 for r in records), default=0),
        "events": world.events[events_start:],
        "records": [r.to_dict() for r in records],
    }
    if out is not None:
        _write(Path(out), result, assistant, first, left)
    return result


def _can_regrasp(assistant: Assistant, params: AssistantParams) -> bool:
    """A stall with steps of the budget left that left the model's mean wedge short of
    :data:`REGRASP_BELOW` of the requested increase (a stall after a good opening is kept:
    releasing would lose it)."""
    if assistant.status != "stalled" or len(assistant.records) >= params.steps:
        return False
    initial = _mean(assistant.initial_wedge_deg)
    wedges = [r.wedge_mean_deg for r in assistant.records if r.wedge_mean_deg is not None]
    if initial is None or not wedges:
        return True
    return wedges[-1] - initial < REGRASP_BELOW * params.wedge_increase_deg


def _hinge_plan(assistant: Assistant, params: AssistantParams) -> HingePlan:
    """The hinge opening from the contact point, turning the way that widens the model's mean
    wedge (one ±5° trial rotation of the model: no visual feedback)."""
    q1, q2 = assistant.dissection.points(assistant.x0)
    start = assistant.stream.measured_position()
    wedge = {}
    for sign in (1.0, -1.0):
        probe = HingePlan(q1, q2, start, angle_deg=5.0, steps=1, sign=sign)
        p = assistant.p0 + (probe.position(1) - assistant.surface_tip)
        x = assistant.simulator.solve(assistant.x0, p)
        wedge[sign] = np.nanmean(assistant.objective.observe(x).wedge_deg)
    sign = max(wedge, key=wedge.get)
    return HingePlan(q1, q2, start, angle_deg=HINGE_ANGLE_DEG, steps=params.steps, sign=sign)


def _mean(values: list[float | None]) -> float | None:
    finite = [v for v in values if v is not None]
    return float(np.mean(finite)) if finite else None


def _step_ms(records: list[StepRecord]) -> dict[str, float | None]:
    """The mean and p95 (ms) of whole ``Assistant.step`` calls, perception included (None
    without steps)."""
    totals = [r.timings_ms["total"] for r in records if "total" in r.timings_ms]
    if not totals:
        return {"mean": None, "p95": None}
    return {"mean": float(np.mean(totals)), "p95": float(np.percentile(totals, 95))}


def _median_timings(records: list[StepRecord]) -> dict[str, float]:
    stages = sorted({k for r in records for k in r.timings_ms})
    return {
        s: statistics.median(r.timings_ms[s] for r in records if s in r.timings_ms) for s in stages
    }


def _write(out: Path, result: dict[str, Any], assistant: Assistant, first, last) -> None:
    from medic import report

    out.mkdir(parents=True, exist_ok=True)
    (out / "result.json").write_text(json.dumps(result, indent=2))
    report.marker_outline(out / "before.png", first)
    report.marker_outline(out / "after.png", last)
    report.aps_heatmap(
        out / "aps_heatmap.png",
        assistant.selection,
        assistant.simulator.mesh,
        assistant.x0,
        assistant.camera,
        target=assistant.dissection,
    )
    report.servo_curves(out / "curves.png", assistant.records)
