"""The path guidance's command box and the vehicle's capability limits on it.

:class:`CommandLimits` holds the box on the commands ``a = (u, q, r)`` of
:class:`~auv_drake.control.guidance.path_guidance.UnderactuatedGuidance`: the entries (u, q, r) of
``GuidanceConfig.speed_min``/``speed_max``, or, with the capability limits, the yaw-rate bound and the
surge floor and caps below.

Capability (with ``yaw_rate_max`` and ``rudder_max``, as :func:`~auv_drake.systems.guidance.make_guidance_system`
builds it): the turn and speed limits come from the vehicle, not from the fixed ``speed_max`` entry
(0.08 rad/s). The yaw-rate command is bounded by ``yaw_rate_max``, the turn the channel controller
keeps (:func:`~auv_drake.systems.guidance.guidance_limits`: a share of the heading state box for the
nominal MPC, the heading tube's nominal bound for the tube controllers). The heading channel model's
steady turn is ``r = c_r u δ_r`` (:func:`steady_turn_rate_per_speed`; ``A ∝ u``, ``B ∝ u²``), so the
surge command is at least ``yaw_rate_max / (c_r f_δ δ̄)``, the speed at which ``f_δ =
turn_rudder_fraction`` of the rudder limit ``δ̄`` holds that turn (the rest of the rudder is left to
the channel controller for the disturbance and the uncertainty), or ``surge_min`` if higher; the
applied (ramped) command keeps ``|r| ≤ c_r f_δ δ̄ u`` at the speed it has reached, so a start from
rest turns as the speed builds up. Both limits are on the speed through the water, ``u − u_c``
(the rudder turns with it, the tube is certified on it): over ground the floor is shifted by the
current's surge component ``u_c``, as the cap is, so a head current does not hold the vehicle
faster than its timetable. Without the floor the QP, released pointing away from the path,
plans to turn on the spot (its kinematic prediction lets it) and the vehicle stands still, or slows
to turn tighter, out of the tube controllers' certified speed range. The surge cap stays
``surge_command_max`` through the water (below the surge state bound ``synthesis.surge_state_max``).

Turns: in catch-up once the path is acquired the surge command over ground is also capped at the
speed at which the yaw rate the channel controller holds in a steady turn, ``r̄_h ≤ r̄`` (the tube's
nominal keeps its sway inside its box as well as its yaw rate), keeps every turn of the preview.
Flown at ``U`` over ground in a current whose component along the path is ``c_t``, a path of
curvature ``κ`` (its heading change per distance between preview samples) turns the heading at
``U κ U / (U − c_t)``: the crab angle turns with the course, faster in a following current, slower
in a head current. A catch-up at the cap on a tight helix in a following current otherwise asks for
a turn the tube's nominal cannot make, and the vehicle spirals outwards off the path. The floor wins
where the two cross. On the timed reference the timetable sets the speed: a cap there slows the
vehicle ahead of the turns of a sine in a strong current, and the timetable runs away from it
(docs/decisions-control.md, "Turn-speed cap").

Floor: the turn speed of the yaw-rate bound is the floor on the approach, where the QP would
otherwise plan to turn on the spot. Once the path is acquired on the timed reference the timetable
sets the speed, and the floor is at most the slowest speed through the water that the timetable
needs over the preview (:meth:`CommandLimits.step_surge_floor`); the certified window's bottom still
holds for the tube controllers. The applied command keeps ``|r| ≤ c_r f_δ δ̄ u`` at any speed. With
the turn speed as the floor throughout, a path flown at 0.97 m/s in a 0.29 m/s following current
(0.68 m/s through the water) was held at the 0.74 m/s turn speed of the nominal MPC's yaw-rate
bound (0.8 × 0.18 rad/s). The vehicle ran 2 m ahead of its timetable in 36 s and drifted 0.26 m
off a 42 m helix (docs/decisions-control.md, "The floor on the timetable").

The yaw-rate bound and the surge floor of the approach hold until the path is acquired, those of
the acquired path from then on (:meth:`CommandLimits.set_turn_box`; the guidance's module docstring,
"Acquisition").

Speed cells: a tube controller with several speed cells has one heading nominal box per cell, the
faster cells' larger (the fins' authority grows with ``u²``). Given the bounds per cell
(``cell_yaw_rate_max``, ``cell_held_yaw_rate``), the acquired yaw-rate bound and the held turn are
those of the cell the tube controller ran in at the previous step (:meth:`CommandLimits.select_cell`;
the tube's ``speed_cell`` output), never below the smallest, from which the floor is computed. With
the smallest bound throughout, a sine flown in the fast cell of two had its yaw-rate command on the
slow cell's bound through every turn, 0.058 where the fast cell's nominal keeps 0.067 rad/s, and the
cross-track error reached 0.073 m (docs/decisions-control.md, "The turn of the active cell").
"""

from __future__ import annotations

import math

import numpy as np

from auv_drake.control.config import GuidanceConfig
from auv_drake.model.channels import channel_model
from auv_drake.model.dynamics import wrap_angle
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["COMMANDED", "CommandLimits", "steady_turn_rate_per_speed"]

COMMANDED = (0, 3, 4)  # indices of (u, q, r) in the body velocity ν = (u, v, w, q, r)


def steady_turn_rate_per_speed(vehicle: VehicleParameters) -> float:
    """``c_r``: the steady yaw rate of the heading channel model per unit surge speed and rudder.

    ``A (v, r) + B δ_r = 0`` (eqs. 19–23 at ``ū``) gives ``(v, r) = −A⁻¹ B δ_r``; ``A`` scales with ``ū``
    and ``B`` with ``ū²``, so ``r = c_r ū δ_r`` (REMUS 100: 0.74 rad/s per m/s per rad, i.e.
    0.19 rad/s at 1 m/s and 15° of rudder; linear lift terms only).
    """
    model = channel_model(vehicle, "heading", 1.0)
    return float(abs(np.linalg.solve(model.A, model.B[:, 0])[1]))



class CommandLimits:
    """The command box of the path guidance, over ground, and the limits it is written from
    (module docstring).

    Parameters
    ----------
    config
        The guidance section: the entries (u, q, r) of ``speed_min``, ``speed_max`` and
        ``increment_max``; ``config.underactuated`` the surge cap ``surge_command_max`` and the
        rudder share ``turn_rudder_fraction``.
    vehicle
        Coefficients of the controller model (for ``c_r``, :func:`steady_turn_rate_per_speed`).
    n_moves
        The moves of the QP (the box repeats the entries per move).
    yaw_rate_max, rudder_max, surge_min, approach_yaw_rate_max, surge_max
        The capability limits, as
        :class:`~auv_drake.control.guidance.path_guidance.UnderactuatedGuidance` takes them.
    """

    def __init__(self, config: GuidanceConfig, vehicle: VehicleParameters, n_moves: int,
                 yaw_rate_max: float | None = None, rudder_max: float | None = None,
                 surge_min: float | None = None, approach_yaw_rate_max: float | None = None,
                 surge_max: float | None = None, held_yaw_rate: float | None = None,
                 cell_yaw_rate_max: tuple[float, ...] | None = None,
                 cell_held_yaw_rate: tuple[float, ...] | None = None) -> None:
        law = config.underactuated
        idx = np.asarray(COMMANDED)
        self.a_min = np.asarray(config.speed_min, float)[idx]
        """The entries (u, q, r) of the box; ``a_min[0]`` is the surge floor through the water."""
        self.a_max = np.asarray(config.speed_max, float)[idx]
        self.surge_speed_min = float(self.a_min[0])  # over ground; a_min[0] becomes the floor through the water
        self.surge_command_max = float(law.surge_command_max)
        self.surge_speed_max = float(self.a_max[0])
        self.a_max[0] = min(self.a_max[0], self.surge_command_max)
        self.a_step = np.asarray(config.increment_max, float)[idx]
        """The per-step increment limit of the applied command (u, q, r)."""
        # capability: |r| ≤ r_max, and u ≥ r_max / (c_r f_δ δ̄), the speed at which the rudder holds that turn
        self.capability = yaw_rate_max is not None and rudder_max is not None
        self.turn_per_speed = 0.0  # (rad/s per m/s) the turn the reached speed holds, with the capability limits
        if self.capability:
            self.turn_box = float(yaw_rate_max)
            self.turn_per_speed = steady_turn_rate_per_speed(vehicle) * float(law.turn_rudder_fraction) * float(
                rudder_max)
            self.a_min[2], self.a_max[2] = -self.turn_box, self.turn_box
            floor = self.turn_box / self.turn_per_speed if surge_min is None else max(
                self.turn_box / self.turn_per_speed, float(surge_min))
            self.surge_floor = max(self.a_min[0], min(floor, self.a_max[0]))
            # on the acquired timed reference the turn speed yields to the timetable's own speed
            # through the water; the certified window's bottom does not (module docstring, "Floor")
            self.timetable_floor_min = (float(self.a_min[0]) if surge_min is None
                                        else max(float(self.a_min[0]), min(float(surge_min), self.a_max[0])))
            self.a_min[0] = self.surge_floor
            # the approach: the turn speed of its bound, no certified-range floor
            self.approach_turn_box = (self.turn_box if approach_yaw_rate_max is None
                                      else max(float(approach_yaw_rate_max), self.turn_box))
            self.approach_surge_floor = (self.surge_floor if approach_yaw_rate_max is None else max(
                self.surge_speed_min, min(self.approach_turn_box / self.turn_per_speed, self.a_max[0])))
            self.held_yaw_rate = self.turn_box if held_yaw_rate is None else min(float(held_yaw_rate), self.turn_box)
            """The yaw rate the channel controller holds in a steady turn (``≤ r̄``): the turn-speed cap's."""
            # per speed cell (module docstring, "Speed cells"): never below the bound the floor comes from
            self.cell_turn_boxes = (None if cell_yaw_rate_max is None
                                    else np.maximum(np.asarray(cell_yaw_rate_max, float), self.turn_box))
            self.cell_held_yaw_rates = (None if cell_yaw_rate_max is None else np.minimum(
                np.asarray(cell_held_yaw_rate if cell_held_yaw_rate is not None else cell_yaw_rate_max, float),
                self.cell_turn_boxes))
            self.acquired_turn_box = self.turn_box
            """The yaw-rate bound once acquired: :attr:`turn_box`, or the active speed cell's (:meth:`select_cell`)."""
        self.timetable_need_min = math.inf
        """The slowest speed through the water the step's timetable needs (:meth:`observe_timetable`)."""
        self.acquired_surge_cap = (self.surge_command_max if surge_max is None
                                   else min(float(surge_max), self.surge_command_max))
        self.lo = np.tile(self.a_min, n_moves)
        """The box on the moves ``z`` (n_z): written in place each step (the QP's first rows)."""
        self.hi = np.tile(self.a_max, n_moves)
        self.scale = np.maximum(np.maximum(np.abs(self.lo), np.abs(self.hi)), 1e-3)
        """The box rows' sizes (of the acquired path's box; the solver chain's tolerances)."""
        self._box_acquired = False
        self._cell = -1
        """The speed cell last selected (:meth:`select_cell`); −1 before the first."""
        self._handed_back = False
        self._tube_limits: tuple | None = None
        """The tube controller's acquired limits while the nominal MPC's hold (:meth:`hand_back`)."""
        self.set_turn_box(acquired=False)

    def select_cell(self, cell: int) -> None:
        """The yaw-rate bound and the held turn of speed cell ``cell`` of the tube controller (module
        docstring, "Speed cells"); nothing without per-cell bounds. Written into the box at once when
        the path is acquired."""
        if not self.capability or self.cell_turn_boxes is None:
            return
        index = min(max(int(cell), 0), self.cell_turn_boxes.size - 1)
        if index == self._cell:  # called every step: the box changes only when the cell does
            return
        self._cell = index
        self.acquired_turn_box = float(self.cell_turn_boxes[index])
        self.held_yaw_rate = float(self.cell_held_yaw_rates[index])
        if self._box_acquired:
            self.set_turn_box(acquired=True)

    def hand_back(self, handed_back: bool) -> None:
        """The limits of the channel controller the tube controller has become: once it has handed its
        tube back to the start-up OCP (``docs/design.md`` §9, "Hand-back"), the nominal MPC's for the
        acquired path too — the approach's yaw-rate bound and turn-speed floor, neither the certified
        window's floor nor the catch-up cap, no held-turn cap and no per-cell bounds; ``False``
        restores the tube controller's. Called every step with the tube controller's held flag.

        Kept with the tube's limits, a tube controller handed back on a plant that turns 6–8 times wider than its
        design model was still bounded by the tube nominal's yaw rate, and lost a 25 m lawn-mower turn
        (5.2 m off) that the start-up OCP holds within 0.9 m with the nominal MPC's bound
        (``docs/results.md`` §13.2)."""
        handed_back = bool(handed_back)
        if not self.capability or handed_back == self._handed_back:
            return
        self._handed_back = handed_back
        if handed_back:
            self._tube_limits = (self.acquired_turn_box, self.held_yaw_rate, self.surge_floor,
                                 self.timetable_floor_min, self.acquired_surge_cap, self.cell_turn_boxes,
                                 self.cell_held_yaw_rates)
            self.acquired_turn_box = self.held_yaw_rate = self.approach_turn_box
            self.surge_floor, self.timetable_floor_min = self.approach_surge_floor, self.surge_speed_min
            self.acquired_surge_cap = self.surge_command_max
            self.cell_turn_boxes = self.cell_held_yaw_rates = None
        else:
            (self.acquired_turn_box, self.held_yaw_rate, self.surge_floor, self.timetable_floor_min,
             self.acquired_surge_cap, self.cell_turn_boxes, self.cell_held_yaw_rates) = self._tube_limits
        self.set_turn_box(acquired=self._box_acquired)

    def set_turn_box(self, acquired: bool) -> None:
        """The yaw-rate entries of the command box and the surge floor: the approach's until the path is
        acquired (the guidance's module docstring, "Acquisition"), then the active speed cell's
        (:meth:`select_cell`)."""
        if not self.capability:
            return
        self._box_acquired = bool(acquired)
        bound = self.acquired_turn_box if acquired else self.approach_turn_box
        floor = self.surge_floor if acquired else self.approach_surge_floor
        self.a_min[2], self.a_max[2] = -bound, bound
        self.lo[2::3], self.hi[2::3] = -bound, bound
        self.a_min[0] = floor  # through the water: each step writes the box's surge entries from it

    def observe_timetable(self, preview: np.ndarray, current: np.ndarray) -> bool:
        """Once per step, on the timed preview: the speeds through the water the timetable needs,
        ``‖u_sr,k t_k − V_c‖`` (``t_k`` the path's tangent), kept for :meth:`step_surge_floor`; returns
        whether their largest exceeds the surge cap ``surge_command_max`` (the timetable is out of
        reach: :mod:`~auv_drake.control.guidance.catch_up`, "Out of reach")."""
        theta, psi = preview[:, 3], preview[:, 4]
        ct = np.cos(theta)
        ground = preview[:, 5:6] * np.stack([ct * np.cos(psi), ct * np.sin(psi), -np.sin(theta)], axis=1)
        need = np.linalg.norm(ground - np.asarray(current, float)[:3], axis=1)
        self.timetable_need_min = float(np.min(need))
        return bool(np.max(need) > self.surge_command_max + 1e-9)

    def step_surge_floor(self, acquired: bool, catching_up: bool) -> float:
        """The step's surge floor through the water: :attr:`a_min` ``[0]``, or on the acquired timed
        reference at most the slowest speed through the water the timetable needs over the step's
        preview (:meth:`observe_timetable`), and never below the certified window's bottom (module
        docstring, "Floor")."""
        floor = float(self.a_min[0])
        if not (self.capability and acquired) or catching_up:
            return floor
        return max(self.timetable_floor_min, min(floor, self.timetable_need_min))

    def limit_surge_through_the_water(self, surge_current: float, acquired: bool, catching_up: bool,
                                      ground_speed_cap: float = math.inf, floor: float | None = None) -> None:
        """Bound the surge command over ground so that the command through the water, ``u_d − u_c``
        (``u_c`` the body-frame surge component of the current estimate), stays between the floor
        (the turn speed of the rudder, the tube's certified window) and the cap
        (:meth:`surge_cap`): the channel controllers receive ``u_d − u_c``, the rudder turns with
        the speed through the water, and a head current would otherwise raise the speed through the
        water above the cap that keeps start-up inside the surge state box, or a floor over ground
        hold the vehicle faster than the path needs. ``ground_speed_cap``: :meth:`turn_speed_cap`;
        ``floor``: the step's floor through the water (:meth:`step_surge_floor`), :attr:`a_min` ``[0]``
        when ``None``."""
        low, high = self._surge_bounds(surge_current, acquired, catching_up, ground_speed_cap, floor)
        self.lo[0::3] = low  # the Drake box gets them when a Drake solver runs
        self.hi[0::3] = max(high, low)

    def _surge_bounds(self, surge_current: float, acquired: bool, catching_up: bool,
                      ground_speed_cap: float, floor: float | None = None) -> tuple[float, float]:
        """The surge floor and cap over ground (the cap before it is raised to the floor)."""
        low = max(self.surge_speed_min, (float(self.a_min[0]) if floor is None else floor) + surge_current)
        high = min(self.surge_speed_max, self.surge_cap(acquired, catching_up) + surge_current, ground_speed_cap)
        return low, high

    def surge_cap(self, acquired: bool, catching_up: bool) -> float:
        """The cap of the surge command through the water: ``surge_command_max``, or in catch-up once
        acquired the certified window's top, so that the tube can engage."""
        return self.acquired_surge_cap if acquired and catching_up else self.surge_command_max

    def catch_up_speed(self, state: np.ndarray, preview: np.ndarray, current: np.ndarray, acquired: bool) -> float:
        """The surge over ground a catch-up flies (the box's top in catch-up: the cap through the
        water shifted by the current's surge component, and :meth:`turn_speed_cap`), at which the
        catch-up reference moves along the path (:mod:`~auv_drake.control.guidance.catch_up`)."""
        theta, psi = float(state[3]), float(state[4])
        surge_current = (math.cos(theta) * (math.cos(psi) * float(current[0]) + math.sin(psi) * float(current[1]))
                         - math.sin(theta) * float(current[2]))
        low, high = self._surge_bounds(surge_current, acquired, True,
                                       self.turn_speed_cap(preview, current, acquired, True))
        return max(high, low)

    def turn_speed_cap(self, preview: np.ndarray, current: np.ndarray, acquired: bool, catching_up: bool) -> float:
        """The speed over ground at which the held yaw rate ``r̄_h ≤ r̄`` keeps every turn of
        ``preview``, in catch-up once the path is acquired (module docstring, "Turns"); ``inf``
        otherwise, or without the capability limits.

        Between consecutive samples the path turns by ``κ = |Δψ_r| / |Δp_r|`` per distance. Flown at
        ``U`` over ground in a current with the component ``c_t`` along the path, the heading turns
        at ``U κ U / (U − c_t)`` (the crab angle turns with the course); ``≤ r̄_h`` for
        ``U ≤ (r̄_h + √(r̄_h² − 4 κ r̄_h c_t)) / (2κ)``, the vertex ``r̄_h / (2κ)`` where no speed holds
        the turn.
        """
        if not (self.capability and acquired and catching_up):
            return math.inf
        step = np.linalg.norm(np.diff(preview[:, :3], axis=0), axis=1)
        curvature = np.abs(wrap_angle(np.diff(preview[:, 4]))) / np.maximum(step, 1e-6)
        turning = curvature > 1e-9
        if not np.any(turning):
            return math.inf
        heading = preview[:-1, 4][turning]
        along = float(current[0]) * np.cos(heading) + float(current[1]) * np.sin(heading)  # c_t
        kappa, rate = curvature[turning], self.held_yaw_rate
        root = np.sqrt(np.maximum(rate * rate - 4.0 * kappa * rate * along, 0.0))
        return float(np.min((rate + root) / (2.0 * kappa)))
