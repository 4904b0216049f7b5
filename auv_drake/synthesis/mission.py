"""The design follows from the mission: every knob of the offline design, derived from the scenario.

A *mission* is a path with its timetable, the current, the vehicle, the disturbance and the release.
A user writes only that; :func:`resolve_design` fills every design choice the scenario leaves unset
(``None`` in the config dataclasses) from it (``docs/design.md`` §14):

- **speed schedule** (``synthesis.speed_schedule_m_s``): the speeds *through the water* the path
  needs in the mission's current, ``|ṗ_r(t) − V_c|`` over the run, widened by
  ``speed_margin_below_m_s`` (the surge tube plus the steady offset of a vehicle with less drag than
  modelled) and ``speed_margin_above_m_s`` (the surge tube plus a little catch-up room), clipped to
  the surge state box;
- **surge need** (``synthesis.surge_need_speed``): the same through-water speeds;
- **covered current-estimate error** (``synthesis.current_estimate_error_m_s``): with the DVL water
  track, ``water_track_error_sigmas`` standard deviations of the filter's steady-state error of a
  random-walk current measured through white noise (:func:`water_track_estimate_error`); without
  it, the hydrodynamics-only filter's measured cross-body error (``docs/design.md`` §7);
- **water track** (``estimator.water_track``): on wherever the mission has a current;
- **trigger threshold** (``controllers.trigger_surge_step``): a surge command that changes faster
  than the path's own smooth speed profile and faster than ``trigger_acceleration_share`` of the
  thrust the surge channel has left at the top of the schedule is a speed change
  (:func:`derived_trigger_threshold`).

The number and layout of speed cells (``synthesis.speed_cells``) and the heading box need the
synthesis itself and are chosen there (:func:`auv_drake.synthesis.synthesize.synthesize`).

Any of these set in the scenario is kept as an override. :func:`resolve_design` is idempotent, so
a resolved scenario can be resolved again (the CLI, the synthesis and the simulation all call it),
and :func:`design_choices` says, for a resolved scenario, which values are derived and which are
overrides. :func:`mission_feasibility` states, before any run, where the timetable needs more than
the vehicle's limits allow in the mission's current.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario, make_path_shape

__all__ = [
    "DesignChoice",
    "FeasibilityIssue",
    "resolve_design",
    "design_choices",
    "through_water_speeds",
    "flyable_speeds",
    "derived_schedule",
    "water_track_estimate_error",
    "derived_trigger_threshold",
    "mission_feasibility",
]

_SAMPLES_PER_SECOND = 4.0


@dataclass(frozen=True)
class DesignChoice:
    """One design knob: its value, whether it was derived from the mission, and why."""

    field: str
    value: object
    derived: bool
    reason: str

    def to_dict(self) -> dict[str, object]:
        value = list(self.value) if isinstance(self.value, tuple) else self.value
        return {"field": self.field, "value": value, "derived": self.derived, "reason": self.reason}


@dataclass(frozen=True)
class FeasibilityIssue:
    """A stretch of the timetable that needs more than the vehicle's limits allow.

    ``quantity`` is ``through-water speed``, ``turn rate`` or ``climb angle``; ``needed`` and
    ``limit`` in its unit; the stretch ``[start_s, end_s]`` of the reference time.
    """

    quantity: str
    unit: str
    needed: float
    limit: float
    start_s: float
    end_s: float

    def message(self) -> str:
        return (f"timetable infeasible for {self.end_s - self.start_s:.1f} s (t = {self.start_s:.1f}-"
                f"{self.end_s:.1f} s): it needs a {self.quantity} of up to {self.needed:.3g} {self.unit}, "
                f"beyond the vehicle's {self.limit:.3g} {self.unit} in this current; the vehicle stays on "
                "the path and falls behind the timetable there")

    def to_dict(self) -> dict[str, object]:
        return {**dataclasses.asdict(self), "message": self.message()}


def _sample_times(scenario: Scenario) -> np.ndarray:
    duration = float(scenario.simulation.duration_s)
    return np.linspace(0.0, duration, max(int(duration * _SAMPLES_PER_SECOND), 2) + 1)


def through_water_speeds(scenario: Scenario) -> np.ndarray:
    """``|ṗ_r(t) − V_c|`` on a grid over the run (m/s): the speeds through the water the path needs.

    The current is the scenario's earth-frame ``disturbance.current_velocity_m_s``; the vehicle keeps
    its surge speed through the water (it crabs, so sway through the water stays small).
    """
    shape = make_path_shape(scenario.reference)
    times = _sample_times(scenario)
    velocity = np.asarray(shape.velocity(times), dtype=float).reshape(3, -1)
    if velocity.shape[1] == 1:
        velocity = np.repeat(velocity, times.size, axis=1)
    current = np.asarray(scenario.disturbance.current_velocity_m_s, dtype=float).reshape(3, 1)
    return np.linalg.norm(velocity - current, axis=0)


def water_track_estimate_error(noise_std_m_s: float, random_walk_m_s: float, period_s: float,
                               sigmas: float) -> float:
    """``sigmas`` standard deviations of the steady-state error of a Kalman filter that measures a
    random-walk current through white noise, one sample per period (m/s).

    Per step the current takes a random-walk step of variance ``Q = q² T`` (``q`` in m/s/√s) and is
    measured with variance ``R = σ²``. The steady-state posterior variance solves
    ``P = (P + Q) R / (P + Q + R)``: ``P = (−Q + √(Q² + 4 Q R)) / 2`` (≈ √(Q R) for ``Q ≪ R``). With
    the defaults (σ = 2 mm/s, q = 1e-4 m/s/√s, T = 0.05 s) the standard deviation is 0.21 mm/s and
    five of them 1.06 mm/s; the largest error measured after the first second over five noise seeds
    was 0.79 mm/s (``docs/design.md`` §7).
    """
    q = float(random_walk_m_s) ** 2 * float(period_s)
    r = float(noise_std_m_s) ** 2
    if q <= 0.0 or r <= 0.0:
        return 0.0
    variance = 0.5 * (-q + math.sqrt(q * q + 4.0 * q * r))
    return float(sigmas) * math.sqrt(variance)


def derived_trigger_threshold(scenario: Scenario, speed_top: float) -> float:
    """The event trigger's ``Δū_s`` (m/s per step) for this mission.

    The larger of (a) twice the largest per-step change of the path's own smooth speed profile
    (speed steps excluded: changes above ``trigger_acceleration_share`` of the thrust reserve are
    steps), so that following the timetable never fires it; and (b) ``trigger_acceleration_share``
    of the surge acceleration the thrust has left at ``speed_top``,
    ``(F_max − |X_uu| u²)/(m − X_u̇)`` per period. The guidance ramps a speed step at a good part
    of that acceleration (``docs/design.md`` §9), so the trigger fires on the speed changes of any
    mission and not on the few-mm/s ripple of its feedback.
    """
    vehicle = load_vehicle(scenario.vehicle.data)
    period = float(scenario.simulation.control_period_s)
    share = float(scenario.controllers.trigger_acceleration_share)
    force = float(scenario.actuators.surge_force_n)
    reserve = max(force - abs(vehicle.X_uu) * speed_top ** 2, 0.1 * force)
    acceleration = reserve / (vehicle.mass - vehicle.X_udot)
    capability = share * acceleration * period
    shape = make_path_shape(scenario.reference)
    times = np.arange(0.0, float(scenario.simulation.duration_s) + 0.5 * period, period)
    speed = np.linalg.norm(np.asarray(shape.velocity(times), dtype=float).reshape(3, -1), axis=0)
    steps = np.abs(np.diff(speed)) if speed.size > 1 else np.zeros(1)
    smooth = steps[steps <= capability]
    path_part = 2.0 * float(smooth.max()) if smooth.size else 0.0
    return float(max(capability, path_part))


def flyable_speeds(scenario: Scenario, speeds: np.ndarray) -> np.ndarray:
    """The through-water speeds the vehicle can give the path: those above the guidance's surge cap
    (``guidance.underactuated.surge_command_max``) are capped there — where the timetable needs more,
    the vehicle stays on the path and falls behind (:func:`mission_feasibility` says where)."""
    return np.minimum(speeds, float(scenario.guidance.underactuated.surge_command_max))


def _scheduled_from_speeds(scenario: Scenario, speeds: np.ndarray) -> tuple[float, float]:
    """The schedule ``[w_lo − below, w_hi + above]`` of the flyable speeds, clipped to the surge box; a
    schedule clipped at the top is extended below so that it keeps ``below + above`` of width (room
    for the surge tube on both sides of the path's speeds)."""
    cfg = scenario.synthesis
    flyable = flyable_speeds(scenario, speeds)
    width = cfg.speed_margin_below_m_s + cfg.speed_margin_above_m_s
    high = min(float(flyable.max()) + cfg.speed_margin_above_m_s, cfg.surge_state_max)
    low = min(float(flyable.min()) - cfg.speed_margin_below_m_s, high - width)
    low = max(low, cfg.surge_state_min + 0.05)
    return float(low), float(max(high, low + 0.02))


def derived_schedule(scenario: Scenario) -> tuple[float, float]:
    """The speed schedule the mission gives (``synthesis.speed_schedule_m_s`` when unset)."""
    return _scheduled_from_speeds(scenario, through_water_speeds(scenario))


def _derived_values(scenario: Scenario) -> dict[str, dict[str, tuple[object, str]]]:
    """What the mission gives for every derivable knob: ``{section: {field: (value, reason)}}``."""
    speeds = through_water_speeds(scenario)
    current = float(np.linalg.norm(scenario.disturbance.current_velocity_m_s))
    has_current = current > 0.0 or scenario.estimator.current_speed_max_m_s > 0.0
    lo_w, hi_w = float(speeds.min()), float(speeds.max())
    flyable = flyable_speeds(scenario, speeds)
    schedule = _scheduled_from_speeds(scenario, speeds)
    cfg = scenario.synthesis
    water_track = (scenario.estimator.water_track if scenario.estimator.water_track is not None
                   else has_current and scenario.estimator.enabled)
    est = scenario.estimator
    if water_track:
        error = water_track_estimate_error(est.water_track_noise_std_m_s,
                                           max(est.water_track_current_random_walk_m_s),
                                           scenario.simulation.control_period_s, cfg.water_track_error_sigmas)
        error_reason = (f"{cfg.water_track_error_sigmas:g} standard deviations of the water-track filter's "
                        f"steady-state error ({est.water_track_noise_std_m_s * 1e3:g} mm/s sensor noise)")
    else:
        error = cfg.estimate_error_without_water_track_m_s
        error_reason = "the hydrodynamics-only filter's measured cross-body error (docs/design.md section 7)"
    top = schedule[1] if cfg.speed_schedule_m_s == () else float(cfg.speed_schedule_m_s[1])
    threshold = derived_trigger_threshold(scenario, top)
    return {
        "synthesis": {
            "speed_schedule_m_s": (schedule, f"through-water speeds of the path {lo_w:.3f}-{hi_w:.3f} m/s in "
                                             f"the {current:.3g} m/s current, -{cfg.speed_margin_below_m_s:g}/"
                                             f"+{cfg.speed_margin_above_m_s:g} m/s"),
            "surge_need_speed": ((float(flyable.min()), float(flyable.max())),
                                 "the path's through-water speeds, up to the guidance's surge cap"),
            "current_estimate_error_m_s": (float(error), error_reason),
        },
        "estimator": {
            "water_track": (bool(water_track), "on: the mission has a current" if has_current
                            else "off: the mission has no current"),
        },
        "controllers": {
            "trigger_surge_step": (threshold, f"{scenario.controllers.trigger_acceleration_share:g} of the "
                                              f"surge acceleration the thrust leaves at {top:.3g} m/s, per "
                                              "period, or twice the path's own smooth speed change"),
        },
    }


def _legacy_schedule(scenario: Scenario) -> bool:
    cfg = scenario.synthesis
    return cfg.speed_schedule_m_s == () and (cfg.speed_min is not None or cfg.speed_max is not None)


def resolve_design(scenario: Scenario) -> Scenario:
    """Fill every design knob the scenario leaves unset (``None``/empty) from the mission.

    Idempotent. A scenario that sets ``synthesis.speed_min``/``speed_max`` (a still-water range the
    design widens by the design current, the older form) keeps it: the schedule is not derived.

    Returns
    -------
    Scenario
        The same mission with every derivable knob set.
    """
    derived = _derived_values(scenario)
    changes: dict[str, dict[str, object]] = {}
    for section, values in derived.items():
        config = getattr(scenario, section)
        for name, (value, _) in values.items():
            current = getattr(config, name)
            if name == "speed_schedule_m_s" and (current != () or _legacy_schedule(scenario)):
                continue
            if name == "speed_schedule_m_s" or current is None:
                changes.setdefault(section, {})[name] = value
    if not changes:
        return scenario
    sections = {name: dataclasses.replace(getattr(scenario, name), **values) for name, values in changes.items()}
    return scenario.replace(**sections)


def design_choices(scenario: Scenario) -> list[DesignChoice]:
    """For a resolved scenario, each derivable knob with its value and whether it is derived.

    A value equal to what the mission gives is reported as derived (an override that repeats the
    derived value changes nothing).
    """
    resolved = resolve_design(scenario)
    stripped = _strip(resolved)
    derived = _derived_values(stripped)
    out: list[DesignChoice] = []
    for section, values in derived.items():
        config = getattr(resolved, section)
        for name, (value, reason) in values.items():
            actual = getattr(config, name)
            if name == "speed_schedule_m_s" and _legacy_schedule(resolved):
                actual = tuple(_scheduled_legacy(resolved))
                out.append(DesignChoice(f"{section}.speed_min/speed_max", actual, False,
                                        "override: a still-water range widened by the design current"))
                continue
            same = _close(actual, value)
            out.append(DesignChoice(f"{section}.{name}", actual, same, reason if same else "override"))
    return out


def _scheduled_legacy(scenario: Scenario) -> tuple[float, float]:
    from auv_drake.scenario import scheduled_speed_range

    return scheduled_speed_range(scenario)


def _strip(scenario: Scenario) -> Scenario:
    """The scenario with every derivable knob unset (what the mission alone gives)."""
    return scenario.replace(
        synthesis=dataclasses.replace(scenario.synthesis, speed_schedule_m_s=(), surge_need_speed=None,
                                      current_estimate_error_m_s=None, speed_min=None, speed_max=None),
        estimator=dataclasses.replace(scenario.estimator, water_track=None),
        controllers=dataclasses.replace(scenario.controllers, trigger_surge_step=None),
    )


def _close(a: object, b: object) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a == b
    try:
        return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=1e-9, atol=1e-12))
    except (TypeError, ValueError):
        return a == b


def _stretches(times: np.ndarray, mask: np.ndarray) -> list[tuple[int, int]]:
    out, start = [], None
    for i, bad in enumerate(mask):
        if bad and start is None:
            start = i
        if not bad and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(mask) - 1))
    return out


def mission_feasibility(scenario: Scenario, turn_rate_max: float | None = None) -> list[FeasibilityIssue]:
    """Where the timetable needs more than the vehicle's limits allow in the mission's current.

    Checked on a grid over the run against: the guidance's surge cap through the water
    (``guidance.underactuated.surge_command_max``); the yaw rate the heading box allows
    (``turn_rate_max``, default the heading state box's yaw rate); the pitch range the mismatch
    model covers (``synthesis.pitch_max_deg``) for the climb angle. Each stretch where a need
    exceeds its limit is one :class:`FeasibilityIssue`.
    """
    resolved = resolve_design(scenario)
    shape = make_path_shape(resolved.reference)
    times = _sample_times(resolved)
    velocity = np.asarray(shape.velocity(times), dtype=float).reshape(3, -1)
    acceleration = np.asarray(shape.acceleration(times), dtype=float).reshape(3, -1)
    if velocity.shape[1] == 1:
        velocity = np.repeat(velocity, times.size, axis=1)
    if acceleration.shape[1] == 1:
        acceleration = np.repeat(acceleration, times.size, axis=1)
    current = np.asarray(resolved.disturbance.current_velocity_m_s, dtype=float).reshape(3, 1)
    water = velocity - current
    speed = np.linalg.norm(water, axis=0)
    horizontal = np.maximum(np.hypot(water[0], water[1]), 1e-9)
    # the heading through the water turns at (w_x a_y − w_y a_x)/|w_h|² (the current is steady)
    turn = np.abs(water[0] * acceleration[1] - water[1] * acceleration[0]) / horizontal ** 2
    climb = np.degrees(np.abs(np.arctan2(velocity[2], np.hypot(velocity[0], velocity[1]))))
    cap = float(resolved.guidance.underactuated.surge_command_max)
    r_max = resolved.synthesis.state_box("heading")[1] if turn_rate_max is None else float(turn_rate_max)
    pitch = float(resolved.synthesis.pitch_max_deg)
    checks = (("through-water speed", "m/s", speed, cap), ("turn rate", "rad/s", turn, r_max),
              ("climb angle", "deg", climb, pitch))
    issues = []
    for quantity, unit, need, limit in checks:
        for i, j in _stretches(times, need > limit * (1.0 + 1e-9)):
            issues.append(FeasibilityIssue(quantity, unit, float(need[i:j + 1].max()), float(limit),
                                           float(times[i]), float(times[j])))
    return issues
