"""The solver chain of every online QP: active set → primary → fallback (``docs/performance.md``).

Each online QP ``min ½ z'Hz + b'z, lo ≤ Az ≤ hi`` — the LMPC guidance (paper eqs. 26–28), the
underactuated path guidance, the channel OCPs (eqs. 14, 38) — owns one :class:`SolverChain` over a
Drake ``MathematicalProgram`` it built once. Per solve the chain tries, in this order:

1. The exact active-set warm start (:mod:`auv_drake.control.active_set`): the previous solve's
   active set as an equality-constrained QP in numpy/LAPACK, accepted only under the full KKT test.
   A hit never touches the Drake program.
2. The Drake solvers of :attr:`SolverChain.order` (Clarabel, OSQP), called directly on the program.
   The owner's ``write_program`` callback writes the step's cost and rows into it first, and only
   then: a warm-start hit skips that work. A returned point that violates a row by more than
   ``row_tolerance`` (scaled), when one is given, counts as a failure of that solver. An accepted
   point is polished on its detected active set (:meth:`ActiveSetWarmStart.observe
   <auv_drake.control.active_set.ActiveSetWarmStart.observe>`).
3. If every solver fails: ``None``; the owner applies its own fallback (the held command of the
   guidance, the shifted plan of a channel OCP) and the chain counts it.

The chain owns the fallback order, the counters (:attr:`SolverChain.counts`: ``solves``,
``warm_hits``, ``qp_failures`` — the primary failed —, ``secondary_solves``, ``fallbacks``) and,
when its :class:`~auv_drake.control.statistics.Statistics` object times (``stats.timing``), the
wall time of each solve in ``"<name>.solve"``. Timing never changes a result.

Drake's OSQP wrapper ignores initial guesses (it builds a new workspace per call), so none is
passed; option names are OSQP 1.x.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from auv_drake.control.active_set import ActiveSetWarmStart
from auv_drake.control.statistics import Statistics

__all__ = ["COUNTERS", "QpSolution", "SolverChain", "SolverChainOwner", "solver_order"]

COUNTERS = ("solves", "warm_hits", "qp_failures", "secondary_solves", "fallbacks")
"""The counters of :attr:`SolverChain.counts`."""

_SOLVER_NAMES = ("clarabel", "osqp")


def solver_order(primary: str, fallback: str = "auto") -> tuple[str, ...]:
    """The Drake solvers a chain tries: ``primary``, then ``fallback`` unless it is ``"none"`` or
    the primary again; ``"auto"`` is the other of Clarabel and OSQP."""
    if primary not in _SOLVER_NAMES:
        raise ValueError(f"unknown QP solver {primary!r} (expected one of {_SOLVER_NAMES})")
    if fallback == "auto":
        fallback = "osqp" if primary == "clarabel" else "clarabel"
    return (primary,) + ((fallback,) if fallback not in ("none", primary) else ())


class QpSolution(NamedTuple):
    """One :meth:`SolverChain.solve`: the optimum (``None`` when every solver failed), who found it
    (``"active_set"``, ``"clarabel"``, ``"osqp"`` or ``"none"``) and whether the primary failed."""

    z: np.ndarray | None
    solver: str
    secondary: bool


class SolverChain:
    """Active set → the Drake solvers of ``order`` on one program built once (module docstring).

    Parameters
    ----------
    prog
        The owner's program (built once; the owner's ``write_program`` updates it in place).
    cost, variables
        Its quadratic cost binding and decision variables (the columns of ``A``).
    n_rows
        Rows of the QP's ``A`` (the active-set memory holds one sign per row).
    order
        Solver names, tried in turn (:func:`solver_order`).
    osqp_options
        OSQP 1.x options (e.g. ``max_iter``, ``eps_abs``, ``eps_rel``, ``polishing``, ``verbose``).
    active_set
        Use the active-set warm start (an :class:`ActiveSetWarmStart` is built with
        ``warm_start_options``).
    warm_start_options
        Keyword arguments of :class:`ActiveSetWarmStart` (``default_active``, ``regularise`` …).
    row_tolerance
        Reject a Drake solver's point that violates a row by more than this (scaled by the row's
        ``scale``); ``None``: accept what the solver calls a success.
    name
        Prefix of the statistics keys (``"<name>.solve"``).
    stats
        Where the solve times go when ``stats.timing`` is set; ``None``: a private, untimed object.
    """

    def __init__(self, prog: MathematicalProgram, cost, variables, n_rows: int, order: Sequence[str], *,
                 osqp_options: Mapping[str, float | int] | None = None, active_set: bool = True,
                 warm_start_options: Mapping[str, object] | None = None, row_tolerance: float | None = None,
                 name: str = "qp", stats: Statistics | None = None) -> None:
        for solver in order:
            if solver not in _SOLVER_NAMES:
                raise ValueError(f"unknown QP solver {solver!r} (expected one of {_SOLVER_NAMES})")
        self.prog = prog
        self.order = list(order)
        self.name = name
        self.row_tolerance = row_tolerance
        self._osqp, self._clarabel = OsqpSolver(), ClarabelSolver()
        self.osqp_options = SolverOptions()
        for key, value in (osqp_options or {}).items():
            self.osqp_options.SetOption(self._osqp.solver_id(), key, value)
        self._clarabel_options = SolverOptions()
        self.warm = (ActiveSetWarmStart(cost, variables, n_rows, **(warm_start_options or {}))
                     if active_set else None)
        self.n_rows = int(n_rows)
        self.counts = dict.fromkeys(COUNTERS, 0)
        """Solves, warm-start hits, primary failures, fallback successes, all-failed solves."""
        self.stats = Statistics() if stats is None else stats
        self._solve_key = f"{name}.solve"

    # ------------------------------------------------------------------ counters
    qp_failures = property(lambda self: self.counts["qp_failures"], doc="Solves whose primary solver failed.")
    fallbacks = property(lambda self: self.counts["fallbacks"],
                         doc="Solves every solver failed (the owner applied its own fallback).")

    def reset_counters(self) -> None:
        """Zero every counter."""
        for key in self.counts:
            self.counts[key] = 0

    # ------------------------------------------------------------------ memory
    def get_memory(self) -> np.ndarray:
        """The remembered active set (one ±1/0 per row; zeros without the warm start)."""
        return self.warm.get_memory() if self.warm is not None else np.zeros(self.n_rows)

    def set_memory(self, signs: np.ndarray) -> None:
        if self.warm is not None:
            self.warm.set_memory(signs)

    # ------------------------------------------------------------------ solve
    def solve(self, H: np.ndarray, b: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              scale: np.ndarray, write_program: Callable[[], None]) -> QpSolution:
        """Solve ``min ½ z'Hz + b'z, lo ≤ Az ≤ hi`` (module docstring).

        Parameters
        ----------
        H, b, A, lo, hi
            The step's QP (read, not kept).
        scale
            The rows' sizes (the warm start's and the row check's tolerances are relative to them).
        write_program
            Writes the step's cost and rows into :attr:`prog`; called only when a Drake solver runs.
        """
        stats = self.stats
        start = stats.clock()
        counts = self.counts
        counts["solves"] += 1
        warm = self.warm
        if warm is not None:
            z = warm.solve(H, b, A, lo, hi, scale)
            if z is not None:
                counts["warm_hits"] += 1
                stats.record(self._solve_key, start)
                return QpSolution(z, "active_set", False)
        write_program()
        for i, name in enumerate(self.order):
            if name == "osqp":
                result = self._osqp.Solve(self.prog, None, self.osqp_options)
            else:
                result = self._clarabel.Solve(self.prog, None, self._clarabel_options)
            if result.is_success():
                z = result.get_x_val()
                if self.row_tolerance is None or self.rows_hold(z, A, lo, hi, scale):
                    if warm is not None:  # remember its active set; exact polish if KKT holds
                        z = warm.observe(z, H, b, A, lo, hi, scale)
                    if i > 0:
                        counts["qp_failures"] += 1
                        counts["secondary_solves"] += 1
                    stats.record(self._solve_key, start)
                    return QpSolution(z, name, i > 0)
        counts["qp_failures"] += 1
        counts["fallbacks"] += 1
        stats.record(self._solve_key, start)
        return QpSolution(None, "none", True)

    def rows_hold(self, z: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray, scale: np.ndarray) -> bool:
        """``z`` is finite and satisfies every row to :attr:`row_tolerance` (scaled by the row's size)."""
        if not np.all(np.isfinite(z)):
            return False
        r = A @ z
        viol = np.maximum(lo - r, r - hi) / scale
        return bool(np.max(viol) <= self.row_tolerance)


class SolverChainOwner:
    """The diagnostics of a QP owner whose one :class:`SolverChain` is ``self.chain`` (the guidance
    laws): its failure counters and the statistics it shares with the chain."""

    chain: SolverChain
    qp_failures = property(lambda self: self.chain.qp_failures, doc="Steps whose primary solver failed.")
    fallbacks = property(lambda self: self.chain.fallbacks, doc="Steps that held the previous command.")

    @property
    def stats(self) -> Statistics:
        """The statistics the step times go to (shared with the solver chain)."""
        return self.chain.stats

    @stats.setter
    def stats(self, stats: Statistics) -> None:
        self.chain.stats = stats
