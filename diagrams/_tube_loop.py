"""The closed loop shared by ``diagrams/rtmpc.py`` and ``diagrams/atmpc.py``, wired by hand.

Eight Drake ``LeafSystem``s in one ``DiagramBuilder``: plant, current disturbance, reference path,
LMPC guidance, water-relative velocity transform, event trigger, the three channels' tube MPC and
the current estimator (with the DVL water track when the scenario fuses it). The two examples
differ only in the trigger's policy: ``rigid`` (start-up, then the rigid tube for good) for
``rtmpc``, ``event`` (start-up / rigid / flexible tube) for ``atmpc``. Every connection is made by
port name; :func:`run_example` is their command line.
"""

from __future__ import annotations

import time

from _common import add_logger, add_vehicle_and_environment, add_water_track, load, parse_args, report
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from auv_drake.control.estimation.current_estimator import CurrentEstimator
from auv_drake.control.tube.trigger import EventTrigger
from auv_drake.control.tube.tube_controller import TubeController
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario, design_current_speed
from auv_drake.synthesis.results import TubeSynthesis
from auv_drake.systems.estimator import CurrentEstimatorSystem
from auv_drake.systems.event_trigger import EventTriggerSystem
from auv_drake.systems.guidance import guidance_limits, make_guidance_system
from auv_drake.systems.relative_velocity import WaterRelativeVelocity
from auv_drake.systems.tube_mpc import TubeMpcSystem

__all__ = ["build_tube_loop", "run_example"]


def build_tube_loop(scenario: Scenario, synthesis: TubeSynthesis, controller: str,
                    policy: str) -> tuple[Diagram, dict[str, VectorLogSink]]:
    """The closed loop of ``controller`` (``rtmpc`` or ``atmpc``) with the trigger ``policy``
    (``rigid`` or ``event``), and its loggers by signal name."""
    builder = DiagramBuilder()
    period = scenario.simulation.control_period_s
    vehicle = load_vehicle(scenario.vehicle.data)
    limits = scenario.actuators.magnitude()

    # The vehicle (true model: delta_CD uncertainty), its environment and the path to follow.
    plant, disturbance, reference = add_vehicle_and_environment(builder, scenario, vehicle)

    # The controller, built as make_path_tracking_controller(scenario, controller) builds it.
    tube = TubeController(vehicle, synthesis, scenario.controllers, period, limits,
                          scenario.actuators.rate_per_step(), variant="tube")
    trigger_law = EventTrigger.from_tubes(synthesis, scenario.controllers.trigger_surge_step, policy)
    guidance = builder.AddNamedSystem(
        "lmpc_guidance", make_guidance_system(scenario, guidance_limits(scenario, controller, synthesis)))
    relative = builder.AddNamedSystem("water_relative_velocity", WaterRelativeVelocity())
    trigger = builder.AddNamedSystem("event_trigger", EventTriggerSystem(trigger_law, period, tube.stats))
    tube_mpc = builder.AddNamedSystem("tube_mpc", TubeMpcSystem(tube))
    estimator = builder.AddNamedSystem(
        "current_estimator", CurrentEstimatorSystem(CurrentEstimator(vehicle, scenario.estimator, period, limits),
                                                   design_current_speed(scenario)))

    state = plant.GetOutputPort("state")
    for system in (guidance, relative, estimator):
        builder.Connect(state, system.GetInputPort("state"))
    builder.Connect(reference.GetOutputPort("preview"), guidance.GetInputPort("reference_preview"))
    builder.Connect(guidance.GetOutputPort("speed_command"), relative.GetInputPort("speed_command"))
    # The channel controllers see water-relative velocities and commands.
    for system in (trigger, tube_mpc):
        builder.Connect(relative.GetOutputPort("relative_state"), system.GetInputPort("state"))
        builder.Connect(relative.GetOutputPort("relative_speed_command"), system.GetInputPort("speed_command"))
    builder.Connect(trigger.GetOutputPort("mode"), tube_mpc.GetInputPort("mode"))
    # The guidance bounds its yaw-rate command by the speed cell the tube MPC ran in, and takes the
    # nominal MPC's limits once the tube MPC has handed its tube back (held outputs).
    builder.Connect(tube_mpc.GetOutputPort("speed_cell"), guidance.GetInputPort("speed_cell"))
    builder.Connect(tube_mpc.GetOutputPort("handed_back"), guidance.GetInputPort("tube_handed_back"))
    if guidance.HasOutputPort("path_acquired"):  # the tube engages once the guidance has the path
        builder.Connect(guidance.GetOutputPort("path_acquired"), trigger.GetInputPort("path_acquired"))
    builder.Connect(tube_mpc.GetOutputPort("actuation"), plant.GetInputPort("actuation"))
    builder.Connect(tube_mpc.GetOutputPort("actuation"), estimator.GetInputPort("actuation"))
    add_water_track(builder, scenario, plant, disturbance, estimator)  # the DVL, when the scenario fuses it
    if scenario.estimator.enabled and guidance.HasInputPort("current_estimate"):  # (not in "paper" model)
        for system in (guidance, relative):
            builder.Connect(estimator.GetOutputPort("current_estimate"), system.GetInputPort("current_estimate"))

    loggers: dict[str, VectorLogSink] = {}
    log_period = scenario.simulation.log_period_s
    for name, port in (("state", state), ("actuation", tube_mpc.GetOutputPort("actuation")),
                       ("reference_pose", reference.GetOutputPort("pose")),
                       ("reference_velocity", reference.GetOutputPort("velocity")),
                       ("disturbance", disturbance.GetOutputPort("generalized_force")),
                       ("speed_command", guidance.GetOutputPort("speed_command")),
                       ("nominal_velocity", tube_mpc.GetOutputPort("nominal_velocity")),
                       ("mode", tube_mpc.GetOutputPort("mode")),
                       ("current_estimate", estimator.GetOutputPort("current_estimate"))):
        add_logger(builder, loggers, name, port, log_period)
    diagram = builder.Build()
    diagram.set_name(f"auv_{controller}")
    return diagram, loggers



def run_example(controller: str, doc: str, build, argv: list[str] | None = None) -> int:
    """Build with ``build(scenario, synthesis)``, run for ``--duration`` seconds, report; returns the
    exit code."""
    args = parse_args(controller, doc, argv)
    scenario, synthesis = load(args.scenario, synthesis=True)
    diagram, loggers = build(scenario, synthesis)
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(scenario.simulation.integrator_accuracy)
    start = time.perf_counter()
    simulator.AdvanceTo(args.duration)
    return report(args, controller, scenario, diagram, simulator.get_context(), loggers, time.perf_counter() - start)
