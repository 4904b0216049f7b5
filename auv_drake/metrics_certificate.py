"""The tube certificate's preconditions on one run (the ``certificate`` and ``certificate_binding``
keys of ``metrics.json``, ``docs/design.md`` §11).

Each fraction is over the tube-mode steps (applied ``mode`` rigid or adaptive); ``None`` when the
run has none (``mpc``, a run that never leaves start-up) or lacks the signal. Preconditions:

- ``speed_range``: the measured surge speed relative to the water (:func:`water_relative_velocity`,
  row ``u``) lies inside the intersection of the heading and depth channels' certified
  ``speed_range``, over which their LDI vertices (eqs. 33–34) and mismatch bounds were computed.
  With speed cells (``docs/design.md`` §11.1) every step is checked against the tubes of the cell
  it ran in (the ``speed_cell`` signal), for this and the following preconditions;
  ``speed_cells`` reports the cells' ranges, their tube steps and the switches between them.
- ``nominal_box`` (per channel): the logged ``nominal_velocity`` rows of the channel lie inside
  the box over which :func:`auv_drake.synthesis.mismatch.additive_bound` bounded the
  ``δ_CD h_c(x̄)`` part: the synthesis' ``nominal_box_lower … nominal_box_upper``, which the
  online OCP keeps the nominal inside in every tube mode (the rigid tightened box of eq. (11),
  ``tightening.state_lower_tightened … state_upper_tightened``, for results without it), to the
  online QPs' feasibility (``SOLUTION_CHECK_TOLERANCE``, 1e-8; so ``nominal_input``).
- ``nominal_input`` (per channel): the logged ``nominal_actuation`` satisfies ``|ū| ≤
  nominal_input_max``, the input bound the same computation covers (``speed_hold`` part), or
  ``input_max_tightened`` for results without it (the flexible rows may give the nominal more
  than the rigid tightening leaves, up to the covered bound).
- ``current_error``: the current error the additive bounds cover (``ChannelTube.current_error_bound``,
  per body component: along ``|e_x|``, across ``|e_y|, |e_z|``) held, with ``e = R(η)ᵀ(V_c − V̂_c)``,
  ``V_c`` the scenario's true current and ``V̂_c`` the estimate the controller used at that
  step (the ``current_estimate`` row before it: the estimate reaches the controller one period
  late; zero without the estimator). Trivially 1 for a run without current and estimate.
- ``model``: whether the true plant lies in the design's model set (the design's data file and
  ``|δ_CD| ≤ δ̄``, :func:`auv_drake.model.plant_model.plant_spec`); ``model_note`` gives the reasons
  when it does not. Without it no bound of the certificate applies to the run (``docs/design.md`` §2.5).
- ``plant_disturbance``: whether the plant's ``τ_d`` is no larger than the design's
  (``plant.disturbance_scale ≤ 1``; ``docs/beyond_the_bound.md``); ``plant_disturbance_note``
  gives the plant's scale (and whether it has its own waveform).
- ``hold_error``: ``None``; ``note`` says why (the sampled-data argument is by simulation).
- ``measurement_error`` (runs on measured states, ``sensors``: ``docs/design.md`` §7.2): the
  certificate is for the true state, the synthesis covers no measurement error, so with sensors
  on this precondition breaks on every step with a nonzero error. Reported: the fraction of
  tube steps on which every channel row of the measured velocity ``ν̂`` was within the sensors'
  stated bound ``3σ + |bias| + |s| |ν|`` of the true ``ν`` (rows of sensors that are off: 0),
  and :func:`measurement_error_figures` (largest error per channel, its ratio to the tube's
  support, the containment of the *true* error ``(ν − ν_c) − x̄`` in ``Ω``). ``None`` for a run
  on the true state.

A tolerance of 1e-9 is applied to every bound.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from auv_drake.metrics_signals import (
    BOUND_CHECK_TOLERANCE,
    CHANNEL_INPUT,
    CHANNEL_ROWS,
    SOLUTION_CHECK_TOLERANCE,
    current_error,
    water_relative_velocity,
)
from auv_drake.model.plant_model import plant_spec
from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog

__all__ = [
    "HOLD_ERROR_NOTE",
    "MEASUREMENT_ERROR_NOTE",
    "certificate_figures",
    "measurement_error_bound",
    "measurement_error_figures",
    "binding_figures",
]

HOLD_ERROR_NOTE = (
    "not computable from the logs: the hold error |K (z(t) - z(t_k))| lives inside the period, the logs "
    "hold only the samples t_k; the sampled-data argument is by simulation "
    "(tests/test_synthesis.py::test_rpi_invariance_by_simulation, docs/design.md section 11)"
)


MEASUREMENT_ERROR_NOTE = (
    "the certificate is for the true state while the controller sees the measurement: the synthesis "
    "covers no measurement error, and the feedback K (x_measured - x_nominal) adds K e to the true "
    "error dynamics; the fraction is of tube steps on which the measured velocity met the sensors' "
    "stated 3-sigma bound, measurement_error.true_containment says whether the true error stayed in "
    "the tube (docs/design.md section 7.2)"
)


def certificate_figures(log: SimulationLog, scenario: Scenario, synthesis: Any, mode: np.ndarray | None = None,
                        velocity: np.ndarray | None = None) -> dict[str, Any]:
    """How often the preconditions of the tube certificate (``docs/design.md`` §11) held in tube mode.

    Each fraction is over the tube-mode steps (applied ``mode`` rigid or adaptive); ``None`` when the
    run has none (``mpc``, a run that never leaves start-up) or lacks the signal. The preconditions
    and how each is checked are listed in the module docstring (:mod:`auv_drake.metrics_certificate`);
    a tolerance of 1e-9 is applied to every bound.

    Parameters
    ----------
    log
        The run.
    scenario
        The scenario it ran (the true current, for the water-relative velocity).
    synthesis
        The offline synthesis the controller used.
    mode
        The applied mode per step; read from ``log.signals["mode"]`` when omitted.
    velocity
        The water-relative body velocity per step; computed when omitted.

    Returns
    -------
    dict
        ``tube_steps``; ``speed_range_m_s`` (the range checked); ``preconditions`` with ``speed_range``,
        ``nominal_box``, ``nominal_input``, ``hold_error`` and ``note``; ``nominal_max_abs`` (per channel,
        the largest ``|x̄|`` per state row and ``|ū|`` over the tube-mode steps, ``None`` without them).
    """
    signals = log.signals
    steps = len(log.time)
    if mode is None:
        mode = signals.get("mode", np.zeros((steps, 1)))[:, 0].round().astype(int)
    if velocity is None:
        velocity = water_relative_velocity(log, scenario)
    tube = np.asarray(mode) > 0
    n_tube = int(tube.sum())
    cell, count, tubes_of = _cell_tubes(log, synthesis)
    ranges = _cell_speed_ranges(tubes_of, count)
    low, high = ranges[cell, 0], ranges[cell, 1]
    speed = velocity[:, 0]
    speed_ok = _tube_fraction((speed >= low - BOUND_CHECK_TOLERANCE) & (speed <= high + BOUND_CHECK_TOLERANCE), tube)
    used = range(ranges.shape[0])
    box, inputs, peaks = _nominal_preconditions(signals, tube, cell, tubes_of, used)
    error = current_error(log, scenario)
    along_bound, across_bound = _covered_current_error(tubes_of, used)
    current_ok = _tube_fraction((np.abs(error[:, 0]) <= along_bound + BOUND_CHECK_TOLERANCE)
                                & np.all(np.abs(error[:, 1:]) <= across_bound + BOUND_CHECK_TOLERANCE, axis=1), tube)
    measurement = measurement_error_figures(log, scenario, tube, cell, tubes_of, velocity)
    preconditions = {
        "speed_range": speed_ok,
        "nominal_box": box,
        "nominal_input": inputs,
        "current_error": current_ok,
        **_model_preconditions(scenario),
        "hold_error": None,
        "measurement_error": None if measurement is None else measurement.pop("fraction"),
        "note": f"hold_error: {HOLD_ERROR_NOTE}" + ("" if measurement is None else
                                                    f" measurement_error: {MEASUREMENT_ERROR_NOTE}"),
    }
    tube_cells = cell[tube]
    return {
        "tube_steps": n_tube,
        "speed_range_m_s": [float(ranges[:, 0].min()), float(ranges[:, 1].max())],
        "speed_cells": {
            "speed_ranges_m_s": ranges.tolist(),
            "tube_steps": [int(np.sum(tube_cells == j)) for j in used],
            "switches": int(np.sum(tube_cells[1:] != tube_cells[:-1])) if n_tube else 0,
        },
        "current_error_bound_m_s": [float(along_bound), float(across_bound)],
        "current_error_max_m_s": (np.abs(error[tube]).max(axis=0).tolist() if n_tube else None),
        "preconditions": preconditions,
        **({} if measurement is None else {"measurement_error": measurement}),
        "nominal_max_abs": peaks,
    }


def _tube_fraction(held: np.ndarray, tube: np.ndarray) -> float | None:
    """The fraction of tube-mode steps on which ``held`` is true; ``None`` without tube-mode steps."""
    return float(np.mean(held[tube])) if int(tube.sum()) else None


def _cell_speed_ranges(tubes_of: Any, count: int) -> np.ndarray:
    """Per speed cell, the intersection of the heading and depth tubes' certified ``speed_range``, (count, 2)."""
    return np.array([[max(tubes_of(j, c).speed_range[0] for c in ("heading", "depth")),
                      min(tubes_of(j, c).speed_range[1] for c in ("heading", "depth"))]
                     for j in range(count)])


def _nominal_preconditions(signals: dict[str, np.ndarray], tube: np.ndarray, cell: np.ndarray, tubes_of: Any,
                           used: range) -> tuple[dict[str, float | None], dict[str, float | None],
                                                 dict[str, dict[str, Any] | None]]:
    """Per channel, the ``nominal_box`` and ``nominal_input`` fractions against the bounds the step's
    cell covers (:func:`_covered_box`), and the peaks of ``nominal_max_abs``."""
    n_tube = int(tube.sum())
    nominal = signals.get("nominal_velocity")
    nominal_input = signals.get("nominal_actuation")
    box: dict[str, float | None] = {}
    inputs: dict[str, float | None] = {}
    peaks: dict[str, dict[str, Any] | None] = {}
    for name, rows in CHANNEL_ROWS.items():
        boxes = [_covered_box(tubes_of(j, name)) for j in used]  # per speed cell: (lower, upper, |ū| bound)
        lower = np.array([b[0] for b in boxes])[cell]
        upper = np.array([b[1] for b in boxes])[cell]
        limit = np.array([b[2] for b in boxes])[cell]
        if nominal is None or not n_tube:
            box[name] = None
            peaks[name] = None
        else:
            values = nominal[:, list(rows)]
            inside = np.all(values >= lower - SOLUTION_CHECK_TOLERANCE, axis=1)
            inside &= np.all(values <= upper + SOLUTION_CHECK_TOLERANCE, axis=1)
            box[name] = _tube_fraction(inside, tube)
            peaks[name] = {"state": np.abs(values[tube]).max(axis=0).tolist()}
        if nominal_input is None or not n_tube:
            inputs[name] = None
        else:
            applied = np.abs(nominal_input[:, CHANNEL_INPUT[name]])
            inputs[name] = _tube_fraction(applied <= limit + SOLUTION_CHECK_TOLERANCE, tube)
            if peaks[name] is not None:
                peaks[name]["input"] = float(applied[tube].max())
    return box, inputs, peaks


def _covered_current_error(tubes_of: Any, used: range) -> tuple[float, float]:
    """The current error (along, across the body) every channel's additive bound covers in every cell
    (``ChannelTube.current_error_bound``; zero for results without it)."""
    bounds = [getattr(tubes_of(j, c), "current_error_bound", (0.0, 0.0)) for c in CHANNEL_ROWS for j in used]
    return min(b[0] for b in bounds), min(b[1] for b in bounds)


def _model_preconditions(scenario: Scenario) -> dict[str, Any]:
    """``model`` and ``model_note`` (the plant inside the design's model set,
    :func:`auv_drake.model.plant_model.plant_spec`), then :func:`_plant_disturbance_precondition`."""
    spec = plant_spec(scenario)
    return {
        "model": not spec.beyond_design,
        "model_note": ("the plant is inside the design's model set" if not spec.beyond_design
                       else "does not hold: " + "; ".join(spec.reasons)),
        **_plant_disturbance_precondition(scenario),
    }


def measurement_error_bound(log: SimulationLog, scenario: Scenario) -> np.ndarray:
    """Per step, the sensors' stated bound on ``|ν̂ − ν|`` (5 columns): DVL rows ``3σ + |s| |ν|``,
    AHRS rate rows ``3σ + |bias|``, zero for the rows of sensors that are off."""
    config = scenario.sensors
    bound = np.zeros((len(log.time), 5))
    if config.dvl.enabled:
        bound[:, :3] = 3.0 * config.dvl.noise_std_m_s + abs(config.dvl.scale_bias) * np.abs(log.velocity[:, :3])
    if config.ahrs.enabled:
        bound[:, 3:] = 3.0 * config.ahrs.noise_std()[2:] + np.abs(config.ahrs.bias()[2:])
    return bound


def measurement_error_figures(log: SimulationLog, scenario: Scenario, tube: np.ndarray, cell: np.ndarray,
                              tubes_of: Any, velocity: np.ndarray) -> dict[str, Any] | None:
    """The measurement error the controller ran on (``signals["measured_state"]`` against the true state).

    Returns ``None`` without the signal. Otherwise ``fraction`` (of tube steps within
    :func:`measurement_error_bound` in every channel row; ``None`` without tube steps), per channel
    ``max`` (largest ``|ν̂_i − ν_i|`` per row over the tube steps), ``tube_ratio`` (that over the
    tube's support ``sqrt(γ (P⁻¹)_ii)`` in the row) and ``true_containment`` (fraction of tube steps
    with the true error ``z = (ν − ν_c) − x̄`` in ``Ω``, against the controller's own measured
    ``tube_containment``), and ``navigation_error_max_m`` (largest ``|p̂ − p|`` over the run, the
    dead-reckoning drift with the depth error).
    """
    measured = log.signals.get("measured_state")
    if measured is None:
        return None
    error = measured[:, 5:] - log.velocity
    within = np.abs(error) <= measurement_error_bound(log, scenario) + BOUND_CHECK_TOLERANCE
    n_tube = int(tube.sum())
    nominal = log.signals.get("nominal_velocity")
    channels: dict[str, Any] = {}
    for name, rows in CHANNEL_ROWS.items():
        rows_l = list(rows)
        if not n_tube:
            channels[name] = {"max": None, "tube_ratio": None, "true_containment": None}
            continue
        peak = np.abs(error[tube][:, rows_l]).max(axis=0)
        supports = np.array([np.sqrt(tubes_of(j, name).gamma * np.diag(np.linalg.inv(tubes_of(j, name).P)))
                             for j in range(int(cell.max()) + 1)])
        ratio = (np.abs(error[:, rows_l]) / supports[cell])[tube].max(axis=0)
        contained = None
        if nominal is not None:
            z = velocity[:, rows_l] - nominal[:, rows_l]
            level = np.array([zk @ tubes_of(int(j), name).P @ zk / tubes_of(int(j), name).gamma
                              for zk, j in zip(z[tube], cell[tube], strict=True)])
            contained = float(np.mean(level <= 1.0 + 1e-6))
        channels[name] = {"max": peak.tolist(), "tube_ratio": ratio.tolist(), "true_containment": contained}
    return {
        "fraction": float(np.mean(np.all(within[tube], axis=1))) if n_tube else None,
        "channels": channels,
        "navigation_error_max_m": float(np.linalg.norm(measured[:, :3] - log.state[:, :3], axis=1).max()),
    }


def _cell_tubes(log: SimulationLog, synthesis: Any) -> tuple[np.ndarray, int, Any]:
    """The speed cell of every step (the ``speed_cell`` signal; zeros without cells), the number of
    cells, and a lookup ``(cell, channel) → ChannelTube`` of the tubes the controller used there
    (``docs/design.md`` §11.1)."""
    steps = len(log.time)
    cells = getattr(synthesis, "speed_cells", ())
    if cells and "speed_cell" in log.signals:
        index = np.clip(np.asarray(log.signals["speed_cell"])[:, 0].round().astype(int), 0, len(cells) - 1)
        return index, len(cells), lambda j, name: synthesis.cell_channel(name, j)
    return np.zeros(steps, dtype=int), 1, lambda j, name: synthesis.channel(name)


def _covered_box(tube: Any) -> tuple[np.ndarray, np.ndarray, float]:
    """The nominal box and input bound the tube's additive bound covers (``nominal_box_*``,
    ``nominal_input_max``), or the rigid tightened box of eq. (11) for results without them."""
    tightening = tube.tightening
    lower = getattr(tube, "nominal_box_lower", None)
    upper = getattr(tube, "nominal_box_upper", None)
    if lower is None or upper is None or np.size(lower) == 0:
        lower, upper = tightening.state_lower_tightened, tightening.state_upper_tightened
    covered = getattr(tube, "nominal_input_max", None)
    limit = float(covered) if covered is not None and float(covered) > 0.0 else float(tightening.input_max_tightened)
    return np.asarray(lower, float), np.asarray(upper, float), limit


def _plant_disturbance_precondition(scenario: Scenario) -> dict[str, Any]:
    """Whether the plant's ``τ_d`` is no larger than the design's (``plant.disturbance_scale ≤ 1``;
    ``docs/beyond_the_bound.md``): beyond it the certificate's bounds are not claims about the run."""
    scale = float(scenario.plant.disturbance_scale)
    holds = scale <= 1.0 + 1e-12
    note = ("the plant's tau_d is the design's" + (f" times {scale:g}" if scale != 1.0 else "") if holds else
            f"does not hold: the plant's tau_d is {scale:g} x the design's (plant.disturbance_scale)")
    if scenario.plant.disturbance is not None:
        note += "; plant.disturbance gives the plant its own waveform and current (not checked against the set)"
    return {"plant_disturbance": holds, "plant_disturbance_note": note}


def binding_figures(synthesis: Any) -> dict[str, dict[str, Any]]:
    """Per channel, what limits the certificate the controller runs (``ChannelTube.binding``).

    For heading and depth with speed cells, the cell with the smallest certified fraction. Each
    entry: ``certified_fraction``, the binding ``row`` and its ``kind`` (state box, input, input
    rate), ``limit`` and ``limit_for_full_bound`` in ``unit``, the largest part of the bound
    (``dominant_part``), the cell's ``speed_range`` and a one-line ``message``.
    """
    out: dict[str, dict[str, Any]] = {}
    cells = tuple(getattr(synthesis, "speed_cells", ()))
    for name in CHANNEL_ROWS:
        tubes = [cell.channel(name) for cell in cells] if cells and name != "surge" else [synthesis.channel(name)]
        tube = min(tubes, key=lambda t: t.certified_fraction)
        binding = dict(getattr(tube, "binding", {}) or {})
        binding.pop("part_shares", None)
        out[name] = {"certified_fraction": float(tube.certified_fraction),
                     "speed_range": [float(v) for v in tube.speed_range], **binding}
    return out
