"""The sections of a scenario (``docs/design.md`` §3): vehicle, plant, actuators, initial state,
reference, disturbance, open loop, simulation and faults.

Each is a frozen dataclass whose fields have their defaults here, so a scenario file lists only
what differs; :class:`auv_drake.scenario.Scenario` nests them with the components' own config
dataclasses (guidance, controllers, synthesis, estimator, sensors).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from auv_drake.model.reference import PATH_SHAPES

__all__ = [
    "VehicleConfig",
    "PlantConfig",
    "ActuatorLimits",
    "InitialState",
    "ReferenceConfig",
    "DisturbanceConfig",
    "OpenLoopConfig",
    "SimulationConfig",
    "FaultsConfig",
]

_POSITIVE = {"positive": True}


@dataclass(frozen=True)
class VehicleConfig:
    """The design model: the vehicle data file the synthesis and the controllers assume, and the
    uncertainty radius they cover (``docs/design.md`` §2.5).

    ``data``: the design model's data file (``auv_drake/data/NAME.yaml`` or a path).
    ``delta_cd``: the true plant's ``δ_CD`` (``h`` scaled by ``1 + δ_CD``) when the scenario has no
    ``plant.delta_cd``; with no ``plant:`` section the plant is ``data`` scaled by ``1 + delta_cd``.
    ``design_uncertainty``: ``δ̄``, the radius of ``|δ_CD| ≤ δ̄`` the design certifies; unset (the
    default) it is ``|delta_cd|``. Read it through :func:`design_uncertainty`.
    """

    data: str = "remus100"
    delta_cd: float = 0.2
    design_uncertainty: float | None = None


@dataclass(frozen=True)
class PlantConfig:
    """The true plant, when it is not the design model (``docs/design.md`` §2.5).

    ``data``: the plant's vehicle data file (unset: ``vehicle.data``); a file with terms the design
    model lacks, such as ``remus100_mss`` (``docs/design.md`` §2.1), is a plant the design did not assume.
    ``delta_cd``: the plant's ``δ_CD`` (unset: ``vehicle.delta_cd``).
    ``disturbance_scale``: ``k ≥ 0`` multiplying the whole ``τ_d(t)`` the plant receives (the
    sinusoid and the bias; not the current), on top of ``disturbance.scale``: the plant runs at
    ``k · scale · a ⊙ sin(ω t + φ) + k · bias``. Default 1 (the disturbance the scenario names).
    Only the plant's disturbance source reads it — the synthesis, its cache key, the falsifier's
    search space and ``disturbance.scale_to_certified`` do not — so ``k > 1`` runs the plant beyond
    the disturbance the design assumed (``docs/beyond_the_bound.md``); it is recorded in
    ``metrics.json`` as ``plant.disturbance_scale``.
    ``disturbance``: the plant's own ``τ_d`` waveform and current (a whole ``disturbance`` section),
    when they differ from the design's ``disturbance`` (unset: the plant sees that one). Like
    ``disturbance_scale`` it is read only by the plant's side (the disturbance source, the true
    current of the metrics; :func:`plant_disturbance`), never by the synthesis: ``auv-drake
    falsify`` writes its worst case this way, so the YAML reruns on the design the search used.
    The design stays what ``vehicle`` says: a plant beyond it (``|δ_CD| > δ̄`` or another data file)
    is run as it is and flagged in ``metrics.json`` (``plant.beyond_design``), never re-designed.
    Resolved by :func:`auv_drake.model.plant_model.plant_spec`.
    """

    data: str | None = None
    delta_cd: float | None = None
    disturbance_scale: float = field(default=1.0, metadata={"nonnegative": True})
    disturbance: DisturbanceConfig | None = None


@dataclass(frozen=True)
class ActuatorLimits:
    """Actuator magnitude limits (the plant saturates) and per-step rate limits (paper Tables 2–4)."""

    surge_force_n: float = field(default=15.0, metadata=_POSITIVE)
    surge_force_rate_n: float = field(default=2.0, metadata=_POSITIVE)
    rudder_deg: float = field(default=20.0, metadata=_POSITIVE)
    rudder_rate_deg: float = field(default=5.0, metadata=_POSITIVE)
    stern_deg: float = field(default=14.0, metadata=_POSITIVE)
    stern_rate_deg: float = field(default=5.0, metadata=_POSITIVE)

    def magnitude(self) -> np.ndarray:
        """``|τ| ≤`` this vector, in SI (N, rad, rad)."""
        return np.array([self.surge_force_n, np.deg2rad(self.rudder_deg), np.deg2rad(self.stern_deg)])

    def rate_per_step(self) -> np.ndarray:
        """``|Δτ| ≤`` this vector per control period, in SI (N, rad, rad)."""
        return np.array([self.surge_force_rate_n, np.deg2rad(self.rudder_rate_deg), np.deg2rad(self.stern_rate_deg)])


@dataclass(frozen=True)
class InitialState:
    """``η0 = (x, y, z, θ, ψ)`` (angles in degrees here) and ``ν0`` (paper section 5)."""

    position_m: tuple[float, ...] = field(default=(0.0, 0.0, 0.0), metadata={"length": 3})
    pitch_deg: float = 0.0
    yaw_deg: float = 27.0
    velocity: tuple[float, ...] = field(default=(0.1, 0.0, 0.0, 0.0, 0.0), metadata={"length": 5})

    def state(self) -> np.ndarray:
        """The 10-vector ``(η0, ν0)`` in SI units."""
        pose = [*self.position_m, np.deg2rad(self.pitch_deg), np.deg2rad(self.yaw_deg)]
        return np.array(pose + list(self.velocity), dtype=float)


@dataclass(frozen=True)
class ReferenceConfig:
    """The reference path: a shape from :data:`~auv_drake.model.reference.PATH_SHAPES`.

    ``surge_speed`` is ``"path"`` (the path's own speed, the default, ``docs/design.md`` §3) or ``"constant"`` (the
    paper's literal ``u_sr = constant_surge_speed``). ``parameters`` are checked against the
    shape's own ``Parameters`` dataclass.
    """

    shape: str = field(default="paper_sine", metadata={"choices": tuple(PATH_SHAPES)})
    parameters: dict[str, Any] = field(default_factory=dict)
    surge_speed: str = field(default="path", metadata={"choices": ("path", "constant")})
    constant_surge_speed: float = field(default=1.0, metadata=_POSITIVE)


@dataclass(frozen=True)
class DisturbanceConfig:
    """``τ_d(t) = scale · a ⊙ sin(ω t + φ) + bias`` and an earth-frame current (``docs/design.md`` §2.4).

    ``scale_to_certified``: replace ``scale`` by the largest fraction of it for which the offline
    synthesis certifies the whole mismatch bound in every channel (the ``paper-certified`` scenario;
    :func:`auv_drake.synthesis.certified_scenario.certify_disturbance`).
    """

    amplitude: tuple[float, ...] = field(default=(1.25, 0.785, 0.485, 0.0325, 0.325), metadata={"length": 5})
    angular_frequency_rad_s: tuple[float, ...] = field(
        default=(1.0, 1.0, 1.0, 1.0, 1.0), metadata={"length": 5, "nonnegative": True}
    )
    phase_rad: tuple[float, ...] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0), metadata={"length": 5})
    bias: tuple[float, ...] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0), metadata={"length": 5})
    scale: float = field(default=1.0, metadata={"nonnegative": True})
    scale_to_certified: bool = False
    current_velocity_m_s: tuple[float, ...] = field(default=(0.0, 0.0, 0.0), metadata={"length": 3})


@dataclass(frozen=True)
class OpenLoopConfig:
    """Constant actuation of the ``open-loop`` controller."""

    surge_force_n: float = 10.0
    rudder_deg: float = 0.0
    stern_deg: float = 0.0

    def actuation(self) -> np.ndarray:
        return np.array([self.surge_force_n, np.deg2rad(self.rudder_deg), np.deg2rad(self.stern_deg)])


@dataclass(frozen=True)
class SimulationConfig:
    """Timing and integration (paper section 5: ``T = 0.05 s``, 100 s).

    Deviation figures are reported over the whole run, over the tracking phase
    ``t ≥ tracking_phase_start_s`` (after the start-up lag from 0.1 m/s) and over a steady
    phase ``t ≥ steady_phase_start_s``, once the start-up lag has decayed for every controller.

    The path-following figures (``docs/metrics.md``) count the path as acquired from the first time
    after which the cross-track distance stays ≤ ``acquisition_threshold_m`` to the end of the run;
    their steady phase starts ``steady_after_acquisition_s`` later; the path is lost when the
    cross-track exceeds ``lost_path_cross_track_m`` after it was first reached; it is reached at the
    first sample within ``acquisition_threshold_m`` whose ground track is within
    ``reached_course_error_max_deg`` of the path's direction (crossing the path in a turn is not
    reaching it).
    """

    ORDERED_PAIRS = (("acquisition_threshold_m", "lost_path_cross_track_m"),)

    duration_s: float = field(default=100.0, metadata=_POSITIVE)
    control_period_s: float = field(default=0.05, metadata=_POSITIVE)
    log_period_s: float = field(default=0.05, metadata=_POSITIVE)
    integrator_accuracy: float = field(default=1e-6, metadata=_POSITIVE)
    tracking_phase_start_s: float = field(default=10.0, metadata={"nonnegative": True})
    steady_phase_start_s: float = field(default=30.0, metadata={"nonnegative": True})
    acquisition_threshold_m: float = field(default=0.1, metadata=_POSITIVE)
    steady_after_acquisition_s: float = field(default=10.0, metadata={"nonnegative": True})
    lost_path_cross_track_m: float = field(default=1.0, metadata=_POSITIVE)
    reached_course_error_max_deg: float = field(default=15.0, metadata=_POSITIVE)


@dataclass(frozen=True)
class FaultsConfig:
    """Injected faults (for robustness tests and campaigns).

    ``nan_measurement_times_s``: at each of these times the controller's measurement reads NaN for
    ``nan_measurement_duration_s`` (one control period by default); the controller holds its
    previous command and counts the event.
    """

    nan_measurement_times_s: tuple[float, ...] = field(default=(), metadata={"nonnegative": True})
    nan_measurement_duration_s: float = field(default=0.05, metadata=_POSITIVE)

    def windows(self) -> list[tuple[float, float]]:
        return [(t, t + self.nan_measurement_duration_s) for t in self.nan_measurement_times_s]
