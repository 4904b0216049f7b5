"""Tracking cost of the channel OCP (paper eqs. 13 and 37) and its steady-state target.

Cost, in the decision vector ``z = (Δ, σ)`` of :mod:`auv_drake.control.tube.ocp.layout`::

    Σ_{k=1}^{N−1} ‖x̄_k − x_d‖²_Q + R Σ_k Δ_k² + ‖x̄_N − x_s‖²_{P_T} + ρ_σ σ   =   ½ z'Hz + b'z + const

(plus ``10⁻⁸ σ²`` to keep ``H`` positive definite). With the condensed prediction
``x̄_k = x_free,k + G_k Δ`` stacked as ``E = [e | G]`` over ``k = 1 … N``, the residuals
``D = [e − t | G]`` (``t`` the stacked targets ``x_d … x_d, x_s``) and the block-diagonal weight
``W = diag(Q, …, Q, P_T)``, the Gram matrix ``D'WD = [[·, e'WG], [G'We, G'WG]]`` gives
``H = 2 (G'WG + R I)`` and ``b = 2 G'W(e − t)``; the slack is priced linearly (exact penalty).

``x_s`` is the steady state of the terminal-stage discrete model nearest ``x_d`` in the ``Q``
metric, its input clipped to the terminal input bound (the speed command of a one-input channel is
generally not an equilibrium).
"""

from __future__ import annotations

import numpy as np

from auv_drake.control.tube.ocp.condenser import LinearisedModel

__all__ = ["TrackingCost"]


class TrackingCost:
    """``H, b`` of the tracking cost and the steady state ``x_s`` (module docstring).

    Parameters
    ----------
    Q, R
        Stage weights (diagonal of ``Q``; ``R`` on the increments).
    P
        Terminal weight ``P_T`` (scaled by the configuration's ``terminal_weight_scale``).
    horizon
        ``N``.
    terminal_penalty
        ``ρ_σ``, the price of the terminal slack.
    """

    def __init__(self, Q: np.ndarray, R: float, P: np.ndarray, horizon: int, terminal_penalty: float) -> None:
        n, N = Q.size, horizon
        self.Q, self.R, self.P = Q, float(R), P
        self.n, self.horizon = n, N
        self.terminal_penalty = float(terminal_penalty)
        W = np.zeros((n * N, n * N))
        W[:n * (N - 1), :n * (N - 1)] = np.diag(np.tile(Q, N - 1))
        W[n * (N - 1):, n * (N - 1):] = P
        self._W = W
        self._W2 = 2.0 * W  # H and b are twice the Gram blocks
        self.weights = np.stack([self._W2[k * n:(k + 1) * n, k * n:(k + 1) * n] for k in range(N)])
        """The diagonal blocks of ``2W`` (``(N, n, n)``: ``2Q`` … ``2Q``, ``2P_T``), for the compiled kernel."""
        self.weights.setflags(write=False)
        self._two_r = np.full(N, 2.0 * self.R)
        self.H = np.diag(np.concatenate([self._two_r, [1e-8]]))
        self.b = np.zeros(N + 1)
        self.b[N] = self.terminal_penalty
        self._H_dv = self.H[:N, :N]
        self._two_r_eye = np.diag(self._two_r)
        self._D = np.empty((n * N, N + 1), order="F")  # [x_free − targets | G]
        self._residual = self._D[:, 0].reshape(N, n)
        self._q_list = Q.tolist()

    def assemble(self, E: np.ndarray, x_d: np.ndarray, x_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H, b)`` from the stacked prediction ``E`` (buffers, overwritten by the next call)."""
        N = self.horizon
        D, e = self._D, E[:, 0].reshape(N, -1)
        np.subtract(e[:N - 1], x_d, out=self._residual[:N - 1])
        np.subtract(e[N - 1], x_s, out=self._residual[N - 1])
        D[:, 1:] = E[:, 1:]
        gram = D.T @ (self._W2 @ D)
        np.add(gram[1:, 1:], self._two_r_eye, out=self._H_dv)
        self.b[:N] = gram[1:, 0]
        return self.H, self.b

    def steady_state(self, x_d: np.ndarray, lin: LinearisedModel, u_lim: float) -> np.ndarray:
        """Steady state ``x_s`` of the terminal-stage model ``lin`` nearest ``x_d`` (Q metric), ``|u| ≤ u_lim``.

        ``x = A x + B u + c`` gives ``x = d u + e`` (``d = (I − A)⁻¹B``, ``e = (I − A)⁻¹c``); the
        nearest such point has ``u = d'Q(x_d − e) / d'Qd``, clipped.
        """
        if self.n == 1:
            a = 1.0 - float(lin.A[-1, 0, 0])
            if abs(a) < 1e-12:
                return x_d.copy()
            d0, e0 = float(lin.B[-1, 0]) / a, float(lin.c[-1, 0]) / a
            q0 = self._q_list[0]
            denom = d0 * q0 * d0
            if not np.isfinite(denom) or denom < 1e-14:
                return x_d.copy()
            u = min(max(d0 * q0 * (float(x_d[0]) - e0) / denom, -u_lim), u_lim)
            return np.array([d0 * u + e0])
        (a00, a01), (a10, a11) = lin.A[-1].tolist()
        b0, b1 = lin.B[-1].tolist()
        c0, c1 = lin.c[-1].tolist()
        i00, i01, i10, i11 = 1.0 - a00, -a01, -a10, 1.0 - a11
        det = i00 * i11 - i01 * i10
        if abs(det) < 1e-12:
            return x_d.copy()
        d0, d1 = (i11 * b0 - i01 * b1) / det, (-i10 * b0 + i00 * b1) / det
        e0, e1 = (i11 * c0 - i01 * c1) / det, (-i10 * c0 + i00 * c1) / det
        q0, q1 = self._q_list
        denom = d0 * q0 * d0 + d1 * q1 * d1
        if not np.isfinite(denom) or denom < 1e-14:
            return x_d.copy()
        xd0, xd1 = x_d.tolist()
        u = (d0 * q0 * (xd0 - e0) + d1 * q1 * (xd1 - e1)) / denom
        u = min(max(u, -u_lim), u_lim)
        return np.array([d0 * u + e0, d1 * u + e1])
