"""Per-step signals of a run that the constraint and certificate figures are checked on.

The channel rows of the body velocity ``ν = (u, v, w, q, r)`` and the actuation ``τ`` per channel,
the tolerance applied to every bound, the plant's velocity relative to the water (what the channel
state boxes constrain) and the body-frame error of the current estimate the controller used
(what the additive mismatch bounds cover).
"""

from __future__ import annotations

import numpy as np

from auv_drake.model.dynamics import body_current_velocity
from auv_drake.scenario import Scenario, plant_disturbance
from auv_drake.simulation import SimulationLog

__all__ = [
    "CHANNEL_ROWS",
    "CHANNEL_INPUT",
    "BOUND_CHECK_TOLERANCE",
    "SOLUTION_CHECK_TOLERANCE",
    "water_relative_velocity",
    "current_error",
]

#: Rows of ``ν = (u, v, w, q, r)`` per channel.
CHANNEL_ROWS = {"surge": (0,), "heading": (1, 4), "depth": (2, 3)}  # indices into ν = (u, v, w, q, r)
#: Column of ``τ`` per channel.
CHANNEL_INPUT = {"surge": 0, "heading": 1, "depth": 2}
#: Tolerance applied to every bound a figure checks on the plant's signals.
BOUND_CHECK_TOLERANCE = 1e-9
#: Tolerance of the checks on what the online QPs decide (the nominal state and input): they hold
#: their rows to their solvers' feasibility, ``1e-9`` relative to a row's size in the active-set warm
#: start's check and ``1e-8`` in Clarabel's, so a nominal met on its box reads up to ≈ 1e-9 m/s
#: beyond it (a surge nominal 1.007e-9 m/s above its 1.062 m/s bound on one step of a campaign run).
SOLUTION_CHECK_TOLERANCE = 1e-8


def water_relative_velocity(log: SimulationLog, scenario: Scenario) -> np.ndarray:
    """The plant's body velocity relative to the water, ``ν − (R(η)ᵀ V_c, 0, 0)``, with the scenario's
    true current ``V_c``: the velocity the channel state boxes constrain (hydrodynamic sideslip and
    heave, not the drift over ground)."""
    current = np.asarray(plant_disturbance(scenario).current_velocity_m_s, float)
    if not np.any(current):
        return log.velocity
    return np.array([s[5:] - body_current_velocity(s[:5], current) for s in log.state])


def current_error(log: SimulationLog, scenario: Scenario) -> np.ndarray:
    """Per step, the body-frame error ``R(η)ᵀ(V_c − V̂_c)`` (3 columns) of the current estimate the
    controller used at that step against the scenario's true current ``V_c``.

    The estimate reaches the controller one period late (``auv_drake.simulation``), so step ``k``
    uses row ``k − 1`` of ``signals["current_estimate"]`` (row 0 at step 0); without the signal the
    estimate is zero (the controller runs on ground-relative velocities).
    """
    true = np.asarray(plant_disturbance(scenario).current_velocity_m_s, float)
    estimate = log.signals.get("current_estimate")
    if estimate is None:
        used = np.zeros((len(log.time), 3))
    else:
        used = np.vstack([estimate[:1], estimate[:-1]])
    if not np.any(true) and not np.any(used):
        return np.zeros((len(log.time), 3))
    return np.array([body_current_velocity(s[:5], true - e)[:3] for s, e in zip(log.state, used)])
