"""``AuvPlant``: the 5-DOF REMUS model (``docs/design.md`` §2) as a Drake ``LeafSystem``.

The equations live in :mod:`auv_drake.model.dynamics`; this system only wraps them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.systems.framework import BasicVector, Context, ContinuousState, LeafSystem

from auv_drake.model.dynamics import (
    ACTUATION_SIZE,
    POSE_SIZE,
    STATE_SIZE,
    VELOCITY_SIZE,
    saturate_actuation,
    state_derivative,
)
from auv_drake.model.plant_model import plant_spec
from auv_drake.model.vehicle import VehicleParameters

if TYPE_CHECKING:
    from auv_drake.scenario import Scenario

__all__ = ["AuvPlant", "make_plant"]


def make_plant(scenario: Scenario) -> AuvPlant:
    """The true plant of ``scenario`` (:func:`auv_drake.model.plant_model.plant_spec`): its data file
    scaled by ``1 + δ_CD``, saturating at ``actuators``, starting at ``initial``. Every simulation
    builds its plant here (``docs/design.md`` §2.5)."""
    spec = plant_spec(scenario)
    return AuvPlant(spec.vehicle(), spec.delta_cd, scenario.actuators.magnitude(), scenario.initial.state())


class AuvPlant(LeafSystem):
    """The true AUV: 10 continuous states ``(η, ν)``.

    .. pydrake_system::

        name: AuvPlant
        input_ports:
        - actuation
        - disturbance
        - current_velocity (optional)
        output_ports:
        - pose
        - velocity
        - state

    Parameters
    ----------
    vehicle
        Coefficients (:func:`auv_drake.model.vehicle.load_vehicle`).
    delta_cd
        Multiplicative uncertainty on the hydrodynamic terms ``h(ν)`` of the true plant
        (paper: 0.2; a scenario's plant comes from :func:`make_plant`).
    actuator_limits
        ``|F_x|, |δ_r|, |δ_s|`` limits (N, rad, rad); the plant saturates its ``actuation`` input.
    initial_state
        Default ``(η0, ν0)``.

    Notes
    -----
    ``actuation`` is ``τ = (F_x, δ_r, δ_s)``; ``disturbance`` is ``τ_d`` (5 generalised forces);
    ``current_velocity`` is the earth-frame (NED) current in m/s, entering through the relative
    velocity; when it is not connected the water is still.
    """

    def __init__(
        self,
        vehicle: VehicleParameters,
        delta_cd: float = 0.0,
        actuator_limits: np.ndarray | None = None,
        initial_state: np.ndarray | None = None,
    ) -> None:
        super().__init__()
        self._vehicle = vehicle
        self._delta_cd = float(delta_cd)
        self._limits = (
            np.full(ACTUATION_SIZE, np.inf) if actuator_limits is None else np.asarray(actuator_limits, float)
        )
        self._mass_matrix_inverse = np.linalg.inv(vehicle.mass_matrix())
        initial = np.zeros(STATE_SIZE) if initial_state is None else np.asarray(initial_state, float)
        self.DeclareContinuousState(BasicVector(initial), POSE_SIZE, VELOCITY_SIZE, 0)
        self._actuation_port = self.DeclareVectorInputPort("actuation", ACTUATION_SIZE)
        self._disturbance_port = self.DeclareVectorInputPort("disturbance", VELOCITY_SIZE)
        self._current_port = self.DeclareVectorInputPort("current_velocity", 3)
        state_ticket = {self.all_state_ticket()}
        self.DeclareVectorOutputPort("pose", POSE_SIZE, self._calc_pose, prerequisites_of_calc=state_ticket)
        self.DeclareVectorOutputPort("velocity", VELOCITY_SIZE, self._calc_velocity, prerequisites_of_calc=state_ticket)
        self.DeclareVectorOutputPort("state", STATE_SIZE, self._calc_state, prerequisites_of_calc=state_ticket)

    @property
    def vehicle(self) -> VehicleParameters:
        return self._vehicle

    @property
    def delta_cd(self) -> float:
        return self._delta_cd

    @property
    def actuator_limits(self) -> np.ndarray:
        return self._limits.copy()

    def set_state(self, context: Context, state: np.ndarray) -> None:
        """Write ``(η, ν)`` into this system's context."""
        context.get_mutable_continuous_state_vector().SetFromVector(np.asarray(state, float))

    def _state(self, context: Context) -> np.ndarray:
        return context.get_continuous_state_vector().CopyToVector()

    def _calc_pose(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._state(context)[:POSE_SIZE])

    def _calc_velocity(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._state(context)[POSE_SIZE:])

    def _calc_state(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._state(context))

    def DoCalcTimeDerivatives(self, context: Context, derivatives: ContinuousState) -> None:
        state = self._state(context)
        actuation = saturate_actuation(self._actuation_port.Eval(context), self._limits)
        disturbance = self._disturbance_port.Eval(context)
        current = self._current_port.Eval(context) if self._current_port.HasValue(context) else None
        derivatives.get_mutable_vector().SetFromVector(
            state_derivative(
                self._vehicle,
                state,
                actuation,
                disturbance,
                self._delta_cd,
                current,
                self._mass_matrix_inverse,
            )
        )
