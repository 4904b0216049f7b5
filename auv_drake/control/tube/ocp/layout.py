"""Row layout of the condensed channel QP: every hard row in one stacked array (paper eqs. 13–15, 38).

Decision vector ``z = (Δū_0 … Δū_{N−1}, σ)``: the input increments and the terminal slack. The
rows, in this order (:attr:`RowLayout.states` … :attr:`RowLayout.sigma` are their slices)::

    states   x_lo,k ≤ x_free,k + G_k Δ ≤ x_hi,k            k = 1 … N           (n·N rows)
    facets   F G_N Δ − σ ≤ f − F (x_free,N − x_s)          terminal polytope    (m_f rows)
    inputs   −u_max,k − ū_{−1} ≤ Σ_{j≤k} Δ_j ≤ u_max,k − ū_{−1}    k = 0 … N−1  (N rows)
    rates    −Δu_max,k ≤ Δ_k ≤ Δu_max,k                                          (N rows)
    sigma    0 ≤ σ                                                               (1 row)

The arrays ``A``, ``lo``, ``hi`` are allocated once; only the condensed columns and the bounds are
written per step. ``scale`` (per row) sets the feasibility tolerances of the solver chain.

Soft terminal constraint (exact penalty). ``x̄_N − x_s ∈ X_f = {z : z'P_T z ≤ level}`` is replaced
by the polytope inscribed in it (:func:`terminal_facets`): with ``P_T = LL'`` and ``m`` unit normals
``a_i`` (2 for a scalar channel), ``a_i'L'(x̄_N − x_s) ≤ √level cos(π/m) + σ``; the slack is priced
linearly by the cost, which is exact whenever the price exceeds the constraint's multiplier and
keeps the QP feasible when the terminal set is out of reach (e.g. surge at start-up).
"""

from __future__ import annotations

import numpy as np

from auv_drake.control.tube.ocp.bounds import StageBounds

__all__ = ["RowLayout", "terminal_facets"]


def terminal_facets(P_T: np.ndarray, level: float, facets: int) -> tuple[np.ndarray, np.ndarray]:
    """``(F, f)`` with ``F z ≤ f`` the polytope inscribed in ``{z : z'P_T z ≤ level}``.

    ``n = 1``: the two end points (exact); ``n = 2``: ``max(3, facets)`` facets.
    """
    n = P_T.shape[0]
    L = np.linalg.cholesky(P_T)
    if n == 1:
        normals = np.array([[1.0], [-1.0]])
        dist = np.sqrt(level)
    else:
        m = max(3, int(facets))
        ang = 2 * np.pi * np.arange(m) / m
        normals = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        dist = np.sqrt(level) * np.cos(np.pi / m)
    F = normals @ L.T
    return F, np.full(F.shape[0], dist)


class RowLayout:
    """The stacked rows ``lo ≤ A z ≤ hi`` of one channel QP (layout in the module docstring).

    Parameters
    ----------
    n, horizon
        Channel state dimension and ``N``.
    F, f
        Terminal facets (:func:`terminal_facets`).
    x_scale, u_scale, du_scale
        Magnitudes of the state box (per state), input and rate bounds: the row scales.
    """

    def __init__(self, n: int, horizon: int, F: np.ndarray, f: np.ndarray, x_scale: np.ndarray, u_scale: float,
                 du_scale: float) -> None:
        N = horizon
        self.n, self.horizon = n, N
        self.F, self.f = F, f
        m_f = F.shape[0]
        nN = n * N
        self.states = slice(0, nN)
        self.facets = slice(nN, nN + m_f)
        self.inputs = slice(nN + m_f, nN + m_f + N)
        self.rates = slice(nN + m_f + N, nN + m_f + 2 * N)
        self.sigma = nN + m_f + 2 * N
        self.size = self.sigma + 1
        self.offsets = np.array([self.states.start, self.facets.start, self.inputs.start, self.rates.start],
                                dtype=np.int64)
        """First row of the states, facets, inputs and rates (for the compiled kernel)."""
        self.offsets.setflags(write=False)
        self.n_vars = N + 1
        self.A = np.zeros((self.size, N + 1))
        self.A[self.facets, N] = -1.0
        self.A[self.inputs, :N] = np.tril(np.ones((N, N)))
        self.A[self.rates.start:, :] = np.eye(N + 1)
        self.lo = np.full(self.size, -np.inf)
        self.hi = np.full(self.size, np.inf)
        self.lo[self.sigma] = 0.0
        self.scale = np.concatenate([np.tile(x_scale, N), np.full(m_f, max(float(f[0]), 1e-9)),
                                     np.full(N, max(u_scale, 1e-9)), np.full(N, max(du_scale, 1e-9)), [1.0]])
        # views written per step
        self._A_states = self.A[self.states, :N]
        self._A_facets = self.A[self.facets, :N]
        self._lo_states = self.lo[self.states].reshape(N, n)
        self._hi_states = self.hi[self.states].reshape(N, n)
        self._hi_facets = self.hi[self.facets]
        self._lo_inputs, self._hi_inputs = self.lo[self.inputs], self.hi[self.inputs]
        self._lo_rates, self._hi_rates = self.lo[self.rates], self.hi[self.rates]
        self._i0, self._r0 = self.inputs.start, self.rates.start

    def write(self, E: np.ndarray, bounds: StageBounds, x_s: np.ndarray, u_prev: float,
              stage0: tuple[float, float, float, float] | None) -> bool:
        """Write the rows of one step; returns ``False`` if a stage-0 row is empty.

        ``E`` is ``[x_free,k | G_k]`` stacked over ``k = 1 … N`` (``(n·N, 1 + N)``, ``x_free`` the
        free response). ``stage0 = (u_lo, u_hi, du_lo, du_hi)`` replaces the stage-0 input and rate
        rows (bounds on ``ū_0`` and ``Δū_0``), or ``None``.
        """
        n, N = self.n, self.horizon
        self._A_states[:] = E[:, 1:]
        np.matmul(self.F, E[-n:, 1:], out=self._A_facets)
        xf = E[:, 0].reshape(N, n)
        np.subtract(bounds.x_lo[1:], xf, out=self._lo_states)
        np.subtract(bounds.x_hi[1:], xf, out=self._hi_states)
        np.subtract(self.f, self.F @ (E[-n:, 0] - x_s), out=self._hi_facets)
        u_max, du_max = bounds.u_max, bounds.du_max
        np.subtract(-u_prev, u_max, out=self._lo_inputs)
        np.subtract(u_max, u_prev, out=self._hi_inputs)
        lo, hi, i0, r0 = self.lo, self.hi, self._i0, self._r0
        np.negative(du_max, out=self._lo_rates)
        self._hi_rates[:] = du_max
        if stage0 is None:
            return True
        u_lo, u_hi, du_lo, du_hi = stage0
        lo[i0], hi[i0] = u_lo - u_prev, u_hi - u_prev
        lo[r0], hi[r0] = du_lo, du_hi
        return u_lo - u_prev <= u_hi - u_prev and du_lo <= du_hi

    def input_bounds(self, u_prev: float) -> tuple[list[float], list[float], list[float], list[float]]:
        """The current input and rate bounds as floats: ``(ū lo, ū hi, Δū lo, Δū hi)`` per stage."""
        return ((self._lo_inputs + u_prev).tolist(), (self._hi_inputs + u_prev).tolist(),
                self._lo_rates.tolist(), self._hi_rates.tolist())
