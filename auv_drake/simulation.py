"""Build the closed-loop diagram for a scenario and a controller, run it, collect the logs.

:func:`build_diagram` is the one builder used by the CLI, the tests and the notebooks. It wires
``ReferencePath``, ``CurrentDisturbance``, the controller and ``AuvPlant`` in a ``DiagramBuilder``
and adds ``VectorLogSink`` loggers sampled every control period. :func:`simulate` runs the diagram
and returns a :class:`SimulationLog` of plain arrays, the input of metrics, figures and recordings.

Logging convention: the plant state and the reference are sampled at ``t_k = k T``. Signals the
controller holds (its command, nominal states, mode) are logged by the same sinks, which publish
at the end of a simulator step, before the discrete update at ``t_k`` fires; so the raw sample at
``t_k`` is the value applied on ``[t_{k−1}, t_k)``. :func:`simulate` shifts those rows by one so that
row ``k`` of every array is "the state at ``t_k`` and the command applied on ``[t_k, t_{k+1})``".
The guidance's ``speed_command`` is computed with direct feedthrough from the measurement at
``t_k`` when the sink samples it, so its raw row ``k`` already is the step-``k`` command and is not
shifted.
With ``estimator.water_track`` a ``WaterTrackSensor`` (``water_track_sensor``) feeds the estimator
the DVL water-track velocity of the true plant state and current, with its noise
(:func:`~auv_drake.simulation_wiring.add_current_estimator`).
With any of ``sensors.dvl``, ``ahrs``, ``depth``, ``navigation`` on (``docs/design.md`` §7.2),
:func:`~auv_drake.simulation_wiring.add_sensors` puts the sensors between the plant and the
controllers: ``measured_state`` (the ``MeasuredState`` system) feeds the guidance, the controllers
and the estimator where the true state fed them, and is logged as ``signals["measured_state"]``
(not shifted: row ``k`` is what step ``k`` read). The water-track sensor still samples the true
state and current. With every section off nothing is added and the diagram is the one without the
section.
The ocean-current estimate (``signals["current_estimate"]``, present when ``estimator.enabled`` and
the controller is not ``open-loop``) is discrete state of ``current_estimator`` and is shifted the
same way: row ``k`` is the estimate available at ``t_k``, i.e. given the measurements up to and
including ``t_k`` (a controller reading the port sees it from ``t_{k+1}`` on).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, OutputPort
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario, make_path_shape, plant_disturbance
from auv_drake.simulation_wiring import add_current_estimator, add_sensors
from auv_drake.systems.estimator import CurrentEstimatorSystem
from auv_drake.systems.faults import MeasurementFaults
from auv_drake.systems.plant import AuvPlant, make_plant
from auv_drake.systems.sources import CurrentDisturbance, ReferencePath

__all__ = [
    "CONTROLLERS",
    "INTEGRATOR_DIVERGENCE_MESSAGES",
    "BuiltDiagram",
    "SimulationLog",
    "build_diagram",
    "simulate",
]

CONTROLLERS = ("open-loop", "mpc", "rtmpc", "atmpc", "ilos-pid")
INTEGRATOR_DIVERGENCE_MESSAGES = ("step smaller than minimum allowed",)
"""Drake integrator errors that mean the plant's state diverged (the step size collapses, e.g. at the
pitch singularity of the Euler-angle kinematics): :func:`simulate` ends the run there and returns a
diverged log; any other error propagates."""

# Controller signals computed with direct feedthrough (sampled at t_k as the step-k value: not shifted)
_FEEDTHROUGH_SIGNALS = frozenset({"signal:speed_command", "signal:measured_state"})

# Signals a controller may expose (output port name -> log key); sizes come from the ports.
_CONTROLLER_SIGNALS = {
    "speed_command": "speed_command",
    "nominal_velocity": "nominal_velocity",
    "nominal_actuation": "nominal_actuation",
    "mode": "mode",
    "tube_level": "tube_level",
    "unsaturated_actuation": "unsaturated_actuation",
    "speed_cell": "speed_cell",
}


@dataclass
class BuiltDiagram:
    """A built diagram with handles on its parts and the loggers to read after a run."""

    diagram: Diagram
    plant: AuvPlant
    reference: ReferencePath
    disturbance: CurrentDisturbance
    controller: LeafSystem
    loggers: dict[str, VectorLogSink]
    scenario: Scenario
    controller_name: str
    estimator: CurrentEstimatorSystem | None = None
    sensors: dict[str, LeafSystem] = field(default_factory=dict)


@dataclass
class SimulationLog:
    """Plain arrays of one run, row ``k`` at ``time[k] = k T`` (see module docstring)."""

    controller: str
    scenario: str
    time: np.ndarray
    state: np.ndarray
    actuation: np.ndarray
    reference_pose: np.ndarray
    reference_velocity: np.ndarray
    disturbance: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    wall_time_s: float = 0.0
    controller_stats: dict[str, object] = field(default_factory=dict)
    synthesis: object | None = None
    disturbance_scale: float = 1.0

    @property
    def pose(self) -> np.ndarray:
        return self.state[:, :5]

    @property
    def velocity(self) -> np.ndarray:
        return self.state[:, 5:]

    def save_npz(self, path: str) -> None:
        np.savez_compressed(
            path,
            time=self.time,
            state=self.state,
            actuation=self.actuation,
            reference_pose=self.reference_pose,
            reference_velocity=self.reference_velocity,
            disturbance=self.disturbance,
            **{f"signal_{k}": v for k, v in self.signals.items()},
        )

    def save_csv(self, path: str) -> None:
        columns = [
            "t",
            "x",
            "y",
            "z",
            "theta",
            "psi",
            "u",
            "v",
            "w",
            "q",
            "r",
            "F_x",
            "delta_r",
            "delta_s",
        ] + [f"{n}_r" for n in ("x", "y", "z", "theta", "psi")]
        table = np.column_stack([self.time, self.state, self.actuation, self.reference_pose])
        np.savetxt(path, table, delimiter=",", header=",".join(columns), comments="", fmt="%.9g")


def _make_controller(scenario: Scenario, controller: str, builder: DiagramBuilder, **options: object) -> LeafSystem:
    if controller == "open-loop":
        source = ConstantVectorSource(scenario.open_loop.actuation())
        source.set_name("open_loop_actuation")
        return builder.AddSystem(source)
    if controller in ("mpc", "rtmpc", "atmpc"):
        from auv_drake.systems.controllers import make_path_tracking_controller

        return builder.AddSystem(make_path_tracking_controller(scenario, controller, **options))
    if controller == "ilos-pid":
        from auv_drake.systems.ilos_pid import make_ilos_pid_controller

        return builder.AddSystem(make_ilos_pid_controller(scenario, timing=bool(options.get("timing", True))))
    raise ValueError(f"controller: unknown {controller!r} (choose from {', '.join(CONTROLLERS)})")


def build_diagram(scenario: Scenario, controller: str = "open-loop", **options: object) -> BuiltDiagram:
    """Wire reference, disturbance, controller and plant for ``scenario``.

    Parameters
    ----------
    scenario
        The experiment.
    controller
        One of :data:`CONTROLLERS`.
    **options
        Passed to the controller factory (e.g. a precomputed ``synthesis``; ``timing=False`` drops
        the per-step wall times, and with them the step-time figures of ``metrics.json``).
    """
    from auv_drake.synthesis.mission import resolve_design

    scenario = resolve_design(scenario)  # a scenario built in code may leave design knobs to the mission
    if scenario.disturbance.scale_to_certified:
        from auv_drake.synthesis.certified_scenario import resolve_synthesis

        scenario, synthesis = resolve_synthesis(scenario)
        if controller != "open-loop":
            options.setdefault("synthesis", synthesis)
    builder = DiagramBuilder()
    vehicle = load_vehicle(scenario.vehicle.data)  # the design model (the estimator's)
    plant = builder.AddSystem(make_plant(scenario))  # the true plant (docs/design.md §2.5)
    plant.set_name("auv_plant")
    reference = builder.AddSystem(
        ReferencePath(
            make_path_shape(scenario.reference), *scenario.guidance.preview_grid(scenario.simulation.control_period_s)
        )
    )
    reference.set_name("reference_path")
    # the plant's τ_d and current: plant.disturbance (or the design's) times plant.disturbance_scale
    disturbance = builder.AddSystem(CurrentDisturbance(plant_disturbance(scenario), scenario.plant.disturbance_scale))
    disturbance.set_name("current_disturbance")
    builder.Connect(disturbance.GetOutputPort("generalized_force"), plant.GetInputPort("disturbance"))
    builder.Connect(disturbance.GetOutputPort("current_velocity"), plant.GetInputPort("current_velocity"))

    control = _make_controller(scenario, controller, builder, **options)
    measured_state, sensors = add_sensors(builder, scenario, plant.GetOutputPort("state"))
    if scenario.faults.windows():
        faults = builder.AddSystem(MeasurementFaults(scenario.faults.windows()))
        faults.set_name("measurement_faults")
        builder.Connect(measured_state, faults.get_input_port())
        measured_state = faults.GetOutputPort("measured_state")
    for port_name, source in (
        ("state", measured_state),
        ("reference_pose", reference.GetOutputPort("pose")),
        ("reference_velocity", reference.GetOutputPort("velocity")),
        ("reference_preview", reference.GetOutputPort("preview")),
    ):
        if control.HasInputPort(port_name):
            builder.Connect(source, control.GetInputPort(port_name))
    actuation_port = control.get_output_port(0) if controller == "open-loop" else control.GetOutputPort("actuation")
    builder.Connect(actuation_port, plant.GetInputPort("actuation"))
    estimator = None
    if scenario.estimator.enabled and controller != "open-loop":
        estimator = add_current_estimator(builder, scenario, vehicle, plant, disturbance, control, measured_state,
                                          actuation_port)

    loggers = _add_loggers(builder, scenario.simulation.log_period_s, plant, actuation_port, reference, disturbance,
                           control, estimator, sensors)
    diagram = builder.Build()
    diagram.set_name(f"auv_{controller}")
    return BuiltDiagram(diagram, plant, reference, disturbance, control, loggers, scenario, controller, estimator,
                        sensors)


def _add_loggers(builder: DiagramBuilder, period: float, plant: AuvPlant, actuation_port: OutputPort,
                 reference: ReferencePath, disturbance: CurrentDisturbance, control: LeafSystem,
                 estimator: CurrentEstimatorSystem | None, sensors: dict[str, LeafSystem]) -> dict[str, VectorLogSink]:
    """One ``VectorLogSink`` every ``period`` per logged signal, by log key (``state``, ``actuation``, the
    reference, the disturbance, then ``signal:<name>`` for the controller's :data:`_CONTROLLER_SIGNALS`,
    the current estimate and the measured state where present)."""
    loggers: dict[str, VectorLogSink] = {}

    def log(name: str, port: OutputPort) -> None:
        sink = builder.AddSystem(VectorLogSink(port.size(), period))
        sink.set_name(f"log_{name}")
        builder.Connect(port, sink.get_input_port())
        loggers[name] = sink

    log("state", plant.GetOutputPort("state"))
    log("actuation", actuation_port)
    log("reference_pose", reference.GetOutputPort("pose"))
    log("reference_velocity", reference.GetOutputPort("velocity"))
    log("disturbance", disturbance.GetOutputPort("generalized_force"))
    for port_name, key in _CONTROLLER_SIGNALS.items():
        if control.HasOutputPort(port_name):
            log(f"signal:{key}", control.GetOutputPort(port_name))
    if estimator is not None:  # held like the controller signals: row k = estimate given data up to t_k
        log("signal:current_estimate", estimator.GetOutputPort("current_estimate"))
    if sensors:
        log("signal:measured_state", sensors["measured_state"].GetOutputPort("measured_state"))
    return loggers


def simulate(
    scenario: Scenario,
    controller: str = "open-loop",
    duration_s: float | None = None,
    progress: Callable[[float], None] | None = None,
    built: BuiltDiagram | None = None,
    **options: object,
) -> SimulationLog:
    """Run one closed-loop simulation and return its log.

    Parameters
    ----------
    scenario, controller
        What to run.
    duration_s
        Overrides ``scenario.simulation.duration_s``.
    progress
        Called with the simulated time about once per simulated second.
    built
        A diagram from :func:`build_diagram` to reuse.

    A plant that diverges so far that the integrator gives up (:data:`INTEGRATOR_DIVERGENCE_MESSAGES`)
    ends the run there: the log holds every row up to it and one last row with a non-finite state
    (``metrics.json``: ``diverged``, and ``simulation_stopped`` with the time and the message).
    """
    built = built or build_diagram(scenario, controller, **options)
    duration = scenario.simulation.duration_s if duration_s is None else float(duration_s)
    simulator = Simulator(built.diagram)
    simulator.get_mutable_integrator().set_target_accuracy(scenario.simulation.integrator_accuracy)
    context = simulator.get_mutable_context()
    start = time.perf_counter()
    simulator.Initialize()
    stopped = _advance(simulator, duration, progress)
    wall = time.perf_counter() - start

    def read(name: str) -> np.ndarray:
        sink_log = built.loggers[name].FindLog(context)
        return sink_log.data().T.copy()

    times = built.loggers["state"].FindLog(context).sample_times().copy()
    state = read("state")
    signals = {}
    actuation = read("actuation")
    held = {"actuation": actuation}
    for name in built.loggers:
        if name.startswith("signal:"):
            held[name] = read(name)
    reference = {name: read(name) for name in ("reference_pose", "reference_velocity", "disturbance")}
    if stopped is not None:  # one last row at the stop: the state non-finite, the rest held
        times, state = np.append(times, stopped["time_s"]), np.vstack([state, np.full(state.shape[1], np.nan)])
        held = {name: np.vstack([data, data[-1:]]) for name, data in held.items()}
        reference = {name: np.vstack([data, data[-1:]]) for name, data in reference.items()}
    if controller != "open-loop":
        for name, data in held.items():  # row k: value applied on [t_k, t_{k+1})
            if name not in _FEEDTHROUGH_SIGNALS:
                held[name] = np.vstack([data[1:], data[-1:]])
    for name, data in held.items():
        if name.startswith("signal:"):
            signals[name.removeprefix("signal:")] = data
    limits = built.plant.actuator_limits
    stats = getattr(built.controller, "statistics", None)
    stats = stats(context) if callable(stats) else {}
    if built.sensors:
        stats = {**stats, "sensors": _sensor_counters(built, context)}
    if stopped is not None:
        stats = {**stats, "simulation_stopped": stopped}
    return SimulationLog(
        controller=controller,
        scenario=scenario.name,
        time=times,
        state=state,
        actuation=np.clip(held["actuation"], -limits, limits),
        **reference,
        signals=signals,
        wall_time_s=wall,
        controller_stats=stats,
        synthesis=getattr(built.controller, "synthesis", None),
        disturbance_scale=built.scenario.disturbance.scale,
    )


def _advance(simulator: Simulator, duration: float, progress: Callable[[float], None] | None) -> dict | None:
    """Advance to ``duration`` (in 1 s steps reported to ``progress``, when given). ``None``, or where
    and why the integrator gave up on a diverging plant (:data:`INTEGRATOR_DIVERGENCE_MESSAGES`):
    ``{"time_s", "message"}``, ``metrics.json``'s ``simulation_stopped``."""
    t = 0.0
    try:
        while t < duration - 1e-12:
            t = duration if progress is None else min(duration, t + 1.0)
            simulator.AdvanceTo(t)
            if progress is not None:
                progress(t)
    except RuntimeError as error:
        if not any(message in str(error) for message in INTEGRATOR_DIVERGENCE_MESSAGES):
            raise
        return {"time_s": float(simulator.get_context().get_time()), "message": str(error).splitlines()[0]}
    return None


def _sensor_counters(built: BuiltDiagram, context: object) -> dict[str, int]:
    """Dropped DVL samples and the steps the consumers held the last valid one (``metrics.json``
    ``sensors``)."""
    keys = {"dvl_bottom_track": "dvl_dropped_samples", "dead_reckoning": "dead_reckoning_held_steps",
            "measured_state": "measured_state_held_steps"}
    return {key: built.sensors[name].dropouts(built.sensors[name].GetMyContextFromRoot(context))
            for name, key in keys.items() if name in built.sensors and built.scenario.sensors.dvl.enabled}
