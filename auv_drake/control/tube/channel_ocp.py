"""Per-channel nominal OCP of the tube MPC (paper eqs. 12–15 and 38), one QP per step.

Channels (:mod:`auv_drake.model.channels`): surge ``x = u``, input ``F_x``; heading ``x = (v, r)``,
input ``δ_r``; depth ``x = (w, q)``, input ``δ_s``.

:class:`ChannelOcp` is the composition of the parts in :mod:`auv_drake.control.tube.ocp`, one step::

    (x̂, û)      the linearisation point: the shifted previous plan, stage 0 at x̄_0
    bounds       {startup, rigid, flexible}[mode](s_0, x_0)   eqs. (3), (14), (38)–(39)
    lin          Condenser.linearise      affine ZOH model of every stage (eq. 12, RTI)
    E = [x_free | G]  Condenser.condense  x̄_k = x_free,k + G_k Δ  (eq. 15)
    x_s, H, b    TrackingCost             eqs. (13)/(37) and the steady-state target
    rows         RowLayout.write          states, terminal facets, inputs, rates, σ ≥ 0
    z            SolverChain.solve        active set → Clarabel → OSQP (None: shifted plan)
    plan         ū_k = ū_{−1} + Σ_{j≤k} Δ_j,  x̄ = x_free + G Δ   (the next step's memory)

The next nominal state is the QP's own prediction ``x̄_1`` — the same model the QP used.

Assembly: the steps from ``lin`` to ``rows`` run as one compiled call,
:func:`~auv_drake.control.tube.ocp.kernels.assemble`, on the coefficients and buffers of the parts; in
the flexible mode from ``s_0 > 0`` the same call computes the bounds first
(:func:`~auv_drake.control.tube.ocp.kernels.assemble_flexible`). The parts' numpy methods are the
reference it is tested against (``reference=True`` runs them).

Modes (the controller's vocabulary, :class:`~auv_drake.control.tube.trigger.TubeMode`): ``startup``
(the original boxes: the ``mpc`` baseline), ``guarded`` (the start-up of the tube controllers: the
original input and rate bounds; the state rows of heading ``X ⊖ s_1 Ω`` at stage 1 (one step of
the flexible tube from ``z_0 = 0``) and ``X`` beyond, of surge and depth ``X ⊖ Ω`` at every stage,
:func:`~auv_drake.control.tube.ocp.bounds.startup_guard`), ``rigid``
(eq. 14), ``flexible`` (eq. 38). In the tube modes the state rows are intersected with the
:class:`~auv_drake.control.tube.ocp.bounds.NominalBox` (the box the additive mismatch bound covers; for
surge also the scheduled speed window), and the flexible rate rows carry the non-shrinking part
``ē₀`` of the feedback change (:func:`~auv_drake.control.tube.ocp.bounds.rate_floor`).

Memory (Drake discrete state): ``[plan_x ((N+1)·n), plan_u (N), active set (one ±1/0 per QP row:
n·N states, facets, N inputs, N+1 box), valid (1)]`` (:meth:`ChannelOcp.get_memory`). Everything
else is deterministic. Counters and per-part times go to the shared
:class:`~auv_drake.control.statistics.Statistics` under ``"<channel>.<key>"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_drake.control.config import ChannelMpcConfig
from auv_drake.control.memory import MemoryLayout
from auv_drake.control.statistics import Statistics
from auv_drake.control.tube.ocp import kernels
from auv_drake.control.tube.ocp.bounds import (
    FlexibleBounds,
    NominalBox,
    RigidBounds,
    StageBounds,
    StartupBounds,
    flexible_levels,
    startup_guard,
)
from auv_drake.control.tube.ocp.bounds import rate_floor as _rate_floor
from auv_drake.control.tube.ocp.condenser import Condenser, LinearisedModel
from auv_drake.control.tube.ocp.cost import TrackingCost
from auv_drake.control.tube.ocp.layout import RowLayout, terminal_facets
from auv_drake.control.tube.ocp.solvers import SolverChain
from auv_drake.model.channels import CHANNEL_STATES, channel_model
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.synthesis.results import ChannelTube

__all__ = ["ChannelOcp", "ChannelSolution", "MODES", "flexible_levels", "LinearisedModel"]

MODES = ("startup", "guarded", "rigid", "flexible")
"""OCP modes: :class:`~auv_drake.control.tube.trigger.TubeMode` labels plus ``guarded`` (start-up of a tube)."""

_COUNTERS = ("solves", "qp_failures", "secondary_solves", "fallbacks", "empty_bounds", "warm_hits", "guard_relaxed")


@dataclass
class ChannelSolution:
    """Result of one channel step."""

    u0: float
    plan_u: np.ndarray
    plan_x: np.ndarray
    success: bool
    solver: str
    slack: float
    x_s: np.ndarray
    s: np.ndarray


class ChannelOcp:
    """The nominal OCP of one channel, built once, updated in place each step (module docstring).

    Parameters
    ----------
    name
        ``"surge"``, ``"heading"`` or ``"depth"``.
    vehicle
        Coefficients (the controller model uses ``δ_CD = 0``).
    tube
        Offline data of the channel (bounds, tightening, terminal set, tube table). For the
        ``startup`` mode only the original bounds and the terminal set are used.
    config
        Weights, horizon, penalty and solver settings.
    period
        Control period ``T`` (s).
    stats
        Where counters and timing samples go (shared with the controller); a new one if omitted.
    nominal_box
        Where the nominal must stay in the tube modes (:class:`NominalBox`); default
        :meth:`NominalBox.of` the tube (the box the mismatch bound covers). ``NominalBox.unbounded``
        gives eq. (38) as the paper writes it (with ``rate_floor = 0``).
    rate_floor
        ``ē₀`` of the flexible rate rows; default :func:`rate_floor` of the tube.
    reference
        Assemble each QP with the parts' numpy methods instead of the compiled kernel
        (:attr:`reference`; the same QP to rounding).
    """

    def __init__(self, name: str, vehicle: VehicleParameters, tube: ChannelTube,
                 config: ChannelMpcConfig, period: float, stats: Statistics | None = None,
                 nominal_box: NominalBox | None = None, rate_floor: float | None = None,
                 reference: bool = False) -> None:
        if name not in CHANNEL_STATES:
            raise ValueError(f"unknown channel {name!r}")
        self.name, self.tube, self.config = name, tube, config
        self._reference = bool(reference)
        self.period = float(period)
        self.model = channel_model(vehicle, name, 1.0)
        n, N = self.model.n, config.horizon
        self.n, self.horizon = n, N
        q = np.asarray(config.Q, float)
        if q.size != n:
            raise ValueError(f"controllers.{name}.Q: expected {n} values, got {q.size}")
        P_T = np.asarray(tube.terminal.P_T, float).reshape(n, n)
        tt = tube.tightening
        self.base_bounds = (np.asarray(tt.state_lower, float).reshape(n), np.asarray(tt.state_upper, float).reshape(n),
                            float(tt.input_max), float(tt.rate_max))
        x_lo, x_hi, u_max, du_max = self.base_bounds
        self.condenser = Condenser(self.model, N, self.period)
        self.cost = TrackingCost(q, config.R_increment, P_T * config.terminal_weight_scale, N, config.terminal_penalty)
        F, f = terminal_facets(P_T, float(tube.terminal.level), config.terminal_facets)
        self.layout = RowLayout(n, N, F, f, np.maximum(np.abs(x_hi), np.abs(x_lo)), u_max, du_max)
        self.rate_floor = _rate_floor(tube, self.model, self.period) if rate_floor is None else float(rate_floor)
        self.set_nominal_box(NominalBox.of(tube, n) if nominal_box is None else nominal_box)
        self.solvers = SolverChain(self.layout, config.solver, name)
        self.stats = Statistics() if stats is None else stats
        self._keys = {k: f"{name}.{k}" for k in (*_COUNTERS, "update", "solve", "total")}
        self._zeros_n = np.zeros(n)
        self._zeros_n.setflags(write=False)
        self._plan_x = np.zeros((N + 1, n))
        self._plan_u = np.zeros(N)
        self._valid = False
        self.memory_layout = MemoryLayout([("plan_x", (N + 1, n)), ("plan_u", N), ("active_set", self.layout.size),
                                           ("valid", ())])
        """The fields of :meth:`get_memory`."""
        self.last: ChannelSolution | None = None
        self._last_condensed: tuple | None = None
        # the compiled assembly's constant arguments (the parts' own arrays) and its buffers
        cost, layout, condenser = self.cost, self.layout, self.condenser
        self._no_speeds = np.zeros(N)
        self._no_speeds.setflags(write=False)
        self._model = (condenser.coefficients, condenser.feature_offsets, condenser.scheduled,
                       np.asarray(cost.Q, float), cost.weights, 2.0 * cost.R, layout.F, layout.f, layout.offsets,
                       *self.base_bounds[2:])
        self._E = np.empty((n * N, N + 1))
        self._buffers = (self._E, cost.H, cost.b, layout.A, layout.lo, layout.hi)
        self._flexible_scratch = (np.empty((N + 1, n)), np.empty((N + 1, n)), np.empty(N), np.empty(N))

    @property
    def reference(self) -> bool:
        """Whether each QP is assembled by the parts' numpy methods (else by the compiled kernel).

        Setting it rebuilds the mode bounds (:meth:`set_nominal_box`): the flexible provider has a
        compiled and a numpy path as well.
        """
        return self._reference

    @reference.setter
    def reference(self, value: bool) -> None:
        self._reference = bool(value)
        self.set_nominal_box(self.nominal_box)

    def set_nominal_box(self, box: NominalBox) -> None:
        """Rebuild the mode bounds with ``box`` as the nominal box of the tube modes."""
        tube, n, N = self.tube, self.n, self.horizon
        tt = tube.tightening
        self.nominal_box = box
        guard = startup_guard(tt, tube.tube_table, n, N, first_stage_only=self.name == "heading")
        self.mode_bounds = {
            "startup": StartupBounds(tt, n, N),
            "guarded": StartupBounds(tt, n, N, guard),
            "rigid": RigidBounds(tt, n, N, box),
            "flexible": FlexibleBounds(tt, tube.tube_table, n, N, box, self.rate_floor,
                                       float(getattr(tube, "sample_error", 0.0)), compiled=not self._reference),
        }

    def nominal_box_state(self) -> tuple[NominalBox, dict]:
        """The nominal box with its built mode bounds, for :meth:`restore_nominal_box` (switching
        between prebuilt boxes, e.g. the surge windows of speed cells, without rebuilding)."""
        return self.nominal_box, self.mode_bounds

    def restore_nominal_box(self, state: tuple[NominalBox, dict]) -> None:
        """Make a box saved by :meth:`nominal_box_state` the nominal box again."""
        self.nominal_box, self.mode_bounds = state

    # ------------------------------------------------------------------ counters
    def _counter(self, key: str) -> int:
        return self.stats.counts.get(self._keys[key], 0)

    solves = property(lambda self: self._counter("solves"), doc="OCP solves (every call).")
    qp_failures = property(lambda self: self._counter("qp_failures"),
                           doc="Calls whose primary solver failed, or whose tightened set is empty.")
    secondary_solves = property(lambda self: self._counter("secondary_solves"), doc="Calls solved by the fallback.")
    fallbacks = property(lambda self: self._counter("fallbacks"), doc="Calls answered with the shifted plan.")
    empty_bounds = property(lambda self: self._counter("empty_bounds"), doc="Calls with an empty tightened set.")
    warm_hits = property(lambda self: self._counter("warm_hits"), doc="Calls solved by the active-set warm start.")
    guard_relaxed = property(lambda self: self._counter("guard_relaxed"),
                             doc="``guarded`` calls whose stage-1 X ⊖ s_1 Ω rows were infeasible (solved on X).")

    # ------------------------------------------------------------------ memory
    @property
    def memory_size(self) -> int:
        return self.memory_layout.size

    def get_memory(self) -> np.ndarray:
        """``[plan_x ((N+1)·n), plan_u (N), active set (rows of the QP, ±1/0), valid]``
        (:attr:`memory_layout`).

        The active set of the last solution is the warm start of the next step
        (:mod:`auv_drake.control.active_set`); keeping it in the memory keeps the step a
        deterministic function of (memory, inputs).
        """
        return self.memory_layout.pack(plan_x=self._plan_x, plan_u=self._plan_u, active_set=self.solvers.get_memory(),
                                       valid=1.0 if self._valid else 0.0)

    def set_memory(self, memory: np.ndarray) -> None:
        m, layout = np.asarray(memory, float), self.memory_layout
        self._plan_x = layout.get(m, "plan_x")
        self._plan_u = layout.get(m, "plan_u")
        self.solvers.set_memory(layout.view(m, "active_set"))
        self._valid = layout.get(m, "valid") > 0.5

    def reset(self, x0: np.ndarray, u_prev: float) -> None:
        """Forget the plan: the next linearisation is about ``(x0, u_prev)`` held."""
        self._plan_x = np.tile(np.asarray(x0, float).reshape(self.n), (self.horizon + 1, 1))
        self._plan_u = np.full(self.horizon, float(u_prev))
        self._valid = True

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """The current nominal plan ``(x̄ (N+1, n), ū (N))`` (the memory's first part)."""
        return self._plan_x, self._plan_u

    @plan.setter
    def plan(self, value: tuple[np.ndarray, np.ndarray]) -> None:
        self._plan_x, self._plan_u = np.asarray(value[0], float), np.asarray(value[1], float)
        self._valid = True

    @property
    def plan_valid(self) -> bool:
        """Whether a plan is remembered (else the next step starts from its own ``x0``)."""
        return self._valid

    # ------------------------------------------------------------------ parts
    def linearise(self, x_hat: np.ndarray, u_hat: np.ndarray, speeds: np.ndarray,
                  known: np.ndarray) -> LinearisedModel:
        """:meth:`Condenser.linearise <auv_drake.control.tube.ocp.condenser.Condenser.linearise>`."""
        return self.condenser.linearise(x_hat, u_hat, speeds, known)

    def steady_state(self, x_d: np.ndarray, model: LinearisedModel, u_lim: float) -> np.ndarray:
        """:meth:`TrackingCost.steady_state <auv_drake.control.tube.ocp.cost.TrackingCost.steady_state>`."""
        return self.cost.steady_state(x_d, model, u_lim)

    def bounds(self, mode: str, s0: float = 0.0, x0: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-stage ``(x_lo (N+1, n), x_hi, u_max (N), du_max (N), s (N+1))`` of ``mode``.

        ``x0``: the initial state; in ``startup``/``guarded`` mode a state outside the box relaxes the
        violated bounds (:class:`~auv_drake.control.tube.ocp.bounds.StartupBounds`).
        """
        return self._stage_bounds(mode, s0, x0).as_tuple()

    def _provider(self, mode: str) -> StartupBounds | RigidBounds | FlexibleBounds:
        try:
            return self.mode_bounds[mode]
        except KeyError:
            raise ValueError(f"unknown mode {mode!r} (modes: {', '.join(MODES)})") from None

    def _stage_bounds(self, mode: str, s0: float, x0: np.ndarray | None) -> StageBounds:
        return self._provider(mode)(s0, None if x0 is None else np.asarray(x0, float).reshape(self.n))

    @property
    def last_condensed(self) -> tuple | None:
        """``(x_free (N+1, n), G (N+1, n, N), x_s, u_prev, x_d)`` of the last solve."""
        if self._last_condensed is None:
            return None
        x0, E, x_s, u_prev, x_d = self._last_condensed
        n, N = self.n, self.horizon
        x_free = np.vstack([x0, E[:, 0].reshape(N, n)])
        G = np.zeros((N + 1, n, N))
        G[1:] = E[:, 1:].reshape(N, n, N)
        return x_free, G, x_s, u_prev, x_d

    # ------------------------------------------------------------------ assembly
    def _stage0(self, bounds: StageBounds, u_prev: float, feedback: float,
                applied_prev: float | None) -> tuple[float, float, float, float] | None:
        """``(ū_0 lo, ū_0 hi, Δū_0 lo, Δū_0 hi)`` of the exact stage-0 rows (:meth:`solve`), or ``None``.

        The actual input ``τ_0 = ū_0 + feedback`` meets the original input and rate bounds, and the
        nominal input stays inside its own bound (the box of the mismatch bound).
        """
        if applied_prev is None:
            return None
        fb = float(feedback)
        _, _, u_abs, du_abs = self.base_bounds
        u_nominal = float(bounds.u_max[0])
        return (max(-u_abs - fb, -u_nominal), min(u_abs - fb, u_nominal),
                applied_prev - du_abs - fb - u_prev, applied_prev + du_abs - fb - u_prev)

    def _assemble(self, provider: StartupBounds | RigidBounds | FlexibleBounds, s0: float,
                  measured: np.ndarray | None, x0: np.ndarray, u_prev: float, x_d: np.ndarray,
                  speeds: np.ndarray | None, known: np.ndarray, shift: bool, feedback: float,
                  applied_prev: float | None) -> tuple[np.ndarray, bool, np.ndarray, bool]:
        """``(s, bounds non-empty, x_s, rows ok)`` of one step by the compiled kernel; ``E``, ``H``,
        ``b`` and the rows are written into the buffers (:func:`~auv_drake.control.tube.ocp.kernels.assemble`).

        Flexible bounds from ``s_0 > 0`` are computed in the same call, into scratch arrays (only the
        levels ``s`` leave it; :func:`~auv_drake.control.tube.ocp.kernels.assemble_flexible`); the other
        providers return cached arrays (``measured``: the state that may relax the
        ``startup``/``guarded`` box).
        """
        x_s = np.empty(self.n)
        call = (x0, self._plan_x, shift, self._no_speeds if speeds is None else speeds, known, u_prev, x_d,
                applied_prev is not None, float(feedback), 0.0 if applied_prev is None else float(applied_prev))
        if isinstance(provider, FlexibleBounds) and provider.compiled and provider.computes(s0):
            s = np.empty(self.horizon + 1)
            feasible, rows_ok = kernels.assemble_flexible(*provider.kernel_constants, *self._model, float(s0), *call,
                                                          s, *self._flexible_scratch, x_s, *self._buffers)
            return s, feasible, x_s, rows_ok
        bounds = provider(s0, measured)
        rows_ok = kernels.assemble(*self._model, *call, bounds.x_lo, bounds.x_hi, bounds.u_max, bounds.du_max, x_s,
                                   *self._buffers)
        return bounds.s, bounds.feasible, x_s, rows_ok

    def _assemble_reference(self, x0: np.ndarray, u_prev: float, x_d: np.ndarray, speeds: np.ndarray | None,
                            known: np.ndarray, shift: bool, bounds: StageBounds, feedback: float,
                            applied_prev: float | None
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
        """``(E, x_s, H, b, rows ok)`` of one step by the parts' numpy methods (the kernel's reference).

        Linearised along ``x̂ = (x̄_0, shifted plan)`` (eq. 12; affine in the input: ``û`` does not
        enter), condensed (eq. 15), the steady state and the cost (eqs. 13/37), the rows.
        """
        N, px = self.horizon, self._plan_x
        lin = self.condenser.linearise_along(x0, px[2:N + 1] if shift else px[1:N], speeds, known)
        E = self.condenser.condense(lin, x0, u_prev)
        x_s = self.cost.steady_state(x_d, lin, float(bounds.u_max[-1]))
        H, b = self.cost.assemble(E, x_d, x_s)
        rows_ok = self.layout.write(E, bounds, x_s, u_prev, self._stage0(bounds, u_prev, feedback, applied_prev))
        return E, x_s, H, b, rows_ok

    # ------------------------------------------------------------------ step
    def solve(self, x0: np.ndarray, u_prev: float, x_d: np.ndarray, speeds: np.ndarray | float,
              known: np.ndarray | None = None, mode: str = "startup", s0: float = 0.0,
              shift: bool = True, feedback: float = 0.0, applied_prev: float | None = None
              ) -> ChannelSolution:
        """Solve the channel OCP from ``x̄_0 = x0`` and update the plan (memory).

        Parameters
        ----------
        x0
            Initial nominal state (the measured state in ``startup`` mode).
        u_prev
            ``ū_{k−1}``, the previous nominal input.
        x_d
            Channel part of the LMPC command ``v_d``.
        speeds
            Scheduled surge speed per stage (N,) or one value (ignored by surge).
        known
            Known-term acceleration (n,) held over the horizon, or ``None``.
        mode
            ``startup``, ``guarded``, ``rigid`` or ``flexible``.
        s0
            Initial flexible tube level (rigid-tube units).
        shift
            Linearise along the *shifted* previous plan (a new step) or along the plan itself (an
            SQP re-iteration within the step).
        feedback, applied_prev
            With ``applied_prev`` (the input actually applied at the previous step, ``τ_{k−1}``)
            the stage-0 input and rate rows are imposed *exactly on the actual input*
            ``τ_k = ū_0 + feedback`` (``feedback = K z_k``, known at this step):
            ``|τ_k| ≤ u_max`` and ``|τ_k − τ_{k−1}| ≤ Δu_max`` (original bounds), instead of the
            tightened nominal rows — the actual input then never violates them when the QP is
            feasible; ``|ū_0|`` itself stays inside the mode's nominal input bound (the input
            bound of the box the additive mismatch bound covers). The shifted candidate of the
            previous solution still satisfies these rows whenever ``z_k`` is in the tube and
            ``|KΔz| ≤ ē`` (its ``ū_0`` met the nominal input row of stage 1 of the previous
            step), so recursive feasibility is kept.
        """
        stats, keys = self.stats, self._keys
        t_start = t = stats.clock()
        if stats.calls is not None:
            stats.calls.append((self.name, self.get_memory(), (x0, u_prev, x_d, speeds, known, mode, s0),
                                {"shift": shift, "feedback": feedback, "applied_prev": applied_prev}))
        N, n = self.horizon, self.n
        x0 = np.asarray(x0, float).reshape(n)
        x_d = np.asarray(x_d, float).reshape(n)
        if not isinstance(speeds, float | int) and np.ndim(speeds) != 0:
            speeds = np.asarray(speeds, float).reshape(N)
        elif self.condenser.scheduled:
            speeds = np.full(N, float(speeds))
        else:
            speeds = None  # surge: the model does not depend on the speed
        known = self._zeros_n if known is None else np.asarray(known, float).reshape(n)
        u_prev = float(u_prev)
        if not self._valid:
            self.reset(x0, u_prev)
        provider = self._provider(mode)
        measured = x0 if mode in ("startup", "guarded") else None
        if self._reference:
            bounds = provider(s0, measured)
            levels, feasible = bounds.s, bounds.feasible
            E, x_s, H, b, rows_ok = self._assemble_reference(x0, u_prev, x_d, speeds, known, shift, bounds,
                                                             feedback, applied_prev)
        else:  # the same, in one compiled call
            E, H, b = self._E, self.cost.H, self.cost.b
            levels, feasible, x_s, rows_ok = self._assemble(provider, s0, measured, x0, u_prev, x_d, speeds, known,
                                                            shift, feedback, applied_prev)
        self._last_condensed = (x0, E, x_s, u_prev, x_d)
        t = stats.record(keys["update"], t)
        stats.count(keys["solves"])
        if mode == "guarded" and feasible and rows_ok:
            # the X ⊖ Ω state rows first; if they cannot be met from this state, the original box
            z, solver, _ = self.solvers.solve(H, b)
            if z is None:
                stats.count(keys["guard_relaxed"])
                bounds = self._stage_bounds("startup", s0, x0)
                levels, feasible = bounds.s, bounds.feasible
                stage0 = self._stage0(bounds, u_prev, feedback, applied_prev)
                rows_ok = self.layout.write(E, bounds, x_s, u_prev, stage0)
            elif solver == "active_set":
                stats.count(keys["warm_hits"])
        else:
            z = None
        if z is None and feasible and rows_ok:
            z, solver, secondary = self.solvers.solve(H, b)
            if solver == "active_set":
                stats.count(keys["warm_hits"])
            if secondary:
                stats.count(keys["qp_failures"])
                if z is not None:
                    stats.count(keys["secondary_solves"])
        elif z is None:  # the tightened set is empty: infeasible without asking a solver
            solver = "none"
            stats.count(keys["qp_failures"])
            stats.count(keys["empty_bounds"])
        stats.record(keys["solve"], t)
        if z is None:
            stats.count(keys["fallbacks"])
            plan_u = self.solvers.shifted_plan(self._plan_u, u_prev)
            dv = np.diff(plan_u, prepend=u_prev)
            slack, success = np.nan, False
        else:
            dv = z[:N]
            plan_u = dv.cumsum()
            plan_u += u_prev
            slack, success = float(z[N]), True
        plan_x = np.empty((N + 1, n))
        plan_x[0] = x0
        np.add((E[:, 1:] @ dv).reshape(N, n), E[:, 0].reshape(N, n), out=plan_x[1:])
        self._plan_x, self._plan_u, self._valid = plan_x, plan_u, True
        result = ChannelSolution(u0=float(plan_u[0]), plan_u=plan_u, plan_x=plan_x, success=success,
                                 solver=solver, slack=slack, x_s=x_s, s=levels)
        self.last = result
        stats.record(keys["total"], t_start)
        return result
