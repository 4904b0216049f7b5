"""Prediction model and condensing of the channel OCP (paper eqs. 12 and 15, real-time iteration).

The nonlinear channel model ``ẋ = A(ū_k) x + g(x) + B(ū_k) u + d`` of
:mod:`auv_drake.model.channels` (``ū_k`` the scheduled surge speed of stage ``k``, ``d`` the known
terms fed forward from the measurement) is linearised at every stage along the *shifted previous
nominal plan* ``(x̂_k, û_k)`` (stage 0 at the current nominal state). With
``J = A(ū) + ∂g/∂x`` and ``g`` homogeneous quadratic (``∂g/∂x·x = 2g``), the affine term
``c = f(x̂, û) − J x̂ − B û`` is ``d − g(x̂)``. The affine model is discretised over ``T`` with the
input held: ``[A_d, B_d, c_d]`` is the top block row of ``exp([[J, B, c], 0] T)``, to fifth order
(error ``(‖J‖T)⁶/720 < 1e-8`` on REMUS): with ``X = JT`` and ``Γ = Σ_{i≤4} X^i/(i+1)!`` (Horner),
``A_d = I + XΓ`` and ``[B_d, c_d] = Γ [B, c] T`` — batched over the stages.

Condensing: with the input increments ``Δ_k = ū_k − ū_{k−1}`` (``ū_{−1}`` the previous input),
``x̄_k = x_free,k + G_k Δ``; ``M_k = [x_free,k | G_k]`` obeys ``M_0 = [x̄_0 | 0]``,
``M_{k+1} = A_k M_k + [B_k ū_{−1} + c_k | B_k 1_{j≤k}]``, evaluated as one product per stage on
``Z_k = [M_k; I]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_drake.model.channels import ChannelModel

__all__ = ["LinearisedModel", "Condenser"]


@dataclass
class LinearisedModel:
    """The affine discrete prediction model of one step: ``x_{k+1} = A_k x_k + B_k u_k + c_k``."""

    A: np.ndarray  # (N, n, n)
    B: np.ndarray  # (N, n)
    c: np.ndarray  # (N, n)


class Condenser:
    """Linearisation and prediction matrices of one channel (module docstring).

    Parameters
    ----------
    model
        The channel model (controller model, ``δ_CD = 0``).
    horizon
        ``N``.
    period
        ``T`` (s).
    """

    def __init__(self, model: ChannelModel, horizon: int, period: float) -> None:
        n, N = model.n, horizon
        self.model, self.n, self.horizon, self.period = model, n, N, float(period)
        self._mass_inv_T = model.mass_inverse * self.period
        self._mass_inv_T_t = self._mass_inv_T.T.copy()
        self._eye = np.eye(n)
        self._mul = np.multiply if n == 1 else np.matmul  # 1 × 1 blocks: elementwise
        # Z_k = [M_k; I] so that M_{k+1} = [A_k | add_k] Z_k is one product
        self._Z = np.zeros((N + 1, n + N + 1, N + 1))
        self._Z[:, n:, :] = np.eye(N + 1)
        self._A_aug = np.empty((N, n, n + N + 1))
        self._mask = np.tril(np.ones((N, N)))[:, None, :]  # column j of G gets B_k for j ≤ k
        self._Xy = np.empty((N, n, n + 2))

    def linearise(self, x_hat: np.ndarray, u_hat: np.ndarray, speeds: np.ndarray,
                  known: np.ndarray) -> LinearisedModel:
        """Batched affine ZOH model of every stage about ``(x̂_k, û_k)`` at speeds ``ū_k``.

        ``u_hat`` does not enter (the model is affine in the input).
        """
        mul, T, n = self._mul, self.period, self.n
        q, dq = self.model.quadratic_terms(x_hat)
        A_s, B_s = self.model.scheduled(speeds)
        Xy = self._Xy  # [X | B T | c T] with X = J T
        X = Xy[:, :, :n]
        np.multiply(A_s, T, out=X)
        X += mul(self._mass_inv_T, dq)
        np.multiply(B_s, T, out=Xy[:, :, n])
        np.subtract(known * T, mul(q, self._mass_inv_T_t), out=Xy[:, :, n + 1])
        eye = self._eye
        P = X * (1.0 / 5.0)
        P += eye
        for c in (1.0 / 4.0, 1.0 / 3.0, 1.0 / 2.0):
            P = mul(X, P)
            P *= c
            P += eye
        out = mul(P, Xy)  # [ΓX | Γ B T | Γ c T]; Γ and X commute, so A_d = I + ΓX
        A = out[:, :, :n]
        A += eye
        return LinearisedModel(A=A, B=out[:, :, n], c=out[:, :, n + 1])

    def condense(self, lin: LinearisedModel, x0: np.ndarray, u_prev: float) -> tuple[np.ndarray, np.ndarray]:
        """``(x_free (N+1, n), E (n·N, 1+N))``: the free response and ``M_k`` stacked over ``k = 1 … N``."""
        n, N = self.n, self.horizon
        A_aug, Z = self._A_aug, self._Z
        B_d = lin.B
        A_aug[:, :, :n] = lin.A
        np.multiply(B_d, u_prev, out=A_aug[:, :, n])
        A_aug[:, :, n] += lin.c
        np.multiply(B_d[:, :, None], self._mask, out=A_aug[:, :, n + 1:])
        Z[0, :n] = 0.0
        Z[0, :n, 0] = x0
        for k in range(N):
            np.matmul(A_aug[k], Z[k], out=Z[k + 1, :n])
        E = Z[1:, :n, :].reshape(n * N, N + 1)
        return Z[:, :n, 0], E
