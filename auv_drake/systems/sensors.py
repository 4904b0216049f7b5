"""Navigation sensors between the plant and the controllers (``docs/design.md`` §7.2).

``DvlBottomTrack``, ``Ahrs`` and ``DepthSensor`` sample the true plant state once per control
period with the error models of :mod:`auv_drake.model.sensors`; ``DeadReckoning`` integrates the
measured velocity and attitude to a horizontal position; ``MeasuredState`` assembles the
10-vector ``(η̂, ν̂)`` the guidance, controllers and estimator read in place of the true state.

Timing (every system updates periodically at ``t_k = k T``, as the controllers do). A sensor
without ``delay`` is direct feedthrough of the true state plus the error sample held in its
discrete state, so a controller sampling it at ``t_k`` reads the state at ``t_k`` (the error
sample is redrawn by the sensor's own update at ``t_k``, which the simultaneous controller update
does not see: step ``k`` uses sample ``k − 1``, step 0 sample 0; every sample is used once). With
``delay`` the sensor's update at ``t_k`` stores the whole measurement of ``x(t_k)`` and the output
is that stored value, so step ``k`` reads the measurement of ``x(t_{k−1})``: exactly one period
late (step 0 reads the measurement of ``x(t_0)``, stored by an initialization event).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from auv_drake.model.dynamics import POSE_SIZE, STATE_SIZE, rotation_earth_from_body
from auv_drake.model.sensors import (
    AhrsConfig,
    DepthConfig,
    DvlConfig,
    ahrs_measurement,
    averaging_weight,
    bottom_track,
    depth_fusion_step,
    depth_measurement,
    sample,
)

__all__ = ["SampledSensor", "DvlBottomTrack", "Ahrs", "DepthSensor", "DeadReckoning", "MeasuredState"]


class SampledSensor(LeafSystem):
    """A sensor of the plant state sampled every period: ``measure(state, n_k)`` with noise and
    dropouts drawn from :func:`auv_drake.model.sensors.sample`.

    .. pydrake_system::

        name: SampledSensor
        input_ports:
        - state
        output_ports:
        - (one port per entry of outputs)

    Discrete state: ``(k, dropped_k, n_k, held measurement, dropout count)`` and the running average.
    A dropped sample reads NaN on every output port (the first sample is never dropped). With
    ``averaging`` ``α < 1`` the output is the exponential average ``a_k = a_{k−1} + α (m_k − a_{k−1})``
    of the samples ``m_k`` (``a_0 = m_0``; a dropped sample leaves it unchanged): a DVL's ensemble
    averaging of its pings, white noise scaled by ``sqrt(α / (2 − α))``, a lag of about
    ``T (1 − α) / α`` on a ramp.

    Parameters
    ----------
    period
        ``T`` (s).
    size
        Length of the measurement vector.
    measure
        ``(state (10), normal (size)) → measurement (size)``: the pure error model.
    outputs
        Output port name → slice of the measurement.
    seed
        Seed of the noise and dropout sequence.
    dropout_probability
        Probability that a sample is lost.
    delay
        Deliver each sample one period late.
    averaging
        ``α`` in ``(0, 1]``; 1: no averaging.
    raw_outputs
        Output port name → slice of the raw samples ``m_k`` (not averaged; NaN when dropped).
    """

    def __init__(self, period: float, size: int, measure: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 outputs: dict[str, slice], seed: int, dropout_probability: float = 0.0, delay: bool = False,
                 averaging: float = 1.0, raw_outputs: dict[str, slice] | None = None) -> None:
        super().__init__()
        if not period > 0.0:
            raise ValueError(f"period: must be positive, got {period!r}")
        if not 0.0 <= dropout_probability < 1.0:
            raise ValueError(f"dropout_probability: must lie in [0, 1), got {dropout_probability!r}")
        self._period = float(period)
        self._size = int(size)
        self._measure = measure
        self._seed = int(seed)
        self._dropout = float(dropout_probability)
        self._delay = bool(delay)
        if not 0.0 < averaging <= 1.0:
            raise ValueError(f"averaging: must lie in (0, 1], got {averaging!r}")
        self._alpha = float(averaging)
        normal, _ = sample(self._seed, 0, self._size)
        initial = np.concatenate([[1.0, 0.0], normal, np.full(self._size, np.nan), [0.0]])
        self._index = self.DeclareDiscreteState(BasicVector(initial))
        self._average_index = self.DeclareDiscreteState(BasicVector(np.full(self._size, np.nan)))
        self._raw_index = self.DeclareDiscreteState(BasicVector(np.full(self._size, np.nan)))  # delay: m_{k-1}
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        tickets = {self.discrete_state_ticket(self._index), self.discrete_state_ticket(self._average_index),
                   self.discrete_state_ticket(self._raw_index)}
        if not self._delay:
            tickets.add(self.input_port_ticket(self._state_port.get_index()))
        for name, part in outputs.items():
            width = len(range(*part.indices(self._size)))
            self.DeclareVectorOutputPort(name, width, self._make_calc(part, self.measurement),
                                         prerequisites_of_calc=tickets)
        for name, part in (raw_outputs or {}).items():
            width = len(range(*part.indices(self._size)))
            self.DeclareVectorOutputPort(name, width, self._make_calc(part, self.raw_measurement),
                                         prerequisites_of_calc=tickets)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        if self._delay:
            self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

    @property
    def period(self) -> float:
        return self._period

    @property
    def delay(self) -> bool:
        return self._delay

    def _split(self, values: np.ndarray) -> tuple[int, bool, np.ndarray, np.ndarray, float]:
        n = self._size
        return (int(values[0]), bool(values[1] > 0.5), values[2 : 2 + n], values[2 + n : 2 + 2 * n], values[-1])

    def _make_calc(self, part: slice, read: Callable[[Context], np.ndarray]) -> Callable[[Context, BasicVector], None]:
        def calc(context: Context, output: BasicVector) -> None:
            output.SetFromVector(read(context)[part])

        return calc

    def raw_measurement(self, context: Context) -> np.ndarray:
        """The raw sample ``m_k`` (not averaged) this sensor holds in ``context`` (NaN when dropped)."""
        _, dropped, normal, _, _ = self._split(context.get_discrete_state(self._index).get_value())
        if self._delay:
            return context.get_discrete_state(self._raw_index).get_value().copy()
        if dropped:
            return np.full(self._size, np.nan)
        return np.asarray(self._measure(self._state_port.Eval(context), normal), float)

    def measurement(self, context: Context) -> np.ndarray:
        """The whole measurement vector this sensor outputs in ``context`` (NaN for a dropped sample)."""
        _, dropped, normal, held, _ = self._split(context.get_discrete_state(self._index).get_value())
        if self._delay:
            return held.copy()
        if dropped:
            return np.full(self._size, np.nan)
        return self._averaged(context, self.raw_measurement(context))

    def _averaged(self, context: Context, raw: np.ndarray) -> np.ndarray:
        previous = context.get_discrete_state(self._average_index).get_value()
        if self._alpha >= 1.0 or not np.all(np.isfinite(previous)):
            return raw
        return previous + self._alpha * (raw - previous)

    def _draw(self, index: int) -> tuple[np.ndarray, bool]:
        normal, uniform = sample(self._seed, index, self._size)
        return normal, bool(index > 0 and uniform < self._dropout)

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        values = context.get_discrete_state(self._index).get_value().copy()
        n = self._size
        values[2 + n : 2 + 2 * n] = self._measure(self._state_port.Eval(context), values[2 : 2 + n])
        discrete_state.set_value(self._index, values)
        discrete_state.set_value(self._average_index, values[2 + n : 2 + 2 * n])
        discrete_state.set_value(self._raw_index, values[2 + n : 2 + 2 * n])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        index, _, _, _, count = self._split(context.get_discrete_state(self._index).get_value())
        if not self._delay:  # the average takes in the sample read at t_k
            read = self.measurement(context)
            if np.all(np.isfinite(read)):
                discrete_state.set_value(self._average_index, read)
        normal, dropped = self._draw(index)
        held = np.full(self._size, np.nan)
        if self._delay:
            raw = np.full(self._size, np.nan)
            if not dropped:
                raw = np.asarray(self._measure(self._state_port.Eval(context), normal), float)
                held = self._averaged(context, raw)
                discrete_state.set_value(self._average_index, held)
            discrete_state.set_value(self._raw_index, raw)
        values = np.concatenate([[index + 1.0, float(dropped)], normal, held, [count + float(dropped)]])
        discrete_state.set_value(self._index, values)

    def dropouts(self, context: Context) -> int:
        """Samples dropped so far (this system's context)."""
        return int(context.get_discrete_state(self._index).get_value()[-1])


class DvlBottomTrack(SampledSensor):
    """DVL bottom track: ``ping_velocity`` (3, body frame over ground, m/s) ``= (1 + s)(u, v, w) + σ n_k``
    and ``velocity``, its average over ``averaging_time_s`` (the same without averaging), both NaN for a
    dropped sample (:class:`auv_drake.model.sensors.DvlConfig`). Dead reckoning integrates the pings
    (an average's lag would integrate to a position error ``τ Δv`` after every speed change), the
    controllers read the average."""

    def __init__(self, period: float, config: DvlConfig) -> None:
        s, sigma = config.scale_bias, config.noise_std_m_s
        super().__init__(period, 3, lambda state, n: bottom_track(state[POSE_SIZE:POSE_SIZE + 3], s, sigma, n),
                         {"velocity": slice(0, 3)}, config.seed, config.dropout_probability, config.delay,
                         averaging_weight(period, config.averaging_time_s), {"ping_velocity": slice(0, 3)})
        self.config = config


class Ahrs(SampledSensor):
    """AHRS: ``attitude`` ``(θ, ψ)`` (rad) and ``rates`` ``(q, r)`` (rad/s), each true + bias + noise
    (:class:`auv_drake.model.sensors.AhrsConfig`)."""

    def __init__(self, period: float, config: AhrsConfig) -> None:
        bias, sigma = config.bias(), config.noise_std()
        super().__init__(period, 4, lambda state, n: ahrs_measurement(state[[3, 4, 8, 9]], bias, sigma, n),
                         {"attitude": slice(0, 2), "rates": slice(2, 4)}, config.seed, 0.0, config.delay)
        self.config = config


class DepthSensor(SampledSensor):
    """Depth sensor: ``depth`` (1, m) ``= z + bias + σ n_k`` (:class:`auv_drake.model.sensors.DepthConfig`)."""

    def __init__(self, period: float, config: DepthConfig) -> None:
        bias, sigma = config.bias_m, config.noise_std_m
        super().__init__(period, 1, lambda state, n: depth_measurement(state[2], bias, sigma, n),
                         {"depth": slice(0, 1)}, config.seed, 0.0, config.delay)
        self.config = config


class _MeasuredInputs:
    """Optional sensor ports of a consumer: the true state's rows where a port is not declared."""

    def __init__(self, system: LeafSystem, velocity: bool, attitude: bool) -> None:
        self.state = system.DeclareVectorInputPort("state", STATE_SIZE)
        self.velocity = system.DeclareVectorInputPort("velocity", 3) if velocity else None
        self.attitude = system.DeclareVectorInputPort("attitude", 2) if attitude else None

    def read(self, context: Context, held_velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """``(true state, attitude, velocity, dropped)``; a NaN velocity sample is replaced by
        ``held_velocity`` (``dropped`` true)."""
        state = self.state.Eval(context)
        attitude = state[3:5] if self.attitude is None else self.attitude.Eval(context)
        velocity = state[POSE_SIZE:POSE_SIZE + 3] if self.velocity is None else self.velocity.Eval(context)
        dropped = not np.all(np.isfinite(velocity))
        return state, attitude, (held_velocity if dropped else velocity), dropped


class DeadReckoning(LeafSystem):
    """Horizontal position by dead reckoning (:func:`auv_drake.model.sensors.dead_reckoning_step`).

    .. pydrake_system::

        name: DeadReckoning
        input_ports:
        - state
        - velocity (with the DVL)
        - attitude (with the AHRS)
        - depth (with depth fusion)
        output_ports:
        - position
        - depth (with depth fusion)

    At each ``t_k`` the update stores ``p̂_k`` and the earth-frame rate ``R(θ̂_k, ψ̂_k) v̂_k``, with the
    measured attitude and DVL velocity (the true ones from ``state`` when those ports are not
    declared); ``position`` (2: ``x̂, ŷ``) on ``[t_k, t_{k+1})`` is ``p̂_k + (t − t_k) R v̂_k``, so at
    ``t_{k+1}`` it is the forward-Euler step from the samples at ``t_k`` (no direct feedthrough). A
    dropped DVL sample (NaN) is replaced by the last valid one and counted (:meth:`dropouts`).
    The integration starts from ``initial_position``, the known initial fix.

    With ``depth_gain`` the vertical position is fused with the depth sensor's sample at each
    ``t_k`` (:func:`auv_drake.model.sensors.depth_fusion_step`) and output on ``depth`` (1: ``ẑ``),
    extrapolated with the vertical rate as the horizontal position is.

    Parameters
    ----------
    period
        ``T`` (s).
    initial_position
        ``(x, y, z)`` at ``t = 0``.
    initial_velocity
        ``(u, v, w)`` held before the first valid DVL sample.
    velocity, attitude
        Declare the measured ``velocity`` / ``attitude`` ports.
    depth_gain
        ``K`` of the depth fusion in ``(0, 1]``: declare the ``depth`` input (the depth sensor) and
        output; None: no depth fusion.
    """

    def __init__(self, period: float, initial_position: np.ndarray, initial_velocity: np.ndarray,
                 velocity: bool = True, attitude: bool = True, depth_gain: float | None = None) -> None:
        super().__init__()
        self._period = float(period)
        if depth_gain is not None and not 0.0 < depth_gain <= 1.0:
            raise ValueError(f"depth_gain: must lie in (0, 1], got {depth_gain!r}")
        self._depth_gain = depth_gain
        # position (3), earth-frame rate (3), t_k, last valid body velocity (3), dropouts
        initial = np.concatenate([np.asarray(initial_position, float)[:3], np.zeros(3), [0.0],
                                  np.asarray(initial_velocity, float)[:3], [0.0]])
        self._index = self.DeclareDiscreteState(BasicVector(initial))
        self._inputs = _MeasuredInputs(self, velocity, attitude)
        tickets = {self.time_ticket(), self.discrete_state_ticket(self._index)}
        self.DeclareVectorOutputPort("position", 2, self._calc, prerequisites_of_calc=tickets)
        self._depth = None
        if depth_gain is not None:
            self._depth = self.DeclareVectorInputPort("depth", 1)
            self.DeclareVectorOutputPort("depth", 1, self._calc_depth, prerequisites_of_calc=tickets)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)

    def _position(self, context: Context) -> np.ndarray:
        values = context.get_discrete_state(self._index).get_value()
        return values[0:3] + (context.get_time() - values[6]) * values[3:6]

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._position(context)[:2])

    def _calc_depth(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._position(context)[2:3])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        values = context.get_discrete_state(self._index).get_value()
        _, attitude, velocity, dropped = self._inputs.read(context, values[7:10])
        rate = rotation_earth_from_body(float(attitude[0]), float(attitude[1])) @ velocity
        position = self._position(context)
        if self._depth is not None:  # the prediction p̂_k⁻ corrected by the depth sample at t_k
            position[2] = depth_fusion_step(values[2], values[5], float(self._depth.Eval(context)[0]),
                                            self._depth_gain, context.get_time() - values[6])
        discrete_state.set_value(self._index, np.concatenate([
            position, rate, [context.get_time()], velocity, [values[10] + float(dropped)]]))

    def dropouts(self, context: Context) -> int:
        """Steps that dead-reckoned on a held DVL sample (this system's context)."""
        return int(context.get_discrete_state(self._index).get_value()[10])


class MeasuredState(LeafSystem):
    """The measured state ``(x̂, ŷ, ẑ, θ̂, ψ̂, û, v̂, ŵ, q̂, r̂)`` from the sensors that are on.

    .. pydrake_system::

        name: MeasuredState
        input_ports:
        - state
        - velocity (with the DVL)
        - attitude (with the AHRS)
        - rates (with the AHRS)
        - depth (with the depth sensor)
        - position (with navigation)
        output_ports:
        - measured_state

    Rows of a sensor that is off (its port not declared) are the true ``state``'s. Direct
    feedthrough: a controller sampling ``measured_state`` at ``t_k`` reads the sensors' values at
    ``t_k``. A dropped DVL sample (NaN) is replaced by the last valid one, held in discrete state
    by the update at every ``t_k``, and counted (:meth:`dropouts`).

    Parameters
    ----------
    period
        ``T`` (s).
    initial_velocity
        ``(u, v, w)`` held before the first valid DVL sample.
    dvl, ahrs, depth, navigation
        Which sensor ports to declare.
    """

    def __init__(self, period: float, initial_velocity: np.ndarray, dvl: bool, ahrs: bool, depth: bool,
                 navigation: bool) -> None:
        super().__init__()
        self._index = self.DeclareDiscreteState(BasicVector(np.concatenate([np.asarray(initial_velocity, float)[:3],
                                                                            [0.0]])))
        self._inputs = _MeasuredInputs(self, dvl, ahrs)
        self._rates = self.DeclareVectorInputPort("rates", 2) if ahrs else None
        self._depth = self.DeclareVectorInputPort("depth", 1) if depth else None
        self._position = self.DeclareVectorInputPort("position", 2) if navigation else None
        self.DeclareVectorOutputPort("measured_state", STATE_SIZE, self._calc)
        if dvl:
            self.DeclarePeriodicDiscreteUpdateEvent(float(period), 0.0, self._update)

    def _calc(self, context: Context, output: BasicVector) -> None:
        held = context.get_discrete_state(self._index).get_value()[:3]
        state, attitude, velocity, _ = self._inputs.read(context, held)
        measured = np.array(state, dtype=float)
        measured[3:5] = attitude
        measured[5:8] = velocity
        if self._rates is not None:
            measured[8:10] = self._rates.Eval(context)
        if self._depth is not None:
            measured[2] = self._depth.Eval(context)[0]
        if self._position is not None:
            measured[0:2] = self._position.Eval(context)
        output.SetFromVector(measured)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        values = context.get_discrete_state(self._index).get_value()
        _, _, velocity, dropped = self._inputs.read(context, values[:3])
        discrete_state.set_value(self._index, np.concatenate([velocity, [values[3] + float(dropped)]]))

    def dropouts(self, context: Context) -> int:
        """Steps the controllers ran on a held DVL sample (this system's context)."""
        return int(context.get_discrete_state(self._index).get_value()[3])
