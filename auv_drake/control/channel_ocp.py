"""Per-channel nominal OCP of the tube MPC (SPEC 8.3; paper eqs. 14 and 38), one QP per step.

Channels (SPEC 6, :mod:`auv_drake.model.channels`): surge ``x = u``, input ``F_x``; heading
``x = (v, r)``, input ``δ_r``; depth ``x = (w, q)``, input ``δ_s``.

Prediction model (real-time iteration, SPEC 8.3). The nonlinear channel model
``ẋ = A(ū_k) x + g(x) + B(ū_k) u + d`` (``ū_k`` the scheduled surge speed of stage ``k``, ``d`` the
known terms fed forward from the measurement, :func:`~auv_drake.model.channels.channel_known_term`)
is linearised at every stage along the *shifted previous nominal plan* ``(x̂_k, û_k)`` (stage 0 at
the current nominal state), and the affine model ``ẋ = J_k x + B_k u + c_k`` is discretised over
``T`` with the input held: ``[A_d, B_d, c_d]`` is the top block row of ``exp([[J, B, c], 0] T)``,
evaluated by a fifth-order Taylor series batched over the stages (error ``(‖J‖T)⁶/720 < 1e-8``
on REMUS; one ``scipy.linalg.expm`` per stage would cost ≈ 10–20 µs each). The next nominal state is the QP's own
prediction ``x̄_1`` — the same model the QP used (SPEC 8, details that decide).

Decision variables: the input increments ``Δū_k = ū_k − ū_{k−1}``, ``k = 0 … N−1`` (``ū_{−1}`` the
previous nominal input), plus one slack ``σ ≥ 0``. Condensed: ``x̄_k = x_free,k + G_k Δ``.
Cost (SPEC 8.3)::

    Σ_{k=1}^{N−1} ‖x̄_k − x_d‖²_Q + R Σ_k Δū_k² + ‖x̄_N − x_s‖²_{P_T} + ρ_σ σ

Hard rows: ``x_lo,k ≤ x̄_k ≤ x_hi,k`` (k = 1 … N), ``|ū_k| ≤ u_max,k``, ``|Δū_k| ≤ Δu_max,k``,
with the per-stage bounds of the mode:

- ``nominal``: the original boxes (the ``mpc`` baseline and the start-up mode);
- ``rigid``: the offline tightening of eq. (11)/(14) (:class:`~auv_drake.synthesis.results.Tightening`);
- ``flexible``: eq. (38) as the fast QP of SPEC 8 — row ``j`` at stage ``k`` tightened by
  ``c_j s_k`` with ``s_{k+1} = ρ s_k + w̃(s_k)`` the smallest tube (precomputed
  ``TubeTable.row_tightening`` when ``s_0 = 0``, else the scalar recursion from ``s_0``).
  ``s`` is in rigid-tube units (``s = 1`` is Ω) and ``TubeTable.a[i]`` multiplies ``s^{i+1}``.

Soft terminal constraint (exact penalty): ``x̄_N − x_s ∈ X_f = {z : z'P_T z ≤ level}`` is replaced
by the polytope inscribed in it — with ``P_T = LL'`` and unit normals ``a_i`` (``terminal_facets``
of them, 2 for a scalar channel), ``a_i' L'(x̄_N − x_s) ≤ √level cos(π/m) + σ`` — and the slack is
priced linearly (``terminal_penalty``), which is exact whenever the penalty exceeds the constraint's
multiplier and keeps the QP feasible when the terminal set is out of reach (e.g. surge at start-up).
``x_s`` is the steady state of the terminal-stage model nearest to ``x_d`` in the ``Q`` metric
(SPEC 7.5: the speed command of a one-input channel is generally not an equilibrium).

Solvers (issue 6, ``docs/performance.md``): first the exact active-set warm start
(:mod:`auv_drake.control.active_set`: the previous step's active set solved as an
equality-constrained QP by Drake's ``EqConstrainedQP`` and accepted only under the full KKT test;
it hits on ≈ 99.5 % of the closed-loop steps); then the configured primary (Clarabel) and fallback
(OSQP, iteration cap); a returned point violating a hard row by more than 1e-5 (scaled) also
triggers the next solver. If all fail the caller gets ``success = False`` and the shifted previous
plan (the recursive-feasibility candidate) with its predicted state, and the ``fallbacks`` counter
increases. The program is built once; each step updates the cost in place (shared with the warm
start's programs) and writes the rows into the program's constraints only when the regular
solvers run.

Memory (Drake discrete state): ``[plan_x ((N+1)·n), plan_u (N), active set (one ±1/0 per QP row:
n·N states, facets, N inputs, N+1 box), valid (1)]`` (:meth:`ChannelOcp.get_memory`). Everything
else is deterministic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from auv_drake.control.active_set import ActiveSetWarmStart
from auv_drake.control.config import ChannelMpcConfig
from auv_drake.model.channels import CHANNEL_STATES, channel_model
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.synthesis.results import ChannelTube, TubeTable

__all__ = ["ChannelOcp", "ChannelSolution", "MODES", "flexible_levels", "LinearisedModel"]

MODES = ("nominal", "rigid", "flexible")


def flexible_levels(table: TubeTable, s0: float, steps: int) -> np.ndarray:
    """Smallest flexible tube ``s_0 … s_steps`` of eqs. (38)–(39): ``s_{k+1} = ρ s_k + w̃(s_k)``.

    ``w̃(s) = sqrt(c_δu) c_w + Σ_i a_i s^{i+1}`` (``a`` as stored in the table, ``a_i ≥ 0``).
    """
    const = float(np.sqrt(table.c_delta_u) * table.c_w)
    coeffs = tuple(float(v) for v in np.asarray(table.a, float))
    return np.array(_tube_recursion(float(table.rho), const, coeffs, float(s0), steps))


def _tube_recursion(rho: float, const: float, coeffs: tuple[float, ...], s0: float, steps: int) -> list[float]:
    """``s_0 … s_steps`` of ``s_{k+1} = ρ s_k + const + Σ_i a_i s_k^{i+1}`` (eq. 39), plain floats."""
    out = [0.0] * (steps + 1)
    s = s0
    for k in range(steps + 1):
        out[k] = s
        alpha = 0.0
        power = s
        for coeff in coeffs:
            alpha += coeff * power
            power *= s
        s = rho * s + const + alpha
    return out


@dataclass
class LinearisedModel:
    """The affine discrete prediction model of one step: ``x_{k+1} = A_k x_k + B_k u_k + c_k``."""

    A: np.ndarray  # (N, n, n)
    B: np.ndarray  # (N, n)
    c: np.ndarray  # (N, n)


@dataclass
class ChannelSolution:
    """Result of one channel step."""

    u0: float
    plan_u: np.ndarray
    plan_x: np.ndarray
    success: bool
    solver: str
    slack: float
    x_s: np.ndarray
    s: np.ndarray
    times: dict[str, float] = field(default_factory=dict)


class ChannelOcp:
    """The nominal OCP of one channel (SPEC 8.3), built once, updated in place each step.

    Parameters
    ----------
    name
        ``"surge"``, ``"heading"`` or ``"depth"``.
    vehicle
        Coefficients (the controller model uses ``δ_CD = 0``).
    tube
        Offline data of the channel (bounds, tightening, terminal set, tube table). For the
        ``nominal`` mode only the original bounds and the terminal set are used.
    config
        Weights, horizon, penalty and solver settings.
    period
        Control period ``T`` (s).
    """

    def __init__(self, name: str, vehicle: VehicleParameters, tube: ChannelTube,
                 config: ChannelMpcConfig, period: float) -> None:
        if name not in CHANNEL_STATES:
            raise ValueError(f"unknown channel {name!r}")
        self.name = name
        self.tube = tube
        self.config = config
        self.period = float(period)
        self.model = channel_model(vehicle, name, 1.0)
        n = self.model.n
        self.n = n
        N = config.horizon
        self.horizon = N
        q = np.asarray(config.Q, float)
        if q.size != n:
            raise ValueError(f"controllers.{name}.Q: expected {n} values, got {q.size}")
        self._Q = q
        self._R = float(config.R_increment)
        self._P = np.asarray(tube.terminal.P_T, float).reshape(n, n) * config.terminal_weight_scale
        self._level = float(tube.terminal.level)
        # terminal facets in z = x_N − x_s: F z ≤ f
        L = np.linalg.cholesky(np.asarray(tube.terminal.P_T, float).reshape(n, n))
        if n == 1:
            normals = np.array([[1.0], [-1.0]])
            dist = np.sqrt(self._level)
        else:
            m = max(3, int(config.terminal_facets))
            ang = 2 * np.pi * np.arange(m) / m
            normals = np.stack([np.cos(ang), np.sin(ang)], axis=1)
            dist = np.sqrt(self._level) * np.cos(np.pi / m)
        self._F = normals @ L.T
        self._f = np.full(self._F.shape[0], dist)
        # bounds
        tt = tube.tightening
        self._x_lo = np.asarray(tt.state_lower, float).reshape(n)
        self._x_hi = np.asarray(tt.state_upper, float).reshape(n)
        self._x_lo_t = np.asarray(tt.state_lower_tightened, float).reshape(n)
        self._x_hi_t = np.asarray(tt.state_upper_tightened, float).reshape(n)
        self._u_max, self._u_max_t = float(tt.input_max), float(tt.input_max_tightened)
        self._du_max, self._du_max_t = float(tt.rate_max), float(tt.rate_max_tightened)
        self._table = tube.tube_table
        self.base_bounds = (self._x_lo, self._x_hi, self._u_max, self._du_max)
        N_ = config.horizon
        self._fixed_bounds = {
            "nominal": (np.tile(self._x_lo, (N_ + 1, 1)), np.tile(self._x_hi, (N_ + 1, 1)),
                        np.full(N_, self._u_max), np.full(N_, self._du_max)),
            "rigid": (np.tile(self._x_lo_t, (N_ + 1, 1)), np.tile(self._x_hi_t, (N_ + 1, 1)),
                      np.full(N_, self._u_max_t), np.full(N_, self._du_max_t)),
        }
        for arrays in self._fixed_bounds.values():
            for a in arrays:
                a.setflags(write=False)
        self._s_fixed = {"nominal": np.zeros(N_ + 1), "rigid": np.ones(N_ + 1)}
        # constant matrices
        self._C = np.tril(np.ones((N, N)))
        self._diag = np.arange(N)
        self._eye_n = np.eye(n)
        self._mass_inv = self.model.mass_inverse
        self._lin_per_speed = self.model.linear_per_speed
        self._b_per_speed2 = self.model.B_per_speed2[:, 0]
        self._b_surge = self.model.B[:, 0]
        self._quad = tuple(float(v) for v in self.model._quad)
        self._lin_per_speed_T = self._lin_per_speed * self.period
        self._mass_inv_T = self._mass_inv * self.period
        self._b_per_speed2_T = self._b_per_speed2 * self.period
        if name != "surge":  # q(x) = C [x0|x0|, x1|x1|] (+ depth's m z_g terms)
            qv = self._quad
            self._quad_matrix = np.array([[qv[0], qv[1]], [qv[2], qv[3]]])
        # --- the program, built once: variables (Δ_0 … Δ_{N−1}, σ)
        prog = MathematicalProgram()
        self._vars = prog.NewContinuousVariables(N + 1, f"{name}_du")
        nv = N + 1
        self._diag_nv = np.arange(nv)
        self._cost = prog.AddQuadraticCost(np.eye(nv), np.zeros(nv), self._vars, is_convex=True)
        m_f = self._F.shape[0]
        n_rows = n * N + m_f
        self._n_rows = n_rows
        # every row of the QP, stacked (the active-set test and the fallback solvers read them):
        # [state rows k = 1..N (n·N) | terminal facets (m_f) | inputs ū_k (N) | box Δ_k, σ (N+1)]
        m_all = n_rows + N + nv
        self._m_all = m_all
        self._A_all = np.zeros((m_all, nv))
        self._A_all[n * N:n_rows, N] = -1.0
        self._A_all[n_rows:n_rows + N, :N] = self._C
        self._A_all[n_rows + N:, :] = np.eye(nv)
        self._lo_all = np.full(m_all, -np.inf)
        self._hi_all = np.full(m_all, np.inf)
        self._hi_all[-1] = np.inf
        self._lo_all[-1] = 0.0
        self._A_rows = self._A_all[:n_rows]  # view
        self._lb_rows = self._lo_all[:n_rows]
        self._ub_rows = self._hi_all[:n_rows]
        self._rows = prog.AddLinearConstraint(self._A_all[:n_rows + N], self._lo_all[:n_rows + N],
                                              self._hi_all[:n_rows + N], self._vars)
        self._box = prog.AddBoundingBoxConstraint(np.zeros(nv), np.zeros(nv), self._vars)
        self.prog = prog
        self._osqp, self._clarabel = OsqpSolver(), ClarabelSolver()
        sc = config.solver
        self._osqp_options = SolverOptions()
        for key, value in (("max_iter", sc.osqp_max_iter), ("eps_abs", sc.osqp_eps), ("eps_rel", sc.osqp_eps),
                           ("polishing", int(sc.osqp_polishing)), ("verbose", 0)):
            self._osqp_options.SetOption(self._osqp.solver_id(), key, value)
        self._clarabel_options = SolverOptions()
        # warm start; default guess "σ = 0 only"; the equality programs get a unit curvature on σ
        # (irrelevant wherever σ ≥ 0 is active, and rejected by the KKT test elsewhere), because
        # the cost's 1e-8 makes the KKT system too ill-conditioned for an exact σ = 0 row
        sigma_only = np.zeros(m_all)
        sigma_only[-1] = -1.0
        reg = np.zeros(nv)
        reg[N] = 1.0
        self._warm = (ActiveSetWarmStart(self._cost, self._vars, m_all, default_active=sigma_only, regularise=reg)
                      if sc.active_set else None)
        if self._warm is not None:
            self._warm.set_constant_default(np.eye(1, nv, N), np.zeros(1))  # σ = 0
        # condensing buffer: Z_k = [M_k; I] so that M_{k+1} = [A_k | add_k] Z_k is one product
        self._Z = np.zeros((N + 1, n + N + 1, N + 1))
        self._Z[:, n:, :] = np.eye(N + 1)
        self._A_aug = np.empty((N, n, n + N + 1))
        # row scales: feasibility tolerances of the re-check (1e-5) and of the KKT test (1e-9)
        x_scale = np.maximum(np.abs(self._x_hi), np.abs(self._x_lo))
        self._scale_all = np.concatenate([np.tile(x_scale, N), np.full(m_f, max(dist, 1e-9)),
                                          np.full(N, max(self._u_max, 1e-9)), np.full(N, max(self._du_max, 1e-9)),
                                          [1.0]])
        self._row_scale = self._scale_all[:n_rows]
        # stage weights of the cost as one stacked least-squares matrix: rows sqrt(Q) x_k (k = 1..N−1)
        # and L_P' x_N (P = L_P L_P'), so H = 2 (W'W + R I) with W = S G
        self._sqrt_q = np.sqrt(self._Q)
        self._q_list = self._Q.tolist()
        self._sqrt_q_col = self._sqrt_q[None, :, None]
        self._H_base = np.diag(np.concatenate([np.full(N, 2.0 * self._R), [1e-8]]))
        self._b_base = np.zeros(N + 1)
        self._b_base[N] = config.terminal_penalty
        self._row_coeff = np.asarray(self._table.row_coefficients, float)
        self._table_rows = np.asarray(self._table.row_tightening, float)
        self._table_s = np.asarray(self._table.s, float)
        c_row = self._row_coeff
        room_x = 0.5 * (self._x_hi - self._x_lo)
        with np.errstate(divide="ignore"):
            lim_x = np.where(c_row[:n] > 0, room_x / np.where(c_row[:n] > 0, c_row[:n], 1.0), np.inf)
            lim_u = [self._u_max / c_row[n] if c_row[n] > 0 else np.inf,
                     self._du_max / c_row[n + 1] if c_row[n + 1] > 0 else np.inf]
        # flexible rows stay non-empty iff s_k ≤ these (x over k = 0..N, inputs over k < N)
        self._s_limit = (float(np.min(lim_x)), float(min(lim_u)))
        self._flex = (float(self._table.rho), float(np.sqrt(self._table.c_delta_u) * self._table.c_w),
                      tuple(float(v) for v in np.asarray(self._table.a, float)))
        w_p, v_p = np.linalg.eigh(0.5 * (self._P + self._P.T))
        self._LPt = np.sqrt(np.maximum(w_p, 0.0))[:, None] * v_p.T  # L_P' with L_P L_P' = P
        # increment mask of the condensing recursion: column j of G gets B_k for j ≤ k
        self._mask = np.tril(np.ones((N, N)))  # mask[k, j] = 1 if j ≤ k
        self._fixed_ok = {m: bool(np.all(b[0] <= b[1]) and np.all(b[2] >= 0) and np.all(b[3] >= 0))
                          for m, b in self._fixed_bounds.items()}
        self._zeros_n = np.zeros(n)
        self._zeros_n.setflags(write=False)
        # memory
        self._plan_x = np.zeros((N + 1, n))
        self._plan_u = np.zeros(N)
        self._valid = False
        # counters
        self.solves = 0
        self.qp_failures = 0
        self.secondary_solves = 0
        self.fallbacks = 0
        self.empty_bounds = 0
        self.warm_hits = 0
        self.last: ChannelSolution | None = None
        self.last_condensed: tuple | None = None  # (xf, G, x_s, u_prev, x_d) of the last solve

    # ------------------------------------------------------------------ memory
    @property
    def memory_size(self) -> int:
        return (self.horizon + 1) * self.n + self.horizon + self._m_all + 1

    def get_memory(self) -> np.ndarray:
        """``[plan_x ((N+1)·n), plan_u (N), active set (rows of the QP, ±1/0), valid]``.

        The active set of the last solution is the warm start of the next step
        (:mod:`auv_drake.control.active_set`); keeping it in the memory keeps the step a
        deterministic function of (memory, inputs).
        """
        active = self._warm.get_memory() if self._warm is not None else np.zeros(self._m_all)
        return np.concatenate([self._plan_x.reshape(-1), self._plan_u, active, [1.0 if self._valid else 0.0]])

    def set_memory(self, memory: np.ndarray) -> None:
        m = np.asarray(memory, float)
        k = (self.horizon + 1) * self.n
        self._plan_x = m[:k].reshape(self.horizon + 1, self.n).copy()
        self._plan_u = m[k:k + self.horizon].copy()
        if self._warm is not None:
            self._warm.set_memory(m[k + self.horizon:k + self.horizon + self._m_all])
        self._valid = bool(m[-1] > 0.5)

    def reset(self, x0: np.ndarray, u_prev: float) -> None:
        """Forget the plan: the next linearisation is about ``(x0, u_prev)`` held."""
        self._plan_x = np.tile(np.asarray(x0, float).reshape(self.n), (self.horizon + 1, 1))
        self._plan_u = np.full(self.horizon, float(u_prev))
        self._valid = True

    # ------------------------------------------------------------------ model
    def linearise(self, x_hat: np.ndarray, u_hat: np.ndarray, speeds: np.ndarray,
                  known: np.ndarray) -> LinearisedModel:
        """Batched affine ZOH model of every stage about ``(x̂_k, û_k)`` at speeds ``ū_k``.

        With ``J = A(ū) + ∂g/∂x`` and ``g`` homogeneous quadratic (``∂g/∂x·x = 2g``), the affine
        term ``c = f(x̂, û) − J x̂ − B û`` is ``known − g(x̂)``. ``[A_d, B_d, c_d]`` is the top block
        row of ``exp([[J, B, c], 0] T)`` to fifth order: with ``X = JT``, ``Γ = Σ_{i≤4} X^i/(i+1)!``
        (Horner), ``A_d = I + XΓ`` and ``[B_d, c_d] = Γ [B, c] T``.
        """
        N, n, T = self.horizon, self.n, self.period
        a = np.abs(x_hat)
        if self.name == "surge":
            (x_uu,) = self._quad
            k = x_uu * self._mass_inv[0, 0]
            X = ((2.0 * k * T) * a)[:, :, None]  # (N, 1, 1)
            y = np.empty((N, 1, 2))
            y[:, 0, 0] = self._b_surge[0] * T
            y[:, 0, 1] = (known[0] - k * (x_hat[:, 0] * a[:, 0])) * T
            # scalar series, elementwise
            G1 = 1.0 + X * (1.0 / 2.0 + X * (1.0 / 6.0 + X * (1.0 / 24.0 + X * (1.0 / 120.0))))
            A = 1.0 + X * G1
            By = G1 * y
            return LinearisedModel(A=A, B=By[:, :, 0], c=By[:, :, 1])
        dq = self._quad_matrix[None, :, :] * (2.0 * a)[:, None, :]
        q = (x_hat * a) @ self._quad_matrix.T
        if self.name == "depth":  # own-channel Coriolis m z_g (q², −w q)
            mzg = self._quad[4]
            w, qq = x_hat[:, 0], x_hat[:, 1]
            q[:, 0] += mzg * qq * qq
            q[:, 1] -= mzg * w * qq
            dq[:, 0, 1] += 2.0 * mzg * qq
            dq[:, 1, 0] -= mzg * qq
            dq[:, 1, 1] -= mzg * w
        X = speeds[:, None, None] * self._lin_per_speed_T + self._mass_inv_T @ dq  # J T
        y = np.empty((N, n, 2))
        y[:, :, 0] = (speeds * speeds)[:, None] * self._b_per_speed2_T
        y[:, :, 1] = known * T - q @ self._mass_inv_T.T
        eye = self._eye_n
        P = eye + X * (1.0 / 5.0)
        P = eye + (X @ P) * (1.0 / 4.0)
        P = eye + (X @ P) * (1.0 / 3.0)
        P = eye + (X @ P) * (1.0 / 2.0)
        A = X @ P
        A += eye
        By = P @ y
        return LinearisedModel(A=A, B=By[:, :, 0], c=By[:, :, 1])

    def steady_state(self, x_d: np.ndarray, model: LinearisedModel, u_lim: float) -> np.ndarray:
        """Steady state ``x_s`` of the terminal-stage discrete model nearest ``x_d`` (Q metric)."""
        if self.n == 1:
            a = 1.0 - float(model.A[-1, 0, 0])
            if abs(a) < 1e-12:
                return x_d.copy()
            d0, e0 = float(model.B[-1, 0]) / a, float(model.c[-1, 0]) / a
            denom = d0 * self._Q[0] * d0
            if not np.isfinite(denom) or denom < 1e-14:
                return x_d.copy()
            u = min(max(d0 * self._Q[0] * (float(x_d[0]) - e0) / denom, -u_lim), u_lim)
            return np.array([d0 * u + e0])
        (a00, a01), (a10, a11) = model.A[-1].tolist()
        b0, b1 = model.B[-1].tolist()
        c0, c1 = model.c[-1].tolist()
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

    def _relaxed_state_bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State bounds of the ``nominal`` OCP when it starts from a measured state outside the box.

        The nominal MPC (the ``mpc`` baseline and the start-up mode) runs from the *measured*
        state, which disturbances and model error can push outside the state box (e.g. surge above
        1.2 m/s with 30 % less drag than modelled). Hard box rows are then infeasible at the first
        stages, and the shifted-plan fallback holds the input — on REMUS the vehicle then kept
        accelerating (campaign finding). Instead, each violated bound is relaxed to the measured
        value plus 5 % of the box width, on every stage: the problem stays feasible, the tracking
        cost pulls the state back, and the bound returns to the box as soon as the measurement does.
        """
        margin = 0.05 * (self._x_hi - self._x_lo)
        x_hi = np.maximum(self._x_hi, x0 + margin)
        x_lo = np.minimum(self._x_lo, x0 - margin)
        N = self.horizon
        return np.tile(x_lo, (N + 1, 1)), np.tile(x_hi, (N + 1, 1))

    def _flexible_levels(self, s0: float) -> np.ndarray:
        """:func:`flexible_levels` of this channel's table with plain floats (same numbers)."""
        rho, const, coeffs = self._flex
        return np.array(_tube_recursion(rho, const, coeffs, float(s0), self.horizon))

    def bounds(self, mode: str, s0: float = 0.0, x0: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-stage ``(x_lo (N+1, n), x_hi, u_max (N), du_max (N), s (N+1))`` of ``mode``.

        ``x0``: the initial state; in ``nominal`` mode a state outside the box relaxes the
        violated bounds (:meth:`_relaxed_state_bounds`).
        """
        N, n = self.horizon, self.n
        s = np.zeros(N + 1)
        if mode == "nominal":
            x_lo, x_hi, u_max, du_max = self._fixed_bounds["nominal"]
            if x0 is not None and (np.any(x0 > self._x_hi) or np.any(x0 < self._x_lo)):
                x_lo, x_hi = self._relaxed_state_bounds(np.asarray(x0, float).reshape(n))
        elif mode == "rigid":
            x_lo, x_hi, u_max, du_max = self._fixed_bounds["rigid"]
            s[:] = 1.0
        elif mode == "flexible":
            rows = self._table_rows
            if s0 == 0.0 and rows.shape[0] >= N + 1:
                tight = rows[:N + 1]
                s = self._table_s[:N + 1].copy()
            else:
                s = self._flexible_levels(s0)
                tight = s[:, None] * self._row_coeff[None, :]
            x_lo = self._x_lo[None, :] + tight[:, :n]
            x_hi = self._x_hi[None, :] - tight[:, :n]
            u_max = self._u_max - tight[:N, n]
            du_max = self._du_max - tight[:N, n + 1]
        else:
            raise ValueError(f"unknown mode {mode!r} (modes: {', '.join(MODES)})")
        return x_lo, x_hi, u_max, du_max, s

    # ------------------------------------------------------------------ step
    def solve(self, x0: np.ndarray, u_prev: float, x_d: np.ndarray, speeds: np.ndarray | float,
              known: np.ndarray | None = None, mode: str = "nominal", s0: float = 0.0,
              shift: bool = True, feedback: float = 0.0, applied_prev: float | None = None
              ) -> ChannelSolution:
        """Solve the channel OCP from ``x̄_0 = x0`` and update the plan (memory).

        Parameters
        ----------
        x0
            Initial nominal state (the measured state in ``nominal`` mode).
        u_prev
            ``ū_{k−1}``, the previous nominal input.
        x_d
            Channel part of the LMPC command ``v_d``.
        speeds
            Scheduled surge speed per stage (N,) or one value (ignored by surge).
        known
            Known-term acceleration (n,) held over the horizon, or ``None``.
        mode
            ``nominal``, ``rigid`` or ``flexible``.
        s0
            Initial flexible tube level (rigid-tube units).
        shift
            Linearise along the *shifted* previous plan (a new step) or along the plan itself (an
            SQP re-iteration within the step).
        feedback, applied_prev
            With ``applied_prev`` (the input actually applied at the previous step, ``τ_{k−1}``)
            the stage-0 input and rate rows are imposed *exactly on the actual input*
            ``τ_k = ū_0 + feedback`` (``feedback = K z_k``, known at this step):
            ``|τ_k| ≤ u_max`` and ``|τ_k − τ_{k−1}| ≤ Δu_max`` (original bounds), instead of the
            tightened nominal rows — the actual input then never violates them when the QP is
            feasible. The shifted candidate of the previous solution still satisfies these rows
            whenever ``z_k`` is in the tube and ``|KΔz| ≤ ē``, so recursive feasibility is kept.
        """
        t0 = time.perf_counter()
        x0, x_d, speeds, known, x_hat, u_hat = self._begin(x0, u_prev, x_d, speeds, known, shift)
        model = self.linearise(x_hat, u_hat, speeds, known)
        t1 = time.perf_counter()
        M = self._condense(model, x0, u_prev, self._A_aug, self._Z)
        return self._finish(t1 - t0, t1, model, M, x0, u_prev, x_d, mode, s0, feedback, applied_prev)

    def _begin(self, x0, u_prev, x_d, speeds, known, shift):
        """Normalised inputs and the linearisation point (the shifted plan, or the plan itself)."""
        N, n = self.horizon, self.n
        x0 = np.asarray(x0, float).reshape(n)
        x_d = np.asarray(x_d, float).reshape(n)
        if np.ndim(speeds) == 0:
            speeds = np.full(N, float(speeds))
        else:
            speeds = np.asarray(speeds, float).reshape(N)
        known = self._zeros_n if known is None else np.asarray(known, float).reshape(n)
        if not self._valid:
            self.reset(x0, u_prev)
        px, pu = self._plan_x, self._plan_u
        x_hat = np.empty((N, n))
        x_hat[0] = x0
        u_hat = np.empty(N)
        if shift:
            x_hat[1:] = px[2:N + 1]
            u_hat[:N - 1] = pu[1:]
            u_hat[N - 1] = pu[N - 1]
        else:
            x_hat[1:] = px[1:N]
            u_hat[:] = pu
        return x0, x_d, speeds, known, x_hat, u_hat

    def _condense(self, model: LinearisedModel, x0: np.ndarray, u_prev: float, A_aug: np.ndarray,
                  Z: np.ndarray) -> np.ndarray:
        """``M_k = [x_free,k | G_k]`` (N+1, n, 1+N): ``x_k = x_free,k + G_k Δ``, ``M_0 = [x0 | 0]``,
        ``M_{k+1} = A_k M_k + [B_k u_prev + c_k | B_k mask_k]``, one product per stage on ``[M_k; I]``."""
        N, n = self.horizon, self.n
        B_d = model.B
        A_aug[:, :, :n] = model.A
        A_aug[:, :, n] = B_d * u_prev + model.c
        np.multiply(B_d[:, :, None], self._mask[:, None, :], out=A_aug[:, :, n + 1:])
        Z[0, :n] = 0.0
        Z[0, :n, 0] = x0
        for k in range(N):
            np.matmul(A_aug[k], Z[k], out=Z[k + 1, :n])
        return Z[:, :n, :]

    def _finish(self, lin_time: float, t1: float, model: LinearisedModel, M: np.ndarray, x0: np.ndarray,
                u_prev: float, x_d: np.ndarray, mode: str, s0: float, feedback: float,
                applied_prev: float | None) -> ChannelSolution:
        """Bounds, cost, rows, solve, plan and memory update from the condensed prediction ``M``."""
        N, n = self.horizon, self.n
        xf = M[:, :, 0]
        G = M[:, :, 1:]
        if mode == "nominal" or mode == "rigid":
            x_lo, x_hi, u_max, du_max = self._fixed_bounds[mode]
            s = self._s_fixed[mode]
            ok = self._fixed_ok[mode]
            if mode == "nominal" and (np.any(x0 > self._x_hi) or np.any(x0 < self._x_lo)):
                x_lo, x_hi = self._relaxed_state_bounds(x0)
        else:
            x_lo, x_hi, u_max, du_max, s = self.bounds(mode, s0)
            ok = float(s.max()) <= self._s_limit[0] and float(s[:N].max()) <= self._s_limit[1]
        u_m0 = float(u_max[-1])
        x_s = self.steady_state(x_d, model, u_m0)
        # cost: stacked weighted rows K = [sqrt(Q) M_1; …; sqrt(Q) M_{N−1}; L_P' M_N] whose first
        # column, minus the weighted targets, is the residual e and whose other columns are W;
        # then K'K = [[e'e, e'W], [W'e, W'W]], H = 2 (W'W + R I), b = 2 W'e
        K = np.empty((n * N, N + 1))
        Mw = M[1:N] * self._sqrt_q_col
        Mw[:, :, 0] -= self._sqrt_q * x_d
        K[:n * (N - 1)] = Mw.reshape(n * (N - 1), N + 1)
        np.matmul(self._LPt, M[N], out=K[n * (N - 1):])
        K[n * (N - 1):, 0] -= self._LPt @ x_s
        gram = K.T @ K
        H = self._H_base.copy()  # 2R on the increments' diagonal, 1e-8 on σ
        H[:N, :N] += 2.0 * gram[1:, 1:]
        b = self._b_base.copy()  # the terminal penalty on σ
        np.multiply(gram[1:, 0], 2.0, out=b[:N])
        # rows (one stacked array): states k = 1..N, terminal facets, inputs, box
        A_all, lo, hi = self._A_all, self._lo_all, self._hi_all
        nN = n * N
        A_all[:nN, :N] = G[1:].reshape(nN, N)
        A_all[nN:self._n_rows, :N] = self._F @ G[N]
        lo[:nN] = (x_lo[1:] - xf[1:]).reshape(-1)
        hi[:nN] = (x_hi[1:] - xf[1:]).reshape(-1)
        hi[nN:self._n_rows] = self._f - self._F @ (xf[N] - x_s)
        r0 = self._n_rows
        lo[r0:r0 + N] = -u_max - u_prev
        hi[r0:r0 + N] = u_max - u_prev
        lo[r0 + N:r0 + 2 * N] = -du_max
        hi[r0 + N:r0 + 2 * N] = du_max
        if applied_prev is not None:  # exact stage-0 rows on the actual input τ_k = ū_0 + feedback
            fb = float(feedback)
            lo[r0] = -self._u_max - fb - u_prev
            hi[r0] = self._u_max - fb - u_prev
            lo[r0 + N] = applied_prev - self._du_max - fb - u_prev
            hi[r0 + N] = applied_prev + self._du_max - fb - u_prev
            ok = ok and lo[r0] <= hi[r0] and lo[r0 + N] <= hi[r0 + N]
        self.last_condensed = (np.ascontiguousarray(xf), np.ascontiguousarray(G), x_s, u_prev, x_d)
        t2 = time.perf_counter()
        self._cost.evaluator().UpdateCoefficients(H, b)
        t3 = time.perf_counter()
        self.solves += 1
        sol, solver = None, "none"
        if not ok:
            self.qp_failures += 1  # the tightened set is empty: infeasible without asking a solver
            self.empty_bounds += 1
        else:
            if self._warm is not None:
                sol = self._warm.solve(H, b, A_all, lo, hi, self._scale_all)
                if sol is not None:
                    solver = "active_set"
                    self.warm_hits += 1
            if sol is None:
                sol, solver = self._run_solvers(H, b)
        t4 = time.perf_counter()
        if sol is None:
            self.fallbacks += 1
            # shifted previous plan, projected stage by stage onto the mode's input and rate
            # bounds (so that repeated fallbacks walk the input back into the feasible set)
            target = np.concatenate([self._plan_u[1:], self._plan_u[-1:]])
            plan_u = np.empty(N)
            last = u_prev
            for k in range(N):
                lo_k, hi_k = float(lo[r0 + k] + u_prev), float(hi[r0 + k] + u_prev)
                step_lo, step_hi = float(lo[r0 + N + k]), float(hi[r0 + N + k])
                value = min(max(target[k], lo_k), hi_k) if lo_k <= hi_k else 0.5 * (lo_k + hi_k)
                value = min(max(value, last + step_lo), last + step_hi) if step_lo <= step_hi else last
                last = value
                plan_u[k] = last
            dv = np.diff(np.concatenate([[u_prev], plan_u]))
            slack = np.nan
            success = False
        else:
            dv = sol[:N]
            plan_u = dv.cumsum()
            plan_u += u_prev
            slack = float(sol[N])
            success = True
        plan_x = xf + G @ dv
        self._plan_x = plan_x
        self._plan_u = plan_u
        self._valid = True
        t5 = time.perf_counter()
        result = ChannelSolution(
            u0=float(plan_u[0]), plan_u=plan_u, plan_x=plan_x, success=success, solver=solver,
            slack=slack, x_s=x_s, s=s,
            times={"linearise": lin_time, "condense": t2 - t1, "update": t3 - t2, "solve": t4 - t3,
                   "total": lin_time + (t5 - t1)})
        self.last = result
        return result

    def _check(self, z: np.ndarray) -> bool:
        """A returned point satisfies every hard row to 1e-5 (scaled by the row's size)."""
        if not np.all(np.isfinite(z)):
            return False
        r = self._A_all @ z
        viol = np.maximum(self._lo_all - r, r - self._hi_all) / self._scale_all
        return bool(np.max(viol) <= 1e-5)

    def _run_solvers(self, H: np.ndarray, b: np.ndarray) -> tuple[np.ndarray | None, str]:
        """The regular solvers (the warm start missed): write the rows into the program, solve."""
        m = self._n_rows + self.horizon
        self._rows.evaluator().UpdateCoefficients(self._A_all[:m], self._lo_all[:m], self._hi_all[:m])
        self._box.evaluator().set_bounds(self._lo_all[m:], self._hi_all[m:])
        sc = self.config.solver
        order = [sc.primary] + ([sc.fallback] if sc.fallback not in ("none", sc.primary) else [])
        for i, name in enumerate(order):
            if name == "osqp":
                res = self._osqp.Solve(self.prog, None, self._osqp_options)
            else:
                res = self._clarabel.Solve(self.prog, None, self._clarabel_options)
            if res.is_success():
                z = res.get_x_val()
                if self._check(z):
                    if i > 0:
                        self.secondary_solves += 1
                    if self._warm is not None:  # remember its active set; exact polish if KKT holds
                        z = self._warm.observe(z, H, b, self._A_all, self._lo_all, self._hi_all,
                                               self._scale_all)
                    return z, name
            if i == 0:
                self.qp_failures += 1
        return None, "none"

