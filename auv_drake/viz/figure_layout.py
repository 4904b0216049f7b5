"""Matplotlib scaffolding shared by the figures: Agg figures, run labels, legends, saving.

Figures are built on :class:`matplotlib.figure.Figure` objects with the Agg canvas, never through
``pyplot``'s global state, and saved at :data:`DPI`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog

__all__ = ["DPI", "axes_legend", "figure_legend", "mark_tracking_phase", "new_figure", "run_label", "save_figure"]

#: Resolution of every PNG (print quality).
DPI = 200


def new_figure(rows: int, columns: int = 1, height: float = 1.9, width: float = 7.0) -> tuple[Figure, np.ndarray]:
    """A constrained-layout Agg figure of ``rows × columns`` panels (flat array; one column shares x)."""
    figure = Figure(figsize=(width, max(2.8, height * rows)), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, columns, sharex=columns == 1, squeeze=False)
    return figure, axes.ravel()


def run_label(log: SimulationLog) -> str:
    """The legend label of a run: ``MPC``, ``RTMPC``, ``ATMPC``, else the controller's name."""
    return log.controller.upper() if log.controller in ("mpc", "rtmpc", "atmpc") else log.controller


def mark_tracking_phase(ax: Axes, scenario: Scenario, logs: Sequence[SimulationLog]) -> None:
    """A dotted vertical line at the start of the tracking phase, when some run reaches it."""
    start = scenario.simulation.tracking_phase_start_s
    if any(len(log.time) and log.time[-1] > start for log in logs):
        ax.axvline(start, color="0.6", linewidth=0.8, linestyle=":", zorder=0)


def save_figure(figure: Figure, path: Path) -> Path:
    """Save ``figure`` as ``path`` at :data:`DPI` (folders are created) and return ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)
    return path


def axes_legend(ax: Axes, **kwargs: object) -> None:
    """A small legend in ``ax`` when it has labelled artists."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(fontsize=7, **kwargs)


def figure_legend(figure: Figure, axes: Sequence[Axes], columns: int = 4) -> None:
    """One legend below all panels (unique labels, in order of appearance)."""
    seen: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    if seen:
        figure.legend(list(seen.values()), list(seen), loc="outside lower center", ncols=columns, fontsize=7)
