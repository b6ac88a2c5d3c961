"""Append-only JSON-lines log of every command, measurement and refusal.

One record per line: ``{"seq": n, "t": seconds, "kind": ..., ...}`` with ``t`` on the recorder's
(injectable) monotonic clock, clamped so it never decreases, and ``seq`` counting from 0. Each
record is written with a single ``os.write`` on an ``O_APPEND`` descriptor, so it is in the
kernel as soon as :meth:`Recorder.write` returns: a process killed by any signal (SIGKILL too)
loses at most the record being written, and :func:`read_log` drops a partial last line.
``fsync=True`` also forces each record to the disk (survives power loss; slower). Arrays become
nested lists; non-finite floats become the strings ``"nan"``, ``"inf"``, ``"-inf"``.
"""

from __future__ import annotations

import json
import math
import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from medic._core import ParameterError
from medic.psm.clock import Clock, MonotonicClock

__all__ = ["RecordLog", "Recorder", "read_log"]


class Recorder:
    """JSON-lines writer, flushed per record; thread-safe.

    Args:
        path: the log file; created, truncated unless ``append``.
        clock: source of the ``t`` field when a record does not give one (default: monotonic).
        append: keep existing records and continue their ``seq``.
        fsync: ``os.fsync`` after each record.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        clock: Clock | None = None,
        append: bool = False,
        fsync: bool = False,
    ) -> None:
        self.path = Path(path)
        self.clock: Clock = MonotonicClock() if clock is None else clock
        self.fsync = bool(fsync)
        self._lock = threading.Lock()
        self._seq = 0
        self._last_t = -math.inf
        if append and self.path.exists():
            existing = read_log(self.path)
            self._seq = len(existing.records)
            if existing.records:
                self._last_t = float(existing.records[-1].get("t", -math.inf))
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | (0 if append else os.O_TRUNC)
        self._fd: int | None = os.open(self.path, flags, 0o644)

    @property
    def count(self) -> int:
        """Records written so far (including earlier ones when appending)."""
        return self._seq

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._fd is None

    def write(self, kind: str, *, t: float | None = None, **fields: Any) -> dict[str, Any]:
        """Append one record of ``kind`` at time ``t`` (s; default ``clock.now()``).

        Returns the record as written (JSON values). Raises ParameterError when closed.
        """
        with self._lock:
            if self._fd is None:
                raise ParameterError(f"recorder for {self.path} is closed")
            now = self.clock.now() if t is None else float(t)
            self._last_t = max(self._last_t, now)
            record = {"seq": self._seq, "t": self._last_t, "kind": str(kind)}
            record.update({str(k): _jsonable(v) for k, v in fields.items()})
            data = (json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n").encode()
            view = memoryview(data)
            while view:
                written = os.write(self._fd, view)
                view = view[written:]
            if self.fsync:
                os.fsync(self._fd)
            self._seq += 1
            return record

    def close(self) -> None:
        """Close the file (idempotent)."""
        with self._lock:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Recorder({str(self.path)!r}, count={self._seq})"


@dataclass
class RecordLog:
    """The complete records of a log, in order, and whether a partial last line was dropped."""

    records: list[dict[str, Any]] = field(default_factory=list)
    truncated: bool = False

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return iter(self.records)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return self.records[index]

    def of_kind(self, kind: str) -> list[dict[str, Any]]:
        """The records whose ``kind`` is ``kind``."""
        return [r for r in self.records if r.get("kind") == kind]


def read_log(path: str | os.PathLike[str]) -> RecordLog:
    """Parse a JSON-lines log up to its last complete record.

    A last line without its newline (the record being written when the writer died) is dropped
    and ``truncated`` set. Raises ParameterError for a complete line that is not a JSON object.
    """
    data = Path(path).read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()
    log = RecordLog(truncated=bool(tail.strip()))
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except ValueError as exc:
            raise ParameterError(f"{path}: line {number} is not valid JSON: {exc}") from exc
        if not isinstance(record, dict):
            raise ParameterError(f"{path}: line {number} is not a JSON object")
        log.records.append(record)
    return log


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if value is None or isinstance(value, (bool, int, str)):
        return value
    return str(value)
