"""The paper's current disturbance (``docs/design.md`` §2.5) as a pure function.

``τ_d(t) = s · (a ⊙ sin(ω t + φ)) + b`` with per-component amplitude ``a``, angular frequency
``ω``, phase ``φ``, bias ``b`` and overall scale ``s`` (paper: ``a = (1.25, 0.785, 0.485, 0.0325,
0.325)``, ``ω = 1``, ``φ = b = 0``, ``s = 1``). The ocean current is a separate earth-frame
velocity that reaches the plant through the relative velocity (see :mod:`auv_drake.model.dynamics`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["sinusoidal_disturbance"]


def sinusoidal_disturbance(
    t: float,
    amplitude: np.ndarray,
    angular_frequency: np.ndarray,
    phase: np.ndarray,
    bias: np.ndarray,
    scale: float = 1.0,
) -> np.ndarray:
    """Generalised disturbance forces ``τ_d(t)`` (N, N, N, N m, N m)."""
    return scale * np.asarray(amplitude) * np.sin(
        np.asarray(angular_frequency) * t + np.asarray(phase)
    ) + np.asarray(bias)
