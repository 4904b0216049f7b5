"""Path-following LMPC guidance for an underactuated AUV (the default ``guidance.model``).

The paper's kinematic LMPC (eqs. 24–30, :mod:`auv_drake.control.guidance.lmpc`) commands all five body
speeds, sway ``v`` and heave ``w`` included. REMUS cannot produce them: they follow from the turn
and the pitch (sideslip in a turn, heave under pitch) and from the current. A commanded ``v_d`` is
never realised, so the lateral and vertical errors it was meant to remove stay and integrate, and a
0.2 s horizon cannot turn the vehicle to correct them (``docs/design.md``, "Guidance for an
underactuated vehicle"). This LMPC keeps the paper's structure (a linear prediction model of the
kinematics, a quadratic cost on the tracking error and on the command changes, box constraints on
the commands, a QP solved once per control period, output ``v_d`` as in eq. 30), with a prediction
model for an underactuated vehicle:

* **Decisions** are the three realisable commands ``a = (u, q, r)`` (surge, pitch rate, yaw rate),
  piecewise constant over ``move_blocks`` of a coarse guidance grid of period ``h`` (move blocking:
  a horizon of several seconds with a handful of decision variables).
* **Sway and heave are predicted, not decided**: from the measurement, the steady sideslip of the
  heading channel in a turn and the rotation of the (estimated) current with the heading::

      v_k = v_m + k_v (r_k − r_m) − u_c (ψ_k − ψ_m),      w_k = w_m + k_w (q_k − q_m)

  where ``k_v = v/r`` (``k_w = w/q``) is the steady state of the heading (depth) channel model of
  eqs. (19)–(23), a speed-independent ratio, and ``u_c`` the body-frame surge component of the
  current estimate.
* **Errors in the path frame of the timed reference** ``η_r(t + kh)`` (rotation
  ``R_r = R(θ_r, ψ_r)``), ``e = (R_rᵀ(p − p_r), θ − θ_r, ψ − ψ_r)``, linearised about the
  reference (first order in the angle errors, ``R_rᵀ R(θ, ψ) ≈ R_z(e_ψ) R_y(e_θ)``)::

      ė_x = u − U_r − v̄ e_ψ + w̄ e_θ + r_r e_y − q_r e_z
      ė_y = v + ū e_ψ − r_r e_x
      ė_z = w − ū e_θ + q_r e_x
      ė_θ = q − q_r,      ė_ψ = r / cos θ_r − ψ̇_r

  with ``U_r, q_r, r_r`` the reference path's speed and rates, ``ū, v̄, w̄`` the linearisation speeds
  (the previous plan's surge, the measured sway and heave) and a step ``h`` that takes the
  vehicle's direction at mid-step: in ``ė_y`` and ``ė_z`` the angle errors are
  ``e_ψ + (h/2) r / cos θ_r`` and ``e_θ + (h/2) q`` (the vehicle turns within the step as the
  reference frame does; the exact frame stepping below carries the frame's turn, an explicit Euler
  step on the heading would leave a drift of ``U r h²/2`` per step to the outside of a turn).
* **Course, not heading**: the attitude terms of the cost are the course error ``e_ψ + v/ū`` and the
  flight-path error ``e_θ − w/ū``; under a current the vehicle crabs, and its heading differs from
  the path tangent by the crab angle, which a heading cost would fight.
* **Offset-free**: integral states ``σ`` of the measured path-frame position error (the integral
  line-of-sight idea of Børhaug, Pavlov & Pettersen 2008, eq. 9) enter the position terms as
  ``e + κσ``; at a closed-loop steady state ``σ`` is constant, so the measured error is zero whatever
  the constant current, bias or inner-loop offset. The integration is conditional (only while the
  error is below ``integral_error_limit_m``, so the start-up lag does not wind it up, and only
  while the command that corrects a component — surge for along-track, yaw rate for cross-track,
  pitch rate for vertical — is realised to ``integral_tracking_tolerance``: a command the channel
  controllers cannot follow, e.g. at the tube's nominal box, must not wind it up) and ``|κσ|`` is
  clipped to ``integral_limit_m``.

Cost (``k`` over the stages of the horizon; ``N`` stages of ``h``)::

    Σ_{k=1}^{N} ‖(e_{p,k} + κσ, e_θ,k − w_k/ū_k, e_ψ,k + v_k/ū_k)‖²_{W_k}
      + Σ_{k=0}^{N−1} ‖a_k − a_r,k‖²_{R_a} + Σ_j ‖z_j − z_{j−1}‖²_{R_Δ}

with ``W_N = terminal_weight · W``, ``a_r = (U_r, q_r, ψ̇_r cos θ_r)`` the path's own speed and
rates (feed-forward) and ``z_{−1}`` the previous command; constraints: the command box of
``GuidanceConfig.speed_min``/``speed_max`` (entries u, q, r) and, on every stage, the predicted
pitch angle ``|θ_k| ≤ max(θ_max, |θ_r,k| + θ_max/2)`` (``pitch_max_deg``: the trim heave of a
steeper climb leaves the depth channel's heave bound; a path steeper than that keeps its own pitch
plus the angle of attack of its trim and room to correct). The pitch rows are relaxed, where
needed, just enough to admit the constant pitch-rate command that violates them least, so the QP is
always feasible (a vehicle released pitched beyond ``θ_max`` is brought back at the least violation
the lags allow). The applied command ramps to the QP's first move under the per-step increment
limit of ``GuidanceConfig.increment_max``.

Capability (with ``yaw_rate_max`` and ``rudder_max``, as :func:`~auv_drake.systems.guidance.make_guidance_system`
builds it): the turn and speed limits come from the vehicle, not from the fixed ``speed_max`` entry
(0.08 rad/s). The yaw-rate command is bounded by ``yaw_rate_max``, the turn the channel controller
keeps (:func:`~auv_drake.systems.guidance.guidance_limits`: a share of the heading state box for the
nominal MPC, the heading tube's nominal bound for the tube controllers). The heading channel model's
steady turn is ``r = c_r u δ_r`` (:func:`steady_turn_rate_per_speed`; ``A ∝ u``, ``B ∝ u²``), so the
surge command is at least ``yaw_rate_max / (c_r f_δ δ̄)``, the speed at which ``f_δ =
turn_rudder_fraction`` of the rudder limit ``δ̄`` holds that turn (the rest of the rudder is left to
the channel controller for the disturbance and the uncertainty), or ``surge_min`` if higher; the
applied (ramped) command keeps ``|r| ≤ c_r f_δ δ̄ u`` at the speed it has reached, so a start from
rest turns as the speed builds up. Both limits are on the speed through the water, ``u − u_c``
(the rudder turns with it, the tube is certified on it): over ground the floor is shifted by the
current's surge component ``u_c``, as the cap is, so a head current does not hold the vehicle
faster than its timetable. Without the floor the QP, released pointing away from the path,
plans to turn on the spot (its kinematic prediction lets it) and the vehicle stands still, or slows
to turn tighter, out of the tube controllers' certified speed range. The surge cap stays
``surge_command_max`` through the water (below the surge state bound ``synthesis.surge_state_max``).

Approach: cross-track and vertical errors beyond ``approach_error_max_m`` are not priced (a constant
shift of those cost terms over the horizon): released far off the path, the 6 s horizon cannot see
the turn that aligns the vehicle with the path, and an unbounded error makes it approach steeply and
overshoot.

Catch-up: when the timetable is out of reach (the vehicle more than ``along_track_error_max_m``
behind its timed point, e.g. after a release far off the path, or a timetable faster than the surge
cap through the water in the current), the QP does not chase the timed point — on a curve that cuts
the corner, since the cross-track error in the frame of a point metres ahead is not the distance to
the path — but tracks the path from the vehicle's own projection onto it: the preview is re-sampled
at ``t − λ + kh``, ``λ`` the lag of the past reference sample abeam of the vehicle (zero along-track
error; the guidance keeps the past reference samples ``η_r(t − jT)``, ``catch_up_history_s`` of
them, in its memory, and the along-track error to each), interpolated linearly between samples. The
cross-track and course errors are then those to the path itself (in the frame of a point ``d``
ahead a vehicle on a curve of radius ``R`` reads ``d²/2R`` of cross-track it does not have, and the
integral action, which needs every error component small, would stay off), and the along-track term
is held at ``−along_track_error_max_m`` (a constant shift over the horizon, as for the approach), so
the surge stays at its cap as long as the vehicle is behind and it catches up along the path. Within
``along_track_error_max_m`` (every shipped scenario after its start-up) the timed reference is used
unchanged.

Turns: once the path is acquired the surge command over ground is also capped at the speed at which
the yaw-rate bound ``r̄`` holds the tightest turn of the preview, ``U ≤ r̄ / (κ_max (1 + c/U_w))``
(``κ`` the path's heading change per distance between preview samples, ``c`` the current's speed,
``U_w`` the surge floor through the water: in a current the crab angle turns with the course, so
the heading turns up to ``c/U_w`` faster than the course). A catch-up at the cap on a tight helix in
a following current otherwise asks for a turn the tube's nominal cannot make, and the vehicle
spirals outwards off the path. The floor wins where the two cross.

Acquisition: a tube controller keeps its nominal yaw rate inside the heading tube's nominal box, a
tighter turn than the nominal MPC's, so released off the path it would take a wider arc to reach it.
The guidance is therefore given two yaw-rate bounds: ``approach_yaw_rate_max`` until the path is
acquired (the cross-track and vertical errors within ``acquired_error_max_m`` and the course error
within ``acquired_course_error_max_deg``, in the frame the QP uses), then ``yaw_rate_max``; and the
surge floor ``surge_min`` (the tube's certified speed window) applies from acquisition on, the
approach keeping only the turn speed of its own bound (a slower vehicle turns tighter); in catch-up
after acquisition the surge is capped at the window's top ``surge_max``, so that a vehicle far
behind its timetable enters the window and the tube engages (the timetable is out of reach anyway). The flag
is latched in the memory and is an output (:attr:`path_acquired`): the event trigger engages the tube
only once it is set, so the approach runs under the start-up OCP and the tube, with its certificate,
from the acquired path on (``docs/design.md`` §6.2).

Output ``v_d = (u_0, k_v r_0 + v_c, k_w q_0 + w_c, q_0, r_0)``: the sway and heave a channel tracker
should expect at the commanded rates (the channel models' steady states plus the body-frame
current), so that the heading and depth OCPs are not asked for a ``v`` or ``w`` they cannot hold.

Solvers and update: the QP is built once and solved through the shared
:class:`~auv_drake.control.solvers.SolverChain` — the exact active-set warm start, then
``config.solver`` (Clarabel by default), then the other of Clarabel and OSQP — which owns the
failure counters; if every solver fails the previous command is held. The per-step update (the
prediction, the integral states, the cost and the pitch rows) is one compiled call
(:mod:`auv_drake.control.guidance.kernels`); ``reference=True`` runs the numpy path it is tested
against (:meth:`UnderactuatedGuidance.prediction`). The Drake program gets the cost and the rows
only when a Drake solver runs.

Memory (flat, for a Drake discrete state; :meth:`UnderactuatedGuidance.get_memory`)::

    [a_prev (3), v_d (5), σ (3), plan surge (N), active set (rows), reference history (6 H), count (1),
     initialised (1), path acquired (1)]
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.solvers import MathematicalProgram

from auv_drake.control.config import GuidanceConfig
from auv_drake.control.guidance.kernels import assemble_path_qp, finish_path_step, path_qp_constants
from auv_drake.control.memory import MemoryLayout
from auv_drake.control.solvers import SolverChain, SolverChainOwner, solver_order
from auv_drake.control.statistics import Statistics
from auv_drake.model.channels import channel_model
from auv_drake.model.dynamics import (
    POSE_SIZE,
    STATE_SIZE,
    body_current_velocity,
    rotation_earth_from_body,
    wrap_angle,
)
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["UnderactuatedGuidance", "steady_sideslip_ratios", "steady_turn_rate_per_speed"]

_COMMANDED = (0, 3, 4)  # indices of (u, q, r) in the body velocity ν = (u, v, w, q, r)
_MIN_LINEARISATION_SPEED = 0.3  # m/s: floor of ū in v/ū, w/ū and ū e_ψ (start-up from rest)


def _rotations(theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """``R(θ, ψ) = R_z(ψ) R_y(θ)`` for each sample (K, 3, 3)."""
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    rotations = np.empty((theta.size, 3, 3))
    rotations[:, 0, 0], rotations[:, 0, 1], rotations[:, 0, 2] = cp * ct, -sp, cp * st
    rotations[:, 1, 0], rotations[:, 1, 1], rotations[:, 1, 2] = sp * ct, cp, sp * st
    rotations[:, 2, 0], rotations[:, 2, 1], rotations[:, 2, 2] = -st, 0.0, ct
    return rotations


def steady_turn_rate_per_speed(vehicle: VehicleParameters) -> float:
    """``c_r``: the steady yaw rate of the heading channel model per unit surge speed and rudder.

    ``A (v, r) + B δ_r = 0`` (eqs. 19–23 at ``ū``) gives ``(v, r) = −A⁻¹ B δ_r``; ``A`` scales with ``ū``
    and ``B`` with ``ū²``, so ``r = c_r ū δ_r`` (REMUS 100: 0.74 rad/s per m/s per rad, i.e.
    0.19 rad/s at 1 m/s and 15° of rudder; linear lift terms only).
    """
    model = channel_model(vehicle, "heading", 1.0)
    return float(abs(np.linalg.solve(model.A, model.B[:, 0])[1]))


def steady_sideslip_ratios(vehicle: VehicleParameters, speed: float = 1.0) -> tuple[float, float]:
    """``(k_v, k_w)``: steady sway per yaw rate and heave per pitch rate of the channel models.

    For the heading channel ``A (v, r) + B δ_r = 0`` (eqs. 19–23 at ``ū``) eliminates ``δ_r`` to
    ``v = k_v r``; likewise ``w = k_w q`` for depth (restoring moment left out). ``A`` scales with
    ``ū`` and ``B`` with ``ū²``, so the ratios do not depend on the speed.
    """
    ratios = []
    for name in ("heading", "depth"):
        model = channel_model(vehicle, name, speed)
        a, b = model.A, model.B[:, 0]
        c = b[0] / b[1]
        ratios.append(float(-(a[0, 1] - c * a[1, 1]) / (a[0, 0] - c * a[1, 0])))
    return ratios[0], ratios[1]


class UnderactuatedGuidance(SolverChainOwner):
    """The path-following LMPC of the module docstring; one QP built at construction.

    Parameters
    ----------
    config
        The guidance section; ``config.underactuated`` holds this law's weights and grid, the
        command box and per-step increment limits are the entries (u, q, r) of ``speed_min``,
        ``speed_max`` and ``increment_max``.
    vehicle
        Coefficients of the controller model (for ``k_v``, ``k_w``).
    period
        Control period ``T`` (s): how often :meth:`step` is called.
    initial_speed
        The body velocity ``ν_0`` (5): the command assumed applied before the first step.
    yaw_rate_max, rudder_max
        The largest yaw rate the channel controller keeps (rad/s) and the rudder limit (rad): with
        both, the yaw-rate command box is ``±yaw_rate_max`` and the surge command is at least the
        speed at which the rudder holds that turn (module docstring, "Capability"); without them
        (the default) the fixed entries of ``speed_min``/``speed_max``.
    surge_min
        A higher floor of the surge command (m/s), with the capability limits: the tube controllers'
        certified speed range (:func:`~auv_drake.systems.guidance.guidance_limits`).
    approach_yaw_rate_max
        The yaw-rate bound until the path is acquired (rad/s; module docstring, "Acquisition"), at
        least ``yaw_rate_max``; ``None`` (the default) is ``yaw_rate_max`` throughout.
    surge_max
        A lower cap of the surge command through the water in catch-up once the path is acquired
        (m/s): the top of the tube controllers' certified speed window; ``None``:
        ``surge_command_max`` throughout.
    stats
        Where the step's update (``"guidance.update"``: everything but the solver chain) and solve
        (``"guidance.solve"``) times go when it times (:attr:`Statistics.timing
        <auv_drake.control.statistics.Statistics.timing>`); ``None``: a private, untimed object.
        Settable (:attr:`stats`).
    reference
        Update the QP with the numpy methods (:meth:`prediction` …) instead of the compiled kernel
        (the same numbers to rounding; for tests).
    """

    def __init__(self, config: GuidanceConfig, vehicle: VehicleParameters, period: float,
                 initial_speed: np.ndarray | None = None, yaw_rate_max: float | None = None,
                 rudder_max: float | None = None, surge_min: float | None = None,
                 approach_yaw_rate_max: float | None = None, surge_max: float | None = None,
                 stats: Statistics | None = None, reference: bool = False) -> None:
        self.config = config
        law = config.underactuated
        self.period = float(period)
        self.step_length = float(law.prediction_period_s)
        self.blocks = tuple(int(b) for b in law.move_blocks)
        self.horizon = sum(self.blocks)  # N stages of h
        self.n_moves = len(self.blocks)
        self.k_v, self.k_w = steady_sideslip_ratios(vehicle)
        self._lag = 1.0 - np.exp(-self.step_length / np.asarray(law.response_time_s, float))
        n, m = self.horizon, self.n_moves
        self._nz = 3 * m
        # a_k = (Bl z)_k: stage k uses move j(k)
        stage_move = np.repeat(np.arange(m), self.blocks)
        self._stage_move = stage_move
        self._blocking = np.zeros((3 * n, self._nz))
        for k, j in enumerate(stage_move):
            self._blocking[3 * k:3 * k + 3, 3 * j:3 * j + 3] = np.eye(3)
        idx = np.asarray(_COMMANDED)
        self._a_min = np.asarray(config.speed_min, float)[idx]
        self._a_max = np.asarray(config.speed_max, float)[idx]
        self._surge_speed_min = float(self._a_min[0])  # over ground; a_min[0] becomes the floor through the water
        self._surge_command_max = float(law.surge_command_max)
        self._pitch_max = math.radians(float(law.pitch_max_deg))
        self._surge_speed_max = float(self._a_max[0])
        self._a_max[0] = min(self._a_max[0], self._surge_command_max)
        self._a_step = np.asarray(config.increment_max, float)[idx]
        # capability: |r| ≤ r_max, and u ≥ r_max / (c_r f_δ δ̄), the speed at which the rudder holds that turn
        self._capability = yaw_rate_max is not None and rudder_max is not None
        self._turn_per_speed = 0.0  # (rad/s per m/s) the turn the reached speed holds, with the capability limits
        if self._capability:
            self._turn_box = float(yaw_rate_max)
            self._turn_per_speed = steady_turn_rate_per_speed(vehicle) * float(law.turn_rudder_fraction) * float(
                rudder_max)
            self._a_min[2], self._a_max[2] = -self._turn_box, self._turn_box
            floor = self._turn_box / self._turn_per_speed if surge_min is None else max(
                self._turn_box / self._turn_per_speed, float(surge_min))
            self._surge_floor = max(self._a_min[0], min(floor, self._a_max[0]))
            self._a_min[0] = self._surge_floor
        if self._capability:  # the approach: the turn speed of its bound, no certified-range floor
            self._approach_turn_box = (self._turn_box if approach_yaw_rate_max is None
                                       else max(float(approach_yaw_rate_max), self._turn_box))
            self._approach_surge_floor = (self._surge_floor if approach_yaw_rate_max is None else max(
                self._surge_speed_min, min(self._approach_turn_box / self._turn_per_speed, self._a_max[0])))
        self._acquired_surge_cap = (self._surge_command_max if surge_max is None
                                    else min(float(surge_max), self._surge_command_max))
        self._acquired_error_max = float(law.acquired_error_max_m)
        self._acquired_course_max = math.radians(float(law.acquired_course_error_max_deg))
        self._acquired = False
        # catch-up: past reference samples (η_r, u_sr) at the control period, newest first
        self._along_max = float(law.along_track_error_max_m)
        self._approach_max = float(law.approach_error_max_m)
        self._history_len = int(round(float(law.catch_up_history_s) / self.period)) + 1
        self._history = np.zeros((self._history_len, 6))
        self._history_count = 0
        self.catch_up_lag_s = 0.0
        w_stage = np.concatenate([np.asarray(law.Q_position, float), np.asarray(law.Q_attitude, float)])
        self._W = np.tile(w_stage, (n, 1))
        self._W[-1] *= law.terminal_weight
        self._W = self._W.reshape(-1)
        self._Ra = np.tile(np.asarray(law.R_command, float), n)
        # move differences D z − d0 (d0 carries the previous command into the first difference)
        D = np.eye(self._nz) - np.eye(self._nz, k=-3)
        self._D = D
        self._Rd = np.tile(np.asarray(law.R_move, float), m)
        self._blocking_Ra = self._blocking.T * self._Ra
        self._D_Rd = D.T * self._Rd
        self._H_moves = 2.0 * (self._blocking_Ra @ self._blocking + self._D_Rd @ D)
        self._kappa = float(law.integral_gain)
        self._sigma_limit = float(law.integral_limit_m)
        self._sigma_error_limit = float(law.integral_error_limit_m)
        self._tracking_tolerance = np.asarray(law.integral_tracking_tolerance, float)
        # --- program, built once: min ½ z'Hz + b'z, box on z, pitch rows G z ∈ [lo, hi] (one per stage)
        prog = MathematicalProgram()
        self._z = prog.NewContinuousVariables(self._nz, "a")
        self._cost = prog.AddQuadraticCost(np.eye(self._nz), np.zeros(self._nz), self._z, is_convex=True)
        self._lo = np.tile(self._a_min, m)
        self._hi = np.tile(self._a_max, m)
        self._box = prog.AddBoundingBoxConstraint(self._lo, self._hi, self._z)
        self._pitch_rows = prog.AddLinearConstraint(np.zeros((n, self._nz)), -np.ones(n), np.ones(n), self._z)
        self.prog = prog
        self._cost_eval = self._cost.evaluator()
        self._n_rows = self._nz + n
        self._rows = np.zeros((self._n_rows, self._nz))
        self._rows[:self._nz] = np.eye(self._nz)
        self._row_lo = np.empty(self._n_rows)
        self._row_hi = np.empty(self._n_rows)
        # pitch-rate columns of z (the pitch rows depend on these only) and the relaxation's trials
        self._pitch_columns = np.arange(1, self._nz, 3)
        self._pitch_rate_trials = np.linspace(self._a_min[1], self._a_max[1], 41)
        # constant entries of the per-stage maps of :meth:`prediction` (copied, then filled)
        h, nz = self.step_length, self._nz
        self._velocity_map0 = np.zeros((n, 3, 8))
        self._velocity_map0[:, 0, 0] = self._velocity_map0[:, 1, 1] = self._velocity_map0[:, 2, 2] = 1.0
        self._velocity_map0[:, 0, 5] = h
        self._phi0 = np.zeros((n, 8, 8))
        self._phi0[:, 3, 3], self._phi0[:, 3, 6] = 1.0, h
        self._phi0[:, 4, 4] = 1.0
        self._phi0[:, 5:, 5:] = np.diag(1.0 - self._lag)
        self._forced0 = np.zeros((n, 8, nz + 1))
        self._forced0[:, 5:, :nz] = self._lag[:, None] * self._blocking.reshape(n, 3, nz)
        self._scale = np.concatenate([np.maximum(np.maximum(np.abs(self._lo), np.abs(self._hi)), 1e-3),
                                      np.full(n, self._pitch_max)])
        self._set_turn_box()
        self.chain = SolverChain(prog, self._cost, self._z, self._n_rows, solver_order(config.solver),
                                 osqp_options={"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 4000, "polishing": 1,
                                               "verbose": 0},
                                 active_set=config.active_set, name="guidance", stats=stats)
        """The QP's solvers (active set → ``config.solver`` → the other), counters and solve times."""
        self._warm = self.chain.warm
        self.reference = bool(reference)
        # the compiled update's constants and buffers (allocated once)
        self._kernel_constants = path_qp_constants(
            {"step_length": self.step_length, "period": self.period, "k_v": self.k_v, "k_w": self.k_w,
             "integral_gain": self._kappa, "integral_limit": self._sigma_limit,
             "integral_error_limit": self._sigma_error_limit, "approach_error_max": self._approach_max,
             "pitch_max": self._pitch_max, "surge_speed_min": self._surge_speed_min,
             "surge_speed_max": self._surge_speed_max,
             "along_track_error_max": self._along_max},
            self._lag, self._tracking_tolerance, self._W, self._pitch_rate_trials)
        self._cost_maps = np.ascontiguousarray(np.hstack([self._H_moves, self._blocking_Ra, self._D_Rd[:, :3]]))
        self._H = np.empty((self._nz, self._nz))
        self._kernel_out = np.empty(self._nz + 11)  # b, e_0, ν_c, σ
        self._b = self._kernel_out[:self._nz]
        self._e0 = self._kernel_out[self._nz:self._nz + 5]
        self._nu_c = self._kernel_out[self._nz + 5:self._nz + 8]
        self._stage_move_index = np.ascontiguousarray(self._stage_move, dtype=np.int64)
        self._finish_constants = np.array([*self._a_step, float(self._capability), self._turn_per_speed,
                                           self.k_v, self.k_w])
        self.memory_layout = MemoryLayout([("a_prev", 3), ("v_d", 5), ("sigma", 3), ("plan_u", n),
                                           ("active_set", self._n_rows), ("history", (self._history_len, 6)),
                                           ("history_count", ()), ("initialised", ()), ("acquired", ())])
        """The fields of :meth:`get_memory`."""
        nu0 = np.zeros(5) if initial_speed is None else np.asarray(initial_speed, float)
        self._a_prev = nu0[idx].copy()
        self._v_d = nu0.copy()
        self._sigma = np.zeros(3)
        self._plan_u = np.full(n, max(nu0[0], _MIN_LINEARISATION_SPEED))
        self._initialised = False

    # ------------------------------------------------------------------ memory
    @property
    def memory_size(self) -> int:
        return self.memory_layout.size

    @property
    def path_acquired(self) -> bool:
        """Whether the path has been acquired (latched; module docstring, "Acquisition")."""
        return self._acquired

    def _set_turn_box(self) -> None:
        """The yaw-rate entries of the command box and the surge floor: the approach's until the path is
        acquired (module docstring, "Acquisition")."""
        if not self._capability:
            return
        bound = self._turn_box if self._acquired else self._approach_turn_box
        floor = self._surge_floor if self._acquired else self._approach_surge_floor
        self._a_min[2], self._a_max[2] = -bound, bound
        self._lo[2::3], self._hi[2::3] = -bound, bound
        self._a_min[0] = floor  # through the water: each step writes the box's surge entries from it

    def get_memory(self) -> np.ndarray:
        """Flat memory ``[a_prev (3), v_d (5), σ (3), plan surge (N), active set (n_z + N),
        reference history (6 H), history count (1), initialised (1), path acquired (1)]``
        (:attr:`memory_layout`)."""
        active = self._warm.get_memory() if self._warm is not None else np.zeros(self._n_rows)
        return self.memory_layout.pack(a_prev=self._a_prev, v_d=self._v_d, sigma=self._sigma, plan_u=self._plan_u,
                                       active_set=active, history=self._history,
                                       history_count=float(self._history_count),
                                       initialised=1.0 if self._initialised else 0.0,
                                       acquired=1.0 if self._acquired else 0.0)

    def set_memory(self, memory: np.ndarray) -> None:
        """Restore the memory written by :meth:`get_memory`."""
        f = self.memory_layout.unpack(memory)
        self._a_prev, self._v_d, self._sigma, self._plan_u = f["a_prev"], f["v_d"], f["sigma"], f["plan_u"]
        if self._warm is not None:
            self._warm.set_memory(f["active_set"])
        self._history, self._history_count = f["history"], int(f["history_count"])
        self._initialised = f["initialised"] > 0.5
        acquired = f["acquired"] > 0.5
        if acquired != self._acquired:
            self._acquired = acquired
            self._set_turn_box()

    def initial_memory(self, initial_speed: np.ndarray) -> np.ndarray:
        """The memory of a guidance that has not run yet, with ``ν_0 = initial_speed``."""
        nu0 = np.asarray(initial_speed, float)
        memory = self.memory_layout.zeros()
        self.memory_layout.set(memory, "a_prev", nu0[list(_COMMANDED)])
        self.memory_layout.set(memory, "v_d", nu0)
        self.memory_layout.set(memory, "plan_u", max(float(nu0[0]), _MIN_LINEARISATION_SPEED))
        return memory

    # ------------------------------------------------------------------ model
    def reference_frame_errors(self, state: np.ndarray, reference_pose: np.ndarray) -> np.ndarray:
        """``e = (R_rᵀ(p − p_r), θ − θ_r, ψ − ψ_r)`` with the angle errors wrapped to (−π, π]."""
        th, ps = reference_pose[3], reference_pose[4]
        e = np.empty(5)
        e[:3] = rotation_earth_from_body(th, ps).T @ (state[:3] - reference_pose[:3])
        e[3] = math.remainder(state[3] - th, 2.0 * math.pi)
        e[4] = math.remainder(state[4] - ps, 2.0 * math.pi)
        return e

    def prediction(self, state: np.ndarray, preview: np.ndarray, current: np.ndarray,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """Condensed prediction of the cost outputs ``y_k`` (k = 1 … N) in the moves ``z``.

        Returns ``(Y, y0, a_ref, e0, (G, g0))``: stacked outputs ``y = y0 + Y z`` (5N; per stage the
        position errors and the flight-path and course errors, without the integral term), the
        feed-forward commands ``a_r`` (3N), the measured error ``e_0`` and the pitch-angle error of
        every stage, ``e_θ = g0 + G z`` (N).
        """
        n, h = self.horizon, self.step_length
        ref = preview[:, :5]
        speed_ref = preview[:, 5]
        e = self.reference_frame_errors(state, ref[0])
        # reference rates and path speed on the guidance grid (forward differences)
        dpos = ref[1:, :3] - ref[:-1, :3]
        path_speed = np.sqrt(np.einsum("ki,ki->k", dpos, dpos)) / h
        path_speed = np.where(path_speed > 1e-6, path_speed, speed_ref[:n])
        d_theta = ref[1:, 3] - ref[:-1, 3]
        d_psi = wrap_angle(ref[1:, 4] - ref[:-1, 4])
        pitch_rate = d_theta / h
        yaw_rate = d_psi / h
        cos_theta = np.cos(ref[:n, 3])
        u_m, v_m, w_m, q_m, r_m = (float(x) for x in state[POSE_SIZE:STATE_SIZE])
        psi_m = float(state[4])
        cp, sp = math.cos(psi_m), math.sin(psi_m)
        u_c = cp * current[0] + sp * current[1]  # body-frame surge component of the current
        a_ref = np.empty((n, 3))
        a_ref[:, 0], a_ref[:, 1] = path_speed, pitch_rate
        np.multiply(yaw_rate, cos_theta, out=a_ref[:, 2])
        a_ref = a_ref.reshape(-1)
        k_v, k_w = self.k_v, self.k_w
        # x = (e (5), realised (u, q, r) (3)); one step x_{k+1} = Φ_k x_k + Γ_k a_k + c_k with
        #   position errors stepped exactly between the reference frames of consecutive stages,
        #   e_{k+1} = Q_k (e_k + h d_k − Δp_k), Q_k = R_{k+1}ᵀ R_k, Δp_k = R_kᵀ (p_r,k+1 − p_r,k), and
        #   d_k the vehicle's velocity in frame k, linear in x:
        #   d = (u − v_m e_ψ + w_m e_θ, v + ū e_ψ, w − ū e_θ), v = v_aff + k_v r − u_c e_ψ, w = w_aff + k_w q;
        #   angle errors stepped by h (q, r / cos θ_r) less the reference's own change;
        #   realised rates through first-order lags ρ_{k+1} = ρ_k + α (a_k − ρ_k).
        rotations = _rotations(ref[:, 3], ref[:, 4])
        transposed = rotations[:-1].transpose(0, 2, 1)
        frame_step = rotations[1:].transpose(0, 2, 1) @ rotations[:-1]  # Q_k
        dp = (transposed @ dpos[:, :, None])[:, :, 0]
        u_lin = np.maximum(self._plan_u, _MIN_LINEARISATION_SPEED)
        v_aff = v_m - k_v * r_m - u_c * wrap_angle(ref[:n, 4] - psi_m)
        w_aff = w_m - k_w * q_m
        velocity_map = self._velocity_map0.copy()  # E + h D_k: e_p + h d_k = (E + h D_k) x + h d_aff
        velocity_map[:, 0, 3], velocity_map[:, 0, 4] = h * w_m, -h * v_m
        velocity_map[:, 1, 4] = h * (u_lin - u_c)
        velocity_map[:, 1, 7] = h * k_v + 0.5 * h * h * (u_lin - u_c) / cos_theta
        velocity_map[:, 2, 3] = -h * u_lin
        velocity_map[:, 2, 6] = h * k_w - 0.5 * h * h * u_lin
        phi = self._phi0.copy()
        phi[:, :3] = frame_step @ velocity_map
        phi[:, 4, 7] = h / cos_theta
        d_aff = np.zeros((n, 3))
        d_aff[:, 1], d_aff[:, 2] = h * v_aff, h * w_aff
        offset = np.zeros((n, 8))
        offset[:, :3] = (frame_step @ (d_aff - dp)[:, :, None])[:, :, 0]
        offset[:, 3], offset[:, 4] = -d_theta, -d_psi
        nz = self._nz
        # one product per stage on [∂x/∂z | x]: the last column carries the affine part
        forced = self._forced0.copy()
        forced[:, :, nz] = offset
        trajectory = np.empty((n, 8, nz + 1))
        current_x = np.zeros((8, nz + 1))
        current_x[:5, nz] = e
        current_x[5:, nz] = (u_m, q_m, r_m)
        for k in range(n):
            current_x = np.matmul(phi[k], current_x, out=trajectory[k])
            current_x += forced[k]
        gains = trajectory[:, :, :nz]  # ∂x_{k+1}/∂z
        states = trajectory[:, :, nz]  # affine part of x_{k+1}
        inv_u = (1.0 / u_lin)[:, None]
        Y = np.empty((n, 5, nz))
        y0 = np.empty((n, 5))
        Y[:, :3] = gains[:, :3]
        y0[:, :3] = states[:, :3]
        # flight-path error e_θ − w/ū with w = w_aff + k_w q (realised q)
        Y[:, 3] = gains[:, 3] - (k_w * inv_u) * gains[:, 6]
        y0[:, 3] = states[:, 3] - inv_u[:, 0] * (w_aff + k_w * states[:, 6])
        # course error e_ψ + v/ū with v = v_aff + k_v r − u_c e_ψ (realised r)
        Y[:, 4] = gains[:, 4] * (1.0 - inv_u * u_c) + (k_v * inv_u) * gains[:, 7]
        y0[:, 4] = states[:, 4] * (1.0 - inv_u[:, 0] * u_c) + inv_u[:, 0] * (v_aff + k_v * states[:, 7])
        Y = Y.reshape(5 * n, nz)
        y0 = y0.reshape(-1)
        return Y, y0, a_ref, e, (gains[:, 3], states[:, 3])

    # ------------------------------------------------------------------ step
    def step(self, state: np.ndarray, preview: np.ndarray, current: np.ndarray | None = None) -> np.ndarray:
        """One guidance step; returns ``v_d`` (5) and updates the memory.

        Parameters
        ----------
        state
            Measured plant state ``(η, ν)`` (10); ``ν`` is the over-ground body velocity.
        preview
            ``(η_r, u_sr)`` at ``t + kh``, ``k = 0 … N`` (N+1, 6), ``h`` = ``prediction_period_s``.
        current
            Earth-frame current estimate (3, m/s); zero when omitted.
        """
        stats = self.chain.stats
        start = stats.clock()
        state = np.asarray(state, float)
        preview = np.asarray(preview, float).reshape(-1, 6)
        if preview.shape[0] != self.horizon + 1:
            raise ValueError(f"preview: expected {self.horizon + 1} samples, got {preview.shape[0]}")
        current = np.zeros(3) if current is None else np.asarray(current, float)
        if not self._initialised:
            self._plan_u[:] = max(float(state[5]), _MIN_LINEARISATION_SPEED)
        if self.reference:
            preview, along_shift = self._catch_up_preview(state, preview)
            H, b, e0, nu_c = self._assemble_reference(state, preview, current, along_shift)
            self._limit_surge_through_the_water(float(nu_c[0]), self._turn_speed_cap(preview, current))
        else:  # the same, in one compiled call (history, surge limits through the water included)
            H, b, e0, nu_c, out = self._H, self._b, self._e0, self._nu_c, self._kernel_out
            self._history_count = min(self._history_count + 1, self._history_len)
            self.catch_up_lag_s = 0.0
            record, along_shift = True, 0.0
            while not assemble_path_qp(state, preview, current, self._plan_u, self._a_prev, self._sigma,
                                       self._history, record, along_shift, float(self._a_min[0]), self._surge_cap(),
                                       self._turn_speed_cap(preview, current), self._kernel_constants,
                                       self._stage_move_index, self._cost_maps, self._lo, self._hi, self._rows,
                                       self._row_lo, self._row_hi, H, out):
                # catch-up: the history is recorded; the QP on the re-sampled preview
                preview, along_shift = self._catch_up_from_history(state, preview)
                record = False
            self._sigma = out[self._nz + 8:]  # σ (a view; the memory takes copies)
        nz = self._nz
        if self.reference or not self._acquired:
            if not self._acquired:
                self._latch_acquisition(state, e0)
                if self._acquired:  # the acquired floor, through the water as the update's
                    self._limit_surge_through_the_water(float(nu_c[0]), self._turn_speed_cap(preview, current))
            self._row_lo[:nz], self._row_hi[:nz] = self._lo, self._hi  # the command box (after cap and latch)
        self._step_H, self._step_b = H, b
        solve_start = stats.clock()
        z, _, _ = self.chain.solve(H, b, self._rows, self._row_lo, self._row_hi, self._scale, self._write_program)
        solve_end = stats.clock()
        if z is None:  # every solver failed: hold the previous command
            z = np.tile(self._a_prev, self.n_moves)
        v_d = np.empty(5)  # the plan's surge and the command in place (the memory's own arrays)
        finish_path_step(z, self._a_prev, self._finish_constants, self._stage_move_index, nu_c, self._a_prev,
                         self._plan_u, v_d)
        self._initialised = True
        self._v_d = v_d
        if stats.timing:
            stats.add("guidance.update", (solve_start - start) + (stats.clock() - solve_end))
        return v_d

    def _write_program(self) -> None:
        """The step's cost, command box and pitch rows into the Drake program (only when a Drake
        solver runs)."""
        self._cost_eval.UpdateCoefficients(self._step_H, self._step_b)
        self._box.evaluator().UpdateLowerBound(self._lo)
        self._box.evaluator().UpdateUpperBound(self._hi)
        pitch = slice(self._nz, self._nz + self.horizon)
        self._pitch_rows.evaluator().UpdateCoefficients(self._rows[pitch], self._row_lo[pitch], self._row_hi[pitch])

    def _assemble_reference(self, state: np.ndarray, preview: np.ndarray, current: np.ndarray,
                            along_shift: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The numpy path of the step's update: ``(H, b, e_0, ν_c)``, ``σ`` and the pitch rows
        updated (what :func:`~auv_drake.control.guidance.kernels.assemble_path_qp` computes)."""
        Y, y0, a_ref, e0, pitch = self.prediction(state, preview, current)
        nu_c = body_current_velocity(state[:5], current)  # (u_c, v_c, w_c, 0, 0) in body axes
        # integral states: σ̇ = e_p (conditional integration, clipped)
        if np.all(np.abs(e0[:3]) < self._sigma_error_limit) and self._kappa > 0.0:
            # anti-windup: an error component integrates only while the command that corrects it
            # is realised (along-track: surge; cross-track: yaw rate; vertical: pitch rate)
            realised = np.abs(self._a_prev - state[[5, 8, 9]]) <= self._tracking_tolerance
            self._sigma = self._sigma + self.period * e0[:3] * realised[[0, 2, 1]]
            limit = self._sigma_limit / self._kappa
            np.clip(self._sigma, -limit, limit, out=self._sigma)
        offset = np.zeros(5)
        offset[:3] = self._kappa * self._sigma
        # approach: the cross-track and vertical errors beyond ``approach_error_max_m`` are not priced
        # (a constant shift over the horizon), so a vehicle far off the path approaches it at an angle
        # it can still turn out of (module docstring, "Approach")
        excess = e0[1:3] - np.clip(e0[1:3], -self._approach_max, self._approach_max)
        offset[1:3] -= excess
        offset[0] += along_shift  # catch-up: the along-track term held at its bound ("Catch-up")
        target = y0 + np.tile(offset, self.horizon)
        YW = Y.T * self._W
        H = 2.0 * (YW @ Y) + self._H_moves
        b = 2.0 * (YW @ target - self._blocking_Ra @ a_ref - self._D_Rd[:, :3] @ self._a_prev)
        self._set_pitch_rows(*pitch, preview[1:, 3])
        return H, b, e0, nu_c[:3]

    def _latch_acquisition(self, state: np.ndarray, e0: np.ndarray) -> None:
        """Set the acquired flag once the cross-track and vertical errors and the course error
        ``e_ψ + v/u`` are within their limits (module docstring, "Acquisition")."""
        speed = max(float(state[5]), _MIN_LINEARISATION_SPEED)
        course = math.remainder(float(e0[4]) + float(state[6]) / speed, 2.0 * math.pi)
        if (abs(float(e0[1])) <= self._acquired_error_max and abs(float(e0[2])) <= self._acquired_error_max
                and abs(course) <= self._acquired_course_max):
            self._acquired = True
            self._set_turn_box()

    def _catch_up_preview(self, state: np.ndarray, preview: np.ndarray) -> tuple[np.ndarray, float]:
        """Record ``preview[0]`` in the reference history and return the preview the QP uses with the
        shift of its along-track term: the timed preview and 0, or, when the vehicle is more than
        ``along_track_error_max_m`` behind its timed point, the path from the vehicle's projection
        onto it and ``−along_track_error_max_m`` (module docstring, "Catch-up")."""
        self._history[1:] = self._history[:-1]
        self._history[0] = preview[0]
        self._history_count = min(self._history_count + 1, self._history_len)
        self.catch_up_lag_s = 0.0
        return self._catch_up_from_history(state, preview)

    def _catch_up_from_history(self, state: np.ndarray, preview: np.ndarray) -> tuple[np.ndarray, float]:
        """:meth:`_catch_up_preview` once ``preview[0]`` is recorded in the history."""
        count = self._history_count
        past = self._history[:count]
        ct = np.cos(past[:, 3])
        tangent = np.stack([ct * np.cos(past[:, 4]), ct * np.sin(past[:, 4]), -np.sin(past[:, 3])], axis=1)
        along = np.einsum("ki,ki->k", tangent, state[:3] - past[:, :3])  # e_x to each past point
        if along[0] >= -self._along_max:
            return preview, 0.0
        ahead = np.flatnonzero(along >= 0.0)
        if ahead.size == 0:
            lag_steps = float(count - 1)
        else:
            j = int(ahead[0])
            lag_steps = j - 1 + (0.0 - along[j - 1]) / (along[j] - along[j - 1])
        lag = lag_steps * self.period
        self.catch_up_lag_s = lag
        # the samples at t − lag + kh from the history (past) and the preview (future), interpolated
        times = np.concatenate([-self.period * np.arange(count - 1, -1, -1),
                                self.step_length * np.arange(1, self.horizon + 1)])
        values = np.vstack([past[::-1], preview[1:]])
        values[:, 4] = np.unwrap(values[:, 4])
        wanted = -lag + self.step_length * np.arange(self.horizon + 1)
        out = np.empty_like(preview)
        for column in range(6):
            out[:, column] = np.interp(wanted, times, values[:, column])
        out[:, 4] = wrap_angle(out[:, 4])
        return out, -self._along_max

    def _limit_surge_through_the_water(self, surge_current: float, ground_speed_cap: float = math.inf) -> None:
        """Bound the surge command over ground so that the command through the water, ``u_d − u_c``
        (``u_c`` the body-frame surge component of the current estimate), stays between the floor
        (the turn speed of the rudder, the tube's certified window) and the cap
        (``surge_command_max``): the channel controllers receive ``u_d − u_c``, the rudder turns with
        the speed through the water, and a head current would otherwise raise the speed through the
        water above the cap that keeps start-up inside the surge state box, or a floor over ground
        hold the vehicle faster than the path needs. ``ground_speed_cap``: :meth:`_turn_speed_cap`."""
        low = max(self._surge_speed_min, float(self._a_min[0]) + surge_current)
        high = min(self._surge_speed_max, self._surge_cap() + surge_current, ground_speed_cap)
        self._lo[0::3] = low  # the Drake box gets them when a Drake solver runs
        self._hi[0::3] = max(high, low)

    def _surge_cap(self) -> float:
        """The cap of the surge command through the water: ``surge_command_max``, or in catch-up once
        acquired the certified window's top, so that the tube can engage."""
        return self._acquired_surge_cap if self._acquired and self.catch_up_lag_s > 0.0 else self._surge_command_max

    def _turn_speed_cap(self, preview: np.ndarray, current: np.ndarray) -> float:
        """The speed over ground at which the yaw-rate bound ``r̄`` holds the tightest turn of
        ``preview``, once the path is acquired (module docstring, "Turns"); ``inf`` before, or
        without the capability limits.

        The preview's heading change per distance, ``κ = |Δψ_r| / |Δp_r|`` between consecutive
        samples, is the path's curvature; at a speed ``U`` over ground the course turns at ``U κ``.
        In a current of speed ``c`` the crab angle ``≈ c/U_w`` turns with the course, so the heading
        turns at up to ``U κ (1 + c/U_w)`` (``U_w`` the surge floor through the water); the cap is
        ``r̄ / (max κ (1 + c/U_w))``.
        """
        if not (self._capability and self._acquired):
            return math.inf
        step = np.linalg.norm(np.diff(preview[:, :3], axis=0), axis=1)
        turn = np.abs(wrap_angle(np.diff(preview[:, 4])))
        curvature = float(np.max(turn / np.maximum(step, 1e-6)))
        crab = math.hypot(float(current[0]), float(current[1])) / max(float(self._a_min[0]), _MIN_LINEARISATION_SPEED)
        return self._turn_box / (curvature * (1.0 + crab)) if curvature > 0.0 else math.inf

    def _set_pitch_rows(self, pitch_gain: np.ndarray, pitch_free: np.ndarray,
                        reference_pitch: np.ndarray) -> None:
        """Fill the QP's rows (numpy path): the command box, then ``θ_k = θ_r,k + g0_k + G_k z`` within
        ``±max(θ_max, |θ_r,k| + θ_max/2)`` on every stage, each relaxed to admit the constant pitch-rate
        command (41 trials across the pitch-rate box) whose largest violation is least."""
        nz, n = self._nz, self.horizon
        self._row_lo[:nz], self._row_hi[:nz] = self._lo, self._hi
        self._rows[nz:nz + n] = pitch_gain
        bound = np.maximum(self._pitch_max, np.abs(reference_pitch) + 0.5 * self._pitch_max)
        lo = -bound - reference_pitch - pitch_free
        hi = bound - reference_pitch - pitch_free
        # the pitch rows depend on the pitch-rate moves only; a constant command c gives G z = c Σ_q G
        reachable = np.outer(self._pitch_rate_trials, pitch_gain[:, self._pitch_columns].sum(axis=1))
        violation = np.maximum(reachable - hi, lo - reachable).max(axis=1)
        best = reachable[int(np.argmin(violation))]
        np.minimum(lo, best, out=self._row_lo[nz:nz + n])
        np.maximum(hi, best, out=self._row_hi[nz:nz + n])

    def held_command(self) -> np.ndarray:
        """The previous ``v_d`` (held on a fault)."""
        return self._v_d.copy()
