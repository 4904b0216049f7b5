"""The flexible-tube OCP of paper eq. (38) written out, as an NLP in ``MathematicalProgram``.

Decision variables: the input increments ``Δū_0 … Δū_{N−1}``, the terminal slack ``σ``, the tube
sizes ``s_1 … s_N`` and the tube increments ``w_0 … w_{N−1}``. With the *same* condensed prediction
``x̄_k = x_free,k + G_k Δ`` the fast QP uses (:class:`~auv_drake.control.tube.channel_ocp.ChannelOcp`)::

    min  J(Δ, σ) + ε Σ_k s_k
    s.t. s_{k+1} = ρ s_k + w_k,  s_0 given (0 in the paper)                  (38)
         w_k ≥ sqrt(c_δu) c_w + Σ_i a_i s_k^{i+1},   s_k ≥ 0                 (39)
         x_lo + c_x s_k ≤ x̄_k ≤ x_hi − c_x s_k        (k = 1 … N)
         |ū_k| ≤ u_max − c_u s_k,  |Δū_k| ≤ Δu_max − c_Δ s_k   (k = 0 … N−1)
         terminal soft constraint as in the QP

``J`` does not depend on ``(s, w)``; the small ``ε Σ s`` makes the tube unique (``docs/decisions-control.md``,
'Flexible tube as a QP'). Because ``α`` is non-decreasing on ``s ≥ 0`` and larger ``s`` only tightens, the
optimum takes ``w_k`` at its bound and ``s`` is the smallest tube — so the first input equals the
fast QP's. For ``s ≥ 0`` and degree ``l ≤ 3``, (39) has an exact second-order-cone form
(``s² ≤ t₂``; ``s³ ≤ t₃ ⇔ ∃y: s² ≤ y, y² ≤ t₃ s``), so the default solves (38) as an SOCP with
Clarabel; the literal polynomial form with IPOPT is an option. Built once per channel, updated in
place.
Not used in the control loop — it is the reference the fast path is tested against.
"""

from __future__ import annotations

import numpy as np
from pydrake.solvers import ClarabelSolver, IpoptSolver, MathematicalProgram, SolverOptions

from auv_drake.control.tube.channel_ocp import ChannelOcp

__all__ = ["FlexibleTubeNlp"]


class FlexibleTubeNlp:
    """Eq. (38) for one channel, sharing the prediction model of a :class:`ChannelOcp`.

    Parameters
    ----------
    ocp
        The channel's fast OCP; after ``ocp.solve(...)`` its ``last_condensed`` data define the
        prediction model of the NLP.
    epsilon
        Weight of ``Σ s_k`` (tube uniqueness).
    s_max
        ``s̄ = w̄`` of eq. (38) (rigid-tube units); generous by default, so inactive.
    method
        ``conic`` (default): (39) in its exact second-order-cone form for ``s ≥ 0`` (degree ≤ 3),
        solved by Clarabel; ``ipopt``: (39) as the polynomial inequality, solved by IPOPT (slower;
        it needs the bounds ``s̄, w̄`` and a neutral interior start, without which it stalled).
    """

    def __init__(self, ocp: ChannelOcp, epsilon: float = 1e-2, s_max: float = 50.0,
                 method: str = "conic") -> None:
        if method not in ("conic", "ipopt"):
            raise ValueError(f"method must be conic or ipopt, got {method!r}")
        self.method = method
        self.ocp = ocp
        N, n = ocp.horizon, ocp.n
        self.N, self.n = N, n
        table = ocp.tube.tube_table
        self.table = table
        prog = MathematicalProgram()
        self.du = prog.NewContinuousVariables(N, "du")
        self.sigma = prog.NewContinuousVariables(1, "sigma")
        self.s = prog.NewContinuousVariables(N, "s")  # s_1 … s_N
        self.w = prog.NewContinuousVariables(N, "w")  # w_0 … w_{N−1}
        z = np.concatenate([self.du, self.sigma])
        self._z = z
        self._cost = prog.AddQuadraticCost(np.eye(N + 1), np.zeros(N + 1), z, is_convex=True)
        prog.AddLinearCost(np.full(N, epsilon), 0.0, self.s)
        # s ≤ s̄, w ≤ w̄ of eq. (38): generous bounds (interior-point methods dislike free variables)
        prog.AddBoundingBoxConstraint(0.0, s_max, self.s)
        prog.AddBoundingBoxConstraint(0.0, 1e3, self.sigma)
        prog.AddBoundingBoxConstraint(0.0, s_max, self.w)
        # tube dynamics: s_1 = ρ s_0 + w_0 (s_0 is data), s_{k+1} = ρ s_k + w_k
        self._s_first = prog.AddLinearEqualityConstraint(
            np.array([[1.0, -1.0]]), np.zeros(1), np.array([self.s[0], self.w[0]]))
        for k in range(1, N):
            prog.AddLinearEqualityConstraint(np.array([[1.0, -table.rho, -1.0]]), np.zeros(1),
                                             np.array([self.s[k], self.s[k - 1], self.w[k]]))
        # (39): w_0 ≥ w̃(s_0) is a bound (s_0 data); w_k ≥ w̃(s_k) for k ≥ 1 is polynomial
        const = float(np.sqrt(table.c_delta_u) * table.c_w)
        self._w0 = prog.AddBoundingBoxConstraint(0.0, s_max, self.w[0])
        a = np.asarray(table.a, float)
        if method == "conic":
            if a.size > 3:
                raise ValueError("conic form of (39) supports polynomials up to degree 3; use ipopt")
            # exact SOC form for s ≥ 0: s² ≤ t2 and s³ ≤ t3 ⇔ ∃ y: s² ≤ y, y² ≤ t3 s
            # (Drake rotated Lorentz cones [p, q, r]: p q ≥ r², p, q ≥ 0), then w ≥ c + a1 s + a2 t2 + a3 t3
            one = prog.NewContinuousVariables(1, "one")
            prog.AddBoundingBoxConstraint(1.0, 1.0, one)
            for k in range(1, N):
                sk = self.s[k - 1]
                t2, t3, y = prog.NewContinuousVariables(3, f"aux{k}")
                prog.AddBoundingBoxConstraint(0.0, s_max**3, np.array([t2, t3, y]))
                prog.AddRotatedLorentzConeConstraint(np.array([t2, one[0], sk]))
                prog.AddRotatedLorentzConeConstraint(np.array([y, one[0], sk]))
                prog.AddRotatedLorentzConeConstraint(np.array([t3, sk, y]))
                coeff = np.zeros(3)
                coeff[:a.size] = a
                prog.AddLinearConstraint(self.w[k] - coeff[0] * sk - coeff[1] * t2 - coeff[2] * t3 >= const)
        else:
            for k in range(1, N):
                sk = self.s[k - 1]
                alpha = sum(float(a[i]) * sk ** (i + 1) for i in range(a.size))
                prog.AddConstraint(self.w[k] - alpha >= const)
        self._const = const
        self._s_max = s_max
        # linear rows in (Δ, σ, s): states k = 1..N (upper and lower), inputs and rates k = 0..N−1
        # (stage 0 uses the data s_0), terminal facets
        self._vars_all = np.concatenate([self.du, self.sigma, self.s])
        nv = 2 * N + 1
        rows = 2 * n * N + 4 * N + ocp.layout.F.shape[0]
        self._A = np.zeros((rows, nv))
        self._ub = np.zeros(rows)
        self._rows = prog.AddLinearConstraint(self._A, np.full(rows, -np.inf), self._ub, self._vars_all)
        self.prog = prog
        self._options = SolverOptions()
        if method == "conic":
            self._solver = ClarabelSolver()
            for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
                self._options.SetOption(self._solver.solver_id(), key, 1e-10)
        else:
            self._solver = IpoptSolver()
            self._options.SetOption(self._solver.solver_id(), "tol", 1e-11)
            self._options.SetOption(self._solver.solver_id(), "print_level", 0)
            self._options.SetOption(self._solver.solver_id(), "max_iter", 3000)

    def solve(self, s0: float = 0.0) -> dict:
        """Solve eq. (38) on the prediction model of the OCP's last solve.

        Returns
        -------
        dict
            ``success``, ``u0`` (first input), ``du``, ``s`` (``s_0 … s_N``), ``w``, ``sigma``.
        """
        ocp, N, n = self.ocp, self.N, self.n
        xf, G, x_s, u_prev, x_d = ocp.last_condensed
        x_lo, x_hi, u_max, du_max = ocp.base_bounds
        c = np.asarray(self.table.row_coefficients, float)
        c_x, c_u, c_d = c[:n], c[n], c[n + 1]
        # cost, rebuilt from the prediction model (independent of the QP's own assembly)
        Q, R = ocp.cost.Q, ocp.cost.R
        P = ocp.cost.P
        H = np.zeros((N + 1, N + 1))
        b = np.zeros(N + 1)
        for k in range(1, N):
            H[:N, :N] += 2.0 * G[k].T @ (Q[:, None] * G[k])
            b[:N] += 2.0 * G[k].T @ (Q * (xf[k] - x_d))
        H[:N, :N] += 2.0 * G[N].T @ P @ G[N] + 2.0 * R * np.eye(N)
        b[:N] += 2.0 * G[N].T @ P @ (xf[N] - x_s)
        H[N, N] = 1e-8
        b[N] = ocp.config.terminal_penalty
        self._cost.evaluator().UpdateCoefficients(H, b)
        # rows  A [Δ, σ, s_1..s_N] ≤ ub
        A = self._A
        A[:] = 0.0
        ub = self._ub
        r = 0
        for k in range(1, N + 1):
            for j in range(n):
                A[r, :N] = G[k, j]
                A[r, N + k] = c_x[j]           # x ≤ hi − c s_k
                ub[r] = x_hi[j] - xf[k, j]
                r += 1
                A[r, :N] = -G[k, j]
                A[r, N + k] = c_x[j]           # −x ≤ −lo − c s_k
                ub[r] = xf[k, j] - x_lo[j]
                r += 1
        C = np.tril(np.ones((N, N)))
        for k in range(N):
            col = None if k == 0 else N + k    # s_k for k ≥ 1, data s_0 at k = 0
            shift_u = c_u * s0 if k == 0 else 0.0
            shift_d = c_d * s0 if k == 0 else 0.0
            for sign in (1.0, -1.0):
                A[r, :N] = sign * C[k]
                if col is not None:
                    A[r, col] = c_u
                ub[r] = u_max - sign * u_prev - shift_u
                r += 1
                A[r, k] = sign
                if col is not None:
                    A[r, col] = c_d
                ub[r] = du_max - shift_d
                r += 1
        F, f = ocp.layout.F, ocp.layout.f
        m = F.shape[0]
        A[r:r + m, :N] = F @ G[N]
        A[r:r + m, N] = -1.0
        ub[r:r + m] = f - F @ (xf[N] - x_s)
        self._rows.evaluator().UpdateCoefficients(A, np.full(ub.size, -np.inf), ub)
        table = self.table
        alpha0 = sum(float(table.a[i]) * s0 ** (i + 1) for i in range(len(table.a)))
        self._w0.evaluator().set_bounds(np.array([self._const + alpha0]), np.array([self._s_max]))
        self._s_first.evaluator().UpdateCoefficients(np.array([[1.0, -1.0]]), np.array([table.rho * s0]))
        # neutral initial guess (not the QP's answer): no increments, a linearly growing tube
        guess = np.zeros(self.prog.num_vars())
        self.prog.SetDecisionVariableValueInVector(self.s, np.linspace(0.5, 2.0, N), guess)
        self.prog.SetDecisionVariableValueInVector(self.w, np.full(N, 0.5), guess)
        self.prog.SetDecisionVariableValueInVector(self.sigma, np.ones(1), guess)
        res = self._solver.Solve(self.prog, guess, self._options)
        if not res.is_success():  # IPOPT is start-sensitive on near-degenerate instances: a second neutral start
            res = self._solver.Solve(self.prog, np.zeros(self.prog.num_vars()), self._options)
        du = res.GetSolution(self.du)
        s = np.concatenate([[s0], res.GetSolution(self.s)])
        return {"success": res.is_success(), "u0": float(u_prev + du[0]), "du": du, "s": s,
                "w": res.GetSolution(self.w), "sigma": float(res.GetSolution(self.sigma)[0])}
