"""The online controllers as Drake ``LeafSystem``s (SPEC 5, 8; issue 4).

Each system wraps a plain numerical object from :mod:`auv_drake.control` and keeps that object's
memory in its own discrete state, so a context fully describes the controller.

Timing semantics (SPEC 8): the chain LMPC → trigger → tube MPC must not add a sample of delay per
stage. ``LmpcGuidanceSystem`` and ``EventTriggerSystem`` therefore compute their outputs with
*direct feedthrough* from their inputs and their (pre-update) memory; the result of the step,
including the new memory, is one cached output (``step_result``) that both the public output ports
and the system's own periodic discrete update read, so every QP is solved once per period. The
``TubeMpcSystem`` (and ``NominalMpcSystem``) update their discrete state at ``t_k`` from the
measurement at ``t_k`` and the step-``k`` speed command and mode; the plant reads the actuation
from that state, so ``τ`` on ``[t_k, t_{k+1})`` is computed from the step-``k`` measurement.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.framework import BasicVector, Context, Diagram, DiagramBuilder, DiscreteValues, LeafSystem

from auv_drake.control.lmpc import LmpcGuidance
from auv_drake.control.trigger import EventTrigger
from auv_drake.control.tube_controller import TubeController
from auv_drake.model.channels import CHANNELS
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario
from auv_drake.synthesis.results import TubeSynthesis
from auv_drake.systems.guidance import LmpcGuidanceSystem

__all__ = [
    "LmpcGuidanceSystem",
    "EventTriggerSystem",
    "TubeMpcSystem",
    "PathTrackingController",
    "make_path_tracking_controller",
]


class EventTriggerSystem(LeafSystem):
    """Event trigger with start-up mode (SPEC 8.2; paper Algorithm 2, line 3).

    .. pydrake_system::

        name: EventTriggerSystem
        input_ports:
        - speed_command
        - state
        output_ports:
        - mode
        - step_result

    ``mode`` is a :class:`~auv_drake.control.trigger.TubeMode` as a float (0 start-up, 1 rigid,
    2 adaptive), computed with direct feedthrough from the step-``k`` speed command and the
    measured surge speed.
    """

    def __init__(self, trigger: EventTrigger, period: float) -> None:
        super().__init__()
        self._trigger = trigger
        self._memory_index = self.DeclareDiscreteState(trigger.get_memory())
        self._command_port = self.DeclareVectorInputPort("speed_command", 5)
        self._state_port = self.DeclareVectorInputPort("state", 10)
        self._result_port = self.DeclareVectorOutputPort(
            "step_result",
            1 + trigger.memory_size,
            self._calc_step,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.discrete_state_ticket(self._memory_index)},
        )
        self.DeclareVectorOutputPort(
            "mode",
            1,
            self._calc_mode,
            prerequisites_of_calc={self.cache_entry_ticket(self._result_port.cache_entry().cache_index())},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _calc_step(self, context: Context, output: BasicVector) -> None:
        trigger = self._trigger
        trigger.set_memory(context.get_discrete_state(self._memory_index).get_value())
        mode = trigger.step(self._command_port.Eval(context)[0], self._state_port.Eval(context)[5])
        output.SetFromVector(np.concatenate([[float(mode)], trigger.get_memory()]))

    def _calc_mode(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._result_port.Eval(context)[:1])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        discrete_state.set_value(self._memory_index, self._result_port.Eval(context)[1:])


# Layout of the TubeMpcSystem's "signals" discrete state (all held over the period).
_SIGNALS = {
    "actuation": slice(0, 3),
    "nominal_velocity": slice(3, 8),
    "nominal_actuation": slice(8, 11),
    "mode": slice(11, 12),
    "tube_level": slice(12, 15),
    "unsaturated_actuation": slice(15, 18),
}
_SIGNAL_SIZE = 18
# Counters (discrete state): qp_failures and fallbacks per channel, then OCP solves.
_COUNTERS = ("qp_failures", "fallbacks", "solves")


class TubeMpcSystem(LeafSystem):
    """The three channels' tube MPC (``rtmpc``/``atmpc``) or the nominal MPC (``mpc``): SPEC 8.3–8.4.

    .. pydrake_system::

        name: TubeMpcSystem
        input_ports:
        - state
        - speed_command
        - mode (optional)
        output_ports:
        - actuation
        - nominal_velocity
        - nominal_actuation
        - mode
        - tube_level
        - unsaturated_actuation

    At each ``t_k`` the discrete update reads the measured state, the LMPC command and the trigger's
    mode of step ``k`` and stores ``τ_k = sat(τ̄_0 + K (ν − ν̄))`` (Algorithm 2, line 8) with the
    nominal states; the outputs are that held state. ``mode`` is the mode actually applied (the
    tube defers engagement while its OCP is infeasible from the measurement); ``tube_level`` is
    ``sqrt(z'Pz/γ)`` per channel (rigid-tube units: ≤ 1 is inside Ω). When the ``mode`` input is
    not connected (the ``mpc`` baseline) the controller runs its nominal variant.

    Per-step controller times (wall clock of the step, and of each channel's OCP) are kept on the
    Python object in :attr:`step_times` for the metrics; they are diagnostics, not state.
    """

    def __init__(self, controller: TubeController, initial_actuation: np.ndarray | None = None) -> None:
        super().__init__()
        self._controller = controller
        signals = np.zeros(_SIGNAL_SIZE)
        if initial_actuation is not None:
            signals[_SIGNALS["actuation"]] = initial_actuation
        self._memory_index = self.DeclareDiscreteState(controller.get_memory())
        self._signal_index = self.DeclareDiscreteState(signals)
        self._counter_index = self.DeclareDiscreteState(np.zeros(3 * len(_COUNTERS)))
        self._fault_index = self.DeclareDiscreteState(np.zeros(2))
        self._state_port = self.DeclareVectorInputPort("state", 10)
        self._command_port = self.DeclareVectorInputPort("speed_command", 5)
        self._mode_port = self.DeclareVectorInputPort("mode", 1)
        for name, part in _SIGNALS.items():
            self.DeclareVectorOutputPort(
                name,
                part.stop - part.start,
                lambda context, output, part=part: output.SetFromVector(
                    context.get_discrete_state(self._signal_index).get_value()[part]
                ),
                prerequisites_of_calc={self.discrete_state_ticket(self._signal_index)},
            )
        self.DeclarePeriodicDiscreteUpdateEvent(controller.period, 0.0, self._update)
        self.step_times: list[float] = []
        self.channel_times: dict[str, list[float]] = {c: [] for c in CHANNELS}

    @property
    def controller(self) -> TubeController:
        return self._controller

    def _counter_values(self) -> np.ndarray:
        ocps = self._controller.ocps
        return np.array([getattr(ocps[c], name) for name in _COUNTERS for c in CHANNELS], dtype=float)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        """One tube-MPC step (Algorithm 2, lines 3–8).

        Faults never stop the run (SPEC 8): with a non-finite measurement or command, or when the
        controller raises, the previous actuation is held for the period, the controller memory is
        left as it was, and the event is counted (``faults``; an exception also counts as a
        fallback). Infeasible or failed QPs are handled inside the controller (shifted plan plus
        feedback) and counted there.
        """
        controller = self._controller
        memory = context.get_discrete_state(self._memory_index).get_value()
        faults = context.get_discrete_state(self._fault_index).get_value().copy()
        state = self._state_port.Eval(context)
        command = self._command_port.Eval(context)
        mode = self._mode_port.Eval(context)[0] if self._mode_port.HasValue(context) else 0.0
        start = time.perf_counter()
        if not (np.all(np.isfinite(state)) and np.all(np.isfinite(command)) and np.isfinite(mode)):
            faults[0] += 1
            discrete_state.set_value(self._fault_index, faults)
            self.step_times.append(time.perf_counter() - start)
            return
        controller.set_memory(memory)
        before = self._counter_values()
        try:
            tau, info = controller.step(context.get_time(), state, command, int(mode))
        except Exception:  # noqa: BLE001 - a failing solver must not stop the run (SPEC 8)
            controller.set_memory(memory)
            faults[1] += 1
            discrete_state.set_value(self._fault_index, faults)
            self.step_times.append(time.perf_counter() - start)
            return
        counters = context.get_discrete_state(self._counter_index).get_value() + self._counter_values() - before
        signals = np.zeros(_SIGNAL_SIZE)
        signals[_SIGNALS["actuation"]] = tau
        signals[_SIGNALS["nominal_velocity"]] = info["nominal_velocity"]
        signals[_SIGNALS["nominal_actuation"]] = info["nominal_input"]
        signals[_SIGNALS["mode"]] = info["mode"]
        signals[_SIGNALS["tube_level"]] = [info["tube_level"][c] for c in CHANNELS]
        signals[_SIGNALS["unsaturated_actuation"]] = info["tau_unsaturated"]
        discrete_state.set_value(self._memory_index, controller.get_memory())
        discrete_state.set_value(self._signal_index, signals)
        discrete_state.set_value(self._counter_index, counters)
        self.step_times.append(info["step_time_s"])
        for c in CHANNELS:
            self.channel_times[c].append(info["total_time_s"][c])

    def faults(self, context: Context) -> dict[str, int]:
        """Steps held because of a non-finite input or a controller exception."""
        values = context.get_discrete_state(self._fault_index).get_value()
        return {"non_finite_measurements": int(values[0]), "solver_exceptions": int(values[1])}

    def counters(self, context: Context) -> dict[str, dict[str, int]]:
        """Counted QP failures, fallbacks and solves per channel (from this system's context)."""
        values = context.get_discrete_state(self._counter_index).get_value()
        n = len(CHANNELS)
        return {name: {c: int(values[i * n + j]) for j, c in enumerate(CHANNELS)} for i, name in enumerate(_COUNTERS)}


class PathTrackingController(Diagram):
    """LMPC guidance → event trigger → tube MPC (or LMPC → nominal MPC), as one subdiagram.

    .. pydrake_system::

        name: PathTrackingController
        input_ports:
        - state
        - reference_preview
        output_ports:
        - actuation
        - speed_command
        - nominal_velocity
        - nominal_actuation
        - mode
        - tube_level
        - unsaturated_actuation

    Built by :func:`make_path_tracking_controller`.
    """

    def __init__(
        self,
        name: str,
        guidance: LmpcGuidanceSystem,
        tube_mpc: TubeMpcSystem,
        trigger: EventTriggerSystem | None,
        synthesis: TubeSynthesis,
    ) -> None:
        super().__init__()
        builder = DiagramBuilder()
        builder.AddNamedSystem("lmpc_guidance", guidance)
        builder.AddNamedSystem("tube_mpc" if trigger is not None else "nominal_mpc", tube_mpc)
        state_inputs = [guidance.GetInputPort("state"), tube_mpc.GetInputPort("state")]
        builder.Connect(guidance.GetOutputPort("speed_command"), tube_mpc.GetInputPort("speed_command"))
        if trigger is not None:
            builder.AddNamedSystem("event_trigger", trigger)
            builder.Connect(guidance.GetOutputPort("speed_command"), trigger.GetInputPort("speed_command"))
            builder.Connect(trigger.GetOutputPort("mode"), tube_mpc.GetInputPort("mode"))
            state_inputs.append(trigger.GetInputPort("state"))
        exported = builder.ExportInput(state_inputs[0], "state")
        for port in state_inputs[1:]:
            builder.ConnectInput(exported, port)
        builder.ExportInput(guidance.GetInputPort("reference_preview"), "reference_preview")
        builder.ExportOutput(tube_mpc.GetOutputPort("actuation"), "actuation")
        builder.ExportOutput(guidance.GetOutputPort("speed_command"), "speed_command")
        for signal in ("nominal_velocity", "nominal_actuation", "mode", "tube_level", "unsaturated_actuation"):
            builder.ExportOutput(tube_mpc.GetOutputPort(signal), signal)
        builder.BuildInto(self)
        self.set_name(name)
        self.guidance = guidance
        self.tube_mpc = tube_mpc
        self.trigger = trigger
        self.synthesis = synthesis

    def statistics(self, root_context: Context) -> dict[str, object]:
        """Controller figures for ``metrics.json``: step times, QP failures, fallbacks."""
        context = self.tube_mpc.GetMyContextFromRoot(root_context)
        counters = self.tube_mpc.counters(context)
        tube_faults = self.tube_mpc.faults(context)
        lmpc_faults = self.guidance.faults(self.guidance.GetMyContextFromRoot(root_context))
        exceptions = tube_faults["solver_exceptions"] + lmpc_faults["solver_exceptions"]
        guidance = self.guidance.guidance
        step_ms = np.asarray(self.tube_mpc.step_times) * 1e3
        lmpc_ms = np.asarray(self.guidance.step_times[: len(step_ms)]) * 1e3
        total = step_ms + lmpc_ms
        return {
            "step_time_ms": _time_summary(total),
            "breakdown_ms": {
                "tube_mpc": _time_summary(step_ms),
                "lmpc": _time_summary(lmpc_ms),
                **{c: _time_summary(np.asarray(v) * 1e3) for c, v in self.tube_mpc.channel_times.items()},
            },
            "qp_failures": sum(counters["qp_failures"].values()) + guidance.qp_failures,
            "fallbacks": sum(counters["fallbacks"].values()) + guidance.fallbacks + exceptions,
            "faults": {"lmpc": lmpc_faults, "tube_mpc": tube_faults},
            "qp_failures_by_channel": {**counters["qp_failures"], "lmpc": guidance.qp_failures},
            "fallbacks_by_channel": {**counters["fallbacks"], "lmpc": guidance.fallbacks},
            "certified_fraction": {c: self.synthesis.channel(c).certified_fraction for c in CHANNELS},
        }


def _time_summary(values_ms: np.ndarray) -> dict[str, float]:
    if values_ms is None or len(values_ms) == 0:
        return {"mean": None, "median": None, "p99": None, "max": None}
    return {
        "mean": float(np.mean(values_ms)),
        "median": float(np.median(values_ms)),
        "p99": float(np.percentile(values_ms, 99)),
        "max": float(np.max(values_ms)),
    }


_POLICY = {"mpc": "nominal", "rtmpc": "rigid", "atmpc": "event"}


def make_path_tracking_controller(
    scenario: Scenario, controller: str, synthesis: TubeSynthesis | None = None
) -> PathTrackingController:
    """The ``mpc``, ``rtmpc`` or ``atmpc`` controller of SPEC 1 for ``scenario``.

    Parameters
    ----------
    scenario
        The experiment (weights, limits, period, reference).
    controller
        ``mpc`` (LMPC + nominal MPC, no tube), ``rtmpc`` (rigid tube) or ``atmpc`` (event-triggered
        rigid/flexible tube).
    synthesis
        Offline tube data; computed (or read from the cache) with
        :func:`auv_drake.synthesis.synthesize.synthesize` when omitted. The ``mpc`` baseline uses
        only its original (untightened) bounds and terminal weights.
    """
    if controller not in _POLICY:
        raise ValueError(f"controller: unknown {controller!r} (choose from {', '.join(_POLICY)})")
    if synthesis is None:
        from auv_drake.synthesis.synthesize import synthesize

        synthesis = synthesize(scenario)
    period = scenario.simulation.control_period_s
    initial = scenario.initial.state()
    guidance = LmpcGuidance(scenario.guidance, period, initial_speed=initial[5:])
    vehicle = load_vehicle(scenario.vehicle.data)
    tube = TubeController(
        vehicle,
        synthesis,
        scenario.controllers,
        period,
        scenario.actuators.magnitude(),
        scenario.actuators.rate_per_step(),
        variant="mpc" if controller == "mpc" else "tube",
    )
    trigger = None
    if controller != "mpc":
        trigger = EventTriggerSystem(
            EventTrigger.from_tubes(synthesis, scenario.controllers.trigger_surge_step, _POLICY[controller]), period
        )
    return PathTrackingController(
        controller, LmpcGuidanceSystem(guidance, initial[5:]), TubeMpcSystem(tube), trigger, synthesis
    )
