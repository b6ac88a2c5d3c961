"""Injectable clocks: anything with ``now()`` and ``sleep(seconds)`` (DESIGN.md §5).

Every component that waits or times out (stream pacing, the watchdog, simulated latency, move
handles) takes one of these, so tests and the simulated world run on virtual time and never really
sleep. Times are seconds on the clock's own monotonic axis (no wall-clock meaning).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Protocol, runtime_checkable

from medic._core import ParameterError

__all__ = ["Clock", "MonotonicClock", "VirtualClock"]


@runtime_checkable
class Clock(Protocol):
    """A monotonic time source (s) that can wait."""

    def now(self) -> float:
        """Current time (s), never decreasing."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` (s); non-positive values return at once."""
        ...


class MonotonicClock:
    """The real clock: ``time.monotonic`` and ``time.sleep``."""

    def now(self) -> float:
        """Seconds since an arbitrary fixed point (``time.monotonic``)."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """Really sleep ``seconds`` (s)."""
        if seconds > 0.0:
            time.sleep(seconds)

    def __repr__(self) -> str:
        return "MonotonicClock()"


class VirtualClock:
    """Simulated time: ``sleep`` advances ``now`` at once, so nothing really waits.

    Deterministic: the time is a function of the calls made on it only. Thread-safe, but a
    virtual clock shared by threads that all sleep on it advances for everyone, so background
    threads (the stream's watchdog thread) are for real clocks; with a virtual clock call
    ``CommandStream.watchdog_check()`` instead.
    """

    def __init__(self, start: float = 0.0) -> None:
        """Start at ``start`` (s)."""
        self._t = _finite(start, "start")
        self._lock = threading.Lock()

    def now(self) -> float:
        """Current virtual time (s)."""
        return self._t

    def sleep(self, seconds: float) -> None:
        """Advance the time by ``seconds`` (s); non-positive values do nothing."""
        self.advance(max(0.0, _finite(seconds, "seconds")))

    def advance(self, seconds: float) -> None:
        """Advance the time by ``seconds`` ≥ 0 (s); ParameterError for a negative or
        non-finite amount."""
        seconds = _finite(seconds, "seconds")
        if seconds < 0.0:
            raise ParameterError(f"a clock cannot go back: advance({seconds})")
        with self._lock:
            self._t += seconds

    def advance_to(self, t: float) -> None:
        """Set the time to ``t`` (s) if it is later than now; earlier times are ignored."""
        t = _finite(t, "t")
        with self._lock:
            self._t = max(self._t, t)

    def __repr__(self) -> str:
        return f"VirtualClock(now={self._t!r})"


def _finite(value: float, name: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{name} must be finite, got {value}")
    return value
