"""What the reference path itself needs from the heading and depth nominals (``docs/design.md`` §8.2).

The synthesis sizes each tube against the room left after what the nominal needs to track the path
(``SynthesisConfig.*_need_*``). Those configured needs describe gentle paths (the paper's sine, a
30 m helix descending at 2 cm/s). A steeper or tighter path needs more: holding a flight-path angle
``γ`` takes a pitch trim against the restoring moment, whose stern plane and heave are nearly linear
in ``γ``; a steady turn at yaw rate ``r`` takes a sway and a rudder angle linear in ``r``. If the
nominal box leaves less than that, the nominal cannot follow the path and the vehicle drifts off it
with every certificate intact (a helix descending at 5 cm/s: 0.37 m after 100 s, growing).

:func:`path_needs` computes, from the reference over the run, the steady states of the channel
models of eqs. (19)–(23) (with the restoring terms of :func:`~auv_drake.model.channels.channel_known_term`)
at the path's extreme flight-path angles and yaw rates, at both ends of the scheduled speed range
and of the hydrodynamic uncertainty. The yaw rate is that of the path *through the water*, flown at
each end's speed (:func:`path_turn_rate`): a vehicle that catches up flies the same geometry
faster and turns faster, and in a current the heading that holds the course turns at another rate
than the course (the crab angle changes along a bend). The flight-path angle is the reference's own
(over the ground). Through the water a following current steepens it; with the margin of 1.1 that
left a helix descending 3.9 cm/s at 0.81 m/s in a 0.10 m/s current no room in the heave box of its
slowest cell, and its synthesis was refused, so the climb stays as it was
(docs/decisions-synthesis.md, §8.2).
:func:`~auv_drake.synthesis.channel_setup.channel_setup` takes the larger of these and the configured
needs, so that a certified nominal box always contains the path's trim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import fsolve

from auv_drake.model.channels import channel_known_term, channel_model
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["PathNeeds", "path_needs", "path_turn_rate", "steady_turn", "steady_climb"]

_SAMPLES = 401


@dataclass(frozen=True)
class PathNeeds:
    """Largest magnitudes the path's steady states need (channel units: m/s, rad/s, rad).

    ``heading_state`` is ``(|v|, |r|)`` (``|r|`` the path's largest yaw rate), ``depth_state``
    ``(|w|, |q|)``; ``rudder`` and ``stern`` the trim fin angles; ``flight_path_deg`` the path's
    extreme flight-path angles the climb trims come from.
    """

    heading_state: tuple[float, float]
    rudder: float
    depth_state: tuple[float, float]
    stern: float
    flight_path_deg: tuple[float, float]


def steady_turn(vehicle: VehicleParameters, speed: float, yaw_rate: float,
                delta_cd: float = 0.0) -> tuple[float, float]:
    """``(v, δ_r)`` of the heading channel model (hydrodynamic terms × ``1 + delta_cd``) in a steady
    turn at ``yaw_rate`` and surge ``speed``."""
    model = channel_model(vehicle, "heading", speed)

    def residual(x: np.ndarray) -> np.ndarray:
        return model.f(np.array([x[0], yaw_rate]), x[1], delta_cd)

    guess = np.array([-0.45 * yaw_rate, 0.5 * yaw_rate])
    solution, _, ok, message = fsolve(residual, guess, full_output=True)
    if ok != 1:
        raise RuntimeError(f"heading: no steady turn at r = {yaw_rate:.4g} rad/s, u = {speed:.3g} m/s: {message}")
    return float(solution[0]), float(solution[1])


def steady_climb(vehicle: VehicleParameters, speed: float, flight_path: float,
                 delta_cd: float = 0.0) -> tuple[float, float, float]:
    """``(w, δ_s, θ)`` of the depth channel model (hydrodynamic terms × ``1 + delta_cd``) holding the
    flight-path angle ``flight_path`` (rad, positive climbing) at surge ``speed``, with the restoring
    force and moment: ``θ = γ + atan(w/u)``, ``q = 0``."""
    model = channel_model(vehicle, "depth", speed)

    def residual(x: np.ndarray) -> np.ndarray:
        w, stern, pitch = x
        known = channel_known_term(vehicle, "depth", np.array([0.0, 0.0, 0.0, pitch, 0.0]),
                                   np.array([speed, 0.0, w, 0.0, 0.0]))
        rates = model.f(np.array([w, 0.0]), stern, delta_cd) + known
        return np.array([rates[0], rates[1], pitch - math.atan2(w, speed) - flight_path])

    solution, _, ok, message = fsolve(residual, np.array([0.0, 0.0, flight_path]), full_output=True)
    if ok != 1:
        raise RuntimeError(f"depth: no steady climb at γ = {math.degrees(flight_path):.3g}°, "
                           f"u = {speed:.3g} m/s: {message}")
    return float(solution[0]), float(solution[1]), float(solution[2])


def path_turn_rate(velocity: np.ndarray, acceleration: np.ndarray, speed: float,
                   current: np.ndarray | None = None) -> np.ndarray:
    """Heading rate through the water of a path flown at ``speed`` through the water.

    The geometry ``p(σ)`` is flown at the pace ``s`` that makes the speed through the water
    ``|s ṗ − V_c| = speed`` at each sample (``ṗ``, ``p̈`` the reference's velocity and acceleration
    at its own pace, ``V_c`` the earth-frame current): the velocity through the water is
    ``w = s ṗ − V_c`` and its rate ``ẇ = ṡ ṗ + s² p̈`` with ``ṡ = −s² (w·p̈)/(w·ṗ)`` (``|w|`` held),
    so the heading of ``w`` turns at ``ψ̇ = (w_x ẇ_y − w_y ẇ_x) / (w_x² + w_y²)``. In still water
    ``ψ̇ = (speed / |ṗ|) × the path's own heading rate``.

    Parameters
    ----------
    velocity, acceleration
        ``ṗ`` and ``p̈``, (3, K), earth frame (NED).
    speed
        The speed through the water, m/s.
    current
        ``V_c`` (3,), m/s; default still water.

    Returns
    -------
    np.ndarray
        ``ψ̇`` (K,), rad/s.
    """
    pdot = np.asarray(velocity, float)
    pddot = np.asarray(acceleration, float)
    c = np.zeros((3, 1)) if current is None else np.asarray(current, float).reshape(3, 1)
    a2 = np.maximum(np.sum(pdot * pdot, axis=0), 1e-12)
    b = np.sum(pdot * c, axis=0)
    pace = (b + np.sqrt(np.maximum(b * b - a2 * (float(np.sum(c * c)) - speed * speed), 0.0))) / a2
    w = pace * pdot - c
    # d/dt (s ṗ) = ṡ ṗ + s² p̈, and |w| constant gives w·ẇ = 0: ṡ = −s² (w·p̈)/(w·ṗ)
    along = np.sum(w * pddot, axis=0) / np.maximum(np.sum(w * pdot, axis=0), 1e-12)
    wdot = pace * pace * (pddot - along * pdot)
    return (w[0] * wdot[1] - w[1] * wdot[0]) / np.maximum(w[0] ** 2 + w[1] ** 2, 1e-12)


def path_needs(vehicle: VehicleParameters, shape, duration_s: float,
               speeds: tuple[float, float], delta_cd_max: float = 0.0,
               current: np.ndarray | None = None) -> PathNeeds:
    """The path's steady-state needs over ``[0, duration_s]`` (``_SAMPLES`` samples), the worst of
    the two ends of the scheduled speed range ``speeds`` and of ``δ_CD ∈ {−δ̄, 0, δ̄}`` (a vehicle with
    less drag than modelled needs more heave and sway for the same trim: the nominal must reach the
    true vehicle's trim, not the model's).

    At each end ``u`` of ``speeds`` the turn is that of the path flown at ``u`` through the water in
    the current (:func:`path_turn_rate`): the steady turn at the largest heading rate at that
    speed. The climb is at the reference's own extreme flight-path angles (over the ground).

    Parameters
    ----------
    vehicle
        The controller model's coefficients.
    shape
        The reference (:class:`~auv_drake.model.reference.PathShape`): its velocity, acceleration,
        pitch and pitch rate.
    duration_s
        The run's length.
    speeds
        ``(low, high)`` surge speeds through the water the certificate covers.
    delta_cd_max
        ``δ̄``, the design bound on the hydrodynamic uncertainty.
    current
        The mission's earth-frame current ``V_c`` (3,), m/s; default still water.
    """
    times = np.linspace(0.0, float(duration_s), _SAMPLES)
    pose, velocity = shape.evaluate_many(times)  # θ_r is the flight-path angle, positive climbing
    pdot = np.broadcast_to(np.asarray(shape.velocity(times), float).reshape(3, -1), (3, times.size))
    pddot = np.broadcast_to(np.asarray(shape.acceleration(times), float).reshape(3, -1), (3, times.size))
    gammas = (float(pose[:, 3].min()), float(pose[:, 3].max()))
    pitch_rate = float(np.abs(velocity[:, 3]).max())
    r_need = v_need = rudder = w_need = stern = 0.0
    for speed in speeds:
        r_speed = float(np.abs(path_turn_rate(pdot, pddot, float(speed), current)).max())
        r_need = max(r_need, r_speed)
        for delta in sorted({-delta_cd_max, 0.0, delta_cd_max}):
            v, dr = steady_turn(vehicle, speed, r_speed, delta)
            v_need, rudder = max(v_need, abs(v)), max(rudder, abs(dr))
            for gamma in gammas:
                w, ds, _ = steady_climb(vehicle, speed, gamma, delta)
                w_need, stern = max(w_need, abs(w)), max(stern, abs(ds))
    return PathNeeds((v_need, r_need), rudder, (w_need, pitch_rate), stern,
                     (math.degrees(gammas[0]), math.degrees(gammas[1])))
