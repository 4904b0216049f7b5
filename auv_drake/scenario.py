"""Scenarios: the typed description of one simulated experiment (``docs/design.md`` §3).

A scenario is a YAML file in ``auv_drake/scenarios/`` (``paper.yaml`` is the paper's experiment)
loaded into the nested frozen dataclass :class:`Scenario`. Every field has a default (in
:mod:`auv_drake.scenario_sections`, which holds the scenario's own sections, or in the component's
own config dataclass), so a scenario file lists only what differs. Bad input raises
:class:`auv_drake.config.ConfigError` with the dotted name of the field. This module holds the
:class:`Scenario`, the design quantities derived from it and the loader.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from auv_drake.config import ConfigError, dataclass_to_dict, load_dataclass, load_yaml_file
from auv_drake.control.baselines.ilos_pid_config import IlosPidConfig
from auv_drake.control.config import ControllersConfig, GuidanceConfig
from auv_drake.control.estimation.estimator_config import EstimatorConfig
from auv_drake.model.reference import PATH_SHAPES, PathShape
from auv_drake.model.sensors import SensorsConfig
from auv_drake.scenario_sections import (
    ActuatorLimits,
    DisturbanceConfig,
    FaultsConfig,
    InitialState,
    OpenLoopConfig,
    PlantConfig,
    ReferenceConfig,
    SimulationConfig,
    VehicleConfig,
)
from auv_drake.synthesis.config import SynthesisConfig

__all__ = [
    "Scenario",
    "design_current_speed",
    "design_uncertainty",
    "plant_disturbance",
    "load_scenario",
    "scenario_directory",
    "available_scenarios",
    "make_path_shape",
]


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
