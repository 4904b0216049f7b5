"""The paper's figures (Figs. 3–7), the trigger mode and the tube sets, as PNG files.

:func:`make_figures` takes the logs of one comparison (one per controller) and writes

======================================  ================================================
``fig3_trajectory.png``                 3-D paths, the reference and the nominal paths
``fig4_deviation.png``                  ``x, y, z, θ, ψ`` deviations from the reference
``fig5_integral_deviation.png``         integral deviations ``∫|e| dt`` (paper eq. 40)
``fig6_speeds.png``                     body speeds against the guidance commands ``v_d``
``fig7_inputs.png``                     inputs, limits, tightened bounds, tube band, inset
``trigger_mode.png``                    the event trigger's mode (and tube level) over time
``tube_sets.png`` (with ``synthesis``)  Ω ellipses, terminal sets and boxes per channel
======================================  ================================================

Every figure uses whichever optional log signals are present (see :mod:`auv_drake.viz.common`)
and skips the rest, so the same call serves ``open-loop`` logs and the tube controllers.

Figures are built on :class:`matplotlib.figure.Figure` objects with the Agg canvas, never through
``pyplot``'s global state, so the module is safe in tests, notebooks and headless CI alike.
The shared scaffolding is in :mod:`auv_drake.viz.figure_layout`, the tube sets in
:mod:`auv_drake.viz.tube_figures`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from auv_drake.metrics import integral_deviation, tracking_errors
from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog
from auv_drake.synthesis.results import TubeSynthesis
from auv_drake.viz.common import controller_color, nominal_pose, signal
from auv_drake.viz.figure_layout import (
    axes_legend,
    figure_legend,
    mark_tracking_phase,
    new_figure,
    run_label,
    save_figure,
)
from auv_drake.viz.tube_figures import input_tube_halfwidth, plot_tube_sets

__all__ = [
    "FIGURE_NAMES",
    "make_figures",
    "plot_trajectory",
    "plot_deviation",
    "plot_integral_deviation",
    "plot_speeds",
    "plot_inputs",
    "plot_trigger_mode",
]

#: Files :func:`make_figures` always writes (``tube_sets.png`` is added with a synthesis result).
FIGURE_NAMES = (
    "fig3_trajectory.png",
    "fig4_deviation.png",
    "fig5_integral_deviation.png",
    "fig6_speeds.png",
    "fig7_inputs.png",
    "trigger_mode.png",
)

_POSE_LABELS = (
    ("x", "m", 1.0),
    ("y", "m", 1.0),
    ("z", "m", 1.0),
    ("θ", "deg", 180.0 / np.pi),
    ("ψ", "deg", 180.0 / np.pi),
)
_SPEED_LABELS = (("u", "m/s"), ("v", "m/s"), ("w", "m/s"), ("q", "rad/s"), ("r", "rad/s"))
_INPUT_LABELS = (("F_x", "N", 1.0), ("δ_r", "deg", 180.0 / np.pi), ("δ_s", "deg", 180.0 / np.pi))
_INPUT_CHANNELS = ("surge", "heading", "depth")  # the channel that owns input j
_TUBE_CONTROLLERS = ("rtmpc", "atmpc")
_MODE_NAMES = {0: "start-up", 1: "rigid", 2: "adaptive"}


def plot_trajectory(logs: Sequence[SimulationLog], scenario: Scenario, path: Path) -> Path:
    """Paper Fig. 3: 3-D paths (NED, depth axis pointing down), reference and nominal paths."""
    figure = Figure(figsize=(7.5, 5.5), layout="constrained")
    FigureCanvasAgg(figure)
    ax = figure.add_subplot(projection="3d")
    longest = max(logs, key=lambda log: log.time[-1])
    ref = longest.reference_pose
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], color="k", linestyle="--", linewidth=1.2, label="reference")
    for index, log in enumerate(logs):
        color = controller_color(log.controller, index)
        ax.plot(log.pose[:, 0], log.pose[:, 1], log.pose[:, 2], color=color, linewidth=1.4, label=run_label(log))
        nominal = nominal_pose(log)
        if nominal is not None:
            ax.plot(nominal[:, 0], nominal[:, 1], nominal[:, 2], color=color, linewidth=0.6, linestyle=":",
                    label=f"{run_label(log)} nominal")
    ax.set_xlabel("x (north) [m]")
    ax.set_ylabel("y (east) [m]")
    ax.set_zlabel("z (depth) [m]")
    ax.invert_zaxis()  # NED: z is depth, drawn downwards
    ax.set_title(f"Trajectories — scenario {scenario.name}")
    axes_legend(ax, loc="upper left")
    return save_figure(figure, path)


def plot_deviation(logs: Sequence[SimulationLog], scenario: Scenario, path: Path) -> Path:
    """Paper Fig. 4: position (m) and attitude (deg) deviations ``η − η_r`` over time."""

    def deviation(log: SimulationLog) -> tuple[np.ndarray, np.ndarray]:
        return log.time, tracking_errors(log)

    return _plot_pose_series(logs, scenario, path, deviation, "e_{name} [{unit}]",
                             "Deviations from the reference (dotted line: start of the tracking phase)",
                             linewidth=1.0, reference_lines=True)


def plot_integral_deviation(logs: Sequence[SimulationLog], scenario: Scenario, path: Path) -> Path:
    """Paper Fig. 5: ``Se(t) = ∫_0^t |e| dτ`` per axis (eq. 40)."""

    def integral(log: SimulationLog) -> tuple[np.ndarray, np.ndarray]:
        errors = tracking_errors(log)
        finite = np.all(np.isfinite(errors), axis=1)
        return log.time[finite], integral_deviation(log.time[finite], errors[finite])

    return _plot_pose_series(logs, scenario, path, integral, "∫|e_{name}|dt [{unit}·s]",
                             "Integral deviations (paper eq. 40)", linewidth=1.1, reference_lines=False)


def _plot_pose_series(
    logs: Sequence[SimulationLog],
    scenario: Scenario,
    path: Path,
    series: Callable[[SimulationLog], tuple[np.ndarray, np.ndarray]],
    ylabel: str,
    title: str,
    linewidth: float,
    reference_lines: bool,
) -> Path:
    """One panel per pose axis ``x, y, z, θ, ψ`` (angles in degrees), one curve per run.

    Parameters
    ----------
    series
        The run's times and its ``(len(times), 5)`` pose-sized values, in SI.
    ylabel
        Panel label, formatted with the axis ``name`` and ``unit``.
    reference_lines
        Draw the zero line and mark the start of the tracking phase on every panel.
    """
    figure, axes = new_figure(5)
    for index, log in enumerate(logs):
        time, values = series(log)
        color = controller_color(log.controller, index)
        for i, (_, _, factor) in enumerate(_POSE_LABELS):
            axes[i].plot(time, values[:, i] * factor, color=color, linewidth=linewidth, label=run_label(log))
    for i, (name, unit, _) in enumerate(_POSE_LABELS):
        axes[i].set_ylabel(ylabel.format(name=name, unit=unit))
        if reference_lines:
            axes[i].axhline(0.0, color="0.3", linewidth=0.5)
        axes[i].grid(alpha=0.3)
        if reference_lines:
            mark_tracking_phase(axes[i], scenario, logs)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title)
    figure_legend(figure, axes[:1])
    return save_figure(figure, path)


def plot_speeds(logs: Sequence[SimulationLog], scenario: Scenario, path: Path) -> Path:
    """Paper Fig. 6: body speeds ``ν`` against the guidance commands ``v_d`` (when logged)."""
    figure, axes = new_figure(5)
    longest = max(logs, key=lambda log: log.time[-1])
    for i in range(5):
        axes[i].plot(longest.time, longest.reference_velocity[:, i], color="k", linewidth=0.8, linestyle="--",
                     label="reference v_r")
    for index, log in enumerate(logs):
        color = controller_color(log.controller, index)
        command = signal(log, "speed_command", 5)
        for i in range(5):
            axes[i].plot(log.time, log.velocity[:, i], color=color, linewidth=1.1, label=run_label(log))
            if command is not None:
                axes[i].plot(log.time, command[:, i], color=color, linewidth=0.8, linestyle=":",
                             label=f"{run_label(log)} command v_d")
    for i, (name, unit) in enumerate(_SPEED_LABELS):
        axes[i].set_ylabel(f"{name} [{unit}]")
        axes[i].grid(alpha=0.3)
        mark_tracking_phase(axes[i], scenario, logs)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("Body speeds (solid), guidance commands v_d (dotted), reference (dashed)")
    figure_legend(figure, axes[:1], columns=3)
    return save_figure(figure, path)


def _inset_window(time: np.ndarray, scenario: Scenario) -> tuple[float, float] | None:
    if len(time) < 4:
        return None
    end = float(time[-1])
    start = min(max(scenario.simulation.tracking_phase_start_s, 0.3 * end), 0.8 * end)
    return start, min(end, start + max(0.1 * end, min(10.0, 0.2 * end)))


def plot_inputs(
    logs: Sequence[SimulationLog], scenario: Scenario, path: Path, synthesis: TubeSynthesis | None = None
) -> Path:
    """Paper Fig. 7: inputs ``τ`` with limits, tightened bounds and the tube band, and an ``F_x`` inset.

    The tube band (tube controllers only: a ``tube_level`` signal or ``rtmpc``/``atmpc``) is
    ``τ̄ ± h`` around the nominal input ``τ̄`` (``nominal_actuation`` signal) with
    ``h`` the rigid tube's input half-width (:func:`input_tube_halfwidth`); a ``tube_level``
    signal, read in rigid-tube units (``s = 1`` is Ω), scales it step by step. Without a synthesis
    result the band and the tightened bounds are omitted.
    """
    figure, axes = new_figure(3, height=2.4)
    limits = scenario.actuators.magnitude()
    for index, log in enumerate(logs):
        color = controller_color(log.controller, index)
        nominal = signal(log, "nominal_actuation", 3)
        level = signal(log, "tube_level", 3)
        for j, (_, _, factor) in enumerate(_INPUT_LABELS):
            axes[j].plot(log.time, log.actuation[:, j] * factor, color=color, linewidth=1.0, label=run_label(log))
            if nominal is None:
                continue
            axes[j].plot(log.time, nominal[:, j] * factor, color=color, linewidth=0.6, linestyle="--",
                         label=f"{run_label(log)} nominal τ̄")
            if synthesis is not None and (level is not None or log.controller in _TUBE_CONTROLLERS):
                width = input_tube_halfwidth(synthesis.channel(_INPUT_CHANNELS[j]))
                scale = np.ones(len(log.time)) if level is None else np.nan_to_num(level[:, j], nan=1.0)
                axes[j].fill_between(log.time, (nominal[:, j] - width * scale) * factor,
                                     (nominal[:, j] + width * scale) * factor, color=color, alpha=0.18,
                                     linewidth=0, label=f"{run_label(log)} tube band")
    for j, (name, unit, factor) in enumerate(_INPUT_LABELS):
        ax = axes[j]
        for sign in (-1.0, 1.0):
            ax.axhline(sign * limits[j] * factor, color="0.2", linestyle="--", linewidth=0.8,
                       label="actuator limit" if sign > 0 else None)
            if synthesis is not None:
                tight = synthesis.channel(_INPUT_CHANNELS[j]).tightening.input_max_tightened
                ax.axhline(sign * tight * factor, color="tab:purple", linestyle="-.", linewidth=0.8,
                           label="tightened bound" if sign > 0 else None)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
        mark_tracking_phase(ax, scenario, logs)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("Control inputs")
    figure_legend(figure, axes, columns=3)
    window = _inset_window(max(logs, key=lambda log: log.time[-1]).time, scenario)
    if window is not None:
        inset = axes[0].inset_axes([0.42, 0.52, 0.3, 0.42])
        values = []
        for index, log in enumerate(logs):
            inside = (log.time >= window[0]) & (log.time <= window[1])
            inset.plot(log.time[inside], log.actuation[inside, 0], color=controller_color(log.controller, index),
                       linewidth=0.9)
            values.append(log.actuation[inside, 0])
        data = np.concatenate(values) if values else np.zeros(1)
        data = data[np.isfinite(data)]
        if data.size:
            pad = max(0.05 * (data.max() - data.min()), 0.05)
            inset.set_ylim(data.min() - pad, data.max() + pad)
        inset.set_xlim(*window)
        inset.tick_params(labelsize=6)
        axes[0].indicate_inset_zoom(inset, edgecolor="0.4")
    return save_figure(figure, path)


def plot_trigger_mode(logs: Sequence[SimulationLog], scenario: Scenario, path: Path) -> Path:
    """The event trigger over time: mode (0 start-up, 1 rigid, 2 adaptive), the surge command change
    ``Δu_s = |u_sd,k − u_sd,k−1|`` against the threshold ``Δū_s`` (when ``speed_command`` is logged),
    and the flexible tube levels (when ``tube_level`` is logged)."""
    with_command = [log for log in logs if signal(log, "speed_command", 5) is not None]
    with_level = [log for log in logs if signal(log, "tube_level", 3) is not None]
    rows = 1 + bool(with_command) + bool(with_level)
    figure, axes = new_figure(rows, height=2.4)
    ax = axes[0]
    plotted = False
    for index, log in enumerate(logs):
        mode = signal(log, "mode")
        if mode is None:
            continue
        offset = 0.06 * (index - 0.5 * (len(logs) - 1))  # keep coincident steps apart
        ax.step(log.time, mode[:, 0] + offset, where="post", color=controller_color(log.controller, index),
                linewidth=1.0, label=run_label(log))
        plotted = True
    ax.set_yticks(list(_MODE_NAMES), list(_MODE_NAMES.values()))
    ax.set_ylim(-0.4, 2.4)
    ax.set_ylabel("mode")
    ax.grid(alpha=0.3)
    ax.set_title("Event-trigger mode")
    if not plotted:
        ax.text(0.5, 0.5, "no controller in these runs logs a mode", ha="center", va="center",
                transform=ax.transAxes, color="0.4")
    row = 1
    if with_command:
        threshold = float(getattr(scenario.controllers, "trigger_surge_step", 0.05))
        for index, log in enumerate(logs):
            command = signal(log, "speed_command", 5)
            if command is None:
                continue
            change = np.abs(np.diff(command[:, 0], prepend=command[0, 0]))
            color = controller_color(log.controller, index)
            axes[row].semilogy(log.time[1:], np.maximum(change[1:], 1e-6), color=color, linewidth=0.8,
                               label=run_label(log))
        axes[row].axhline(threshold, color="k", linestyle="--", linewidth=0.8, label=f"threshold Δū_s = {threshold:g}")
        axes[row].set_ylabel("Δu_s [m/s per step]")
        axes[row].grid(alpha=0.3, which="both")
        row += 1
    if with_level:
        for index, log in enumerate(logs):
            level = signal(log, "tube_level", 3)
            if level is None:
                continue
            color = controller_color(log.controller, index)
            for j, style in enumerate(("-", "--", ":")):
                axes[row].plot(log.time, level[:, j], color=color, linestyle=style, linewidth=0.9,
                               label=f"{run_label(log)} {_INPUT_CHANNELS[j]}")
        axes[row].set_ylabel("tube level s [rigid-tube units]")
        axes[row].grid(alpha=0.3)
    for ax_ in axes:
        mark_tracking_phase(ax_, scenario, logs)
    figure_legend(figure, axes, columns=4)
    axes[-1].set_xlabel("time [s]")
    ax.set_xlim(left=0.0)
    return save_figure(figure, path)



def make_figures(
    logs: Sequence[SimulationLog],
    scenario: Scenario,
    out_dir: Path,
    synthesis: TubeSynthesis | None = None,
) -> list[Path]:
    """Write every figure of a comparison to ``out_dir`` and return the paths.

    Parameters
    ----------
    logs
        One run per controller.
    scenario
        The scenario the runs used (limits, tracking-phase start, name).
    out_dir
        Folder for the PNG files (created).
    synthesis
        The offline tube data; adds the tightened bounds and tube band to Fig. 7 and writes
        ``tube_sets.png``.

    Returns
    -------
    list[Path]
        :data:`FIGURE_NAMES` in ``out_dir``, then ``tube_sets.png`` when a synthesis is given.
    """
    if not logs:
        raise ValueError("make_figures: no logs")
    out_dir = Path(out_dir)
    logs = list(logs)
    paths = [
        plot_trajectory(logs, scenario, out_dir / FIGURE_NAMES[0]),
        plot_deviation(logs, scenario, out_dir / FIGURE_NAMES[1]),
        plot_integral_deviation(logs, scenario, out_dir / FIGURE_NAMES[2]),
        plot_speeds(logs, scenario, out_dir / FIGURE_NAMES[3]),
        plot_inputs(logs, scenario, out_dir / FIGURE_NAMES[4], synthesis),
        plot_trigger_mode(logs, scenario, out_dir / FIGURE_NAMES[5]),
    ]
    if synthesis is not None:
        paths.append(plot_tube_sets(synthesis, out_dir / "tube_sets.png"))
    return paths


def suite_figure(result: dict, path: Path) -> Path:
    """Suite table as grouped bars: steady-phase maximum position deviation per scenario and controller
    (log scale), with the growth ratio printed above each bar."""
    scenarios = list(result["table"])
    controllers = list(result["controllers"])
    figure, axes = new_figure(1, 1, height=3.6, width=8.0)
    ax = axes[0]
    width = 0.8 / max(len(controllers), 1)
    for j, controller in enumerate(controllers):
        xs, heights, growth = [], [], []
        for i, scenario in enumerate(scenarios):
            row = result["table"][scenario].get(controller)
            value = None if row is None else row["steady_max_position_deviation_m"]
            if value is None:
                continue
            xs.append(i + (j - (len(controllers) - 1) / 2) * width)
            heights.append(max(value, 1e-4))
            growth.append(row["position_deviation_growth"])
        ax.bar(xs, heights, width=width * 0.95, color=controller_color(controller, j), label=controller)
        for x, h, g in zip(xs, heights, growth):
            if g is not None:
                ax.text(x, h * 1.08, f"{g:.2f}", ha="center", va="bottom", fontsize=6, rotation=90)
    ax.set_yscale("log")
    ax.set_xticks(range(len(scenarios)))
    ax.set_xticklabels(scenarios, fontsize=8)
    ax.set_ylabel("steady-phase max position deviation (m)")
    ax.set_title(f"Suite '{result['suite']}', {result['duration_s']:.0f} s runs (numbers: growth ratio)", fontsize=9)
    axes_legend(ax, loc="upper left", ncol=len(controllers))
    return save_figure(figure, Path(path))
