"""Scenarios: the typed description of one simulated experiment (``docs/design.md`` §3).

A scenario is a YAML file in ``auv_drake/scenarios/`` (``paper.yaml`` is the paper's experiment)
loaded into the nested frozen dataclass :class:`Scenario`. Every field has a default here (or in
the component's own config dataclass), so a scenario file lists only what differs. Bad input raises
:class:`auv_drake.config.ConfigError` with the dotted name of the field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from auv_drake.config import ConfigError, dataclass_to_dict, load_dataclass, load_yaml_file
from auv_drake.control.baselines.ilos_pid_config import IlosPidConfig
from auv_drake.control.config import ControllersConfig, GuidanceConfig
from auv_drake.control.estimation.estimator_config import EstimatorConfig
from auv_drake.model.reference import PATH_SHAPES, PathShape
from auv_drake.model.sensors import SensorsConfig
from auv_drake.synthesis.config import SynthesisConfig

__all__ = [
    "Scenario",
    "design_current_speed",
    "VehicleConfig",
    "PlantConfig",
    "design_uncertainty",
    "plant_disturbance",
    "ActuatorLimits",
    "InitialState",
    "ReferenceConfig",
    "DisturbanceConfig",
    "OpenLoopConfig",
    "SimulationConfig",
    "FaultsConfig",
    "load_scenario",
    "scenario_directory",
    "available_scenarios",
    "make_path_shape",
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


def plant_disturbance(scenario: Scenario) -> DisturbanceConfig:
    """The disturbance the plant receives (before ``plant.disturbance_scale``): ``plant.disturbance``
    or, unset, the design's ``disturbance``."""
    return scenario.disturbance if scenario.plant.disturbance is None else scenario.plant.disturbance


def design_uncertainty(scenario: Scenario) -> float:
    """``δ̄``: the design's uncertainty radius, ``vehicle.design_uncertainty`` or ``|vehicle.delta_cd|``.

    The one source of the design's ``δ̄`` (``docs/design.md`` §2.5): the mismatch bounds, the path
    needs and the synthesis cache key read it here, never from the plant.
    """
    chosen = scenario.vehicle.design_uncertainty
    return abs(float(scenario.vehicle.delta_cd)) if chosen is None else float(chosen)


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


@dataclass(frozen=True)
class Scenario:
    """Everything one experiment depends on."""

    name: str = "unnamed"
    description: str = ""
    vehicle: VehicleConfig = VehicleConfig()
    plant: PlantConfig = PlantConfig()
    actuators: ActuatorLimits = ActuatorLimits()
    initial: InitialState = InitialState()
    reference: ReferenceConfig = ReferenceConfig()
    disturbance: DisturbanceConfig = DisturbanceConfig()
    simulation: SimulationConfig = SimulationConfig()
    guidance: GuidanceConfig = GuidanceConfig()
    controllers: ControllersConfig = ControllersConfig()
    synthesis: SynthesisConfig = SynthesisConfig()
    open_loop: OpenLoopConfig = OpenLoopConfig()
    faults: FaultsConfig = FaultsConfig()
    ilos_pid: IlosPidConfig = IlosPidConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    sensors: SensorsConfig = SensorsConfig()

    def replace(self, **changes: Any) -> Scenario:
        """Copy with top-level sections replaced."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclass_to_dict(self)

    def digest(self, *sections: str) -> str:
        """A short hash of the given sections (all if none): a cache key for derived data."""
        data = self.to_dict()
        chosen = {k: data[k] for k in sections} if sections else data
        return hashlib.sha256(json.dumps(chosen, sort_keys=True).encode()).hexdigest()[:16]


def design_current_speed(scenario: Scenario) -> float:
    """The current speed ``c̄`` the design covers (m/s): ``max(|V_c|, estimator.current_speed_max_m_s)``.

    The synthesis bounds the current's effect (or the estimation error) for ``|V_c| ≤ c̄``
    (``docs/design.md`` §8.1), and the estimate handed to the controllers is held inside the same
    ball (``docs/design.md`` §7).
    """
    speed = float(np.linalg.norm(np.asarray(scenario.disturbance.current_velocity_m_s, dtype=float)))
    return max(speed, float(scenario.estimator.current_speed_max_m_s))


def scheduled_speed_range(scenario: Scenario) -> tuple[float, float]:
    """The surge speeds through the water heading and depth are certified over (m/s):
    ``[speed_min − c̄, speed_max + c̄]`` with ``c̄`` the design current (:func:`design_current_speed`).

    ``synthesis.speed_min``/``speed_max`` describe the path in still water; a current of ``c̄``
    moves the speed the vehicle needs through the water by up to ``±c̄`` as its heading turns
    against the current (``docs/design.md`` §7).
    """
    cfg = scenario.synthesis
    if len(cfg.speed_schedule_m_s) == 2:
        return float(cfg.speed_schedule_m_s[0]), float(cfg.speed_schedule_m_s[1])
    current = design_current_speed(scenario)
    if cfg.speed_min is not None and cfg.speed_max is not None:
        return max(float(cfg.speed_min) - current, 1e-3), float(cfg.speed_max) + current
    from auv_drake.synthesis.mission import derived_schedule

    low, high = derived_schedule(scenario)  # the side the scenario leaves unset follows the mission
    if cfg.speed_min is not None:
        low = max(float(cfg.speed_min) - current, 1e-3)
    if cfg.speed_max is not None:
        high = float(cfg.speed_max) + current
    return low, high


def scenario_directory() -> Path:
    """The folder of the named scenarios, ``auv_drake/scenarios/`` (shipped as package data)."""
    return Path(__file__).resolve().parent / "scenarios"


def available_scenarios() -> list[str]:
    return sorted(p.stem for p in scenario_directory().glob("*.yaml"))


def make_path_shape(reference: ReferenceConfig) -> PathShape:
    """Instantiate the reference shape, checking its parameters (names ``reference.parameters.*``)."""
    shape_class = PATH_SHAPES[reference.shape]
    parameters = load_dataclass(shape_class.Parameters, reference.parameters, "reference.parameters")
    constant = reference.constant_surge_speed if reference.surge_speed == "constant" else None
    try:
        return shape_class(parameters, constant)
    except ValueError as error:
        raise ConfigError(str(error)) from None


def load_scenario(name_or_path: str | Path = "paper", overrides: dict[str, Any] | None = None) -> Scenario:
    """Load a scenario by name (``auv_drake/scenarios/NAME.yaml``) or path, and check it.

    Parameters
    ----------
    name_or_path
        A name from :func:`available_scenarios` or a path to a YAML file.
    overrides
        Top-level plain-data sections merged over the file (used by the CLI and campaigns).

    Raises
    ------
    ConfigError
        Naming the file or the field at fault.
    """
    path = Path(name_or_path)
    if not (path.suffix in (".yaml", ".yml") or path.exists()):
        path = scenario_directory() / f"{name_or_path}.yaml"
        if not path.exists():
            raise ConfigError(
                f"unknown scenario {str(name_or_path)!r} (available: {', '.join(available_scenarios())},"
                " or a path to a .yaml file)"
            )
    data = load_yaml_file(path)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a scenario must be a mapping of sections")
    data.setdefault("name", path.stem)
    for key, value in (overrides or {}).items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    scenario = load_dataclass(Scenario, data)
    make_path_shape(scenario.reference)  # checks the shape's parameters now, not mid-run
    _check_vehicle(scenario)
    _check_design_overrides(scenario)
    from auv_drake.synthesis.mission import resolve_design

    return resolve_design(scenario)


def _check_design_overrides(scenario: Scenario) -> None:
    cfg = scenario.synthesis
    if len(cfg.speed_schedule_m_s) not in (0, 2):
        raise ConfigError(f"synthesis.speed_schedule_m_s: expected two speeds (low, high), got "
                          f"{len(cfg.speed_schedule_m_s)}")
    if len(cfg.speed_schedule_m_s) == 2 and cfg.speed_schedule_m_s[0] >= cfg.speed_schedule_m_s[1]:
        raise ConfigError(f"synthesis.speed_schedule_m_s: low {cfg.speed_schedule_m_s[0]!r} must be below high "
                          f"{cfg.speed_schedule_m_s[1]!r}")
    if (cfg.speed_min is None) != (cfg.speed_max is None):
        raise ConfigError("synthesis.speed_min/speed_max: set both (a still-water range) or neither (derived "
                          "from the mission)")


def _check_vehicle(scenario: Scenario) -> None:
    from auv_drake.model.vehicle import load_vehicle

    try:
        design = load_vehicle(scenario.vehicle.data)
    except ValueError as error:
        raise ConfigError(str(error).replace("vehicle:", "vehicle.data:", 1)) from None
    if design.extended_hydrodynamics:
        raise ConfigError(f"vehicle.data: {scenario.vehicle.data!r} has terms the design models do not carry "
                          "(linear damping, cross-flow strips or hull lift/drag); use it as plant.data")
    if not -0.9 < scenario.vehicle.delta_cd < 10.0:
        raise ConfigError(f"vehicle.delta_cd: must lie in (-0.9, 10), got {scenario.vehicle.delta_cd}")
    radius = scenario.vehicle.design_uncertainty
    if radius is not None and not 0.0 <= radius < 10.0:
        raise ConfigError(f"vehicle.design_uncertainty: must lie in [0, 10), got {radius}")
    if scenario.plant.data is not None:
        try:
            load_vehicle(scenario.plant.data)
        except ValueError as error:
            message = str(error)
            raise ConfigError(message.replace("vehicle:", "plant.data:", 1) if message.startswith("vehicle:")
                              else f"plant.data: {message}") from None
    if scenario.plant.disturbance is not None and scenario.plant.disturbance.scale_to_certified:
        raise ConfigError("plant.disturbance.scale_to_certified: the plant's disturbance is not designed for; "
                          "set disturbance.scale_to_certified (the design's) instead")
    if scenario.plant.delta_cd is not None and not -0.9 < scenario.plant.delta_cd < 10.0:
        raise ConfigError(f"plant.delta_cd: must lie in (-0.9, 10), got {scenario.plant.delta_cd}")
