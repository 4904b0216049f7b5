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
(:mod:`.lmpc_prediction`) and the speed-constraint offsets are recomputed with a few small numpy
products each step; the ``MathematicalProgram`` is built once and solved through the shared
:class:`~auv_drake.control.solvers.SolverChain` (:mod:`.lmpc_program`: active set, then
``config.solver``, then the other of Clarabel and OSQP), which writes the step's cost and bounds
into it in place (``UpdateCoefficients``/``set_bounds``) only when a Drake solver runs.

Memory (explicit, for a Drake discrete state): :meth:`LmpcGuidance.get_memory` returns the flat
vector ``[v_prev (5), plan (5(N+1)), speeds (5N), nominal_pose (5), active set (10N: ±1/0 per speed
row and increment bound, the warm start of :mod:`auv_drake.control.active_set`), initialised (1)]`` where
``plan`` is the last predicted pose sequence ``η̄_0 … η̄_N``, ``speeds`` the last
``v̄_0 … v̄_{N−1}``, and ``nominal_pose`` the open-loop nominal pose of the
``pose_feedback = "nominal"`` option. The object is otherwise stateless and deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from auv_drake.control.config import GuidanceConfig
from auv_drake.control.guidance.lmpc_prediction import (
    LmpcCondensing,
    condense_current_pose,
    condense_prediction,
    kinematics_from_angles,
    linearised_model,
)
from auv_drake.control.guidance.lmpc_program import LmpcProgram
from auv_drake.control.memory import MemoryLayout
from auv_drake.control.solvers import SolverChainOwner
from auv_drake.control.statistics import Statistics
from auv_drake.model.dynamics import kinematics_matrix

__all__ = ["LmpcGuidance", "LmpcResult", "ReferenceFunction"]

ReferenceFunction = Callable[[float], tuple[np.ndarray, np.ndarray]]
"""``t ↦ (η_r(t) (5), v_r(t) (5))``; only the surge entry ``v_r[0] = u_sr`` is used."""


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
    jacobians
        The stage Jacobians ``J_k`` of the prediction model as a function of the pose (N matrices),
        in place of those of ``config.jacobian`` (:meth:`stage_jacobians`): e.g. a deliberately
        wrong model, to check what the solution tolerance detects. ``None``: ``config.jacobian``'s.
    """

    def __init__(
        self,
        config: GuidanceConfig,
        period: float,
        reference: ReferenceFunction | None = None,
        initial_speed: np.ndarray | None = None,
        stats: Statistics | None = None,
        jacobians: Callable[[np.ndarray], list[np.ndarray]] | None = None,
    ) -> None:
        self.config = config
        self._jacobian_model = jacobians
        self.period = float(period)
        self.reference = reference
        n = config.horizon
        self.horizon = n
        nv = 5
        self._n_dec = nv * n
        self._v_min = np.asarray(config.speed_min, float)
        self._v_max = np.asarray(config.speed_max, float)
        self.condensing = LmpcCondensing.from_config(config, self.period)
        """The step-independent matrices of the condensed cost (eq. 26)."""
        self.program = LmpcProgram(config, self.condensing.C, stats)
        """Constraints (27)–(28), the Drake program and its solver chain."""
        self.prog = self.program.prog
        self.chain = self.program.chain
        """The QP's solvers (active set → ``config.solver`` → the other), counters and solve times."""
        self._warm = self.chain.warm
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

    def _shifted_plan(self, pose: np.ndarray) -> np.ndarray:
        """The previous plan ``η̂_0 … η̂_N`` (made at t − T) translated so that ``η̂_1`` is ``pose``."""
        return self._plan + (pose - self._plan[1])

    def stage_jacobians(self, pose: np.ndarray) -> list[np.ndarray]:
        """The stage Jacobians ``J_k`` of the prediction (eq. 24): ``J(η)`` at the pose for
        ``config.jacobian = "current_pose"`` (and at the first step), else along the shifted previous
        plan; those of the ``jacobians`` model when one was given."""
        if self._jacobian_model is not None:
            return self._jacobian_model(pose)
        if self.config.jacobian == "current_pose" or not self._initialised:
            jac = kinematics_matrix(pose)
            return [jac] * self.horizon
        # previous plan η̂_0 … η̂_N (made at t − T): stage k (time t + kT) uses η̂_{k+1}, translated
        # so that the shifted plan starts at the current pose; stage 0 uses the pose itself.
        plan = self._shifted_plan(pose)
        return [kinematics_matrix(pose)] + [kinematics_matrix(plan[k + 1]) for k in range(1, self.horizon)]

    def linearisation(self, pose: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """Full first-order model along the shifted previous plan (``jacobian = "linearised"``).

        ``η_{k+1} ≈ A_k η_k + T J(η̂_k) v_k + c_k`` with ``A_k = I + T D_k``, ``c_k = −T D_k η̂_k``,
        ``D_k = ∂(J(η) v̂_k)/∂η`` at ``(η̂_k, v̂_k)`` (only the θ, ψ columns are nonzero;
        :func:`~.lmpc_prediction.linearised_model`). Returns ``(J_k, A_k, c_k)`` lists. Unlike the
        frozen-``J`` forms it lets the QP turn to remove a lateral error within the horizon.
        """
        n = self.horizon
        if self._initialised:
            plan = self._shifted_plan(pose)
            poses = [pose] + [plan[k + 1] for k in range(1, n)]
            speeds = [self._speeds[min(k + 1, n - 1)] for k in range(n)]
        else:
            poses, speeds = [pose] * n, [self._v_prev] * n
        return linearised_model(poses, speeds, self.period)

    def condensed(self, pose: np.ndarray, v_prev: np.ndarray, ref_poses: np.ndarray,
                  ref_surge: np.ndarray, jacobians: list[np.ndarray],
                  affine: tuple[list[np.ndarray], list[np.ndarray]] | None = None,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Condensed QP data ``(H, b, M, c)``: cost ``½Δ'HΔ + b'Δ``, poses ``η_{1..N} = c + MΔ``.

        ``affine = (A_k, c_k)`` for the model ``η_{k+1} = A_k η_k + T J_k v_k + c_k``; omitted:
        ``A_k = I, c_k = 0`` (eq. 24 with ``J`` frozen). See
        :func:`~.lmpc_prediction.condense_prediction`.
        """
        return condense_prediction(self.condensing, pose, v_prev, ref_poses, ref_surge, jacobians, affine)

    def _condense(self, pose: np.ndarray, v_prev: np.ndarray, ref_poses: np.ndarray,
                  ref_surge: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`condensed` with the Jacobians of ``config.jacobian`` (for ``"current_pose"`` the
        loop-free :func:`~.lmpc_prediction.condense_current_pose`, the same numbers)."""
        if self.config.jacobian == "current_pose":
            jac = (self.stage_jacobians(pose)[0] if self._jacobian_model is not None
                   else kinematics_from_angles(float(pose[3]), float(pose[4])))  # J(η), loop-free
            return condense_current_pose(self.condensing, pose, v_prev, ref_poses, ref_surge, jac)
        if self.config.jacobian == "linearised":
            jacobians, a_list, c_list = self.linearisation(pose)
            affine = (a_list, c_list)
        else:
            jacobians, affine = self.stage_jacobians(pose), None
        return self.condensed(pose, v_prev, ref_poses, ref_surge, jacobians, affine)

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
        H, b, M, c = self._condense(pose, v_prev, reference_poses, reference_surge)
        self.program.set_speed_bounds(self.condensing.E @ v_prev)
        t1 = stats.record("guidance.update", t0)
        dv, name = self.program.solve(H, b)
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
