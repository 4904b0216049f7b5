"""Exact zero-order-hold discretisation of the channel models for the online controllers.

:func:`discretize` linearises ``ẋ = f(x, u)`` of a :class:`~auv_drake.model.channels.ChannelModel`
about a point and returns the exact zero-order-hold ``(A_d, B_d, c_d)`` of the affine model over one
period (one ``expm`` of an ``(n + 2)``-square augmented matrix, ≈ 20 µs); :class:`DiscretizationGrid`
precomputes the linear part on a speed grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from auv_drake.model.channels import ChannelModel, channel_model
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["discretize", "DiscretizationGrid"]


def discretize(
    model: ChannelModel, x0: np.ndarray, u0: float, period: float,
    known: np.ndarray | None = None, delta_cd: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of the channel model linearised about ``(x0, u0)``.

    With ``J = ∂f/∂x (x0)`` and ``c = f(x0, u0) − J x0 − B u0`` (``known`` included in ``f``), the
    affine model ``ẋ = J x + B u + c`` over one period ``T`` with ``u`` held gives
    ``x_{k+1} = A_d x_k + B_d u_k + c_d`` where ``[A_d, B_d, c_d]`` is the top block row of
    ``expm([[J, B, c], [0, 0, 0]] T)``.

    Parameters
    ----------
    model
        The channel at its scheduled speed.
    x0, u0
        Linearisation point (e.g. the shifted previous nominal plan).
    period
        ``T`` (s).
    known
        Known-term acceleration (constant over the step), or ``None``.
    delta_cd
        Multiplicative factor (0 for the controller model).

    Returns
    -------
    tuple
        ``(A_d (n×n), B_d (n×1), c_d (n,))``.
    """
    n = model.n
    x0 = np.asarray(x0, dtype=float).reshape(n)
    jac = model.jacobian(x0, delta_cd)
    c = model.f(x0, u0, delta_cd, known) - jac @ x0 - model.B[:, 0] * u0
    aug = np.zeros((n + 2, n + 2))
    aug[:n, :n] = jac
    aug[:n, n] = model.B[:, 0]
    aug[:n, n + 1] = c
    phi = expm(aug * period)
    return phi[:n, :n], phi[:n, n:n + 1], phi[:n, n + 1]


@dataclass(frozen=True)
class DiscretizationGrid:
    """ZOH discretisations of the *linear part* ``(A(ū), B(ū))`` precomputed on a speed grid.

    ``linear(ū)`` interpolates linearly between grid speeds (error O(h²); with the default 0.01 m/s
    spacing below 1e-6 relative). For a linearisation including ``∂g/∂x`` about a state use
    :func:`discretize` (one small ``expm``).
    """

    name: str
    period: float
    speeds: np.ndarray
    A_d: np.ndarray
    B_d: np.ndarray

    @classmethod
    def build(cls, vehicle: VehicleParameters, name: str, period: float, speed_min: float = 0.0,
              speed_max: float = 1.5, step: float = 0.01) -> DiscretizationGrid:
        speeds = np.arange(speed_min, speed_max + 0.5 * step, step)
        base = channel_model(vehicle, name, 1.0)
        a_list, b_list = [], []
        for s in speeds:
            model = base.at_speed(float(s))
            n = model.n
            aug = np.zeros((n + 1, n + 1))
            aug[:n, :n] = model.A
            aug[:n, n] = model.B[:, 0]
            phi = expm(aug * period)
            a_list.append(phi[:n, :n])
            b_list.append(phi[:n, n:])
        return cls(name, period, speeds, np.array(a_list), np.array(b_list))

    def linear(self, speed: float) -> tuple[np.ndarray, np.ndarray]:
        """``(A_d, B_d)`` of ``ẋ = A(ū) x + B(ū) u`` at speed ``ū`` (clamped to the grid)."""
        s = float(np.clip(speed, self.speeds[0], self.speeds[-1]))
        h = self.speeds[1] - self.speeds[0] if len(self.speeds) > 1 else 1.0
        i = min(int((s - self.speeds[0]) / h), len(self.speeds) - 2) if len(self.speeds) > 1 else 0
        if len(self.speeds) == 1:
            return self.A_d[0], self.B_d[0]
        t = (s - self.speeds[i]) / h
        return (1 - t) * self.A_d[i] + t * self.A_d[i + 1], (1 - t) * self.B_d[i] + t * self.B_d[i + 1]
