"""Parameters of the ``ilos-pid`` baseline (:mod:`.ilos_pid`): the ILOS guidance and PID autopilot gains.

The dataclass is the single source of its defaults; a scenario YAML (section ``ilos_pid``) overrides
any field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from auv_drake.config import ConfigError

__all__ = ["IlosPidConfig"]


@dataclass(frozen=True)
class IlosPidConfig:
    """Gains of the ``ilos-pid`` baseline: integral line-of-sight guidance and PID autopilots.

    The guidance is the integral LOS law of Børhaug, Pavlov & Pettersen (2008) in the horizontal
    plane and the same law in the vertical plane (Caharija et al. 2012), written in the path frame
    of the timed reference point (:mod:`auv_drake.control.baselines.ilos_pid`). Fin gains are given at the
    scheduling speed ``schedule_speed_m_s`` and multiplied by ``(schedule_speed_m_s / u)²``
    (fin lift grows with ``u²``); ``u`` is clipped below at ``schedule_min_speed_m_s``. Defaults
    were tuned in closed loop (paper scenario, helix with a current, straight line with a cross
    current, both signs of δ_CD; numbers in the module docstring).

    Parameters
    ----------
    lookahead_m
        Horizontal look-ahead distance Δ (m) of ψ_d = ψ_p − atan((e_y + κ y_int)/Δ).
    integral_gain_m_s
        Horizontal integral gain κ (m/s; y_int is in s).
    vertical_lookahead_m
        Vertical look-ahead distance Δ_z (m).
    vertical_integral_gain_m_s
        Vertical integral gain κ_z (m/s).
    max_crab_deg
        Anti-windup bound of the LOS integrators: ``|κ y_int| ≤ Δ tan(max_crab)`` (degrees).
    max_approach_deg
        Largest LOS approach angle ``|atan((e + κ e_int)/Δ)|`` (degrees, both planes): keeps the turn
        that aligns the vehicle with the path within the rate the vehicle can turn.
    heading_kp, heading_ki, heading_kd
        Heading PID: rudder (rad) per rad of heading error, per rad·s of its integral, and per
        rad/s of yaw-rate error (at the scheduling speed).
    pitch_kp, pitch_ki, pitch_kd
        Pitch PID: stern plane (rad) per rad of pitch error, per rad·s, per rad/s of pitch-rate error.
    max_turn_rate_deg_s
        Bound on the yaw-rate command ``r_c = r_d − (k_p,ψ / k_d,ψ)(ψ − ψ_d)`` of the heading PD
        written as ``k_d,ψ (r − r_c)`` (deg/s): the PD law itself for small errors, a bounded turn
        rate for large ones (no fin-to-fin limit cycle after a large offset).
    max_pitch_rate_deg_s
        The same bound on the pitch-rate command (deg/s).
    fin_integral_limit_deg
        Bound on each fin integrator's contribution (degrees of fin at the scheduling speed).
    turn_feedforward
        Add the nominal-model steady-turn rudder and side-slip for the reference yaw rate.
    along_track_gain
        Along-track position gain (1/s): speed correction per metre of along-track error.
    along_track_speed_limit_m_s
        Bound on that speed correction (m/s).
    surge_kp
        Surge force per m/s of along-track speed error (N s/m).
    surge_ki
        Surge force per m·s of integrated along-track error (N/(m s)).
    surge_integral_limit_n
        Bound on the surge integrator's contribution (N).
    schedule_speed_m_s
        Speed at which the fin gains are given (m/s).
    schedule_min_speed_m_s
        Lower clip of the scheduling speed (m/s): bounds the fin gains at start-up.
    state_box_margin
        Fraction by which the yaw-rate and pitch-rate commands stay inside the heading and depth
        state boxes (``synthesis.state_box("heading")[1]``, ``state_box("depth")[1]``):
        the command bound is ``(1 − margin)`` times the box, so that the realised rate, which
        overshoots a PD's command, stays inside the box the MPC controllers keep as a constraint.
        The surge speed through the water is capped at ``guidance.underactuated.surge_command_max``
        (:func:`~auv_drake.systems.ilos_pid.make_ilos_pid_controller`).
    """

    lookahead_m: float = field(default=2.0, metadata={"positive": True})
    integral_gain_m_s: float = field(default=0.6, metadata={"nonnegative": True})
    vertical_lookahead_m: float = field(default=2.0, metadata={"positive": True})
    vertical_integral_gain_m_s: float = field(default=0.6, metadata={"nonnegative": True})
    max_crab_deg: float = field(default=30.0, metadata={"positive": True})
    max_approach_deg: float = field(default=20.0, metadata={"positive": True})
    heading_kp: float = field(default=8.0, metadata={"nonnegative": True})
    heading_ki: float = field(default=2.0, metadata={"nonnegative": True})
    heading_kd: float = field(default=4.0, metadata={"positive": True})
    max_turn_rate_deg_s: float = field(default=10.0, metadata={"positive": True})
    pitch_kp: float = field(default=8.0, metadata={"nonnegative": True})
    pitch_ki: float = field(default=2.0, metadata={"nonnegative": True})
    pitch_kd: float = field(default=4.0, metadata={"positive": True})
    max_pitch_rate_deg_s: float = field(default=5.0, metadata={"positive": True})
    fin_integral_limit_deg: float = field(default=10.0, metadata={"positive": True})
    turn_feedforward: bool = True
    along_track_gain: float = field(default=1.0, metadata={"nonnegative": True})
    along_track_speed_limit_m_s: float = field(default=0.5, metadata={"positive": True})
    surge_kp: float = field(default=100.0, metadata={"nonnegative": True})
    surge_ki: float = field(default=20.0, metadata={"nonnegative": True})
    surge_integral_limit_n: float = field(default=5.0, metadata={"positive": True})
    schedule_speed_m_s: float = field(default=1.0, metadata={"positive": True})
    schedule_min_speed_m_s: float = field(default=0.5, metadata={"positive": True})
    state_box_margin: float = field(default=0.2, metadata={"nonnegative": True})

    def __post_init__(self) -> None:
        if not self.state_box_margin < 1.0:
            raise ConfigError(f"ilos_pid.state_box_margin: must be below 1, got {self.state_box_margin!r}")
