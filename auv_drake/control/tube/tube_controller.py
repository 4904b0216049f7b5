"""Tube MPC controller core composing the three channel OCPs (paper Algorithm 2, eqs. 14 and 38).

One call of :meth:`TubeController.step` per control period, after the LMPC (``v_d``) and the event
trigger (``mode``) of the *same* step — no sample delay::

    for each channel c (surge first, then heading and depth):
        x_c     = measured channel state            (surge u; heading (v, r); depth (w, q))
        mode    = startup  → OCP "guarded"  from x̄ := x_c      (original input/rate, X ⊖ s_1 Ω at stage 1)
                  rigid    → OCP "rigid"    from x̄              (eq. 14, offline tightening)
                  flexible → OCP "flexible" from x̄              (eq. 38 fast path)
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

``tube_level`` (info and the Drake signal) is the error level relative to the *active* tube: in
rigid mode ``sqrt(z'Pz/γ)`` (Ω), in flexible mode ``sqrt(z'Pz/γ) / s_1`` with ``s_1`` the level the
previous step's QP tightened its stage 1 for (eq. 38) — ``≤ 1`` means inside the tube the QP relied
on. ``omega_level`` is ``sqrt(z'Pz/γ)`` in rigid-tube units.

When the mode leaves ``startup`` the tube engages with the nominal state equal to the measured one (``z
= 0``). In flexible mode the tube starts each step at the measured level ``s_0 = sqrt(z'Pz/γ)``
(``flexible_initial_level = "measured"``, default) or at 0 (``"zero"``). Engagement is *deferred*
(the step runs as start-up) while the tube OCP from the measured state is infeasible in some channel
— typically the previous nominal input lies outside the tightened input set and the tightened rate
limit cannot bring it back in the first stage (surge at full thrust at the moment the speed enters
the certified range). ``info["mode"]`` is the mode actually applied; metrics should count it, not
the trigger's request. Once engaged, an infeasible OCP is a counted fallback.

Speed cells (``synthesis.speed_cells > 1``, ``docs/design.md`` §11.1): heading and depth have one
tube and one OCP per cell of the surge-speed schedule, surge one tube whose nominal is held in the
active cell's window. Before engagement the cell follows the measured speed; in tube mode the
controller moves to the neighbouring cell the surge command points to once the surge nominal is
inside that cell's window and the tube can re-engage there (:meth:`TubeController._maybe_switch_cell`):
heading and depth restart from ``x̄ = x`` under the new cell's certificates, surge keeps its
nominal. ``info["speed_cell"]`` is the cell the step ran in.

Scheduling: the heading and depth models at stage ``k`` use the *measured* surge speed propagated
with the change the surge channel's nominal plan of the same step predicts,
``ū_k = u_meas + (x̄_surge,k − x̄_surge,0)`` (propagated with the predicted surge speed; the
synthesis' ``speed_hold = "predicted"`` bound and its ``speed_range`` refer to the measured
speed, ``docs/decisions-synthesis.md``). Known
terms (:func:`~auv_drake.model.channels.channel_known_term`: restoring moment at the measured
pitch, cross-plane Coriolis, the surge–pitch inertial coupling with the surge force just computed)
are evaluated from the measurement and held over the horizon.

Memory (explicit, flat; :meth:`TubeController.get_memory`)::

    [last_mode (1),
     surge:   x̄ (1), ū_prev (1), OCP memory (ChannelOcp.memory_size),
     heading: x̄ (2), ū_prev (1), OCP memory,
     depth:   x̄ (2), ū_prev (1), OCP memory,
     tau_prev (3),
     active tube level per channel (3: s_1 of the last flexible QP, 1 after a rigid step),
     active speed cell (1)]

The heading and depth OCP memory slots hold the active speed cell's OCPs; a cell switch hands the
new cell's OCPs the plans and warm starts of the old ones, so an inactive cell's memory never matters.

Counters (``qp_failures``, ``fallbacks`` per channel and in total) and per-part times live in the
controller's :class:`~auv_drake.control.statistics.Statistics` (:attr:`TubeController.stats`:
``"tube.step"``, ``"<channel>.step"`` per step, and the channel OCPs' own keys).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from auv_drake.control.config import ControllersConfig
from auv_drake.control.memory import MemoryLayout
from auv_drake.control.statistics import Statistics
from auv_drake.control.tube.channel_ocp import ChannelOcp, ChannelSolution
from auv_drake.control.tube.ocp.bounds import NominalBox
from auv_drake.control.tube.trigger import TubeMode
from auv_drake.model.channels import CHANNEL_ROWS, CHANNELS
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.synthesis.results import ChannelTube

__all__ = ["TubeController", "VARIANTS", "KnownTerms"]

VARIANTS = ("tube", "mpc")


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
    """

    def __init__(self, vehicle: VehicleParameters, tubes, config: ControllersConfig, period: float,
                 actuator_magnitude: np.ndarray, actuator_rate: np.ndarray, variant: str = "tube",
                 initial_input: np.ndarray | None = None, stats: Statistics | None = None) -> None:
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}; got {variant!r}")
        self.vehicle = vehicle
        self.variant = variant
        self.config = config
        self.period = float(period)
        self.magnitude = np.asarray(actuator_magnitude, float).reshape(3)
        self.rate = np.asarray(actuator_rate, float).reshape(3)
        get = tubes.channel if hasattr(tubes, "channel") else (lambda name: tubes[name])
        whole = {name: get(name) for name in CHANNELS}
        cells = tuple(getattr(tubes, "speed_cells", ())) if variant == "tube" else ()
        self.stats = Statistics() if stats is None else stats
        surge_ocp = ChannelOcp("surge", vehicle, whole["surge"], config.surge, period, self.stats)
        # one tube set per speed cell: surge shared, heading and depth per cell (docs/design.md §11.1)
        self.cell_tubes: list[dict[str, ChannelTube]] = (
            [{"surge": whole["surge"], "heading": cell.heading, "depth": cell.depth} for cell in cells] or [whole])
        self.cell_ranges: list[tuple[float, float] | None] = [tuple(cell.speed_range) for cell in cells] or [None]
        self.cell_ocps: list[dict[str, ChannelOcp]] = [
            {"surge": surge_ocp, **{name: ChannelOcp(name, vehicle, tube_set[name], getattr(config, name), period,
                                                      self.stats) for name in ("heading", "depth")}}
            for tube_set in self.cell_tubes]
        sizes = {tuple(ocps[c].memory_size for c in CHANNELS) for ocps in self.cell_ocps}
        if len(sizes) != 1:
            raise ValueError(f"the speed cells' channel OCPs differ in memory size {sorted(sizes)}: the "
                             "controller memory is one Drake discrete state of a fixed size")
        ocp_sizes = dict(zip(CHANNELS, sizes.pop(), strict=True))
        self._memory_keys = {c: (f"{c}.x_bar", f"{c}.u_prev", f"{c}.ocp") for c in CHANNELS}
        self.memory_layout = MemoryLayout(
            [("last_mode", ()),
             *(field for c, keys in self._memory_keys.items()
               for field in zip(keys, (len(CHANNEL_ROWS[c]), (), ocp_sizes[c]), strict=True)),
             ("tau_prev", 3), ("active_level", len(CHANNELS)), ("speed_cell", ())])
        """The fields of :meth:`get_memory`: ``last_mode`` (−1 before the first step), per channel
        ``"<channel>.x_bar"``, ``"<channel>.u_prev"`` and ``"<channel>.ocp"`` (the active cell's
        :meth:`ChannelOcp.get_memory`), ``tau_prev``, ``active_level`` (per channel) and ``speed_cell``."""
        # per cell, once: the feedback K, the RPI set (P, γ) and the covered nominal boxes
        self._cell_feedback = [
            ({c: np.asarray(t[c].K, float).reshape(-1) for c in CHANNELS},
             {c: np.asarray(t[c].P, float) for c in CHANNELS},
             {c: float(t[c].gamma) for c in CHANNELS},
             {c: NominalBox.of(t[c], len(CHANNEL_ROWS[c])) for c in CHANNELS})
            for t in self.cell_tubes]
        self._step_keys = {c: f"{c}.step" for c in CHANNELS}
        tau0 = np.zeros(3) if initial_input is None else np.asarray(initial_input, float).reshape(3)
        self._x_bar = {name: np.zeros(len(CHANNEL_ROWS[name])) for name in CHANNELS}
        self._u_prev = {name: float(tau0[i]) for i, name in enumerate(CHANNELS)}
        self._tau_prev = tau0.copy()
        self._last_mode = TubeMode.STARTUP
        self._started = False
        self._rows_idx = {c: np.array(CHANNEL_ROWS[c], dtype=np.intp) for c in CHANNELS}
        self._magnitude = self.magnitude.tolist()
        self._rate = self.rate.tolist()
        self._known = KnownTerms(vehicle)
        self._active = {c: 1.0 for c in CHANNELS}
        self._cell = 0
        self.cell_windows: list[tuple[float, float]] | None = None
        self._surge_boxes: list[tuple] = []
        self._activate(0)
        if variant == "tube" and config.hold_speed_range:
            surge_box = NominalBox.of(whole["surge"], 1)
            self.cell_windows = [self.surge_speed_window(j) for j in range(len(self.cell_tubes))]
            for lo, hi in self.cell_windows:
                surge_ocp.set_nominal_box(surge_box.intersect(np.array([lo]), np.array([hi])))
                self._surge_boxes.append(surge_ocp.nominal_box_state())
            self._activate(0)

    @property
    def speed_cell(self) -> int:
        """Index of the active speed cell (0 without cells)."""
        return self._cell

    @property
    def speed_window(self) -> tuple[float, float] | None:
        """The surge nominal's window of the active speed cell (``None`` unless ``hold_speed_range``)."""
        return None if self.cell_windows is None else self.cell_windows[self._cell]

    def _activate(self, cell: int) -> None:
        """Make ``cell``'s tubes and OCPs the active ones (no memory is moved)."""
        self._cell = int(cell)
        self.tubes: dict[str, ChannelTube] = self.cell_tubes[self._cell]
        self.ocps: dict[str, ChannelOcp] = self.cell_ocps[self._cell]
        self._K, self._P, self._gamma, self.covered_boxes = self._cell_feedback[self._cell]
        if self._surge_boxes:
            self.ocps["surge"].restore_nominal_box(self._surge_boxes[self._cell])

    def _switch_cell(self, cell: int) -> None:
        """Activate ``cell`` handing its heading and depth OCPs the current plans and warm starts."""
        previous = self.ocps
        self._activate(cell)
        for c in ("heading", "depth"):
            if self.ocps[c] is not previous[c]:
                self.ocps[c].set_memory(previous[c].get_memory())

    # ------------------------------------------------------------------ memory
    @property
    def memory_size(self) -> int:
        return self.memory_layout.size

    def get_memory(self) -> np.ndarray:
        """The flat memory vector (layout in the module docstring, fields in :attr:`memory_layout`)."""
        record = {"last_mode": float(self._last_mode) if self._started else -1.0,
                  "tau_prev": self._tau_prev, "active_level": [self._active[c] for c in CHANNELS],
                  "speed_cell": float(self._cell)}
        for c, (x_bar, u_prev, ocp) in self._memory_keys.items():
            record[x_bar], record[u_prev], record[ocp] = self._x_bar[c], self._u_prev[c], self.ocps[c].get_memory()
        return self.memory_layout.pack(record)

    def set_memory(self, memory: np.ndarray) -> None:
        m, layout = np.asarray(memory, float), self.memory_layout
        cell = int(round(layout.get(m, "speed_cell")))
        if cell != self._cell:
            self._activate(cell)
        last_mode = layout.get(m, "last_mode")
        self._started = last_mode >= 0.0
        self._last_mode = TubeMode(int(last_mode)) if self._started else TubeMode.STARTUP
        for c, (x_bar, u_prev, ocp) in self._memory_keys.items():
            self._x_bar[c] = layout.get(m, x_bar)
            self._u_prev[c] = layout.get(m, u_prev)
            self.ocps[c].set_memory(layout.view(m, ocp))
        self._tau_prev = layout.get(m, "tau_prev")
        for c, level in zip(CHANNELS, layout.get(m, "active_level"), strict=True):
            self._active[c] = float(level)

    # ------------------------------------------------------------------ counters
    @property
    def qp_failures(self) -> int:
        return sum(o.qp_failures for o in self.ocps.values())

    @property
    def fallbacks(self) -> int:
        return sum(o.fallbacks for o in self.ocps.values())

    # ------------------------------------------------------------------ step
    def step(self, t: float, measured_state: np.ndarray, v_d: np.ndarray,
             mode: TubeMode | int = TubeMode.STARTUP) -> tuple[np.ndarray, dict]:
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
            ``mode``, ``nominal_velocity`` (5, ν layout; measured entries where not a channel
            state), ``nominal_input`` (3), ``tau_unsaturated`` (3), ``z`` (per channel), ``in_tube``
            (inside the active tube), ``tube_level`` (relative to the active tube, module
            docstring), ``omega_level`` (``sqrt(z'Pz/γ)``), ``s0``, ``success``, ``solver``,
            ``slack``, ``engaged_now``. Times: :attr:`stats` (``"tube.step"``, ``"<channel>.step"``).
        """
        stats = self.stats
        t_start = stats.clock()
        if stats.calls is not None:
            stats.calls.append(("step", t))
        state = np.asarray(measured_state, float)
        pose, nu = state[:5], state[5:]
        v_d = np.asarray(v_d, float)
        requested = TubeMode(int(mode)) if self.variant == "tube" else TubeMode.STARTUP
        engaged_now = requested != TubeMode.STARTUP and (not self._started or self._last_mode == TubeMode.STARTUP)
        cell_switched = False
        if len(self.cell_tubes) > 1:
            if engaged_now or requested == TubeMode.STARTUP:
                self._select_cell_for(float(nu[0]))
            else:
                cell_switched = self._maybe_switch_cell(state, v_d, requested)
        if engaged_now and not self._tube_feasible_from(state, v_d, requested):
            requested, engaged_now = TubeMode.STARTUP, False  # engagement deferred (docstring)
        mode = requested
        tau = np.zeros(3)
        tau_raw = np.zeros(3)
        u_nom = np.zeros(3)
        nu_bar = nu.copy()
        info: dict = {"t": t, "mode": int(mode), "engaged_now": engaged_now, "speed_cell": self._cell,
                      "cell_switched": cell_switched, "z": {}, "in_tube": {},
                      "tube_level": {}, "omega_level": {}, "s0": {}, "success": {}, "solver": {}, "slack": {}}
        speeds = None
        startup = mode == TubeMode.STARTUP
        reinit = startup or engaged_now or not self._started
        ocp_mode = "guarded" if startup and self.variant == "tube" else mode.label
        known_terms = self._known
        sched_cache: dict[int, np.ndarray] = {}
        for i, c in enumerate(CHANNELS):
            rows = self._rows_idx[c]
            x = nu[rows]
            ocp = self.ocps[c]
            if reinit or (cell_switched and c != "surge"):  # a cell switch re-engages heading and depth
                self._x_bar[c] = x.copy()
                self._active[c] = 1.0
            x_bar = self._x_bar[c]
            z = x - x_bar
            gamma = self._gamma[c]
            level = float(np.sqrt(max(float(z @ self._P[c] @ z), 0.0) / gamma)) if gamma > 0 else 0.0
            active = self._active[c]
            relative = level / active if active > 1e-12 else (0.0 if level == 0.0 else np.inf)
            s0 = level if (ocp_mode == "flexible" and ocp.config.flexible_initial_level == "measured") else 0.0
            x_d = v_d[rows]
            known = known_terms.term(c, pose, nu, tau[0] if c == "depth" else 0.0)
            if speeds is None:
                sched = 1.0
            else:
                sched = sched_cache.get(ocp.horizon)
                if sched is None:
                    sched = sched_cache[ocp.horizon] = self._stage_speeds(speeds, ocp.horizon)
            fb = 0.0 if startup else float(self._K[c] @ z)
            prev = float(self._tau_prev[i])
            t0 = stats.clock()
            sol: ChannelSolution = ocp.solve(x_bar, self._u_prev[c], x_d, sched, known, ocp_mode, s0,
                                             feedback=fb, applied_prev=prev)
            for _ in range(1, ocp.config.sqp_iterations):
                sol = ocp.solve(x_bar, self._u_prev[c], x_d, sched, known, ocp_mode, s0, shift=False,
                                feedback=fb, applied_prev=prev)
            stats.record(self._step_keys[c], t0)
            if c == "surge":  # measured speed, propagated with the nominal plan's predicted change
                speeds = nu[0] + (sol.plan_x[:, 0] - sol.plan_x[0, 0])
            u0 = sol.u0
            u_nom[i] = u0
            raw = u0 if startup else u0 + fb
            tau_raw[i] = raw
            mag = self._magnitude[i]
            value = min(max(raw, -mag), mag)
            if self.config.rate_saturation:
                value = min(max(value, prev - self._rate[i]), prev + self._rate[i])
            tau[i] = value
            # memory update: the QP's own prediction; ū_{k−1} ← ū_0
            self._x_bar[c] = sol.plan_x[1].copy()
            self._u_prev[c] = u0
            self._active[c] = float(sol.s[1]) if ocp_mode == "flexible" else 1.0
            nu_bar[rows] = x_bar
            info["z"][c] = z
            info["in_tube"][c] = relative <= 1.0 + 1e-9
            info["tube_level"][c] = relative
            info["omega_level"][c] = level
            info["s0"][c] = s0
            info["success"][c] = sol.success
            info["solver"][c] = sol.solver
            info["slack"][c] = sol.slack
        self._tau_prev = tau.copy()
        self._last_mode = mode
        self._started = True
        info["nominal_velocity"] = nu_bar
        info["nominal_input"] = u_nom
        info["tau_unsaturated"] = tau_raw
        stats.record("tube.step", t_start)
        return tau, info

    def _select_cell_for(self, speed: float) -> None:
        """Before the tube engages: the cell whose surge window contains ``speed`` (the active one if
        it does; else the nearest window)."""
        windows = self.cell_windows or [tuple(r) for r in self.cell_ranges]

        def distance(j: int) -> float:
            lo, hi = windows[j]
            return max(lo - speed, speed - hi, 0.0)

        if distance(self._cell) > 0.0:
            best = min(range(len(windows)), key=distance)
            if best != self._cell:
                self._switch_cell(best)

    def _maybe_switch_cell(self, state: np.ndarray, v_d: np.ndarray, mode: TubeMode) -> bool:
        """In tube mode: move to the neighbouring cell the surge command points to, if the surge
        nominal is already inside that cell's window and the tube can re-engage there.

        The surge nominal is held in the active cell's window; when the command ``v_d[0]`` lies
        beyond it, the nominal presses against the window's edge, which lies inside the neighbour's
        window (cells overlap by twice the surge tube plus a margin). Then heading and depth
        re-engage under the neighbour's certificates with ``x̄ = x`` (the same checks as the first
        engagement, :meth:`_tube_feasible_from`); the surge nominal is kept, so the measured speed
        ``x̄_u + z_u`` stays inside the new cell's range. Otherwise the cell is kept (the measured
        speed stays in the old cell's range by the same argument). Without ``hold_speed_range`` there
        are no windows and no switch in tube mode (the speed precondition is then only reported).
        """
        if self.cell_windows is None:
            return False
        lo, hi = self.cell_windows[self._cell]
        command = float(v_d[0])
        target = self._cell + 1 if command > hi else (self._cell - 1 if command < lo else self._cell)
        if target == self._cell or not 0 <= target < len(self.cell_tubes):
            return False
        nominal_speed = float(self._x_bar["surge"][0])
        t_lo, t_hi = self.cell_windows[target]
        if not t_lo - 1e-12 <= nominal_speed <= t_hi + 1e-12:
            return False
        previous = self._cell
        self._switch_cell(target)
        # the trial restores the memory and the counters itself; the old cell's OCPs were not touched
        if self._tube_feasible_from(state, v_d, mode, surge_start=self._x_bar["surge"]):
            return True
        self._activate(previous)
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
        constraint may stay relaxed)."""
        pose, nu = state[:5], state[5:]
        starts = {c: nu[self._rows_idx[c]] for c in CHANNELS}
        if surge_start is not None:
            starts["surge"] = np.asarray(surge_start, float)
        for i, c in enumerate(CHANNELS):
            x = starts[c]
            box = self.ocps[c].nominal_box
            if np.any(x < box.lower) or np.any(x > box.upper) or abs(self._tau_prev[i]) > box.input_max:
                return False
        saved, counters = self.get_memory(), self.stats.counters()
        ok = True
        speeds = None
        for c in CHANNELS:
            ocp = self.ocps[c]
            x = starts[c]
            known = self._known.term(c, pose, nu, 0.0)
            sched = 1.0 if speeds is None else self._stage_speeds(speeds, ocp.horizon)
            sol = ocp.solve(x, self._u_prev[c], v_d[list(CHANNEL_ROWS[c])], sched, known, mode.label,
                            applied_prev=float(self._tau_prev[CHANNELS.index(c)]))
            if c == "surge":
                speeds = nu[0] + (sol.plan_x[:, 0] - sol.plan_x[0, 0])
            # feasible, with the terminal constraint met; surge kept through a cell switch only needs to
            # stay feasible in its new window (its terminal slack measures a command it cannot reach,
            # e.g. a stop command while the vehicle is ahead of the path, in either cell)
            relaxed = c == "surge" and surge_start is not None
            if not sol.success or (sol.slack > 1e-6 and not relaxed):
                ok = False
                break
        self.set_memory(saved)
        self.stats.restore_counters(counters)
        return ok

    def surge_speed_window(self, cell: int | None = None) -> tuple[float, float]:
        """``[lo + h_u, hi − h_u]``: the heading/depth ``speed_range`` intersection of speed cell ``cell``
        (default the active one) shrunk by the surge tube's speed support ``h_u = sqrt(γ (P⁻¹)_uu)``
        (the surge nominal's window in tube modes).

        Raises ``ValueError`` when the window is empty (a speed range narrower than the surge tube).
        """
        tubes = self.cell_tubes[self._cell if cell is None else cell]
        lo = max(float(tubes[c].speed_range[0]) for c in ("heading", "depth"))
        hi = min(float(tubes[c].speed_range[1]) for c in ("heading", "depth"))
        P_inv = np.linalg.inv(self._P["surge"])
        h = float(np.sqrt(max(self._gamma["surge"] * P_inv[0, 0], 0.0)))
        if lo + h > hi - h:
            raise ValueError(f"surge speed window empty: speed range {lo:g}-{hi:g} m/s is narrower than "
                             f"twice the surge tube's speed support {h:g} m/s")
        return lo + h, hi - h

    @staticmethod
    def _stage_speeds(surge_plan: np.ndarray, horizon: int) -> np.ndarray:
        """Scheduled speed per stage: the surge plan, extended by its last value (floored at 0.05)."""
        out = np.empty(horizon)
        m = min(horizon, surge_plan.size)
        out[:m] = surge_plan[:m]
        out[m:] = surge_plan[-1]
        return np.maximum(out, 0.05)

    def nominal_velocity(self, measured_velocity: np.ndarray) -> np.ndarray:
        """``ν̄_k`` (5, ν layout) the next :meth:`step` will start from, given the measured ``ν_k``.

        Channel entries are the nominal states; before the tube engages (and for ``mpc``) they are
        the measured ones. Use it as ``LmpcGuidance.step(previous_speed=…)`` for the paper's
        reading of eq. (29) (``v̄_{0|t}`` = the nominal speed of the tube).
        """
        nu = np.asarray(measured_velocity, float).copy()
        if self.variant == "mpc" or not self._started or self._last_mode == TubeMode.STARTUP:
            return nu
        for c in CHANNELS:
            nu[list(CHANNEL_ROWS[c])] = self._x_bar[c]
        return nu

    def nominal_states(self) -> Mapping[str, np.ndarray]:
        """The current nominal channel states ``x̄`` (for the next step)."""
        return {c: v.copy() for c, v in self._x_bar.items()}


class KnownTerms:
    """:func:`~auv_drake.model.channels.channel_known_term` with the constants precomputed.

    The same formulas (tested equal), evaluated with plain floats and a cached ``M_c⁻¹``: the library
    function rebuilds the inertia matrix and solves with it on every call (≈ 30 µs each).
    """

    def __init__(self, vehicle: VehicleParameters) -> None:
        p, m = vehicle, vehicle.mass
        self._c = (p.X_wq - m, p.X_qq, p.X_vr + m, p.X_rr, p.weight - p.buoyancy, m * p.z_g,
                   p.z_g * p.weight, p.X_uu, m - p.X_udot)
        mass = vehicle.mass_matrix()
        self._minv = {c: np.linalg.inv(mass[np.ix_(CHANNEL_ROWS[c], CHANNEL_ROWS[c])]) for c in CHANNELS}

    def term(self, name: str, pose: np.ndarray, velocity: np.ndarray, thrust: float = 0.0) -> np.ndarray:
        """``M_c⁻¹ d`` of channel ``name`` (as ``channel_known_term``)."""
        xwq, xqq, xvr, xrr, wmb, mzg, zgw, xuu, mx = self._c
        u, v, w, q, r = velocity.tolist()
        theta = float(pose[3])
        if name == "heading":
            return self._minv[name][:, 0] * (-mzg * q * r)
        surge_force = xwq * w * q + xqq * q * q + xvr * v * r + xrr * r * r - wmb * math.sin(theta)
        if name == "surge":
            return self._minv[name][:, 0] * surge_force
        a_x = (xuu * u * abs(u) + surge_force + thrust) / mx
        force = np.array([wmb * math.cos(theta), -zgw * math.sin(theta) + mzg * v * r - mzg * a_x])
        return self._minv[name] @ force
