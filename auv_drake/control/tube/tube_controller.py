"""Tube MPC controller core composing the three channel OCPs (paper Algorithm 2, eqs. 14 and 38).

One call of :meth:`TubeController.step` per control period, after the LMPC (``v_d``) and the event
trigger (``mode``) of the *same* step — no sample delay::

    for each channel c (surge first, then heading and depth):
        x_c     = measured channel state            (surge u; heading (v, r); depth (w, q))
        mode    = startup  → OCP "guarded"  from x̄ := x_c      (original input/rate, X ⊖ s_1 Ω at stage 1)
                  rigid    → OCP "rigid"    from x̄              (eq. 14, offline tightening)
                  flexible → OCP "flexible" from x̄              (eq. 38 fast path; if it fails,
                             OCP "rigid" from x̄, the rigid retry)
        τ_c     = sat(ū_0 + K (x_c − x̄))                        (Algorithm 2, line 8)
                  (stage-0 input/rate rows of the OCP imposed exactly on this τ_c, see
                  ChannelOcp.solve(feedback, applied_prev))
        x̄      ← x̄_1 predicted by the QP's own model

``variant = "mpc"`` is the nominal-MPC baseline: every step is the ``startup`` OCP from
the measured state and ``τ = ū_0`` (no tube, no feedback term), whatever ``mode`` says.

Preconditions the loop keeps (``docs/design.md`` §9, §11):

- *nominal box*: in the tube modes every channel's nominal state rows are intersected with the box
  the additive mismatch bound covers (:class:`~auv_drake.control.tube.ocp.bounds.NominalBox`), and the
  tube engages only from a measured state inside it (``x̄_0 = x``);
- *speed range* (``config.hold_speed_range``): the surge nominal is kept in the heading/depth
  ``speed_range`` shrunk by the support of the surge tube ``h_u = sqrt(γ (P⁻¹)_uu)``, so that the
  measured speed ``x̄ + z`` stays in the range while ``z ∈ Ω``;
- *start-up*: the tube controllers' start-up OCP keeps its stage-1 state rows in ``X ⊖ s_1 Ω``
  (``guarded``, :func:`~auv_drake.control.tube.ocp.bounds.startup_guard`), so a start-up step from
  ``x̄ = x`` (``z_0 = 0``) ends inside ``X``; the tube engages once the guidance has acquired the
  path and the measured speed is in the certified range (:mod:`~auv_drake.control.tube.trigger`).

``tube_level`` (:class:`~auv_drake.control.tube.step_info.TubeStepInfo` and the Drake signal) is
the error level relative to the *active* tube: in rigid mode ``sqrt(z'Pz/γ)`` (Ω), in flexible
mode ``sqrt(z'Pz/γ) / s_1`` with ``s_1`` the level the previous step's QP tightened its stage 1 for
(eq. 38) — ``≤ 1`` means inside the tube the QP relied on. ``omega_level`` is ``sqrt(z'Pz/γ)`` in rigid-tube units.

When the mode leaves ``startup`` the tube engages with the nominal state equal to the measured one (``z
= 0``). In flexible mode the tube starts each step at the measured level ``s_0 = sqrt(z'Pz/γ)``
(``flexible_initial_level = "measured"``, default) or at 0 (``"zero"``). Engagement is *deferred*
(the step runs as start-up) while the tube OCP from the measured state is infeasible in some channel
— typically the previous nominal input lies outside the tightened input set and the tightened rate
limit cannot bring it back in the first stage (surge at full thrust at the moment the speed enters
the certified range). ``info.mode`` is the mode actually applied; metrics should count it, not
the trigger's request. Once engaged, an infeasible OCP is a counted fallback — in flexible mode
only after the channel's rigid retry failed too: a failed flexible QP is solved once more with the
rigid tube (eq. 14) from the same nominal, for that step (counted ``rigid_retries``; the channel's
active level is then 1, the rigid tube).

Hand-back (``config.hand_back_after_breach_s``, ``docs/design.md`` §9): once engaged, a run of
:attr:`TubeController.hand_back_steps` consecutive steps that start with the measured error outside
the active tube in some channel hands the run back to the start-up OCP for good
(:meth:`TubeController._update_hand_back`, :attr:`TubeController.hand_back`; ``info.handed_back``).

Speed cells (``synthesis.speed_cells > 1``, ``docs/design.md`` §11.1): heading and depth have one
tube and one OCP per cell of the surge-speed schedule, surge one tube whose nominal is held in the
active cell's window. Before engagement the cell follows the measured speed; in tube mode the
controller moves to the neighbouring cell the surge command points to once the surge nominal is
inside that cell's window and the tube can re-engage there (:meth:`TubeController._maybe_switch_cell`):
heading and depth restart from ``x̄ = x`` under the new cell's certificates, surge keeps its
nominal. ``info.speed_cell`` is the cell the step ran in. The cells' tubes, OCPs and the active
cell are a :class:`~auv_drake.control.tube.speed_cells.SpeedCells` (:attr:`TubeController.cells`).

Scheduling (:func:`~auv_drake.control.tube.channel_pass.run_channel_pass`, the one channel pass of
both the step and the trial solve before an engagement): the heading and depth models at stage
``k`` use the *measured* surge speed propagated with the change the surge channel's nominal plan of
the same step predicts,
``ū_k = u_meas + (x̄_surge,k − x̄_surge,0)`` (propagated with the predicted surge speed; the
synthesis' ``speed_hold = "predicted"`` bound and its ``speed_range`` refer to the measured
speed, ``docs/decisions-synthesis.md``). Known
terms (:func:`~auv_drake.model.channels.channel_known_term`: restoring moment at the measured
pitch, cross-plane Coriolis, the surge–pitch inertial coupling with the surge force just computed)
are evaluated from the measurement and held over the horizon.

Memory (explicit, flat; :meth:`TubeController.get_memory`): the layout of
:class:`~auv_drake.control.tube.tube_memory.TubeMemory` (its module docstring).

The heading and depth OCP memory slots hold the active speed cell's OCPs; a cell switch hands the
new cell's OCPs the plans and warm starts of the old ones, so an inactive cell's memory never matters.

Counters (``qp_failures``, ``fallbacks``, ``rigid_retries`` per channel and in total) and per-part
times live in the controller's :class:`~auv_drake.control.statistics.Statistics` (:attr:`TubeController.stats`:
``"tube.step"``, ``"<channel>.step"`` per step, and the channel OCPs' own keys).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from auv_drake.control.config import ControllersConfig
from auv_drake.control.statistics import Statistics
from auv_drake.control.tube.channel_ocp import ChannelOcp, ChannelSolution
from auv_drake.control.tube.channel_pass import ChannelStart, KnownTerms, inside_nominal_boxes, run_channel_pass
from auv_drake.control.tube.ocp.assembly import AssemblerFactory
from auv_drake.control.tube.speed_cells import SpeedCells
from auv_drake.control.tube.step_info import IN_TUBE_TOLERANCE, StepRecorder, TubeStepInfo
from auv_drake.control.tube.trigger import TubeMode
from auv_drake.control.tube.tube_memory import TubeMemory
from auv_drake.model.channels import CHANNEL_ROWS, CHANNELS
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["TubeController", "VARIANTS", "KnownTerms", "TubeStepInfo"]

VARIANTS = ("tube", "mpc")

_ROWS = {c: np.array(CHANNEL_ROWS[c], dtype=np.intp) for c in CHANNELS}
_STEP_KEYS = {c: f"{c}.step" for c in CHANNELS}


class TubeController:
    """The tube MPC (``rtmpc``/``atmpc``) or the nominal MPC baseline (``mpc``).

    Parameters
    ----------
    vehicle
        Coefficients (controller model, ``δ_CD = 0``).
    tubes
        Per-channel offline data: a mapping ``{"surge": ChannelTube, ...}`` or an object with a
        ``channel(name)`` method (:class:`~auv_drake.synthesis.results.TubeSynthesis`).
    config
        Weights and options of the three channel OCPs.
    period
        Control period ``T`` (s).
    actuator_magnitude, actuator_rate
        ``|τ| ≤`` and ``|Δτ| ≤`` per step (3, SI), from the scenario's actuator limits.
    variant
        ``tube`` or ``mpc``.
    initial_input
        ``τ`` assumed applied before the first step (default zeros).
    stats
        Counters and timing samples (shared with the rest of the controller); new if omitted.
    assembler
        The channel OCPs' QP assembler (:class:`~auv_drake.control.tube.channel_ocp.ChannelOcp`);
        default the compiled kernel.
    """

    def __init__(self, vehicle: VehicleParameters, tubes, config: ControllersConfig, period: float,
                 actuator_magnitude: np.ndarray, actuator_rate: np.ndarray, variant: str = "tube",
                 initial_input: np.ndarray | None = None, stats: Statistics | None = None,
                 assembler: AssemblerFactory | None = None) -> None:
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}; got {variant!r}")
        self.vehicle, self.variant, self.config, self.period = vehicle, variant, config, float(period)
        self.magnitude = np.asarray(actuator_magnitude, float).reshape(3)
        self.rate = np.asarray(actuator_rate, float).reshape(3)
        self.stats = Statistics() if stats is None else stats
        self.cells = SpeedCells(vehicle, tubes, config, self.period, self.stats, variant == "tube", assembler)
        """The speed cells: per-cell tubes and OCPs and the active cell (one cell without cells)."""
        tau0 = np.zeros(3) if initial_input is None else np.asarray(initial_input, float).reshape(3)
        self._memory = TubeMemory(self.cells.memory_sizes(), tau0)
        self.memory_layout = self._memory.layout
        """The fields of :meth:`get_memory` (:class:`~auv_drake.control.tube.tube_memory.TubeMemory`)."""
        self._magnitude, self._rate = self.magnitude.tolist(), self.rate.tolist()
        self._known = KnownTerms(vehicle)
        self._step_levels: dict[str, tuple[np.ndarray, float, float]] = {}
        breach = config.hand_back_after_breach_s
        self.hand_back_steps = None if breach is None or variant != "tube" else max(
            1, math.ceil(float(breach) / self.period - 1e-9))
        """Consecutive tube-mode steps outside the tube after which the tube is handed back
        (``config.hand_back_after_breach_s`` in periods; ``None``: never)."""

    # ------------------------------------------------------------------ speed cells
    speed_cell = property(lambda self: self.cells.index, doc="Index of the active speed cell (0 without cells).")
    speed_window = property(lambda self: self.cells.window,
                            doc="The surge nominal's window of the active speed cell (``None`` unless "
                                "``hold_speed_range``).")
    cell_tubes = property(lambda self: self.cells.tubes, doc="Per speed cell, the channel tubes.")
    cell_ranges = property(lambda self: self.cells.ranges, doc="Per speed cell, its speed range ([None]: no cells).")
    cell_windows = property(lambda self: self.cells.windows, doc="Per speed cell, the surge nominal's window.")

    tubes = property(lambda self: self.cells.active_tubes, doc="The active speed cell's channel tubes.")
    ocps = property(lambda self: self.cells.active_ocps, doc="The active speed cell's channel OCPs.")

    def surge_speed_window(self, cell: int | None = None) -> tuple[float, float]:
        """The surge nominal's window of speed cell ``cell`` (default the active one,
        :meth:`~auv_drake.control.tube.speed_cells.SpeedCells.surge_speed_window`)."""
        return self.cells.surge_speed_window(cell)

    # ------------------------------------------------------------------ memory
    memory_size = property(lambda self: self.memory_layout.size, doc="Size of :meth:`get_memory`.")

    def get_memory(self) -> np.ndarray:
        """The flat memory vector (layout in the module docstring, fields in :attr:`memory_layout`)."""
        return self._memory.pack(self.cells)

    def set_memory(self, memory: np.ndarray) -> None:
        self._memory.unpack(memory, self.cells)

    # ------------------------------------------------------------------ counters
    qp_failures = property(lambda self: sum(o.qp_failures for o in self.ocps.values()),
                           doc="Failed channel QPs of the active cell's OCPs.")
    fallbacks = property(lambda self: sum(o.fallbacks for o in self.ocps.values()),
                         doc="Channel steps answered with the shifted plan.")
    rigid_retries = property(lambda self: sum(o.rigid_retries for o in self.ocps.values()),
                             doc="Failed flexible channel QPs retried with the rigid tube.")

    # ------------------------------------------------------------------ step
    def step(self, t: float, measured_state: np.ndarray, v_d: np.ndarray,
             mode: TubeMode | int = TubeMode.STARTUP) -> tuple[np.ndarray, TubeStepInfo]:
        """One control step (paper Algorithm 2, lines 3–8).

        Parameters
        ----------
        t
            Time (s), for the record only.
        measured_state
            ``(η, ν)`` (10) at this step.
        v_d
            LMPC speed command ``(u, v, w, q, r)`` of this step.
        mode
            Trigger output of this step (ignored by ``variant = "mpc"``).

        Returns
        -------
        tau
            ``(F_x, δ_r, δ_s)``, saturated to the actuator magnitude (and rate, if
            ``rate_saturation``).
        info
            The step's :class:`~auv_drake.control.tube.step_info.TubeStepInfo`. Times: :attr:`stats`
            (``"tube.step"``, ``"<channel>.step"``).
        """
        stats = self.stats
        t_start = stats.clock()
        if stats.calls is not None:
            stats.calls.append(("step", t))
        state = np.asarray(measured_state, float)
        pose, nu = state[:5], state[5:]
        v_d = np.asarray(v_d, float)
        requested = TubeMode(int(mode)) if self.variant == "tube" else TubeMode.STARTUP
        memory = self._memory
        self._step_levels = {}
        if requested != TubeMode.STARTUP and self._update_hand_back(t, nu):
            requested = TubeMode.STARTUP
        engaged_now = requested != TubeMode.STARTUP and memory.in_startup
        cell_switched = False
        if len(self.cells) > 1:
            if engaged_now or requested == TubeMode.STARTUP:
                self.cells.select_for(float(nu[0]))
            else:
                cell_switched = self._maybe_switch_cell(state, v_d, requested)
        if engaged_now and not self._tube_feasible_from(state, v_d, requested):
            requested, engaged_now = TubeMode.STARTUP, False  # engagement deferred (docstring)
        mode = requested
        startup = mode == TubeMode.STARTUP
        ocp_mode = "guarded" if startup and self.variant == "tube" else mode.label
        reinit = startup or engaged_now or not memory.started
        restart = {c: reinit or (cell_switched and c != "surge") for c in CHANNELS}  # a switch re-engages h/d
        record = StepRecorder(nu)

        def start(i: int, c: str, ocp: ChannelOcp) -> ChannelStart:
            return self._start_channel(i, c, ocp, nu, ocp_mode, startup, restart[c], record)

        def settle(i: int, c: str, begin: ChannelStart, sol: ChannelSolution) -> float:
            return self._settle_channel(i, c, begin, sol, startup, record)

        run_channel_pass(self.ocps, self._known, pose, nu, v_d, ocp_mode, start, settle, sqp_iterations=True,
                         rigid_retry=ocp_mode == "flexible", timing=(stats, _STEP_KEYS))
        memory.tau_prev, memory.last_mode, memory.started = record.tau.copy(), mode, True
        info = record.info(t, mode, engaged_now, self.cells.index, cell_switched, memory.hand_back_time is not None)
        stats.record("tube.step", t_start)
        return record.tau, info

    def _levels(self, c: str, x: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Channel ``c``'s error ``z = x − x̄``, its level ``sqrt(z'Pz/γ)`` (rigid units) and the level
        relative to the active tube (``s_1`` of the last flexible QP, 1 after a rigid step)."""
        memory = self._memory
        z = x - memory.x_bar[c]
        _, P, gamma, _ = self.cells.feedback
        level = float(np.sqrt(max(float(z @ P[c] @ z), 0.0) / gamma[c])) if gamma[c] > 0 else 0.0
        active = memory.active[c]
        relative = level / active if active > 1e-12 else (0.0 if level == 0.0 else np.inf)
        return z, level, relative

    def _update_hand_back(self, t: float, nu: np.ndarray) -> bool:
        """Count this step's breach and return whether it runs on the start-up OCP because the tube has
        been handed back (``config.hand_back_after_breach_s``; ``docs/design.md`` §9, "Hand-back").

        In tube mode, a step that starts with the measured error outside the active tube in some
        channel (relative level above ``1 + IN_TUBE_TOLERANCE``, the step record's ``in_tube`` test)
        counts one breach step, a step inside every tube resets the count; at
        :attr:`hand_back_steps` consecutive breach steps the tube is handed back for the rest of the
        run, the time and the channel with the largest relative level kept in the memory.
        """
        memory = self._memory
        if memory.hand_back_time is not None:
            return True
        if self.hand_back_steps is None or memory.in_startup:
            return False
        levels = self._step_levels  # kept for the channel starts of this step (same x̄ unless restarted)
        for c in CHANNELS:
            levels[c] = self._levels(c, nu[_ROWS[c]])
        relative = [levels[c][2] for c in CHANNELS]
        worst = int(np.argmax(relative))
        memory.breach_steps = memory.breach_steps + 1 if relative[worst] > 1.0 + IN_TUBE_TOLERANCE else 0
        if memory.breach_steps < self.hand_back_steps:
            return False
        memory.hand_back_time, memory.hand_back_channel = float(t), worst
        return True

    @property
    def hand_back(self) -> tuple[float, str] | None:
        """``(time, channel)`` of the hand-back to the start-up OCP (:meth:`_update_hand_back`), or ``None``."""
        memory = self._memory
        if memory.hand_back_time is None:
            return None
        return memory.hand_back_time, CHANNELS[memory.hand_back_channel]

    def _start_channel(self, i: int, c: str, ocp: ChannelOcp, nu: np.ndarray, ocp_mode: str, startup: bool,
                       restart: bool, record: StepRecorder) -> ChannelStart:
        """Channel ``c``'s OCP start of this step: ``x̄ = x`` when (re-)engaging, the error level
        ``sqrt(z'Pz/γ)`` (rigid units) and relative to the active tube, ``s_0``, the feedback ``K z``."""
        x, memory = nu[_ROWS[c]], self._memory
        if restart:
            memory.x_bar[c] = x.copy()
            memory.active[c] = 1.0
        x_bar = memory.x_bar[c]
        cached = None if restart else self._step_levels.get(c)
        z, level, relative = cached if cached is not None else self._levels(c, x)
        K = self.cells.feedback[0]
        s0 = level if (ocp_mode == "flexible" and ocp.config.flexible_initial_level == "measured") else 0.0
        record.start(c, z, relative, level, s0)
        feedback = 0.0 if startup else float(K[c] @ z)
        return ChannelStart(x_bar, memory.u_prev[c], float(memory.tau_prev[i]), s0, feedback)

    def _settle_channel(self, i: int, c: str, begin: ChannelStart, sol: ChannelSolution, startup: bool,
                        record: StepRecorder) -> float:
        """``τ_c = sat(ū_0 + K z)`` (Algorithm 2, line 8; also rate-limited around ``τ_{k−1}`` where no
        QP row on the actual input held it: a relaxed or a fallback step) and the memory update: ``x̄ ← x̄_1`` of the
        QP's own prediction, ``ū_{k−1} ← ū_0``, the active level ``s_1`` (1 after a rigid step)."""
        u0 = sol.u0
        raw = u0 if startup else u0 + begin.feedback
        mag = self._magnitude[i]
        value = min(max(raw, -mag), mag)
        if self.config.rate_saturation or sol.input_rows_relaxed or not sol.success:  # no QP row held it
            value = min(max(value, begin.applied_prev - self._rate[i]), begin.applied_prev + self._rate[i])
        memory = self._memory
        memory.x_bar[c] = sol.plan_x[1].copy()
        memory.u_prev[c] = u0
        memory.active[c] = float(sol.s[1]) if sol.mode == "flexible" else 1.0
        record.settle(i, c, _ROWS[c], begin.x_bar, raw, value, sol)
        return value

    def _maybe_switch_cell(self, state: np.ndarray, v_d: np.ndarray, mode: TubeMode) -> bool:
        """In tube mode: move to the neighbouring cell the surge command points to
        (:meth:`SpeedCells.switch_target <auv_drake.control.tube.speed_cells.SpeedCells.switch_target>`)
        if the tube can re-engage there.

        Heading and depth re-engage under the neighbour's certificates with ``x̄ = x`` (the same
        checks as the first engagement, :meth:`_tube_feasible_from`); the surge nominal is kept, so
        the measured speed ``x̄_u + z_u`` stays inside the new cell's range. Otherwise the cell is
        kept (the measured speed stays in the old cell's range by the same argument). Without
        ``hold_speed_range`` there are no windows and no switch in tube mode (the speed
        precondition is then only reported).
        """
        target = self.cells.switch_target(float(v_d[0]), float(self._memory.x_bar["surge"][0]))
        if target is None:
            return False
        previous = self.cells.index
        self.cells.switch_to(target)
        # the trial restores the memory and the counters itself; the old cell's OCPs were not touched
        if self._tube_feasible_from(state, v_d, mode, surge_start=self._memory.x_bar["surge"]):
            return True
        self.cells.activate(previous)
        return False

    def _tube_feasible_from(self, state: np.ndarray, v_d: np.ndarray, mode: TubeMode,
                            surge_start: np.ndarray | None = None) -> bool:
        """Whether the tube can engage with ``x̄ = x``: the measured state is inside every channel's
        nominal box (for surge the speed window), the previous input inside its nominal input bound,
        and every channel's tube OCP is feasible with its terminal constraint met (trial solve,
        memory restored). The surge channel's rate limit makes the applied thrust a state the
        terminal set does not cover: engaging at full thrust left the next QPs infeasible.

        ``surge_start``: start surge from this nominal instead of the measurement (a speed-cell
        switch re-engages heading and depth only; surge must then be feasible, its terminal
        constraint may stay relaxed: its slack measures a command it cannot reach, e.g. a stop
        command while the vehicle is ahead of the path, in either cell). No rigid retry here."""
        pose, nu = state[:5], state[5:]
        starts = {c: nu[_ROWS[c]] for c in CHANNELS}
        if surge_start is not None:
            starts["surge"] = np.asarray(surge_start, float)
        memory = self._memory
        if not inside_nominal_boxes(self.ocps, starts, memory.tau_prev):
            return False
        saved, counters = self.get_memory(), self.stats.counters()

        def start(i: int, c: str, ocp: ChannelOcp) -> ChannelStart:
            return ChannelStart(starts[c], memory.u_prev[c], float(memory.tau_prev[i]))

        def settle(i: int, c: str, begin: ChannelStart, sol: ChannelSolution) -> float | None:
            relaxed = c == "surge" and surge_start is not None
            return 0.0 if sol.success and (relaxed or not sol.slack > 1e-6) else None  # input 0: trial known terms

        ok = run_channel_pass(self.ocps, self._known, pose, nu, v_d, mode.label, start, settle)
        self.set_memory(saved)
        self.stats.restore_counters(counters)
        return ok

    def nominal_velocity(self, measured_velocity: np.ndarray) -> np.ndarray:
        """``ν̄_k`` (5, ν layout) the next :meth:`step` will start from, given the measured ``ν_k``.

        Channel entries are the nominal states; before the tube engages (and for ``mpc``) they are
        the measured ones. Use it as ``LmpcGuidance.step(previous_speed=…)`` for the paper's
        reading of eq. (29) (``v̄_{0|t}`` = the nominal speed of the tube).
        """
        return self._memory.nominal_velocity(measured_velocity, measured=self.variant == "mpc")

    def nominal_states(self) -> Mapping[str, np.ndarray]:
        """The current nominal channel states ``x̄`` (for the next step)."""
        return {c: v.copy() for c, v in self._memory.x_bar.items()}
