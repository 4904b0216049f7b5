"""``TubeMpcSystem``: the three channels' tube MPC, or the nominal MPC, as a Drake ``LeafSystem``
(paper Algorithm 2, lines 4–8).

The law is :class:`auv_drake.control.tube.tube_controller.TubeController`; this system keeps its
memory, the held signals of :data:`SIGNALS`, the solver counters (:data:`TubeMpcCounters`) and the
faults (:data:`TubeMpcFaults`) as discrete state, updated at each ``t_k``.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.containers import namedview
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from auv_drake.control.tube.tube_controller import TubeController
from auv_drake.model.channels import CHANNELS
from auv_drake.model.dynamics import STATE_SIZE

__all__ = ["TubeMpcSystem", "TubeMpcCounters", "TubeMpcFaults", "SIGNALS"]

# The TubeMpcSystem's held signals: one discrete-state group and one output port each (sizes).
SIGNALS = {
    "actuation": len(CHANNELS),
    "nominal_velocity": 5,
    "nominal_actuation": len(CHANNELS),
    "mode": 1,
    "tube_level": len(CHANNELS),
    "unsaturated_actuation": len(CHANNELS),
    "speed_cell": 1,
    "handed_back": 1,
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
        - handed_back

    At each ``t_k`` the discrete update reads the measured state, the LMPC command and the trigger's
    mode of step ``k`` and stores ``τ_k = sat(τ̄_0 + K (ν − ν̄))`` (Algorithm 2, line 8) with the
    nominal states; the outputs are that held state. ``mode`` is the mode actually applied (the
    tube defers engagement while its OCP is infeasible from the measurement); ``tube_level`` is
    the error level per channel relative to the *active* tube (≤ 1 is inside it): ``sqrt(z'Pz/γ)``
    after a rigid step (Ω), ``sqrt(z'Pz/γ) / s_1`` after a flexible step (``s_1`` the level the QP of
    the previous step tightened its stage 1 for, eq. 38), so containment metrics measure against the
    tube the QP relied on; ``speed_cell`` is the index of the speed cell whose heading and depth
    tubes the step used (0 without cells, ``docs/design.md`` §11.1); ``handed_back`` is 1 once the
    tube has been handed back to the start-up OCP (``docs/design.md`` §9, "Hand-back"). When the ``mode`` input is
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
                   "unsaturated_actuation": info.tau_unsaturated, "speed_cell": [info.speed_cell],
                   "handed_back": [float(info.handed_back)]}
        discrete_state.set_value(self._memory_index, controller.get_memory())
        for name, index in self._signal_index.items():
            discrete_state.set_value(index, signals[name])
        discrete_state.set_value(self._counter_index, counters)

    def faults(self, context: Context) -> dict[str, int]:
        """Steps held because of a non-finite input or a controller exception."""
        values = TubeMpcFaults(context.get_discrete_state(self._fault_index).get_value())
        return {name: int(getattr(values, name)) for name in TubeMpcFaults.get_fields()}

    def hand_back(self, context: Context) -> dict[str, object] | None:
        """When and in which channel the tube was handed back to the start-up OCP (``time_s``,
        ``channel``; :attr:`TubeController.hand_back
        <auv_drake.control.tube.tube_controller.TubeController.hand_back>`), from this system's
        context; ``None`` if it was not."""
        self._controller.set_memory(context.get_discrete_state(self._memory_index).get_value())
        event = self._controller.hand_back
        return None if event is None else {"time_s": event[0], "channel": event[1]}

    def counters(self, context: Context) -> dict[str, dict[str, int]]:
        """Counted QP failures, fallbacks, solves and rigid retries per channel (from this system's context)."""
        values = TubeMpcCounters(context.get_discrete_state(self._counter_index).get_value())
        return {name: {c: int(getattr(values, f"{name}_{c}")) for c in CHANNELS} for name in _COUNTERS}
