"""Exact active-set warm start for the small online QPs (LMPC, channel OCPs), in numpy/LAPACK.

The online QPs change little from one control period to the next: on the 100 s paper scenario the
optimal active set of a channel QP equals the previous step's on 99 % of the steps (LMPC 99 %), and
it is ``{σ ≥ 0}`` alone on most channel steps. Drake's OSQP wrapper cannot warm start (it builds a
new workspace per call) and Clarabel is an interior-point method (≈ 13 iterations); neither
exploits that.

:class:`ActiveSetWarmStart` keeps the active set of the last solution and, at the next step, solves
the *equality-constrained* QP with those rows held at their bounds,

    min ½ z'Hz + b'z   s.t.   a_i'z = β_i   (i in the guessed active set),

directly from ``H, b`` with one LAPACK call (``scipy.linalg.lapack``): ``dposv`` on the reduced
Hessian when the rows fix variables (the default set, e.g. ``σ = 0``; no set at all), ``dgesv`` on
the KKT matrix otherwise. The candidate is accepted only when it satisfies the KKT conditions of
the full QP:

- primal feasibility of every row ``lo ≤ Az ≤ hi`` (tolerance ``1e-9`` relative to the row's
  scale);
- dual feasibility: the multipliers ``λ`` of ``Hz + b + A_act'λ = 0`` (normal equations, ``dposv``)
  have the sign of their bound (``λ_i ≥ 0`` on an upper bound, ``≤ 0`` on a lower one, tolerance
  ``1e-9·(1 + ‖Hz+b‖∞)``).

For a convex QP these conditions are sufficient: an accepted point *is* the optimum of the full
QP (not an approximation). When the guess fails (the active set changed) the caller runs its
regular solvers (Clarabel/OSQP) and hands the solution to :meth:`observe`, which reads the new
active set from it and *polishes* it — the equality-constrained solve on that set, accepted under
the same test — so the returned point is exact whenever the detected set is the optimal one.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

__all__ = ["ActiveSetWarmStart"]


class ActiveSetWarmStart:
    """Guess-and-verify active-set solve of ``min ½z'Hz + b'z, lo ≤ Az ≤ hi`` (see module docstring).

    Parameters
    ----------
    cost_binding, variables
        The caller's Drake cost binding and decision variables (the order of ``A``'s columns);
        only the number of variables is used — the equality solves work on ``H, b`` directly.
    n_rows
        Rows of ``A``.
    detect_tol
        Relative slack below which a row of a returned point counts as active.
    default_active
        Signs (+1 upper, −1 lower, 0) of the set tried when the remembered one fails.
    regularise
        Extra diagonal curvature of the equality solves only (the KKT test uses the true ``H``):
        harmless where the active set fixes the variable; used for the channel slack ``σ``, whose
        ``1e-8`` curvature makes the KKT system too ill-conditioned for an exact ``σ = 0`` row.
    repair
        Primal–dual updates of a failed set before the default set is tried.
    """

    def __init__(self, cost_binding, variables, n_rows: int, detect_tol: float = 1e-7,
                 default_active: np.ndarray | None = None, regularise: np.ndarray | None = None,
                 repair: int = 3) -> None:
        n = len(variables)
        self.n = n
        self.n_rows = int(n_rows)
        self.repair = int(repair)
        self._reg = None if regularise is None else np.diag(np.asarray(regularise, float))
        signs = np.zeros(self.n_rows) if default_active is None else np.asarray(default_active, float)
        self._idx0 = np.flatnonzero(signs)
        self._upper0 = signs[self._idx0] > 0.0
        self._fixed0 = None  # (free slice, fixed index, value) when the default set fixes variables
        self._tol_key, self._tol = None, None
        self._detect_tol = float(detect_tol)
        self._idx, self._upper = self._idx0, self._upper0
        self.hits = 0
        self.misses = 0

    def set_constant_default(self, A0: np.ndarray, b0: np.ndarray) -> None:
        """Declare the default set's rows constant, ``A0 z = b0`` (e.g. ``σ = 0``).

        Rows that fix trailing variables (unit rows on the last variables, the only case used)
        are eliminated: the default solve is one ``dposv`` on the leading block of ``H``.
        """
        A0, b0 = np.atleast_2d(np.asarray(A0, float)), np.atleast_1d(np.asarray(b0, float))
        k = A0.shape[0]
        if not np.array_equal(A0, np.eye(self.n)[self.n - k:]):
            raise ValueError("the constant default set must fix the last variables (unit rows)")
        free, fixed = slice(0, self.n - k), slice(self.n - k, self.n)
        reg_free = None if self._reg is None or not self._reg[free, free].any() else self._reg[free, free]
        self._fixed0 = (free, fixed, b0.copy(), bool(b0.any()), reg_free)

    # ------------------------------------------------------------------ state
    def get_memory(self) -> np.ndarray:
        """The remembered active set as ``n_rows`` signs (+1 upper, −1 lower, 0 inactive)."""
        out = np.zeros(self.n_rows)
        out[self._idx] = np.where(self._upper, 1.0, -1.0)
        return out

    def set_memory(self, signs: np.ndarray) -> None:
        signs = np.asarray(signs, float)
        idx = np.flatnonzero(signs)
        upper = signs[idx] > 0.0
        idx0 = self._idx0
        if idx.size == idx0.size and (idx.size == 0 or bool((idx == idx0).all() and (upper == self._upper0).all())):
            idx, upper = idx0, self._upper0  # the default set (its solve eliminates the fixed variables)
        self._idx, self._upper = idx, upper

    @property
    def active_set(self) -> tuple[np.ndarray, np.ndarray]:
        """``(row indices, at_upper)`` of the remembered active set."""
        return self._idx.copy(), self._upper.copy()

    # ------------------------------------------------------------------ solve
    def _solve_eq(self, H: np.ndarray, b: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  idx: np.ndarray, upper: np.ndarray) -> np.ndarray | None:
        """The equality-constrained QP on the rows ``idx`` held at their bounds, or ``None``."""
        k, n = idx.size, self.n
        if k > n:
            return None
        if idx is self._idx0 and self._fixed0 is not None:  # eliminate the fixed variables
            free, fixed, value, nonzero, reg_free = self._fixed0
            z = np.empty(n)
            z[fixed] = value
            rhs = -(b[free] + H[free, fixed] @ value) if nonzero else -b[free]
            H_ff = H[free, free] if reg_free is None else H[free, free] + reg_free
            _, z[free], info = lapack.dposv(H_ff, rhs)
            return z if info == 0 else None
        Hr = H if self._reg is None else H + self._reg
        if k == 0:
            _, z, info = lapack.dposv(Hr, -b)
        else:
            kkt = np.zeros((n + k, n + k))
            Aa = A[idx]
            kkt[:n, :n] = Hr
            kkt[:n, n:] = Aa.T
            kkt[n:, :n] = Aa
            rhs = np.concatenate([-b, np.where(upper, hi[idx], lo[idx])])
            _, _, sol, info = lapack.dgesv(kkt, rhs)
            z = sol[:n]
        return z if info == 0 else None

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
        _, lam, info = lapack.dposv(Aa @ Aa.T, -(Aa @ g))
        if info != 0 or not float(np.abs(g + Aa.T @ lam).max()) <= 1e-7 * (1.0 + gmax):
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
            z = self._solve_eq(H, b, A, lo, hi, idx, upper)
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
        zp = self._solve_eq(H, b, A, lo, hi, idx, upper)
        if zp is not None and self._kkt(zp, H, b, A, lo, hi, self._tolerance(scale), idx, upper):
            return zp
        return z
