"""The online controllers as Drake ``LeafSystem``s (SPEC 5, 8; issue 4).

Each system wraps a plain numerical object from :mod:`auv_drake.control` and keeps that object's
memory in its own discrete state, so a context fully describes the controller.

Timing semantics (SPEC 8): the chain LMPC → trigger → tube MPC must not add a sample of delay per
stage. ``LmpcGuidanceSystem`` and ``EventTriggerSystem`` therefore compute their outputs with
*direct feedthrough* from their inputs and their (pre-update) memory; the result of the step,
including the new memory, is one cached output (``step_result``) that both the public output ports
and the system's own periodic discrete update read, so every QP is solved once per period. The
``TubeMpcSystem`` (and ``NominalMpcSystem``) update their discrete state at ``t_k`` from the
measurement at ``t_k`` and the step-``k`` speed command and mode; the plant reads the actuation
from that state, so ``τ`` on ``[t_k, t_{k+1})`` is computed from the step-``k`` measurement.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from auv_drake.control.lmpc import LmpcGuidance

__all__ = ["LmpcGuidanceSystem"]


class LmpcGuidanceSystem(LeafSystem):
    """Kinematic LMPC guidance (SPEC 5, paper eqs. 24–30).

    .. pydrake_system::

        name: LmpcGuidanceSystem
        input_ports:
        - state
        - reference_preview
        output_ports:
        - speed_command
        - step_result

    ``state`` is the measured plant state (10; the pose is used); ``reference_preview`` the
    :class:`~auv_drake.systems.sources.ReferencePath` ``preview`` port (η_r and u_sr at
    ``t + kT``, ``k = 0 … N``). ``speed_command`` is ``v_d`` (eq. 30).
    """

    def __init__(self, guidance: LmpcGuidance, initial_speed: np.ndarray) -> None:
        super().__init__()
        self._guidance = guidance
        n = guidance.horizon
        guidance.set_memory(np.zeros(guidance.memory_size))
        memory = guidance.get_memory()
        memory[:5] = initial_speed
        self._memory_size = memory.size
        self._memory_index = self.DeclareDiscreteState(memory)
        self._state_port = self.DeclareVectorInputPort("state", 10)
        self._preview_port = self.DeclareVectorInputPort("reference_preview", 6 * (n + 1))
        self._result_port = self.DeclareVectorOutputPort(
            "step_result", 5 + self._memory_size, self._calc_step,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.discrete_state_ticket(self._memory_index),
                                   self.time_ticket()},
        )
        self.DeclareVectorOutputPort(
            "speed_command", 5, self._calc_command,
            prerequisites_of_calc={self.cache_entry_ticket(self._result_port.cache_entry().cache_index())},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(guidance.period, 0.0, self._update)

    @property
    def guidance(self) -> LmpcGuidance:
        return self._guidance

    def _calc_step(self, context: Context, output: BasicVector) -> None:
        guidance = self._guidance
        guidance.set_memory(context.get_discrete_state(self._memory_index).get_value())
        preview = self._preview_port.Eval(context).reshape(-1, 6)
        pose = self._state_port.Eval(context)[:5]
        v_d = guidance.step(context.get_time(), pose, preview[:, :5], preview[:, 5])
        output.SetFromVector(np.concatenate([v_d, guidance.get_memory()]))

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._result_port.Eval(context)[:5])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        discrete_state.set_value(self._memory_index, self._result_port.Eval(context)[5:])
