"""Flexible (adaptive) tube data, paper eqs. (38)–(39) (``docs/design.md`` §8.6).

Unit of ``s``: rigid-tube units — ``s = 1`` is the rigid tube ``Ω`` (``s = sqrt(V/γ)``), and row ``j``
is tightened by ``c_j s`` with ``c_j`` the rigid tightening of that row (eq. 11).

*Certified* table. With ``V̇ ≤ −λ(V − γ)`` (the RPI certificate, :mod:`auv_drake.synthesis.lmi`),
one period maps the level ``s = sqrt(V/γ)`` to at most ``sqrt(ρ² s² + c_w²)`` with
``ρ = e^{−λT/2}`` and ``c_w = sqrt(1 − ρ²)``. That map is convex in ``s``, so on ``0 ≤ s ≤ 1`` (inside
the rigid tube) it lies under its chord: ``s_{k+1} ≤ (1 − c_w) s_k + c_w``. The table uses this chord,
which is the paper's linear form ``s_{k+1} = ρ_f s_k + sqrt(c_δu) c_w + Σ a_i s_k^{i+1}`` with
``ρ_f = 1 − c_w``, ``c_δu = 1``, ``a = ()`` — so the online recursion of eq. (38) started from any measured
level ``s_0 ≤ 1`` stays certified, and ``s → 1`` (the rigid tube).

*Paper* table (Tables 2–4): ``s_{k+1} = ρ s_k + sqrt(c_δu) c_w + Σ a_i s_k^i`` with ``ρ = 0.5``,
``c_δu = 0.01``, ``a = (0.2, 0.1, 0.05)`` and the same ``c_w`` (one period of the worst additive
disturbance, in rigid units). No certificate supports it: it is flagged ``certified = False``.
"""

from __future__ import annotations

import numpy as np

from auv_drake.synthesis.results import TubeTable

__all__ = ["certified_table", "paper_table"]


def certified_table(decay: float, period: float, horizon: int, row_coefficients: np.ndarray) -> TubeTable:
    """The flexible-tube table implied by the RPI certificate (decay ``λ`` or ``λ₀``), ``s_0 = 0``.

    Parameters
    ----------
    decay
        Certified decay rate of ``V`` (1/s).
    period
        ``T`` (s).
    horizon
        Number of prediction steps ``N``; the table has ``N + 1`` entries ``s_0 … s_N``.
    row_coefficients
        ``c_j``: the rigid tightening of each row (state rows..., input, rate).
    """
    c_w = float(np.sqrt(1.0 - np.exp(-decay * period)))
    rho = 1.0 - c_w
    s = np.zeros(horizon + 1)
    for k in range(horizon):
        s[k + 1] = rho * s[k] + c_w
    return TubeTable(rho, c_w, 1.0, np.zeros(0), s, np.asarray(row_coefficients, float),
                     np.outer(s, row_coefficients), True)


def paper_table(rho: float, c_delta_u: float, a: tuple[float, ...], c_w: float, horizon: int,
                row_coefficients: np.ndarray) -> TubeTable:
    """The table of eq. (38)–(39) with the paper's constants (uncertified), ``s_0 = 0``.

    ``w_k = sqrt(c_δu) c_w + Σ_i a_i s_k^i`` (the smallest admissible ``w``: the fast path of ``docs/design.md`` §9).
    """
    s = np.zeros(horizon + 1)
    for k in range(horizon):
        alpha = sum(ai * s[k] ** (i + 1) for i, ai in enumerate(a))
        s[k + 1] = rho * s[k] + np.sqrt(c_delta_u) * c_w + alpha
    return TubeTable(float(rho), float(c_w), float(c_delta_u), np.asarray(a, float), s,
                     np.asarray(row_coefficients, float), np.outer(s, row_coefficients), False)
