"""Figures of merit of one run (SPEC 9 ``metrics.json``) computed from a :class:`SimulationLog`."""

from __future__ import annotations

from typing import Any

import numpy as np

from auv_drake.model.dynamics import wrap_angle
from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog

__all__ = [
    "tracking_errors",
    "deviation_figures",
    "integral_deviation",
    "constraint_figures",
    "compute_metrics",
]

_CHANNEL_ROWS = {"surge": (0,), "heading": (1, 4), "depth": (2, 3)}  # indices into ν = (u, v, w, q, r)
_CHANNEL_INPUT = {"surge": 0, "heading": 1, "depth": 2}
_TOLERANCE = 1e-9

_AXES = ("x", "y", "z", "theta", "psi")


def tracking_errors(log: SimulationLog) -> np.ndarray:
    """``e_η = η − η_r`` per row, angles wrapped to (−π, π] (paper Problem 2)."""
    errors = log.pose - log.reference_pose
    errors[:, 3:] = wrap_angle(errors[:, 3:])
    return errors


def deviation_figures(errors: np.ndarray, time: np.ndarray | None = None) -> dict[str, Any]:
    """Paper Table 5 figures: max Euclidean position error, per-axis maxima, pitch and yaw in degrees
    (and the time of the position maximum when ``time`` is given)."""
    if len(errors) == 0:
        return {}
    position = np.linalg.norm(errors[:, :3], axis=1)
    peak = {} if time is None else {"max_position_deviation_time_s": float(time[int(np.argmax(position))])}
    return {
        "max_position_deviation_m": float(position.max()),
        **peak,
        "max_axis_deviation_m": {a: float(np.abs(errors[:, i]).max()) for i, a in enumerate("xyz")},
        "max_pitch_deviation_deg": float(np.rad2deg(np.abs(errors[:, 3]).max())),
        "max_yaw_deviation_deg": float(np.rad2deg(np.abs(errors[:, 4]).max())),
    }


def integral_deviation(time: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """Paper eq. (40): ``Se(t) = ∫_0^t |e| dτ`` per axis, trapezoidal, as a running array."""
    increments = 0.5 * (np.abs(errors[1:]) + np.abs(errors[:-1])) * np.diff(time)[:, None]
    return np.vstack([np.zeros((1, errors.shape[1])), np.cumsum(increments, axis=0)])


def constraint_figures(log: SimulationLog, scenario: Scenario, synthesis: Any) -> dict[str, Any]:
    """Constraint violations of the actual system, tube containment and trigger counts.

    Steps counted (``controlled`` steps): for ``rtmpc``/``atmpc`` the tube-mode steps (the applied
    ``mode`` signal is rigid or adaptive); for ``mpc``, which has no tube, every step from the first
    time the measured surge speed enters the certified speed range, so the three controllers are
    counted over comparable phases. A step violates

    - *state* when any channel state of the plant leaves its original box (SPEC 6),
    - *input* when the commanded (unsaturated) ``τ`` exceeds the actuator magnitude limits,
    - *rate* when the applied ``τ`` changed by more than the per-step rate limit since the previous step,

    each with a tolerance of 1e-9. Containment per channel is the fraction of tube-mode steps with
    ``z'Pz ≤ γ (1 + 1e-6)`` (the ``tube_level`` signal ``sqrt(z'Pz/γ) ≤ 1``).
    """
    signals = log.signals
    steps = len(log.time)
    mode = signals.get("mode", np.zeros((steps, 1)))[:, 0].round().astype(int)
    velocity = log.velocity
    if log.controller == "mpc" or not np.any(mode > 0):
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

    return {
        "constraint_violations": counts(controlled),
        "constraint_violations_all_steps": counts(np.ones(steps, bool)),
        "controlled_steps": int(controlled.sum()),
        "tube_containment": containment,
        "trigger": {
            "startup_steps": int(np.sum(mode == 0)),
            "rigid_steps": int(np.sum(mode == 1)),
            "adaptive_steps": int(np.sum(mode == 2)),
        },
    }


def compute_metrics(log: SimulationLog, scenario: Scenario, synthesis: Any = None) -> dict[str, Any]:
    """Every SPEC 9 key that applies to this run.

    Controller-specific entries (step times, violations, containment, trigger counts, fallbacks)
    come from ``log.controller_stats`` when the controller provides them.
    """
    errors = tracking_errors(log)
    finite = np.all(np.isfinite(log.state), axis=1)
    integral = integral_deviation(log.time[finite], errors[finite])
    duration = float(log.time[-1] - log.time[0]) if len(log.time) else 0.0
    tracking = log.time >= scenario.simulation.tracking_phase_start_s
    steady = log.time >= scenario.simulation.steady_phase_start_s
    metrics: dict[str, Any] = {
        "controller": log.controller,
        "scenario": log.scenario,
        "duration_s": duration,
        "disturbance_scale": float(log.disturbance_scale),
        "delta_cd": scenario.vehicle.delta_cd,
        **deviation_figures(errors, log.time),
        "integral_deviation": {a: float(integral[-1, i]) for i, a in enumerate(_AXES)},
        "wall_time_s": float(log.wall_time_s),
        "realtime_factor": float(duration / log.wall_time_s) if log.wall_time_s > 0 else None,
        "tracking_phase": {
            "start_s": scenario.simulation.tracking_phase_start_s,
            **deviation_figures(errors[tracking], log.time[tracking]),
        },
        "steady_phase": {
            "start_s": scenario.simulation.steady_phase_start_s,
            **deviation_figures(errors[steady], log.time[steady]),
        },
        "final_state": log.state[-1].tolist(),
        "diverged": bool(not finite.all()),
    }
    metrics.update(log.controller_stats)
    synthesis = synthesis if synthesis is not None else log.synthesis
    if synthesis is not None and log.controller in ("mpc", "rtmpc", "atmpc"):
        metrics.update(constraint_figures(log, scenario, synthesis))
    return metrics
