"""The online controllers as Drake ``LeafSystem``s (paper Algorithm 2).

Each system wraps a plain numerical object from :mod:`auv_drake.control` and keeps that object's
memory in its own discrete state, so a context fully describes the controller.

Timing semantics: the chain LMPC → trigger → tube MPC must not add a sample of delay per
stage. The guidance systems (``UnderactuatedGuidanceSystem``, ``LmpcGuidanceSystem``) and
``EventTriggerSystem`` therefore compute their outputs with *direct feedthrough* from their inputs
and their (pre-update) memory; the result of the step, including the new memory, is one cached
output (``step_result``) that both the public output ports and the system's own periodic discrete
update read, so every QP is solved once per period, plus a trial solve of the channel OCPs when the
tube engages (or tries to) or the speed cell switches (:class:`~auv_drake.control.tube.tube_controller.TubeController`
checks that the tube OCPs are feasible from there, then restores its memory). The
``TubeMpcSystem`` (also the nominal MPC: variant ``mpc``) updates its discrete state at ``t_k`` from
the measurement at ``t_k`` and the step-``k`` speed command and mode; the plant reads the actuation
from that state, so ``τ`` on ``[t_k, t_{k+1})`` is computed from the step-``k`` measurement.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.containers import namedview
from pydrake.systems.framework import BasicVector, Context, Diagram, DiagramBuilder, DiscreteValues, LeafSystem

from auv_drake.control.statistics import Statistics
from auv_drake.control.tube.trigger import EventTrigger
from auv_drake.control.tube.tube_controller import TubeController
from auv_drake.model.channels import CHANNELS
from auv_drake.model.dynamics import STATE_SIZE
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario
from auv_drake.synthesis.results import TubeSynthesis
from auv_drake.systems.guidance import (
    LmpcGuidanceSystem,
    UnderactuatedGuidanceSystem,
    guidance_limits,
    make_guidance_system,
)
from auv_drake.systems.relative_velocity import WaterRelativeVelocity

__all__ = [
    "LmpcGuidanceSystem",
    "EventTriggerSystem",
    "TubeMpcSystem",
    "TriggerStep",
    "TubeMpcCounters",
    "TubeMpcFaults",
    "SIGNALS",
    "PathTrackingController",
    "make_path_tracking_controller",
]


class EventTriggerSystem(LeafSystem):
    """Event trigger with start-up mode (paper Algorithm 2, line 3; :mod:`auv_drake.control.tube.trigger`).

    .. pydrake_system::

        name: EventTriggerSystem
        input_ports:
        - speed_command
        - state
        - path_acquired (optional)
        output_ports:
        - mode
        - step_result

    ``mode`` is a :class:`~auv_drake.control.tube.trigger.TubeMode` as a float (0 startup, 1 rigid,
    2 flexible), computed with direct feedthrough from the step-``k`` speed command and the
    measured surge speed; ``path_acquired`` (the guidance's flag, taken as 1 when unconnected) gates
    the engagement. ``step_result`` is a :data:`TriggerStep` (the mode and the new memory).
    The trigger's step time goes to ``stats`` (``"trigger.step"``), reset at initialization.
    """

    def __init__(self, trigger: EventTrigger, period: float, stats: Statistics | None = None) -> None:
        super().__init__()
        self._trigger = trigger
        self.stats = Statistics() if stats is None else stats
        self._memory_index = self.DeclareDiscreteState(trigger.get_memory())
        self._command_port = self.DeclareVectorInputPort("speed_command", 5)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._acquired_port = self.DeclareVectorInputPort("path_acquired", 1)
        self._result_port = self.DeclareVectorOutputPort(
            "step_result",
            len(TriggerStep.get_fields()),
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
        self.DeclareInitializationPublishEvent(lambda context: self.stats.reset())

    @property
    def trigger(self) -> EventTrigger:
        return self._trigger

    def _calc_step(self, context: Context, output: BasicVector) -> None:
        start = self.stats.clock()
        trigger = self._trigger
        trigger.set_memory(context.get_discrete_state(self._memory_index).get_value())
        acquired = (not self._acquired_port.HasValue(context)) or self._acquired_port.Eval(context)[0] > 0.5
        mode = trigger.step(self._command_port.Eval(context)[0], self._state_port.Eval(context)[5], acquired)
        output.SetFromVector(np.concatenate([[float(mode)], trigger.get_memory()]))
        self.stats.record("trigger.step", start)

    def _calc_mode(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, TriggerStep(self._result_port.Eval(context)).mode)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        result = TriggerStep(self._result_port.Eval(context))
        discrete_state.set_value(self._memory_index, [getattr(result, f) for f in EventTrigger.MEMORY_FIELDS])


TriggerStep = namedview("TriggerStep", ["mode", *EventTrigger.MEMORY_FIELDS])
"""Layout of the trigger's ``step_result`` port: the mode, then the trigger's new memory."""

# The TubeMpcSystem's held signals: one discrete-state group and one output port each (sizes).
SIGNALS = {
    "actuation": len(CHANNELS),
    "nominal_velocity": 5,
    "nominal_actuation": len(CHANNELS),
    "mode": 1,
    "tube_level": len(CHANNELS),
    "unsaturated_actuation": len(CHANNELS),
    "speed_cell": 1,
}
_COUNTERS = ("qp_failures", "fallbacks", "solves", "rigid_retries", "input_rows_relaxed")
TubeMpcCounters = namedview("TubeMpcCounters", [f"{name}_{c}" for name in _COUNTERS for c in CHANNELS])
"""Layout of the TubeMpcSystem's ``counters`` group: QP failures, fallbacks, solves, rigid retries
(failed flexible QPs solved again with the rigid tube) and relaxed input rows (tube-mode QPs solved
again with the nominal's own stage-0 rows) per channel."""
TubeMpcFaults = namedview("TubeMpcFaults", ["non_finite_measurements", "solver_exceptions"])
"""Layout of the TubeMpcSystem's ``faults`` group: steps held because of a fault."""


class TubeMpcSystem(LeafSystem):
    """The three channels' tube MPC (``rtmpc``/``atmpc``) or the nominal MPC (``mpc``); Algorithm 2.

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
        - speed_cell

    At each ``t_k`` the discrete update reads the measured state, the LMPC command and the trigger's
    mode of step ``k`` and stores ``τ_k = sat(τ̄_0 + K (ν − ν̄))`` (Algorithm 2, line 8) with the
    nominal states; the outputs are that held state. ``mode`` is the mode actually applied (the
    tube defers engagement while its OCP is infeasible from the measurement); ``tube_level`` is
    the error level per channel relative to the *active* tube (≤ 1 is inside it): ``sqrt(z'Pz/γ)``
    after a rigid step (Ω), ``sqrt(z'Pz/γ) / s_1`` after a flexible step (``s_1`` the level the QP of
    the previous step tightened its stage 1 for, eq. 38), so containment metrics measure against the
    tube the QP relied on; ``speed_cell`` is the index of the speed cell whose heading and depth
    tubes the step used (0 without cells, ``docs/design.md`` §11.1). When the ``mode`` input is
    not connected (the ``mpc`` baseline) the controller runs its nominal variant.

    Discrete state, one group each: ``memory`` (the controller's, :meth:`TubeController.get_memory
    <auv_drake.control.tube.tube_controller.TubeController.get_memory>`), one group per signal of
    :data:`SIGNALS`, ``counters`` (:data:`TubeMpcCounters`) and ``faults`` (:data:`TubeMpcFaults`).
    Per-step times go to the controller's :class:`~auv_drake.control.statistics.Statistics`
    (:attr:`stats`), reset at initialization; they are diagnostics, not state.
    """

    def __init__(self, controller: TubeController, initial_actuation: np.ndarray | None = None) -> None:
        super().__init__()
        self._controller = controller
        self.stats = controller.stats
        self._memory_index = self.DeclareDiscreteState(controller.get_memory())
        self._signal_index = {}
        for name, size in SIGNALS.items():
            value = np.zeros(size)
            if name == "actuation" and initial_actuation is not None:
                value[:] = initial_actuation
            self._signal_index[name] = index = self.DeclareDiscreteState(value)
            self.DeclareStateOutputPort(name, index)
        self._counter_index = self.DeclareDiscreteState(np.zeros(len(TubeMpcCounters.get_fields())))
        self._fault_index = self.DeclareDiscreteState(np.zeros(len(TubeMpcFaults.get_fields())))
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._command_port = self.DeclareVectorInputPort("speed_command", 5)
        self._mode_port = self.DeclareVectorInputPort("mode", 1)
        self.DeclarePeriodicDiscreteUpdateEvent(controller.period, 0.0, self._update)
        self.DeclareInitializationPublishEvent(lambda context: self.stats.reset())

    @property
    def controller(self) -> TubeController:
        return self._controller

    def _counter_values(self) -> np.ndarray:
        ocps = self._controller.ocps
        return np.array([getattr(ocps[c], name) for name in _COUNTERS for c in CHANNELS], dtype=float)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        """One tube-MPC step (Algorithm 2, lines 3–8).

        Faults never stop the run: with a non-finite measurement or command, or when the
        controller raises, the previous actuation is held for the period, the controller memory is
        left as it was, and the event is counted (``faults``; an exception also counts as a
        fallback). Infeasible or failed QPs are handled inside the controller (shifted plan plus
        feedback) and counted there.
        """
        controller = self._controller
        start = self.stats.clock()
        memory = context.get_discrete_state(self._memory_index).get_value()
        faults = TubeMpcFaults(context.get_discrete_state(self._fault_index).get_value().copy())
        state = self._state_port.Eval(context)
        command = self._command_port.Eval(context)
        mode = self._mode_port.Eval(context)[0] if self._mode_port.HasValue(context) else 0.0
        if not (np.all(np.isfinite(state)) and np.all(np.isfinite(command)) and np.isfinite(mode)):
            faults.non_finite_measurements += 1
            discrete_state.set_value(self._fault_index, faults[:])
            self.stats.record("tube.step", start)
            return
        controller.set_memory(memory)
        before = self._counter_values()
        try:
            tau, info = controller.step(context.get_time(), state, command, int(mode))
        except Exception:  # noqa: BLE001 - a failing solver must not stop the run
            controller.set_memory(memory)
            faults.solver_exceptions += 1
            discrete_state.set_value(self._fault_index, faults[:])
            self.stats.record("tube.step", start)
            return
        counters = context.get_discrete_state(self._counter_index).get_value() + self._counter_values() - before
        signals = {"actuation": tau, "nominal_velocity": info.nominal_velocity,
                   "nominal_actuation": info.nominal_input, "mode": [info.mode],
                   "tube_level": [info.tube_level[c] for c in CHANNELS],
                   "unsaturated_actuation": info.tau_unsaturated, "speed_cell": [info.speed_cell]}
        discrete_state.set_value(self._memory_index, controller.get_memory())
        for name, index in self._signal_index.items():
            discrete_state.set_value(index, signals[name])
        discrete_state.set_value(self._counter_index, counters)

    def faults(self, context: Context) -> dict[str, int]:
        """Steps held because of a non-finite input or a controller exception."""
        values = TubeMpcFaults(context.get_discrete_state(self._fault_index).get_value())
        return {name: int(getattr(values, name)) for name in TubeMpcFaults.get_fields()}

    def counters(self, context: Context) -> dict[str, dict[str, int]]:
        """Counted QP failures, fallbacks, solves and rigid retries per channel (from this system's context)."""
        values = TubeMpcCounters(context.get_discrete_state(self._counter_index).get_value())
        return {name: {c: int(getattr(values, f"{name}_{c}")) for c in CHANNELS} for name in _COUNTERS}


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
        - speed_cell

    Built by :func:`make_path_tracking_controller`.
    """

    def __init__(
        self,
        name: str,
        guidance: LmpcGuidanceSystem | UnderactuatedGuidanceSystem,
        tube_mpc: TubeMpcSystem,
        trigger: EventTriggerSystem | None,
        synthesis: TubeSynthesis,
    ) -> None:
        super().__init__()
        builder = DiagramBuilder()
        builder.AddNamedSystem("lmpc_guidance", guidance)
        builder.AddNamedSystem("tube_mpc" if trigger is not None else "nominal_mpc", tube_mpc)
        state_inputs = [guidance.GetInputPort("state")]
        # the channel controllers work on water-relative velocities when a current estimate is used
        relative = None
        if guidance.HasInputPort("current_estimate"):
            relative = builder.AddNamedSystem("water_relative_velocity", WaterRelativeVelocity())
            state_inputs.append(relative.GetInputPort("state"))
            builder.Connect(guidance.GetOutputPort("speed_command"), relative.GetInputPort("speed_command"))
            channel_state = relative.GetOutputPort("relative_state")
            channel_command = relative.GetOutputPort("relative_speed_command")
            builder.Connect(channel_state, tube_mpc.GetInputPort("state"))
        else:
            state_inputs.append(tube_mpc.GetInputPort("state"))
            channel_command = guidance.GetOutputPort("speed_command")
        builder.Connect(channel_command, tube_mpc.GetInputPort("speed_command"))
        if trigger is not None:
            builder.AddNamedSystem("event_trigger", trigger)
            builder.Connect(channel_command, trigger.GetInputPort("speed_command"))
            builder.Connect(trigger.GetOutputPort("mode"), tube_mpc.GetInputPort("mode"))
            if guidance.HasOutputPort("path_acquired"):
                builder.Connect(guidance.GetOutputPort("path_acquired"), trigger.GetInputPort("path_acquired"))
            if relative is not None:
                builder.Connect(channel_state, trigger.GetInputPort("state"))
            else:
                state_inputs.append(trigger.GetInputPort("state"))
        exported = builder.ExportInput(state_inputs[0], "state")
        for port in state_inputs[1:]:
            builder.ConnectInput(exported, port)
        builder.ExportInput(guidance.GetInputPort("reference_preview"), "reference_preview")
        if relative is not None:
            current = builder.ExportInput(guidance.GetInputPort("current_estimate"), "current_estimate")
            builder.ConnectInput(current, relative.GetInputPort("current_estimate"))
        builder.ExportOutput(tube_mpc.GetOutputPort("actuation"), "actuation")
        builder.ExportOutput(guidance.GetOutputPort("speed_command"), "speed_command")
        for signal in ("nominal_velocity", "nominal_actuation", "mode", "tube_level", "unsaturated_actuation",
                       "speed_cell"):
            builder.ExportOutput(tube_mpc.GetOutputPort(signal), signal)
        builder.BuildInto(self)
        self.set_name(name)
        self.guidance = guidance
        self.tube_mpc = tube_mpc
        self.trigger = trigger
        self.synthesis = synthesis
        # one Statistics object for the whole controller (reset by the systems at initialization)
        self.stats = tube_mpc.stats
        guidance.stats = self.stats
        if trigger is not None:
            trigger.stats = self.stats

    def statistics(self, root_context: Context) -> dict[str, object]:
        """Controller figures for ``metrics.json``: step times, QP failures, fallbacks, rigid retries."""
        context = self.tube_mpc.GetMyContextFromRoot(root_context)
        counters = self.tube_mpc.counters(context)
        tube_faults = self.tube_mpc.faults(context)
        lmpc_faults = self.guidance.faults(self.guidance.GetMyContextFromRoot(root_context))
        exceptions = tube_faults["solver_exceptions"] + lmpc_faults["solver_exceptions"]
        guidance = self.guidance.guidance
        samples = self.stats.samples
        step_ms = np.asarray(samples["tube.step"]) * 1e3
        lmpc_ms = np.asarray(samples["guidance.step"][: len(step_ms)]) * 1e3
        step_ms = step_ms[: len(lmpc_ms)]
        total = step_ms + lmpc_ms
        return {
            "step_time_ms": _time_summary(total),
            "breakdown_ms": {
                "tube_mpc": _time_summary(step_ms),
                "lmpc": _time_summary(lmpc_ms),
                **{c: _time_summary(np.asarray(samples[f"{c}.step"]) * 1e3) for c in CHANNELS},
            },
            "qp_failures": sum(counters["qp_failures"].values()) + guidance.qp_failures,
            "fallbacks": sum(counters["fallbacks"].values()) + guidance.fallbacks + exceptions,
            "rigid_retries": sum(counters["rigid_retries"].values()),
            "input_rows_relaxed": sum(counters["input_rows_relaxed"].values()),
            "faults": {"lmpc": lmpc_faults, "tube_mpc": tube_faults},
            "qp_failures_by_channel": {**counters["qp_failures"], "lmpc": guidance.qp_failures},
            "fallbacks_by_channel": {**counters["fallbacks"], "lmpc": guidance.fallbacks},
            "rigid_retries_by_channel": dict(counters["rigid_retries"]),
            "input_rows_relaxed_by_channel": dict(counters["input_rows_relaxed"]),
            "certified_fraction": self.synthesis.certified_fractions(),
            "speed_cells": self._speed_cell_figures(),
        }

    def _speed_cell_figures(self) -> dict[str, object]:
        """The speed cells the tube controller switched between (``docs/design.md`` §11.1)."""
        controller = self.tube_mpc.controller
        return {"count": len(controller.cell_tubes),
                "speed_ranges_m_s": [list(r) for r in controller.cell_ranges if r is not None],
                "fractions": [cell.certified_fraction for cell in getattr(self.synthesis, "speed_cells", ())]}


def _time_summary(values_ms: np.ndarray) -> dict[str, float]:
    if values_ms is None or len(values_ms) == 0:
        return {"mean": None, "median": None, "p99": None, "max": None}
    return {
        "mean": float(np.mean(values_ms)),
        "median": float(np.median(values_ms)),
        "p99": float(np.percentile(values_ms, 99)),
        "max": float(np.max(values_ms)),
    }


_POLICY = {"mpc": "startup", "rtmpc": "rigid", "atmpc": "event"}


def make_path_tracking_controller(
    scenario: Scenario, controller: str, synthesis: TubeSynthesis | None = None, timing: bool = True
) -> PathTrackingController:
    """The ``mpc``, ``rtmpc`` or ``atmpc`` controller for ``scenario``.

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
    timing
        Keep the per-part wall times of every step (:attr:`Statistics.timing
        <auv_drake.control.statistics.Statistics.timing>`): the step-time figures of
        :meth:`PathTrackingController.statistics` (``metrics.json``) and of the bench; off, those
        figures are empty and the controller's numbers are the same.
    """
    if controller not in _POLICY:
        raise ValueError(f"controller: unknown {controller!r} (choose from {', '.join(_POLICY)})")
    if synthesis is None:
        from auv_drake.synthesis.synthesize import synthesize

        synthesis = synthesize(scenario)
    period = scenario.simulation.control_period_s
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
            EventTrigger.from_tubes(synthesis, scenario.controllers.trigger_surge_step, _POLICY[controller]), period,
            tube.stats,
        )
    tube.stats.timing = bool(timing)
    return PathTrackingController(
        controller,
        make_guidance_system(scenario, guidance_limits(scenario, controller, synthesis)),
        TubeMpcSystem(tube),
        trigger,
        synthesis,
    )
