"""The optional parts of the closed-loop diagram :func:`auv_drake.simulation.build_diagram` wires in.

:func:`add_sensors` puts the sensors of ``scenario.sensors`` that are on (``docs/design.md`` §7.2)
between the plant and the controllers; :func:`add_current_estimator` adds the ocean-current
estimator (``estimator.enabled``) and, with ``estimator.water_track``, the DVL water-track sensor
that feeds it the water-relative velocity of the true plant state and current.
"""

from __future__ import annotations

from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort

from auv_drake.model.vehicle import VehicleParameters
from auv_drake.scenario import Scenario, design_current_speed
from auv_drake.systems.estimator import CurrentEstimatorSystem
from auv_drake.systems.plant import AuvPlant
from auv_drake.systems.sources import CurrentDisturbance

__all__ = ["add_sensors", "add_current_estimator"]


def add_sensors(builder: DiagramBuilder, scenario: Scenario,
                state: OutputPort) -> tuple[OutputPort, dict[str, LeafSystem]]:
    """Add the sensors of ``scenario.sensors`` that are on, fed by the true ``state`` port.

    Returns the port the controllers should read (``state`` itself when no sensor is on) and the
    added systems by name (``dvl_bottom_track``, ``ahrs``, ``depth_sensor``, ``dead_reckoning``,
    ``measured_state``).
    """
    config = scenario.sensors
    if not config.measured:
        return state, {}
    from auv_drake.model.sensors import averaging_weight
    from auv_drake.systems.sensors import Ahrs, DeadReckoning, DepthSensor, DvlBottomTrack, MeasuredState

    period = scenario.simulation.control_period_s
    initial = scenario.initial.state()
    systems: dict[str, LeafSystem] = {}

    def add(name: str, system: LeafSystem) -> LeafSystem:
        systems[name] = builder.AddNamedSystem(name, system)
        if system.HasInputPort("state"):
            builder.Connect(state, system.GetInputPort("state"))
        return systems[name]

    sources: dict[str, OutputPort] = {}  # measured signal -> the port providing it
    pings = None  # dead reckoning integrates the DVL's pings, the controllers read its average
    if config.dvl.enabled:
        dvl = add("dvl_bottom_track", DvlBottomTrack(period, config.dvl))
        sources["velocity"], pings = dvl.GetOutputPort("velocity"), dvl.GetOutputPort("ping_velocity")
    if config.ahrs.enabled:
        ahrs = add("ahrs", Ahrs(period, config.ahrs))
        sources["attitude"], sources["rates"] = ahrs.GetOutputPort("attitude"), ahrs.GetOutputPort("rates")
    if config.depth.enabled:
        sources["depth"] = add("depth_sensor", DepthSensor(period, config.depth)).GetOutputPort("depth")
    fused_depth = None  # the navigation's depth, fused from the depth sensor and the vertical rate
    if config.navigation.enabled:
        fuse = "depth" in sources and config.navigation.depth_time_constant_s > 0.0
        gain = averaging_weight(period, config.navigation.depth_time_constant_s) if fuse else None
        navigation = add("dead_reckoning", DeadReckoning(period, initial[:3], initial[5:8], "velocity" in sources,
                                                         "attitude" in sources, depth_gain=gain))
        sources["position"] = navigation.GetOutputPort("position")
        fused_depth = navigation.GetOutputPort("depth") if fuse else None
    assembler = add("measured_state", MeasuredState(period, initial[5:8], config.dvl.enabled, config.ahrs.enabled,
                                                    config.depth.enabled, config.navigation.enabled))
    # what each consumer reads: dead reckoning the DVL's pings and the raw depth, the assembler the
    # (averaged) velocity and the navigation's fused depth
    consumers = [(assembler, {**sources, **({"depth": fused_depth} if fused_depth is not None else {})})]
    if "dead_reckoning" in systems:
        consumers.append((systems["dead_reckoning"], {**sources, "velocity": pings}))
    for system, inputs in consumers:
        for name, port in inputs.items():
            if system.HasInputPort(name):
                builder.Connect(port, system.GetInputPort(name))
    return assembler.GetOutputPort("measured_state"), systems


def add_current_estimator(builder: DiagramBuilder, scenario: Scenario, vehicle: VehicleParameters, plant: AuvPlant,
                          disturbance: CurrentDisturbance, control: LeafSystem, measured_state: OutputPort,
                          actuation_port: OutputPort) -> CurrentEstimatorSystem:
    """Add the ``current_estimator`` (on the design model ``vehicle``), fed by ``measured_state`` and the
    applied ``actuation_port``; with ``estimator.water_track`` also the ``water_track_sensor`` on the true
    plant state and current. The estimate feeds ``control`` where it has a ``current_estimate`` input.
    """
    from auv_drake.control.estimation.current_estimator import CurrentEstimator

    estimator = builder.AddSystem(
        CurrentEstimatorSystem(
            CurrentEstimator(
                vehicle, scenario.estimator, scenario.simulation.control_period_s, scenario.actuators.magnitude()
            ),
            current_speed_max=design_current_speed(scenario),
        )
    )
    estimator.set_name("current_estimator")
    builder.Connect(measured_state, estimator.GetInputPort("state"))
    builder.Connect(actuation_port, estimator.GetInputPort("actuation"))
    if scenario.estimator.water_track:
        from auv_drake.systems.water_track import WaterTrackSensor

        sensor = builder.AddSystem(
            WaterTrackSensor(
                scenario.simulation.control_period_s,
                scenario.estimator.water_track_noise_std_m_s,
                scenario.estimator.water_track_seed,
                scenario.sensors.water_track.scale_bias,
                scenario.sensors.water_track.dropout_probability,
            )
        )
        sensor.set_name("water_track_sensor")
        builder.Connect(plant.GetOutputPort("state"), sensor.GetInputPort("state"))
        builder.Connect(disturbance.GetOutputPort("current_velocity"), sensor.GetInputPort("current_velocity"))
        builder.Connect(sensor.GetOutputPort("water_relative_velocity"),
                        estimator.GetInputPort("water_relative_velocity"))
    if control.HasInputPort("current_estimate"):
        builder.Connect(estimator.GetOutputPort("current_estimate"), control.GetInputPort("current_estimate"))
    return estimator
