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

Assembly: the steps from ``lin`` to ``rows`` are done by an injected assembler
(:mod:`auv_drake.control.tube.ocp.assembly`): by default
:class:`~auv_drake.control.tube.ocp.assembly.CompiledAssembler`, one compiled call
(:func:`~auv_drake.control.tube.ocp.kernels.assemble`; in the flexible mode from ``s_0 > 0`` the
same call computes the bounds first, :func:`~auv_drake.control.tube.ocp.kernels.assemble_flexible`),
or :class:`~auv_drake.control.tube.ocp.assembly.NumpyAssembler`, the parts' numpy methods, the
reference it is tested against (``assembler=NumpyAssembler`` picks it). The parts, the assembler and
the mode bounds are built once (:class:`~auv_drake.control.tube.channel_qp.ChannelQp`, the base
class); :class:`ChannelOcp` adds the plan and the step.

Rigid retry (``solve(rigid_retry=True)``): when the flexible QP fails (its tightened set is empty
or no solver finds a solution), the same step is solved once more with the rigid tube's bounds
(eq. 14) from the same ``x̄_0``; only if that fails too is the shifted plan used (a counted
fallback). :attr:`ChannelSolution.mode` is the mode that answered.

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
else is deterministic. Counters (:class:`ChannelCounters`) and per-part times go to the shared
:class:`~auv_drake.control.statistics.Statistics` under ``"<channel>.<key>"``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from auv_drake.control.config import ChannelMpcConfig
from auv_drake.control.memory import MemoryLayout
from auv_drake.control.statistics import Statistics
from auv_drake.control.tube.channel_qp import ChannelQp
from auv_drake.control.tube.ocp.assembly import AssembledQp, AssemblerFactory, stage0_rows
from auv_drake.control.tube.ocp.bounds import NominalBox, flexible_levels
from auv_drake.control.tube.ocp.condenser import LinearisedModel
from auv_drake.control.tube.ocp.solvers import SolverChain
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.synthesis.results import ChannelTube

__all__ = ["ChannelOcp", "ChannelSolution", "ChannelCounters", "flexible_levels", "LinearisedModel"]

_COUNTERS = ("solves", "qp_failures", "secondary_solves", "fallbacks", "empty_bounds", "warm_hits", "guard_relaxed",
             "rigid_retries", "input_rows_relaxed")

_Call = tuple[np.ndarray, float, np.ndarray, "np.ndarray | None", np.ndarray, bool, float, "float | None"]
"""One solve's normalised inputs ``(x0, u_prev, x_d, speeds, known, shift, feedback, applied_prev)``."""


@dataclass
class ChannelSolution:
    """Result of one channel step; ``mode`` is the mode whose QP answered (``rigid`` after a rigid
    retry of a failed flexible QP, :meth:`ChannelOcp.solve`)."""

    u0: float
    plan_u: np.ndarray
    plan_x: np.ndarray
    success: bool
    solver: str
    slack: float
    x_s: np.ndarray
    s: np.ndarray
    mode: str = "startup"
    input_rows_relaxed: bool = False


class ChannelCounters:
    """The counters of a channel OCP, read from its :class:`Statistics` (keys ``"<channel>.<counter>"``)."""

    stats: Statistics
    _keys: dict[str, str]

    def _counter(self, key: str) -> int:
        return self.stats.counts.get(self._keys[key], 0)

    solves = property(lambda self: self._counter("solves"), doc="OCP solves (every call).")
    qp_failures = property(lambda self: self._counter("qp_failures"),
                           doc="QPs whose primary solver failed, or whose tightened set is empty (a rigid "
                               "retry is a QP of its own).")
    secondary_solves = property(lambda self: self._counter("secondary_solves"),
                                doc="QPs solved by the fallback solver.")
    fallbacks = property(lambda self: self._counter("fallbacks"), doc="Calls answered with the shifted plan.")
    empty_bounds = property(lambda self: self._counter("empty_bounds"), doc="QPs with an empty tightened set.")
    warm_hits = property(lambda self: self._counter("warm_hits"), doc="QPs solved by the active-set warm start.")
    guard_relaxed = property(lambda self: self._counter("guard_relaxed"),
                             doc="``guarded`` calls whose stage-1 X ⊖ s_1 Ω rows were infeasible (solved on X).")
    input_rows_relaxed = property(lambda self: self._counter("input_rows_relaxed"),
                                  doc="Tube-mode QPs infeasible with the stage-0 rows on the actual input, "
                                      "answered with the nominal's own stage-0 rows (:meth:`ChannelOcp.solve`).")
    rigid_retries = property(lambda self: self._counter("rigid_retries"),
                             doc="Flexible calls whose QP failed and that were solved again with the rigid tube.")


class ChannelOcp(ChannelQp, ChannelCounters):
    """The nominal OCP of one channel: the QP built once (:class:`~auv_drake.control.tube.channel_qp.ChannelQp`),
    the plan it keeps between steps and the solve of each step (module docstring).

    Parameters
    ----------
    name, vehicle, tube, config, period
        The channel, the coefficients, its offline data, its weights and settings, the control
        period ``T`` (s) (:class:`~auv_drake.control.tube.channel_qp.ChannelQp`).
    stats
        Where counters and timing samples go (shared with the controller); a new one if omitted.
    nominal_box, rate_floor
        The nominal box of the tube modes and ``ē₀`` of the flexible rate rows; defaults from the
        tube (:class:`~auv_drake.control.tube.channel_qp.ChannelQp`).
    assembler
        Builds the assembler on the OCP's parts (:data:`~auv_drake.control.tube.ocp.assembly.AssemblerFactory`):
        the compiled kernel (``None``, the default) or the numpy reference
        (:class:`~auv_drake.control.tube.ocp.assembly.NumpyAssembler`); :meth:`set_assembler` swaps it.
    """

    def __init__(self, name: str, vehicle: VehicleParameters, tube: ChannelTube,
                 config: ChannelMpcConfig, period: float, stats: Statistics | None = None,
                 nominal_box: NominalBox | None = None, rate_floor: float | None = None,
                 assembler: AssemblerFactory | None = None) -> None:
        super().__init__(name, vehicle, tube, config, period, nominal_box, rate_floor, assembler)
        n, N = self.n, self.horizon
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

    # ------------------------------------------------------------------ step
    def solve(self, x0: np.ndarray, u_prev: float, x_d: np.ndarray, speeds: np.ndarray | float,
              known: np.ndarray | None = None, mode: str = "startup", s0: float = 0.0,
              shift: bool = True, feedback: float = 0.0, applied_prev: float | None = None,
              rigid_retry: bool = False) -> ChannelSolution:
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
        rigid_retry
            In ``flexible`` mode: when the QP fails, solve the step again with the rigid tube's
            bounds (eq. 14, counted in :attr:`rigid_retries`) before falling back to the shifted
            plan; the result's ``mode`` is then ``rigid``.
        """
        stats = self.stats
        t_start = stats.clock()
        if stats.calls is not None:
            stats.calls.append((self.name, self.get_memory(), (x0, u_prev, x_d, speeds, known, mode, s0),
                                {"shift": shift, "feedback": feedback, "applied_prev": applied_prev}))
        call = self._normalised_call(x0, u_prev, x_d, speeds, known, shift, feedback, applied_prev)
        if not self._valid:
            self.reset(call[0], call[1])
        stats.count(self._keys["solves"])
        qp, z, solver = self._solve_qp(mode, s0, call)
        if z is None and rigid_retry and mode == "flexible":
            stats.count(self._keys["rigid_retries"])
            mode = "rigid"
            qp, z, solver = self._solve_qp(mode, s0, call)
        relaxed = False
        if z is None and call[7] is not None and mode in ("rigid", "flexible") and self.config.relax_input_rows:
            stats.count(self._keys["input_rows_relaxed"])
            call = (*call[:7], None)  # stage 0 keeps the nominal's rows; the caller clips the actual input
            qp, z, solver = self._solve_qp(mode, s0, call)
            relaxed = z is not None
        result = self._advance_plan(qp, z, solver, mode, call[0], call[1], relaxed)
        stats.record(self._keys["total"], t_start)
        return result

    def _normalised_call(self, x0: np.ndarray, u_prev: float, x_d: np.ndarray, speeds: np.ndarray | float,
                         known: np.ndarray | None, shift: bool, feedback: float,
                         applied_prev: float | None) -> _Call:
        """The inputs of :meth:`solve` as arrays of the channel's shapes (``speeds`` ``None`` for surge,
        whose model does not depend on the speed; ``known`` zeros when omitted)."""
        N, n = self.horizon, self.n
        if not isinstance(speeds, float | int) and np.ndim(speeds) != 0:
            speeds = np.asarray(speeds, float).reshape(N)
        elif self.condenser.scheduled:
            speeds = np.full(N, float(speeds))
        else:
            speeds = None
        known = self._zeros_n if known is None else np.asarray(known, float).reshape(n)
        return (np.asarray(x0, float).reshape(n), float(u_prev), np.asarray(x_d, float).reshape(n), speeds, known,
                shift, feedback, applied_prev)

    def _solve_qp(self, mode: str, s0: float, call: _Call) -> tuple[AssembledQp, np.ndarray | None, str]:
        """Assemble the QP of ``mode`` and solve it: ``(qp, z or None, solver)``.

        ``guarded``: the ``X ⊖ Ω`` state rows first; if they cannot be met from this state, the
        original box (counted ``guard_relaxed``). An empty tightened set is infeasible without
        asking a solver (``qp_failures``, ``empty_bounds``).
        """
        stats, keys = self.stats, self._keys
        t = stats.clock()
        x0, u_prev, x_d, speeds, known, shift, feedback, applied_prev = call
        measured = x0 if mode in ("startup", "guarded") else None
        qp = self.assembler.assemble(self._provider(mode), s0, measured, x0, self._plan_x, u_prev, x_d, speeds,
                                     known, shift, feedback, applied_prev)
        self._last_condensed = (x0, qp.E, qp.x_s, u_prev, x_d)
        t = stats.record(keys["update"], t)
        z, solver = None, "none"
        if mode == "guarded" and qp.feasible and qp.rows_ok:
            z, solver, _ = self.solvers.solve(qp.H, qp.b)
            if z is None:
                stats.count(keys["guard_relaxed"])
                bounds = self._stage_bounds("startup", s0, x0)
                stage0 = stage0_rows(self.base_bounds, bounds, u_prev, feedback, applied_prev)
                rows_ok = self.layout.write(qp.E, bounds, qp.x_s, u_prev, stage0)
                qp = replace(qp, levels=bounds.s, feasible=bounds.feasible, rows_ok=rows_ok)
            elif solver == "active_set":
                stats.count(keys["warm_hits"])
        if z is None and qp.feasible and qp.rows_ok:
            z, solver, secondary = self.solvers.solve(qp.H, qp.b)
            if solver == "active_set":
                stats.count(keys["warm_hits"])
            if secondary:
                stats.count(keys["qp_failures"])
                if z is not None:
                    stats.count(keys["secondary_solves"])
        elif z is None:
            solver = "none"
            stats.count(keys["qp_failures"])
            stats.count(keys["empty_bounds"])
        stats.record(keys["solve"], t)
        return qp, z, solver

    def _advance_plan(self, qp: AssembledQp, z: np.ndarray | None, solver: str, mode: str, x0: np.ndarray,
                      u_prev: float, relaxed: bool = False) -> ChannelSolution:
        """The new plan ``ū_k = ū_{−1} + Σ_{j≤k} Δ_j``, ``x̄ = x_free + G Δ`` (eq. 15) from the QP's
        solution, or from the shifted previous plan when there is none (a counted fallback)."""
        N, n = self.horizon, self.n
        if z is None:
            self.stats.count(self._keys["fallbacks"])
            plan_u = self.solvers.shifted_plan(self._plan_u, u_prev)
            dv = np.diff(plan_u, prepend=u_prev)
            slack, success = np.nan, False
        else:
            dv = z[:N]
            plan_u = dv.cumsum()
            plan_u += u_prev
            slack, success = float(z[N]), True
        E = qp.E
        plan_x = np.empty((N + 1, n))
        plan_x[0] = x0
        np.add((E[:, 1:] @ dv).reshape(N, n), E[:, 0].reshape(N, n), out=plan_x[1:])
        self._plan_x, self._plan_u, self._valid = plan_x, plan_u, True
        result = ChannelSolution(u0=float(plan_u[0]), plan_u=plan_u, plan_x=plan_x, success=success,
                                 solver=solver, slack=slack, x_s=qp.x_s, s=qp.levels, mode=mode,
                                 input_rows_relaxed=relaxed)
        self.last = result
        return result
