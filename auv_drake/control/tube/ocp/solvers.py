"""The channel QP's solver chain: active set → Clarabel → OSQP → shifted plan (``docs/performance.md``).

The chain itself is :class:`auv_drake.control.solvers.SolverChain`, shared by every online QP;
:class:`ChannelSolverChain` builds it over the rows of a channel's :class:`RowLayout`:

1. The exact active-set warm start, with the default guess "``σ = 0`` only" (the exact-penalty
   slack of the soft terminal constraint) and a unit curvature on ``σ`` in its equality solves. It
   hits on ≈ 99 % of the closed-loop steps; a hit never touches the Drake program.
2. The configured primary (Clarabel) and fallback (OSQP, iteration cap) on a Drake
   ``MathematicalProgram`` built once: the cost and the rows are written into it only when they
   run. A returned point violating a hard row by more than 1e-5 (scaled) also triggers the next
   solver; an accepted point is polished on its detected active set.
3. If all fail: ``None``, and the caller applies :meth:`ChannelSolverChain.shifted_plan` — the previous
   plan shifted by one stage (the recursive-feasibility candidate), projected stage by stage onto
   the mode's input and rate bounds so that repeated fallbacks walk the input back into the
   feasible set.

``SolverChain`` here is :class:`ChannelSolverChain` (the name the channel OCP imports).
"""

from __future__ import annotations

import numpy as np
from pydrake.solvers import MathematicalProgram

from auv_drake.control.config import SolverConfig
from auv_drake.control.solvers import SolverChain as _SolverChain
from auv_drake.control.solvers import solver_order
from auv_drake.control.tube.ocp.layout import RowLayout

__all__ = ["ChannelSolverChain", "SolverChain"]


class ChannelSolverChain(_SolverChain):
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
        N, nv, m = layout.horizon, layout.n_vars, layout.size
        prog = MathematicalProgram()
        variables = prog.NewContinuousVariables(nv, f"{name}_du")
        cost = prog.AddQuadraticCost(np.eye(nv), np.zeros(nv), variables, is_convex=True)
        self._n_lin = layout.rates.start  # states, facets, inputs: general rows; then the box
        self._rows = prog.AddLinearConstraint(layout.A[:self._n_lin], layout.lo[:self._n_lin],
                                              layout.hi[:self._n_lin], variables)
        self._box = prog.AddBoundingBoxConstraint(np.zeros(nv), np.zeros(nv), variables)
        # default guess "σ = 0 only"; the equality solves get a unit curvature on σ (irrelevant
        # wherever σ ≥ 0 is active, rejected by the KKT test elsewhere)
        sigma_only = np.zeros(m)
        sigma_only[layout.sigma] = -1.0
        reg = np.zeros(nv)
        reg[N] = 1.0
        super().__init__(
            prog, cost, variables, m, solver_order(config.primary, config.fallback),
            osqp_options={"max_iter": config.osqp_max_iter, "eps_abs": config.osqp_eps, "eps_rel": config.osqp_eps,
                          "polishing": int(config.osqp_polishing), "verbose": 0},
            active_set=config.active_set, warm_start_options={"default_active": sigma_only, "regularise": reg},
            row_tolerance=1e-5, name=name)
        self.layout = layout
        self.config = config
        self._vars, self._cost = variables, cost
        if self.warm is not None:
            self.warm.set_constant_default(np.eye(1, nv, N), np.zeros(1))  # σ = 0
        self._H: np.ndarray | None = None
        self._b: np.ndarray | None = None

    # ------------------------------------------------------------------ solve
    def solve(self, H: np.ndarray, b: np.ndarray, *rows) -> tuple[np.ndarray | None, str, bool]:
        """``(z, solver, secondary)``: the optimum of the layout's QP and who found it, or
        ``(None, "none", True)``; ``secondary`` tells that the primary solver failed (a counted QP
        failure). With ``rows = (A, lo, hi, scale, write_program)``: the shared chain's solve."""
        if rows:
            return super().solve(H, b, *rows)
        L = self.layout
        self._H, self._b = H, b
        return super().solve(H, b, L.A, L.lo, L.hi, L.scale, self._write_program)

    def _write_program(self) -> None:
        """The cost and the layout's rows into the Drake program (before a Drake solver runs)."""
        L, m = self.layout, self._n_lin
        self._cost.evaluator().UpdateCoefficients(self._H, self._b)
        self._rows.evaluator().UpdateCoefficients(L.A[:m], L.lo[:m], L.hi[:m])
        self._box.evaluator().set_bounds(L.lo[m:], L.hi[m:])

    def _check(self, z: np.ndarray) -> bool:
        """A returned point satisfies every hard row to 1e-5 (scaled by the row's size)."""
        L = self.layout
        return self.rows_hold(z, L.A, L.lo, L.hi, L.scale)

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


SolverChain = ChannelSolverChain
"""The name :mod:`auv_drake.control.tube.channel_ocp` imports (the channel's chain)."""
