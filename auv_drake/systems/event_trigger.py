"""``EventTriggerSystem``: the event trigger (paper Algorithm 2, line 3) as a Drake ``LeafSystem``.

The law is :class:`auv_drake.control.tube.trigger.EventTrigger`; this system keeps its memory as
discrete state and computes the mode with direct feedthrough from the step-``k`` speed command and
measurement (no sample of delay between the guidance and the tube MPC,
:mod:`auv_drake.systems.controllers`).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.containers import namedview
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from auv_drake.control.statistics import Statistics
from auv_drake.control.tube.trigger import EventTrigger
from auv_drake.model.dynamics import STATE_SIZE

__all__ = ["EventTriggerSystem", "TriggerStep"]


class EventTriggerSystem(LeafSystem):
    """Event trigger with start-up mode (paper Algorithm 2, line 3; :mod:`auv_drake.control.tube.trigger`).

    .. pydrake_system::

        name: EventTriggerSystem
        input_ports:
        - speed_command
        - state
        - path_acquired (optional)
        output_ports:
        - mode
        - step_result

    ``mode`` is a :class:`~auv_drake.control.tube.trigger.TubeMode` as a float (0 startup, 1 rigid,
    2 flexible), computed with direct feedthrough from the step-``k`` speed command and the
    measured surge speed; ``path_acquired`` (the guidance's flag, taken as 1 when unconnected) gates
    the engagement. ``step_result`` is a :data:`TriggerStep` (the mode and the new memory).
    The trigger's step time goes to ``stats`` (``"trigger.step"``), reset at initialization.
    """

    def __init__(self, trigger: EventTrigger, period: float, stats: Statistics | None = None) -> None:
        super().__init__()
        self._trigger = trigger
        self.stats = Statistics() if stats is None else stats
        self._memory_index = self.DeclareDiscreteState(trigger.get_memory())
        self._command_port = self.DeclareVectorInputPort("speed_command", 5)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._acquired_port = self.DeclareVectorInputPort("path_acquired", 1)
        self._result_port = self.DeclareVectorOutputPort(
            "step_result",
            len(TriggerStep.get_fields()),
            self._calc_step,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.discrete_state_ticket(self._memory_index)},
        )
        self.DeclareVectorOutputPort(
            "mode",
            1,
            self._calc_mode,
            prerequisites_of_calc={self.cache_entry_ticket(self._result_port.cache_entry().cache_index())},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationPublishEvent(lambda context: self.stats.reset())

    @property
    def trigger(self) -> EventTrigger:
        return self._trigger

    def _calc_step(self, context: Context, output: BasicVector) -> None:
        start = self.stats.clock()
        trigger = self._trigger
        trigger.set_memory(context.get_discrete_state(self._memory_index).get_value())
        acquired = (not self._acquired_port.HasValue(context)) or self._acquired_port.Eval(context)[0] > 0.5
        mode = trigger.step(self._command_port.Eval(context)[0], self._state_port.Eval(context)[5], acquired)
        output.SetFromVector(np.concatenate([[float(mode)], trigger.get_memory()]))
        self.stats.record("trigger.step", start)

    def _calc_mode(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, TriggerStep(self._result_port.Eval(context)).mode)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        result = TriggerStep(self._result_port.Eval(context))
        discrete_state.set_value(self._memory_index, [getattr(result, f) for f in EventTrigger.MEMORY_FIELDS])


TriggerStep = namedview("TriggerStep", ["mode", *EventTrigger.MEMORY_FIELDS])
"""Layout of the trigger's ``step_result`` port: the mode, then the trigger's new memory."""
