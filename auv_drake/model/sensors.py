"""Navigation sensor error models: DVL bottom track, AHRS, depth sensor, dead reckoning.

Pure numerical models (no Drake) of the measurements the controllers run on when the scenario's
``sensors`` section switches them on (``docs/design.md`` §7.2); the Drake systems that sample them
once per control period are in :mod:`auv_drake.systems.sensors`. Every section is off by default,
and then the controllers read the plant's true state, exactly as without the section.

Noise is white and Gaussian, one independent sample per axis and per control period, drawn by a
counter-based generator (:func:`sample`): sample ``k`` of a sensor depends only on its seed and
``k``, so a run is reproducible whatever else the process has drawn. Magnitudes are per sample
(per 0.05 s with the default control period), not per √Hz.

The defaults describe a REMUS-100-class vehicle (RDI 1200 kHz Workhorse DVL, a MEMS/fluxgate AHRS,
a strain-gauge depth sensor rated to 100 m); each config docstring says where its numbers come
from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from auv_drake.config import ConfigError
from auv_drake.model.dynamics import rotation_earth_from_body

__all__ = [
    "DvlConfig",
    "WaterTrackErrorConfig",
    "AhrsConfig",
    "DepthConfig",
    "NavigationConfig",
    "SensorsConfig",
    "averaging_weight",
    "sample",
    "bottom_track",
    "ahrs_measurement",
    "depth_measurement",
    "dead_reckoning_step",
    "dead_reckon",
    "dead_reckoning_drift_rate",
    "depth_fusion_step",
]

_NONNEGATIVE = {"nonnegative": True}


class _DropoutConfig:
    """Base of the sensor configs with a ``dropout_probability``: it must lie in [0, 1).

    ``SECTION`` is the config's path in a scenario (``sensors.dvl``), named by the error.
    """

    SECTION: ClassVar[str]

    def __post_init__(self) -> None:
        value = self.dropout_probability
        if not 0.0 <= value < 1.0:
            raise ConfigError(f"{self.SECTION}.dropout_probability: a dropout probability must lie in [0, 1), "
                              f"got {value!r}")


@dataclass(frozen=True)
class DvlConfig(_DropoutConfig):
    """DVL bottom track: the body-frame velocity over ground ``(u, v, w)``, measured as
    ``(1 + s) (u, v, w) + σ n_k``.

    Magnitudes: an RDI Workhorse 1200 kHz (the REMUS 100's DVL) specifies bottom-track accuracy
    ±0.2 % of the speed ± 1 mm/s, with a single-ping standard deviation of a few mm/s at 1 m/s;
    hence ``noise_std_m_s = 0.003`` per axis per sample and ``scale_bias = 0.002`` (0.2 %: the
    transducer beam-angle / sound-speed error, a constant scale on all three axes). Dropouts
    (lost bottom lock over a soft or steep bottom, or beyond range) are rare in the shipped
    missions: off by default.

    Attributes
    ----------
    enabled
        Measure ``(u, v, w)`` with this sensor; off: the controllers read the true velocity.
    noise_std_m_s
        ``σ`` (m/s, each axis, per sample).
    scale_bias
        ``s`` (fraction of the velocity; 0.002 = 0.2 %).
    dropout_probability
        Probability that a sample is lost (the sensor outputs NaN, the consumers hold the last
        valid sample and count the step). The first sample is always valid.
    delay
        Deliver the sample one control period late (the ping's processing latency).
    seed
        Seed of the noise and dropout sequence.
    averaging_time_s
        Time constant ``τ`` of the exponential average of the pings the DVL outputs (its ensemble
        averaging), weight ``α = 1 − e^{−T/τ}`` (:func:`averaging_weight`); 0 (the default): every
        ping raw. It divides the white noise by ``sqrt((2 − α)/α)`` (4.4 at ``τ = 0.5 s``,
        ``T = 0.05 s``) and lags the velocity by about ``τ``; the scale bias is unchanged. The lag
        is a measurement error the tube does not cover: at 0.5 s ``atmpc`` diverges on
        ``helix-current`` and ``lawnmower`` (``docs/design.md`` §7.2).
    """

    enabled: bool = False
    noise_std_m_s: float = field(default=0.003, metadata=_NONNEGATIVE)
    scale_bias: float = 0.002
    dropout_probability: float = field(default=0.0, metadata=_NONNEGATIVE)
    delay: bool = False
    seed: int = 101
    averaging_time_s: float = field(default=0.0, metadata=_NONNEGATIVE)

    SECTION: ClassVar[str] = "sensors.dvl"


@dataclass(frozen=True)
class WaterTrackErrorConfig(_DropoutConfig):
    """Scale bias and dropouts of the DVL water track (``estimator.water_track``; its white noise is
    ``estimator.water_track_noise_std_m_s``, 2 mm/s by default, per axis and sample).

    Water track is noisier than bottom track (the echo comes from scatterers in a shallow water
    layer): the same ±0.2 % scale error of the transducer applies, so a user modelling it sets
    ``scale_bias: 0.002``. Off by default (0 and 0), so the shipped runs are unchanged.

    Attributes
    ----------
    scale_bias
        ``s``: the sample is ``(1 + s) ν_r,lin + σ n_k``.
    dropout_probability
        Probability that a sample is lost: the sensor outputs NaN and the estimator's update skips
        the water-track rows for that step (counted in ``water_track_faults``).
    """

    scale_bias: float = 0.0
    dropout_probability: float = field(default=0.0, metadata=_NONNEGATIVE)

    SECTION: ClassVar[str] = "sensors.water_track"


@dataclass(frozen=True)
class AhrsConfig:
    """AHRS: pitch and heading ``(θ, ψ)`` and the rates ``(q, r)``, each ``true + bias + σ n_k``.

    Magnitudes: a REMUS-class AHRS (MEMS gyros with a fluxgate compass, or a small fibre-optic
    unit) specifies pitch/roll to about 0.1° and heading to 0.1–1°; the per-sample noise is
    ``pitch_noise_deg = heading_noise_deg = 0.1`` and the heading's slowly varying error is the
    optional constant ``heading_bias_deg`` (0 by default; 0.23° makes dead reckoning drift ≈ 0.4 %
    of the distance across track). Gyro noise at 20 Hz is a few hundredths of a degree per second:
    ``rate_noise_deg_s = 0.05``.

    Attributes
    ----------
    enabled
        Measure ``(θ, ψ, q, r)`` with this sensor; off: the controllers read the true values.
    pitch_noise_deg, heading_noise_deg
        ``σ`` of pitch and heading (degrees, per sample).
    rate_noise_deg_s
        ``σ`` of ``q`` and ``r`` (deg/s, per sample).
    pitch_bias_deg, heading_bias_deg, rate_bias_deg_s
        Constant biases.
    delay
        Deliver the sample one control period late.
    seed
        Seed of the noise sequence.
    """

    enabled: bool = False
    pitch_noise_deg: float = field(default=0.1, metadata=_NONNEGATIVE)
    heading_noise_deg: float = field(default=0.1, metadata=_NONNEGATIVE)
    rate_noise_deg_s: float = field(default=0.05, metadata=_NONNEGATIVE)
    pitch_bias_deg: float = 0.0
    heading_bias_deg: float = 0.0
    rate_bias_deg_s: float = 0.0
    delay: bool = False
    seed: int = 102

    def noise_std(self) -> np.ndarray:
        """``σ`` of ``(θ, ψ, q, r)`` in SI (rad, rad, rad/s, rad/s)."""
        return np.deg2rad([self.pitch_noise_deg, self.heading_noise_deg, self.rate_noise_deg_s, self.rate_noise_deg_s])

    def bias(self) -> np.ndarray:
        """Bias of ``(θ, ψ, q, r)`` in SI."""
        return np.deg2rad([self.pitch_bias_deg, self.heading_bias_deg, self.rate_bias_deg_s, self.rate_bias_deg_s])


@dataclass(frozen=True)
class DepthConfig:
    """Depth sensor: ``z + bias + σ n_k``.

    Magnitudes: a strain-gauge pressure sensor rated to the REMUS 100's 100 m is specified at
    0.01–0.1 % of full scale, 1–10 cm; its sample noise is at the low end: ``noise_std_m = 0.01``.

    Attributes
    ----------
    enabled
        Measure ``z`` with this sensor; off: the controllers read the true depth.
    noise_std_m
        ``σ`` (m, per sample).
    bias_m
        Constant bias (m): an offset of the surface pressure.
    delay
        Deliver the sample one control period late.
    seed
        Seed of the noise sequence.
    """

    enabled: bool = False
    noise_std_m: float = field(default=0.01, metadata=_NONNEGATIVE)
    bias_m: float = 0.0
    delay: bool = False
    seed: int = 103


@dataclass(frozen=True)
class NavigationConfig:
    """Navigation: the horizontal position ``(x, y)`` by dead reckoning (:func:`dead_reckoning_step`).

    The position is integrated from the initial fix (the scenario's initial position, known
    exactly) with the DVL bottom-track velocity (the true velocity when ``sensors.dvl`` is off)
    rotated by the AHRS attitude (the true attitude when ``sensors.ahrs`` is off); depth comes
    from the depth sensor. The error grows with the distance travelled at the rate
    :func:`dead_reckoning_drift_rate` of the DVL scale bias and the heading bias, plus a random
    walk of the white noise (``σ_v T √k``, 2 cm after 100 s at 1 cm/s): a DVL-aided REMUS drifts
    0.1–1 % of the distance between fixes; the defaults (0.2 % scale, no heading bias) give 0.2 %.

    With the depth sensor on, the navigation also fuses depth (:func:`depth_fusion_step`): the
    dead-reckoned vertical position, pulled to the depth sensor with the time constant
    ``depth_time_constant_s``, as an AUV's navigation filter blends its pressure sensor with the
    vertical velocity. At the benchmark noise (1 cm of depth, 1 cm/s of DVL) and ``τ = 0.5 s`` the
    depth error is ≈ 0.25 cm against the sensor's 1 cm, and a rate bias ``b`` (a pitch bias
    ``b_θ`` gives ``b ≈ u b_θ``) shifts it by ``b τ``: 1 cm at 1.2 m/s and 1° of pitch bias.

    Attributes
    ----------
    enabled
        Navigate by dead reckoning; off: the controllers read the true ``(x, y)``.
    depth_time_constant_s
        ``τ`` of the depth fusion (s); 0: the controllers read the depth sensor's raw sample.
        Ignored when the depth sensor is off.
    """

    enabled: bool = False
    depth_time_constant_s: float = field(default=0.5, metadata=_NONNEGATIVE)


@dataclass(frozen=True)
class SensorsConfig:
    """The measurements the controllers run on (``docs/design.md`` §7.2): every section off by default.

    With any of ``dvl``, ``ahrs``, ``depth``, ``navigation`` on, the diagram assembles the measured
    state ``(x̂, ŷ, ẑ, θ̂, ψ̂, û, v̂, ŵ, q̂, r̂)`` from the sensors (the true value in the rows of the
    sensors that are off) and feeds it where the true state fed the guidance, the controllers and
    the current estimator. ``water_track`` adds errors to the existing water-track sensor.
    """

    dvl: DvlConfig = DvlConfig()
    ahrs: AhrsConfig = AhrsConfig()
    depth: DepthConfig = DepthConfig()
    navigation: NavigationConfig = NavigationConfig()
    water_track: WaterTrackErrorConfig = WaterTrackErrorConfig()

    @property
    def measured(self) -> bool:
        """Whether the controllers run on a measured state (any of dvl, ahrs, depth, navigation on)."""
        return self.dvl.enabled or self.ahrs.enabled or self.depth.enabled or self.navigation.enabled


def averaging_weight(period: float, time_constant: float) -> float:
    """Weight ``α = 1 − e^{−T/τ}`` of an exponential average with time constant ``τ`` sampled every
    ``T``; 1 (no averaging) for ``τ = 0``."""
    if time_constant <= 0.0:
        return 1.0
    return float(-np.expm1(-float(period) / float(time_constant)))


def sample(seed: int, index: int, size: int) -> tuple[np.ndarray, float]:
    """Sample ``index`` of the sequence ``seed``: ``size`` standard normals and one uniform on [0, 1).

    Counter-based (``numpy.random.default_rng((seed, index))``): reproducible and independent of
    any other generator. The normals are the same as a water-track sample's
    (:mod:`auv_drake.systems.water_track`) for the same seed and index.
    """
    rng = np.random.default_rng((int(seed), int(index)))
    normal = rng.standard_normal(int(size))
    return normal, float(rng.random())


def bottom_track(velocity: np.ndarray, scale_bias: float, noise_std: float, normal: np.ndarray) -> np.ndarray:
    """DVL bottom-track sample ``(1 + s) (u, v, w) + σ n`` (3, m/s)."""
    return (1.0 + float(scale_bias)) * np.asarray(velocity, float)[:3] + float(noise_std) * np.asarray(normal)[:3]


def ahrs_measurement(attitude_rates: np.ndarray, bias: np.ndarray, noise_std: np.ndarray,
                     normal: np.ndarray) -> np.ndarray:
    """AHRS sample of ``(θ, ψ, q, r)``: ``true + bias + σ ⊙ n`` (4, SI)."""
    return np.asarray(attitude_rates, float)[:4] + np.asarray(bias, float) + np.asarray(noise_std) * normal[:4]


def depth_measurement(depth: float, bias: float, noise_std: float, normal: np.ndarray) -> np.ndarray:
    """Depth sample ``z + bias + σ n`` (1, m)."""
    return np.array([float(depth) + float(bias) + float(noise_std) * float(np.asarray(normal)[0])])


def dead_reckoning_step(position: np.ndarray, attitude: np.ndarray, velocity: np.ndarray, dt: float) -> np.ndarray:
    """One forward-Euler dead-reckoning step ``p + dt R(θ, ψ) (u, v, w)`` (3, NED, m).

    Parameters
    ----------
    position
        Position estimate ``p`` (3).
    attitude
        Measured ``(θ, ψ)`` (rad).
    velocity
        Measured body-frame velocity over ground ``(u, v, w)`` (m/s).
    dt
        Step (s).
    """
    rotation = rotation_earth_from_body(float(attitude[0]), float(attitude[1]))
    return np.asarray(position, float) + float(dt) * rotation @ np.asarray(velocity, float)[:3]


def dead_reckon(initial_position: np.ndarray, attitudes: np.ndarray, velocities: np.ndarray, dt: float) -> np.ndarray:
    """Dead-reckon a sequence: row ``k`` is the position after ``k`` steps (``k + 1`` rows for ``k``
    samples), each row of ``attitudes`` (θ, ψ) and ``velocities`` (u, v, w) held over one step."""
    positions = [np.asarray(initial_position, float)]
    for attitude, velocity in zip(attitudes, velocities, strict=True):
        positions.append(dead_reckoning_step(positions[-1], attitude, velocity, dt))
    return np.array(positions)


def dead_reckoning_drift_rate(scale_bias: float, heading_bias_rad: float) -> float:
    """Position error per metre travelled horizontally from a scale bias ``s`` and a heading bias
    ``b``: ``|(1 + s) e^{i b} − 1| = sqrt((1 + s)² − 2 (1 + s) cos b + 1)`` (≈ ``sqrt(s² + b²)``).

    The bias-free white noise adds a random walk on top, which does not grow with the distance.
    """
    gain = 1.0 + float(scale_bias)
    return float(np.sqrt(max(gain * gain - 2.0 * gain * np.cos(float(heading_bias_rad)) + 1.0, 0.0)))


def depth_fusion_step(depth_estimate: float, vertical_rate: float, measured_depth: float, gain: float,
                      dt: float) -> float:
    """One step of the navigation's depth fusion: ``ẑ_k = ẑ_k⁻ + K (z_m,k − ẑ_k⁻)`` with the
    dead-reckoned prediction ``ẑ_k⁻ = ẑ_{k−1} + dt ż_{k−1}``.

    A complementary filter: the depth sensor's white noise ``σ_z`` passes scaled by
    ``sqrt(K / (2 − K))`` (0.23 at ``K = 0.095``, ``τ = 0.5 s``, ``dt = 0.05 s``), the vertical rate's
    noise ``σ_ż`` integrates to ``σ_ż dt / sqrt(K (2 − K))`` instead of a random walk, and a constant
    rate bias ``b`` leaves ``b dt (1 − K) / K ≈ b τ``.

    Parameters
    ----------
    depth_estimate
        ``ẑ_{k−1}`` (m).
    vertical_rate
        ``ż_{k−1}``: the earth-frame vertical rate ``(R(θ̂, ψ̂) v̂)_z`` of the step's start (m/s).
    measured_depth
        ``z_m,k`` (m); NaN: no correction (the prediction is returned).
    gain
        ``K`` in ``[0, 1]``, ``1 − e^{−dt/τ}`` (:func:`averaging_weight`).
    dt
        Step (s).
    """
    predicted = float(depth_estimate) + float(dt) * float(vertical_rate)
    if not np.isfinite(measured_depth):
        return predicted
    return predicted + float(gain) * (float(measured_depth) - predicted)
