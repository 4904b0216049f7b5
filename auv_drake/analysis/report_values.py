"""The values the sentences and tables of ``summary.md`` are built from, shared by the summary tables
(:mod:`auv_drake.analysis.report`) and the analysis notes (:mod:`auv_drake.analysis.report_notes`,
:mod:`auv_drake.analysis.report_tube_notes`): the paper's Table 5 and 6 figures, the lookup of a
measured figure per controller, and the text formats of figures, fractions, counts and orderings.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from auv_drake.analysis.records import PathFollowing, RunMetrics

__all__ = [
    "Runs",
    "PAPER_TABLE_5",
    "PAPER_TABLE_6",
    "PAPER_ORDER",
    "TUBE_CONTROLLERS",
    "CHANNELS",
    "format_value",
    "format_percent",
    "code_names",
    "ranked_text",
    "format_count",
    "path_figures",
    "controller_figure",
    "figure_per_controller",
    "phase_label",
]

#: ``metrics.json`` per controller, as records.
Runs = Mapping[str, RunMetrics]

PAPER_TABLE_5 = {  # max position deviation (m), max pitch (deg), max yaw (deg)
    "mpc": (0.38, 3.45, 3.45),
    "rtmpc": (0.12, 0.58, 1.07),
    "atmpc": (0.04, 0.57, 0.45),
}
PAPER_TABLE_6 = {  # mean, max controller time per step (ms), MATLAB quadprog on a Threadripper 3995WX
    "mpc": (7.27, 7.25),
    "rtmpc": (7.34, 7.88),
    "atmpc": (10.25, 11.35),
}
PAPER_ORDER = ("atmpc", "rtmpc", "mpc")  # the paper's claim: atmpc < rtmpc < mpc (Table 5)
TUBE_CONTROLLERS = ("rtmpc", "atmpc")
CHANNELS = ("surge", "heading", "depth")


def format_value(value: Any, digits: int = 3) -> str:
    """A figure as text with ``digits`` decimals (floats), ``–`` where missing or not finite."""
    if value is None:
        return "–"
    if isinstance(value, (float, np.floating)):
        return f"{value:.{digits}f}" if np.isfinite(value) else "–"
    return str(value)


def format_percent(value: float | None) -> str:
    """A fraction as a percentage with one decimal, ``–`` where missing."""
    return "–" if value is None else f"{100.0 * value:.1f} %"


def code_names(names: Sequence[str]) -> str:
    """Names as comma-separated Markdown code spans."""
    return ", ".join(f"`{n}`" for n in names)


def ranked_text(values: Mapping[str, float], digits: int = 3, unit: str = "") -> str:
    """``a (0.100) < b (0.200) ≈ c (0.200)``: ascending, ``≈`` where equal at the shown precision."""
    ranked = sorted(values, key=lambda n: values[n])
    parts = [f"{ranked[0]} ({values[ranked[0]]:.{digits}f}{unit})"]
    for before, name in zip(ranked, ranked[1:]):
        sign = "<" if round(values[before], digits) < round(values[name], digits) else "≈"
        parts.append(f"{sign} {name} ({values[name]:.{digits}f}{unit})")
    return " ".join(parts)


def format_count(value: Any) -> str:
    """A count or figure as text, ``–`` where missing."""
    return "–" if value is None else str(value)


def path_figures(m: RunMetrics) -> PathFollowing:
    """The run's ``path_following`` block (an empty one without it)."""
    return m.path_following or PathFollowing()


def controller_figure(runs: Runs, name: str, key: str, phase: str | None) -> Any:
    """The deviation figure ``key`` of ``phase`` of controller ``name`` (``None`` without that run)."""
    return runs[name].figure(key, phase) if name in runs else None


def figure_per_controller(runs: Runs, key: str, phase: str | None,
                          names: Sequence[str] | None = None) -> dict[str, float]:
    """The measured ``key`` (in ``phase``, or the whole run) per controller, where present."""
    out = {}
    for name in names if names is not None else runs:
        value = controller_figure(runs, name, key, phase)
        if value is not None:
            out[name] = float(value)
    return out


def phase_label(runs: Runs, phase: str) -> str:
    """``t ≥ 10 s`` from the first run that has the phase's start, else the phase's name."""
    start = next((m.phase(phase).start_s for m in runs.values() if m.phase(phase).start_s is not None), None)
    return f"t ≥ {start:.0f} s" if start is not None else phase.replace("_", " ")
