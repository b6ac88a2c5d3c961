"""`medic bench`: every hot path timed next to its peer in one run (DESIGN.md §4).

:func:`run_bench` times the stages of :mod:`medic.bench.stages` on the default model phantom in
this process, on its thread count; with ``extended``, also the control iteration in the
simulated P1 world and the scaling series of blocks of about 1k, 4k, 16k and 64k tets.
:func:`write_bench` runs it in one child process per thread count (rayon's and OpenBLAS's
thread counts are fixed when a process starts), so that every ratio compares ours and the peer
at equal threads within one process run. ``quick`` keeps the built-in peers (finite
differences, naive APS, NumPy objective) and Embree, and skips the slow ones (Newton's XPBD,
CHOLMOD) and the extended parts."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from medic import provenance
from medic._core import DEBUG_ASSERTIONS, thread_count
from medic.bench import stages
from medic.bench.case import block, default_model
from medic.bench.claims import CLAIMS, format_claims
from medic.bench.table import Row, Timing, format_scaling, format_table, growth_exponent

__all__ = [
    "CLAIMS",
    "SCALING_TETS",
    "Row",
    "Timing",
    "bench_at_threads",
    "format_claims",
    "format_scaling",
    "format_table",
    "growth_exponent",
    "run_bench",
    "write_bench",
]

SCALING_TETS = (1_000, 4_000, 16_000, 64_000)
THREAD_VARIABLES = ("RAYON_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
"""The environment variables that fix medic's (rayon's) and the BLAS peers' thread counts."""


def run_bench(
    *,
    quick: bool = False,
    repeats: int = 5,
    extended: bool = False,
    progress: Callable[[str], None] = lambda _: None,
) -> tuple[list[Row], list[Row]]:
    """(rows of the default model phantom, and of the control iteration with ``extended``;
    scaling rows with ``extended``), in this process, each row stamped with its thread count."""
    threads = thread_count()
    case = default_model()
    rows: list[Row] = []
    for stage in stages.ALL:
        progress(f"{stage.__name__} on the {case.name}, {threads} thread(s)")
        rows += stage(case, quick=quick, repeats=repeats)
    scaling: list[Row] = []
    if extended and not quick:
        from medic.bench.control_iteration import control_iteration

        progress(f"control iteration in the P1 world, {threads} thread(s)")
        rows += control_iteration()
        for tets in SCALING_TETS:
            series = block(tets)
            for stage in stages.ALL:
                progress(f"{stage.__name__} on the {series.label}, {threads} thread(s)")
                scaling += stage(series, quick=True, repeats=max(1, repeats // 2))
    return [replace(r, threads=threads) for r in rows], [
        replace(r, threads=threads) for r in scaling
    ]


def bench_at_threads(
    threads: int, *, quick: bool, repeats: int, extended: bool
) -> tuple[list[Row], list[Row]]:
    """:func:`run_bench` in a child process whose medic and BLAS peers run on ``threads``
    threads (its progress goes to this process's stderr)."""
    env = {**os.environ, **dict.fromkeys(THREAD_VARIABLES, str(threads))}
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "rows.json"
        command = [sys.executable, "-m", "medic.bench", "--repeats", str(repeats)]
        command += ["--out", str(out)] + ["--quick"] * quick + ["--extended"] * extended
        subprocess.run(command, env=env, check=True)
        record = json.loads(out.read_text())
    rows = [Row.from_dict(r) for r in record["rows"]]
    if any(r.threads != threads for r in rows):
        raise RuntimeError(f"the child ran on {rows[0].threads} threads, not {threads}")
    return rows, [Row.from_dict(r) for r in record["scaling"]]


def write_bench(
    *, quick: bool, repeats: int, json_path: Path | None, threads: Sequence[int]
) -> dict[str, Any]:
    """``medic bench``: :func:`bench_at_threads` for each of ``threads`` (the extended parts at
    the last), prints the table (rows of equal work side by side), the claims at equal threads
    and the scaling table with each stage's growth exponent; writes the rows, the build and the
    run's stamp to ``json_path`` when given, and returns that record."""
    commit = provenance.commit()
    build = "release, debug assertions and overflow checks on" if DEBUG_ASSERTIONS else "release"
    kind = "quick" if quick else "full"
    print(f"medic bench ({kind}; threads {', '.join(map(str, threads))}; core build: {build})")
    rows: list[Row] = []
    scaling: list[Row] = []
    for k, n in enumerate(threads):
        more, series = bench_at_threads(
            n, quick=quick, repeats=repeats, extended=k == len(threads) - 1
        )
        rows += more
        scaling += series
    order = {(r.stage, r.mesh, r.what): k for k, r in reversed(list(enumerate(rows)))}
    rows.sort(key=lambda r: (order[(r.stage, r.mesh, r.what)], r.threads))
    print(format_table(rows))
    print("ratio = peer / ours (> 1: medic is faster); budget: DESIGN.md §4.")
    print()
    print(format_claims(rows))
    if scaling:
        print()
        print("Scaling (ours, ms) on 80 x 50 x 30 mm blocks; exponent: time ∝ tets^exponent")
        print(format_scaling(scaling))
    command = "medic bench" + " --quick" * quick + f" --repeats {repeats}"
    command += f" --threads {','.join(map(str, threads))}"
    record = {
        **provenance.stamp(command, commit),
        "build": {"debug_assertions": DEBUG_ASSERTIONS},
        "rows": [r.to_dict() for r in rows],
        "scaling": [r.to_dict() for r in scaling],
    }
    if json_path is not None:
        json_path.write_text(json.dumps(record, indent=1) + "\n")
    return record
