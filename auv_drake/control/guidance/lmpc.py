"""Kinematic LMPC guidance (paper eqs. 24–30) as a QP built once.

Prediction model (eq. 24, with ``J`` frozen so the problem is a QP)::

    η̄_{k+1} = η̄_k + T J_k v̄_k,    v̄_k = v̄_{t−1} + Σ_{j≤k} Δv̄_j,    k = 0 … N−1

with ``J_k = J(η_t)`` (``jacobian = "current_pose"``) or ``J_k = J(η̂_k)`` along the previous
predicted pose sequence shifted by one step (``"previous_plan"``), or — ``"linearised"`` — the
full first-order expansion of eq. (24) in ``(η, v)`` along the shifted previous plan (an LTV
model whose heading columns let the QP correct a lateral error by turning; see
:meth:`LmpcGuidance.linearisation`). ``v̄_{t−1}`` is the speed the
LMPC commanded at the previous step (the paper's ``v̄_t``, eq. 29). Cost (eq. 26)::

    Σ_{k=1}^{N−1} ‖η̄_k − η_r,k‖²_{Q_η} + ‖η̄_N − η_r,N‖²_{P_η}
      + Σ_{k=0}^{N−1} (Q_us (ū_k − u_sr,k)² + ‖Δv̄_k‖²_{R_v}) + P_us (ū_{N−1} − u_sr,N)²

(the ``k = 0`` pose term is constant and dropped; ``ū_k`` is the surge entry of ``v̄_k``, and
``v̄_N ≡ v̄_{N−1}`` because no increment is applied after the horizon). Constraints (27)–(28):
``|Δv̄_k| ≤ Δv̄_max`` and ``v_min ≤ v̄_k ≤ v_max``. Angle errors are wrapped to (−π, π] by
unwrapping the reference angles next to the current pose before they enter the QP. Output
(eq. 30): ``v_d = v̄_{t−1} + Δv̄*_0``.

The decision vector is ``Δ = (Δv̄_0, …, Δv̄_{N−1})`` (5N). The condensed cost ``½ Δ'HΔ + b'Δ``
and the speed-constraint offsets are recomputed with a few small numpy products each step; the
``MathematicalProgram`` is built once and solved through the shared
:class:`~auv_drake.control.solvers.SolverChain` (active set, then ``config.solver``, then the
other of Clarabel and OSQP), which writes the step's cost and bounds into it in place
(``UpdateCoefficients``/``set_bounds``) only when a Drake solver runs.

Memory (explicit, for a Drake discrete state): :meth:`LmpcGuidance.get_memory` returns the flat
vector ``[v_prev (5), plan (5(N+1)), speeds (5N), nominal_pose (5), active set (10N: ±1/0 per speed
row and increment bound, the warm start of :mod:`auv_drake.control.active_set`), initialised (1)]`` where
``plan`` is the last predicted pose sequence ``η̄_0 … η̄_N``, ``speeds`` the last
``v̄_0 … v̄_{N−1}``, and ``nominal_pose`` the open-loop nominal pose of the
``pose_feedback = "nominal"`` option. The object is otherwise stateless and deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import MathematicalProgram

from auv_drake.control.config import GuidanceConfig
from auv_drake.control.memory import MemoryLayout
from auv_drake.control.solvers import SolverChain, SolverChainOwner, solver_order
from auv_drake.control.statistics import Statistics
from auv_drake.model.dynamics import kinematics_matrix, wrap_angle

__all__ = ["LmpcGuidance", "LmpcResult", "ReferenceFunction", "unwrap_reference"]

ReferenceFunction = Callable[[float], tuple[np.ndarray, np.ndarray]]
"""``t ↦ (η_r(t) (5), v_r(t) (5))``; only the surge entry ``v_r[0] = u_sr`` is used."""

_ANGLES = (3, 4)


@dataclass
class LmpcResult:
    """One LMPC step: the command and what the QP predicted.

    ``setup_time_s`` (the condensing) and ``solve_time_s`` (the solver chain) are measured only when
    the guidance's :class:`~auv_drake.control.statistics.Statistics` times (``stats.timing``);
    zero otherwise.
    """

    v_d: np.ndarray
    increments: np.ndarray
    predicted_poses: np.ndarray
    predicted_speeds: np.ndarray
    success: bool
    solver: str
    solve_time_s: float
    setup_time_s: float


def _kinematics(theta: float, psi: float) -> np.ndarray:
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


class LmpcGuidance(SolverChainOwner):
    """The LMPC of paper eqs. 24–30; one QP built at construction.

    Parameters
    ----------
    config
        Weights, bounds, Jacobian and pose-feedback options (:class:`GuidanceConfig`).
    period
        Control period ``T`` (s).
    reference
        Optional default reference: a callable ``t ↦ (η_r, v_r)``; :meth:`step` may instead be
        given arrays.
    initial_speed
        ``v̄_{−1}``, the speed assumed commanded before the first step (default: zero; the
        systems engineer should pass the initial body velocity ``ν_0``).
    stats
        Where the step's update (``"guidance.update"``) and solve (``"guidance.solve"``) times go
        when it times (:attr:`Statistics.timing <auv_drake.control.statistics.Statistics.timing>`);
        ``None``: a private, untimed object. Settable (:attr:`stats`).
    """

    def __init__(
        self,
        config: GuidanceConfig,
        period: float,
        reference: ReferenceFunction | None = None,
        initial_speed: np.ndarray | None = None,
        stats: Statistics | None = None,
    ) -> None:
        self.config = config
        self.period = float(period)
        self.reference = reference
        n = config.horizon
        self.horizon = n
        nv = 5
        self._n_dec = nv * n
        self._q_eta = np.asarray(config.Q_eta, float)
        self._p_eta = np.asarray(config.P_eta, float)
        self._r_v = np.asarray(config.R_v, float)
        self._dv_max = np.asarray(config.increment_max, float)
        self._v_min = np.asarray(config.speed_min, float)
        self._v_max = np.asarray(config.speed_max, float)
        # v = 1⊗v_prev + C Δ, C block lower triangular of identities
        self._C = np.kron(np.tril(np.ones((n, n))), np.eye(nv))
        # pose weights W for η_1 … η_N, speed weights on v_0 … v_{N−1}
        self._W = np.concatenate([np.tile(self._q_eta, n - 1), self._p_eta])
        wv = np.zeros((n, nv))
        wv[:, 0] = config.Q_us
        wv[-1, 0] += config.P_us
        self._Wv = wv.reshape(-1)
        self._R = np.tile(self._r_v, n)
        # constant part of the Hessian and the fast condensing of jacobian = "current_pose":
        # η_k = η_0 + T J Σ_{j<k} v_j and v = 1⊗v̄_{t−1} + CΔ give poses = c + T·(S ⊗ J)Δ with
        # S[k, j] = k − j + 1 (j ≤ k), the square of the lower-triangular ones
        self._H_const = 2.0 * ((self._C.T * self._Wv) @ self._C + np.diag(self._R))
        self._E = np.tile(np.eye(nv), (n, 1))  # v0 = 1⊗v̄_{t−1} = E v̄_{t−1}
        self._CtWvE = (self._C.T * self._Wv) @ self._E
        self._CtS = self._C.T[:, 0::nv].copy()  # the surge columns: C' vr = CtS (Q_us u_sr + P_us e_N u_sr,N)
        tri = np.tril(np.ones((n, n)))
        self._S = tri @ tri
        self._k_col = np.arange(1, n + 1, dtype=float)[:, None]
        self._rows_all = np.vstack([self._C, np.eye(self._n_dec)])
        self._lo_all = np.empty(2 * self._n_dec)
        self._hi_all = np.empty(2 * self._n_dec)
        lim_all = np.tile(self._dv_max, n)
        self._lo_all[self._n_dec:] = -lim_all
        self._hi_all[self._n_dec:] = lim_all
        self._v_lo_all = np.tile(self._v_min, n)
        self._v_hi_all = np.tile(self._v_max, n)
        self._scale_all = np.concatenate([np.maximum(np.maximum(np.abs(self._v_lo_all), np.abs(self._v_hi_all)), 1e-3),
                                          lim_all])
        # --- program, built once
        prog = MathematicalProgram()
        self._x = prog.NewContinuousVariables(self._n_dec, "dv")
        self._cost = prog.AddQuadraticCost(np.eye(self._n_dec), np.zeros(self._n_dec), self._x,
                                           is_convex=True)
        lim = np.tile(self._dv_max, n)
        self._box = prog.AddBoundingBoxConstraint(-lim, lim, self._x)
        self._speed = prog.AddLinearConstraint(self._C, np.full(self._n_dec, -1.0),
                                               np.full(self._n_dec, 1.0), self._x)
        self.prog = prog
        self._cost_eval = self._cost.evaluator()
        self.chain = SolverChain(prog, self._cost, self._x, 2 * self._n_dec, solver_order(config.solver),
                                 osqp_options={"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 4000, "polishing": 1,
                                               "verbose": 0},
                                 active_set=config.active_set, name="guidance", stats=stats)
        """The QP's solvers (active set → ``config.solver`` → the other), counters and solve times."""
        self._warm = self.chain.warm
        self._H: np.ndarray | None = None
        self._b: np.ndarray | None = None
        self.memory_layout = MemoryLayout([("v_prev", nv), ("plan", (n + 1, 5)), ("speeds", (n, nv)),
                                           ("nominal_pose", 5), ("active_set", 2 * self._n_dec), ("initialised", ())])
        """The fields of :meth:`get_memory`."""
        self._v_prev = np.zeros(nv) if initial_speed is None else np.asarray(initial_speed, float).copy()
        self._plan = np.zeros((n + 1, 5))
        self._speeds = np.zeros((n, 5))
        self._nominal_pose = np.zeros(5)
        self._initialised = False
        self.last_result: LmpcResult | None = None

    # ------------------------------------------------------------------ memory
    @property
    def memory_size(self) -> int:
        return self.memory_layout.size

    def get_memory(self) -> np.ndarray:
        """Flat memory ``[v_prev (5), plan (5(N+1)), speeds (5N), nominal_pose (5), active set (10N),
        initialised (1)]`` (:attr:`memory_layout`); the active set (±1/0 per speed row and increment
        bound) is the warm start of the next QP (:mod:`auv_drake.control.active_set`)."""
        active = self._warm.get_memory() if self._warm is not None else np.zeros(2 * self._n_dec)
        return self.memory_layout.pack(v_prev=self._v_prev, plan=self._plan, speeds=self._speeds,
                                       nominal_pose=self._nominal_pose, active_set=active,
                                       initialised=1.0 if self._initialised else 0.0)

    def set_memory(self, memory: np.ndarray) -> None:
        """Restore the memory written by :meth:`get_memory`."""
        f = self.memory_layout.unpack(memory)
        self._v_prev, self._plan, self._speeds, self._nominal_pose = (f["v_prev"], f["plan"], f["speeds"],
                                                                      f["nominal_pose"])
        if self._warm is not None:
            self._warm.set_memory(f["active_set"])
        self._initialised = f["initialised"] > 0.5

    def reset(self, pose: np.ndarray, speed: np.ndarray) -> None:
        """Start from ``pose`` with ``v̄_{−1} = speed`` (the nominal pose too)."""
        self._v_prev = np.asarray(speed, float).copy()
        self._nominal_pose = np.asarray(pose, float).copy()
        self._plan = np.tile(self._nominal_pose, (self.horizon + 1, 1))
        self._speeds = np.tile(self._v_prev, (self.horizon, 1))
        self._initialised = True

    # ------------------------------------------------------------------ helpers
    def reference_arrays(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``η_r`` (N+1, 5) and ``u_sr`` (N+1) at ``t + kT`` from the callable reference."""
        if self.reference is None:
            raise ValueError("LmpcGuidance: no reference callable; pass reference arrays to step()")
        poses = np.empty((self.horizon + 1, 5))
        surge = np.empty(self.horizon + 1)
        for k in range(self.horizon + 1):
            eta_r, v_r = self.reference(t + k * self.period)
            poses[k] = eta_r
            surge[k] = v_r[0]
        return poses, surge

    def _jacobians(self, pose: np.ndarray) -> list[np.ndarray]:
        if self.config.jacobian == "current_pose" or not self._initialised:
            jac = kinematics_matrix(pose)
            return [jac] * self.horizon
        # previous plan η̂_0 … η̂_N (made at t − T): stage k (time t + kT) uses η̂_{k+1}, translated
        # so that the shifted plan starts at the current pose; stage 0 uses the pose itself.
        plan = self._plan + (pose - self._plan[1])
        return [kinematics_matrix(pose)] + [kinematics_matrix(plan[k + 1]) for k in range(1, self.horizon)]

    def linearisation(self, pose: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """Full first-order model along the shifted previous plan (``jacobian = "linearised"``).

        ``η_{k+1} ≈ A_k η_k + T J(η̂_k) v_k + c_k`` with ``A_k = I + T D_k``, ``c_k = −T D_k η̂_k``,
        ``D_k = ∂(J(η) v̂_k)/∂η`` at ``(η̂_k, v̂_k)`` (only the θ, ψ columns are nonzero). Returns
        ``(J_k, A_k, c_k)`` lists. Unlike the frozen-``J`` forms it lets the QP turn to remove a
        lateral error within the horizon.
        """
        n, T = self.horizon, self.period
        if self._initialised:
            plan = self._plan + (pose - self._plan[1])
            poses = [pose] + [plan[k + 1] for k in range(1, n)]
            speeds = [self._speeds[min(k + 1, n - 1)] for k in range(n)]
        else:
            poses, speeds = [pose] * n, [self._v_prev] * n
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

    def condensed(self, pose: np.ndarray, v_prev: np.ndarray, ref_poses: np.ndarray,
                  ref_surge: np.ndarray, jacobians: list[np.ndarray],
                  affine: tuple[list[np.ndarray], list[np.ndarray]] | None = None,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Condensed QP data ``(H, b, M, c)``: cost ``½Δ'HΔ + b'Δ``, poses ``η_{1..N} = c + MΔ``.

        ``affine = (A_k, c_k)`` for the model ``η_{k+1} = A_k η_k + T J_k v_k + c_k``; omitted:
        ``A_k = I, c_k = 0`` (eq. 24 with ``J`` frozen).
        """
        n, T = self.horizon, self.period
        v0 = np.tile(v_prev, n)
        if affine is None:
            # L maps stacked v_0..v_{N−1} to stacked η_1..η_N: block (k−1, j) = T J_j for j < k
            L = np.zeros((5 * n, 5 * n))
            for j in range(n):
                tj = T * jacobians[j]
                for k in range(j + 1, n + 1):
                    L[5 * (k - 1):5 * k, 5 * j:5 * j + 5] = tj
            c = np.tile(pose, n) + L @ v0
            M = L @ self._C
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
        vr[:, 0] = self.config.Q_us * ref_surge[:n]
        vr[-1, 0] += self.config.P_us * ref_surge[n]
        # Σ w_v (v − r)²: linear coefficient of v is 2(W_v v0 − vr)
        MW = M.T * self._W
        H = 2.0 * (MW @ M + (self._C.T * self._Wv) @ self._C + np.diag(self._R))
        b = 2.0 * (MW @ (c - ref) + self._C.T @ (self._Wv * v0 - vr.reshape(-1)))
        return H, b, M, c

    def _condensed_current_pose(self, pose: np.ndarray, v_prev: np.ndarray, ref_poses: np.ndarray,
                                ref_surge: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`condensed` for ``jacobian = "current_pose"`` without loops (the same numbers)."""
        n, T = self.horizon, self.period
        if "_jacobians" in self.__dict__:  # replaced on the instance (tests): honour it
            jac = self._jacobians(pose)[0]
        else:
            jac = _kinematics(float(pose[3]), float(pose[4]))
        M = (T * self._S[:, None, :, None] * jac[None, :, None, :]).reshape(5 * n, 5 * n)
        c = (pose[None, :] + (T * self._k_col) * (jac @ v_prev)[None, :]).reshape(-1)
        ref = ref_poses[1:].copy()
        # unwrap next to the current pose: η − η_r wrapped to (−π, π]
        ref[:, 3:5] = pose[3:5] - (np.mod(pose[3:5] - ref[:, 3:5] + np.pi, 2.0 * np.pi) - np.pi)
        w_r = self.config.Q_us * ref_surge[:n]
        w_r[-1] += self.config.P_us * ref_surge[n]
        MW = M.T * self._W
        H = 2.0 * (MW @ M)
        H += self._H_const
        b = MW @ (c - ref.reshape(-1))
        b += self._CtWvE @ v_prev
        b -= self._CtS @ w_r
        b *= 2.0
        return H, b, M, c

    # ------------------------------------------------------------------ step
    def step(
        self,
        t: float,
        pose: np.ndarray,
        reference_poses: np.ndarray | None = None,
        reference_surge: np.ndarray | None = None,
        previous_speed: np.ndarray | None = None,
    ) -> np.ndarray:
        """One LMPC step (paper Algorithm 2, line 2); returns ``v_d`` (5) and updates the memory.

        Parameters
        ----------
        t
            Time of the step (s); used only with the callable reference.
        pose
            Measured pose ``η_k`` (5). With ``pose_feedback = "nominal"`` it is used only at the
            first step; afterwards the open-loop nominal pose ``η̄_{k} = η̄_{k−1} + T J v_d`` is.
        reference_poses, reference_surge
            ``η_r`` at ``t, t+T, …, t+NT`` (N+1, 5) and ``u_sr`` (N+1); taken from the callable
            reference when omitted.
        previous_speed
            Overrides ``v̄_{t−1}`` (the stored previous command) for this step — e.g. the measured
            body velocity ``ν_k`` for the ``mpc`` baseline, which runs "from the measured
            state" (clipped into the speed box V). Omitted: the nominal speed (the last command),
            the tube variants.
        """
        stats = self.chain.stats
        t0 = stats.clock()
        pose = np.asarray(pose, float)
        if not self._initialised:
            self._nominal_pose = pose.copy()
            self._plan = np.tile(pose, (self.horizon + 1, 1))
        if self.config.pose_feedback == "nominal" and self._initialised:
            pose = self._nominal_pose
        if reference_poses is None:
            reference_poses, reference_surge = self.reference_arrays(t)
        reference_poses = np.asarray(reference_poses, float)
        reference_surge = np.asarray(reference_surge, float)
        if previous_speed is not None:  # clipped into V so that (27)–(28) stay feasible
            self._v_prev = np.clip(np.asarray(previous_speed, float), self._v_min, self._v_max)
        v_prev = self._v_prev
        if self.config.jacobian == "current_pose":
            H, b, M, c = self._condensed_current_pose(pose, v_prev, reference_poses, reference_surge)
        else:
            if self.config.jacobian == "linearised":
                jacobians, a_list, c_list = self.linearisation(pose)
                affine = (a_list, c_list)
            else:
                jacobians, affine = self._jacobians(pose), None
            H, b, M, c = self.condensed(pose, v_prev, reference_poses, reference_surge, jacobians, affine)
        v0 = self._E @ v_prev
        nd = self._n_dec
        lo, hi = self._lo_all, self._hi_all
        np.subtract(self._v_lo_all, v0, out=lo[:nd])
        np.subtract(self._v_hi_all, v0, out=hi[:nd])
        t1 = stats.record("guidance.update", t0)
        self._H, self._b = H, b
        dv, name, _ = self.chain.solve(H, b, self._rows_all, lo, hi, self._scale_all, self._write_program)
        t2 = stats.clock()
        if dv is not None:
            success = True
        else:  # hold the previous command (the shifted plan's first speed is v_prev)
            dv = np.zeros(self._n_dec)
            success = False
        increments = dv.reshape(self.horizon, 5)
        speeds = increments.cumsum(axis=0)
        speeds += self._v_prev
        poses = np.empty((self.horizon + 1, 5))
        poses[0] = pose
        poses[1:] = (c + M @ dv).reshape(self.horizon, 5)
        v_d = speeds[0].copy()
        # memory update
        self._plan = poses
        self._speeds = speeds.copy()
        if self.config.pose_feedback == "nominal":
            self._nominal_pose = poses[1].copy()
        self._v_prev = v_d.copy()
        self._initialised = True
        self.last_result = LmpcResult(v_d=v_d, increments=increments, predicted_poses=poses,
                                      predicted_speeds=speeds, success=success, solver=name,
                                      solve_time_s=t2 - t1, setup_time_s=t1 - t0)
        return v_d

    def _write_program(self) -> None:
        """The step's cost and speed bounds into the Drake program (only when a Drake solver runs)."""
        nd = self._n_dec
        self._cost_eval.UpdateCoefficients(self._H, self._b)
        self._speed.evaluator().set_bounds(self._lo_all[:nd], self._hi_all[:nd])
