"""The guidance law as a Drake ``LeafSystem`` (paper eqs. 24–30 and the underactuated variant).

The system computes its output with direct feedthrough from the step-``k`` measurement and its
(pre-update) memory; the step's result, including the new memory, is one cached output that both
the public ``speed_command`` port and the periodic discrete update read, so the QP is solved once
per period and the chain guidance → trigger → tube MPC adds no sample delay.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from auv_drake.control.guidance.lmpc import LmpcGuidance
from auv_drake.control.guidance.path_guidance import UnderactuatedGuidance
from auv_drake.control.memory import MemoryLayout
from auv_drake.control.statistics import Statistics
from auv_drake.model.dynamics import STATE_SIZE
from auv_drake.model.vehicle import VehicleParameters, load_vehicle
from auv_drake.scenario import Scenario
from auv_drake.synthesis.path_needs import steady_turn

__all__ = ["GuidanceLimits", "LmpcGuidanceSystem", "UnderactuatedGuidanceSystem", "guidance_limits",
           "held_yaw_rate", "make_guidance_system"]


class _GuidanceStatistics:
    """The ``stats`` of a guidance system: ``"guidance.step"`` (the system) and the guidance's own
    update and solve (``"guidance.update"``, ``"guidance.solve"``); setting it sets the guidance's too."""

    _stats: Statistics
    _guidance: LmpcGuidance | UnderactuatedGuidance

    @property
    def stats(self) -> Statistics:
        """The statistics this system and its guidance record into."""
        return self._stats

    @stats.setter
    def stats(self, stats: Statistics) -> None:
        self._stats = stats
        self._guidance.stats = stats


class LmpcGuidanceSystem(_GuidanceStatistics, LeafSystem):
    """Kinematic LMPC guidance (paper eqs. 24–30).

    .. pydrake_system::

        name: LmpcGuidanceSystem
        input_ports:
        - state
        - reference_preview
        output_ports:
        - speed_command
        - step_result

    ``state`` is the measured plant state (10; the pose is used); ``reference_preview`` the
    :class:`~auv_drake.systems.sources.ReferencePath` ``preview`` port (η_r and u_sr at
    ``t + kT``, ``k = 0 … N``). ``speed_command`` is ``v_d`` (eq. 30).
    """

    def __init__(self, guidance: LmpcGuidance, initial_speed: np.ndarray) -> None:
        super().__init__()
        self._guidance = guidance
        n = guidance.horizon
        guidance.set_memory(np.zeros(guidance.memory_size))
        memory = guidance.get_memory()
        guidance.memory_layout.set(memory, "v_prev", initial_speed)
        # step_result: the command, the new memory and the two fault flags of the step
        self._result = MemoryLayout([("v_d", 5), ("memory", memory.size), ("flags", 2)])
        self._memory_index = self.DeclareDiscreteState(memory)
        self._fault_index = self.DeclareDiscreteState(np.zeros(2))
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._preview_port = self.DeclareVectorInputPort("reference_preview", 6 * (n + 1))
        self._result_port = self.DeclareVectorOutputPort(
            "step_result",
            self._result.size,
            self._calc_step,
            prerequisites_of_calc={
                self.all_input_ports_ticket(),
                self.discrete_state_ticket(self._memory_index),
                self.time_ticket(),
            },
        )
        self.DeclareVectorOutputPort(
            "speed_command",
            5,
            self._calc_command,
            prerequisites_of_calc={self.cache_entry_ticket(self._result_port.cache_entry().cache_index())},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(guidance.period, 0.0, self._update)
        self.stats = Statistics()  # "guidance.step": wall time of each period's step (diagnostics)
        self._last_step_time = 0.0

    @property
    def guidance(self) -> LmpcGuidance:
        return self._guidance

    def _calc_step(self, context: Context, output: BasicVector) -> None:
        """One LMPC step; a non-finite measurement or a solver exception holds the previous command
        (memory unchanged) and is flagged in the last two entries (counted by the update)."""
        start = self.stats.clock()
        guidance = self._guidance
        memory = context.get_discrete_state(self._memory_index).get_value()
        preview = self._preview_port.Eval(context).reshape(-1, 6)
        pose = self._state_port.Eval(context)[:5]
        flags = np.zeros(2)
        if not np.all(np.isfinite(pose)):
            flags[0] = 1.0
        else:
            guidance.set_memory(memory)
            try:
                v_d = guidance.step(context.get_time(), pose, preview[:, :5], preview[:, 5])
                memory = guidance.get_memory()
            except Exception:  # noqa: BLE001 - a failing solver must not stop the run
                flags[1] = 1.0
        if flags.any():
            v_d = guidance.memory_layout.get(memory, "v_prev")  # the previous command
        output.SetFromVector(self._result.pack(v_d=v_d, memory=memory, flags=flags))
        self._last_step_time = self.stats.clock() - start

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._result.view(self._result_port.Eval(context), "v_d"))

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        result = self._result_port.Eval(context)
        discrete_state.set_value(self._memory_index, self._result.view(result, "memory"))
        faults = context.get_discrete_state(self._fault_index).get_value() + self._result.view(result, "flags")
        discrete_state.set_value(self._fault_index, faults)
        self.stats.add("guidance.step", self._last_step_time)

    def faults(self, context: Context) -> dict[str, int]:
        """Steps with a non-finite pose measurement and with a solver exception (held command)."""
        values = context.get_discrete_state(self._fault_index).get_value()
        return {"non_finite_measurements": int(values[0]), "solver_exceptions": int(values[1])}


@dataclass
class _GuidanceStepResult:
    """What one period's guidance step produced: the command, the new memory, the fault flags."""

    command: np.ndarray = field(default_factory=lambda: np.zeros(5))
    memory: np.ndarray = field(default_factory=lambda: np.zeros(0))
    non_finite_measurement: bool = False
    solver_exception: bool = False
    path_acquired: bool = False


class UnderactuatedGuidanceSystem(_GuidanceStatistics, LeafSystem):
    """Path-following LMPC for an underactuated vehicle (:mod:`auv_drake.control.guidance.path_guidance`).

    .. pydrake_system::

        name: UnderactuatedGuidanceSystem
        input_ports:
        - state
        - reference_preview
        - current_estimate (optional)
        - speed_cell (optional)
        - tube_handed_back (optional)
        output_ports:
        - speed_command
        - path_acquired
        - step_result

    ``state`` is the measured plant state (10); ``reference_preview`` the
    :class:`~auv_drake.systems.sources.ReferencePath` ``preview`` on the guidance grid (η_r and u_sr
    at ``t + kh``); ``current_estimate`` the earth-frame current estimate (zero when unconnected);
    ``speed_cell`` the speed cell the tube controller ran in at the previous step (its held
    ``speed_cell`` output), which selects the cell's yaw-rate bound
    (:meth:`UnderactuatedGuidance.select_speed_cell`; unconnected: the smallest over the cells);
    ``tube_handed_back`` the tube controller's held flag that it has handed its tube back to the
    start-up OCP, which gives the guidance the nominal MPC's limits
    (:meth:`UnderactuatedGuidance.hand_back_limits`; unconnected: never).
    ``speed_command`` is ``v_d``, computed with direct feedthrough; ``path_acquired`` is 1 once the
    guidance has acquired the path (latched, :attr:`UnderactuatedGuidance.path_acquired`), read by
    the event trigger; ``step_result`` is the step as a Python object (the command, the new memory,
    fault flags), read by the periodic update. The guidance memory and the fault counters are two
    named discrete-state groups.
    """

    def __init__(self, guidance: UnderactuatedGuidance, initial_speed: np.ndarray) -> None:
        super().__init__()
        self._guidance = guidance
        self._memory_index = self.DeclareDiscreteState(guidance.initial_memory(initial_speed))
        self._fault_index = self.DeclareDiscreteState(np.zeros(2))  # non-finite, solver exception
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._preview_port = self.DeclareVectorInputPort("reference_preview", 6 * (guidance.horizon + 1))
        self._current_port = self.DeclareVectorInputPort("current_estimate", 3)
        self._cell_port = self.DeclareVectorInputPort("speed_cell", 1)
        self._hand_back_port = self.DeclareVectorInputPort("tube_handed_back", 1)
        self._result_port = self.DeclareAbstractOutputPort(
            "step_result",
            lambda: AbstractValue.Make(_GuidanceStepResult()),
            self._calc_step,
            prerequisites_of_calc={
                self.all_input_ports_ticket(),
                self.discrete_state_ticket(self._memory_index),
            },
        )
        self.DeclareVectorOutputPort(
            "speed_command",
            5,
            lambda context, output: output.SetFromVector(self._result_port.Eval(context).command),
            prerequisites_of_calc={self.cache_entry_ticket(self._result_port.cache_entry().cache_index())},
        )
        self.DeclareVectorOutputPort(
            "path_acquired",
            1,
            lambda context, output: output.SetAtIndex(0, float(self._result_port.Eval(context).path_acquired)),
            prerequisites_of_calc={self.cache_entry_ticket(self._result_port.cache_entry().cache_index())},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(guidance.period, 0.0, self._update)
        self.stats = Statistics()  # "guidance.step": wall time of each period's step (diagnostics)
        self._last_step_time = 0.0

    @property
    def guidance(self) -> UnderactuatedGuidance:
        return self._guidance

    def _calc_step(self, context: Context, output: AbstractValue) -> None:
        """One guidance step; a non-finite measurement or a solver exception holds the previous
        command (memory unchanged) and is flagged (counted by the update)."""
        start = self.stats.clock()
        guidance = self._guidance
        memory = context.get_discrete_state(self._memory_index).get_value().copy()
        state = self._state_port.Eval(context)
        preview = self._preview_port.Eval(context)
        current = self._current_port.Eval(context) if self._current_port.HasValue(context) else np.zeros(3)
        result = _GuidanceStepResult(memory=memory)
        if not (np.all(np.isfinite(state)) and np.all(np.isfinite(current))):
            result.non_finite_measurement = True
        else:
            guidance.set_memory(memory)
            if self._cell_port.HasValue(context):
                guidance.select_speed_cell(int(round(float(self._cell_port.Eval(context)[0]))))
            if self._hand_back_port.HasValue(context):
                guidance.hand_back_limits(float(self._hand_back_port.Eval(context)[0]) > 0.5)
            try:
                result.command = guidance.step(state, preview, current)
                result.memory = guidance.get_memory()
            except Exception:  # noqa: BLE001 - a failing solver must not stop the run
                result.solver_exception = True
        if result.non_finite_measurement or result.solver_exception:
            guidance.set_memory(memory)
            result.command = guidance.held_command()
        result.path_acquired = guidance.path_acquired
        output.set_value(result)
        self._last_step_time = self.stats.clock() - start

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        result = self._result_port.Eval(context)
        discrete_state.set_value(self._memory_index, result.memory)
        faults = context.get_discrete_state(self._fault_index).get_value().copy()
        faults += [float(result.non_finite_measurement), float(result.solver_exception)]
        discrete_state.set_value(self._fault_index, faults)
        self.stats.add("guidance.step", self._last_step_time)

    def faults(self, context: Context) -> dict[str, int]:
        """Steps with a non-finite measurement and with a solver exception (held command)."""
        values = context.get_discrete_state(self._fault_index).get_value()
        return {"non_finite_measurements": int(values[0]), "solver_exceptions": int(values[1])}


class GuidanceLimits(NamedTuple):
    """The underactuated guidance's limits for one channel controller (:func:`guidance_limits`)."""

    yaw_rate_max: float
    """Yaw-rate bound once the path is acquired (rad/s)."""
    surge_min: float | None
    """Surge floor (m/s), or ``None`` for the rudder's turn speed only."""
    approach_yaw_rate_max: float
    """Yaw-rate bound until the path is acquired (rad/s)."""
    surge_max: float | None = None
    """Surge cap through the water once the path is acquired (m/s), or ``None`` for the guidance's own."""
    held_yaw_rate: float | None = None
    """The yaw rate the channel controller holds in a steady turn (rad/s), or ``None`` for ``yaw_rate_max``."""
    cell_yaw_rate_max: tuple[float, ...] | None = None
    """Per speed cell of the tube controller, the acquired yaw-rate bound (rad/s), or ``None``."""
    cell_held_yaw_rate: tuple[float, ...] | None = None
    """Per speed cell, the held steady turn (rad/s), or ``None``."""


def make_guidance_system(
    scenario: Scenario, limits: GuidanceLimits | None = None
) -> LmpcGuidanceSystem | UnderactuatedGuidanceSystem:
    """The guidance of ``scenario.guidance.model``: ``underactuated`` (default) or ``paper`` (eqs. 24–30).

    The underactuated guidance gets its turn and speed limits from the vehicle (``docs/design.md``
    §6.2): the rudder limit of ``scenario.actuators`` and ``limits`` of the channel controller, by
    default :func:`guidance_limits` of the nominal MPC
    (:func:`~auv_drake.systems.controllers.make_path_tracking_controller` passes the tube
    controllers' own).
    """
    period = scenario.simulation.control_period_s
    initial_speed = scenario.initial.state()[5:]
    if scenario.guidance.model == "paper":
        return LmpcGuidanceSystem(LmpcGuidance(scenario.guidance, period, initial_speed=initial_speed), initial_speed)
    vehicle = load_vehicle(scenario.vehicle.data)
    limits = guidance_limits(scenario) if limits is None else limits
    guidance = UnderactuatedGuidance(
        scenario.guidance, vehicle, period, initial_speed=initial_speed,
        yaw_rate_max=limits.yaw_rate_max, rudder_max=float(scenario.actuators.magnitude()[1]),
        surge_min=limits.surge_min, approach_yaw_rate_max=limits.approach_yaw_rate_max,
        surge_max=limits.surge_max, held_yaw_rate=limits.held_yaw_rate,
        cell_yaw_rate_max=limits.cell_yaw_rate_max, cell_held_yaw_rate=limits.cell_held_yaw_rate,
    )
    return UnderactuatedGuidanceSystem(guidance, initial_speed)


def guidance_limits(scenario: Scenario, controller: str = "mpc",
                    synthesis: object | None = None) -> GuidanceLimits:
    """The underactuated guidance's yaw-rate bounds (rad/s) and surge floor (m/s, or ``None``) for
    ``controller`` (``docs/design.md`` §6.2).

    Yaw rate: ``turn_box_fraction`` of the heading state box's yaw-rate bound (the box the synthesis
    chose, ``docs/design.md`` §14)
    (the nominal MPC constrains the measured state: the fraction leaves room for its overshoot); for
    the tube controllers (``rtmpc``, ``atmpc``) at most the heading tube's nominal bound on ``r``
    (the nominal keeps it in tube mode: a faster turn is not followed), per speed cell (below).
    Surge floor and cap: for the tube controllers the ends of the surge nominal's window (the
    certified speed range less the surge tube). The floor keeps the guidance from asking for a speed
    the heading and depth certificates do not cover; the cap applies in catch-up once the path is
    acquired (a vehicle far behind its timetable at the guidance's own cap stays outside the window,
    and the tube, which engages only from a measured state inside its nominal box, never would). For
    ``mpc`` no floor beyond the turn speed of the rudder and the guidance's own cap.
    Approach (until the path is acquired, when the tube controllers have not engaged and run the
    start-up OCP): the nominal MPC's bound for every controller.
    Held turn: for the tube controllers the fastest steady turn of the nominal inside the heading
    tube's nominal box, its sway row included (:func:`held_yaw_rate`); the guidance's turn-speed cap
    uses it.
    Speed cells: with more than one, the yaw-rate bound and the held turn of each cell as well
    (``cell_yaw_rate_max``, ``cell_held_yaw_rate``): the guidance uses the active cell's once the
    path is acquired (its ``speed_cell`` input), the smallest for the surge floor.
    """
    box = (float(synthesis.channel("heading").tightening.state_upper[1]) if synthesis is not None
           else scenario.synthesis.state_box("heading")[1])  # the box the synthesis chose, else the largest
    bound = float(scenario.guidance.underactuated.turn_box_fraction * box)
    approach = bound
    floor = ceiling = None
    if controller in ("rtmpc", "atmpc") and synthesis is not None:
        cells = range(max(1, len(getattr(synthesis, "speed_cells", ()))))
        cell_bounds = tuple(min(bound, float(synthesis.cell_channel("heading", c).rigid_state_bounds()[1][1]))
                            for c in cells)
        window_low, window_high = synthesis.channel("surge").rigid_state_bounds()
        if np.size(window_low):
            floor, ceiling = float(window_low[0]), float(window_high[0])
        vehicle = load_vehicle(scenario.vehicle.data)
        cell_held = tuple(held_yaw_rate(vehicle, synthesis.cell_channel("heading", c), b)
                          for c, b in zip(cells, cell_bounds))
        per_cell = len(cell_bounds) > 1
        return GuidanceLimits(min(cell_bounds), floor, approach, ceiling, min(cell_held),
                              cell_bounds if per_cell else None, cell_held if per_cell else None)
    return GuidanceLimits(bound, floor, approach, ceiling)


def held_yaw_rate(vehicle: VehicleParameters, heading_tube: object, bound: float) -> float:
    """The fastest steady turn (rad/s, at most ``bound``) of the heading channel model whose sway stays
    inside the tube's nominal box, at the slowest speed of the tube's range (the largest sway per yaw
    rate): bisection on the steady turn of eqs. (19)–(23)
    (:func:`~auv_drake.synthesis.path_needs.steady_turn`). The nominal bound on ``r`` alone overstates
    the turn the tube controller holds: its nominal reaches the sway row first (docs/design.md §6.2)."""
    sway_max = float(heading_tube.rigid_state_bounds()[1][0])
    speed = float(heading_tube.speed_range[0])
    if abs(steady_turn(vehicle, speed, bound)[0]) <= sway_max:
        return float(bound)
    low, high = 0.0, float(bound)
    for _ in range(30):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if abs(steady_turn(vehicle, speed, mid)[0]) <= sway_max else (low, mid)
    return low
