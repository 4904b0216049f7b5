"""Helpers shared by the recording and the figures: colours, optional signals, nominal poses.

Every plotting and recording function works with whatever a :class:`SimulationLog` carries: the
closed-loop controllers add ``log.signals`` entries (``speed_command``, ``nominal_velocity``,
``nominal_actuation``, ``mode``, ``tube_level`` and, when available, ``nominal_pose``); an
``open-loop`` log has none of them, and everything that depends on a missing signal is skipped.
"""

from __future__ import annotations

import numpy as np

from auv_drake.model.dynamics import pose_derivative
from auv_drake.simulation import SimulationLog

__all__ = ["CONTROLLER_COLORS", "controller_color", "signal", "nominal_pose", "control_period"]

#: Fixed colours (RGB in [0, 1]) so a controller looks the same in every figure and recording.
CONTROLLER_COLORS: dict[str, tuple[float, float, float]] = {
    "mpc": (0.839, 0.153, 0.157),  # red
    "rtmpc": (0.122, 0.467, 0.706),  # blue
    "atmpc": (0.173, 0.627, 0.173),  # green
    "open-loop": (1.000, 0.498, 0.055),  # orange
}
_FALLBACK_COLORS = (
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
)


def controller_color(name: str, index: int = 0) -> tuple[float, float, float]:
    """The colour of controller ``name`` (a fallback palette entry by ``index`` for other names)."""
    return CONTROLLER_COLORS.get(name, _FALLBACK_COLORS[index % len(_FALLBACK_COLORS)])


def signal(log: SimulationLog, name: str, columns: int | None = None) -> np.ndarray | None:
    """``log.signals[name]`` as a 2-D float array with one row per log sample, or ``None``.

    Parameters
    ----------
    log
        The run.
    name
        Signal key (e.g. ``"speed_command"``).
    columns
        If given, signals with a different number of columns are treated as absent.
    """
    data = log.signals.get(name)
    if data is None:
        return None
    data = np.asarray(data, dtype=float)
    if data.ndim == 1:
        data = data[:, None]
    if data.shape[0] != len(log.time) or (columns is not None and data.shape[1] != columns):
        return None
    return data


def control_period(log: SimulationLog) -> float:
    """The sample period of the log (the control period ``T`` for the standard loggers)."""
    if len(log.time) < 2:
        return 0.05
    return float(np.median(np.diff(log.time)))


def nominal_pose(log: SimulationLog) -> np.ndarray | None:
    """The nominal pose trajectory ``η̄`` of a tube controller, or ``None`` when there is none.

    A ``nominal_pose`` signal (N×5) is used as is. Otherwise, with a ``nominal_velocity`` signal,
    the nominal pose is the one-step prediction the guidance makes from the measured pose (SPEC 8,
    step 1: the LMPC runs from the measured pose and the nominal speed),
    ``η̄_{k+1} = η_k + T J(η_k) ν̄_k``, with ``η̄_0 = η_0``. Integrating ``ν̄`` open loop instead
    drifts metres from the vehicle over 100 s, which is not what the controllers use.
    """
    pose = signal(log, "nominal_pose", 5)
    if pose is not None:
        return pose
    velocity = signal(log, "nominal_velocity", 5)
    if velocity is None:
        return None
    period = control_period(log)
    measured = log.pose
    result = np.empty_like(measured)
    result[0] = measured[0]
    for k in range(len(measured) - 1):
        if not (np.all(np.isfinite(measured[k])) and np.all(np.isfinite(velocity[k]))):
            result[k + 1] = np.nan
            continue
        result[k + 1] = measured[k] + period * pose_derivative(measured[k], velocity[k])
    return result
