"""The performance targets ``medic bench`` checks against a peer (DESIGN.md §4), judged only
where ours and the peer ran on the same number of threads."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from medic.bench.table import Row

__all__ = ["CLAIMS", "Claim", "Verdict", "format_claims", "verdicts"]


@dataclass(frozen=True)
class Claim:
    """``text`` holds when the ratio (peer median / ours) of the rows of ``stage`` whose
    ``what`` starts with ``what`` is at least ``minimum_ratio``."""

    text: str
    stage: str
    what: str
    minimum_ratio: float


CLAIMS = (
    Claim("full-frame ray casting faster than Embree", "raycast", "full frame", 1.0),
    Claim(
        "numeric factorization at most 1.2× CHOLMOD's time, both in f64",
        "jacobian",
        "numeric factorization, exact Hessian, ours f64",
        1 / 1.2,
    ),
    Claim(
        "numeric factorization at most 1.2× CHOLMOD's time, ours in f32",
        "jacobian",
        "numeric factorization, exact Hessian, ours f32",
        1 / 1.2,
    ),
    Claim(
        "J_d at least 10× faster than finite differences, both factoring afresh",
        "jacobian",
        "J_d, fresh factorization",
        10.0,
    ),
    Claim("XPBD iteration faster than Newton's", "solve", "XPBD iteration", 1.0),
)


@dataclass(frozen=True)
class Verdict:
    """A claim on one row: the median ratio, its range over the repeats (peer's fastest over
    our slowest, and the reverse), and whether the median meets the claim."""

    claim: Claim
    row: Row
    ratio: float
    low: float
    high: float

    @property
    def holds(self) -> bool:
        return self.ratio >= self.claim.minimum_ratio


def verdicts(rows: Sequence[Row]) -> list[Verdict]:
    """Each claim on each of its rows where ours and the peer ran on equal threads."""
    found = []
    for claim in CLAIMS:
        for r in rows:
            if r.stage != claim.stage or not r.what.startswith(claim.what):
                continue
            if r.peer_timing is None or not r.equal_threads or r.ratio is None:
                continue
            low = r.peer_timing.low_ms / r.ours.high_ms
            high = r.peer_timing.high_ms / r.ours.low_ms
            found.append(Verdict(claim, r, r.ratio, low, high))
    return found


def format_claims(rows: Sequence[Row]) -> str:
    """The verdicts as a Markdown table; claims with no row at equal threads are listed as
    not measured."""
    lines = [
        "| claim | mesh | threads | ratio (range) | needed | holds |",
        "|---|---|---:|---:|---:|---|",
    ]
    found = verdicts(rows)
    for v in found:
        word = "yes" if v.holds else "no"
        if v.holds != (v.low >= v.claim.minimum_ratio):
            word += ", not over the whole range"
        lines.append(
            f"| {v.claim.text} | {v.row.mesh} | {v.row.threads} | "
            f"{v.ratio:.2f} ({v.low:.2f}–{v.high:.2f}) | ≥ {v.claim.minimum_ratio:.2f} | {word} |"
        )
    for claim in CLAIMS:
        if not any(v.claim == claim for v in found):
            lines.append(f"| {claim.text} | — | — | not measured | — | — |")
    return "\n".join(lines)
