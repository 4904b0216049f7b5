"""The LMPC's quadratic program over the speed increments, built once (paper eqs. 27–29).

:class:`LmpcProgram` holds the constraint rows of (27)–(28) on ``Δ = (Δv̄_0, …, Δv̄_{N−1})`` — the
speed rows ``v_min ≤ E v̄_{t−1} + CΔ ≤ v_max`` then the increment box ``|Δ| ≤ Δv̄_max`` — with their
bounds and scales, the Drake ``MathematicalProgram`` of the same problem and the shared
:class:`~auv_drake.control.solvers.SolverChain` that solves it (active set, then ``config.solver``,
then the other of Clarabel and OSQP). The chain writes the step's cost and speed bounds into the
program (``UpdateCoefficients``/``set_bounds``) only when a Drake solver runs.
"""

from __future__ import annotations

import numpy as np
from pydrake.solvers import MathematicalProgram

from auv_drake.control.config import GuidanceConfig
from auv_drake.control.solvers import SolverChain, solver_order
from auv_drake.control.statistics import Statistics

__all__ = ["LmpcProgram"]


class LmpcProgram:
    """Constraints (27)–(28), the program and the solver chain of the LMPC QP.

    Parameters
    ----------
    config
        Horizon, speed and increment bounds and solver options (:class:`GuidanceConfig`).
    speed_rows
        ``C`` (5N, 5N): the stacked speeds are ``E v̄_{t−1} + CΔ``.
    stats
        Where the chain's solve times go (``None``: a private, untimed object).
    """

    def __init__(self, config: GuidanceConfig, speed_rows: np.ndarray, stats: Statistics | None = None) -> None:
        n = config.horizon
        self.n_decision = 5 * n
        nd = self.n_decision
        dv_max = np.asarray(config.increment_max, float)
        self.rows = np.vstack([speed_rows, np.eye(nd)])
        """(10N, 5N) the speed rows then the increment rows."""
        self.lower = np.empty(2 * nd)
        """Row lower bounds; the speed part is rewritten by :meth:`set_speed_bounds` each step."""
        self.upper = np.empty(2 * nd)
        """Row upper bounds; the speed part is rewritten by :meth:`set_speed_bounds` each step."""
        lim_all = np.tile(dv_max, n)
        self.lower[nd:] = -lim_all
        self.upper[nd:] = lim_all
        self._v_lo_all = np.tile(np.asarray(config.speed_min, float), n)
        self._v_hi_all = np.tile(np.asarray(config.speed_max, float), n)
        self.scale = np.concatenate([np.maximum(np.maximum(np.abs(self._v_lo_all), np.abs(self._v_hi_all)), 1e-3),
                                     lim_all])
        """Row scales of the active-set KKT test."""
        # --- program, built once
        prog = MathematicalProgram()
        self._x = prog.NewContinuousVariables(nd, "dv")
        self._cost = prog.AddQuadraticCost(np.eye(nd), np.zeros(nd), self._x, is_convex=True)
        lim = np.tile(dv_max, n)
        self._box = prog.AddBoundingBoxConstraint(-lim, lim, self._x)
        self._speed = prog.AddLinearConstraint(speed_rows, np.full(nd, -1.0), np.full(nd, 1.0), self._x)
        self.prog = prog
        self._cost_eval = self._cost.evaluator()
        self.chain = SolverChain(prog, self._cost, self._x, 2 * nd, solver_order(config.solver),
                                 osqp_options={"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 4000, "polishing": 1,
                                               "verbose": 0},
                                 active_set=config.active_set, name="guidance", stats=stats)
        """The QP's solvers (active set → ``config.solver`` → the other), counters and solve times."""
        self.H: np.ndarray | None = None
        """The Hessian of the last :meth:`solve`."""
        self.b: np.ndarray | None = None
        """The linear cost of the last :meth:`solve`."""

    def set_speed_bounds(self, v0: np.ndarray) -> None:
        """The speed rows' bounds ``v_min − v0 ≤ CΔ ≤ v_max − v0`` for ``v0 = E v̄_{t−1}`` (5N)."""
        nd = self.n_decision
        np.subtract(self._v_lo_all, v0, out=self.lower[:nd])
        np.subtract(self._v_hi_all, v0, out=self.upper[:nd])

    def solve(self, H: np.ndarray, b: np.ndarray) -> tuple[np.ndarray | None, str]:
        """Minimise ``½Δ'HΔ + b'Δ`` over the rows; ``(Δ*, solver name)``, ``Δ* = None`` on failure."""
        self.H, self.b = H, b
        dv, name, _ = self.chain.solve(H, b, self.rows, self.lower, self.upper, self.scale, self._write_program)
        return dv, name

    def _write_program(self) -> None:
        """The step's cost and speed bounds into the Drake program (only when a Drake solver runs)."""
        nd = self.n_decision
        self._cost_eval.UpdateCoefficients(self.H, self.b)
        self._speed.evaluator().set_bounds(self.lower[:nd], self.upper[:nd])
