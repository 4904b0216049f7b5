"""Stand-in channel tube data for tests and for the ``mpc`` baseline before synthesis lands.

**Not** the offline synthesis (Algorithm 1): no mismatch bound, no LMI, no certificate. It builds a
:class:`~auv_drake.synthesis.results.ChannelTube` with the right shapes from simple recipes:

- the channel boxes of ``docs/design.md`` §4 and the actuator limits of the scenario;
- ``K``: discrete LQR of the channel linearised at ``x = 0``, ``ū = speed``;
- ``Ω = {z : z'Pz ≤ 1}`` (``γ = 1``) with ``P = diag(1/(fraction·box)²)``, so the state rows are
  tightened by ``fraction`` of the box (``fraction = 0``: the zero tube = nominal MPC), the input
  by ``sqrt(K P⁻¹ K')`` and the rate by ``rate_fraction`` of the rate limit;
- terminal set: ``P_T`` from the DARE with the OCP weights, level the largest inside the tightened
  box and the terminal law's input bound;
- flexible tube table from ``(ρ, c_w, c_δu, a)``: ``s`` by :func:`flexible_levels` from 0 and
  ``row_tightening = s_k c_j`` with ``c_j`` the rigid tightening (``s`` in rigid-tube units).

The real data come from :mod:`auv_drake.synthesis`; the online controllers accept either.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from auv_drake.control.tube.channel_ocp import flexible_levels
from auv_drake.model.channels import channel_model
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.synthesis.results import ChannelTube, TerminalSet, Tightening, TubeTable

__all__ = ["CHANNEL_BOXES", "channel_limits", "stand_in_tube"]

CHANNEL_BOXES: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "surge": ((0.0,), (1.2,)),
    "heading": ((-0.06, -0.11), (0.06, 0.11)),
    "depth": ((-0.02, -0.07), (0.02, 0.07)),
}
"""Channel state boxes of the stand-in (lower, upper): those of ``docs/design.md`` §4 with the
tighter yaw-rate bound 0.11 rad/s, which the stand-in tests were written against."""

_INPUT = {"surge": 0, "heading": 1, "depth": 2}


def channel_limits(name: str, magnitude: np.ndarray, rate: np.ndarray) -> tuple[float, float]:
    """``(|u| max, |Δu| max per step)`` of a channel from the actuator vectors (SI)."""
    i = _INPUT[name]
    return float(magnitude[i]), float(rate[i])


def _discrete_linear(vehicle: VehicleParameters, name: str, speed: float, period: float):
    model = channel_model(vehicle, name, speed)
    n = model.n
    jac = model.jacobian(np.zeros(n))
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = jac
    aug[:n, n] = model.B[:, 0]
    phi = expm(aug * period)
    return phi[:n, :n], phi[:n, n:]


def stand_in_tube(
    vehicle: VehicleParameters,
    name: str,
    period: float,
    input_max: float,
    rate_max: float,
    fraction: float = 0.0,
    rate_fraction: float | None = None,
    Q: tuple[float, ...] | None = None,
    R: float = 1.0,
    speed: float = 1.0,
    rho: float = 0.96,
    c_w: float = 0.02,
    c_delta_u: float = 1.0,
    a: tuple[float, ...] = (0.02, 0.01, 0.005),
    table_steps: int = 12,
    speed_range: tuple[float, float] = (0.9, 1.15),
) -> ChannelTube:
    """A ChannelTube with a made-up tube of relative size ``fraction`` (see module docstring)."""
    lo, hi = (np.array(b, float) for b in CHANNEL_BOXES[name])
    n = lo.size
    A, B = _discrete_linear(vehicle, name, speed, period)
    if name == "surge":  # A = 1 at u = 0: linearise at the cruise speed instead
        model = channel_model(vehicle, name, speed)
        jac = model.jacobian(np.array([speed]))
        A = np.array([[np.exp(jac[0, 0] * period)]])
        B = np.array([[(A[0, 0] - 1.0) / jac[0, 0] * model.B[0, 0]]])
    q = np.ones(n) if Q is None else np.asarray(Q, float)
    X = solve_discrete_are(A, B, np.diag(q), np.array([[R]]))
    K = -np.linalg.solve(B.T @ X @ B + R, B.T @ X @ A)  # u = K x
    half = 0.5 * (hi - lo)
    if fraction > 0.0:
        zbar = fraction * half
        P = np.diag(1.0 / zbar**2)
        P_inv = np.diag(zbar**2)
        c_state = zbar
        c_input = float(np.sqrt((K @ P_inv @ K.T)[0, 0]))
    else:
        P = np.diag(1.0 / half**2)
        P_inv = np.diag(half**2) * 0.0
        c_state = np.zeros(n)
        c_input = 0.0
    rf = fraction if rate_fraction is None else rate_fraction
    c_rate = rf * rate_max
    tightening = Tightening(
        state_lower=lo, state_upper=hi, state_lower_tightened=lo + c_state, state_upper_tightened=hi - c_state,
        input_max=input_max, input_max_tightened=input_max - c_input,
        rate_max=rate_max, rate_max_tightened=rate_max - c_rate)
    # terminal ellipsoid inside the tightened box and the K_f input bound
    P_T = X
    PT_inv = np.linalg.inv(P_T)
    room = half - c_state  # terminal deviations x_N − x_s measured against the half-widths
    level_state = float(np.min(room**2 / np.diag(PT_inv)))
    level_input = float((input_max - c_input) ** 2 / (K @ PT_inv @ K.T)[0, 0])
    terminal = TerminalSet(P_T=P_T, level=min(level_state, level_input), K_f=K)
    coeff = np.concatenate([c_state, [c_input, c_rate]])
    table = TubeTable(rho=rho, c_w=c_w, c_delta_u=c_delta_u, a=np.asarray(a, float), s=np.zeros(1),
                      row_coefficients=coeff, row_tightening=np.zeros((1, coeff.size)), certified=False)
    s = flexible_levels(table, 0.0, table_steps)
    table = TubeTable(rho=rho, c_w=c_w, c_delta_u=c_delta_u, a=np.asarray(a, float), s=s,
                      row_coefficients=coeff, row_tightening=s[:, None] * coeff[None, :], certified=False)
    return ChannelTube(
        channel=name, form="stand-in", lambda_=0.0, mu=0.0, K=K.reshape(1, n), P=P, gamma=1.0,
        disturbance_bound=np.zeros(n), tightening=tightening, terminal=terminal, tube_table=table,
        paper_tube_table=table, certified_fraction=0.0, speed_range=speed_range)
