"""``IlosPidController``: the integral-LOS + PID baseline (``ilos-pid``) as a Drake ``LeafSystem``.

The numerical law is :class:`auv_drake.control.baselines.ilos_pid.IlosPid`; this system keeps its memory
(integrators, previous actuation) in discrete state and updates it by a periodic discrete update at
the control period. The ``actuation`` output is that held state, so — like ``TubeMpcSystem`` — the
``τ`` applied on ``[t_k, t_{k+1})`` is computed from the measurement at ``t_k`` (no sample delay).
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from auv_drake.control.baselines.ilos_pid import IlosPid
from auv_drake.model.dynamics import STATE_SIZE
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario

__all__ = ["IlosPidController", "make_ilos_pid_controller"]


class IlosPidController(LeafSystem):
    """Integral line-of-sight guidance with heading, pitch and speed PID autopilots.

    .. pydrake_system::

        name: IlosPidController
        input_ports:
        - state
        - reference_pose
        - reference_velocity
        - current_estimate (optional)
        output_ports:
        - actuation
        - unsaturated_actuation

    ``state`` is the measured ``(η, ν)`` (10), ``reference_pose`` and ``reference_velocity`` the timed
    reference ``η_r(t)``, ``v_r(t)`` (5 each); ``current_estimate`` an earth-frame current estimate
    (3, m/s), used as feed-forward only when it is connected (and finite). ``actuation`` is the
    limited ``τ = (F_x, δ_r, δ_s)`` held over the period; ``unsaturated_actuation`` the command
    before the magnitude and rate limits.

    Faults never stop the run: with a non-finite measurement or reference the previous command is
    held, the memory is left as it was, and the event is counted (:meth:`faults`). Per-step wall
    times are kept on the Python object (:attr:`step_times`, emptied at initialization) for the
    metrics when ``timing`` is set.

    Parameters
    ----------
    law
        The numerical controller.
    initial_actuation
        ``τ`` before the first update (default zero).
    timing
        Keep the per-step wall times (:attr:`step_times`); off, the step-time figures are empty.
    """

    def __init__(self, law: IlosPid, initial_actuation: np.ndarray | None = None, timing: bool = True) -> None:
        super().__init__()
        self._law = law
        memory = law.initial_memory(initial_actuation)
        signals = np.zeros(6)
        signals[:3] = law.memory_layout.view(memory, "actuation")
        self._memory_index = self.DeclareDiscreteState(memory)
        self._signal_index = self.DeclareDiscreteState(signals)
        self._fault_index = self.DeclareDiscreteState(np.zeros(2))
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._pose_port = self.DeclareVectorInputPort("reference_pose", 5)
        self._velocity_port = self.DeclareVectorInputPort("reference_velocity", 5)
        self._current_port = self.DeclareVectorInputPort("current_estimate", 3)
        for name, part in (("actuation", slice(0, 3)), ("unsaturated_actuation", slice(3, 6))):
            self.DeclareVectorOutputPort(
                name,
                3,
                lambda context, output, part=part: output.SetFromVector(
                    context.get_discrete_state(self._signal_index).get_value()[part]
                ),
                prerequisites_of_calc={self.discrete_state_ticket(self._signal_index)},
            )
        self.DeclarePeriodicDiscreteUpdateEvent(law.period, 0.0, self._update)
        self.timing = bool(timing)
        self.step_times: list[float] = []
        self.DeclareInitializationPublishEvent(lambda context: self.step_times.clear())

    @property
    def law(self) -> IlosPid:
        """The numerical controller (gains, limits)."""
        return self._law

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        """One control step at ``t_k`` from the step-``k`` measurement and reference."""
        start = time.perf_counter() if self.timing else 0.0
        state = self._state_port.Eval(context)
        pose = self._pose_port.Eval(context)
        velocity = self._velocity_port.Eval(context)
        current = self._current_port.Eval(context) if self._current_port.HasValue(context) else None
        if current is not None and not np.all(np.isfinite(current)):
            current = None  # a bad estimate only loses the feed-forward
        if not (np.all(np.isfinite(state)) and np.all(np.isfinite(pose)) and np.all(np.isfinite(velocity))):
            faults = context.get_discrete_state(self._fault_index).get_value().copy()
            faults[0] += 1
            discrete_state.set_value(self._fault_index, faults)
            if self.timing:
                self.step_times.append(time.perf_counter() - start)
            return
        law = self._law
        law.set_memory(context.get_discrete_state(self._memory_index).get_value())
        tau, info = law.step(state, pose, velocity, current)
        discrete_state.set_value(self._memory_index, law.get_memory())
        discrete_state.set_value(self._signal_index, np.concatenate([tau, info["unsaturated"]]))
        if self.timing:
            self.step_times.append(time.perf_counter() - start)

    def faults(self, context: Context) -> dict[str, int]:
        """Steps held because of a non-finite input (from this system's context)."""
        values = context.get_discrete_state(self._fault_index).get_value()
        return {"non_finite_measurements": int(values[0]), "solver_exceptions": int(values[1])}

    def statistics(self, root_context: Context) -> dict[str, object]:
        """Controller figures for ``metrics.json``: step times, QP failures (none), fallbacks, faults."""
        faults = self.faults(self.GetMyContextFromRoot(root_context))
        times_ms = np.asarray(self.step_times) * 1e3
        if times_ms.size == 0:
            summary: dict[str, float | None] = {"mean": None, "median": None, "p99": None, "max": None}
        else:
            summary = {
                "mean": float(np.mean(times_ms)),
                "median": float(np.median(times_ms)),
                "p99": float(np.percentile(times_ms, 99)),
                "max": float(np.max(times_ms)),
            }
        return {
            "step_time_ms": summary,
            "qp_failures": 0,
            "fallbacks": 0,
            "faults": {"ilos_pid": faults},
        }


def make_ilos_pid_controller(scenario: Scenario, timing: bool = True) -> IlosPidController:
    """The ``ilos-pid`` baseline for ``scenario``: gains ``scenario.ilos_pid``, the scenario's actuator
    limits and control period, and the nominal vehicle model (no δ_CD, no disturbance).

    It keeps the bounds the MPC controllers keep (``docs/design.md`` §7.1): the surge speed through
    the water is capped at ``guidance.underactuated.surge_command_max`` (the underactuated
    guidance's surge cap), and the yaw-rate and pitch-rate commands stay inside the heading and
    depth state boxes (``synthesis.state_box``: the override if the scenario sets one, else the
    largest box the synthesis searches from) shrunk by ``ilos_pid.state_box_margin``.
    """
    margin = 1.0 - scenario.ilos_pid.state_box_margin
    law = IlosPid(
        scenario.ilos_pid,
        load_vehicle(scenario.vehicle.data),
        scenario.simulation.control_period_s,
        scenario.actuators.magnitude(),
        scenario.actuators.rate_per_step(),
        surge_speed_max=scenario.guidance.underactuated.surge_command_max,
        yaw_rate_max=margin * scenario.synthesis.state_box("heading")[1],
        pitch_rate_max=margin * scenario.synthesis.state_box("depth")[1],
    )
    controller = IlosPidController(law, timing=timing)
    controller.set_name("ilos_pid")
    return controller
