"""Feedback and RPI-set SDPs (paper Lemma 1, eqs. 31–32, corrected: ``docs/design.md`` §8.2).

Both forms solve, at a fixed decay ``λ``, in *scaled* coordinates (states by their box, the input
by its limit: unscaled, solvers report success on inaccurate answers) and with ``X = P⁻¹``, ``Y = K X``::

    min τ  s.t.  [[He(A_j X + B_j Y) + λ X, B_ω],
                  [B_ωᵀ,                  −diag(μ)]] ⪯ 0          (eq. 31, per vertex j)
                 Σ μ_i ≤ λ,   X_ii ≤ τ ρ_i²,   [[τ ρ_u², Y], [Yᵀ, X]] ⪰ 0

with ``ω ∈ [−1, 1]^{n_ω}`` (``B_ω`` carries the per-row bounds). Then ``V = zᵀPz`` obeys
``V̇ ≤ −λV + Σ μ_i ω_i² ≤ −λ(V − γ)`` with ``γ = Σμ_i/λ ≤ 1``, so ``Ω = {zᵀPz ≤ γ}`` is robustly
invariant, and the tube's support in state row ``i`` is ``sqrt(γ e_iᵀXe_i)`` and in the input
``sqrt(γ K X Kᵀ)``: ``τ`` is the largest squared tightening normalised by the room ``ρ`` (eq. 11).

- ``vertex`` form: one LMI per vertex of the LDI (:func:`~auv_drake.synthesis.mismatch.ldi_vertices`).
- ``lipschitz`` form: one LMI at the centre ``(A₀, B₀)`` of the vertex set; a posteriori
  ``L = max_j ‖A_j + B_j K − A₀ − B₀ K‖`` and the corrected level ``γ = Σμ/λ₀`` with
  ``λ₀ = λ − 2 L ‖P‖/α_min(P)`` (the paper's eq. 32 drops this term), certified only if ``λ₀ > 0``.

Sampled-data feedback ``u = ū + K z(t_k)`` held over ``T``: eq. (31) certifies the *continuous*
feedback ``u = ū + K z(t)`` only. The hold error ``e(t) = K(z(t_k) − z(t))`` is bounded by
``ē = T max|K ż|`` over ``Ω`` (:func:`sample_error_bound`), and the synthesis uses that bound for one
thing: it subtracts ``ē`` from the input-rate row (eq. 11), which is rigorous for the per-period
change of ``K z`` *provided* ``z`` stays in ``Ω``. That proviso — invariance of ``Ω`` under the held
feedback — is **not** proved here: the hold error is not a disturbance column of the LMI (as a
column ``B_j ē`` it would be as large as the paper's ``τ_d`` in heading, ``ē ≈ 0.064`` rad of rudder,
and no certificate fits). It is shown by simulation only (``tests/test_synthesis.py``: 256 trials per
channel from ``∂Ω``, worst-case disturbances, ``K z`` held over ``T``; ``docs/design.md`` §11).

Every certificate is re-checked from the returned numbers (eigenvalues), independent of the
solver status: :func:`verify_rpi`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram

__all__ = ["RpiProblem", "RpiSolution", "solve_rpi", "verify_rpi", "sample_error_bound", "sym_basis"]

VERIFY_INFLATION = 1e-5
"""Relative back-off used when re-checking a certificate: ``λ(1 − κ)`` and ``μ(1 + κ)``."""



def bordered_lmi_terms(basis: list[np.ndarray], n: int) -> list[np.ndarray]:
    """Coefficient matrices of ``[[c, y'], [y, X]]`` for an LMI in ``(X, y)``: ``X = Σ x_k E_k`` on the
    lower-right block (one matrix per symmetric ``basis`` element), then ``y`` on the border row and
    column (one matrix per entry). The corner ``c`` is the caller's (constant or variable)."""
    terms = []
    for e in basis:
        m = np.zeros((n + 1, n + 1))
        m[1:, 1:] = e
        terms.append(m)
    for i in range(n):
        m = np.zeros((n + 1, n + 1))
        m[0, 1 + i] = m[1 + i, 0] = 1.0
        terms.append(m)
    return terms

def sym_basis(n: int) -> list[np.ndarray]:
    """Basis ``E_k`` of symmetric ``n×n`` matrices (upper-triangle order)."""
    out = []
    for i in range(n):
        for j in range(i, n):
            e = np.zeros((n, n))
            e[i, j] = e[j, i] = 1.0
            out.append(e)
    return out


@dataclass(frozen=True)
class RpiProblem:
    """Scaled data of one channel's RPI SDP.

    ``A``, ``B``: vertex lists (scaled); ``B_w``: scaled disturbance matrix (columns = normalised
    disturbance components); ``room``: scaled rooms ``(state rows..., input)``; ``sx``, ``su``:
    scalings (``z = sx ⊙ z̃``, ``u = su ũ``).
    """

    A: tuple[np.ndarray, ...]
    B: tuple[np.ndarray, ...]
    B_w: np.ndarray
    room: np.ndarray
    sx: np.ndarray
    su: float

    @classmethod
    def from_unscaled(cls, A: list[np.ndarray], B: list[np.ndarray], B_w: np.ndarray, room_x: np.ndarray,
                      room_u: float, sx: np.ndarray, su: float) -> RpiProblem:
        Sx_inv = np.diag(1.0 / sx)
        As = tuple(Sx_inv @ a @ np.diag(sx) for a in A)
        Bs = tuple(Sx_inv @ b * su for b in B)
        return cls(As, Bs, Sx_inv @ B_w, np.concatenate([room_x / sx, [room_u / su]]), sx, su)


@dataclass(frozen=True)
class RpiSolution:
    """Solution in *unscaled* channel units: ``Ω = {zᵀPz ≤ gamma}``, ``u = ū + K z``."""

    form: str
    lam: float
    lam0: float
    P: np.ndarray
    K: np.ndarray
    mu: np.ndarray
    gamma: float
    tau: float  # the SDP's objective (squared normalised tightening at level 1), for information
    solver_success: bool
    max_eig: float
    lipschitz: float

    @property
    def shape(self) -> np.ndarray:
        """``γ P⁻¹``: ``Ω = {z : zᵀ (γP⁻¹)⁻¹ z ≤ 1}``."""
        return self.gamma * np.linalg.inv(self.P)

    def state_tightening(self) -> np.ndarray:
        """``sqrt(γ e_iᵀ P⁻¹ e_i)`` per state row (eq. 11)."""
        return np.sqrt(np.diag(self.shape))

    def input_tightening(self) -> float:
        """``sqrt(γ K P⁻¹ Kᵀ)`` (eq. 11)."""
        return float(np.sqrt((self.K @ self.shape @ self.K.T).item()))


def _lmi_data(prob: RpiProblem, lam: float, form: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    if form == "vertex":
        return list(prob.A), list(prob.B)
    return [np.mean(prob.A, axis=0)], [np.mean(prob.B, axis=0)]


def _add_decay_lmis(prog: MathematicalProgram, A_list: list[np.ndarray], B_list: list[np.ndarray], B_w: np.ndarray,
                    basis: list[np.ndarray], lam: float, all_vars: np.ndarray) -> None:
    """Add eq. (31) at every vertex, ``[[He(A_j X + B_j Y) + λ X, B_ω], [B_ωᵀ, −diag(μ)]] ⪯ 0``, as
    LMIs in ``all_vars`` = (``X`` in the symmetric ``basis``, ``Y``, ``μ``, ``τ``); ``τ`` does not enter."""
    n = A_list[0].shape[0]
    nw = B_w.shape[1]
    size = n + nw
    for a, b in zip(A_list, B_list):
        f0 = np.zeros((size, size))
        f0[:n, n:] = -B_w
        f0[n:, :n] = -B_w.T
        fs = [f0]
        for e in basis:
            m = np.zeros((size, size))
            m[:n, :n] = -(a @ e + e @ a.T + lam * e)
            fs.append(m)
        for i in range(n):
            m = np.zeros((size, size))
            bi = np.outer(b[:, 0], np.eye(n)[i])
            m[:n, :n] = -(bi + bi.T)
            fs.append(m)
        for i in range(nw):
            m = np.zeros((size, size))
            m[n + i, n + i] = 1.0
            fs.append(m)
        fs.append(np.zeros((size, size)))
        prog.AddLinearMatrixInequalityConstraint(fs, all_vars)


@np.errstate(invalid="ignore", over="ignore", divide="ignore")
def solve_rpi(prob: RpiProblem, lam: float, form: str = "vertex") -> RpiSolution | None:
    """Solve the scaled SDP of the module docstring at decay ``λ`` with Clarabel; verify; unscale.

    Returns ``None`` if the solver fails or the certificate fails the a-posteriori check.
    """
    A_list, B_list = _lmi_data(prob, lam, form)
    n = prob.A[0].shape[0]
    nw = prob.B_w.shape[1]
    basis = sym_basis(n)
    nx, ny = len(basis), n
    prog = MathematicalProgram()
    xv = prog.NewContinuousVariables(nx, "X")
    yv = prog.NewContinuousVariables(ny, "Y")
    mv = prog.NewContinuousVariables(nw, "mu")
    tv = prog.NewContinuousVariables(1, "tau")
    all_vars = np.concatenate([xv, yv, mv, tv])
    _add_decay_lmis(prog, A_list, B_list, prob.B_w, basis, lam, all_vars)
    prog.AddLinearConstraint(np.ones((1, nw)), -np.inf, lam, mv)
    prog.AddBoundingBoxConstraint(0.0, np.inf, mv)
    # X ⪰ 1e-9 I
    prog.AddLinearMatrixInequalityConstraint([-1e-9 * np.eye(n)] + basis, xv)
    # X_ii ≤ τ ρ_i²
    diag_index = [k for k, e in enumerate(basis) if np.count_nonzero(e) == 1]
    for i, k in enumerate(diag_index):
        prog.AddLinearConstraint(np.array([[1.0, -prob.room[i] ** 2]]), -np.inf, 0.0, [xv[k], tv[0]])
    # [[τ ρ_u², Y], [Yᵀ, X]] ⪰ 0
    m = np.zeros((n + 1, n + 1))
    m[0, 0] = prob.room[n] ** 2
    fs = [np.zeros((n + 1, n + 1)), *bordered_lmi_terms(basis, n), m]
    prog.AddLinearMatrixInequalityConstraint(fs, np.concatenate([xv, yv, tv]))
    prog.AddLinearCost(np.array([1.0]), 0.0, tv)
    result = ClarabelSolver().Solve(prog)
    xs = result.GetSolution(xv)
    if not np.all(np.isfinite(xs)):
        return None
    X = sum(c * e for c, e in zip(xs, basis))
    Y = result.GetSolution(yv).reshape(1, n)
    mu = np.maximum(result.GetSolution(mv), 0.0)
    if np.min(np.linalg.eigvalsh(X)) <= 0:
        return None
    Kt = Y @ np.linalg.inv(X)
    ok, max_eig = verify_rpi(A_list, B_list, prob.B_w, np.linalg.inv(X), Kt, lam, mu)
    if not ok:
        return None
    gamma_s = float(np.sum(mu) * (1 + VERIFY_INFLATION) / (lam * (1 - VERIFY_INFLATION)))
    lip, lam0 = 0.0, lam
    Pt = np.linalg.inv(X)
    if form == "lipschitz":
        a0, b0 = A_list[0], B_list[0]
        lip = max(np.linalg.norm(a + b @ Kt - a0 - b0 @ Kt, 2) for a, b in zip(prob.A, prob.B))
        ev = np.linalg.eigvalsh(Pt)
        lam0 = lam * (1 - VERIFY_INFLATION) - 2.0 * lip * ev[-1] / ev[0]
        if lam0 <= 0:
            return None
        gamma_s = float(np.sum(mu) * (1 + VERIFY_INFLATION) / lam0)
    # unscale: z = Sx z̃, u = su ũ
    sx_inv = np.diag(1.0 / prob.sx)
    P = sx_inv @ Pt @ sx_inv
    K = prob.su * Kt @ sx_inv
    tau = float(result.GetSolution(tv)[0])
    return RpiSolution(form, lam, lam0, P, K, mu, gamma_s, tau, result.is_success(), max_eig, lip)


def verify_rpi(A_list: list[np.ndarray], B_list: list[np.ndarray], B_w: np.ndarray, P: np.ndarray,
               K: np.ndarray, lam: float, mu: np.ndarray,
               inflation: float = VERIFY_INFLATION) -> tuple[bool, float]:
    """Re-check eq. (31) at every vertex from the numbers alone (P-form, congruent to the X-form).

    Checks ``[[He(P(A_j + B_j K)) + λ(1−κ)P, P B_ω], [B_ωᵀP, −(1+κ)diag(μ)]] ⪯ 0`` by its largest
    eigenvalue (normalised by the largest entry), and ``P ≻ 0``.

    Returns
    -------
    (bool, float)
        Whether every vertex passes, and the largest normalised eigenvalue found.
    """
    if np.min(np.linalg.eigvalsh(0.5 * (P + P.T))) <= 0:
        return False, np.inf
    worst = -np.inf
    for a, b in zip(A_list, B_list):
        acl = a + b @ K
        top = P @ acl + acl.T @ P + lam * (1 - inflation) * P
        m = np.block([[top, P @ B_w], [B_w.T @ P, -(1 + inflation) * np.diag(mu)]])
        m = 0.5 * (m + m.T)
        ev = np.linalg.eigvalsh(m)[-1] / max(float(np.abs(m).max()), 1e-300)
        worst = max(worst, ev)
    return bool(worst <= 1e-13), float(worst)


def sample_error_bound(A_list: list[np.ndarray], B_list: list[np.ndarray], B_w: np.ndarray,
                       shape: np.ndarray, K: np.ndarray, period: float) -> float:
    """``ē ≥ T max |K ż|`` over ``z ∈ Ω`` (``shape = γP⁻¹``), every vertex and ``ω ∈ [−1, 1]``.

    ``ż = (A_j + B_j K) z + B_ω ω + B_j (K e)`` with ``|K e| ≤ ē`` gives
    ``ē = T a / (1 − T b)``, ``a = max_j sqrt(K A_cl,j S A_cl,jᵀ Kᵀ) + ‖K B_ω‖₁``, ``b = max_j |K B_j|``
    (unscaled quantities). Returns ``inf`` if ``T b ≥ 1``.
    """
    a = 0.0
    b = 0.0
    kw = float(np.sum(np.abs(K @ B_w)))
    for aj, bj in zip(A_list, B_list):
        acl = aj + bj @ K
        row = K @ acl
        a = max(a, float(np.sqrt(max(float((row @ shape @ row.T).item()), 0.0))) + kw)
        b = max(b, float(abs((K @ bj).item())))
    if period * b >= 1.0:
        return np.inf
    return period * a / (1.0 - period * b)
