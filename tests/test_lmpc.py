"""LMPC guidance (paper eqs. 24–30): the QP against a nonlinear solve of eq. (29).

Tolerance derivation
--------------------
Let ``f_Q(Δ) = ½Δ'HΔ + b'Δ`` be the condensed LMPC QP (``J`` frozen) and ``f_N(Δ)`` the cost of
eq. (29) with the exact kinematics ``η_{k+1} = η_k + T J(η_k) v_k``. Both are minimised over the
same polyhedron ``C`` (the increment box (27) and speed box (28) are linear in ``Δ``). Let
``Δ^Q = argmin_C f_Q`` and ``Δ^N`` a KKT point of ``f_N`` over ``C`` (what IPOPT returns). The two
variational inequalities ``⟨∇f_Q(Δ^Q), y − Δ^Q⟩ ≥ 0`` and ``⟨∇f_N(Δ^N), y − Δ^N⟩ ≥ 0`` for all
``y ∈ C``, taken at ``y = Δ^N`` and ``y = Δ^Q`` and added, give with ``e = ∇f_N(Δ^N) − ∇f_Q(Δ^N)``::

    ‖Δ^Q − Δ^N‖²_H ≤ ⟨e, Δ^Q − Δ^N⟩ ≤ ‖e‖_{H⁻¹} ‖Δ^Q − Δ^N‖_H
    ⇒ |Δ^Q_i − Δ^N_i| ≤ sqrt((H⁻¹)_ii) ‖e‖_{H⁻¹}                                  (★)

(Cauchy–Schwarz in the ``H`` metric). ``e`` is entirely the linearisation error: the speed and
increment terms are identical in both costs, and the pose term gives
``e = 2 Σ_k [G_k^N' W_k ε_k + (G_k^N − G_k^Q)' W_k (η_k^Q − η_r,k)]`` with ``ε_k = η_k^N − η_k^Q``
and ``G_k = ∂η_k/∂Δ``. A priori, with ``|q| ≤ q̄``, ``|r| ≤ r̄``, ``|v_lin| ≤ V`` and ``|θ| ≤ θ̄``,
the angles move by at most ``jT ω`` (``ω = q̄ + r̄/cos θ̄``) after ``j`` steps, so
``‖J(η_j) − J(η_0)‖ ≤ jT ω ℓ_J`` and ``‖ε_k‖ ≤ T² ω ℓ_J V k(k−1)/2`` — second order in ``T``
(≈ 2·10⁻³ m at ``k = N = 4`` with Table 1's bounds); ``G^N − G^Q`` is also ``O(T² N²)`` and
multiplies the tracking error ``η^Q − η_r``, so the tolerance grows with the state's error —
larger initial errors get a larger tolerance.

The test evaluates (★) at each sampled state with ``e`` computed from the exact kinematics at
``Δ^N`` (central differences of the nonlinear cost) and ``H`` from an independent test-side
assembly of the QP. When both solutions have the same active rows of (27)–(28), ``Δ^Q − Δ^N`` lies
in their null space ``Z`` and (★) sharpens to ``‖Δ^Q − Δ^N‖_H ≤ ‖Z'e‖_{(Z'HZ)⁻¹}``. It adds the
solvers' tolerance (``1e-7`` per component in the ``H`` metric) and asserts the ``H``-distance
and, component-wise, ``v_d``. The bound can fail: a QP whose frozen ``J`` is 0.1 rad off in yaw
violates it on most sampled states (``test_tolerance_detects_a_wrong_jacobian``).

Measured (24 states, errors σ = 0.3 m / 0.1 rad): the pose mismatch ``max‖ε_k‖`` is 1.4e-3 m
(a priori bound 3.9e-3); ``max |v_d^QP − v_d^NLP|`` is 3.8e-2 (yaw rate: the frozen ``J`` cannot
turn to remove a lateral error inside the 0.2 s horizon), 2.9e-2 with ``J`` along the previous
plan, and 1.5e-4 with the full linearisation (``jacobian = "linearised"``).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.solvers import IpoptSolver, MathematicalProgram, SolverOptions
from pydrake.symbolic import cos, sin

from auv_drake.control.config import GuidanceConfig
from auv_drake.control.guidance.lmpc import LmpcGuidance
from auv_drake.control.guidance.lmpc_prediction import unwrap_reference
from auv_drake.model.dynamics import kinematics_matrix, wrap_angle
from auv_drake.model.reference import PaperSinePath

T = 0.05


def _nonlinear_poses(pose, v_prev, dv, horizon):
    poses = [np.asarray(pose, float)]
    v = np.asarray(v_prev, float).copy()
    for k in range(horizon):
        v = v + dv[5 * k:5 * k + 5]
        poses.append(poses[-1] + T * kinematics_matrix(poses[-1]) @ v)
    return np.array(poses)


def _nonlinear_cost(cfg, pose, v_prev, ref, usr, dv):
    n = cfg.horizon
    poses = _nonlinear_poses(pose, v_prev, dv, n)
    speeds = v_prev + np.cumsum(dv.reshape(n, 5), axis=0)
    cost = 0.0
    for k in range(1, n + 1):
        w = np.asarray(cfg.P_eta if k == n else cfg.Q_eta)
        e = poses[k] - ref[k]
        cost += e @ (w * e)
    for k in range(n):
        cost += cfg.Q_us * (speeds[k, 0] - usr[k]) ** 2 + dv[5 * k:5 * k + 5] @ (np.asarray(cfg.R_v)
                                                                                 * dv[5 * k:5 * k + 5])
    cost += cfg.P_us * (speeds[-1, 0] - usr[n]) ** 2
    return cost


def _solve_nlp(cfg, pose, v_prev, ref, usr, guess):
    """Eq. (29) with the exact kinematics, IPOPT, decision variables Δv̄ only."""
    n = cfg.horizon
    prog = MathematicalProgram()
    dv = prog.NewContinuousVariables(5 * n, "dv")
    lim = np.tile(cfg.increment_max, n)
    prog.AddBoundingBoxConstraint(-lim, lim, dv)
    C = np.kron(np.tril(np.ones((n, n))), np.eye(5))
    v0 = np.tile(v_prev, n)
    prog.AddLinearConstraint(C, np.tile(cfg.speed_min, n) - v0, np.tile(cfg.speed_max, n) - v0, dv)
    eta = [np.asarray(pose, dtype=object)]
    v = np.asarray(v_prev, dtype=object)
    cost = 0.0
    for k in range(n):
        v = v + dv[5 * k:5 * k + 5]
        th, ps = eta[-1][3], eta[-1][4]
        ct, st, cp, sp = cos(th), sin(th), cos(ps), sin(ps)
        u, vv, w, q, r = v
        rate = np.array([cp * ct * u - sp * vv + cp * st * w, sp * ct * u + cp * vv + sp * st * w,
                         -st * u + ct * w, q, r / ct])
        eta.append(eta[-1] + T * rate)
        cost = cost + cfg.Q_us * (v[0] - usr[k]) ** 2 + sum(cfg.R_v[i] * dv[5 * k + i] ** 2
                                                            for i in range(5))
    cost = cost + cfg.P_us * (v[0] - usr[n]) ** 2
    for k in range(1, n + 1):
        w = cfg.P_eta if k == n else cfg.Q_eta
        cost = cost + sum(w[i] * (eta[k][i] - ref[k][i]) ** 2 for i in range(5))
    prog.AddCost(cost)
    prog.SetInitialGuess(dv, guess)
    opts = SolverOptions()
    opts.SetOption(IpoptSolver().solver_id(), "tol", 1e-12)
    opts.SetOption(IpoptSolver().solver_id(), "print_level", 0)
    res = IpoptSolver().Solve(prog, guess, opts)
    assert res.is_success()
    return res.GetSolution(dv)


def _random_case(rng, path):
    t = rng.uniform(0.0, 100.0)
    n = 4
    ref = np.array([path.evaluate(t + k * T).pose for k in range(n + 1)])
    usr = np.array([path.evaluate(t + k * T).velocity[0] for k in range(n + 1)])
    pose = ref[0] + np.array([rng.normal(0, 0.3), rng.normal(0, 0.3), rng.normal(0, 0.1),
                              rng.normal(0, 0.03), rng.normal(0, 0.1)])
    pose[4] = wrap_angle(pose[4] + 2 * np.pi * rng.integers(-1, 2))  # exercise the angle wrapping
    v_prev = np.array([rng.uniform(0.2, 1.2), rng.uniform(-0.05, 0.05), rng.uniform(-0.008, 0.008),
                       rng.uniform(-0.025, 0.025), rng.uniform(-0.07, 0.07)])
    return t, pose, v_prev, ref, usr


def _reference_qp(cfg, pose, v_prev, ref_u, usr, jacobians, affine=None):
    """The LMPC QP built independently of the code under test: ``(H, b)`` of ``½Δ'HΔ + b'Δ``.

    Model ``η_{k+1} = A_k η_k + T J_k v_k + c_k`` (``affine = (A, c)``; default ``A = I, c = 0``).
    """
    n = cfg.horizon
    A_list, c_list = affine if affine is not None else ([np.eye(5)] * n, [np.zeros(5)] * n)
    nd = 5 * n
    H = np.zeros((nd, nd))
    b = np.zeros(nd)
    # pose η_k = a_k + Σ_i Gk_i Δ_i; speeds v_j = v_prev + Σ_{i≤j} Δ_i
    a = np.asarray(pose, float).copy()
    G = np.zeros((5, nd))
    for k in range(n):
        Sk = np.zeros((5, nd))
        for i in range(k + 1):
            Sk[:, 5 * i:5 * i + 5] = np.eye(5)
        a = A_list[k] @ a + T * jacobians[k] @ v_prev + c_list[k]
        G = A_list[k] @ G + T * jacobians[k] @ Sk
        w = np.asarray(cfg.P_eta if k + 1 == n else cfg.Q_eta)
        H += 2 * G.T @ (w[:, None] * G)
        b += 2 * G.T @ (w * (a - ref_u[k + 1]))
        wu = cfg.Q_us
        H += 2 * wu * np.outer(Sk[0], Sk[0])
        b += 2 * wu * Sk[0] * (v_prev[0] - usr[k])
        if k == n - 1:
            H += 2 * cfg.P_us * np.outer(Sk[0], Sk[0])
            b += 2 * cfg.P_us * Sk[0] * (v_prev[0] - usr[n])
    H += 2 * np.diag(np.tile(cfg.R_v, n))
    return H, b


def _tolerance(cfg, pose, v_prev, ref, usr, dv_nlp, jacobians, affine=None):
    """(★): ``‖e‖_{H⁻¹}`` and the per-component bound, ``e`` the gradient linearisation error."""
    ref_u = unwrap_reference(pose, ref)
    H, b = _reference_qp(cfg, pose, v_prev, ref_u, usr, jacobians, affine)
    h = 1e-6
    grad_n = np.array([
        (_nonlinear_cost(cfg, pose, v_prev, ref_u, usr, dv_nlp + h * e)
         - _nonlinear_cost(cfg, pose, v_prev, ref_u, usr, dv_nlp - h * e)) / (2 * h)
        for e in np.eye(dv_nlp.size)])
    e = grad_n - (H @ dv_nlp + b)
    h_inv = np.linalg.inv(H)
    e_norm = float(np.sqrt(e @ h_inv @ e))
    return H, e_norm, np.sqrt(np.diag(h_inv)) * e_norm + 1e-6, e


def _active_rows(cfg, v_prev, dv, atol=1e-6):
    """Rows ``a'Δ = bound`` of (27)–(28) active at ``Δ`` (as a matrix)."""
    n = cfg.horizon
    C = np.kron(np.tril(np.ones((n, n))), np.eye(5))
    lim = np.tile(cfg.increment_max, n)
    v = np.tile(v_prev, n) + C @ dv
    rows = [np.eye(5 * n)[i] for i in range(5 * n) if abs(abs(dv[i]) - lim[i]) < atol]
    rows += [C[i] for i in range(5 * n)
             if min(abs(v[i] - np.tile(cfg.speed_min, n)[i]), abs(v[i] - np.tile(cfg.speed_max, n)[i])) < atol]
    return np.array(rows).reshape(-1, 5 * n)


def _reduced_bound(H, e, active):
    """(★) restricted to the null space ``Z`` of the common active rows: ``‖Z'e‖_{(Z'HZ)⁻¹}``."""
    if active.shape[0] == 0:
        return float(np.sqrt(e @ np.linalg.solve(H, e)))
    u, sv, vt = np.linalg.svd(active)
    rank = int(np.sum(sv > 1e-9))
    Z = vt[rank:].T
    if Z.shape[1] == 0:
        return 0.0
    ze = Z.T @ e
    return float(np.sqrt(ze @ np.linalg.solve(Z.T @ H @ Z, ze)))


def _bound(cfg, v_prev, dv_q, dv_n, H, e, e_norm):
    """The sharpest valid form of (★): reduced when both solutions share their active set."""
    aq, an = _active_rows(cfg, v_prev, dv_q), _active_rows(cfg, v_prev, dv_n)
    if aq.shape == an.shape and np.allclose(aq, an):
        return _reduced_bound(H, e, aq)
    return e_norm


def _pose_mismatch_bound(cfg):
    """A priori ``max_k ‖ε_k‖ ≤ T² ω ℓ_J V N(N−1)/2`` of the module docstring (θ̄ = 0.35 rad)."""
    n = cfg.horizon
    q, r = cfg.speed_max[3], cfg.speed_max[4]
    c = np.cos(0.35 + n * T * q)
    omega = q + r / c
    lip = np.sqrt(2.0) + np.sin(0.4) / c**2
    v_lin = np.linalg.norm(cfg.speed_max[:3])
    return T**2 * omega * lip * v_lin * n * (n - 1) / 2


def _lmpc_solution(lmpc, pose, v_prev, ref, usr, plan=None, speeds=None):
    memory, layout = lmpc.get_memory(), lmpc.memory_layout
    layout.set(memory, "v_prev", v_prev)
    layout.set(memory, "initialised", 1.0)
    if plan is not None:
        layout.set(memory, "plan", plan)
    if speeds is not None:
        layout.set(memory, "speeds", speeds)
    lmpc.set_memory(memory)
    lmpc.step(0.0, pose, ref, usr)
    assert lmpc.last_result.success
    return lmpc.last_result


@pytest.mark.parametrize("jacobian", ["current_pose", "previous_plan", "linearised"])
def test_lmpc_qp_matches_nonlinear_eq29(jacobian):
    rng = np.random.default_rng({"current_pose": 4, "previous_plan": 5, "linearised": 6}[jacobian])
    cfg = GuidanceConfig(jacobian=jacobian)
    lmpc = LmpcGuidance(cfg, T)
    base = LmpcGuidance(GuidanceConfig(), T)
    path = PaperSinePath(PaperSinePath.Parameters())
    worst_ratio = 0.0
    worst_eps = 0.0
    worst_vd = 0.0
    cases = 24 if jacobian == "current_pose" else 10
    for _ in range(cases):
        _, pose, v_prev, ref, usr = _random_case(rng, path)
        jacobians = [kinematics_matrix(pose)] * cfg.horizon
        plan = speeds = affine = None
        if jacobian != "current_pose":  # one re-linearisation along the current-pose prediction
            first = _lmpc_solution(base, pose, v_prev, ref, usr)
            plan = np.vstack([pose, first.predicted_poses[:-1]])
            speeds = np.vstack([first.predicted_speeds[:1], first.predicted_speeds[:-1]])
            jacobians = [kinematics_matrix(pose)] + [kinematics_matrix(first.predicted_poses[k])
                                                     for k in range(1, cfg.horizon)]
            if jacobian == "linearised":
                jacobians, affine = _test_side_linearisation(
                    [pose] + [first.predicted_poses[k] for k in range(1, cfg.horizon)],
                    [speeds[min(k + 1, cfg.horizon - 1)] for k in range(cfg.horizon)])
        res = _lmpc_solution(lmpc, pose, v_prev, ref, usr, plan, speeds)
        dv_q = res.increments.reshape(-1)
        dv_n = _solve_nlp(cfg, pose, v_prev, unwrap_reference(pose, ref), usr, dv_q)
        H, e_norm, tol, e = _tolerance(cfg, pose, v_prev, ref, usr, dv_n, jacobians, affine)
        d = dv_q - dv_n
        dist = float(np.sqrt(d @ H @ d))
        bound = _bound(cfg, v_prev, dv_q, dv_n, H, e, e_norm)
        solver_slack = 1e-7 * np.sqrt(np.max(np.diag(H))) * np.sqrt(d.size)  # solvers' tolerances
        assert dist <= bound * (1 + 1e-3) + solver_slack, (dist, bound)
        assert np.all(np.abs(d[:5]) <= tol[:5]), (d[:5], tol[:5])
        assert np.allclose(res.v_d, v_prev + dv_q[:5])
        worst_ratio = max(worst_ratio, dist / bound) if bound > 1e-5 else worst_ratio
        worst_vd = max(worst_vd, float(np.max(np.abs(d[:5]))))
        eps = np.abs(_nonlinear_poses(pose, v_prev, dv_n, cfg.horizon)[1:]
                     - _linear_poses(pose, v_prev, dv_n, jacobians, affine))
        worst_eps = max(worst_eps, float(np.max(np.linalg.norm(eps, axis=1))))
    assert worst_eps <= _pose_mismatch_bound(cfg)
    print(f"{jacobian}: worst ‖Δ^QP − Δ^NLP‖_H / ‖e‖_H⁻¹ = {worst_ratio:.3f}; "
          f"max pose mismatch {worst_eps:.2e} ≤ a priori {_pose_mismatch_bound(cfg):.2e}; "
          f"max |v_d^QP − v_d^NLP| = {worst_vd:.2e}")


def _linear_poses(pose, v_prev, dv, jacobians, affine=None):
    n = len(jacobians)
    A_list, c_list = affine if affine is not None else ([np.eye(5)] * n, [np.zeros(5)] * n)
    out = []
    eta = np.asarray(pose, float).copy()
    v = np.asarray(v_prev, float).copy()
    for k, jac in enumerate(jacobians):
        v = v + dv[5 * k:5 * k + 5]
        eta = A_list[k] @ eta + T * jac @ v + c_list[k]
        out.append(eta.copy())
    return np.array(out)


def _test_side_linearisation(poses, speeds):
    """``(J_k, (A_k, c_k))`` of the full first-order model, by central differences of ``J(η)v``."""
    jacs, a_list, c_list = [], [], []
    for eta, v in zip(poses, speeds):
        D = np.zeros((5, 5))
        for i in range(5):
            e = np.zeros(5)
            e[i] = 1e-6
            D[:, i] = (kinematics_matrix(eta + e) @ v - kinematics_matrix(eta - e) @ v) / 2e-6
        jacs.append(kinematics_matrix(eta))
        a_list.append(np.eye(5) + T * D)
        c_list.append(-T * D @ eta)
    return jacs, (a_list, c_list)


def test_tolerance_detects_a_wrong_jacobian():
    """The bound (★) is tight enough to catch a modelling error of 0.1 rad in the frozen J (most sampled states)."""
    rng = np.random.default_rng(11)
    cfg = GuidanceConfig()
    wrong = LmpcGuidance(cfg, T, jacobians=lambda pose: [kinematics_matrix(pose + np.array([0, 0, 0, 0, 0.1]))] * 4)
    path = PaperSinePath(PaperSinePath.Parameters())
    violations = 0
    for _ in range(8):
        _, pose, v_prev, ref, usr = _random_case(rng, path)
        res = _lmpc_solution(wrong, pose, v_prev, ref, usr)
        guess = res.increments.reshape(-1)
        dv_n = _solve_nlp(cfg, pose, v_prev, unwrap_reference(pose, ref), usr, guess)
        H, e_norm, _, e = _tolerance(cfg, pose, v_prev, ref, usr, dv_n, [kinematics_matrix(pose)] * 4)
        d = guess - dv_n
        violations += bool(np.sqrt(d @ H @ d) > _bound(cfg, v_prev, guess, dv_n, H, e, e_norm) * (1 + 1e-3)
                           + 1e-6)
    assert violations >= 4


def test_lmpc_angle_wrapping_and_memory_roundtrip():
    cfg = GuidanceConfig()
    path = PaperSinePath(PaperSinePath.Parameters())
    ref = np.array([path.evaluate(k * T).pose for k in range(5)])
    usr = np.ones(5)
    a = LmpcGuidance(cfg, T, initial_speed=np.array([0.5, 0, 0, 0, 0]))
    pose = ref[0].copy()
    v1 = a.step(0.0, pose, ref, usr)
    b = LmpcGuidance(cfg, T)
    b.set_memory(a.get_memory())
    pose_wrapped = pose.copy()
    pose_wrapped[4] += 2 * np.pi
    ref_wrapped = ref.copy()
    ref_wrapped[:, 4] -= 2 * np.pi
    # the same step from a pose/reference that differ by full turns gives the same command
    assert np.allclose(a.step(T, pose, ref, usr), b.step(T, pose_wrapped, ref_wrapped, usr), atol=1e-6)
    assert v1[0] > 0.5  # behind the reference speed: speeds up
    assert a.memory_size == a.get_memory().size


def test_lmpc_respects_bounds():
    cfg = GuidanceConfig()
    lmpc = LmpcGuidance(cfg, T, initial_speed=np.zeros(5))
    ref = np.zeros((5, 5))
    ref[:, 0] = 20.0  # far ahead
    ref[:, 4] = 1.0
    prev = np.zeros(5)
    for _ in range(20):
        v = lmpc.step(0.0, np.zeros(5), ref, np.full(5, 1.0))
        assert np.all(np.abs(v - prev) <= np.asarray(cfg.increment_max) + 1e-6)
        assert np.all(v >= np.asarray(cfg.speed_min) - 1e-6) and np.all(v <= np.asarray(cfg.speed_max) + 1e-6)
        prev = v
