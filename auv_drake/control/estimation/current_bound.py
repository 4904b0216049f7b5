"""The bound on the current estimate handed to the controllers: projection onto the design's ball.

The filter (:mod:`.current_estimator`) runs unconstrained; the controllers receive its estimate
projected onto ``|V̂_c| ≤ c̄``, the currents the design covers (``docs/design.md`` §7).
"""

from __future__ import annotations

import numpy as np

__all__ = ["bounded_current"]


def bounded_current(current: np.ndarray, speed_max: float | None) -> np.ndarray:
    """``current`` projected onto the ball ``|V_c| ≤ speed_max`` (unchanged for ``None``).

    The estimate handed to the controllers: the currents the design covers
    (:func:`auv_drake.scenario.design_current_speed`, ``docs/design.md`` §7).
    """
    current = np.asarray(current, dtype=float)
    if speed_max is None:
        return current
    speed = float(np.linalg.norm(current))
    if speed <= speed_max:
        return current
    return (speed_max / speed) * current
