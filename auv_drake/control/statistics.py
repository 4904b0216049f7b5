"""Diagnostics of one controller: event counters and per-part wall-time samples.

One :class:`Statistics` object is shared by the parts of one controller (the guidance system, the
event trigger, the tube controller and its channel OCPs); the Drake systems reset it in their
initialization event, so a diagram simulated twice reports the second run only. It is diagnostics,
not state: the numbers a step computes never depend on it (the counters that enter
``metrics.json`` are also kept in the systems' discrete state, ``auv_drake/systems/controllers.py``).

Keys are dotted ``"<part>.<what>"`` strings, e.g. ``"heading.update"`` (samples, seconds) or
``"heading.fallbacks"`` (a counter); ``docs/performance.md`` lists them. Timing a span::

    t = stats.clock()
    ...                                   # the work
    t = stats.record("heading.update", t)  # appends the span, returns the new start
"""

from __future__ import annotations

from collections import defaultdict
from time import perf_counter

__all__ = ["Statistics"]


class Statistics:
    """Counters (``counts``) and wall-time samples in seconds (``samples``) keyed by part."""

    clock = staticmethod(perf_counter)
    """The clock of every sample (``time.perf_counter``)."""

    def __init__(self) -> None:
        self.counts: defaultdict[str, int] = defaultdict(int)
        self.samples: defaultdict[str, list[float]] = defaultdict(list)
        self.calls: list[tuple] | None = None

    def reset(self) -> None:
        """Forget every counter, sample and recorded call (at the start of a simulation)."""
        self.counts.clear()
        self.samples.clear()
        if self.calls is not None:
            self.calls.clear()

    def record_calls(self, enabled: bool = True) -> None:
        """Keep every channel OCP call with the memory it started from in :attr:`calls`.

        Entries are ``("step", t)`` at the start of each tube-controller step, then
        ``(channel, memory, args, kwargs)`` per OCP call (the benchmark replays them).
        """
        self.calls = [] if enabled else None

    def record(self, part: str, since: float) -> float:
        """Append ``clock() − since`` to ``samples[part]``; returns the current clock reading."""
        now = perf_counter()
        self.samples[part].append(now - since)
        return now

    def add(self, part: str, seconds: float) -> None:
        """Append one sample (seconds) to ``samples[part]``."""
        self.samples[part].append(seconds)

    def count(self, key: str, increment: int = 1) -> None:
        """Increase the counter ``key``."""
        self.counts[key] += increment

    def counters(self) -> dict[str, int]:
        """A copy of the counters (for :meth:`restore_counters`)."""
        return dict(self.counts)

    def restore_counters(self, saved: dict[str, int]) -> None:
        """Set the counters back to a copy taken with :meth:`counters` (trial solves)."""
        self.counts.clear()
        self.counts.update(saved)
