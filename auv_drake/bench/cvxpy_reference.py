"""The online OCPs written a second time, in cvxpy with parameters (``docs/performance.md``): the benchmark's reference.

Same problems as :class:`~auv_drake.control.guidance.lmpc.LmpcGuidance` (``jacobian = "current_pose"``) and
:class:`~auv_drake.control.tube.channel_ocp.ChannelOcp` (nominal, rigid and flexible modes, soft terminal
polytope with the linear exact penalty, stage-0 rows on the actual input), formulated the way a
cvxpy user would: *not* condensed — the predicted states are variables tied by the dynamics — with
every step-dependent number a ``cvxpy.Parameter`` so that the problem is DPP and compiled once.
The step data (the linearised ZOH model, the mode's bounds, the steady state) come from the
public model functions of the channel object (:meth:`ChannelOcp.linearise`,
:meth:`ChannelOcp.bounds`, :meth:`ChannelOcp.steady_state`); condensing, cost assembly, the
stage-0 rows and the solver are this module's own. ``tests/test_cvxpy_reference.py`` checks that
both give the same first inputs (1e-4) on a recorded closed-loop sequence.

Each reference object is driven with the *same call* as its fast counterpart, from the same memory
(``set_memory``), so the benchmark times both on identical problems.
"""

from __future__ import annotations

import time

import cvxpy as cp
import numpy as np

from auv_drake.control.guidance.lmpc import LmpcGuidance
from auv_drake.control.guidance.lmpc_prediction import unwrap_reference
from auv_drake.control.tube.channel_ocp import ChannelOcp

__all__ = ["CvxpyChannelOcp", "CvxpyLmpc"]


class CvxpyChannelOcp:
    """cvxpy twin of a :class:`ChannelOcp` (same problem; uses the OCP's model functions for data).

    Parameters
    ----------
    ocp
        The fast OCP whose problem is reproduced (its memory is the plan the model is linearised
        along; :meth:`solve` reads and updates it exactly as ``ocp.solve`` would).
    solver
        cvxpy solver name (``"CLARABEL"`` default, or ``"OSQP"``).
    """

    def __init__(self, ocp: ChannelOcp, solver: str = "CLARABEL") -> None:
        self.ocp = ocp
        self.solver = solver
        N, n = ocp.horizon, ocp.n
        self.du = cp.Variable(N, name="du")
        self.sigma = cp.Variable(name="sigma")
        self.x = cp.Variable((N + 1, n), name="x")
        self.A = [cp.Parameter((n, n), name=f"A{k}") for k in range(N)]
        self.B = [cp.Parameter(n, name=f"B{k}") for k in range(N)]
        self.d = [cp.Parameter(n, name=f"d{k}") for k in range(N)]  # B_k ū_{−1} + c_k
        self.x0 = cp.Parameter(n, name="x0")
        self.x_d = cp.Parameter(n, name="x_d")
        self.x_s = cp.Parameter(n, name="x_s")
        self.x_lo = cp.Parameter((N, n), name="x_lo")
        self.x_hi = cp.Parameter((N, n), name="x_hi")
        self.cu_lo = cp.Parameter(N, name="cu_lo")  # bounds on Σ_{j≤k} Δ_j = ū_k − ū_{−1}
        self.cu_hi = cp.Parameter(N, name="cu_hi")
        self.d_lo = cp.Parameter(N, name="d_lo")
        self.d_hi = cp.Parameter(N, name="d_hi")
        cum = cp.cumsum(self.du)
        cons = [self.x[0] == self.x0]
        for k in range(N):
            cons.append(self.x[k + 1] == self.A[k] @ self.x[k] + self.B[k] * cum[k] + self.d[k])
        cons += [self.x[1:] >= self.x_lo, self.x[1:] <= self.x_hi, cum >= self.cu_lo, cum <= self.cu_hi,
                 self.du >= self.d_lo, self.du <= self.d_hi, self.sigma >= 0.0,
                 ocp.layout.F @ (self.x[N] - self.x_s) <= ocp.layout.f + self.sigma]
        sq = np.sqrt(np.asarray(ocp.cost.Q, float))
        stage = sum(cp.sum_squares(cp.multiply(sq, self.x[k] - self.x_d)) for k in range(1, N))
        w, v = np.linalg.eigh(0.5 * (ocp.cost.P + ocp.cost.P.T))
        L_t = np.sqrt(np.maximum(w, 0.0))[:, None] * v.T  # ‖L'(x_N − x_s)‖² = (x_N − x_s)'P(x_N − x_s)
        cost = (stage + cp.sum_squares(L_t @ (self.x[N] - self.x_s)) + ocp.cost.R * cp.sum_squares(self.du)
                + ocp.config.terminal_penalty * self.sigma + 0.5e-8 * cp.square(self.sigma))
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        assert self.problem.is_dpp()
        self.solve_times: list[float] = []

    def solve(self, x0, u_prev, x_d, speeds, known=None, mode="startup", s0=0.0, shift=True, feedback=0.0,
              applied_prev=None):
        """Same signature and memory effect as :meth:`ChannelOcp.solve`; returns ``(u0, success)``."""
        ocp = self.ocp
        N, n = ocp.horizon, ocp.n
        x0 = np.asarray(x0, float).reshape(n)
        x_d = np.asarray(x_d, float).reshape(n)
        speeds = np.broadcast_to(np.asarray(speeds, float), (N,)).astype(float)
        known = np.zeros(n) if known is None else np.asarray(known, float).reshape(n)
        if not ocp.plan_valid:
            ocp.reset(x0, u_prev)
        plan_x, plan_u = ocp.plan
        if shift:
            x_hat = np.vstack([x0, plan_x[2:], plan_x[-1:]])[:N]
            u_hat = np.concatenate([plan_u[1:], plan_u[-1:]])
        else:
            x_hat = np.vstack([x0, plan_x[1:N]])
            u_hat = plan_u.copy()
        model = ocp.linearise(x_hat, u_hat, speeds, known)
        x_lo, x_hi, u_max, du_max, _ = ocp.bounds(mode, s0, x0)
        x_s = ocp.steady_state(x_d, model, float(u_max[-1]))
        u_lo, u_hi, d_lo, d_hi = -u_max, u_max.copy(), -du_max, du_max.copy()
        if applied_prev is not None:
            u_abs, du_abs = ocp.base_bounds[2], ocp.base_bounds[3]
            u_lo[0] = max(-u_abs - feedback, -float(u_max[0]))  # actual input, and the nominal's own bound
            u_hi[0] = min(u_abs - feedback, float(u_max[0]))
            d_lo[0] = applied_prev - du_abs - feedback - u_prev
            d_hi[0] = applied_prev + du_abs - feedback - u_prev
        for k in range(N):
            self.A[k].value = model.A[k]
            self.B[k].value = model.B[k]
            self.d[k].value = model.B[k] * u_prev + model.c[k]
        self.x0.value, self.x_d.value, self.x_s.value = x0, x_d, x_s
        self.x_lo.value, self.x_hi.value = np.asarray(x_lo[1:]), np.asarray(x_hi[1:])
        self.cu_lo.value, self.cu_hi.value = u_lo - u_prev, u_hi - u_prev
        self.d_lo.value, self.d_hi.value = d_lo, d_hi
        t0 = time.perf_counter()
        ok = True
        if np.any(x_lo > x_hi) or np.any(u_lo > u_hi) or np.any(d_lo > d_hi):
            ok = False
        else:
            try:
                self.problem.solve(solver=self.solver, warm_start=False)
            except cp.error.SolverError:
                ok = False
            ok = ok and self.problem.status in ("optimal", "optimal_inaccurate")
        self.solve_times.append(time.perf_counter() - t0)
        if ok:
            dv = np.asarray(self.du.value, float)
            plan_u = u_prev + np.cumsum(dv)
            plan_x = np.asarray(self.x.value, float)
            ocp.plan = (plan_x, plan_u)
            return float(plan_u[0]), True
        return float("nan"), False


class CvxpyLmpc:
    """cvxpy twin of :class:`LmpcGuidance` with ``jacobian = "current_pose"`` (eqs. 24–30).

    Variables: the increments ``Δv̄`` (N × 5); poses ``η_k = η_0 + T J Σ_{j<k} v̄_j`` with the
    Jacobian a parameter. :meth:`step` reads and writes the guidance object's memory like
    ``LmpcGuidance.step``.
    """

    def __init__(self, guidance: LmpcGuidance, solver: str = "CLARABEL") -> None:
        if guidance.config.jacobian != "current_pose":
            raise ValueError("CvxpyLmpc reproduces jacobian = 'current_pose' only")
        self.guidance = guidance
        self.solver = solver
        cfg = guidance.config
        n = guidance.horizon
        self.dv = cp.Variable((n, 5), name="dv")
        self.TJ = cp.Parameter((5, 5), name="TJ")
        self.TJv = cp.Parameter(5, name="TJv")  # T J v̄_{t−1}
        self.pose = cp.Parameter(5, name="pose")
        self.ref = cp.Parameter((n, 5), name="ref")  # unwrapped η_r,1 … η_r,N
        self.usr = cp.Parameter(n + 1, name="usr")
        self.v_lo = cp.Parameter((n, 5), name="v_lo")  # v_min − v̄_{t−1}
        self.v_hi = cp.Parameter((n, 5), name="v_hi")
        self.v_prev_u = cp.Parameter(name="v_prev_u")
        cum = cp.cumsum(self.dv, axis=0)  # v̄_k − v̄_{t−1}
        cost = 0
        acc = 0  # Σ_{j<k} (v̄_j − v̄_{t−1})
        w_q, w_p, r_v = (np.asarray(a, float) for a in (cfg.Q_eta, cfg.P_eta, cfg.R_v))
        for k in range(1, n + 1):
            acc = acc + cum[k - 1]
            eta_k = self.pose + k * self.TJv + self.TJ @ acc
            w = w_p if k == n else w_q
            cost += cp.sum_squares(cp.multiply(np.sqrt(w), eta_k - self.ref[k - 1]))
        u = self.v_prev_u + cum[:, 0]
        cost += cfg.Q_us * cp.sum_squares(u - self.usr[:n]) + cfg.P_us * cp.square(u[n - 1] - self.usr[n])
        cost += cp.sum_squares(cp.multiply(np.tile(np.sqrt(r_v), (n, 1)), self.dv))
        lim = np.tile(np.asarray(cfg.increment_max, float), (n, 1))
        cons = [self.dv <= lim, self.dv >= -lim, cum >= self.v_lo, cum <= self.v_hi]
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        assert self.problem.is_dpp()
        self.solve_times: list[float] = []

    def step(self, t, pose, reference_poses=None, reference_surge=None, previous_speed=None):
        """Same signature and memory effect as :meth:`LmpcGuidance.step`; returns ``v_d``."""
        g = self.guidance
        n, T = g.horizon, g.period
        layout = g.memory_layout  # the guidance's state, through its named memory fields
        memory = g.get_memory()
        v_min, v_max = np.asarray(g.config.speed_min, float), np.asarray(g.config.speed_max, float)
        pose = np.asarray(pose, float)
        initialised = layout.get(memory, "initialised") > 0.5
        if not initialised:
            layout.set(memory, "nominal_pose", pose)
        if g.config.pose_feedback == "nominal" and initialised:
            pose = np.array(layout.get(memory, "nominal_pose"), float)
        if reference_poses is None:
            reference_poses, reference_surge = g.reference_arrays(t)
        if previous_speed is not None:
            layout.set(memory, "v_prev", np.clip(np.asarray(previous_speed, float), v_min, v_max))
        v_prev = np.array(layout.get(memory, "v_prev"), float)
        g.set_memory(memory)  # the Jacobians read the (shifted) plan and the initialised flag
        jac = g.stage_jacobians(pose)[0]
        self.TJ.value = T * jac
        self.TJv.value = T * jac @ v_prev
        self.pose.value = pose
        self.ref.value = unwrap_reference(pose, np.asarray(reference_poses, float))[1:]
        self.usr.value = np.asarray(reference_surge, float)
        self.v_lo.value = np.tile(v_min - v_prev, (n, 1))
        self.v_hi.value = np.tile(v_max - v_prev, (n, 1))
        self.v_prev_u.value = float(v_prev[0])
        t0 = time.perf_counter()
        try:
            self.problem.solve(solver=self.solver, warm_start=False)
            ok = self.problem.status in ("optimal", "optimal_inaccurate")
        except cp.error.SolverError:
            ok = False
        self.solve_times.append(time.perf_counter() - t0)
        dv = np.asarray(self.dv.value, float) if ok else np.zeros((n, 5))
        speeds = v_prev + np.cumsum(dv, axis=0)
        v_d = speeds[0].copy()
        poses = pose + T * (np.cumsum(speeds, axis=0) @ jac.T)  # η_k = η_0 + T J Σ_{j<k} v̄_j
        layout.set(memory, "plan", np.vstack([pose, poses]))
        layout.set(memory, "speeds", speeds)
        layout.set(memory, "v_prev", v_d)
        layout.set(memory, "initialised", 1.0)
        g.set_memory(memory)
        return v_d
