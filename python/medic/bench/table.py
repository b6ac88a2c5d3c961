"""The rows of ``medic bench``: one per stage, case and peer, our median time next to
the peer's in the same run, the table that prints them, and the growth exponent of a scaling
series."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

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
class Timing:
    """Wall times (ms) of repeated calls, or of the steps of a push: the figure that stands for
    them (``statistic``: their "median", or for a cost amortized over a push their "mean") and
    their range."""

    ms: float
    low_ms: float
    high_ms: float
    statistic: str = "median"

    @classmethod
    def of(cls, seconds: Sequence[float], statistic: str = "median") -> Timing:
        """The ``statistic`` ("median" or "mean") and range of ``seconds`` (at least one), in ms."""
        if len(seconds) == 0:
            raise ValueError("a timing needs at least one sample")
        if statistic not in ("median", "mean"):
            raise ValueError(f"statistic must be 'median' or 'mean', got {statistic!r}")
        ms = np.asarray(seconds, dtype=np.float64) * 1e3
        figure = np.median(ms) if statistic == "median" else np.mean(ms)
        return cls(float(figure), float(ms.min()), float(ms.max()), statistic)


@dataclass(frozen=True)
class Row:
    """One measurement at ``threads`` threads (ours and the peer's, in the same process run):
    ``ours`` and ``peer_timing`` are timings (ms) of the same work; ratio = peer / ours (> 1:
    medic is faster); no peer: ``peer`` and ``peer_timing`` None. A peer that
    cannot use ``threads`` threads runs on ``peer_threads``."""

    stage: str
    mesh: str
    what: str
    ours: Timing
    peer: str | None = None
    peer_timing: Timing | None = None
    note: str = ""
    """What was equalised between the two, or what the figure includes."""
    budget_ms: float | None = None
    """The DESIGN.md §4 target for ``ours_ms``, where there is one."""
    tets: int | None = None
    threads: int = 1
    """Threads medic ran on (and the peer, unless ``peer_threads`` says otherwise)."""
    peer_threads: int | None = None
    """Threads the peer ran on; None: as many as medic."""

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise ValueError(f"stage must be one of {STAGES}, got {self.stage!r}")

    @property
    def ours_ms(self) -> float:
        return self.ours.ms

    @property
    def peer_ms(self) -> float | None:
        return None if self.peer_timing is None else self.peer_timing.ms

    @property
    def equal_threads(self) -> bool:
        """Whether the peer ran on as many threads as medic."""
        return self.peer_threads is None or self.peer_threads == self.threads

    @property
    def ratio(self) -> float | None:
        return None if self.peer_ms is None else self.peer_ms / self.ours_ms

    def to_dict(self) -> dict[str, object]:
        record = asdict(self)
        ours, peer = record.pop("ours"), record.pop("peer_timing")
        return {
            **record,
            "ours_ms": ours["ms"],
            "ours_range_ms": [ours["low_ms"], ours["high_ms"]],
            "statistic": ours["statistic"],
            "peer_ms": None if peer is None else peer["ms"],
            "peer_range_ms": None if peer is None else [peer["low_ms"], peer["high_ms"]],
            "ratio": self.ratio,
            "equal_threads": self.equal_threads,
        }

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> Row:
        """The row :meth:`to_dict` wrote."""
        fields = {k: v for k, v in record.items() if k in cls.__dataclass_fields__}
        statistic = record["statistic"]
        fields["ours"] = Timing(record["ours_ms"], *record["ours_range_ms"], statistic)
        if record["peer_ms"] is not None:
            fields["peer_timing"] = Timing(record["peer_ms"], *record["peer_range_ms"], statistic)
        return cls(**fields)


def timing(run: Callable[[], object], repeats: int, *, warm_up: int = 1) -> Timing:
    """Wall times of ``repeats`` calls of ``run`` after ``warm_up`` untimed ones."""
    for _ in range(warm_up):
        run()
    return Timing.of([_seconds(run) for _ in range(repeats)])


def median_ms(run: Callable[[], object], repeats: int, *, warm_up: int = 1) -> float:
    """Median wall time (ms) of ``repeats`` calls of ``run`` after ``warm_up`` untimed ones."""
    return timing(run, repeats, warm_up=warm_up).ms


def alternate(
    ours: Callable[[], object], peer: Callable[[], object], repeats: int, *, warm_up: int = 1
) -> tuple[Timing, Timing]:
    """Wall times of ``ours`` and ``peer``, called in turn ``repeats`` times each after
    ``warm_up`` untimed calls of both: the same clock (``time.perf_counter`` around the call),
    and both sampled across the same stretch of the machine's load."""
    for _ in range(warm_up):
        ours()
        peer()
    ours_seconds, peer_seconds = [], []
    for _ in range(repeats):
        ours_seconds.append(_seconds(ours))
        peer_seconds.append(_seconds(peer))
    return Timing.of(ours_seconds), Timing.of(peer_seconds)


def _seconds(run: Callable[[], object]) -> float:
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def growth_exponent(sizes: Sequence[float], times: Sequence[float]) -> float:
    """The least-squares slope of log(time) over log(size): time ∝ size^exponent."""
    if len(sizes) < 2:
        raise ValueError("a growth exponent needs at least two sizes")
    slope, _ = np.polyfit(np.log(sizes), np.log(times), 1)
    return float(slope)


def format_table(rows: Sequence[Row]) -> str:
    """The rows as a Markdown table (median ms, or "mean" where marked; the range in brackets), each
    distinct note as a numbered footnote below it (what was equalised with the peer, or what
    the figure includes)."""
    lines = [
        "| stage | mesh | what | threads | ours ms | peer | peer ms | ratio | budget ms | note |",
        "|---|---|---|---|---:|---|---:|---:|---:|---|",
    ]
    notes: list[str] = []
    for r in rows:
        mark = ""
        if r.note:
            if r.note not in notes:
                notes.append(r.note)
            mark = f"[{notes.index(r.note) + 1}]"
        threads = f"{r.threads}" if r.equal_threads else f"{r.threads} (peer {r.peer_threads})"
        lines.append(
            f"| {r.stage} | {r.mesh} | {r.what} | {threads} | {format_timing(r.ours)} | "
            f"{r.peer or '—'} | {format_timing(r.peer_timing)} | "
            f"{'—' if r.ratio is None else f'{r.ratio:.2f}'} | {_ms(r.budget_ms)} | {mark} |"
        )
    lines.append("")
    lines += [f"[{k}] {note}" for k, note in enumerate(notes, start=1)]
    return "\n".join(lines)


def format_timing(t: Timing | None) -> str:
    """The figure and its range, "median (low–high)" in ms ("mean …" for a mean), or "—"."""
    if t is None:
        return "—"
    mark = "mean " if t.statistic == "mean" else ""
    return f"{mark}{_ms(t.ms)} ({_ms(t.low_ms)}–{_ms(t.high_ms)})"


def format_scaling(rows: Sequence[Row]) -> str:
    """Our time per stage over the scaling series with the fitted growth exponent in tets."""
    series: dict[str, list[Row]] = {}
    for r in rows:
        series.setdefault(f"{r.stage}: {r.what}, {r.threads} thread(s)", []).append(r)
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
