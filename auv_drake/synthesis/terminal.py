"""Terminal set and cost (paper Lemma 2, eqs. 33–37), convex reformulation.

Decrease condition (35) for the LDI of the *nominal* channel model (δ_CD = 0) over the tightened
box, in continuous time, for ``e = x − x_s`` and ``u − u_s = K_f e``::

    He(P_T (A_j + B_j K_f)) + Q + K_fᵀ R K_f ⪯ 0        for every vertex j,

and the constraint condition (36) ``|c e| ≤ 1`` on ``X_f = {eᵀ P_T e ≤ γ}``. The bilinear
``γ W₁`` of (37) is removed by the change of variables ``S = γ W₁`` (shape of ``X_f``), ``Z = γ W₂``:
multiplying (35) by ``γ`` and a Schur complement give the LMI, linear in ``(S, Z, γ)``::

    [[−He(A_j S + B_j Z), S Q^{1/2}, Zᵀ],
     [Q^{1/2} S,          γ I,       0 ],
     [Z,                  0,         γ R⁻¹]] ⪰ 0,     [[1, c S + d Z], [·, S]] ⪰ 0.

Step 1 maximises ``log det S`` (the volume of ``X_f``, eq. 37) under the decrease condition with the
cost terms replaced by a decay margin (``He(A_j S + B_j Z) + 2εS ⪯ 0``, i.e. ``γ → ∞``); step 2 keeps
``S = shrink · S*`` and minimises ``γ`` (the smallest terminal cost with that set) under (35) itself.
Then ``P_T = γ S⁻¹``, level ``γ``, ``K_f = Z S⁻¹``. Both SDPs are scaled (states by the row
half-widths, input by its bound).

Rows: ``|e_i| ≤ h_i`` with ``h`` the half-widths of the tightened box about its centre, and
``|K_f e| ≤`` the tightened input bound. The set is centred on the channel's nearest steady state
``x_s`` (:func:`nearest_steady_state`); when ``x_s`` is off-centre the level must shrink to
``γ σ²`` (:func:`terminal_level`, the function the online side calls for each ``x_s``), with
``σ = min_i (distance of x_s to the row boundary)/h_i``: the shrunk set lies in the tightened box
(support ``σ h_i`` in row ``i``), and every sub-level set of ``V = eᵀP_T e`` inside the box is
invariant because the decrease (35) holds on the LDI of the whole box, which contains the segment
from ``x_s`` to any ``x`` of the set. Tested in ``tests/test_certificate.py`` (support and sampled
terminal law from the boundary of the shrunk set, per channel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from auv_drake.model.channels import ChannelModel
from auv_drake.synthesis.lmi import bordered_lmi_terms, sym_basis
from auv_drake.synthesis.results import ChannelTube

__all__ = ["TerminalSolution", "solve_terminal", "verify_terminal", "nearest_steady_state", "terminal_level"]


@dataclass(frozen=True)
class TerminalSolution:
    P_T: np.ndarray
    level: float
    K_f: np.ndarray
    half_width: np.ndarray
    input_bound: float
    max_eig: float
    verified: bool


def _decrease_lmis(prog: MathematicalProgram, A: list[np.ndarray], B: list[np.ndarray], q_half: np.ndarray,
                   r: float, basis: list[np.ndarray],
                   s_fixed: np.ndarray | None, zv: np.ndarray, gv: np.ndarray, sv: np.ndarray | None) -> None:
    n = A[0].shape[0]
    size = 2 * n + 1
    for a, b in zip(A, B):
        fs: list[np.ndarray] = []
        variables: list[object] = []
        f0 = np.zeros((size, size))
        if s_fixed is not None:
            top = -(a @ s_fixed + s_fixed @ a.T)
            f0[:n, :n] = top
            f0[:n, n:2 * n] = s_fixed @ q_half
            f0[n:2 * n, :n] = (s_fixed @ q_half).T
        else:
            for e, var in zip(basis, sv):
                m = np.zeros((size, size))
                m[:n, :n] = -(a @ e + e @ a.T)
                m[:n, n:2 * n] = e @ q_half
                m[n:2 * n, :n] = (e @ q_half).T
                fs.append(m)
                variables.append(var)
        for i in range(n):
            m = np.zeros((size, size))
            bi = np.outer(b[:, 0], np.eye(n)[i])
            m[:n, :n] = -(bi + bi.T)
            m[:n, 2 * n] = np.eye(n)[i]
            m[2 * n, :n] = np.eye(n)[i]
            fs.append(m)
            variables.append(zv[i])
        m = np.zeros((size, size))
        m[n:2 * n, n:2 * n] = np.eye(n)
        m[2 * n, 2 * n] = 1.0 / r
        fs.append(m)
        variables.append(gv[0])
        prog.AddLinearMatrixInequalityConstraint([f0] + fs, np.array(variables))


@np.errstate(invalid="ignore", over="ignore", divide="ignore")
def solve_terminal(model: ChannelModel, A: list[np.ndarray], B: list[np.ndarray], Q: np.ndarray, R: float,
                   half_width: np.ndarray, input_bound: float, input_scale: float,
                   shrink: float = 0.9, margin: float = 0.1) -> TerminalSolution | None:
    """Maximum-volume terminal ellipsoid with the smallest terminal cost (module docstring).

    Parameters
    ----------
    model
        The channel (for its dimension).
    A, B
        Nominal LDI vertices (δ_CD = 0) over the tightened box and speed range.
    Q, R
        Stage weights (``R`` on the input, scalar).
    half_width, input_bound
        Row bounds of ``X_f``: ``|e_i| ≤ half_width_i``, ``|K_f e| ≤ input_bound``.
    input_scale
        Input scaling for the SDP (the actuator limit).
    shrink
        Step 2 keeps ``S = shrink · S*``.
    margin
        Decay margin ``ε`` (1/s) of step 1 (``He(A S + B Z) + 2εS ⪯ 0``), which makes step 2 feasible.
    """
    n = model.n
    if np.any(half_width <= 0) or input_bound <= 0:
        return None
    D = np.diag(half_width)
    Dinv = np.diag(1.0 / half_width)
    As = [Dinv @ a @ D for a in A]
    Bs = [Dinv @ b * input_scale for b in B]
    Qs = D @ Q @ D
    Rs = R * input_scale ** 2
    q_half = np.linalg.cholesky(Qs + 1e-12 * np.eye(n))  # Q = L Lᵀ, block S L
    room_u = input_bound / input_scale
    basis = sym_basis(n)
    S1 = _max_volume_shape(As, Bs, basis, room_u, margin)
    if S1 is None:
        return None
    # step 2: S fixed, min γ
    S_fixed = shrink * S1
    prog2 = MathematicalProgram()
    zv2 = prog2.NewContinuousVariables(n, "Z")
    gv2 = prog2.NewContinuousVariables(1, "g")
    _decrease_lmis(prog2, As, Bs, q_half, Rs, basis, S_fixed, zv2, gv2, None)
    fs = [np.zeros((n + 1, n + 1))]
    fs[0][0, 0] = 0.999 * room_u ** 2
    fs[0][1:, 1:] = S_fixed
    for i in range(n):
        m = np.zeros((n + 1, n + 1))
        m[0, 1 + i] = m[1 + i, 0] = 1.0
        fs.append(m)
    prog2.AddLinearMatrixInequalityConstraint(fs, zv2)
    prog2.AddLinearCost(np.array([1.0]), 0.0, gv2)
    res2 = ClarabelSolver().Solve(prog2)
    if not np.all(np.isfinite(res2.GetSolution(gv2))):
        return None
    Zs = res2.GetSolution(zv2).reshape(1, n)
    gamma = float(res2.GetSolution(gv2)[0]) * 1.01
    S = D @ S_fixed @ D
    Z = input_scale * Zs @ D
    P_T = gamma * np.linalg.inv(S)
    K_f = Z @ np.linalg.inv(S)
    ok, worst = verify_terminal(A, B, Q, R, P_T, K_f, gamma, half_width, input_bound)
    if not ok:
        return None
    return TerminalSolution(P_T, gamma, K_f, half_width, input_bound, worst, ok)


def _max_volume_shape(As: list[np.ndarray], Bs: list[np.ndarray], basis: list[np.ndarray], room_u: float,
                      margin: float) -> np.ndarray | None:
    """Step 1 of :func:`solve_terminal` (scaled): the shape ``S*`` of largest ``log det S`` under the
    decrease condition with a decay margin ``ε`` (``He(A_j S + B_j Z) + 2 ε S ⪯ 0``) and the rows.

    Returns ``None`` when the solution is not finite or not positive definite.
    """
    n = As[0].shape[0]
    prog = MathematicalProgram()
    sv = prog.NewContinuousVariables(len(basis), "S")
    zv = prog.NewContinuousVariables(n, "Z")
    eps = margin
    for a, b in zip(As, Bs):
        fs = [np.zeros((n, n))]
        for e in basis:
            fs.append(-(a @ e + e @ a.T + 2 * eps * e))
        for i in range(n):
            bi = np.outer(b[:, 0], np.eye(n)[i])
            fs.append(-(bi + bi.T))
        prog.AddLinearMatrixInequalityConstraint(fs, np.concatenate([sv, zv]))
    _row_constraints(prog, basis, sv, zv, room_u, n)
    S_sym = sum(v * e for v, e in zip(sv, basis))
    prog.AddMaximizeLogDeterminantCost(S_sym)
    res = ClarabelSolver().Solve(prog)
    S1 = sum(c * e for c, e in zip(res.GetSolution(sv), basis))
    if not np.all(np.isfinite(S1)) or np.min(np.linalg.eigvalsh(S1)) <= 0:
        return None
    return S1


def _row_constraints(prog: MathematicalProgram, basis: list[np.ndarray], sv: np.ndarray, zv: np.ndarray,
                     room_u: float, n: int) -> None:
    diag_index = [k for k, e in enumerate(basis) if np.count_nonzero(e) == 1]
    for k in diag_index:
        prog.AddLinearConstraint(sv[k] <= 1.0)
    corner = np.zeros((n + 1, n + 1))
    corner[0, 0] = room_u**2
    fs = [corner, *bordered_lmi_terms(basis, n)]
    prog.AddLinearMatrixInequalityConstraint(fs, np.concatenate([sv, zv]))
    prog.AddLinearMatrixInequalityConstraint([-1e-9 * np.eye(n)] + basis, sv)


def verify_terminal(A: list[np.ndarray], B: list[np.ndarray], Q: np.ndarray, R: float, P_T: np.ndarray,
                    K_f: np.ndarray, level: float, half_width: np.ndarray, input_bound: float,
                    q_margin: float = 0.999) -> tuple[bool, float]:
    """Re-check (35) at every vertex (with ``Q, R`` times ``q_margin``) and (36) on every row.

    Returns whether all hold and the largest normalised eigenvalue of the decrease matrices.
    """
    worst = -np.inf
    for a, b in zip(A, B):
        acl = a + b @ K_f
        m = P_T @ acl + acl.T @ P_T + q_margin * (Q + R * K_f.T @ K_f)
        m = 0.5 * (m + m.T)
        worst = max(worst, np.linalg.eigvalsh(m)[-1] / max(float(np.abs(m).max()), 1e-300))
    shape = level * np.linalg.inv(P_T)
    rows_ok = bool(np.all(np.sqrt(np.diag(shape)) <= half_width * (1 + 1e-9))
                   and np.sqrt(K_f @ shape @ K_f.T)[0, 0] <= input_bound * (1 + 1e-9))
    return bool(worst <= 1e-13 and rows_ok), float(worst)


def nearest_steady_state(model: ChannelModel, x_desired: np.ndarray, weight: np.ndarray,
                         known: np.ndarray | None = None, iterations: int = 5) -> tuple[np.ndarray, float]:
    """The steady state ``(x_s, u_s)`` of the nominal channel closest to ``x_desired`` in the ``weight`` norm.

    Solves ``0 = A x + g(x) + B u + d`` by successive linearisation: at each iterate the steady
    manifold is ``[J, B] (x, u) = −(f(x̄, ū) − J x̄ − B ū)``, and the weighted-nearest point of that
    affine set (in ``x``; ``u`` free) is taken. A one-input, ``n``-state channel has a one-dimensional
    family of steady states, so a speed command ``x_desired`` is generally not one (``docs/design.md`` §8.5).
    """
    n = model.n
    x = np.asarray(x_desired, dtype=float).copy()
    u = 0.0
    w = np.diag(np.asarray(weight, dtype=float)) if np.ndim(weight) == 1 else np.asarray(weight)
    for _ in range(iterations):
        jac = model.jacobian(x)
        c = model.f(x, u, 0.0, known) - jac @ x - model.B[:, 0] * u
        # minimise (x − x_d)' W (x − x_d) s.t. J x + B u = −c  (KKT)
        kkt = np.zeros((2 * n + 1, 2 * n + 1))
        kkt[:n, :n] = 2 * w
        kkt[:n, n + 1:] = jac.T
        kkt[n, n + 1:] = model.B[:, 0]
        kkt[n + 1:, :n] = jac
        kkt[n + 1:, n] = model.B[:, 0]
        kkt[n, n] = 1e-12
        rhs = np.concatenate([2 * w @ x_desired, [0.0], -c])
        sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
        x, u = sol[:n], float(sol[n])
    return x, u


def terminal_level(tube: ChannelTube, x_s: np.ndarray, u_s: float) -> float:
    """Level of the terminal set centred on a steady state ``(x_s, u_s)`` (``docs/design.md`` §8.5).

    ``X_f(x_s) = {x : (x − x_s)ᵀ P_T (x − x_s) ≤ level σ²}`` with
    ``σ = min(min_i dist(x_s,i, tightened row i)/half_width_i, (ū_max,t − |u_s|)/input_bound)``, clipped
    to ``[0, 1]``; every such set lies in the tightened box and is invariant under ``u_s + K_f e``
    (eqs. 35–36; module docstring). Returns 0 when ``x_s`` or ``u_s`` is outside the tightened bounds.

    Parameters
    ----------
    tube
        The channel's synthesis result.
    x_s, u_s
        A steady state of the nominal channel (:func:`nearest_steady_state`).
    """
    t = tube.tightening
    term = tube.terminal
    x_s = np.asarray(x_s, dtype=float)
    dist = np.minimum(x_s - t.state_lower_tightened, t.state_upper_tightened - x_s) / term.half_width
    du = (t.input_max_tightened - abs(float(u_s))) / term.input_bound
    sigma = float(np.clip(min(float(np.min(dist)), du), 0.0, 1.0))
    return term.level * sigma * sigma
