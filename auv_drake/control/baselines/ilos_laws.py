"""The laws of the ``ilos-pid`` baseline as functions: path-frame errors, integral LOS, rate commands.

- :func:`path_frame_errors`: the position error ``e = R_pᵀ (p − p_r)`` of the vehicle in the path
  frame ``R_p = R_z(ψ_r) R_y(θ_r)`` of the timed reference point, and its rate;
- :func:`ilos_angle`, :func:`ilos_integral_rate`, :func:`ilos_angle_rate`: the integral LOS law
  (Børhaug, Pavlov & Pettersen 2008, eqs. (9)–(10); Fossen 2021, eqs. (12.108)–(12.109)), its
  integrator and its time derivative;
- :func:`rate_command`: a PD law written as a bounded rate command;
- :func:`steady_turn_feedforward`: the nominal model's steady-turn rudder and sway;
- :func:`rate_limited`: the actuators' magnitude and per-step rate limits;
- :func:`current_feedforward`: the water-relative surge and the drift of an estimated current.

:class:`~auv_drake.control.baselines.ilos_pid.IlosPid` composes them with its memory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_drake.model.dynamics import rotation_earth_from_body
from auv_drake.model.vehicle import VehicleParameters

__all__ = [
    "PathErrors",
    "path_frame_rotation",
    "path_frame_errors",
    "ilos_angle",
    "ilos_integral_rate",
    "ilos_angle_rate",
    "rate_command",
    "steady_turn_feedforward",
    "rate_limited",
    "current_feedforward",
]


@dataclass(frozen=True)
class PathErrors:
    """Position error of the vehicle in the path frame of the timed reference point, and its rate.

    ``error`` = ``(e_x, e_y, e_z)``: along-track, cross-track (starboard positive), vertical
    (down positive), in m; ``rate`` its time derivative (m/s).
    """

    error: np.ndarray
    rate: np.ndarray


def path_frame_rotation(theta_r: float, psi_r: float) -> np.ndarray:
    """``R_p = R_z(ψ_r) R_y(θ_r)``: columns are the path tangent, the horizontal normal and the binormal."""
    return rotation_earth_from_body(theta_r, psi_r)


def path_frame_errors(state: np.ndarray, reference_pose: np.ndarray, reference_velocity: np.ndarray) -> PathErrors:
    """Along-track, cross-track and vertical errors to the timed reference point, with their rates.

    Parameters
    ----------
    state
        Measured ``(η, ν)`` (10); ``ν`` is the over-ground body velocity.
    reference_pose
        ``η_r = (x_r, y_r, z_r, θ_r, ψ_r)`` at the current time.
    reference_velocity
        ``v_r = (u_sr, 0, 0, q_r, r_r)``: ``u_sr`` is the speed of ``p_r`` along the tangent.

    Returns
    -------
    PathErrors
        ``e = R_pᵀ (p − p_r)`` and ``ė = R_pᵀ (ṗ − u_sr t_p) − ω_p × e`` (module docstring).
    """
    theta_r, psi_r = reference_pose[3], reference_pose[4]
    rot = path_frame_rotation(theta_r, psi_r)
    error = rot.T @ (state[:3] - reference_pose[:3])
    ground_velocity = rotation_earth_from_body(state[3], state[4]) @ state[5:8]
    psi_rate = reference_velocity[4] / np.cos(theta_r)
    omega = np.array([-np.sin(theta_r) * psi_rate, reference_velocity[3], np.cos(theta_r) * psi_rate])
    rate = rot.T @ ground_velocity - np.array([reference_velocity[0], 0.0, 0.0]) - np.cross(omega, error)
    return PathErrors(error=error, rate=rate)


def ilos_angle(error: float, integral: float, lookahead: float, gain: float, limit: float = np.pi / 2) -> float:
    """The LOS correction ``atan((e + κ e_int) / Δ)`` (Børhaug et al. 2008, eq. 9; subtracted from ψ_r),
    clipped to ``±limit`` (the largest approach angle).

    Parameters
    ----------
    error
        Cross-track (or vertical) error ``e`` (m).
    integral
        Integral state ``e_int`` (s).
    lookahead
        Look-ahead distance ``Δ`` (m).
    gain
        Integral gain ``κ`` (m/s).
    limit
        Largest approach angle (rad); ``π/2`` leaves the law unclipped.
    """
    return float(np.clip(np.arctan((error + gain * integral) / lookahead), -limit, limit))


def ilos_integral_rate(error: float, integral: float, lookahead: float, gain: float) -> float:
    """``ė_int = Δ e / ((e + κ e_int)² + Δ²)`` (Børhaug et al. 2008, eq. 10)."""
    shifted = error + gain * integral
    return float(lookahead * error / (shifted * shifted + lookahead * lookahead))


def ilos_angle_rate(
    error: float, error_rate: float, integral: float, lookahead: float, gain: float, limit: float = np.pi / 2
) -> float:
    """Time derivative of :func:`ilos_angle` along ``ė`` and the integrator's own rate (0 when clipped)."""
    shifted = error + gain * integral
    if abs(np.arctan(shifted / lookahead)) >= limit:
        return 0.0
    shifted_rate = error_rate + gain * ilos_integral_rate(error, integral, lookahead, gain)
    return float(lookahead * shifted_rate / (lookahead * lookahead + shifted * shifted))


def rate_command(rate_d: float, error: float, kp: float, kd: float, rate_max: float) -> tuple[float, bool]:
    """The PD part ``k_p e + k_d (ω − ω_d)`` written as ``k_d (ω − ω_c)`` with the rate command
    ``ω_c = sat(ω_d − (k_p / k_d) e, ±ω_max)``; returns ``(ω_c, clipped)``.

    Identical to the PD law while ``|ω_c| < ω_max``; beyond it the commanded turn (or pitch) rate is
    bounded, so a large heading error does not drive the fin from stop to stop into a limit cycle.
    """
    raw = rate_d - kp / kd * error
    clipped = float(np.clip(raw, -rate_max, rate_max))
    return clipped, bool(abs(raw) > rate_max)


def steady_turn_feedforward(vehicle: VehicleParameters, surge: float, yaw_rate: float) -> tuple[float, float]:
    """Rudder and sway speed of a steady turn of the nominal model (linear lift terms only).

    Solves the sway and yaw equations of the nominal model with ``v̇ = ṙ = 0``::

        Y_uv u v + (Y_ur − m) u r + Y_uuδr u² δ_r = 0
        N_uv u v +  N_ur u r      + N_uuδr u² δ_r = 0

    for ``(v, δ_r)`` at the given ``(u, r)``.

    Returns
    -------
    tuple
        ``(δ_r, v)`` in rad and m/s; both are zero at ``u = 0``.
    """
    if surge <= 0.0:
        return 0.0, 0.0
    p = vehicle
    matrix = np.array([[p.Y_uv, p.Y_uudr * surge], [p.N_uv, p.N_uudr * surge]])
    rhs = -yaw_rate * np.array([p.Y_ur - p.mass, p.N_ur])
    sway, rudder = np.linalg.solve(matrix, rhs)
    return float(rudder), float(sway)


def rate_limited(command: np.ndarray, previous: np.ndarray, magnitude: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """``clip(previous + clip(command − previous, ±rate), ±magnitude)``: the actuator limits."""
    step = np.clip(command - previous, -rate, rate)
    return np.clip(previous + step, -magnitude, magnitude)


def current_feedforward(
    state: np.ndarray, reference_pose: np.ndarray, surge_ref: float, current: np.ndarray | None, min_speed: float
) -> tuple[float, float, float]:
    """Water-relative quantities from the current estimate (feed-forward only).

    Parameters
    ----------
    state
        Measured ``(η, ν)`` (10).
    reference_pose
        ``η_r`` (5) of the timed reference point.
    surge_ref
        ``u_sr``, the speed of the reference point along the tangent (m/s).
    current
        Earth-frame current estimate ``V̂_c`` (3, m/s), or ``None`` (no current).
    min_speed
        Lower clip of the speed through the water in the drift angle (m/s).

    Returns
    -------
    tuple
        ``(u − (R(η)ᵀ V̂_c)_x, β_c, t_pᵀ V̂_c)``: the measured surge through the water, the drift angle
        ``asin(clip(n_pᵀ V̂_c / max(u_sr − t_pᵀ V̂_c, min_speed), ±0.9))`` of the cross-path current
        and the along-path current (``(u, 0, 0)`` without a current).
    """
    theta, psi = state[3], state[4]
    theta_r, psi_r = reference_pose[3], reference_pose[4]
    body_current = np.zeros(3)
    drift_angle = 0.0
    along_current = 0.0
    if current is not None:
        body_current = rotation_earth_from_body(theta, psi).T @ current
        rot = path_frame_rotation(theta_r, psi_r)
        along_current = float(rot[:, 0] @ current)
        cross_current = float(rot[:, 1] @ current)
        water_speed = max(surge_ref - along_current, min_speed)
        drift_angle = float(np.arcsin(np.clip(cross_current / water_speed, -0.9, 0.9)))
    return state[5] - body_current[0], drift_angle, along_current
