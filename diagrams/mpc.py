"""MPC: LMPC guidance and the nominal (tube-free) channel MPC tracking the paper's path, wired by hand.

The paper's nominal MPC baseline (Chen & Bian 2023) as seven Drake ``LeafSystem``s in one
``DiagramBuilder``: the REMUS 100 plant, the sinusoidal disturbance with the ocean current, the
reference path, the ocean-current estimator, the LMPC guidance (speed commands), the
water-relative velocity transform and the three channels' MPC in its nominal variant (untightened
bounds, re-planned from the measured state every period; no event trigger, no tube). Every
connection is made by port name. This is the diagram
``auv_drake.simulation.build_diagram(scenario, "mpc")`` builds (there the guidance and the MPC sit
in a ``PathTrackingController`` subdiagram), and it gives the same run.

Run it from the repository root::

    python diagrams/mpc.py                        # 20 s of the paper scenario
    python diagrams/mpc.py --duration 100

It prints the tracking figures and writes ``results/diagrams/mpc/recording.html`` (Meshcat,
plays offline), ``log.npz`` and ``diagrams/mpc.svg`` (needs Graphviz ``dot``).
"""

from __future__ import annotations

import sys
import time

from _common import add_logger, add_vehicle_and_environment, load, parse_args, report
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from auv_drake.control.estimation.current_estimator import CurrentEstimator
from auv_drake.control.tube.tube_controller import TubeController
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario, design_current_speed
from auv_drake.synthesis.results import TubeSynthesis
from auv_drake.systems.estimator import CurrentEstimatorSystem
from auv_drake.systems.guidance import make_guidance_system
from auv_drake.systems.relative_velocity import WaterRelativeVelocity
from auv_drake.systems.tube_mpc import TubeMpcSystem


def build(scenario: Scenario, synthesis: TubeSynthesis) -> tuple[Diagram, dict[str, VectorLogSink]]:
    """The closed loop with the nominal MPC, and its loggers by signal name."""
    builder = DiagramBuilder()
    period = scenario.simulation.control_period_s
    vehicle = load_vehicle(scenario.vehicle.data)
    limits = scenario.actuators.magnitude()

    # The vehicle (true model: delta_CD uncertainty), its environment and the path to follow.
    plant, disturbance, reference = add_vehicle_and_environment(builder, scenario, vehicle)

    # The controller, built as make_path_tracking_controller(scenario, "mpc") builds it. The MPC
    # uses only the synthesis' original bounds and terminal weights.
    mpc = TubeController(vehicle, synthesis, scenario.controllers, period, limits,
                         scenario.actuators.rate_per_step(), variant="mpc")
    guidance = builder.AddNamedSystem("lmpc_guidance", make_guidance_system(scenario))
    relative = builder.AddNamedSystem("water_relative_velocity", WaterRelativeVelocity())
    nominal_mpc = builder.AddNamedSystem("nominal_mpc", TubeMpcSystem(mpc))  # "mode" input left open
    estimator = builder.AddNamedSystem(
        "current_estimator", CurrentEstimatorSystem(CurrentEstimator(vehicle, scenario.estimator, period, limits),
                                                   design_current_speed(scenario)))

    state = plant.GetOutputPort("state")
    for system in (guidance, relative, estimator):
        builder.Connect(state, system.GetInputPort("state"))
    builder.Connect(reference.GetOutputPort("preview"), guidance.GetInputPort("reference_preview"))
    builder.Connect(guidance.GetOutputPort("speed_command"), relative.GetInputPort("speed_command"))
    # The channel controllers see water-relative velocities and commands.
    builder.Connect(relative.GetOutputPort("relative_state"), nominal_mpc.GetInputPort("state"))
    builder.Connect(relative.GetOutputPort("relative_speed_command"), nominal_mpc.GetInputPort("speed_command"))
    builder.Connect(nominal_mpc.GetOutputPort("actuation"), plant.GetInputPort("actuation"))
    builder.Connect(nominal_mpc.GetOutputPort("actuation"), estimator.GetInputPort("actuation"))
    if scenario.estimator.enabled and guidance.HasInputPort("current_estimate"):  # (not in "paper" model)
        for system in (guidance, relative):
            builder.Connect(estimator.GetOutputPort("current_estimate"), system.GetInputPort("current_estimate"))

    loggers: dict[str, VectorLogSink] = {}
    log_period = scenario.simulation.log_period_s
    for name, port in (("state", state), ("actuation", nominal_mpc.GetOutputPort("actuation")),
                       ("reference_pose", reference.GetOutputPort("pose")),
                       ("reference_velocity", reference.GetOutputPort("velocity")),
                       ("disturbance", disturbance.GetOutputPort("generalized_force")),
                       ("speed_command", guidance.GetOutputPort("speed_command")),
                       ("nominal_velocity", nominal_mpc.GetOutputPort("nominal_velocity")),
                       ("current_estimate", estimator.GetOutputPort("current_estimate"))):
        add_logger(builder, loggers, name, port, log_period)
    diagram = builder.Build()
    diagram.set_name("auv_mpc")
    return diagram, loggers


def main(argv: list[str] | None = None) -> int:
    """Build, run for ``--duration`` seconds, report; returns the exit code."""
    args = parse_args("mpc", __doc__, argv)
    scenario, synthesis = load(args.scenario, synthesis=True)
    diagram, loggers = build(scenario, synthesis)
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(scenario.simulation.integrator_accuracy)
    start = time.perf_counter()
    simulator.AdvanceTo(args.duration)
    return report(args, "mpc", scenario, diagram, simulator.get_context(), loggers, time.perf_counter() - start)


if __name__ == "__main__":
    sys.exit(main())
