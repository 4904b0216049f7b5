"""Condensed prediction of the kinematic LMPC (paper eqs. 24–26) as pure functions.

The decision vector is ``Δ = (Δv̄_0, …, Δv̄_{N−1})`` (5N). The speeds are ``v = E v̄_{t−1} + CΔ``
(``C`` block lower triangular of identities) and the predicted poses ``η_{1..N} = c + MΔ``, so that
the cost (26) is ``½ Δ'HΔ + b'Δ`` plus a constant. This module holds

- :class:`LmpcCondensing`: the matrices of the condensing that do not change between steps;
- :func:`linearised_model`: the first-order expansion of eq. (24) in ``(η, v)`` along a pose and
  speed sequence (``jacobian = "linearised"``);
- :func:`condense_prediction`: ``(H, b, M, c)`` for any per-stage Jacobians (and affine terms);
- :func:`condense_current_pose`: the same numbers for one frozen Jacobian without loops
  (``jacobian = "current_pose"``);
- :func:`unwrap_reference`: reference angles moved next to the current pose (wrapped errors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_drake.control.config import GuidanceConfig
from auv_drake.model.dynamics import kinematics_matrix, wrap_angle

__all__ = [
    "LmpcCondensing",
    "condense_current_pose",
    "condense_prediction",
    "kinematics_from_angles",
    "linearised_model",
    "unwrap_reference",
]

_ANGLES = (3, 4)


def kinematics_from_angles(theta: float, psi: float) -> np.ndarray:
    """``kinematics_matrix`` (corrected eq. 17) with plain floats (the same entries; tested equal)."""
    ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    return np.array([[cp * ct, -sp, cp * st, 0.0, 0.0],
                     [sp * ct, cp, sp * st, 0.0, 0.0],
                     [-st, 0.0, ct, 0.0, 0.0],
                     [0.0, 0.0, 0.0, 1.0, 0.0],
                     [0.0, 0.0, 0.0, 0.0, 1.0 / ct]])


def unwrap_reference(pose: np.ndarray, reference_poses: np.ndarray) -> np.ndarray:
    """Reference poses with θ_r, ψ_r moved by multiples of 2π to lie within π of ``pose``.

    After this, ``η − η_r`` has its angle entries in (−π, π] (wrapped angle errors).
    """
    out = np.array(reference_poses, dtype=float, copy=True)
    for i in _ANGLES:
        out[:, i] = pose[i] - wrap_angle(pose[i] - out[:, i])
    return out


@dataclass(frozen=True, eq=False)
class LmpcCondensing:
    """The step-independent matrices of the condensed LMPC cost (eq. 26) over horizon ``N``.

    Built by :meth:`from_config`; the names follow the condensing: speeds ``v = E v̄_{t−1} + CΔ``,
    pose weights ``W`` on ``η_1 … η_N`` (``Q_η`` then ``P_η``), speed weights ``W_v`` on the surge
    entries of ``v_0 … v_{N−1}`` (``Q_us``, plus ``P_us`` on the last) and increment weights ``R``.
    """

    horizon: int
    """``N``."""
    period: float
    """Control period ``T`` (s)."""
    surge_weight: float
    """``Q_us``."""
    terminal_surge_weight: float
    """``P_us``."""
    C: np.ndarray
    """(5N, 5N) block lower-triangular identities: ``v = E v̄_{t−1} + CΔ``."""
    E: np.ndarray
    """(5N, 5) stacked identities: ``v_0 = 1⊗v̄_{t−1} = E v̄_{t−1}``."""
    W: np.ndarray
    """(5N) pose weights of ``η_1 … η_N``."""
    Wv: np.ndarray
    """(5N) speed weights of ``v_0 … v_{N−1}``."""
    R: np.ndarray
    """(5N) increment weights ``R_v`` per stage."""
    H_const: np.ndarray
    """The constant part ``2(C' W_v C + diag R)`` of the Hessian."""
    CtWvE: np.ndarray
    """``C' W_v E``: the speed part of ``b`` per unit ``v̄_{t−1}``."""
    CtS: np.ndarray
    """The surge columns of ``C'``: ``C' v_r = CtS (Q_us u_sr + P_us e_N u_sr,N)``."""
    S: np.ndarray
    """(N, N) ``S[k, j] = k − j + 1`` (j ≤ k), the square of the lower-triangular ones."""
    k_col: np.ndarray
    """(N, 1) the stage numbers ``1 … N``."""

    @classmethod
    def from_config(cls, config: GuidanceConfig, period: float) -> LmpcCondensing:
        """The matrices for the weights and horizon of ``config`` and the period ``T``."""
        n = config.horizon
        nv = 5
        q_eta = np.asarray(config.Q_eta, float)
        p_eta = np.asarray(config.P_eta, float)
        r_v = np.asarray(config.R_v, float)
        # v = 1⊗v_prev + C Δ, C block lower triangular of identities
        C = np.kron(np.tril(np.ones((n, n))), np.eye(nv))
        # pose weights W for η_1 … η_N, speed weights on v_0 … v_{N−1}
        W = np.concatenate([np.tile(q_eta, n - 1), p_eta])
        wv = np.zeros((n, nv))
        wv[:, 0] = config.Q_us
        wv[-1, 0] += config.P_us
        Wv = wv.reshape(-1)
        R = np.tile(r_v, n)
        # constant part of the Hessian and the fast condensing of jacobian = "current_pose":
        # η_k = η_0 + T J Σ_{j<k} v_j and v = 1⊗v̄_{t−1} + CΔ give poses = c + T·(S ⊗ J)Δ with
        # S[k, j] = k − j + 1 (j ≤ k), the square of the lower-triangular ones
        H_const = 2.0 * ((C.T * Wv) @ C + np.diag(R))
        E = np.tile(np.eye(nv), (n, 1))  # v0 = 1⊗v̄_{t−1} = E v̄_{t−1}
        CtWvE = (C.T * Wv) @ E
        CtS = C.T[:, 0::nv].copy()  # the surge columns: C' vr = CtS (Q_us u_sr + P_us e_N u_sr,N)
        tri = np.tril(np.ones((n, n)))
        S = tri @ tri
        k_col = np.arange(1, n + 1, dtype=float)[:, None]
        return cls(horizon=n, period=float(period), surge_weight=config.Q_us, terminal_surge_weight=config.P_us,
                   C=C, E=E, W=W, Wv=Wv, R=R, H_const=H_const, CtWvE=CtWvE, CtS=CtS, S=S, k_col=k_col)


def linearised_model(poses: list[np.ndarray], speeds: list[np.ndarray], period: float,
                     ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """First-order model of eq. (24) along ``(η̂_k, v̂_k)``: ``(J_k, A_k, c_k)`` lists.

    ``η_{k+1} ≈ A_k η_k + T J(η̂_k) v_k + c_k`` with ``A_k = I + T D_k``, ``c_k = −T D_k η̂_k``,
    ``D_k = ∂(J(η) v̂_k)/∂η`` at ``(η̂_k, v̂_k)`` (only the θ, ψ columns are nonzero).
    """
    T = period
    jacs, a_list, c_list = [], [], []
    for eta, v in zip(poses, speeds):
        th, ps = eta[3], eta[4]
        ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
        u, vv, w, _, r = v
        D = np.zeros((5, 5))
        D[0, 3], D[0, 4] = -cp * st * u + cp * ct * w, -sp * ct * u - cp * vv - sp * st * w
        D[1, 3], D[1, 4] = -sp * st * u + sp * ct * w, cp * ct * u - sp * vv + cp * st * w
        D[2, 3] = -ct * u - st * w
        D[4, 3] = r * st / ct**2
        jacs.append(kinematics_matrix(eta))
        a_list.append(np.eye(5) + T * D)
        c_list.append(-T * D @ eta)
    return jacs, a_list, c_list


def condense_prediction(condensing: LmpcCondensing, pose: np.ndarray, v_prev: np.ndarray,
                        ref_poses: np.ndarray, ref_surge: np.ndarray, jacobians: list[np.ndarray],
                        affine: tuple[list[np.ndarray], list[np.ndarray]] | None = None,
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Condensed QP data ``(H, b, M, c)``: cost ``½Δ'HΔ + b'Δ``, poses ``η_{1..N} = c + MΔ``.

    ``jacobians`` are the ``J_k`` of the stages ``k = 0 … N−1``; ``affine = (A_k, c_k)`` for the
    model ``η_{k+1} = A_k η_k + T J_k v_k + c_k``; omitted: ``A_k = I, c_k = 0`` (eq. 24 with ``J``
    frozen).
    """
    n, T = condensing.horizon, condensing.period
    C = condensing.C
    v0 = np.tile(v_prev, n)
    if affine is None:
        # L maps stacked v_0..v_{N−1} to stacked η_1..η_N: block (k−1, j) = T J_j for j < k
        L = np.zeros((5 * n, 5 * n))
        for j in range(n):
            tj = T * jacobians[j]
            for k in range(j + 1, n + 1):
                L[5 * (k - 1):5 * k, 5 * j:5 * j + 5] = tj
        c = np.tile(pose, n) + L @ v0
        M = L @ C
    else:
        a_list, c_list = affine
        c = np.empty(5 * n)
        M = np.zeros((5 * n, 5 * n))
        a = np.asarray(pose, float)
        G = np.zeros((5, 5 * n))
        for k in range(n):
            B = T * jacobians[k]
            a = a_list[k] @ a + B @ v_prev + c_list[k]
            G = a_list[k] @ G
            G[:, :5 * (k + 1)] += np.tile(B, (1, k + 1))
            c[5 * k:5 * k + 5] = a
            M[5 * k:5 * k + 5] = G
    ref = unwrap_reference(pose, ref_poses)[1:].reshape(-1)
    vr = np.zeros((n, 5))
    vr[:, 0] = condensing.surge_weight * ref_surge[:n]
    vr[-1, 0] += condensing.terminal_surge_weight * ref_surge[n]
    # Σ w_v (v − r)²: linear coefficient of v is 2(W_v v0 − vr)
    MW = M.T * condensing.W
    H = 2.0 * (MW @ M + (C.T * condensing.Wv) @ C + np.diag(condensing.R))
    b = 2.0 * (MW @ (c - ref) + C.T @ (condensing.Wv * v0 - vr.reshape(-1)))
    return H, b, M, c


def condense_current_pose(condensing: LmpcCondensing, pose: np.ndarray, v_prev: np.ndarray,
                          ref_poses: np.ndarray, ref_surge: np.ndarray, jacobian: np.ndarray,
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`condense_prediction` for one frozen ``J`` (``jacobian = "current_pose"``) without loops
    (the same numbers)."""
    n, T = condensing.horizon, condensing.period
    M = (T * condensing.S[:, None, :, None] * jacobian[None, :, None, :]).reshape(5 * n, 5 * n)
    c = (pose[None, :] + (T * condensing.k_col) * (jacobian @ v_prev)[None, :]).reshape(-1)
    ref = ref_poses[1:].copy()
    # unwrap next to the current pose: η − η_r wrapped to (−π, π]
    ref[:, 3:5] = pose[3:5] - (np.mod(pose[3:5] - ref[:, 3:5] + np.pi, 2.0 * np.pi) - np.pi)
    w_r = condensing.surge_weight * ref_surge[:n]
    w_r[-1] += condensing.terminal_surge_weight * ref_surge[n]
    MW = M.T * condensing.W
    H = 2.0 * (MW @ M)
    H += condensing.H_const
    b = MW @ (c - ref.reshape(-1))
    b += condensing.CtWvE @ v_prev
    b -= condensing.CtS @ w_r
    b *= 2.0
    return H, b, M, c
