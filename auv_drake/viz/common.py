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

#: Fixed colours (RGB in [0, 1]) so a controller looks the same in every figure and recording:
#: matplotlib's ``tab10`` red, blue, green and orange, saturated enough to stand out on the
#: recording's grey background.
CONTROLLER_COLORS: dict[str, tuple[float, float, float]] = {
    "mpc": (0.839, 0.153, 0.157),  # red
    "rtmpc": (0.122, 0.467, 0.706),  # blue
    "atmpc": (0.173, 0.627, 0.173),  # green
    "open-loop": (1.000, 0.498, 0.055),  # orange
}
#: Colours of other controllers, by their position in the list of runs: saturated hues away from
#: the fixed ones (slot 3, the usual place of a fourth controller after ``mpc``, ``rtmpc`` and
#: ``atmpc``, is violet); beyond these, :func:`controller_color` makes more.
_FALLBACK_COLORS = (
    (0.900, 0.150, 0.650),  # magenta
    (0.850, 0.700, 0.000),  # gold
    (0.000, 0.650, 0.650),  # teal
    (0.580, 0.250, 0.850),  # violet
    (0.450, 0.750, 0.000),  # lime
)
_GOLDEN_ANGLE_DEG = 137.50776


def _hue_deg(rgb: tuple[float, float, float]) -> float:
    r, g, b = rgb
    return float(np.degrees(np.arctan2(np.sqrt(3.0) * (g - b), 2.0 * r - g - b)) % 360.0)


def _generated_color(index: int) -> tuple[float, float, float]:
    """A saturated colour for fallback slot ``index`` beyond the fixed palette.

    Hues step by the golden angle (so successive colours differ) and skip hues within 15° of a
    named or palette colour.
    """
    import colorsys

    taken = [_hue_deg(c) for c in (*CONTROLLER_COLORS.values(), *_FALLBACK_COLORS)]
    hue, found = 0.0, -1
    step = 0
    while found < index:
        step += 1
        hue = (15.0 + step * _GOLDEN_ANGLE_DEG) % 360.0
        if all(min(abs(hue - t), 360.0 - abs(hue - t)) >= 15.0 for t in taken):
            found += 1
    r, g, b = colorsys.hsv_to_rgb(hue / 360.0, 0.85, 0.9)
    return (round(r, 3), round(g, 3), round(b, 3))


def controller_color(name: str, index: int = 0) -> tuple[float, float, float]:
    """The colour of controller ``name``.

    Parameters
    ----------
    name
        Controller name; ``mpc``, ``rtmpc``, ``atmpc`` and ``open-loop`` have fixed colours.
    index
        Position of the run in the list being drawn: other names take the fallback colour of that
        slot, so runs at different positions never share a colour (and figures and recordings,
        which both pass the run's position, agree).

    Returns
    -------
    tuple[float, float, float]
        RGB in [0, 1].
    """
    if name in CONTROLLER_COLORS:
        return CONTROLLER_COLORS[name]
    if index < len(_FALLBACK_COLORS):
        return _FALLBACK_COLORS[index]
    return _generated_color(index - len(_FALLBACK_COLORS))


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
    the nominal pose is the one-step prediction the guidance makes from the measured pose (``docs/design.md`` §9,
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
