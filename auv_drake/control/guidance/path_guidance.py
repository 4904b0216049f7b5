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
* **Sway and heave are predicted, not decided**, from the steady sideslip of the channel models in a
  turn and the rotation of the current with the heading, and the **errors are in the path frame of
  the timed reference**, the horizontal velocity linearised about the measured course error (the
  crab): :mod:`~auv_drake.control.guidance.path_prediction`.
* **Course, not heading**: the attitude terms of the cost are the course error over ground
  ``e_ψ + atan2(v, u)`` (linearised about the measured sway and the planned surge; ``e_ψ + v/ū``
  without sway) and the flight-path error ``e_θ − w/ū``; under a current the vehicle crabs, and its
  heading differs from the path tangent by the crab angle, which a heading cost would fight.
* **Offset-free**: integral states ``σ`` of the measured path-frame position error enter the
  position terms of the cost; the cost, its constraints (the command box, the relaxed pitch rows)
  and the approach: :mod:`~auv_drake.control.guidance.path_qp`.

The applied command ramps to the QP's first move under the per-step increment limit of
``GuidanceConfig.increment_max``.

Capability and turns (the yaw-rate bound, the surge floor and caps through the water, the cap at
which the yaw-rate bound holds the preview's tightest turn):
:mod:`~auv_drake.control.guidance.command_limits`. Catch-up (a timetable out of reach: the path
from the vehicle's projection onto it, from the past reference samples):
:mod:`~auv_drake.control.guidance.catch_up`.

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

from auv_drake.control.config import GuidanceConfig
from auv_drake.control.guidance.catch_up import CatchUpReference
from auv_drake.control.guidance.command_limits import COMMANDED, CommandLimits
from auv_drake.control.guidance.compiled_update import CompiledPathUpdate
from auv_drake.control.guidance.path_prediction import (
    MIN_LINEARISATION_SPEED,
    PathPrediction,
    reference_frame_errors,
    steady_sideslip_ratios,
)
from auv_drake.control.guidance.path_qp import PathQp
from auv_drake.control.memory import MemoryLayout
from auv_drake.control.solvers import SolverChain, SolverChainOwner, solver_order
from auv_drake.control.statistics import Statistics
from auv_drake.model.dynamics import body_current_velocity
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["UnderactuatedGuidance"]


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
        speed at which the rudder holds that turn (:mod:`~auv_drake.control.guidance.command_limits`,
        "Capability"); without them (the default) the fixed entries of ``speed_min``/``speed_max``.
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
    held_yaw_rate
        The yaw rate the channel controller holds in a steady turn (rad/s, at most ``yaw_rate_max``;
        the tube's nominal keeps its sway inside its box, :func:`~auv_drake.systems.guidance.guidance_limits`):
        the rate of the turn-speed cap in catch-up (:mod:`~auv_drake.control.guidance.command_limits`,
        "Turns"); ``None``: ``yaw_rate_max``.
    cell_yaw_rate_max, cell_held_yaw_rate
        The yaw-rate bound and the held turn per speed cell of the tube controller (rad/s; each at
        least ``yaw_rate_max``): :meth:`select_speed_cell` makes one cell's the acquired bound
        (:mod:`~auv_drake.control.guidance.command_limits`, "Speed cells"); ``None``: ``yaw_rate_max``
        in every cell.
    """

    def __init__(self, config: GuidanceConfig, vehicle: VehicleParameters, period: float,
                 initial_speed: np.ndarray | None = None, yaw_rate_max: float | None = None,
                 rudder_max: float | None = None, surge_min: float | None = None,
                 approach_yaw_rate_max: float | None = None, surge_max: float | None = None,
                 stats: Statistics | None = None, reference: bool = False,
                 held_yaw_rate: float | None = None, cell_yaw_rate_max: tuple[float, ...] | None = None,
                 cell_held_yaw_rate: tuple[float, ...] | None = None) -> None:
        self.config = config
        law = config.underactuated
        self.period = float(period)
        self.step_length = float(law.prediction_period_s)
        self.blocks = tuple(int(b) for b in law.move_blocks)
        self.horizon = sum(self.blocks)  # N stages of h
        self.n_moves = len(self.blocks)
        self.k_v, self.k_w = steady_sideslip_ratios(vehicle)
        self._nz = 3 * self.n_moves
        self._path_model = PathPrediction(law, self.k_v, self.k_w)
        self._stage_move = self._path_model.stage_move  # a_k = (Bl z)_k: stage k uses move j(k)
        self._limits = CommandLimits(config, vehicle, self.n_moves, yaw_rate_max=yaw_rate_max, rudder_max=rudder_max,
                                     surge_min=surge_min, approach_yaw_rate_max=approach_yaw_rate_max,
                                     surge_max=surge_max, held_yaw_rate=held_yaw_rate,
                                     cell_yaw_rate_max=cell_yaw_rate_max, cell_held_yaw_rate=cell_held_yaw_rate)
        self._acquired_error_max = float(law.acquired_error_max_m)
        self._acquired_course_max = math.radians(float(law.acquired_course_error_max_deg))
        self._acquired = False
        self._catch_up = CatchUpReference(law, self.period, self.step_length, self.horizon)
        limits = self._limits
        self._qp = qp = PathQp(law, self._path_model.blocking, limits.lo, limits.hi, limits.scale,
                               (limits.a_min[1], limits.a_max[1]))
        self.prog = qp.prog
        self.chain = SolverChain(qp.prog, qp.cost, qp.z, qp.n_rows, solver_order(config.solver),
                                 osqp_options={"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 4000, "polishing": 1,
                                               "verbose": 0},
                                 active_set=config.active_set, name="guidance", stats=stats)
        """The QP's solvers (active set → ``config.solver`` → the other), counters and solve times."""
        self._warm = self.chain.warm
        self.reference = bool(reference)
        self._compiled = CompiledPathUpdate(self.period, self._path_model, limits, qp, self._catch_up)
        self.memory_layout = MemoryLayout([("a_prev", 3), ("v_d", 5), ("sigma", 3), ("plan_u", self.horizon),
                                           ("active_set", qp.n_rows), ("history", (self._catch_up.length, 6)),
                                           ("history_count", ()), ("initialised", ()), ("acquired", ()),
                                           ("catching_up", ())])
        """The fields of :meth:`get_memory`."""
        nu0 = np.zeros(5) if initial_speed is None else np.asarray(initial_speed, float)
        self._a_prev = nu0[np.asarray(COMMANDED)].copy()
        self._v_d = nu0.copy()
        self._sigma = np.zeros(3)
        self._plan_u = np.full(self.horizon, max(nu0[0], MIN_LINEARISATION_SPEED))
        self._initialised = False

    # ------------------------------------------------------------------ memory
    @property
    def memory_size(self) -> int:
        return self.memory_layout.size

    @property
    def path_acquired(self) -> bool:
        """Whether the path has been acquired (latched; module docstring, "Acquisition")."""
        return self._acquired

    @property
    def catch_up_lag_s(self) -> float:
        """The last step's catch-up lag ``λ`` (s; :mod:`~auv_drake.control.guidance.catch_up`), zero
        on the timed reference."""
        return self._catch_up.lag_s

    def get_memory(self) -> np.ndarray:
        """Flat memory ``[a_prev (3), v_d (5), σ (3), plan surge (N), active set (n_z + N),
        reference history (6 H), history count (1), initialised (1), path acquired (1), catching up (1)]``
        (:attr:`memory_layout`)."""
        active = self._warm.get_memory() if self._warm is not None else np.zeros(self._qp.n_rows)
        return self.memory_layout.pack(a_prev=self._a_prev, v_d=self._v_d, sigma=self._sigma, plan_u=self._plan_u,
                                       active_set=active, history=self._catch_up.history,
                                       history_count=float(self._catch_up.count),
                                       initialised=1.0 if self._initialised else 0.0,
                                       acquired=1.0 if self._acquired else 0.0,
                                       catching_up=1.0 if self._catch_up.engaged else 0.0)

    def set_memory(self, memory: np.ndarray) -> None:
        """Restore the memory written by :meth:`get_memory`."""
        f = self.memory_layout.unpack(memory)
        self._a_prev, self._v_d, self._sigma, self._plan_u = f["a_prev"], f["v_d"], f["sigma"], f["plan_u"]
        if self._warm is not None:
            self._warm.set_memory(f["active_set"])
        self._catch_up.history, self._catch_up.count = f["history"], int(f["history_count"])
        self._catch_up.engaged = f["catching_up"] > 0.5
        self._initialised = f["initialised"] > 0.5
        acquired = f["acquired"] > 0.5
        if acquired != self._acquired:
            self._acquired = acquired
            self._limits.set_turn_box(acquired)

    def initial_memory(self, initial_speed: np.ndarray) -> np.ndarray:
        """The memory of a guidance that has not run yet, with ``ν_0 = initial_speed``."""
        nu0 = np.asarray(initial_speed, float)
        memory = self.memory_layout.zeros()
        self.memory_layout.set(memory, "a_prev", nu0[list(COMMANDED)])
        self.memory_layout.set(memory, "v_d", nu0)
        self.memory_layout.set(memory, "plan_u", max(float(nu0[0]), MIN_LINEARISATION_SPEED))
        return memory

    def select_speed_cell(self, cell: int) -> None:
        """Bound the yaw-rate command by speed cell ``cell``'s turn once the path is acquired
        (:meth:`CommandLimits.select_cell <auv_drake.control.guidance.command_limits.CommandLimits.select_cell>`):
        the cell the tube controller ran in at the previous step."""
        self._limits.select_cell(cell)

    def hand_back_limits(self, handed_back: bool) -> None:
        """The nominal MPC's limits once the tube controller has handed its tube back to the start-up
        OCP, the tube controller's before (:meth:`CommandLimits.hand_back
        <auv_drake.control.guidance.command_limits.CommandLimits.hand_back>`)."""
        self._limits.hand_back(handed_back)

    # ------------------------------------------------------------------ model
    def reference_frame_errors(self, state: np.ndarray, reference_pose: np.ndarray) -> np.ndarray:
        """``e = (R_rᵀ(p − p_r), θ − θ_r, ψ − ψ_r)`` with the angle errors wrapped to (−π, π]
        (:func:`~auv_drake.control.guidance.path_prediction.reference_frame_errors`)."""
        return reference_frame_errors(state, reference_pose)

    def prediction(self, state: np.ndarray, preview: np.ndarray, current: np.ndarray,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """Condensed prediction of the cost outputs ``y_k`` (k = 1 … N) in the moves ``z`` at the
        previous plan's surge
        (:meth:`~auv_drake.control.guidance.path_prediction.PathPrediction.predict`).

        Returns ``(Y, y0, a_ref, e0, (G, g0))``: stacked outputs ``y = y0 + Y z`` (5N; per stage the
        position errors and the flight-path and course errors, without the integral term), the
        feed-forward commands ``a_r`` (3N), the measured error ``e_0`` and the pitch-angle error of
        every stage, ``e_θ = g0 + G z`` (N).
        """
        return self._path_model.predict(state, preview, current, self._plan_u)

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
            self._plan_u[:] = max(float(state[5]), MIN_LINEARISATION_SPEED)
        self._catch_up.timetable_out_of_reach = self._limits.observe_timetable(preview, current)
        if self.reference:
            preview = self._catch_up.preview(
                state, preview, self._limits.catch_up_speed(state, preview, current, self._acquired))
            H, b, e0, nu_c = self._assemble_reference(state, preview, current)
            self._limit_surge(float(nu_c[0]), preview, current)
        else:  # the same, in one compiled call (history, surge limits through the water included)
            H, b, e0, nu_c, self._sigma, preview = self._compiled.assemble(state, preview, current, self._plan_u,
                                                                          self._a_prev, self._sigma, self._acquired)
        nz, qp, limits = self._nz, self._qp, self._limits
        if self.reference or not self._acquired:
            if not self._acquired:
                self._latch_acquisition(state, e0)
                if self._acquired:  # the acquired floor, through the water as the update's
                    self._limit_surge(float(nu_c[0]), preview, current)
            qp.row_lo[:nz], qp.row_hi[:nz] = limits.lo, limits.hi  # the command box (after cap and latch)
        self._step_H, self._step_b = H, b
        solve_start = stats.clock()
        z, _, _ = self.chain.solve(H, b, qp.rows, qp.row_lo, qp.row_hi, qp.scale, self._write_program)
        solve_end = stats.clock()
        if z is None:  # every solver failed: hold the previous command
            z = np.tile(self._a_prev, self.n_moves)
        v_d = self._compiled.finish(z, self._a_prev, nu_c, self._plan_u)  # a_prev, plan surge in place
        self._initialised = True
        self._v_d = v_d
        if stats.timing:
            stats.add("guidance.update", (solve_start - start) + (stats.clock() - solve_end))
        return v_d

    def _assemble_reference(self, state: np.ndarray, preview: np.ndarray, current: np.ndarray,
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The numpy path of the step's update: ``(H, b, e_0, ν_c)``, ``σ`` and the pitch rows
        updated (what :func:`~auv_drake.control.guidance.kernels.assemble_path_qp` computes)."""
        Y, y0, a_ref, e0, pitch = self.prediction(state, preview, current)
        nu_c = body_current_velocity(state[:5], current)  # (u_c, v_c, w_c, 0, 0) in body axes
        self._sigma = self._qp.integrate(self._sigma, e0, self._a_prev, state, self.period, preview[0, 3])
        H, b = self._qp.assemble_cost(Y, y0, a_ref, e0, self._sigma, self._a_prev)
        self._qp.set_pitch_rows(self._limits.lo, self._limits.hi, *pitch, preview[1:, 3])
        return H, b, e0, nu_c[:3]

    def _limit_surge(self, surge_current: float, preview: np.ndarray, current: np.ndarray) -> None:
        """The box's surge entries through the water for the step's acquisition, catch-up and
        preview (:meth:`~auv_drake.control.guidance.command_limits.CommandLimits.limit_surge_through_the_water`)."""
        acquired, catching_up = self._acquired, self._catch_up.lag_s > 0.0
        limits = self._limits
        limits.limit_surge_through_the_water(surge_current, acquired, catching_up,
                                             limits.turn_speed_cap(preview, current, acquired, catching_up),
                                             limits.step_surge_floor(acquired, catching_up))

    def _latch_acquisition(self, state: np.ndarray, e0: np.ndarray) -> None:
        """Set the acquired flag once the cross-track and vertical errors and the course error
        ``e_ψ + v/u`` are within their limits (module docstring, "Acquisition")."""
        speed = max(float(state[5]), MIN_LINEARISATION_SPEED)
        course = math.remainder(float(e0[4]) + float(state[6]) / speed, 2.0 * math.pi)
        if (abs(float(e0[1])) <= self._acquired_error_max and abs(float(e0[2])) <= self._acquired_error_max
                and abs(course) <= self._acquired_course_max):
            self._acquired = True
            self._limits.set_turn_box(acquired=True)

    def _write_program(self) -> None:
        """The step's cost, command box and pitch rows into the Drake program (only when a Drake
        solver runs)."""
        self._qp.write_program(self._step_H, self._step_b, self._limits.lo, self._limits.hi)

    def held_command(self) -> np.ndarray:
        """The previous ``v_d`` (held on a fault)."""
        return self._v_d.copy()
