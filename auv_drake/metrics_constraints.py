"""Constraint violations of the actual system, tube containment and trigger counts of one run
(the ``constraint_violations*``, ``tube_containment`` and ``trigger`` keys of ``metrics.json``).

Steps counted (``controlled`` steps): for ``rtmpc``/``atmpc`` the tube-mode steps (the applied
``mode`` signal is rigid or adaptive; none when the tube never engaged, whose steps are in the
``all_steps`` figures); for ``mpc`` and ``ilos-pid``, which have no tube, every step from the
first time the measured surge speed enters the certified speed range, so the controllers are
counted over comparable phases. A step violates

- *state* when any channel state of the plant leaves its original box (``docs/design.md`` §4),
- *input* when the commanded (unsaturated) ``τ`` exceeds the actuator magnitude limits,
- *rate* when the applied ``τ`` changed by more than the per-step rate limit since the previous step,

each with a tolerance of 1e-9. Containment per channel is the fraction of tube-mode steps with
``z'Pz ≤ γ (1 + 1e-6)`` (the ``tube_level`` signal ``sqrt(z'Pz/γ) ≤ 1``).

``trigger`` also counts the mode changes between rigid (1) and adaptive (2) after start-up:
``switches_to_adaptive`` (1 → 2 between consecutive steps), ``switches_to_rigid`` (2 → 1) and
their sum ``switches``; a change from or to start-up (0) is not a switch.

``certificate`` (see :func:`auv_drake.metrics_certificate.certificate_figures`) reports, per
precondition of the tube certificate (``docs/design.md`` §11), the fraction of tube-mode steps on
which it held.

Start-up can keep the state box only if it starts inside it: a vehicle released across a current
starts with the current's sideslip through the water (``line-cross-current``: ``|v_r| = 0.1`` m/s
against the box's 0.07). ``initial_state_in_box`` says whether the first row's water-relative
state is inside every channel's box, ``box_entry_time_s`` when it first is, and
``constraint_violations_after_box_entry`` counts from that step on (equal to the all-steps
counts when the run starts inside).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from auv_drake.metrics_certificate import certificate_figures
from auv_drake.metrics_signals import BOUND_CHECK_TOLERANCE, CHANNEL_ROWS, water_relative_velocity
from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog

__all__ = [
    "TUBE_CONTROLLERS",
    "constraint_figures",
    "mode_switches",
]

#: The controllers whose counted steps are the tube-mode steps.
TUBE_CONTROLLERS = ("rtmpc", "atmpc")


def constraint_figures(log: SimulationLog, scenario: Scenario, synthesis: Any) -> dict[str, Any]:
    """Constraint violations of the actual system, tube containment and trigger counts.

    The steps counted, the violations, the containment and the switches are defined in the module
    docstring (:mod:`auv_drake.metrics_constraints`).

    Parameters
    ----------
    log
        The run.
    scenario
        The scenario it ran (actuator limits, the true current for the water-relative velocity).
    synthesis
        The offline synthesis the controller used (``TubeSynthesis``).

    Returns
    -------
    dict
        ``constraint_violations``, ``constraint_violations_all_steps``, ``initial_state_in_box``,
        ``box_entry_time_s``, ``constraint_violations_after_box_entry``, ``controlled_steps``,
        ``tube_containment``, ``trigger``, ``certificate``.
    """
    signals = log.signals
    steps = len(log.time)
    mode = signals.get("mode", np.zeros((steps, 1)))[:, 0].round().astype(int)
    velocity = water_relative_velocity(log, scenario)
    controlled = _controlled_steps(log.controller, synthesis, velocity, mode, steps)
    state_bad = _state_box_violations(velocity, synthesis, steps)
    command = signals.get("unsaturated_actuation", log.actuation)
    input_bad = np.any(np.abs(command) > scenario.actuators.magnitude() + BOUND_CHECK_TOLERANCE, axis=1)
    rate = np.vstack([np.zeros((1, 3)), np.abs(np.diff(log.actuation, axis=0))])
    rate_bad = np.any(rate > scenario.actuators.rate_per_step() + BOUND_CHECK_TOLERANCE, axis=1)
    containment = _tube_containment(signals, mode > 0)

    def counts(mask: np.ndarray) -> dict[str, int]:
        return {
            "state": int(np.sum(state_bad & mask)),
            "input": int(np.sum(input_bad & mask)),
            "rate": int(np.sum(rate_bad & mask)),
        }

    # start-up can only be asked to keep a box it starts in: count from the first in-box step
    entered = int(np.argmax(~state_bad)) if np.any(~state_bad) else steps
    return {
        "constraint_violations": counts(controlled),
        "constraint_violations_all_steps": counts(np.ones(steps, bool)),
        "initial_state_in_box": bool(steps and not state_bad[0]),
        "box_entry_time_s": float(log.time[entered]) if entered < steps else None,
        "constraint_violations_after_box_entry": counts(np.arange(steps) >= entered),
        "controlled_steps": int(controlled.sum()),
        "tube_containment": containment,
        "trigger": _trigger_figures(mode),
        "certificate": certificate_figures(log, scenario, synthesis, mode, velocity),
    }


def _controlled_steps(controller: str, synthesis: Any, velocity: np.ndarray, mode: np.ndarray,
                      steps: int) -> np.ndarray:
    """The steps counted: tube mode for a tube controller, else every step from the first whose
    water-relative surge speed is inside every channel's certified speed range."""
    if controller not in TUBE_CONTROLLERS:
        low, high = (
            max(synthesis.channel(c).speed_range[0] for c in CHANNEL_ROWS),
            min(synthesis.channel(c).speed_range[1] for c in CHANNEL_ROWS),
        )
        inside = (velocity[:, 0] >= low) & (velocity[:, 0] <= high)
        first = int(np.argmax(inside)) if inside.any() else steps
        return np.arange(steps) >= first
    return mode > 0


def _state_box_violations(velocity: np.ndarray, synthesis: Any, steps: int) -> np.ndarray:
    """Per step, whether any channel's water-relative state is outside its original box."""
    state_bad = np.zeros(steps, bool)
    for name, rows in CHANNEL_ROWS.items():
        tightening = synthesis.channel(name).tightening
        values = velocity[:, list(rows)]
        state_bad |= np.any(values < np.asarray(tightening.state_lower) - BOUND_CHECK_TOLERANCE, axis=1)
        state_bad |= np.any(values > np.asarray(tightening.state_upper) + BOUND_CHECK_TOLERANCE, axis=1)
    return state_bad


def _tube_containment(signals: dict[str, np.ndarray], tube_steps: np.ndarray) -> dict[str, float | None]:
    """Per channel, the fraction of tube-mode steps whose ``tube_level`` is at most 1 (+1e-6);
    ``None`` without the signal or without tube-mode steps."""
    containment: dict[str, float | None] = {}
    if "tube_level" in signals and tube_steps.any():
        levels = signals["tube_level"][tube_steps]
        for j, name in enumerate(CHANNEL_ROWS):
            containment[name] = float(np.mean(levels[:, j] <= 1.0 + 1e-6))
    else:
        containment = {name: None for name in CHANNEL_ROWS}
    return containment


def _trigger_figures(mode: np.ndarray) -> dict[str, int]:
    """The ``trigger`` entry: steps per mode (start-up, rigid, adaptive) and :func:`mode_switches`."""
    return {
        "startup_steps": int(np.sum(mode == 0)),
        "rigid_steps": int(np.sum(mode == 1)),
        "adaptive_steps": int(np.sum(mode == 2)),
        **mode_switches(mode),
    }


def mode_switches(mode: np.ndarray) -> dict[str, int]:
    """Mode changes between rigid (1) and adaptive (2) on consecutive steps.

    Parameters
    ----------
    mode
        The applied mode per step (0 start-up, 1 rigid, 2 adaptive), as integers.

    Returns
    -------
    dict
        ``switches_to_adaptive`` (1 → 2), ``switches_to_rigid`` (2 → 1) and their sum ``switches``.
        A change from or to start-up (0) is not counted.
    """
    mode = np.asarray(mode).astype(int).ravel()
    before, after = mode[:-1], mode[1:]
    to_adaptive = int(np.sum((before == 1) & (after == 2)))
    to_rigid = int(np.sum((before == 2) & (after == 1)))
    return {"switches": to_adaptive + to_rigid, "switches_to_rigid": to_rigid, "switches_to_adaptive": to_adaptive}
