"""Figures of merit of one run (``metrics.json``) computed from a :class:`SimulationLog`.

This module holds the tracking figures (the timed deviation of paper Table 5, eq. (40)'s integral
deviation, the reference's demands, the path-following block) and assembles ``metrics.json``;
the constraint and trigger figures are computed by :mod:`auv_drake.metrics_constraints`, the
certificate's preconditions by :mod:`auv_drake.metrics_certificate`, on the signals of
:mod:`auv_drake.metrics_signals`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from auv_drake.analysis.path_following import course_aligned, path_following_figures
from auv_drake.analysis.path_projection import project_onto_path
from auv_drake.analysis.records import RunMetrics
from auv_drake.metrics_certificate import binding_figures
from auv_drake.metrics_constraints import TUBE_CONTROLLERS, constraint_figures
from auv_drake.model.dynamics import pose_derivative, wrap_angle
from auv_drake.model.plant_model import plant_spec
from auv_drake.scenario import Scenario, make_path_shape
from auv_drake.simulation import SimulationLog

__all__ = [
    "tracking_errors",
    "course_errors",
    "growth_ratio",
    "deviation_figures",
    "integral_deviation",
    "reference_figures",
    "path_following_metrics",
    "compute_metrics",
    "run_metrics",
]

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
    (:func:`auv_drake.analysis.path_projection.project_onto_path`); acquisition, steady phase and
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
    if log.controller in TUBE_CONTROLLERS and hasattr(synthesis, "certified_fractions"):  # a TubeSynthesis
        metrics["certificate_binding"] = binding_figures(synthesis)
        metrics["design"] = dict(getattr(synthesis, "design", {}))
    return metrics


