"""``medic experiment``: the paper's Tables I and II in simulation (§V; DESIGN.md §1).

Table ``aps`` (Table I): P1, the full method with and without APS. Table ``servo`` (Table II):
P1, P2, P3, the full method, the open-loop hinge and ``medic-regrasp`` (beyond the paper: on a
stall, release and re-run APS). Table ``family``: every member of the phantom family
(``scenes/family/``), the full method, ``no-aps`` and the hinge (the baselines on the first
:data:`FAMILY_BASELINE_SEEDS` seeds). Every row runs the worlds of the same seeds (their truth
material, image noise and camera jitter), so rows are paired on seeds: by default
:data:`REPORTING_SEEDS`, the seeds tables are reported on; design choices are tuned on seeds
below 1000 (docs/decisions.md). A ``--sweep key=v1,v2`` multiplies the rows by the values of a
``[params]`` key.

Trials run in a process pool (``workers``) or as Ray tasks (``ray_address``); a trial's result
depends only on its scene and seed. Each result is written to ``DIR/trials/`` as it arrives, so an
interrupted experiment resumes from them; a trial that crashes is recorded with its error and
counted apart, never dropped. ``table.json`` holds results only (no timings, paths or worker
count): equal seeds give an identical file whatever ran them. ``run.json`` stamps the run: the
command, commit, machine and date, and its timings (wall time, seconds per control step).
"""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from medic import provenance
from medic._core import ParameterError

__all__ = [
    "FAMILY",
    "REPORTING_SEEDS",
    "TABLES",
    "TrialSpec",
    "family_members",
    "parse_seeds",
    "parse_sweep",
    "run_experiment",
    "run_spec",
    "summarise",
    "trial_scene",
    "trial_specs",
]

REPORTING_SEEDS = range(1000, 1010)
"""The seeds of every reported table: nothing is tuned on seeds from 1000 up."""

FAMILY = Path(__file__).parents[2] / "scenes" / "family"
"""The phantom family's scene files (DESIGN.md §8; in a checkout of the repository, written
by ``scenes/make_family.py``)."""
FAMILY_METHODS = ("medic", "no-aps", "hinge")
FAMILY_BASELINE_SEEDS = 5
"""The baselines of the family table run on the first this many seeds, the full method on all."""

TABLES: dict[str, list[tuple[str, str]]] = {
    "aps": [("p1", "medic"), ("p1", "no-aps")],
    "servo": [(p, m) for p in ("p1", "p2", "p3") for m in ("medic", "hinge", "medic-regrasp")],
    "family": [],  # every member of FAMILY × FAMILY_METHODS, listed when the table runs
}
"""Rows (phantom, method) of each table; the first method of a phantom is the reference of
the paired differences."""

T_975 = {
    1: 12.706,
    2: 4.303,
    3: 3.182,
    4: 2.776,
    5: 2.571,
    6: 2.447,
    7: 2.365,
    8: 2.306,
    9: 2.262,
    10: 2.228,
    12: 2.179,
    15: 2.131,
    20: 2.086,
    25: 2.060,
    30: 2.042,
    40: 2.021,
    60: 2.000,
}
"""Student's t 0.975 quantiles by degrees of freedom (the largest tabulated ≤ df is used)."""


@dataclass(frozen=True)
class TrialSpec:
    """One trial: a row (phantom, method, parameter overrides) and a seed."""

    phantom: str
    method: str
    seed: int
    overrides: tuple[tuple[str, float], ...] = ()

    @property
    def row(self) -> str:
        """The row label, e.g. ``P1 medic`` or ``P1 medic alpha=0.1``."""
        sweep = " ".join(f"{k}={v:g}" for k, v in self.overrides)
        return " ".join(part for part in (self.phantom.upper(), self.method, sweep) if part)

    @property
    def slug(self) -> str:
        """A file name for the trial's result."""
        return f"{self.row.replace(' ', '_').replace('=', '-')}_seed{self.seed}"


def parse_seeds(text: str) -> range:
    """``"1000:1010"`` → seeds 1000 … 1009 (the end excluded, as in Python ranges).

    Raises:
        ParameterError: not ``first:end`` with 0 ≤ first < end.
    """
    first, colon, end = text.partition(":")
    try:
        seeds = range(int(first), int(end))
    except ValueError:
        raise ParameterError(f"--seeds {text!r}: expected first:end, e.g. 1000:1010") from None
    if not colon or seeds.start < 0 or len(seeds) == 0:
        raise ParameterError(f"--seeds {text!r}: expected first:end with 0 <= first < end")
    return seeds


def parse_sweep(text: str | None) -> tuple[str, list[float]] | None:
    """``"alpha=0.01,0.1,1"`` → ``("alpha", [0.01, 0.1, 1])`` (a ``[params]`` key; values
    written as integers stay integers, for integer keys such as ``steps``).

    Raises:
        ParameterError: not ``key=number,number,...``.
    """
    if text is None:
        return None
    key, _, values = text.partition("=")
    try:
        numbers = [_number(v.strip()) for v in values.split(",") if v.strip()]
    except ValueError as error:
        raise ParameterError(f"--sweep {text!r}: values must be numbers ({error})") from None
    if not key.strip() or not numbers:
        raise ParameterError(f"--sweep {text!r}: expected key=v1,v2,...")
    return key.strip(), numbers


def _number(text: str) -> float:
    try:
        return int(text)
    except ValueError:
        return float(text)


def trial_specs(
    table: str, seeds: Sequence[int], sweep: tuple[str, list[float]] | None = None
) -> list[TrialSpec]:
    """Every trial of ``table`` on ``seeds``, rows × sweep values.

    Raises:
        ParameterError: an unknown table or fewer than 2 seeds.
    """
    if table not in TABLES:
        raise ParameterError(f"unknown table {table!r}; choose from {sorted(TABLES)}")
    if len(seeds) < 2:
        raise ParameterError(f"an experiment needs >= 2 seeds (paired intervals), got {len(seeds)}")
    settings: list[tuple[tuple[str, float], ...]] = [()]
    if sweep is not None:
        settings = [((sweep[0], v),) for v in sweep[1]]
    if table != "family":
        rows = [(phantom, method, seeds) for phantom, method in TABLES[table]]
    else:
        baseline_seeds = seeds[:FAMILY_BASELINE_SEEDS]
        rows = [
            (member, method, seeds if method == FAMILY_METHODS[0] else baseline_seeds)
            for member in family_members()
            for method in FAMILY_METHODS
        ]
    return [
        TrialSpec(phantom, method, seed, overrides)
        for overrides in settings
        for phantom, method, row_seeds in rows
        for seed in row_seeds
    ]


def family_members() -> list[str]:
    """The names of the family's scenes (``FAMILY/<name>.toml``), sorted.

    Raises:
        ParameterError: no family there (an installed package, not a checkout).
    """
    members = sorted(path.stem for path in FAMILY.glob("*.toml"))
    if not members:
        raise ParameterError(
            f"no phantom family in {FAMILY}: the family table runs in a checkout of the "
            "repository (python scenes/make_family.py writes it)"
        )
    return members


def trial_scene(phantom: str) -> Any:
    """The scene of a row's phantom: a built-in one ("p1", "p2", "p3") or a family member."""
    from medic.demo import GROOVE_ANGLES_DEG, builtin_scene
    from medic.scene import load_scene

    if phantom in GROOVE_ANGLES_DEG:
        return builtin_scene(phantom)
    return load_scene(FAMILY / f"{phantom}.toml")


def run_spec(spec: TrialSpec) -> dict[str, Any]:
    """Runs one trial; a crash is returned as a result with its error (never raised)."""
    from medic.trial import run_trial

    base = {"row": spec.row, "seed": spec.seed, **asdict(spec)}
    start = time.perf_counter()
    try:
        overrides = {f"params.{k}": v for k, v in spec.overrides}
        scene = trial_scene(spec.phantom).with_overrides({"method.name": spec.method, **overrides})
        result = run_trial(scene, seed=spec.seed)
    except Exception as error:  # noqa: BLE001 — a crashed trial is a result, not an abort
        return {
            **base,
            "crashed": True,
            "error": f"{type(error).__name__}: {error}",
            "traceback": traceback.format_exc(),
            "valid": False,
        }
    keep = [
        "rho",
        "success",
        "valid",
        "status",
        "steps",
        "assist_face",
        "marker_pixels_initial",
        "marker_pixels_final",
        "wedge_deg_initial",
        "wedge_deg_final",
        "jacobian_steps",
        "exact_jacobian_steps",
        "max_inverted_tets",
    ]
    return {
        **base,
        "crashed": False,
        **{k: result[k] for k in keep},
        "events": [e["kind"] for e in result["events"]],
        "wall_seconds": time.perf_counter() - start,
    }


def run_experiment(
    table: str,
    seeds: Sequence[int],
    out: Path,
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    sweep: tuple[str, list[float]] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Runs (or resumes) the table's trials, writes ``table.json``, ``table.md``, ``rho.png``
    and ``run.json`` into ``out`` and returns the summary."""
    start, commit = time.perf_counter(), provenance.commit()
    out = Path(out)
    done_dir = out / "trials"
    done_dir.mkdir(parents=True, exist_ok=True)
    specs = trial_specs(table, seeds, sweep)
    results = {
        s.slug: json.loads(p.read_text())
        for s in specs
        if (p := done_dir / f"{s.slug}.json").exists()
    }
    todo = [s for s in specs if s.slug not in results]
    for spec, result in _execute(todo, workers, ray_address, progress, len(specs) - len(todo)):
        (done_dir / f"{spec.slug}.json").write_text(json.dumps(result, indent=1))
        results[spec.slug] = result
    ordered = [results[s.slug] for s in specs]
    summary = summarise(table, ordered)
    (out / "table.json").write_text(json.dumps(summary, indent=1, sort_keys=True))
    markdown = to_markdown(summary)
    (out / "table.md").write_text(markdown + "\n")
    box_plot(out / "rho.png", summary, ordered)
    stamp = run_stamp(table, seeds, sweep, ordered, time.perf_counter() - start, commit)
    (out / "run.json").write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")
    print(markdown)
    return summary


def run_stamp(
    table: str,
    seeds: Sequence[int],
    sweep: tuple[str, list[float]] | None,
    results: list[dict[str, Any]],
    elapsed: float,
    commit: str | None,
) -> dict[str, Any]:
    """What produced a table and how long it took: the command, the ``commit`` the run started
    at, the machine, the UTC date, this invocation's wall time (s; trials read back on a resume
    cost nothing) and, per method, the summed trial wall time (s) and the mean wall time per
    control step (s) over the trials that ran (None where none took a step)."""
    command = f"medic experiment --table {table} --seeds {seeds[0]}:{seeds[-1] + 1}"
    if sweep is not None:
        command += f" --sweep {sweep[0]}={','.join(f'{v:g}' for v in sweep[1])}"
    timings: dict[str, dict[str, float | None]] = {}
    for method in dict.fromkeys(r["method"] for r in results):
        ran = [r for r in results if r["method"] == method and "wall_seconds" in r]
        per_step = [r["wall_seconds"] / r["steps"] for r in ran if r.get("steps")]
        timings[method] = {
            "trial_seconds": float(sum(r["wall_seconds"] for r in ran)),
            "seconds_per_step": float(np.mean(per_step)) if per_step else None,
        }
    return {
        **provenance.stamp(command, commit),
        "elapsed_seconds": elapsed,
        "methods": timings,
    }


def _execute(
    specs: Sequence[TrialSpec],
    workers: int | None,
    ray_address: str | None,
    progress: bool,
    already: int,
) -> Iterable[tuple[TrialSpec, dict[str, Any]]]:
    """(spec, result) pairs as trials finish, on a process pool or on Ray."""
    from tqdm import tqdm

    bar = tqdm(
        total=len(specs) + already,
        initial=already,
        disable=not progress,
        desc="trials",
        unit="trial",
    )
    try:
        if not specs:
            return
        if ray_address is not None:
            yield from _on_ray(specs, ray_address, bar.update)
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # Spawned, not forked: a fork copies the parent's Rayon pool without its threads, and the
        # child's first parallel core call then waits for them forever.
        spawn = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=workers or os.cpu_count() or 1, mp_context=spawn
        ) as pool:
            futures = {pool.submit(run_spec, s): s for s in specs}
            for future in as_completed(futures):
                bar.update()
                yield futures[future], future.result()
    finally:
        bar.close()


def _on_ray(
    specs: Sequence[TrialSpec], address: str, tick: Callable[[], Any]
) -> Iterable[tuple[TrialSpec, dict[str, Any]]]:
    try:
        import ray
    except ImportError:
        raise ParameterError("--ray needs Ray: pip install 'medic[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=None if address == "local" else address, log_to_driver=False)
    try:
        task = ray.remote(run_spec)
        pending = {task.remote(s): s for s in specs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            spec = pending.pop(ready[0])
            tick()
            yield spec, ray.get(ready[0])
    finally:
        if started:
            ray.shutdown()


def summarise(table: str, results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per row: n valid, invalid and crashed counts, ρ mean ± std, successes and their rate, the
    per-seed ρ, and the paired difference to the phantom's reference row with its 95 %
    t-interval; per method, the totals over its rows."""
    rows: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        rows.setdefault(r["row"], []).append(r)
    summary_rows = []
    for label, group in rows.items():
        valid = [r for r in group if r["valid"]]
        rho = np.array([r["rho"] for r in valid], dtype=float)
        row: dict[str, Any] = {
            "row": label,
            "phantom": group[0]["phantom"],
            "method": group[0]["method"],
            "overrides": [list(o) for o in group[0]["overrides"]],
            "n": len(valid),
            "invalid": sum(not r["valid"] and not r.get("crashed") for r in group),
            "crashed": [
                {"seed": r["seed"], "error": r["error"]} for r in group if r.get("crashed")
            ],
            "rho_mean": float(rho.mean()) if len(rho) else None,
            "rho_std": float(rho.std(ddof=1)) if len(rho) > 1 else None,
            "successes": sum(bool(r["success"]) for r in valid),
            "success_rate": float(np.mean([r["success"] for r in valid])) if valid else None,
            "exact_jacobian_share": _share(valid, "exact_jacobian_steps", "jacobian_steps"),
            "max_inverted_tets": max((r.get("max_inverted_tets", 0) for r in valid), default=0),
            "rho_by_seed": {str(r["seed"]): r.get("rho") for r in group},
            "status_by_seed": {str(r["seed"]): r.get("status") for r in group},
        }
        summary_rows.append(row)
    for row in summary_rows:
        reference = next(
            r
            for r in summary_rows
            if r["phantom"] == row["phantom"] and r["overrides"] == row["overrides"]
        )
        row["reference"] = reference["row"]
        row["paired_difference"] = None if row is reference else _paired(row, reference)
    return {"table": table, "rows": summary_rows, "methods": _by_method(summary_rows)}


def _by_method(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per method (and sweep) over its phantoms: valid trials, successes, their rate, the
    phantoms and those where it succeeds in at least 80 % of trials."""
    out: dict[str, dict[str, Any]] = {}
    for row in rows:
        label = " ".join([row["method"], *(f"{k}={v:g}" for k, v in row["overrides"])])
        total = out.setdefault(label, {"trials": 0, "successes": 0, "phantoms": 0, "at_80": 0})
        total["trials"] += row["n"]
        total["successes"] += row["successes"]
        total["phantoms"] += 1
        total["at_80"] += int(row["success_rate"] is not None and row["success_rate"] >= 0.8)
    for total in out.values():
        total["success_rate"] = total["successes"] / total["trials"] if total["trials"] else None
    return out


def _share(results: list[dict[str, Any]], part: str, whole: str) -> float | None:
    """Σ part / Σ whole over ``results`` (None where whole sums to 0)."""
    total = sum(r.get(whole, 0) for r in results)
    return sum(r.get(part, 0) for r in results) / total if total else None


def _paired(row: dict[str, Any], reference: dict[str, Any]) -> dict[str, Any] | None:
    """ρ(row) − ρ(reference) over the seeds valid in both: mean and 95 % t-interval."""
    seeds = [
        s
        for s, v in row["rho_by_seed"].items()
        if v is not None
        and reference["rho_by_seed"].get(s) is not None
        and row["status_by_seed"][s] is not None
    ]
    d = np.array([row["rho_by_seed"][s] - reference["rho_by_seed"][s] for s in seeds])
    d = d[np.isfinite(d)]
    if len(d) < 2:
        return None
    df = len(d) - 1
    t = T_975[max(k for k in T_975 if k <= df)]
    half = t * d.std(ddof=1) / np.sqrt(len(d))
    return {
        "n": len(d),
        "mean": float(d.mean()),
        "ci95": [float(d.mean() - half), float(d.mean() + half)],
    }


def to_markdown(summary: dict[str, Any]) -> str:
    """The table in the paper's layout (Tables I/II) plus the paired differences."""
    lines = [
        "| Method | Phantom | n | ρ (mean ± std) | Success (ρ > 1.25) | vs reference: Δρ [95 % CI] "
        "| exact J_d | most inverted tets | invalid | crashed |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary["rows"]:
        rho = (
            "—"
            if row["rho_mean"] is None
            else f"{row['rho_mean']:.2f} ± {row['rho_std'] or 0.0:.2f}"
        )
        success = "—" if row["success_rate"] is None else f"{row['success_rate']:.0%}"
        paired = row["paired_difference"]
        delta = (
            ""
            if paired is None
            else f"{paired['mean']:+.2f} [{paired['ci95'][0]:+.2f}, {paired['ci95'][1]:+.2f}]"
        )
        method = " ".join([row["method"], *(f"{k}={v:g}" for k, v in row["overrides"])])
        exact = "—" if row["exact_jacobian_share"] is None else f"{row['exact_jacobian_share']:.0%}"
        lines.append(
            f"| {method} | {row['phantom'].upper()} | {row['n']} | {rho} | {success} | "
            f"{delta} | {exact} | {row['max_inverted_tets']} | {row['invalid']} | "
            f"{len(row['crashed'])} |"
        )
    lines.append("")
    for label, total in summary["methods"].items():
        rate = "—" if total["success_rate"] is None else f"{total['success_rate']:.0%}"
        lines.append(
            f"- {label}: {total['successes']} of {total['trials']} valid trials succeed ({rate}); "
            f"at least 80 % on {total['at_80']} of {total['phantoms']} phantoms."
        )
    return "\n".join(lines)


def box_plot(path: Path, summary: dict[str, Any], results: list[dict[str, Any]]) -> None:
    """A box plot PNG of ρ per row (valid trials), the success threshold dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    labels = [row["row"] for row in summary["rows"]]
    data = [[r["rho"] for r in results if r["row"] == label and r["valid"]] for label in labels]
    figure = Figure(figsize=(1.2 + 1.1 * len(labels), 3.6), dpi=100)
    FigureCanvasAgg(figure)
    axes = figure.subplots()
    axes.boxplot(data, tick_labels=labels)
    axes.axhline(1.25, linestyle="--", color="grey", linewidth=1)
    axes.set_ylabel("exposure ratio ρ")
    axes.tick_params(axis="x", labelrotation=30)
    figure.tight_layout()
    figure.savefig(path)
