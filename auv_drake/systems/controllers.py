"""The online path-tracking controller as one Drake subdiagram (paper Algorithm 2).

:class:`PathTrackingController` wires the guidance (:mod:`auv_drake.systems.guidance`), the event
trigger (:class:`~auv_drake.systems.event_trigger.EventTriggerSystem`) and the tube MPC
(:class:`~auv_drake.systems.tube_mpc.TubeMpcSystem`); :func:`make_path_tracking_controller` builds
it for a scenario. Each system wraps a plain numerical object from :mod:`auv_drake.control` and keeps
that object's memory in its own discrete state, so a context fully describes the controller.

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
from pydrake.systems.framework import Context, Diagram, DiagramBuilder

from auv_drake.control.tube.trigger import EventTrigger
from auv_drake.control.tube.tube_controller import TubeController
from auv_drake.model.channels import CHANNELS
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario
from auv_drake.synthesis.results import TubeSynthesis
from auv_drake.systems.event_trigger import EventTriggerSystem
from auv_drake.systems.guidance import (
    LmpcGuidanceSystem,
    UnderactuatedGuidanceSystem,
    guidance_limits,
    make_guidance_system,
)
from auv_drake.systems.relative_velocity import WaterRelativeVelocity
from auv_drake.systems.tube_mpc import TubeMpcSystem

__all__ = ["PathTrackingController", "make_path_tracking_controller"]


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
        if trigger is not None and guidance.HasInputPort("speed_cell"):  # the active cell's turn (a held output)
            builder.Connect(tube_mpc.GetOutputPort("speed_cell"), guidance.GetInputPort("speed_cell"))
        if trigger is not None and guidance.HasInputPort("tube_handed_back"):  # the MPC's limits after a hand-back
            builder.Connect(tube_mpc.GetOutputPort("handed_back"), guidance.GetInputPort("tube_handed_back"))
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
            "tube_hand_back": self._hand_back_figures(context),
            "speed_cells": self._speed_cell_figures(),
        }

    def _hand_back_figures(self, context: Context) -> dict[str, object] | None:
        """The hand-back of the tube to the start-up OCP (``docs/design.md`` §9, "Hand-back"): its time,
        the channel outside its tube and the breach duration that triggered it; ``None`` if the tube was
        not handed back (and for ``mpc``)."""
        event = self.tube_mpc.hand_back(context)
        if event is None:
            return None
        return {**event, "after_breach_s": self.tube_mpc.controller.config.hand_back_after_breach_s}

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
