"""Plumbing shared by the examples in this folder; the wiring itself is in each example (the two
tube examples, `rtmpc.py` and `atmpc.py`, share theirs: `_tube_loop.py`).

- :func:`parse_args`: the common command line (``--duration``, ``--scenario``, ``--out``, ``--svg``);
- :func:`load`: the scenario and, for the MPC controllers, its offline tube synthesis;
- :func:`add_logger`: a ``VectorLogSink`` on an output port, sampled every log period;
- :func:`add_water_track`: the DVL water-track sensor feeding the current estimator, when the
  scenario's estimator fuses it;
- :func:`simulation_log`: the loggers as a ``SimulationLog``;
- :func:`report`: the run's figures, ``log.npz``, the Meshcat HTML and the diagram's SVG.

The run is turned into an :class:`auv_drake.simulation.SimulationLog` with the conventions of
:func:`auv_drake.simulation.simulate` (row ``k`` holds the state at ``t_k`` and the command applied on
``[t_k, t_{k+1})``), so the project's recording function draws it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NoReturn

import numpy as np
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, LeafSystem, OutputPort
from pydrake.systems.primitives import VectorLogSink

from auv_drake.config import ConfigError
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.scenario import Scenario, load_scenario, make_path_shape
from auv_drake.simulation import SimulationLog
from auv_drake.synthesis.results import TubeSynthesis
from auv_drake.systems.plant import AuvPlant
from auv_drake.systems.sources import CurrentDisturbance, ReferencePath
from auv_drake.systems.water_track import WaterTrackSensor
from auv_drake.viz.diagram_graph import GraphvizNotFoundError, render_diagram_svg
from auv_drake.viz.recording import record_runs

__all__ = ["FEEDTHROUGH", "add_logger", "add_water_track", "load", "parse_args", "report", "simulation_log"]

HERE = Path(__file__).resolve().parent
FEEDTHROUGH = frozenset({"speed_command"})
"""Logged signals computed with direct feedthrough from the step-``k`` measurement: not shifted."""


def add_vehicle_and_environment(builder: DiagramBuilder, scenario: Scenario,
                                vehicle: VehicleParameters) -> tuple[AuvPlant, CurrentDisturbance, ReferencePath]:
    """Add the vehicle (the true model, with the scenario's ``delta_CD``), the disturbance and current
    source and the reference path, named ``auv_plant``, ``current_disturbance`` and
    ``reference_path``, with the disturbance and the current wired into the plant."""
    period = scenario.simulation.control_period_s
    plant = builder.AddNamedSystem("auv_plant", AuvPlant(vehicle, scenario.vehicle.delta_cd,
                                                         scenario.actuators.magnitude(), scenario.initial.state()))
    disturbance = builder.AddNamedSystem("current_disturbance", CurrentDisturbance(scenario.disturbance))
    reference = builder.AddNamedSystem(
        "reference_path", ReferencePath(make_path_shape(scenario.reference), *scenario.guidance.preview_grid(period)))
    builder.Connect(disturbance.GetOutputPort("generalized_force"), plant.GetInputPort("disturbance"))
    builder.Connect(disturbance.GetOutputPort("current_velocity"), plant.GetInputPort("current_velocity"))
    return plant, disturbance, reference


def add_water_track(builder: DiagramBuilder, scenario: Scenario, plant: LeafSystem, disturbance: LeafSystem,
                    estimator: LeafSystem) -> WaterTrackSensor | None:
    """With ``estimator.water_track``, add ``water_track_sensor`` (the true plant state and current in,
    the noisy velocity through the water out) and feed it to the estimator, as
    :func:`auv_drake.simulation.build_diagram` does; ``None`` otherwise."""
    config = scenario.estimator
    if not config.water_track:
        return None
    sensor = builder.AddNamedSystem("water_track_sensor", WaterTrackSensor(
        scenario.simulation.control_period_s, config.water_track_noise_std_m_s, config.water_track_seed))
    builder.Connect(plant.GetOutputPort("state"), sensor.GetInputPort("state"))
    builder.Connect(disturbance.GetOutputPort("current_velocity"), sensor.GetInputPort("current_velocity"))
    builder.Connect(sensor.GetOutputPort("water_relative_velocity"), estimator.GetInputPort("water_relative_velocity"))
    return sensor


def parse_args(name: str, description: str | None, argv: list[str] | None = None) -> argparse.Namespace:
    """The examples' command line: ``--duration``, ``--scenario``, ``--out`` and ``--svg``."""
    parser = argparse.ArgumentParser(
        prog=f"python diagrams/{name}.py",
        description=(description or "").split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--duration", type=float, default=20.0, help="simulated time (s)")
    parser.add_argument("--scenario", default="paper", help="scenario name (auv_drake/scenarios) or YAML path")
    parser.add_argument("--out", type=Path, default=Path("results/diagrams") / name, help="output folder")
    parser.add_argument("--svg", type=Path, default=HERE / f"{name}.svg", help="diagram SVG to write")
    return parser.parse_args(argv)


def load(name: str, synthesis: bool = False) -> tuple[Scenario, TubeSynthesis | None]:
    """The scenario ``name`` and, when ``synthesis``, its offline tube synthesis (cached on disk).

    A scenario with ``disturbance.scale_to_certified`` has its disturbance scaled to the certified
    fraction first, as :func:`auv_drake.simulation.build_diagram` does. A scenario with measurement
    fault windows (``faults``) is refused: the examples do not wire ``MeasurementFaults``.
    """
    try:
        scenario = load_scenario(name)
    except ConfigError as error:
        _bad_input(str(error))
    if scenario.faults.windows():
        _bad_input(f"faults: the examples inject no measurement faults (use 'auv-drake simulate --scenario {name}')")
    if scenario.disturbance.scale_to_certified:
        from auv_drake.synthesis.certified_scenario import certify_disturbance

        scenario, tubes = certify_disturbance(scenario)
        return scenario, tubes if synthesis else None
    if not synthesis:
        return scenario, None
    from auv_drake.synthesis.synthesize import synthesize

    return scenario, synthesize(scenario)


def _bad_input(message: str) -> NoReturn:
    """Exit with the project's bad-input code (2) and a one-line message."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def add_logger(builder: DiagramBuilder, loggers: dict[str, VectorLogSink], name: str, port: OutputPort,
               period: float) -> None:
    """Log ``port`` every ``period`` seconds into ``loggers[name]`` (a system named ``log_<name>``)."""
    sink = builder.AddNamedSystem(f"log_{name}", VectorLogSink(port.size(), period))
    builder.Connect(port, sink.get_input_port())
    loggers[name] = sink


def simulation_log(controller: str, scenario: Scenario, context: Context, loggers: dict[str, VectorLogSink],
                   wall_time_s: float = 0.0) -> SimulationLog:
    """The logged signals as a :class:`SimulationLog` (held signals shifted by one row).

    Held signals (the actuation, the nominal velocity, the mode, the current estimate) are
    sampled at ``t_k`` before the discrete update at ``t_k``, i.e. the value of ``[t_{k-1}, t_k)``;
    they are shifted by one row. :data:`FEEDTHROUGH` signals are not (a constant open-loop
    actuation needs no shift either).

    ``loggers`` must hold ``state``, ``actuation``, ``reference_pose``, ``reference_velocity`` and
    ``disturbance``; any other entry becomes ``signals[name]`` (e.g. ``mode``, ``nominal_velocity``).
    """
    data = {name: sink.FindLog(context).data().T.copy() for name, sink in loggers.items()}
    held = [name for name in data if name not in ("state", "reference_pose", "reference_velocity", "disturbance")]
    for name in held:  # a sink samples a held signal at t_k just before its update
        if name not in FEEDTHROUGH and not (controller == "open-loop" and name == "actuation"):
            data[name] = np.vstack([data[name][1:], data[name][-1:]])
    limits = scenario.actuators.magnitude()
    return SimulationLog(
        controller=controller,
        scenario=scenario.name,
        time=loggers["state"].FindLog(context).sample_times().copy(),
        state=data["state"],
        actuation=np.clip(data["actuation"], -limits, limits),
        reference_pose=data["reference_pose"],
        reference_velocity=data["reference_velocity"],
        disturbance=data["disturbance"],
        signals={name: data[name] for name in held if name != "actuation"},
        wall_time_s=wall_time_s,
        disturbance_scale=scenario.disturbance.scale,
    )


def report(args: argparse.Namespace, controller: str, scenario: Scenario, diagram: Diagram, context: Context,
           loggers: dict[str, VectorLogSink], wall_time_s: float) -> int:
    """Print the run's figures and write ``log.npz``, ``recording.html`` and the diagram SVG.

    Returns the exit code (0).
    """
    log = simulation_log(controller, scenario, context, loggers, wall_time_s)
    deviation = np.linalg.norm(log.pose[:, :3] - log.reference_pose[:, :3], axis=1)
    start = scenario.simulation.tracking_phase_start_s
    late = log.time >= start
    print(f"{controller} on '{scenario.name}': {log.time[-1]:.1f} s simulated in {wall_time_s:.2f} s wall")
    if late.any():
        print(f"  max position deviation, t >= {start:g} s: {deviation[late].max():.3f} m")
    else:
        print(f"  max position deviation (run shorter than {start:g} s): {deviation.max():.3f} m")
    print(f"  final position deviation: {deviation[-1]:.3f} m")
    print(f"  final position (x, y, z): {np.array2string(log.state[-1, :3], precision=3)} m")
    if "current_estimate" in log.signals:
        estimate = np.array2string(log.signals["current_estimate"][-1], precision=3)
        true = np.array2string(np.asarray(scenario.disturbance.current_velocity_m_s, float), precision=3)
        print(f"  final current estimate (N, E, D): {estimate} m/s (true {true} m/s)")

    args.out.mkdir(parents=True, exist_ok=True)
    log.save_npz(str(args.out / "log.npz"))
    html = record_runs([log], scenario, args.out / "recording.html")
    print(f"  wrote {html} (open it in a browser; it plays offline)")
    try:
        print(f"  wrote {render_diagram_svg(diagram, args.svg)}")
    except GraphvizNotFoundError as error:
        print(f"  skipped the diagram SVG: {error}")
    return 0
