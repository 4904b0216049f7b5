"""Solver chain of the channel QP: active set → Clarabel → OSQP → shifted plan (``docs/performance.md``).

1. The exact active-set warm start (:mod:`auv_drake.control.active_set`): the previous step's
   active set solved as an equality-constrained QP in numpy/LAPACK and accepted only under the full
   KKT test. It hits on ≈ 99 % of the closed-loop steps; a hit never touches the Drake program.
2. The configured primary (Clarabel) and fallback (OSQP, iteration cap) on a Drake
   ``MathematicalProgram`` built once: the cost and the rows are written into it only when they
   run. A returned point violating a hard row by more than 1e-5 (scaled) also triggers the next
   solver; an accepted point is polished on its detected active set.
3. If all fail: ``None``, and the caller applies :meth:`SolverChain.shifted_plan` — the previous
   plan shifted by one stage (the recursive-feasibility candidate), projected stage by stage onto
   the mode's input and rate bounds so that repeated fallbacks walk the input back into the
   feasible set.
"""

from __future__ import annotations

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from auv_drake.control.active_set import ActiveSetWarmStart
from auv_drake.control.config import SolverConfig
from auv_drake.control.tube.ocp.layout import RowLayout

__all__ = ["SolverChain"]


class SolverChain:
    """The solvers of one channel QP over the rows of ``layout`` (module docstring).

    Parameters
    ----------
    layout
        The QP's rows (``A``, ``lo``, ``hi``, ``scale`` are read at every solve).
    config
        Solver order and options.
    name
        Prefix of the Drake variable names.
    """

    def __init__(self, layout: RowLayout, config: SolverConfig, name: str) -> None:
        self.layout = layout
        self.config = config
        N, nv, m = layout.horizon, layout.n_vars, layout.size
        prog = MathematicalProgram()
        self._vars = prog.NewContinuousVariables(nv, f"{name}_du")
        self._cost = prog.AddQuadraticCost(np.eye(nv), np.zeros(nv), self._vars, is_convex=True)
        self._n_lin = layout.rates.start  # states, facets, inputs: general rows; then the box
        self._rows = prog.AddLinearConstraint(layout.A[:self._n_lin], layout.lo[:self._n_lin],
                                              layout.hi[:self._n_lin], self._vars)
        self._box = prog.AddBoundingBoxConstraint(np.zeros(nv), np.zeros(nv), self._vars)
        self.prog = prog
        self._osqp, self._clarabel = OsqpSolver(), ClarabelSolver()
        self.osqp_options = SolverOptions()
        for key, value in (("max_iter", config.osqp_max_iter), ("eps_abs", config.osqp_eps),
                           ("eps_rel", config.osqp_eps), ("polishing", int(config.osqp_polishing)), ("verbose", 0)):
            self.osqp_options.SetOption(self._osqp.solver_id(), key, value)
        self._clarabel_options = SolverOptions()
        self.order = [config.primary] + ([config.fallback] if config.fallback not in ("none", config.primary) else [])
        # default guess "σ = 0 only"; the equality solves get a unit curvature on σ (irrelevant
        # wherever σ ≥ 0 is active, rejected by the KKT test elsewhere)
        sigma_only = np.zeros(m)
        sigma_only[layout.sigma] = -1.0
        reg = np.zeros(nv)
        reg[N] = 1.0
        self.warm = (ActiveSetWarmStart(self._cost, self._vars, m, default_active=sigma_only, regularise=reg)
                     if config.active_set else None)
        if self.warm is not None:
            self.warm.set_constant_default(np.eye(1, nv, N), np.zeros(1))  # σ = 0

    # ------------------------------------------------------------------ memory
    def get_memory(self) -> np.ndarray:
        """The remembered active set (one ±1/0 per row; zeros without the warm start)."""
        return self.warm.get_memory() if self.warm is not None else np.zeros(self.layout.size)

    def set_memory(self, signs: np.ndarray) -> None:
        if self.warm is not None:
            self.warm.set_memory(signs)

    # ------------------------------------------------------------------ solve
    def solve(self, H: np.ndarray, b: np.ndarray) -> tuple[np.ndarray | None, str, bool]:
        """``(z, solver, secondary)``: the optimum and who found it, or ``(None, "none", …)``.

        ``secondary`` tells that the primary solver failed (a counted QP failure).
        """
        L = self.layout
        if self.warm is not None:
            z = self.warm.solve(H, b, L.A, L.lo, L.hi, L.scale)
            if z is not None:
                return z, "active_set", False
        m = self._n_lin
        self._cost.evaluator().UpdateCoefficients(H, b)
        self._rows.evaluator().UpdateCoefficients(L.A[:m], L.lo[:m], L.hi[:m])
        self._box.evaluator().set_bounds(L.lo[m:], L.hi[m:])
        for i, name in enumerate(self.order):
            if name == "osqp":
                res = self._osqp.Solve(self.prog, None, self.osqp_options)
            else:
                res = self._clarabel.Solve(self.prog, None, self._clarabel_options)
            if res.is_success():
                z = res.get_x_val()
                if self._check(z):
                    if self.warm is not None:  # remember its active set; exact polish if KKT holds
                        z = self.warm.observe(z, H, b, L.A, L.lo, L.hi, L.scale)
                    return z, name, i > 0
        return None, "none", True

    def _check(self, z: np.ndarray) -> bool:
        """A returned point satisfies every hard row to 1e-5 (scaled by the row's size)."""
        if not np.all(np.isfinite(z)):
            return False
        L = self.layout
        r = L.A @ z
        viol = np.maximum(L.lo - r, r - L.hi) / L.scale
        return bool(np.max(viol) <= 1e-5)

    def shifted_plan(self, plan_u: np.ndarray, u_prev: float) -> np.ndarray:
        """The previous plan shifted by one stage, projected onto the current input and rate rows."""
        N = self.layout.horizon
        u_lo, u_hi, d_lo, d_hi = self.layout.input_bounds(u_prev)
        target = plan_u.tolist()[1:] + [float(plan_u[-1])]
        out = np.empty(N)
        last = u_prev
        for k in range(N):
            lo_k, hi_k = u_lo[k], u_hi[k]
            value = min(max(target[k], lo_k), hi_k) if lo_k <= hi_k else 0.5 * (lo_k + hi_k)
            value = min(max(value, last + d_lo[k]), last + d_hi[k]) if d_lo[k] <= d_hi[k] else last
            last = value
            out[k] = last
        return out
