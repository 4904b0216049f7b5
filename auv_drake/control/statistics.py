"""Diagnostics of one controller: event counters and per-part wall-time samples.

One :class:`Statistics` object is shared by the parts of one controller (the guidance system, the
event trigger, the tube controller and its channel OCPs); the Drake systems reset it in their
initialization event, so a diagram simulated twice reports the second run only. It is diagnostics,
not state: the numbers a step computes never depend on it (the counters that enter
``metrics.json`` are also kept in the systems' discrete state, ``auv_drake/systems/tube_mpc.py``).

Keys are dotted ``"<part>.<what>"`` strings, e.g. ``"heading.update"`` (samples, seconds) or
``"heading.fallbacks"`` (a counter); ``docs/performance.md`` lists them. Timing a span::

    t = stats.clock()
    ...                                   # the work
    t = stats.record("heading.update", t)  # appends the span, returns the new start

Timing is off unless asked for (``Statistics(timing=True)`` or :attr:`Statistics.timing`): then
:meth:`~Statistics.clock` reads nothing and returns 0.0, and :meth:`~Statistics.record` and
:meth:`~Statistics.add` keep no sample, so the online code pays one flag test per site when nobody
reads the times. The counters are kept either way. The closed-loop runs that report step times
(``auv-drake simulate``/``compare``, the bench) switch it on; timing on or off gives the same
numbers.
"""

from __future__ import annotations

from collections import defaultdict
from time import perf_counter

__all__ = ["Statistics"]


class Statistics:
    """Counters (``counts``) and wall-time samples in seconds (``samples``) keyed by part.

    Parameters
    ----------
    timing
        Keep wall-time samples (module docstring); off by default.
    """

    def __init__(self, timing: bool = False) -> None:
        self.timing = bool(timing)
        """Whether :meth:`clock` reads ``time.perf_counter`` and the spans are kept."""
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

    def clock(self) -> float:
        """``time.perf_counter()`` when timing, else 0.0 (the start of a span)."""
        return perf_counter() if self.timing else 0.0

    def record(self, part: str, since: float) -> float:
        """Append ``clock() − since`` to ``samples[part]``; returns the current clock reading
        (nothing is kept, and 0.0 returned, when not timing)."""
        if not self.timing:
            return 0.0
        now = perf_counter()
        self.samples[part].append(now - since)
        return now

    def add(self, part: str, seconds: float) -> None:
        """Append one sample (seconds) to ``samples[part]`` (when timing)."""
        if self.timing:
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
