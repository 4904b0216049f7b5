"""``CurrentEstimatorSystem``: the online ocean-current EKF as a Drake ``LeafSystem``.

The filter lives in :mod:`auv_drake.control.estimation.current_estimator`; this system keeps its memory as
discrete state and runs one filter step per control period.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from auv_drake.control.estimation.current_bound import bounded_current
from auv_drake.control.estimation.current_estimator import CurrentEstimator
from auv_drake.model.dynamics import ACTUATION_SIZE, STATE_SIZE

__all__ = ["CurrentEstimatorSystem"]


class CurrentEstimatorSystem(LeafSystem):
    """Earth-frame current estimate from the measured state and the applied actuation.

    .. pydrake_system::

        name: CurrentEstimatorSystem
        input_ports:
        - state
        - actuation
        - water_relative_velocity (when the filter's config has water_track)
        output_ports:
        - current_estimate

    At each ``t_k = k T`` a periodic discrete update reads ``state`` (the measurement ``(η_k, ν_k)``)
    and ``actuation``, which at that instant still holds ``τ_{k−1}``, the input applied on
    ``[t_{k−1}, t_k)`` (the controller's own update at ``t_k`` is simultaneous and is not seen), and
    runs :meth:`CurrentEstimator.step`. ``current_estimate`` (3, NED, m/s) is read from the discrete
    state only (no direct feedthrough): on ``[t_k, t_{k+1})`` it is the estimate given the
    measurements up to ``t_k``, so a controller reading it at ``t_{k+1}`` sees the estimate of step
    ``k`` (one period of delay, no algebraic loop). A non-finite measurement or actuation leaves the
    estimate held and is counted (:meth:`faults`); so is an exception of the filter step.

    When the filter's configuration has ``water_track``, the system also has the input port
    ``water_relative_velocity`` (3, body frame, m/s; a DVL water-track sample,
    :class:`auv_drake.systems.water_track.WaterTrackSensor`), read at ``t_k`` with ``state`` and
    passed to the filter step; left unconnected, the filter runs on ``ν`` alone (each step counted
    in ``water_track_faults``).

    ``current_estimate`` is the filter's estimate projected onto the ball ``|V̂_c| ≤ c̄`` of the
    currents the design covers (:func:`auv_drake.scenario.design_current_speed`): the filter runs
    unconstrained, the controllers never see more current than their certificate assumes, and a
    design for still water (``c̄ = 0``) sees none.

    Parameters
    ----------
    estimator
        The filter (its current memory is the default discrete state).
    current_speed_max
        ``c̄`` (m/s); ``None``: no projection.
    """

    def __init__(self, estimator: CurrentEstimator, current_speed_max: float | None = None) -> None:
        super().__init__()
        if current_speed_max is not None and not current_speed_max >= 0.0:
            raise ValueError(f"current_speed_max: must be a non-negative number, got {current_speed_max!r}")
        self._estimator = estimator
        self._current_speed_max = current_speed_max
        self._memory_index = self.DeclareDiscreteState(estimator.get_memory())
        self._exception_index = self.DeclareDiscreteState(np.zeros(1))
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._actuation_port = self.DeclareVectorInputPort("actuation", ACTUATION_SIZE)
        self._water_port = (
            self.DeclareVectorInputPort("water_relative_velocity", 3) if estimator.water_track else None
        )
        current = CurrentEstimator.memory_current_slice()
        self.DeclareVectorOutputPort(
            "current_estimate",
            3,
            lambda context, output: output.SetFromVector(
                self.bounded_current(context.get_discrete_state(self._memory_index).get_value()[current])
            ),
            prerequisites_of_calc={self.discrete_state_ticket(self._memory_index)},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(estimator.period, 0.0, self._update)

    @property
    def estimator(self) -> CurrentEstimator:
        return self._estimator

    def bounded_current(self, current: np.ndarray) -> np.ndarray:
        """``current`` projected onto ``|V̂_c| ≤ c̄`` (unchanged without a bound)."""
        return bounded_current(current, self._current_speed_max)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        estimator = self._estimator
        memory = context.get_discrete_state(self._memory_index).get_value()
        estimator.set_memory(memory)
        try:
            water = None
            if self._water_port is not None and self._water_port.HasValue(context):
                water = self._water_port.Eval(context)
            estimator.step(self._state_port.Eval(context), self._actuation_port.Eval(context), water)
        except Exception:  # noqa: BLE001 - a failing estimator step must not stop the run
            estimator.set_memory(memory)
            count = context.get_discrete_state(self._exception_index).get_value() + 1.0
            discrete_state.set_value(self._exception_index, count)
            return
        discrete_state.set_value(self._memory_index, estimator.get_memory())

    def memory(self, context: Context) -> np.ndarray:
        """The filter memory held in ``context`` (this system's context)."""
        return context.get_discrete_state(self._memory_index).get_value().copy()

    def faults(self, context: Context) -> dict[str, int]:
        """Steps held for a non-finite input, filter exceptions and skipped water-track samples, from
        this system's context."""
        counters = CurrentEstimator.memory_counters(self.memory(context))
        exceptions = context.get_discrete_state(self._exception_index).get_value()[0]
        return {
            "non_finite_inputs": counters["faults"],
            "exceptions": int(exceptions),
            "steps": counters["steps"],
            "water_track_faults": counters["water_track_faults"],
        }
