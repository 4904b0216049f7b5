"""Integral line-of-sight guidance with PID autopilots: the classic ``ilos-pid`` baseline (pure numpy).

Path frame
    The timed reference point ``p_r(t)`` with the tangent frame ``R_p = R_z(ψ_r) R_y(θ_r)`` (the
    reference attitude is the path tangent). The position error in that frame,
    ``e = R_pᵀ (p − p_r) = (e_x, e_y, e_z)``, gives the along-track error ``e_x`` (positive ahead of
    the reference point), the cross-track error ``e_y`` (positive to starboard of the path) and the
    vertical error ``e_z`` (positive below it). Its rate is
    ``ė = R_pᵀ (ṗ − u_sr t_p) − ω_p × e`` with ``ṗ = R(θ, ψ) (u, v, w)`` (over-ground velocity) and
    ``ω_p = (−sin θ_r ψ̇_r, θ̇_r, cos θ_r ψ̇_r)`` the path frame's angular velocity in its own axes.

Horizontal guidance: integral LOS (Børhaug, Pavlov & Pettersen 2008, eqs. (9)–(10); Fossen 2021,
*Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., eqs. (12.108)–(12.109))::

    ψ_d = ψ_r − β_ff − atan((e_y + κ y_int) / Δ)
    ẏ_int = Δ e_y / ((e_y + κ y_int)² + Δ²)

The integral state removes the steady cross-track error of a constant drift (current, side-slip);
``β_ff`` is an optional feed-forward of the side-slip angle, the nominal model's steady-turn
side-slip at the reference yaw rate plus the drift of an estimated current, so that the integrator
only has to learn what the model does not know. Vertical guidance: the same law on ``e_z``
(Caharija et al. 2012, *Path following of underactuated AUVs in the presence of ocean currents*,
IEEE CDC, the vertical-plane ILOS)::

    θ_d = θ_r + atan((e_z + κ_z z_int) / Δ_z)
    ż_int = Δ_z e_z / ((e_z + κ_z z_int)² + Δ_z²)

(in NED a positive pitch is nose up, which reduces a positive ``e_z``).

Autopilots (Fossen 2021, §15.3 PID autopilots with gain scheduling)::

    δ_r = s(u)² [k_p,ψ (ψ − ψ_d) + k_d,ψ (r − r_d) + k_i,ψ ∫(ψ − ψ_d)] + δ_r,ff
    δ_s = s(u)² [k_p,θ (θ − θ_d) + k_d,θ (q − q_d) + k_i,θ ∫(θ − θ_d)]
    F_x = −X_uu U_d |U_d| + m_11 u̇_sr − k_u (ė_x + sat(k_x e_x)) − k_i,u ∫ e_x

with ``s(u) = u_0 / max(u, u_min)`` (fin lift is ``∝ u² δ``), ``r_d = ψ̇_d cos θ`` and ``q_d = θ̇_d``
(the guidance laws differentiated along the measured motion), ``U_d`` the desired surge speed
through the water and ``m_11 = m − X_u̇``. Positive ``δ_r`` yaws the nose to port and positive
``δ_s`` pitches it down on REMUS (``N_uuδr, M_uuδs < 0``), so positive errors call for positive fins.
The surge law is a PD on the along-track error of the *timed* reference point with an integral,
so the vehicle keeps pace with ``p_r(t)`` (the figure of merit is ``|p − p_r(t)|``).

Anti-windup: an integrator is frozen on a step where its output was limited (magnitude or rate)
in the direction the integrand pushes, and each integrator's contribution is bounded. Every
command is limited to the actuators' magnitude and per-step rate limits.

Bounds shared with the MPC controllers (``docs/design.md`` §7.1): the thrust is never more than
``−X_uu ū|ū| + k_u (ū − u_r)`` with ``ū`` the surge cap (the underactuated guidance's
``surge_command_max``) and ``u_r`` the measured surge through the water, so the speed correction that
keeps the timetable saturates at the cap instead of exceeding the surge state bound; the surge
integrator is frozen while this cap limits the thrust and the integrand pushes it up. The yaw-rate
and pitch-rate commands below are bounded by the heading and depth state boxes of the synthesis,
shrunk by ``state_box_margin`` (their integrators and the LOS integrators freeze while clipped).
Measured (100 s, ``benchmarks/acquisition.py bounds``): on ``paper`` the surge peak falls from
1.62 m/s (66 logged steps above 1.2 m/s) to 1.16 m/s (none), the lawn-mower's from 1.63 (95) to 1.16
(none), with the steady-phase maxima unchanged (2.9 cm, 16.7 cm); released 5 m aside and 45° off
``paper`` the yaw rate peaked at 0.194 rad/s (heading box 0.18), now 0.160 rad/s.

Large errors: the approach angle ``|atan((e + κ e_int)/Δ)|`` is clipped to ``max_approach_deg`` and
the PD part is written as a bounded rate command (``max_turn_rate_deg_s``), so that after a large
offset the vehicle turns at a rate it can achieve instead of driving the rudder from stop to stop
into a limit cycle (with neither, a 2 m lateral start offset on the paper path ends in a ±45°, ±1.5 m
heading/cross-track limit cycle).

Measured with the defaults on REMUS 100, 100 s runs, maximum of ``|p − p_r(t)|`` for ``t ≥ 30 s``
without (with) the current-estimate feed-forward: paper scenario (δ_CD = 0.2, the paper's τ_d)
2.9 (2.9) cm, δ_CD = −0.2 3.2 (3.5) cm; 20 m helix, 1 m/s, descending 0.02 m/s, with a 0.1 m/s
current 5.0–7.1 (3.3) cm; straight line with a 0.1 m/s cross current 0.02 cm (2.0 cm with τ_d); a
2 m lateral start offset 2.9 (3.7) cm. The maximum over [65, 100] s is at most 1.03 times the one
over [30, 65) s in each of these cases.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from auv_drake.control.baselines.ilos_laws import (
    PathErrors,
    current_feedforward,
    ilos_angle,
    ilos_angle_rate,
    ilos_integral_rate,
    path_frame_errors,
    rate_command,
    rate_limited,
    steady_turn_feedforward,
)
from auv_drake.control.baselines.ilos_pid_config import IlosPidConfig
from auv_drake.control.memory import MemoryLayout
from auv_drake.model.dynamics import ACTUATION_SIZE, wrap_angle
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["IlosPid"]

MEMORY = MemoryLayout([
    ("y_int", ()),
    ("z_int", ()),
    ("heading_int", ()),
    ("pitch_int", ()),
    ("along_int", ()),
    ("previous_surge_speed", ()),
    ("has_previous", ()),
    ("actuation", ACTUATION_SIZE),
])
"""Layout of the controller memory (one vector, the Drake system's discrete state)."""
MEMORY_SIZE = MEMORY.size
# where each field lies (an index for the one-number fields), for the per-step reads and writes
_MEMORY = {name: (MEMORY.slice(name) if MEMORY.shape(name) else MEMORY.slice(name).start) for name in MEMORY.names}


class _DesiredAttitude(NamedTuple):
    """``ψ_d``, ``ψ̇_d``, ``θ_d``, ``θ̇_d`` of the guidance and the steady-turn rudder feed-forward."""

    psi_d: float
    psi_d_rate: float
    theta_d: float
    theta_d_rate: float
    rudder_ff: float


class _FinCommands(NamedTuple):
    """The fin commands with the attitude errors and whether each rate command was clipped."""

    rudder: float
    stern: float
    e_psi: float
    e_theta: float
    heading_clipped: bool
    pitch_clipped: bool


class IlosPid:
    """The ILOS guidance and PID autopilots as one stepped object with explicit memory.

    Parameters
    ----------
    config
        Gains (:class:`~auv_drake.control.baselines.ilos_pid_config.IlosPidConfig`).
    vehicle
        The *nominal* model: only ``m − X_u̇``, ``X_uu`` and the lift and fin derivatives of the
        feed-forward terms are used (never the true plant's uncertainty or disturbance).
    period
        Control period ``T`` (s).
    magnitude, rate
        Actuator limits ``|τ| ≤ magnitude`` and ``|Δτ| ≤ rate`` per step (SI).
    initial_actuation
        ``τ`` before the first step (default zero), the start of the rate limit.
    surge_speed_max
        Cap of the surge speed through the water (m/s): the thrust never asks for more than holds
        the measured surge at the cap (``None``: no cap). :func:`~auv_drake.systems.ilos_pid.make_ilos_pid_controller`
        passes the underactuated guidance's ``surge_command_max``, the cap the MPC controllers obey.
    yaw_rate_max, pitch_rate_max
        Bounds on the yaw-rate and pitch-rate commands (rad/s), on top of ``max_turn_rate_deg_s``
        and ``max_pitch_rate_deg_s`` (``None``: those alone); the factory passes the heading and
        depth state boxes of the synthesis shrunk by ``IlosPidConfig.state_box_margin``.
    """

    memory_size = MEMORY_SIZE
    memory_layout = MEMORY
    """The fields of :meth:`get_memory` (:data:`MEMORY`)."""

    def __init__(
        self,
        config: IlosPidConfig,
        vehicle: VehicleParameters,
        period: float,
        magnitude: np.ndarray,
        rate: np.ndarray,
        initial_actuation: np.ndarray | None = None,
        surge_speed_max: float | None = None,
        yaw_rate_max: float | None = None,
        pitch_rate_max: float | None = None,
    ) -> None:
        self.config = config
        self.surge_speed_max = np.inf if surge_speed_max is None else float(surge_speed_max)
        turn = np.deg2rad(config.max_turn_rate_deg_s)
        pitch = np.deg2rad(config.max_pitch_rate_deg_s)
        self.yaw_rate_max = float(turn if yaw_rate_max is None else min(turn, yaw_rate_max))
        self.pitch_rate_max = float(pitch if pitch_rate_max is None else min(pitch, pitch_rate_max))
        self.vehicle = vehicle
        self.period = float(period)
        self.magnitude = np.asarray(magnitude, float)
        self.rate = np.asarray(rate, float)
        self._surge_mass = vehicle.mass - vehicle.X_udot
        self._memory = self.initial_memory(initial_actuation)

    def initial_memory(self, initial_actuation: np.ndarray | None = None) -> np.ndarray:
        """A fresh memory vector (integrators zero, previous actuation ``initial_actuation``)."""
        memory = MEMORY.zeros()
        if initial_actuation is not None:
            MEMORY.set(memory, "actuation", initial_actuation)
        return memory

    def get_memory(self) -> np.ndarray:
        """The controller memory (integrators, previous reference speed, previous actuation)."""
        return self._memory.copy()

    def set_memory(self, memory: np.ndarray) -> None:
        """Restore the memory from :meth:`get_memory` (or a Drake discrete state)."""
        self._memory = np.array(memory, dtype=float, copy=True)

    def _schedule(self, speed: float) -> float:
        cfg = self.config
        return (cfg.schedule_speed_m_s / max(speed, cfg.schedule_min_speed_m_s)) ** 2

    def step(
        self,
        state: np.ndarray,
        reference_pose: np.ndarray,
        reference_velocity: np.ndarray,
        current: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, object]]:
        """One control step: ``τ_k`` from the step-``k`` measurement; advances the memory.

        Parameters
        ----------
        state
            Measured ``(η, ν)`` at ``t_k``.
        reference_pose, reference_velocity
            ``η_r(t_k)`` and ``v_r(t_k)``.
        current
            Earth-frame current estimate ``V̂_c`` (3, m/s) for feed-forward, or ``None``.

        Returns
        -------
        tuple
            The applied (limited) ``τ_k`` and a dict of diagnostics: ``errors`` (path-frame
            ``e``), ``desired`` (``ψ_d, θ_d``), ``unsaturated`` (the command before the limits).
        """
        mem = self._memory
        previous = mem[_MEMORY["actuation"]].copy()
        surge_ref = float(reference_velocity[0])
        path = path_frame_errors(state, reference_pose, reference_velocity)
        relative_surge, drift_angle, along_current = current_feedforward(
            state, reference_pose, surge_ref, current, self.config.schedule_min_speed_m_s
        )
        desired = self._desired_attitude(path, reference_pose, reference_velocity, relative_surge, drift_angle)
        fins = self._fin_commands(state, desired, relative_surge)
        thrust, speed_limited = self._surge_thrust(path, surge_ref, along_current, relative_surge)
        command = np.array([thrust, fins.rudder, fins.stern])
        tau = rate_limited(command, previous, self.magnitude, self.rate)
        self._memory = self._advanced_memory(path.error, fins, speed_limited, command, tau, surge_ref)
        info: dict[str, object] = {
            "errors": path.error.copy(),
            "desired": np.array([desired.psi_d, desired.theta_d]),
            "unsaturated": command,
        }
        return tau, info

    def _desired_attitude(self, path: PathErrors, reference_pose: np.ndarray, reference_velocity: np.ndarray,
                          relative_surge: float, drift_angle: float) -> _DesiredAttitude:
        """Horizontal ILOS (Børhaug et al. 2008, eqs. 9-10), the vertical one, and their rates along
        the measured motion."""
        cfg, mem = self.config, self._memory
        _, e_y, e_z = path.error
        _, de_y, de_z = path.rate
        theta_r, psi_r = reference_pose[3], reference_pose[4]
        rudder_ff, sideslip_ff = 0.0, 0.0
        reference_yaw_rate = float(reference_velocity[4])
        if cfg.turn_feedforward:
            rudder_ff, sway_ff = steady_turn_feedforward(
                self.vehicle, max(relative_surge, cfg.schedule_min_speed_m_s), reference_yaw_rate
            )
            sideslip_ff = float(np.arctan2(sway_ff, max(relative_surge, cfg.schedule_min_speed_m_s)))
        y_int, z_int = mem[_MEMORY["y_int"]], mem[_MEMORY["z_int"]]
        delta_h, kappa_h = cfg.lookahead_m, cfg.integral_gain_m_s
        delta_v, kappa_v = cfg.vertical_lookahead_m, cfg.vertical_integral_gain_m_s
        approach = np.deg2rad(cfg.max_approach_deg)
        psi_d = psi_r - sideslip_ff - drift_angle - ilos_angle(e_y, y_int, delta_h, kappa_h, approach)
        psi_d_rate = reference_yaw_rate / np.cos(theta_r) - ilos_angle_rate(
            e_y, de_y, y_int, delta_h, kappa_h, approach
        )
        theta_d = theta_r + ilos_angle(e_z, z_int, delta_v, kappa_v, approach)
        theta_d_rate = reference_velocity[3] + ilos_angle_rate(e_z, de_z, z_int, delta_v, kappa_v, approach)
        return _DesiredAttitude(psi_d, psi_d_rate, theta_d, theta_d_rate, rudder_ff)

    def _fin_commands(self, state: np.ndarray, desired: _DesiredAttitude, relative_surge: float) -> _FinCommands:
        """Heading and pitch PID with 1/u² gain scheduling, the PD parts as bounded rate commands."""
        cfg, mem = self.config, self._memory
        theta, psi = state[3], state[4]
        q, r = state[8], state[9]
        schedule = self._schedule(relative_surge)
        e_psi = float(wrap_angle(psi - desired.psi_d))
        e_theta = float(wrap_angle(theta - desired.theta_d))
        heading_int, pitch_int = mem[_MEMORY["heading_int"]], mem[_MEMORY["pitch_int"]]
        yaw_rate_d = desired.psi_d_rate * np.cos(theta)
        yaw_rate_c, heading_clipped = rate_command(
            yaw_rate_d, e_psi, cfg.heading_kp, cfg.heading_kd, self.yaw_rate_max
        )
        pitch_rate_c, pitch_clipped = rate_command(
            desired.theta_d_rate, e_theta, cfg.pitch_kp, cfg.pitch_kd, self.pitch_rate_max
        )
        rudder = schedule * (cfg.heading_kd * (r - yaw_rate_c) + cfg.heading_ki * heading_int) + desired.rudder_ff
        stern = schedule * (cfg.pitch_kd * (q - pitch_rate_c) + cfg.pitch_ki * pitch_int)
        return _FinCommands(rudder, stern, e_psi, e_theta, heading_clipped, pitch_clipped)

    def _surge_thrust(
        self, path: PathErrors, surge_ref: float, along_current: float, relative_surge: float
    ) -> tuple[float, bool]:
        """Surge: PD on the along-track error of the timed point, integral, drag feed-forward, under the
        speed cap; returns ``(F_x, whether the cap limited it)``."""
        cfg, veh, dt, mem = self.config, self.vehicle, self.period, self._memory
        e_x = path.error[0]
        de_x = path.rate[0]
        previous_speed = mem[_MEMORY["previous_surge_speed"]] if mem[_MEMORY["has_previous"]] > 0 else surge_ref
        speed_rate = (surge_ref - previous_speed) / dt
        speed_correction = float(
            np.clip(cfg.along_track_gain * e_x, -cfg.along_track_speed_limit_m_s, cfg.along_track_speed_limit_m_s)
        )
        water_surge = surge_ref - speed_correction - along_current
        along_int = mem[_MEMORY["along_int"]]
        thrust = (
            -veh.X_uu * water_surge * abs(water_surge)
            + self._surge_mass * speed_rate
            - cfg.surge_kp * (de_x + speed_correction)
            - cfg.surge_ki * along_int
        )
        # Speed cap: never more thrust than holds the measured surge through the water at the cap
        # (drag feed-forward at the cap plus the surge P gain on the measured speed).
        cap = self.surge_speed_max
        speed_limited = False
        if np.isfinite(cap):
            thrust_cap = -veh.X_uu * cap * abs(cap) + cfg.surge_kp * (cap - relative_surge)
            speed_limited = bool(thrust > thrust_cap)
            thrust = min(thrust, thrust_cap)
        return thrust, speed_limited

    def _advanced_memory(self, error: np.ndarray, fins: _FinCommands, speed_limited: bool, command: np.ndarray,
                         tau: np.ndarray, surge_ref: float) -> np.ndarray:
        """The next memory: the integrators (forward Euler), each frozen while its output is limited in
        its direction and bounded, the reference speed and the applied ``τ``."""
        cfg, dt, mem = self.config, self.period, self._memory
        e_x, e_y, e_z = error
        e_psi, e_theta = fins.e_psi, fins.e_theta
        heading_clipped, pitch_clipped = fins.heading_clipped, fins.pitch_clipped
        y_int, z_int = mem[_MEMORY["y_int"]], mem[_MEMORY["z_int"]]
        heading_int, pitch_int = mem[_MEMORY["heading_int"]], mem[_MEMORY["pitch_int"]]
        along_int = mem[_MEMORY["along_int"]]
        delta_h, kappa_h = cfg.lookahead_m, cfg.integral_gain_m_s
        delta_v, kappa_v = cfg.vertical_lookahead_m, cfg.vertical_integral_gain_m_s
        limited = np.abs(tau - command) > 1e-12
        push = np.sign(command - tau)

        def frozen(channel: int, integrand_sign: float) -> bool:
            return bool(limited[channel] and np.sign(integrand_sign) == push[channel])

        fin_limit = np.deg2rad(cfg.fin_integral_limit_deg)
        new = mem.copy()
        if not (heading_clipped or frozen(1, cfg.heading_ki * e_psi)):
            bound = fin_limit / cfg.heading_ki if cfg.heading_ki > 0 else np.inf
            new[_MEMORY["heading_int"]] = np.clip(heading_int + dt * e_psi, -bound, bound)
        if not (pitch_clipped or frozen(2, cfg.pitch_ki * e_theta)):
            bound = fin_limit / cfg.pitch_ki if cfg.pitch_ki > 0 else np.inf
            new[_MEMORY["pitch_int"]] = np.clip(pitch_int + dt * e_theta, -bound, bound)
        if not (frozen(0, -cfg.surge_ki * e_x) or (speed_limited and -cfg.surge_ki * e_x > 0.0)):
            bound = cfg.surge_integral_limit_n / cfg.surge_ki if cfg.surge_ki > 0 else np.inf
            new[_MEMORY["along_int"]] = np.clip(along_int + dt * e_x, -bound, bound)
        crab = np.tan(np.deg2rad(min(cfg.max_crab_deg, 89.0)))
        y_next = y_int + dt * ilos_integral_rate(e_y, y_int, delta_h, kappa_h)
        z_next = z_int + dt * ilos_integral_rate(e_z, z_int, delta_v, kappa_v)
        if kappa_h > 0:
            y_next = np.clip(y_next, -delta_h * crab / kappa_h, delta_h * crab / kappa_h)
        if kappa_v > 0:
            z_next = np.clip(z_next, -delta_v * crab / kappa_v, delta_v * crab / kappa_v)
        if not heading_clipped:
            new[_MEMORY["y_int"]] = y_next
        if not pitch_clipped:
            new[_MEMORY["z_int"]] = z_next
        new[_MEMORY["previous_surge_speed"]] = surge_ref
        new[_MEMORY["has_previous"]] = 1.0
        new[_MEMORY["actuation"]] = tau
        return new

