"""Figures of merit of one run (``metrics.json``) computed from a :class:`SimulationLog`."""

from __future__ import annotations

from typing import Any

import numpy as np

from auv_drake.analysis.path_following import course_aligned, path_following_figures, project_onto_path
from auv_drake.analysis.records import RunMetrics
from auv_drake.model.dynamics import body_current_velocity, pose_derivative, wrap_angle
from auv_drake.model.plant_model import plant_spec
from auv_drake.scenario import Scenario, make_path_shape, plant_disturbance
from auv_drake.simulation import SimulationLog

__all__ = [
    "tracking_errors",
    "course_errors",
    "growth_ratio",
    "water_relative_velocity",
    "current_error",
    "deviation_figures",
    "integral_deviation",
    "constraint_figures",
    "mode_switches",
    "certificate_figures",
    "measurement_error_bound",
    "measurement_error_figures",
    "reference_figures",
    "path_following_metrics",
    "compute_metrics",
    "run_metrics",
]

_CHANNEL_ROWS = {"surge": (0,), "heading": (1, 4), "depth": (2, 3)}  # indices into ν = (u, v, w, q, r)
_CHANNEL_INPUT = {"surge": 0, "heading": 1, "depth": 2}
_TOLERANCE = 1e-9
_TUBE_CONTROLLERS = ("rtmpc", "atmpc")

_AXES = ("x", "y", "z", "theta", "psi")


def tracking_errors(log: SimulationLog) -> np.ndarray:
    """``e_η = η − η_r`` per row, angles wrapped to (−π, π] (paper Problem 2)."""
    errors = log.pose - log.reference_pose
    errors[:, 3:] = wrap_angle(errors[:, 3:])
    return errors


def course_errors(log: SimulationLog) -> np.ndarray:
    """Course deviation ``χ − ψ_r`` per row (rad, wrapped): ``χ = atan2(ẏ, ẋ)`` is the direction of
    the over-ground velocity ``ṗ = R(θ, ψ)(u, v, w)``. Under a current a path follower crabs: its
    yaw differs from the path tangent by the crab angle while its course follows the tangent."""
    rates = np.array([pose_derivative(s[:5], s[5:]) for s in log.state]) if len(log.state) else np.zeros((0, 5))
    course = np.arctan2(rates[:, 1], rates[:, 0])
    return wrap_angle(course - log.reference_pose[:, 4])


def growth_ratio(time: np.ndarray, position_error: np.ndarray) -> float | None:
    """Maximum position error over the last third of the run divided by that over the middle third
    (≤ 1.1: no drift)."""
    if len(time) < 3:
        return None
    t0, t1 = time[0], time[-1]
    third = (t1 - t0) / 3.0
    middle = position_error[(time >= t0 + third) & (time < t0 + 2.0 * third)]
    last = position_error[time >= t0 + 2.0 * third]
    if middle.size == 0 or last.size == 0 or middle.max() <= 0.0:
        return None
    return float(last.max() / middle.max())


def water_relative_velocity(log: SimulationLog, scenario: Scenario) -> np.ndarray:
    """The plant's body velocity relative to the water, ``ν − (R(η)ᵀ V_c, 0, 0)``, with the scenario's
    true current ``V_c``: the velocity the channel state boxes constrain (hydrodynamic sideslip and
    heave, not the drift over ground)."""
    current = np.asarray(plant_disturbance(scenario).current_velocity_m_s, float)
    if not np.any(current):
        return log.velocity
    return np.array([s[5:] - body_current_velocity(s[:5], current) for s in log.state])


def current_error(log: SimulationLog, scenario: Scenario) -> np.ndarray:
    """Per step, the body-frame error ``R(η)ᵀ(V_c − V̂_c)`` (3 columns) of the current estimate the
    controller used at that step against the scenario's true current ``V_c``.

    The estimate reaches the controller one period late (``auv_drake.simulation``), so step ``k``
    uses row ``k − 1`` of ``signals["current_estimate"]`` (row 0 at step 0); without the signal the
    estimate is zero (the controller runs on ground-relative velocities).
    """
    true = np.asarray(plant_disturbance(scenario).current_velocity_m_s, float)
    estimate = log.signals.get("current_estimate")
    if estimate is None:
        used = np.zeros((len(log.time), 3))
    else:
        used = np.vstack([estimate[:1], estimate[:-1]])
    if not np.any(true) and not np.any(used):
        return np.zeros((len(log.time), 3))
    return np.array([body_current_velocity(s[:5], true - e)[:3] for s, e in zip(log.state, used)])


def deviation_figures(errors: np.ndarray, time: np.ndarray | None = None,
                      course: np.ndarray | None = None) -> dict[str, Any]:
    """Paper Table 5 figures: max Euclidean position error, per-axis maxima, pitch and yaw in degrees
    (and the time of the position maximum when ``time`` is given, the course deviation when
    ``course`` is)."""
    if len(errors) == 0:
        return {}
    position = np.linalg.norm(errors[:, :3], axis=1)
    peak = {} if time is None else {"max_position_deviation_time_s": float(time[int(np.argmax(position))])}
    figures = {
        "max_position_deviation_m": float(position.max()),
        **peak,
        "max_axis_deviation_m": {a: float(np.abs(errors[:, i]).max()) for i, a in enumerate("xyz")},
        "max_pitch_deviation_deg": float(np.rad2deg(np.abs(errors[:, 3]).max())),
        "max_yaw_deviation_deg": float(np.rad2deg(np.abs(errors[:, 4]).max())),
    }
    if course is not None:
        figures["max_course_deviation_deg"] = float(np.rad2deg(np.abs(course).max()))
    return figures


def integral_deviation(time: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """Paper eq. (40): ``Se(t) = ∫_0^t |e| dτ`` per axis, trapezoidal, as a running array."""
    increments = 0.5 * (np.abs(errors[1:]) + np.abs(errors[:-1])) * np.diff(time)[:, None]
    return np.vstack([np.zeros((1, errors.shape[1])), np.cumsum(increments, axis=0)])


def constraint_figures(log: SimulationLog, scenario: Scenario, synthesis: Any) -> dict[str, Any]:
    """Constraint violations of the actual system, tube containment and trigger counts.

    Steps counted (``controlled`` steps): for ``rtmpc``/``atmpc`` the tube-mode steps (the applied
    ``mode`` signal is rigid or adaptive; none when the tube never engaged, whose steps are in the
    ``all_steps`` figures); for ``mpc`` and ``ilos-pid``, which have no tube, every step from the
    first time the measured surge speed enters the certified speed range, so the controllers are
    counted over comparable phases. A step violates

    - *state* when any channel state of the plant leaves its original box (``docs/design.md`` §4),
    - *input* when the commanded (unsaturated) ``τ`` exceeds the actuator magnitude limits,
    - *rate* when the applied ``τ`` changed by more than the per-step rate limit since the previous step,

    each with a tolerance of 1e-9. Containment per channel is the fraction of tube-mode steps with
    ``z'Pz ≤ γ (1 + 1e-6)`` (the ``tube_level`` signal ``sqrt(z'Pz/γ) ≤ 1``).

    ``trigger`` also counts the mode changes between rigid (1) and adaptive (2) after start-up:
    ``switches_to_adaptive`` (1 → 2 between consecutive steps), ``switches_to_rigid`` (2 → 1) and
    their sum ``switches``; a change from or to start-up (0) is not a switch.

    ``certificate`` (see :func:`certificate_figures`) reports, per precondition of the tube
    certificate (``docs/design.md`` §11), the fraction of tube-mode steps on which it held.

    Start-up can keep the state box only if it starts inside it: a vehicle released across a current
    starts with the current's sideslip through the water (``line-cross-current``: ``|v_r| = 0.1`` m/s
    against the box's 0.07). ``initial_state_in_box`` says whether the first row's water-relative
    state is inside every channel's box, ``box_entry_time_s`` when it first is, and
    ``constraint_violations_after_box_entry`` counts from that step on (equal to the all-steps
    counts when the run starts inside).

    Parameters
    ----------
    log
        The run.
    scenario
        The scenario it ran (actuator limits, the true current for the water-relative velocity).
    synthesis
        The offline synthesis the controller used (``TubeSynthesis``).

    Returns
    -------
    dict
        ``constraint_violations``, ``constraint_violations_all_steps``, ``initial_state_in_box``,
        ``box_entry_time_s``, ``constraint_violations_after_box_entry``, ``controlled_steps``,
        ``tube_containment``, ``trigger``, ``certificate``.
    """
    signals = log.signals
    steps = len(log.time)
    mode = signals.get("mode", np.zeros((steps, 1)))[:, 0].round().astype(int)
    velocity = water_relative_velocity(log, scenario)
    if log.controller not in _TUBE_CONTROLLERS:
        low, high = (
            max(synthesis.channel(c).speed_range[0] for c in _CHANNEL_ROWS),
            min(synthesis.channel(c).speed_range[1] for c in _CHANNEL_ROWS),
        )
        inside = (velocity[:, 0] >= low) & (velocity[:, 0] <= high)
        first = int(np.argmax(inside)) if inside.any() else steps
        controlled = np.arange(steps) >= first
    else:
        controlled = mode > 0
    state_bad = np.zeros(steps, bool)
    for name, rows in _CHANNEL_ROWS.items():
        tightening = synthesis.channel(name).tightening
        values = velocity[:, list(rows)]
        state_bad |= np.any(values < np.asarray(tightening.state_lower) - _TOLERANCE, axis=1)
        state_bad |= np.any(values > np.asarray(tightening.state_upper) + _TOLERANCE, axis=1)
    command = signals.get("unsaturated_actuation", log.actuation)
    input_bad = np.any(np.abs(command) > scenario.actuators.magnitude() + _TOLERANCE, axis=1)
    rate = np.vstack([np.zeros((1, 3)), np.abs(np.diff(log.actuation, axis=0))])
    rate_bad = np.any(rate > scenario.actuators.rate_per_step() + _TOLERANCE, axis=1)
    tube_steps = mode > 0
    containment: dict[str, float | None] = {}
    if "tube_level" in signals and tube_steps.any():
        levels = signals["tube_level"][tube_steps]
        for j, name in enumerate(_CHANNEL_ROWS):
            containment[name] = float(np.mean(levels[:, j] <= 1.0 + 1e-6))
    else:
        containment = {name: None for name in _CHANNEL_ROWS}

    def counts(mask: np.ndarray) -> dict[str, int]:
        return {
            "state": int(np.sum(state_bad & mask)),
            "input": int(np.sum(input_bad & mask)),
            "rate": int(np.sum(rate_bad & mask)),
        }

    # start-up can only be asked to keep a box it starts in: count from the first in-box step
    entered = int(np.argmax(~state_bad)) if np.any(~state_bad) else steps
    return {
        "constraint_violations": counts(controlled),
        "constraint_violations_all_steps": counts(np.ones(steps, bool)),
        "initial_state_in_box": bool(steps and not state_bad[0]),
        "box_entry_time_s": float(log.time[entered]) if entered < steps else None,
        "constraint_violations_after_box_entry": counts(np.arange(steps) >= entered),
        "controlled_steps": int(controlled.sum()),
        "tube_containment": containment,
        "trigger": {
            "startup_steps": int(np.sum(mode == 0)),
            "rigid_steps": int(np.sum(mode == 1)),
            "adaptive_steps": int(np.sum(mode == 2)),
            **mode_switches(mode),
        },
        "certificate": certificate_figures(log, scenario, synthesis, mode, velocity),
    }


def mode_switches(mode: np.ndarray) -> dict[str, int]:
    """Mode changes between rigid (1) and adaptive (2) on consecutive steps.

    Parameters
    ----------
    mode
        The applied mode per step (0 start-up, 1 rigid, 2 adaptive), as integers.

    Returns
    -------
    dict
        ``switches_to_adaptive`` (1 → 2), ``switches_to_rigid`` (2 → 1) and their sum ``switches``.
        A change from or to start-up (0) is not counted.
    """
    mode = np.asarray(mode).astype(int).ravel()
    before, after = mode[:-1], mode[1:]
    to_adaptive = int(np.sum((before == 1) & (after == 2)))
    to_rigid = int(np.sum((before == 2) & (after == 1)))
    return {"switches": to_adaptive + to_rigid, "switches_to_rigid": to_rigid, "switches_to_adaptive": to_adaptive}


HOLD_ERROR_NOTE = (
    "not computable from the logs: the hold error |K (z(t) - z(t_k))| lives inside the period, the logs "
    "hold only the samples t_k; the sampled-data argument is by simulation "
    "(tests/test_synthesis.py::test_rpi_invariance_by_simulation, docs/design.md section 11)"
)


def certificate_figures(log: SimulationLog, scenario: Scenario, synthesis: Any, mode: np.ndarray | None = None,
                        velocity: np.ndarray | None = None) -> dict[str, Any]:
    """How often the preconditions of the tube certificate (``docs/design.md`` §11) held in tube mode.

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
      ``tightening.state_lower_tightened … state_upper_tightened``, for results without it).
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
    ranges = np.array([[max(tubes_of(j, c).speed_range[0] for c in ("heading", "depth")),
                        min(tubes_of(j, c).speed_range[1] for c in ("heading", "depth"))]
                       for j in range(count)])
    low, high = ranges[cell, 0], ranges[cell, 1]

    def fraction(held: np.ndarray) -> float | None:
        return float(np.mean(held[tube])) if n_tube else None

    speed = velocity[:, 0]
    speed_ok = fraction((speed >= low - _TOLERANCE) & (speed <= high + _TOLERANCE))
    nominal = signals.get("nominal_velocity")
    nominal_input = signals.get("nominal_actuation")
    box: dict[str, float | None] = {}
    inputs: dict[str, float | None] = {}
    peaks: dict[str, dict[str, Any] | None] = {}
    used = range(ranges.shape[0])
    for name, rows in _CHANNEL_ROWS.items():
        boxes = [_covered_box(tubes_of(j, name)) for j in used]  # per speed cell: (lower, upper, |ū| bound)
        lower = np.array([b[0] for b in boxes])[cell]
        upper = np.array([b[1] for b in boxes])[cell]
        limit = np.array([b[2] for b in boxes])[cell]
        if nominal is None or not n_tube:
            box[name] = None
            peaks[name] = None
        else:
            values = nominal[:, list(rows)]
            inside = np.all(values >= lower - _TOLERANCE, axis=1)
            inside &= np.all(values <= upper + _TOLERANCE, axis=1)
            box[name] = fraction(inside)
            peaks[name] = {"state": np.abs(values[tube]).max(axis=0).tolist()}
        if nominal_input is None or not n_tube:
            inputs[name] = None
        else:
            applied = np.abs(nominal_input[:, _CHANNEL_INPUT[name]])
            inputs[name] = fraction(applied <= limit + _TOLERANCE)
            if peaks[name] is not None:
                peaks[name]["input"] = float(applied[tube].max())
    error = current_error(log, scenario)
    bounds = [getattr(tubes_of(j, c), "current_error_bound", (0.0, 0.0)) for c in _CHANNEL_ROWS for j in used]
    along_bound, across_bound = min(b[0] for b in bounds), min(b[1] for b in bounds)
    current_ok = fraction((np.abs(error[:, 0]) <= along_bound + _TOLERANCE)
                          & np.all(np.abs(error[:, 1:]) <= across_bound + _TOLERANCE, axis=1))
    measurement = measurement_error_figures(log, scenario, tube, cell, tubes_of, velocity)
    tube_cells = cell[tube]
    spec = plant_spec(scenario)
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
        "preconditions": {
            "speed_range": speed_ok,
            "nominal_box": box,
            "nominal_input": inputs,
            "current_error": current_ok,
            "model": not spec.beyond_design,
            "model_note": ("the plant is inside the design's model set" if not spec.beyond_design
                           else "does not hold: " + "; ".join(spec.reasons)),
            **_plant_disturbance_precondition(scenario),
            "hold_error": None,
            "measurement_error": None if measurement is None else measurement.pop("fraction"),
            "note": f"hold_error: {HOLD_ERROR_NOTE}" + ("" if measurement is None else
                                                        f" measurement_error: {MEASUREMENT_ERROR_NOTE}"),
        },
        **({} if measurement is None else {"measurement_error": measurement}),
        "nominal_max_abs": peaks,
    }


MEASUREMENT_ERROR_NOTE = (
    "the certificate is for the true state while the controller sees the measurement: the synthesis "
    "covers no measurement error, and the feedback K (x_measured - x_nominal) adds K e to the true "
    "error dynamics; the fraction is of tube steps on which the measured velocity met the sensors' "
    "stated 3-sigma bound, measurement_error.true_containment says whether the true error stayed in "
    "the tube (docs/design.md section 7.2)"
)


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
    within = np.abs(error) <= measurement_error_bound(log, scenario) + _TOLERANCE
    n_tube = int(tube.sum())
    nominal = log.signals.get("nominal_velocity")
    channels: dict[str, Any] = {}
    for name, rows in _CHANNEL_ROWS.items():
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


def reference_figures(log: SimulationLog) -> dict[str, float | None]:
    """What the reference asks of the vehicle, from the logged ``reference_velocity``
    ``v_r = (u_sr, 0, 0, q_r, r_r)``.

    Parameters
    ----------
    log
        The run.

    Returns
    -------
    dict
        ``max_yaw_rate_rad_s`` (``max |r_r|``), ``max_pitch_rate_rad_s`` (``max |q_r|``),
        ``min_surge_speed_m_s`` and ``max_surge_speed_m_s`` (``u_sr``); ``None`` for an empty log.
    """
    velocity = np.asarray(log.reference_velocity, float)
    if velocity.size == 0:
        return {"max_yaw_rate_rad_s": None, "max_pitch_rate_rad_s": None, "min_surge_speed_m_s": None,
                "max_surge_speed_m_s": None}
    return {
        "max_yaw_rate_rad_s": float(np.abs(velocity[:, 4]).max()),
        "max_pitch_rate_rad_s": float(np.abs(velocity[:, 3]).max()),
        "min_surge_speed_m_s": float(velocity[:, 0].min()),
        "max_surge_speed_m_s": float(velocity[:, 0].max()),
    }


def path_following_metrics(log: SimulationLog, scenario: Scenario) -> dict[str, Any]:
    """The ``path_following`` block: cross-track distance to the path's geometry and along-track lag
    (``docs/metrics.md``), beside the timed deviation of the other figures.

    The vehicle position of every logged row is projected onto the scenario's reference curve
    (:func:`auv_drake.analysis.path_following.project_onto_path`); acquisition, steady phase and
    lost path use the thresholds of ``scenario.simulation``.

    Parameters
    ----------
    log
        The run.
    scenario
        The scenario it ran (the reference shape and the thresholds).

    Returns
    -------
    dict
        ``acquisition_threshold_m``, ``acquisition_time_s``, ``steady_start_s``,
        ``cross_track_max_after_acquisition_m``, ``cross_track_steady_max_m``,
        ``cross_track_steady_rms_m``, ``along_track_lag_steady_max_m``, ``along_track_lag_final_m``,
        ``along_track_lag_at_tracking_start_m``, ``lost_path``.
    """
    sim = scenario.simulation
    shape = make_path_shape(scenario.reference)
    projection = project_onto_path(shape, log.time, log.pose[:, :3])
    return path_following_figures(
        log.time, projection.cross_track_m, projection.along_track_lag_m,
        acquisition_threshold_m=sim.acquisition_threshold_m,
        steady_after_acquisition_s=sim.steady_after_acquisition_s,
        lost_path_cross_track_m=sim.lost_path_cross_track_m,
        tracking_phase_start_s=sim.tracking_phase_start_s,
        aligned=course_aligned(shape, projection, log.pose[:, :3], sim.reached_course_error_max_deg),
    ).to_dict()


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


def run_metrics(log: SimulationLog, scenario: Scenario, synthesis: Any = None) -> RunMetrics:
    """The run's metrics as a typed record (:class:`auv_drake.analysis.records.RunMetrics`), whose
    ``to_json_dict()`` is ``metrics.json`` (:func:`compute_metrics`)."""
    return RunMetrics.from_json_dict(_metric_figures(log, scenario, synthesis))


def compute_metrics(log: SimulationLog, scenario: Scenario, synthesis: Any = None) -> dict[str, Any]:
    """Every ``metrics.json`` key that applies to this run, as plain data
    (``run_metrics(log, scenario, synthesis).to_json_dict()``; see :func:`_metric_figures`)."""
    return run_metrics(log, scenario, synthesis).to_json_dict()


def _metric_figures(log: SimulationLog, scenario: Scenario, synthesis: Any = None) -> dict[str, Any]:
    """Every ``metrics.json`` key that applies to this run.

    Controller-specific entries (step times, violations, containment, trigger counts, fallbacks)
    come from ``log.controller_stats`` when the controller provides them. ``delta_cd`` is the true
    plant's; ``plant`` (:meth:`auv_drake.model.plant_model.PlantSpec.to_dict`) names the plant's data
    file and ``δ_CD``, the design's data file and ``δ̄``, and ``beyond_design`` with its ``reasons``.
    """
    errors = tracking_errors(log)
    finite = np.all(np.isfinite(log.state), axis=1)
    course = course_errors(log)
    integral = integral_deviation(log.time[finite], errors[finite])
    duration = float(log.time[-1] - log.time[0]) if len(log.time) else 0.0
    tracking = log.time >= scenario.simulation.tracking_phase_start_s
    steady = log.time >= scenario.simulation.steady_phase_start_s
    metrics: dict[str, Any] = {
        "controller": log.controller,
        "scenario": log.scenario,
        "duration_s": duration,
        "disturbance_scale": float(log.disturbance_scale),
        "delta_cd": plant_spec(scenario).delta_cd,
        **deviation_figures(errors, log.time, course),
        "position_deviation_growth": growth_ratio(log.time, np.linalg.norm(errors[:, :3], axis=1)),
        "integral_deviation": {a: float(integral[-1, i]) for i, a in enumerate(_AXES)},
        "wall_time_s": float(log.wall_time_s),
        "realtime_factor": float(duration / log.wall_time_s) if log.wall_time_s > 0 else None,
        "tracking_phase": {
            "start_s": scenario.simulation.tracking_phase_start_s,
            **deviation_figures(errors[tracking], log.time[tracking], course[tracking]),
        },
        "steady_phase": {
            "start_s": scenario.simulation.steady_phase_start_s,
            **deviation_figures(errors[steady], log.time[steady], course[steady]),
        },
        "path_following": path_following_metrics(log, scenario),
        "reference": reference_figures(log),
        "final_state": log.state[-1].tolist(),
        "diverged": bool(not finite.all()),
        "plant": {**plant_spec(scenario).to_dict(), "disturbance_scale": float(scenario.plant.disturbance_scale)},
    }
    metrics.update(log.controller_stats)
    synthesis = synthesis if synthesis is not None else log.synthesis
    if synthesis is not None and log.controller in ("mpc", "rtmpc", "atmpc"):
        metrics.update(constraint_figures(log, scenario, synthesis))
    if log.controller in _TUBE_CONTROLLERS and hasattr(synthesis, "certified_fractions"):  # a TubeSynthesis
        metrics["certificate_binding"] = binding_figures(synthesis)
        metrics["design"] = dict(getattr(synthesis, "design", {}))
    return metrics


def binding_figures(synthesis: Any) -> dict[str, dict[str, Any]]:
    """Per channel, what limits the certificate the controller runs (``ChannelTube.binding``).

    For heading and depth with speed cells, the cell with the smallest certified fraction. Each
    entry: ``certified_fraction``, the binding ``row`` and its ``kind`` (state box, input, input
    rate), ``limit`` and ``limit_for_full_bound`` in ``unit``, the largest part of the bound
    (``dominant_part``), the cell's ``speed_range`` and a one-line ``message``.
    """
    out: dict[str, dict[str, Any]] = {}
    cells = tuple(getattr(synthesis, "speed_cells", ()))
    for name in _CHANNEL_ROWS:
        tubes = [cell.channel(name) for cell in cells] if cells and name != "surge" else [synthesis.channel(name)]
        tube = min(tubes, key=lambda t: t.certified_fraction)
        binding = dict(getattr(tube, "binding", {}) or {})
        binding.pop("part_shares", None)
        out[name] = {"certified_fraction": float(tube.certified_fraction),
                     "speed_range": [float(v) for v in tube.speed_range], **binding}
    return out
