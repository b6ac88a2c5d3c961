"""``medic demo``: the whole of Algorithm 1 on the built-in P1 phantom (DESIGN.md §1).

Stereo images of the simulated world → reconstruction → the dissection request → APS →
approach → visual servoing → the exposure report: ``result.json``, before/after images with the
marker outlined, the APS heatmap and the error / wedge-angle curves in the output folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from medic.scene import Scene
from medic.trial import SUCCESS_RHO, run_trial

__all__ = ["builtin_scene", "run_demo"]

GROOVE_ANGLES_DEG = {"p1": 45.0, "p2": 65.0, "p3": 80.0}
"""The built-in phantoms' groove opening angles (DESIGN.md §7)."""


def builtin_scene(name: str = "p1") -> Scene:
    """The DESIGN.md §7 scene ``name`` ("p1", "p2" or "p3"; the same as ``scenes/<name>.toml``)."""
    return Scene.from_dict(
        {
            "phantom": {"kind": "groove", "angle_deg": GROOVE_ANGLES_DEG[name]},
            "dissection": {"q1": [0.04, 0.01, 0.015], "q2": [0.04, 0.04, 0.015]},
        },
        source=f"built-in {name}",
    )


def run_demo(out: Path, *, seed: int = 0, rerun: Path | None = None) -> dict[str, Any]:
    """Runs P1 with the full method, writes the report into ``out`` (and a rerun recording to
    ``rerun``), prints a summary."""
    result = run_trial(builtin_scene("p1"), seed=seed, out=out, rerun=rerun)
    print(summary(result))
    print(f"wrote {out}/result.json, before.png, after.png, aps_heatmap.png, curves.png")
    return result


def summary(result: dict[str, Any]) -> str:
    """A few lines on a trial's outcome."""
    timings = result["timings_ms"]
    stages = ", ".join(f"{k} {v:.0f}" for k, v in timings.items() if k != "total")
    verdict = "success" if result["success"] else "no success"
    wedge0, wedge1 = result["wedge_deg_initial"], result["wedge_deg_final"]
    return "\n".join(
        [
            f"{result['scene']}: method {result['method']}, seed {result['seed']}",
            f"assistance face {result['assist_face']} at "
            f"{[round(v * 1e3, 1) for v in result['assist_point']]} mm (APS score "
            f"{result['aps_score']:.1f})",
            f"{result['steps']} steps, {result['status']}; mean wedge "
            f"{_deg(wedge0)} -> {_deg(wedge1)}",
            f"marker pixels {result['marker_pixels_initial']} -> "
            f"{result['marker_pixels_final']}: rho = {result['rho']:.3f} ({verdict}: rho > "
            f"{SUCCESS_RHO}{'' if result['valid'] else '; INVALID trial'})",
            _step_line(result["step_ms"]) + f"; median ms per stage: {stages}",
        ]
    )


def _step_line(step_ms: dict[str, float | None]) -> str:
    if step_ms["mean"] is None:
        return "no control step"
    return (
        f"per step, perception included: mean {step_ms['mean']:.0f} ms, p95 {step_ms['p95']:.0f} ms"
    )


def _deg(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}°"
