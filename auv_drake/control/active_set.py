"""Exact active-set warm start for the small online QPs (issue 6), on Drake ``MathematicalProgram``.

The online QPs (LMPC, the three channel OCPs) change little from one control period to the next:
on the 100 s paper scenario the optimal active set of a channel QP equals the previous step's on
96–99 % of the steps (LMPC 94 %), and it is empty on 88–98 % of the channel steps. Drake's OSQP
wrapper cannot warm start (it builds a new workspace per call), Clarabel is an interior-point method
(≈ 13 iterations, 0.15–0.35 ms through Drake); neither exploits that.

:class:`ActiveSetWarmStart` keeps the active set of the last solution and, at the next step, solves
the *equality-constrained* QP with those rows held at their bounds,

    min ½ z'Hz + b'z   s.t.   a_i'z = β_i   (i in the guessed active set),

with Drake's equality-constrained QP solver (``EqConstrainedQP``: one KKT factorisation,
≈ 2–5 µs through Drake) on a second ``MathematicalProgram`` that *shares the cost binding* of the
main program — so the cost is updated once, in place, for both. The candidate is accepted only
when it satisfies the KKT conditions of the full QP, checked in numpy:

- primal feasibility of every row ``lo ≤ Az ≤ hi`` (tolerance ``1e-9`` relative to the row's
  scale);
- dual feasibility: the multipliers ``λ`` of ``Hz + b + A_act'λ = 0`` have the sign of their bound
  (``λ_i ≥ 0`` on an upper bound, ``≤ 0`` on a lower one, tolerance ``1e-9·(1 + ‖Hz+b‖∞)``).

For a convex QP these conditions are sufficient: an accepted point *is* the optimum of the full
QP (not an approximation). When the guess fails (the active set changed) the caller runs its
regular solvers (Clarabel/OSQP) and hands the solution to :meth:`observe`, which reads the new
active set from it and *polishes* it — the equality-constrained solve on that set, accepted under
the same KKT test — so the returned point is exact whenever the detected set is the optimal one.
"""

from __future__ import annotations

import numpy as np
from pydrake.solvers import ChooseBestSolver, MakeSolver, MathematicalProgram

__all__ = ["ActiveSetWarmStart"]

try:  # numpy's LAPACK gufunc without the Python-level checks of np.linalg.solve (≈ 5 µs less)
    from numpy.linalg import _umath_linalg

    def _solve_small(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _umath_linalg.solve1(a, b, signature="dd->d")
except (ImportError, AttributeError):  # pragma: no cover - other numpy layouts
    def _solve_small(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        try:
            return np.linalg.solve(a, b)
        except np.linalg.LinAlgError:
            return np.full(b.shape, np.nan)


class ActiveSetWarmStart:
    """Guess-and-verify active-set solve of ``min ½z'Hz + b'z, lo ≤ Az ≤ hi`` (see module docstring).

    Parameters
    ----------
    cost_binding
        The main program's ``QuadraticCost`` binding (shared, so ``UpdateCoefficients`` on it
        updates this program too).
    variables
        The decision variables of the main program (all of them, in the order of ``A``'s columns).
    detect_tol
        Relative slack below which a row of a returned point counts as active.
    """

    def __init__(self, cost_binding, variables, n_rows: int, detect_tol: float = 1e-7,
                 default_active: np.ndarray | None = None, regularise: np.ndarray | None = None,
                 repair: int = 3) -> None:
        n = len(variables)
        self.n = n
        self.n_rows = int(n_rows)
        self.repair = int(repair)
        # two programs sharing the cost: unconstrained, and with the active rows as equalities
        # (an equality constraint added with zero rows is never seen by the solver, so the
        # empty active set has its own program)
        free = MathematicalProgram()
        free.AddDecisionVariables(variables)
        free.AddCost(cost_binding)
        prog = MathematicalProgram()
        prog.AddDecisionVariables(variables)
        prog.AddCost(cost_binding)
        self._eq = prog.AddLinearEqualityConstraint(np.eye(1, n), np.zeros(1), variables)
        if regularise is not None:  # extra curvature, harmless where the active set fixes the variable
            reg = np.diag(np.asarray(regularise, float))
            free.AddQuadraticCost(reg, np.zeros(n), variables, is_convex=True)
            prog.AddQuadraticCost(reg, np.zeros(n), variables, is_convex=True)
        signs = np.zeros(self.n_rows) if default_active is None else np.asarray(default_active, float)
        self._idx0 = np.flatnonzero(signs)
        self._upper0 = signs[self._idx0] > 0.0
        # the default set gets its own program with its rows added once (they must be rows whose
        # coefficients and bound never change, e.g. σ ≥ 0: ``default_rows = (A0, b0)``)
        self._default_prog = None
        self.prog, self.free_prog = prog, free
        self._eq_eval = self._eq.evaluator()
        self._variables, self._cost_binding, self._regularise = variables, cost_binding, regularise
        self._tol_key, self._tol = None, None
        self._solver = MakeSolver(ChooseBestSolver(prog))
        self.solver_name = self._solver.solver_id().name()
        self._detect_tol = float(detect_tol)
        self._idx, self._upper = self._idx0, self._upper0
        self.hits = 0
        self.misses = 0

    def set_constant_default(self, A0: np.ndarray, b0: np.ndarray) -> None:
        """Declare the default set's rows constant (``A0 z = b0``): its solve needs no update."""
        prog = MathematicalProgram()
        prog.AddDecisionVariables(self._variables)
        prog.AddCost(self._cost_binding)
        prog.AddLinearEqualityConstraint(np.atleast_2d(A0), np.atleast_1d(b0), self._variables)
        if self._regularise is not None:
            prog.AddQuadraticCost(np.diag(np.asarray(self._regularise, float)), np.zeros(self.n), self._variables,
                                  is_convex=True)
        self._default_prog = prog

    # ------------------------------------------------------------------ state
    def forget(self) -> None:
        """Drop the remembered active set (the next :meth:`solve` tries the default set)."""
        self._idx, self._upper = self._idx0, self._upper0

    def get_memory(self) -> np.ndarray:
        """The remembered active set as ``n_rows`` signs (+1 upper, −1 lower, 0 inactive)."""
        out = np.zeros(self.n_rows)
        out[self._idx] = np.where(self._upper, 1.0, -1.0)
        return out

    def set_memory(self, signs: np.ndarray) -> None:
        signs = np.asarray(signs, float)
        idx = np.flatnonzero(signs)
        upper = signs[idx] > 0.0
        if np.array_equal(idx, self._idx0) and np.array_equal(upper, self._upper0):
            idx, upper = self._idx0, self._upper0
        self._idx, self._upper = idx, upper

    @property
    def active_set(self) -> tuple[np.ndarray, np.ndarray]:
        """``(row indices, at_upper)`` of the remembered active set."""
        return self._idx.copy(), self._upper.copy()

    # ------------------------------------------------------------------ solve
    def _solve_eq(self, A: np.ndarray, lo: np.ndarray, hi: np.ndarray, idx: np.ndarray,
                  upper: np.ndarray) -> np.ndarray | None:
        k = idx.size
        if k > self.n:
            return None
        if idx is self._idx0 and self._default_prog is not None:
            res = self._solver.Solve(self._default_prog, None, None)
        elif k:
            self._eq_eval.UpdateCoefficients(A[idx], np.where(upper, hi[idx], lo[idx]))
            res = self._solver.Solve(self.prog, None, None)
        else:
            res = self._solver.Solve(self.free_prog, None, None)
        if not res.is_success():
            return None
        return res.get_x_val()

    def _tolerance(self, scale: np.ndarray) -> np.ndarray:
        if self._tol_key is not scale:
            self._tol_key, self._tol = scale, 1e-9 * scale
        return self._tol

    def _kkt(self, z: np.ndarray, H: np.ndarray, b: np.ndarray, A: np.ndarray, lo: np.ndarray,
             hi: np.ndarray, tol: np.ndarray, idx: np.ndarray, upper: np.ndarray) -> bool:
        r = A @ z
        v = np.maximum(lo - r, r - hi)  # > 0: violated; ≈ 0: at a bound (NaN fails below)
        if not (v <= tol).all():
            return False
        k = idx.size
        if k == 0:
            return True
        g = H @ z
        g += b
        gmax = float(np.abs(g).max())
        if k == 1:  # the common case (e.g. only σ ≥ 0 active): scalars
            i = int(idx[0])
            if float(v[i]) < -float(tol[i]):
                return False  # the active row is not at its bound: the equality solve lost accuracy
            a = A[i]
            lam = -float(a @ g) / float(a @ a)
            if not float(np.abs(g + lam * a).max()) <= 1e-7 * (1.0 + gmax):
                return False
            signed = lam if upper[0] else -lam
            return signed >= -1e-9 * (1.0 + gmax + abs(lam))
        if (v[idx] < -tol[idx]).any():
            return False  # an active row is not at its bound: the equality solve lost accuracy
        Aa = A[idx]
        with np.errstate(all="ignore"):  # a singular system gives non-finite λ: rejected below
            lam = _solve_small(Aa @ Aa.T, -(Aa @ g))
        if not float(np.abs(g + Aa.T @ lam).max()) <= 1e-7 * (1.0 + gmax):
            return False  # dependent rows (or NaN): the multipliers are not determined this way
        signed = np.where(upper, lam, -lam)
        return float(signed.min()) >= -1e-9 * (1.0 + gmax + float(np.abs(lam).max()))

    def solve(self, H: np.ndarray, b: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              scale: np.ndarray) -> np.ndarray | None:
        """The exact optimum if found from the remembered active set, else ``None``.

        Tries the remembered set; when its candidate fails the KKT test, up to ``repair``
        primal–dual updates of the set (add the violated rows at the violated side, drop the rows
        whose multiplier has the wrong sign), then the default set. ``H, b`` must already be in the
        shared cost (they are used only for the KKT test). ``scale`` (per row, > 0) sets the
        feasibility tolerance ``1e-9·scale``.
        """
        tol = self._tolerance(scale)
        idx, upper = self._idx, self._upper
        tried_default = False
        for attempt in range(self.repair + 2):
            z = self._solve_eq(A, lo, hi, idx, upper)
            if z is not None and self._kkt(z, H, b, A, lo, hi, tol, idx, upper):
                self._idx, self._upper = idx, upper
                self.hits += 1
                return z
            tried_default = tried_default or idx is self._idx0
            nxt = None if z is None or attempt >= self.repair else self._repaired(z, H, b, A, lo, hi, tol, idx, upper)
            if nxt is None:
                if tried_default:
                    break
                idx, upper, tried_default = self._idx0, self._upper0, True
            else:
                idx, upper = nxt
        self.misses += 1
        return None

    def _repaired(self, z, H, b, A, lo, hi, tol, idx, upper):
        """One primal–dual update of the active set, or ``None`` if it would not change."""
        r = A @ z
        over, under = r - hi > tol, lo - r > tol
        keep = np.ones(idx.size, dtype=bool)
        if idx.size:
            g = H @ z + b
            Aa = A[idx]
            try:
                lam = np.linalg.lstsq(Aa.T, -g, rcond=None)[0]
            except np.linalg.LinAlgError:
                return None
            signed = np.where(upper, lam, -lam)
            keep = signed >= -1e-9 * (1.0 + float(np.abs(lam).max()))
        add = np.flatnonzero(over | under)
        add = add[~np.isin(add, idx)]
        if add.size == 0 and keep.all():
            return None
        new_idx = np.concatenate([idx[keep], add])
        new_upper = np.concatenate([upper[keep], over[add]])
        if new_idx.size > self.n:
            return None
        order = np.argsort(new_idx, kind="stable")
        return new_idx[order], new_upper[order]

    def observe(self, z: np.ndarray, H: np.ndarray, b: np.ndarray, A: np.ndarray, lo: np.ndarray,
                hi: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """Remember the active set of a solution from another solver; return it polished if exact."""
        r = A @ z
        tol = self._detect_tol * scale
        at_hi = np.isfinite(hi) & (hi - r <= tol)
        at_lo = np.isfinite(lo) & (r - lo <= tol) & ~at_hi
        idx = np.flatnonzero(at_hi | at_lo)
        upper = at_hi[idx]
        self._idx, self._upper = idx, upper
        zp = self._solve_eq(A, lo, hi, idx, upper)
        if zp is not None and self._kkt(zp, H, b, A, lo, hi, self._tolerance(scale), idx, upper):
            return zp
        return z
