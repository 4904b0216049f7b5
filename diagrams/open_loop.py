"""Open loop: the REMUS 100 plant under constant actuation and the paper's disturbance, wired by hand.

The smallest closed diagram of the project, four Drake ``LeafSystem``s in one ``DiagramBuilder``:
the plant (5-DOF, true model with the ``δ_CD`` uncertainty, saturating actuators), the sinusoidal
disturbance with the ocean current, the reference path (drawn and logged, not followed) and a
``ConstantVectorSource`` holding the scenario's ``open_loop`` actuation. A fifth system, the
ocean-current estimator, watches the vehicle: it reads the state and the actuation and feeds
nothing back (``auv_drake.simulation.build_diagram(scenario, "open-loop")`` leaves it out; the
run is the same). Every connection is made by port name.

Run it from the repository root::

    python diagrams/open_loop.py                  # 20 s of the paper scenario
    python diagrams/open_loop.py --duration 60 --scenario line-cross-current

It prints the figures and writes ``results/diagrams/open_loop/recording.html`` (Meshcat, plays
offline), ``log.npz`` and ``diagrams/open_loop.svg`` (needs Graphviz ``dot``).
"""

from __future__ import annotations

import sys
import time

from _common import add_logger, add_vehicle_and_environment, load, parse_args, report
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from auv_drake.control.estimation.current_estimator import CurrentEstimator
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario, design_current_speed
from auv_drake.systems.estimator import CurrentEstimatorSystem


def build(scenario: Scenario) -> tuple[Diagram, dict[str, VectorLogSink]]:
    """The plant under constant actuation, and its loggers by signal name."""
    builder = DiagramBuilder()
    period = scenario.simulation.control_period_s
    vehicle = load_vehicle(scenario.vehicle.data)
    limits = scenario.actuators.magnitude()

    # The vehicle (true model: delta_CD uncertainty), its environment and the path to follow.
    plant, disturbance, reference = add_vehicle_and_environment(builder, scenario, vehicle)

    # Constant (F_x, delta_r, delta_s); a ConstantVectorSource's one output port is named "y0".
    actuation = builder.AddNamedSystem("open_loop_actuation", ConstantVectorSource(scenario.open_loop.actuation()))
    builder.Connect(actuation.GetOutputPort("y0"), plant.GetInputPort("actuation"))

    # An observer only: the current estimate is logged, not used.
    estimator = builder.AddNamedSystem(
        "current_estimator", CurrentEstimatorSystem(CurrentEstimator(vehicle, scenario.estimator, period, limits),
                                                   design_current_speed(scenario)))
    builder.Connect(plant.GetOutputPort("state"), estimator.GetInputPort("state"))
    builder.Connect(actuation.GetOutputPort("y0"), estimator.GetInputPort("actuation"))

    loggers: dict[str, VectorLogSink] = {}
    log_period = scenario.simulation.log_period_s
    for name, port in (("state", plant.GetOutputPort("state")), ("actuation", actuation.GetOutputPort("y0")),
                       ("reference_pose", reference.GetOutputPort("pose")),
                       ("reference_velocity", reference.GetOutputPort("velocity")),
                       ("disturbance", disturbance.GetOutputPort("generalized_force")),
                       ("current_estimate", estimator.GetOutputPort("current_estimate"))):
        add_logger(builder, loggers, name, port, log_period)
    diagram = builder.Build()
    diagram.set_name("auv_open-loop")
    return diagram, loggers


def main(argv: list[str] | None = None) -> int:
    """Build, run for ``--duration`` seconds, report; returns the exit code."""
    args = parse_args("open_loop", __doc__, argv)
    scenario, _ = load(args.scenario)
    diagram, loggers = build(scenario)
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(scenario.simulation.integrator_accuracy)
    start = time.perf_counter()
    simulator.AdvanceTo(args.duration)
    return report(args, "open-loop", scenario, diagram, simulator.get_context(), loggers, time.perf_counter() - start)


if __name__ == "__main__":
    sys.exit(main())
