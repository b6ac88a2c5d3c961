"""`medic bench`: every hot path timed next to its peer in one run (DESIGN.md §4).

:func:`run_bench` times the stages of :mod:`medic.bench.stages` on the default model phantom,
the control iteration in the simulated P1 world, and the scaling series of blocks of about 1k,
4k, 16k and 64k tets; ``quick`` keeps the built-in peers (finite differences, naive APS, NumPy
objective) and Embree, and skips the slow ones (Newton's XPBD, CHOLMOD, the control iteration,
the scaling series)."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path

from medic.bench import stages
from medic.bench.case import block, default_model
from medic.bench.table import Row, format_scaling, format_table, growth_exponent

__all__ = [
    "SCALING_TETS",
    "Row",
    "format_scaling",
    "format_table",
    "growth_exponent",
    "run_bench",
    "write_bench",
]

SCALING_TETS = (1_000, 4_000, 16_000, 64_000)


def run_bench(
    *, quick: bool = False, repeats: int = 5, progress: Callable[[str], None] = lambda _: None
) -> tuple[list[Row], list[Row]]:
    """(rows of the default model phantom and the control iteration, scaling rows)."""
    case = default_model()
    rows: list[Row] = []
    for stage in stages.ALL:
        progress(f"{stage.__name__} on the {case.name}")
        rows += stage(case, quick=quick, repeats=repeats)
    if quick:
        return rows, []
    from medic.bench.control_iteration import control_iteration

    progress("control iteration in the P1 world")
    rows += control_iteration()
    scaling: list[Row] = []
    for tets in SCALING_TETS:
        series = block(tets)
        for stage in stages.ALL:
            progress(f"{stage.__name__} on the {series.label}")
            scaling += stage(series, quick=True, repeats=max(1, repeats // 2))
    return rows, scaling


def write_bench(*, quick: bool, repeats: int, json_path: Path | None) -> None:
    """``medic bench``: runs :func:`run_bench`, prints the table (and the scaling table with
    each stage's growth exponent), and writes every row to ``json_path`` when given."""
    threads = os.environ.get("RAYON_NUM_THREADS", f"all {os.cpu_count()}")
    print(f"medic bench ({'quick' if quick else 'full'}; medic threads: {threads})")
    rows, scaling = run_bench(
        quick=quick, repeats=repeats, progress=lambda s: print(f"  timing {s}", file=sys.stderr)
    )
    print(format_table(rows))
    print("ratio = peer ms / ours ms (> 1: medic is faster); budget: DESIGN.md §4.")
    if scaling:
        print()
        print("Scaling (ours, ms) on 80 x 50 x 30 mm blocks; exponent: time ∝ tets^exponent")
        print(format_scaling(scaling))
    if json_path is not None:
        records = [r.to_dict() for r in rows] + [
            {**r.to_dict(), "series": "scaling"} for r in scaling
        ]
        json_path.write_text(json.dumps(records, indent=2))
