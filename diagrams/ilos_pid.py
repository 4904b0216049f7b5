"""ILOS + PID: the classical path-following baseline on the paper's path, wired by hand.

An integral line-of-sight guidance with heading, pitch and speed PID autopilots (one
``IlosPidController``) closing the loop around the REMUS 100 plant: five Drake ``LeafSystem``s in
one ``DiagramBuilder``, the plant, the sinusoidal disturbance with the ocean current, the
reference path (timed pose and velocity), the ocean-current estimator (its estimate is the
controller's current feed-forward) and the controller. Every connection is made by port name.
This is the diagram ``auv_drake.simulation.build_diagram(scenario, "ilos-pid")`` builds, and it
gives the same run.

Run it from the repository root::

    python diagrams/ilos_pid.py                   # 20 s of the paper scenario
    python diagrams/ilos_pid.py --duration 100 --scenario helix-current

It prints the tracking figures and writes ``results/diagrams/ilos_pid/recording.html`` (Meshcat,
plays offline), ``log.npz`` and ``diagrams/ilos_pid.svg`` (needs Graphviz ``dot``).
"""

from __future__ import annotations

import sys
import time

from _common import add_logger, add_vehicle_and_environment, add_water_track, load, parse_args, report
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from auv_drake.control.baselines.ilos_pid import IlosPid
from auv_drake.control.estimation.current_estimator import CurrentEstimator
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario, design_current_speed
from auv_drake.systems.estimator import CurrentEstimatorSystem
from auv_drake.systems.ilos_pid import IlosPidController


def build(scenario: Scenario) -> tuple[Diagram, dict[str, VectorLogSink]]:
    """The closed loop with the ILOS + PID controller, and its loggers by signal name."""
    builder = DiagramBuilder()
    period = scenario.simulation.control_period_s
    vehicle = load_vehicle(scenario.vehicle.data)
    limits = scenario.actuators.magnitude()

    # The vehicle (true model: delta_CD uncertainty), its environment and the path to follow.
    plant, disturbance, reference = add_vehicle_and_environment(builder, scenario, vehicle)

    # The controller, built as make_ilos_pid_controller(scenario) builds it: nominal vehicle model, the
    # guidance's surge cap and the synthesis' heading and depth rate bounds less the margin.
    margin = 1.0 - scenario.ilos_pid.state_box_margin
    law = IlosPid(scenario.ilos_pid, vehicle, period, limits, scenario.actuators.rate_per_step(),
                  surge_speed_max=scenario.guidance.underactuated.surge_command_max,
                  yaw_rate_max=margin * scenario.synthesis.state_box("heading")[1],
                  pitch_rate_max=margin * scenario.synthesis.state_box("depth")[1])
    controller = builder.AddNamedSystem("ilos_pid", IlosPidController(law))
    estimator = builder.AddNamedSystem(
        "current_estimator", CurrentEstimatorSystem(CurrentEstimator(vehicle, scenario.estimator, period, limits),
                                                   design_current_speed(scenario)))

    state = plant.GetOutputPort("state")
    builder.Connect(state, controller.GetInputPort("state"))
    builder.Connect(reference.GetOutputPort("pose"), controller.GetInputPort("reference_pose"))
    builder.Connect(reference.GetOutputPort("velocity"), controller.GetInputPort("reference_velocity"))
    builder.Connect(controller.GetOutputPort("actuation"), plant.GetInputPort("actuation"))
    builder.Connect(state, estimator.GetInputPort("state"))
    builder.Connect(controller.GetOutputPort("actuation"), estimator.GetInputPort("actuation"))
    add_water_track(builder, scenario, plant, disturbance, estimator)  # the DVL, when the scenario fuses it
    if scenario.estimator.enabled:  # otherwise the controller runs without current feed-forward
        builder.Connect(estimator.GetOutputPort("current_estimate"), controller.GetInputPort("current_estimate"))

    loggers: dict[str, VectorLogSink] = {}
    log_period = scenario.simulation.log_period_s
    for name, port in (("state", state), ("actuation", controller.GetOutputPort("actuation")),
                       ("reference_pose", reference.GetOutputPort("pose")),
                       ("reference_velocity", reference.GetOutputPort("velocity")),
                       ("disturbance", disturbance.GetOutputPort("generalized_force")),
                       ("unsaturated_actuation", controller.GetOutputPort("unsaturated_actuation")),
                       ("current_estimate", estimator.GetOutputPort("current_estimate"))):
        add_logger(builder, loggers, name, port, log_period)
    diagram = builder.Build()
    diagram.set_name("auv_ilos-pid")
    return diagram, loggers


def main(argv: list[str] | None = None) -> int:
    """Build, run for ``--duration`` seconds, report; returns the exit code."""
    args = parse_args("ilos_pid", __doc__, argv)
    scenario, _ = load(args.scenario)
    diagram, loggers = build(scenario)
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(scenario.simulation.integrator_accuracy)
    start = time.perf_counter()
    simulator.AdvanceTo(args.duration)
    return report(args, "ilos-pid", scenario, diagram, simulator.get_context(), loggers, time.perf_counter() - start)


if __name__ == "__main__":
    sys.exit(main())
