"""Prediction model and condensing of the channel OCP (paper eqs. 12 and 15, real-time iteration).

The nonlinear channel model ``ẋ = A(ū_k) x + g(x) + B(ū_k) u + d`` of
:mod:`auv_drake.model.channels` (``ū_k`` the scheduled surge speed of stage ``k``, ``d`` the known
terms fed forward from the measurement) is linearised at every stage along the *shifted previous
nominal plan* ``(x̂_k, û_k)`` (stage 0 at the current nominal state). With
``J = A(ū) + ∂g/∂x`` and ``g`` homogeneous quadratic (``∂g/∂x·x = 2g``), the affine term
``c = f(x̂, û) − J x̂ − B û`` is ``d − g(x̂)``. The affine model is discretised over ``T`` with the
input held: ``[A_d, B_d, c_d]`` is the top block row of ``exp([[J, B, c], 0] T)``, to fifth order
(error ``(‖J‖T)⁶/720 < 1e-8`` on REMUS): with ``X = JT`` and ``Γ = Σ_{i≤4} X^i/(i+1)!``,
``A_d = I + ΓX`` and ``[B_d, c_d] = Γ [B, c] T`` — batched over the stages.

Evaluation (a few numpy calls per step, whatever ``N``):

- ``Y = [X | B T | c T]`` is linear in the stage *features* ``φ_k = (1, ū_k, ū_k², |x̂_k|,
  x̂_k ⊙ |x̂_k|, x̂_k, x̂_k ⊗ x̂_k, d)`` (:attr:`ChannelModel.schedule_terms
  <auv_drake.model.channels.ChannelModel.schedule_terms>`, :attr:`~auv_drake.model.channels.
  ChannelModel.quadratic_coefficients`): one product ``Φ K`` with ``K`` built once;
- ``ΓY`` by Horner on ``Y`` itself, ``V ← X V + Y/i!``, each step one product
  ``[X | I/i!] [V; Y]`` — the same product ``Φ K`` lays out every ``[X | I/i!]`` and ``[·; Y]``.

Condensing: with the input increments ``Δ_k = ū_k − ū_{k−1}`` (``ū_{−1}`` the previous input),
``x̄_k = x_free,k + G_k Δ``. Stacking ``x̄_1 … x̄_N``, eq. (15) is the unit lower block-bidiagonal
system ``x̄_{k+1} − A_k x̄_k = B_k ū_k + c_k`` (``x̄_0`` moved to the right-hand side), so
``E = [x_free | G]`` (rows ``k = 1 … N``) is one triangular solve (BLAS ``dtrsm``) of
``[B_k ū_{−1} + c_k (+ A_0 x̄_0) | B_k 1_{j≤k}]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import as_strided
from scipy.linalg import blas

from auv_drake.control.tube.ocp.kernels import HORNER as _TAYLOR
from auv_drake.model.channels import ChannelModel

__all__ = ["LinearisedModel", "Condenser"]


@dataclass
class LinearisedModel:
    """The affine discrete prediction model of one step: ``x_{k+1} = A_k x_k + B_k u_k + c_k``."""

    A: np.ndarray  # (N, n, n)
    B: np.ndarray  # (N, n)
    c: np.ndarray  # (N, n)


class _Features:
    """Column slices of the stage feature matrix ``Φ`` (module docstring) for ``n`` states.

    ``coupled``: the model has a Coriolis tensor, so the features ``x̂`` and ``x̂ ⊗ x̂`` enter.
    """

    def __init__(self, n: int, coupled: bool) -> None:
        sizes = [("one", 1), ("speed", 1), ("speed2", 1), ("abs", n), ("xabs", n), ("known", n)]
        if coupled:
            sizes += [("x", n), ("xx", n * n)]
        start = 0
        for name, size in sizes:
            setattr(self, name, slice(start, start + size))
            start += size
        if not coupled:
            self.x = self.xx = None
        self.size = start
        always = (self.one, self.speed, self.speed2, self.abs, self.xabs, self.known)
        self.offsets = np.array([block.start for block in always]
                                + [-1 if block is None else block.start for block in (self.x, self.xx)], dtype=np.int64)
        """First column of each feature block, in the order of :func:`~auv_drake.control.tube.ocp.kernels.assemble`
        (``one, speed, speed2, abs, xabs, known, x, xx``; −1: absent)."""
        self.offsets.setflags(write=False)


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
        T = float(period)
        self.model, self.n, self.horizon, self.period = model, n, N, T
        drag, coriolis = model.quadratic_coefficients
        A0, A1, B0, B2 = model.schedule_terms
        m_inv = model.mass_inverse
        coupled = bool(coriolis.any())
        self.scheduled = bool(A1.any() or B2.any())
        """Whether the model depends on the scheduled speed (``speeds`` may be ``None`` otherwise)."""
        f = self._f = _Features(n, coupled)
        # coefficients of Y = [X | B T | c T] (per stage n × (n+2)) in the features
        Y = np.zeros((f.size, n, n + 2))
        Y[f.one, :, :n] = T * A0
        Y[f.one, :, n] = T * B0
        Y[f.speed, :, :n] = T * A1
        Y[f.speed2, :, n] = T * B2
        m_drag = m_inv @ drag
        for j in range(n):
            Y[f.abs.start + j, :, :n][:, j] = 2.0 * T * m_drag[:, j]  # ∂q/∂x = C diag(2|x|)
            Y[f.xabs.start + j, :, n + 1] = -T * m_drag[:, j]  # −g(x̂): drag part
            Y[f.known.start + j, j, n + 1] = T  # + d
        if coupled:
            for j in range(n):
                Y[f.x.start + j, :, :n] = T * m_inv @ (coriolis[:, :, j] + coriolis[:, j, :])
                for l in range(n):
                    Y[f.xx.start + j * n + l, :, n + 1] = -T * m_inv @ coriolis[:, j, l]
        Y.setflags(write=False)
        self.coefficients = Y
        """``C_f`` of ``Y = [X | B T | c T] = Σ_f φ_f C_f`` per stage (``(n_f, n, n + 2)``, read-only): the
        one source of the model's coefficients for the product ``Φ K`` and the compiled kernel."""
        self.feature_offsets = f.offsets
        """Offsets of the feature blocks in ``φ`` (:attr:`_Features.offsets`)."""
        # one product Φ K gives, per stage: S_0 = [Y/5!; Y], the Y halves of the stacked operands
        # S_1 … S_3 ([V; Y], the last one's Y with I added to its X block) and [X | I/i!] of the
        # Horner steps i = 4 … 1
        steps = len(_TAYLOR) - 1
        stack, aug = 2 * n * (n + 2), n * 2 * n
        width = steps * stack + steps * aug
        K = np.zeros((f.size, width))
        ones = np.zeros(f.size)
        ones[f.one] = 1.0
        for s in range(steps):
            S = K[:, s * stack:(s + 1) * stack].reshape(f.size, 2 * n, n + 2)
            if s == 0:
                S[:, :n] = _TAYLOR[0] * Y
            S[:, n:] = Y
            if s == steps - 1:  # the last step adds I to ΓX: A_d = I + ΓX
                S[f.one, n:, :n] += np.eye(n)
            step_map = K[:, steps * stack + s * aug:steps * stack + (s + 1) * aug].reshape(f.size, n, 2 * n)
            step_map[:, :, :n] = Y[:, :, :n]
            step_map[:, :, n:] = np.multiply.outer(ones, _TAYLOR[s + 1] * np.eye(n))
        self._K = K
        self._Phi = np.zeros((N, f.size))
        self._Phi[:, f.one] = 1.0
        self._products = np.empty((N, width))
        self._stacks = [self._products[:, s * stack:(s + 1) * stack].reshape(N, 2 * n, n + 2) for s in range(steps)]
        self._augs = [self._products[:, steps * stack + s * aug:steps * stack + (s + 1) * aug].reshape(N, n, 2 * n)
                      for s in range(steps)]
        self._out = np.empty((N, n, n + 2))  # [A_d | B_d | c_d]
        # condensing: L (unit lower block-bidiagonal, Fortran order) and the right-hand side
        nN = n * N
        self._L = np.asfortranarray(np.eye(nN))
        item = self._L.itemsize
        self._L_sub = as_strided(self._L.reshape(-1, order="F")[n:], shape=(N - 1, n, n),
                                 strides=(item * n * (nN + 1), item, item * nN))  # block (k, k−1) = −A_k
        self._rhs = np.zeros((nN, N + 1), order="F")
        self._rhs_free = self._rhs[:, 0].reshape(N, n)
        self._mask = np.repeat(np.tril(np.ones((N, N))), n, axis=0)  # row (k, i), column j: j ≤ k

    def _features(self, x0: np.ndarray, x_rest: np.ndarray, speeds: np.ndarray | None,
                  known: np.ndarray) -> None:
        """Write ``Φ`` for the linearisation points ``x̂ = (x0, x_rest)`` (module docstring)."""
        f, Phi, n = self._f, self._Phi, self.n
        if f.x is None:  # x̂ written where x̂ ⊙ |x̂| goes, then multiplied in place
            xa = Phi[:, f.xabs]
            xa[0] = x0
            xa[1:] = x_rest
            np.multiply(xa, np.abs(xa, out=Phi[:, f.abs]), out=xa)
        else:
            x = Phi[:, f.x]
            x[0] = x0
            x[1:] = x_rest
            np.multiply(x, np.abs(x, out=Phi[:, f.abs]), out=Phi[:, f.xabs])
            xx = Phi[:, f.xx]
            for j in range(n):
                np.multiply(x[:, j:j + 1], x, out=xx[:, j * n:(j + 1) * n])
        Phi[:, f.known] = known
        if self.scheduled:
            Phi[:, f.speed] = speeds[:, None]
            np.multiply(speeds, speeds, out=Phi[:, f.speed2.start])

    def linearise(self, x_hat: np.ndarray, u_hat: np.ndarray, speeds: np.ndarray,
                  known: np.ndarray) -> LinearisedModel:
        """Batched affine ZOH model of every stage about ``(x̂_k, û_k)`` at speeds ``ū_k``.

        ``u_hat`` does not enter (the model is affine in the input). Returns new arrays;
        :meth:`linearise_along` (the hot path) returns views of buffers the next call overwrites.
        """
        x_hat = np.asarray(x_hat, float).reshape(self.horizon, self.n)
        speeds = np.broadcast_to(np.asarray(speeds, float), (self.horizon,))
        lin = self.linearise_along(x_hat[0], x_hat[1:], speeds, np.asarray(known, float).reshape(self.n))
        return LinearisedModel(A=lin.A.copy(), B=lin.B.copy(), c=lin.c.copy())

    def linearise_along(self, x0: np.ndarray, x_rest: np.ndarray, speeds: np.ndarray | None,
                        known: np.ndarray) -> LinearisedModel:
        """:meth:`linearise` about ``x̂ = (x0, x_rest)`` (``x_rest`` the ``N − 1`` later stages).

        ``speeds`` (N,) is read only when the model is :attr:`scheduled`.
        """
        self._features(x0, x_rest, speeds, known)
        n = self.n
        np.matmul(self._Phi, self._K, out=self._products)
        stacks, augs = self._stacks, self._augs
        last = len(augs) - 1
        for s, aug in enumerate(augs):
            np.matmul(aug, stacks[s], out=self._out if s == last else stacks[s + 1][:, :n])
        out = self._out
        return LinearisedModel(A=out[:, :, :n], B=out[:, :, n], c=out[:, :, n + 1])

    def condense(self, lin: LinearisedModel, x0: np.ndarray, u_prev: float) -> np.ndarray:
        """``E = [x_free,k | G_k]`` stacked over ``k = 1 … N`` (``(n·N, 1 + N)``, module docstring)."""
        np.negative(lin.A[1:], out=self._L_sub)
        rhs, free = self._rhs, self._rhs_free
        np.multiply(lin.B, u_prev, out=free)
        free += lin.c
        free[0] += lin.A[0] @ x0
        np.multiply(lin.B.reshape(-1, 1), self._mask, out=rhs[:, 1:])
        return blas.dtrsm(1.0, self._L, rhs, lower=1, diag=1)
