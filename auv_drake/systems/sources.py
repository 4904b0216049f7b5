"""Source systems: the current disturbance and the reference path (``docs/design.md`` §2–3)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from auv_drake.model.disturbance import sinusoidal_disturbance
from auv_drake.model.reference import PathShape
from auv_drake.scenario_sections import DisturbanceConfig

__all__ = ["CurrentDisturbance", "ReferencePath"]


class CurrentDisturbance(LeafSystem):
    """The ocean's action on the vehicle: ``τ_d(t)`` and an earth-frame current velocity.

    .. pydrake_system::

        name: CurrentDisturbance
        output_ports:
        - generalized_force
        - current_velocity

    ``generalized_force`` is ``τ_d(t) = s · a ⊙ sin(ω t + φ) + b`` (5: N, N, N, N m, N m; see
    :func:`auv_drake.model.disturbance.sinusoidal_disturbance`); ``current_velocity`` is the
    constant NED current ``V_c`` (3, m/s), which the plant turns into a relative velocity.
    ``plant_scale`` (``plant.disturbance_scale``, default 1) multiplies the whole ``τ_d(t)``, the
    bias included: the plant's disturbance beyond (or below) the one the design read from ``config``.
    """

    def __init__(self, config: DisturbanceConfig, plant_scale: float = 1.0) -> None:
        super().__init__()
        plant_scale = float(plant_scale)
        if not (np.isfinite(plant_scale) and plant_scale >= 0.0):
            raise ValueError(f"plant.disturbance_scale: must be finite and >= 0, got {plant_scale!r}")
        self._amplitude = np.asarray(config.amplitude, float)
        self._frequency = np.asarray(config.angular_frequency_rad_s, float)
        self._phase = np.asarray(config.phase_rad, float)
        self._bias = plant_scale * np.asarray(config.bias, float)
        self._scale = plant_scale * float(config.scale)
        self._current = np.asarray(config.current_velocity_m_s, float)
        time_only = {self.time_ticket()}
        self.DeclareVectorOutputPort("generalized_force", 5, self._calc_force, prerequisites_of_calc=time_only)
        self.DeclareVectorOutputPort(
            "current_velocity", 3, self._calc_current, prerequisites_of_calc={self.nothing_ticket()}
        )

    def force(self, t: float) -> np.ndarray:
        """``τ_d(t)`` without a context (for analysis and tests)."""
        return sinusoidal_disturbance(t, self._amplitude, self._frequency, self._phase, self._bias, self._scale)

    def _calc_force(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.force(context.get_time()))

    def _calc_current(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._current)


class ReferencePath(LeafSystem):
    """The reference ``η_r(t)`` and ``v_r(t)`` of a :class:`~auv_drake.model.reference.PathShape`.

    .. pydrake_system::

        name: ReferencePath
        output_ports:
        - pose
        - velocity
        - preview

    ``preview`` stacks ``(η_r(t + kT), u_sr(t + kT))`` for ``k = 0 … preview_steps`` (6 numbers per
    step): what a predictive controller with horizon ``preview_steps`` and period ``T`` needs.
    """

    def __init__(self, shape: PathShape, preview_steps: int = 0, period: float = 0.05) -> None:
        super().__init__()
        self._shape = shape
        self._preview_steps = int(preview_steps)
        self._period = float(period)
        self._steps = np.arange(self._preview_steps + 1)
        time_only = {self.time_ticket()}
        self.DeclareVectorOutputPort("pose", 5, self._calc_pose, prerequisites_of_calc=time_only)
        self.DeclareVectorOutputPort("velocity", 5, self._calc_velocity, prerequisites_of_calc=time_only)
        self.DeclareVectorOutputPort(
            "preview", 6 * (self._preview_steps + 1), self._calc_preview, prerequisites_of_calc=time_only
        )

    @property
    def shape(self) -> PathShape:
        return self._shape

    def _calc_pose(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._shape.evaluate(context.get_time()).pose)

    def _calc_velocity(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._shape.evaluate(context.get_time()).velocity)

    def preview(self, t: float) -> np.ndarray:
        """The ``preview`` port's value at time ``t`` as an array (steps + 1, 6)."""
        out = np.empty((self._preview_steps + 1, 10))
        self._shape.evaluate_into(t + self._period * self._steps, out)
        return out[:, :6].copy()  # η_r and u_sr

    def _calc_preview(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.preview(context.get_time()).reshape(-1))
