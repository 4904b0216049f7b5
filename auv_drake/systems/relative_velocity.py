"""Water-relative velocities for the channel controllers.

The decoupled channel models of eqs. (19)–(23) describe the hydrodynamics, which act on the
velocity relative to the water, ``ν_r = ν − ν_c`` with ``ν_c = (R(η)ᵀ V_c, 0, 0)`` the body-frame
image of the earth-frame current ``V_c`` (``auv_drake.model.dynamics``). The plant measures the
over-ground body velocity ``ν``. Fed the measured ``ν``, a channel controller sees a phantom
sideslip in a cross current (0.1 m/s of sway where the water-relative sway is nil) and answers it
with rudder the plant does not need. With a current estimate ``V̂_c``, this system hands the
channel controllers ``ν − ν̂_c`` and the command ``v_d − ν̂_c``; the pose and the angular rates pass
unchanged. Only the estimation error ``V_c − V̂_c`` is then left to the tube's disturbance bound.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from auv_drake.model.dynamics import STATE_SIZE, body_current_velocity

__all__ = ["WaterRelativeVelocity"]


class WaterRelativeVelocity(LeafSystem):
    """``(η, ν) ↦ (η, ν − ν̂_c)`` and ``v_d ↦ v_d − ν̂_c``, with direct feedthrough.

    .. pydrake_system::

        name: WaterRelativeVelocity
        input_ports:
        - state
        - speed_command
        - current_estimate (optional)
        output_ports:
        - relative_state
        - relative_speed_command

    With ``current_estimate`` unconnected (or non-finite) the outputs equal the inputs.
    """

    def __init__(self) -> None:
        super().__init__()
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._command_port = self.DeclareVectorInputPort("speed_command", 5)
        self._current_port = self.DeclareVectorInputPort("current_estimate", 3)
        self.DeclareVectorOutputPort("relative_state", STATE_SIZE, self._calc_state,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})
        self.DeclareVectorOutputPort("relative_speed_command", 5, self._calc_command,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})

    def body_current(self, context: Context) -> np.ndarray:
        """``ν̂_c`` (5) at the measured pose; zeros without a (finite) estimate."""
        if not self._current_port.HasValue(context):
            return np.zeros(5)
        current = self._current_port.Eval(context)
        pose = self._state_port.Eval(context)[:5]
        if not (np.all(np.isfinite(current)) and np.all(np.isfinite(pose))):
            return np.zeros(5)
        return body_current_velocity(pose, current)

    def _calc_state(self, context: Context, output: BasicVector) -> None:
        state = self._state_port.Eval(context).copy()
        state[5:] -= self.body_current(context)
        output.SetFromVector(state)

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._command_port.Eval(context) - self.body_current(context))
