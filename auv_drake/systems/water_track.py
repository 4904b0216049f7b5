"""``WaterTrackSensor``: a DVL water-track measurement of the body-frame velocity through the water.

A Doppler velocity log in water-track mode (REMUS 100 carries an RDI DVL) measures the vehicle's
linear velocity relative to the water mass, in body axes::

    ν_r,lin = (u, v, w) − R(η)ᵀ V_c,

``R(η) = R_z(ψ) R_y(θ)`` (:func:`auv_drake.model.dynamics.rotation_earth_from_body`, no roll). The
sensor adds white Gaussian noise, one independent sample per body axis and per control period,
optionally a scale bias and dropouts (``sensors.water_track``, :class:`auv_drake.model.sensors.WaterTrackErrorConfig`).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from auv_drake.model.dynamics import POSE_SIZE, STATE_SIZE, body_current_velocity
from auv_drake.model.sensors import sample

__all__ = ["WaterTrackSensor", "water_relative_velocity"]

_SIZE = 3


def water_relative_velocity(state: np.ndarray, current: np.ndarray) -> np.ndarray:
    """The noiseless water-track value ``(u, v, w) − R(η)ᵀ V_c`` (3, body frame, m/s).

    Parameters
    ----------
    state
        Plant state ``(η, ν)`` (10).
    current
        NED current ``V_c`` (3, m/s).

    Returns
    -------
    numpy.ndarray
        The body-frame linear velocity through the water.
    """
    state = np.asarray(state, dtype=float)
    return state[POSE_SIZE : POSE_SIZE + _SIZE] - body_current_velocity(state[:POSE_SIZE], current)[:_SIZE]


def _noise_sample(seed: int, index: int) -> np.ndarray:
    """Standard normal sample ``index`` of the sequence ``seed`` (3; counter-based, so reproducible)."""
    return sample(seed, index, _SIZE)[0]


class WaterTrackSensor(LeafSystem):
    """DVL water-track sensor: the body-frame velocity through the water, with white noise.

    .. pydrake_system::

        name: WaterTrackSensor
        input_ports:
        - state
        - current_velocity
        output_ports:
        - water_relative_velocity

    ``water_relative_velocity`` (3, m/s) is ``(u, v, w) − R(η)ᵀ V_c + σ n_k`` on ``[t_k, t_{k+1})``,
    ``t_k = k T``, with ``state`` the plant state ``(η, ν)`` (10), ``current_velocity`` the true NED
    current ``V_c`` (3) and ``n_k`` a standard normal 3-vector held as discrete state. The velocity
    part is direct feedthrough, so a system sampling the port at ``t_k`` (the estimator's periodic
    update) reads the value at ``t_k``: a sampled sensor with no delay. The noise is a discrete-state
    generator rather than a ``RandomSource``: ``n_k`` is drawn from
    ``numpy.random.default_rng((seed, k))`` by a periodic update at ``t_k`` (the sample index ``k``
    is discrete state too), so the sequence depends only on ``seed``, not on how many random
    systems the process built before (a ``RandomSource``'s default context seed does), and a run
    is reproducible in its default context. An update simultaneous with the estimator's is not seen
    by it, so the estimator's step ``k`` uses ``n_{k−1}`` (``n_0`` at ``t_0``): each sample is used
    exactly once.

    With ``scale_bias`` ``s`` the sample is ``(1 + s) ν_r,lin + σ n_k``; with ``dropout_probability``
    ``p`` each sample (but the first) is lost with probability ``p`` (the uniform drawn after ``n_k``
    from the same generator, so the noise sequence does not change) and the port reads NaN: the
    estimator skips the water-track rows for that step and counts it.

    Parameters
    ----------
    period
        Sampling period ``T`` (s): the control period.
    noise_std
        ``σ`` (m/s, every axis); 0: noiseless.
    seed
        Seed of the noise sequence.
    scale_bias
        ``s`` (fraction).
    dropout_probability
        ``p`` in ``[0, 1)``.
    """

    def __init__(self, period: float, noise_std: float = 0.0, seed: int = 0, scale_bias: float = 0.0,
                 dropout_probability: float = 0.0) -> None:
        super().__init__()
        if not period > 0.0:
            raise ValueError(f"period: must be positive, got {period!r}")
        if not noise_std >= 0.0:
            raise ValueError(f"noise_std: must be a non-negative number, got {noise_std!r}")
        self._period = float(period)
        self._noise_std = float(noise_std)
        if not 0.0 <= dropout_probability < 1.0:
            raise ValueError(f"dropout_probability: must lie in [0, 1), got {dropout_probability!r}")
        self._seed = int(seed)
        self._scale_bias = float(scale_bias)
        self._dropout = float(dropout_probability)
        initial = np.concatenate([[1.0], _noise_sample(self._seed, 0), [0.0]])  # next index, n_0, dropped
        self._noise_index = self.DeclareDiscreteState(BasicVector(initial))
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._current_port = self.DeclareVectorInputPort("current_velocity", _SIZE)
        self.DeclareVectorOutputPort("water_relative_velocity", _SIZE, self._calc)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)

    @property
    def period(self) -> float:
        return self._period

    @property
    def noise_std(self) -> float:
        return self._noise_std

    @property
    def seed(self) -> int:
        return self._seed

    def noise(self, context: Context) -> np.ndarray:
        """The standard normal sample ``n`` held in ``context`` (this system's context)."""
        return context.get_discrete_state(self._noise_index).get_value()[1 : 1 + _SIZE].copy()

    def _calc(self, context: Context, output: BasicVector) -> None:
        held = context.get_discrete_state(self._noise_index).get_value()
        if held[-1] > 0.5:
            output.SetFromVector(np.full(_SIZE, np.nan))
            return
        value = water_relative_velocity(self._state_port.Eval(context), self._current_port.Eval(context))
        if self._scale_bias != 0.0:
            value = (1.0 + self._scale_bias) * value
        if self._noise_std > 0.0:
            value = value + self._noise_std * held[1 : 1 + _SIZE]
        output.SetFromVector(value)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        index = int(context.get_discrete_state(self._noise_index).get_value()[0])
        normal, uniform = sample(self._seed, index, _SIZE)
        dropped = float(index > 0 and uniform < self._dropout)
        discrete_state.set_value(self._noise_index, np.concatenate([[index + 1.0], normal, [dropped]]))
