"""Figures of merit of one run (SPEC 9 ``metrics.json``) computed from a :class:`SimulationLog`."""

from __future__ import annotations

from typing import Any

import numpy as np

from auv_drake.model.dynamics import wrap_angle
from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog

__all__ = ["tracking_errors", "deviation_figures", "integral_deviation", "compute_metrics"]

_AXES = ("x", "y", "z", "theta", "psi")


def tracking_errors(log: SimulationLog) -> np.ndarray:
    """``e_η = η − η_r`` per row, angles wrapped to (−π, π] (paper Problem 2)."""
    errors = log.pose - log.reference_pose
    errors[:, 3:] = wrap_angle(errors[:, 3:])
    return errors


def deviation_figures(errors: np.ndarray) -> dict[str, Any]:
    """Paper Table 5 figures: max Euclidean position error, per-axis maxima, pitch and yaw in degrees."""
    if len(errors) == 0:
        return {}
    position = np.linalg.norm(errors[:, :3], axis=1)
    return {
        "max_position_deviation_m": float(position.max()),
        "max_axis_deviation_m": {a: float(np.abs(errors[:, i]).max()) for i, a in enumerate("xyz")},
        "max_pitch_deviation_deg": float(np.rad2deg(np.abs(errors[:, 3]).max())),
        "max_yaw_deviation_deg": float(np.rad2deg(np.abs(errors[:, 4]).max())),
    }


def integral_deviation(time: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """Paper eq. (40): ``Se(t) = ∫_0^t |e| dτ`` per axis, trapezoidal, as a running array."""
    increments = 0.5 * (np.abs(errors[1:]) + np.abs(errors[:-1])) * np.diff(time)[:, None]
    return np.vstack([np.zeros((1, errors.shape[1])), np.cumsum(increments, axis=0)])


def compute_metrics(log: SimulationLog, scenario: Scenario) -> dict[str, Any]:
    """Every SPEC 9 key that applies to this run.

    Controller-specific entries (step times, violations, containment, trigger counts, fallbacks)
    come from ``log.controller_stats`` when the controller provides them.
    """
    errors = tracking_errors(log)
    finite = np.all(np.isfinite(log.state), axis=1)
    integral = integral_deviation(log.time[finite], errors[finite])
    duration = float(log.time[-1] - log.time[0]) if len(log.time) else 0.0
    tracking = log.time >= scenario.simulation.tracking_phase_start_s
    metrics: dict[str, Any] = {
        "controller": log.controller,
        "scenario": log.scenario,
        "duration_s": duration,
        **deviation_figures(errors),
        "integral_deviation": {a: float(integral[-1, i]) for i, a in enumerate(_AXES)},
        "wall_time_s": float(log.wall_time_s),
        "realtime_factor": float(duration / log.wall_time_s) if log.wall_time_s > 0 else None,
        "tracking_phase": {
            "start_s": scenario.simulation.tracking_phase_start_s,
            **deviation_figures(errors[tracking]),
        },
        "final_state": log.state[-1].tolist(),
        "diverged": bool(not finite.all()),
    }
    metrics.update(log.controller_stats)
    return metrics
