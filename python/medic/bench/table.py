"""The rows of ``medic bench``: one per stage, case and peer, our median time next to
the peer's in the same run, the table that prints them, and the growth exponent of a scaling
series."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

STAGES = (
    "solve",
    "jacobian",
    "exposure",
    "raycast",
    "visibility",
    "aps",
    "registration",
    "control_iteration",
)


@dataclass(frozen=True)
class Row:
    """One measurement: ``ours_ms`` and ``peer_ms`` are medians (ms) of the same work;
    ratio = peer_ms / ours_ms (> 1: medic is faster); no peer: ``peer`` and the rest None."""

    stage: str
    mesh: str
    what: str
    ours_ms: float
    peer: str | None = None
    peer_ms: float | None = None
    note: str = ""
    """What was equalised between the two, or what the figure includes."""
    budget_ms: float | None = None
    """The DESIGN.md §4 target for ``ours_ms``, where there is one."""
    tets: int | None = None

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise ValueError(f"stage must be one of {STAGES}, got {self.stage!r}")

    @property
    def ratio(self) -> float | None:
        return None if self.peer_ms is None else self.peer_ms / self.ours_ms

    def to_dict(self) -> dict[str, object]:
        return {**asdict(self), "ratio": self.ratio}


def median_ms(run: Callable[[], object], repeats: int, *, warm_up: int = 1) -> float:
    """Median wall time (ms) of ``repeats`` calls of ``run`` after ``warm_up`` untimed ones."""
    for _ in range(warm_up):
        run()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e3)


def growth_exponent(sizes: Sequence[float], times: Sequence[float]) -> float:
    """The least-squares slope of log(time) over log(size): time ∝ size^exponent."""
    if len(sizes) < 2:
        raise ValueError("a growth exponent needs at least two sizes")
    slope, _ = np.polyfit(np.log(sizes), np.log(times), 1)
    return float(slope)


def format_table(rows: Sequence[Row]) -> str:
    """The rows as a Markdown table (times in ms), each row's note as a numbered footnote
    below it (what was equalised with the peer, or what the figure includes)."""
    lines = [
        "| stage | mesh | what | ours ms | peer | peer ms | ratio | budget ms | note |",
        "|---|---|---|---:|---|---:|---:|---:|---|",
    ]
    notes: list[str] = []
    for r in rows:
        mark = ""
        if r.note:
            notes.append(r.note)
            mark = f"[{len(notes)}]"
        lines.append(
            f"| {r.stage} | {r.mesh} | {r.what} | {_ms(r.ours_ms)} | {r.peer or '—'} | "
            f"{_ms(r.peer_ms)} | {'—' if r.ratio is None else f'{r.ratio:.2f}'} | "
            f"{_ms(r.budget_ms)} | {mark} |"
        )
    lines.append("")
    lines += [f"[{k}] {note}" for k, note in enumerate(notes, start=1)]
    return "\n".join(lines)


def format_scaling(rows: Sequence[Row]) -> str:
    """Our time per stage over the scaling series with the fitted growth exponent in tets."""
    series: dict[str, list[Row]] = {}
    for r in rows:
        series.setdefault(f"{r.stage}: {r.what}", []).append(r)
    sizes = sorted({r.tets for r in rows if r.tets is not None})
    header = " | ".join(f"{n} tets" for n in sizes)
    lines = [f"| stage | {header} | exponent |", "|---|" + "---:|" * (len(sizes) + 1)]
    for name, group in series.items():
        by_size = {r.tets: r.ours_ms for r in group}
        cells = " | ".join(_ms(by_size.get(n)) for n in sizes)
        measured = [(r.tets, r.ours_ms) for r in group if r.tets is not None]
        exponent = growth_exponent(*zip(*measured, strict=True)) if len(measured) > 1 else None
        lines.append(f"| {name} | {cells} | {'—' if exponent is None else f'{exponent:.2f}'} |")
    return "\n".join(lines)


def _ms(value: float | None) -> str:
    if value is None:
        return "—"
    return f"{value:.3f}" if value < 1 else f"{value:.1f}"
