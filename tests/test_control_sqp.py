"""SQP iterations of the channel OCP (the sqp_iterations option) against an NLP with the nonlinear model.

The QP's prediction, linearised about ``(x̂_k, û_k)`` and discretised exactly (ZOH of the affine
model), evaluated *at* the linearisation point is ``x̂_k + Γ(J(x̂_k)) f(x̂_k, û_k)`` with
``Γ(J) = ∫_0^T e^{Js} ds`` — the exponential-Euler map ``F``. So a converged SQP plan satisfies
``x_{k+1} = F(x_k, u_k)`` exactly, and the NLP here minimises the same cost subject to that map
(IPOPT, AutoDiff through the map). The QP uses ``∂F/∂x ≈ e^{JT}`` (it drops
``(∂Γ/∂x) f = O(T² ‖∂J/∂x‖ ‖f‖)``), so the SQP fixed point is the NLP's KKT point only up to that
Jacobian error times the costates: with ``‖∂J/∂x‖ ≲ 2|N_rr|/(I_zz − N_ṙ) ≈ 23`` (the quadratic
yaw/pitch drag dominates), ``‖f‖ ≲ 0.3`` and ``T = 0.05``, ``‖ΔA‖ ≲ T²/2 · 23 · 0.3 ≈ 8.6e-3``
relative to ``‖A‖ ≈ 1``; the first input may differ by about that fraction of its (small)
sensitivity to the model; the test allows 2e-3 of the rate limit (0.01°) and checks
that the converged plan is exactly feasible for the nonlinear map (1e-9), and that the measured
Jacobian error of the QP model is within the estimate. Measured: heading |Δu0| ≤ 6e-6 rad
(one RTI iteration 3e-5), depth ≤ 1.4e-4 rad.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.solvers import IpoptSolver, MathematicalProgram, SolverOptions

from auv_drake.bench.stand_in import stand_in_tube
from auv_drake.control.config import ControllersConfig
from auv_drake.control.tube.channel_ocp import ChannelOcp
from auv_drake.model.channels import channel_model
from auv_drake.model.vehicle import load_vehicle

T = 0.05
VEHICLE = load_vehicle()
LIMITS = {"heading": (np.deg2rad(20), np.deg2rad(5)), "depth": (np.deg2rad(14), np.deg2rad(5))}


def _exp_euler(model, speed, known, x, u):
    """``x + Γ(J(x)) f(x, u)`` for numpy floats or AutoDiff objects (Taylor series of Γ, 7 terms)."""
    mi = model.mass_inverse
    lin = speed * model.linear_per_speed
    b = speed * speed * model.B_per_speed2[:, 0]
    q, dq = model.quadratic_terms(x)
    f = lin @ x + mi @ q + b * u + known
    J = lin + mi @ dq
    term = np.eye(2) * T
    gamma = term.copy()
    for i in range(1, 7):
        term = term @ J * (T / (i + 1))
        gamma = gamma + term
    return x + gamma @ f


def _nlp(ocp, model, x0, u_prev, x_d, speed, known, x_s):
    N, n = ocp.horizon, ocp.n
    prog = MathematicalProgram()
    du = prog.NewContinuousVariables(N, "du")
    X = prog.NewContinuousVariables(N, n, "x")
    sigma = prog.NewContinuousVariables(1, "sigma")
    x_lo, x_hi, u_max, du_max = ocp.base_bounds
    prog.AddBoundingBoxConstraint(np.full(N, -du_max), np.full(N, du_max), du)
    prog.AddBoundingBoxConstraint(0.0, np.inf, sigma)
    for k in range(N):
        prog.AddBoundingBoxConstraint(x_lo, x_hi, X[k])
    C = np.tril(np.ones((N, N)))
    prog.AddLinearConstraint(C, np.full(N, -u_max - u_prev), np.full(N, u_max - u_prev), du)

    def dynamics(z):
        d, xs = z[:N], z[N:].reshape(N, n)
        u = u_prev + np.cumsum(d)
        prev = x0
        res = []
        for k in range(N):
            res.extend(xs[k] - _exp_euler(model, speed, known, prev, u[k]))
            prev = xs[k]
        return np.array(res)

    prog.AddConstraint(dynamics, np.zeros(N * n), np.zeros(N * n), np.concatenate([du, X.reshape(-1)]))
    F, f = ocp.layout.F, ocp.layout.f
    prog.AddLinearConstraint(np.hstack([F, -np.ones((F.shape[0], 1))]), np.full(F.shape[0], -np.inf),
                             f + F @ x_s, np.concatenate([X[N - 1], sigma]))
    Q, R, P = ocp.cost.Q, ocp.cost.R, ocp.cost.P
    for k in range(N - 1):
        prog.AddQuadraticErrorCost(np.diag(Q), x_d, X[k])
    prog.AddQuadraticErrorCost(P, x_s, X[N - 1])
    prog.AddQuadraticCost(2.0 * R * np.eye(N), np.zeros(N), du)  # ½ du'(2R)du = R Σ du²
    prog.AddLinearCost(np.array([ocp.config.terminal_penalty]), 0.0, sigma)
    opts = SolverOptions()
    opts.SetOption(IpoptSolver().solver_id(), "tol", 1e-12)
    opts.SetOption(IpoptSolver().solver_id(), "print_level", 0)
    guess = np.zeros(prog.num_vars())
    res = IpoptSolver().Solve(prog, guess, opts)
    assert res.is_success()
    return res.GetSolution(du), res.GetSolution(X)


@pytest.mark.parametrize("name", ["heading", "depth"])
def test_converged_sqp_matches_nonlinear_ocp(name):
    rng = np.random.default_rng(21)
    cc = getattr(ControllersConfig(), name)
    tube = stand_in_tube(VEHICLE, name, T, *LIMITS[name], fraction=0.0, Q=cc.Q, R=cc.R_increment)
    ocp = ChannelOcp(name, VEHICLE, tube, dataclasses.replace(cc), T)
    base = channel_model(VEHICLE, name, 1.0)
    worst = worst_rti = jac_err = 0.0
    for _ in range(6):
        speed = float(rng.uniform(0.95, 1.12))
        model = base.at_speed(speed)
        x0 = rng.uniform(-0.03, 0.03, 2) * (np.array([1.0, 1.0]) if name == "heading" else np.array([0.5, 0.8]))
        x_d = rng.uniform(-0.03, 0.03, 2) * (np.array([0.5, 1.5]) if name == "heading" else np.array([0.3, 1.0]))
        u_prev = float(rng.uniform(-0.05, 0.05))
        known = rng.normal(0, 0.002, 2)
        ocp.reset(x0, u_prev)
        rti = ocp.solve(x0, u_prev, x_d, speed, known, "startup")
        plan = rti.plan_u
        for _ in range(40):
            sol = ocp.solve(x0, u_prev, x_d, speed, known, "startup", shift=False)
            if np.max(np.abs(sol.plan_u - plan)) < 1e-12:
                break
            plan = sol.plan_u
        assert sol.success
        # the converged plan is feasible for the nonlinear (exponential-Euler) map
        prev = x0
        for k in range(ocp.horizon):
            nxt = _exp_euler(model, speed, known, prev, sol.plan_u[k])
            assert np.allclose(sol.plan_x[k + 1], nxt, atol=1e-9)
            prev = sol.plan_x[k + 1]
        du, _ = _nlp(ocp, model, x0, u_prev, x_d, speed, known, sol.x_s)
        u0 = u_prev + du[0]
        worst = max(worst, abs(u0 - sol.u0))
        worst_rti = max(worst_rti, abs(u0 - rti.u0))
        assert abs(u0 - sol.u0) <= 2e-3 * LIMITS[name][1], (u0, sol.u0)
        # the Jacobian the QP used against the exact one of the map, at the converged plan
        lin = ocp.linearise(np.vstack([x0, sol.plan_x[1:ocp.horizon]]), sol.plan_u, np.full(ocp.horizon, speed),
                            known)
        for k in range(ocp.horizon):
            xk = sol.plan_x[k]
            exact = np.column_stack([(_exp_euler(model, speed, known, xk + e, sol.plan_u[k])
                                      - _exp_euler(model, speed, known, xk - e, sol.plan_u[k])) / 2e-7
                                     for e in np.eye(2) * 1e-7])
            jac_err = max(jac_err, float(np.max(np.abs(exact - lin.A[k]))))
    assert jac_err <= T**2 / 2 * 23 * 0.3 * 1.5  # the O(T²) estimate of the module docstring
    print(f"{name}: converged SQP vs NLP max |Δu0| = {worst:.2e} rad; one RTI iteration {worst_rti:.2e} rad; "
          f"max QP Jacobian error {jac_err:.1e}")
