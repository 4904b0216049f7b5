"""Missions drawn at random: ``auv-drake campaign --missions N`` (``docs/campaign.md``, *Missions*).

:func:`draw_mission` turns ``(seed, index)`` into one plain scenario mapping — the structure of a
scenario YAML (``docs/design.md`` §3) — written as a new user would write a mission: a path, a
current, a disturbance, the true plant's ``δ_CD`` and a release pose, and nothing else. It sets no
``synthesis``, ``estimator``, ``controllers`` or ``guidance`` section: the design is whatever the
defaults derive from the mission.

The draw is pure and reproducible: mission ``index`` of seed ``seed`` uses the random stream
``SeedSequence(seed, spawn_key=(index,))`` only, so it does not depend on the number of missions,
on the worker or on resumption. Values are rounded to a readable precision *before* they are used
(what the YAML says is what runs); release offsets are truncated towards zero so that rounding never
pushes them past their bounds.

What is drawn (:class:`MissionRanges` holds the ranges)
-------------------------------------------------------
- The family, uniformly among the four of :data:`FAMILIES`:

  - ``line``: :class:`~auv_drake.model.reference.StraightLinePath` from the origin at a heading
    ``U[0°, 360°)`` and a flight-path angle ``U[±3°]`` (positive climbs: ``direction`` has a
    negative NED ``z``), path speed ``U[0.8, 1.2]`` m/s;
  - ``helix``: :class:`~auv_drake.model.reference.HelixPath` of radius ``U[15, 50]`` m, vertical
    rate ``U[±0.04]`` m/s (``descent_rate_m_s``, positive descends), either turn sense (the sign of
    ``angular_rate_rad_s``), path speed ``U[0.8, 1.2]`` m/s (``|ṗ| = √((Rω)² + c²)``), starting at
    the origin at a heading ``U[0°, 360°)`` (the centre and ``initial_angle_rad`` follow);
  - ``lawnmower``: :class:`~auv_drake.model.reference.LawnmowerPath` from the origin, legs
    ``U[40, 80]`` m, turn radius ``U[20, 35]`` m, two speeds ``U[0.8, 1.2]`` m/s each (the shape
    steps between them every ``speed_switch_period_s``, its default), level;
  - ``paper-sine``: the paper's sine path, eq. (41), with its parameters (``paper_sine`` defaults;
    path speed 1.0–1.118 m/s).

- A current ``U[0, 0.3]`` m/s from a bearing ``U[0°, 360°)`` (the direction it comes *from*,
  clockwise from north = +x towards east = +y; it flows towards the opposite bearing), horizontal.
- The generalised-force disturbance ``τ_d,i = a_i sin(ω_i t + φ_i)`` per row ``i ∈ (X, Y, Z, M, N)``:
  ``a_i ~ U[0, A_i]`` with ``A_i`` the paper's amplitude (the default of
  :class:`~auv_drake.scenario_sections.DisturbanceConfig`), ``ω_i ~ U[0.3, 1.5]`` rad/s, ``φ_i ~ U[0, 2π)``,
  all independent; no bias, ``scale`` 1.
- ``δ_CD ~ U[−0.3, 0.3]`` (``vehicle.delta_cd``: the true plant's, and the uncertainty the default
  synthesis covers, ``|δ_CD|``).
- The release: a depth offset ``U[±1]`` m and a horizontal offset in a uniform direction with a
  length ``U[0, √(5² − dz²)]``, so at most 5 m from the path's start ``p(0)``; a yaw ``U[±90°]``
  off the path's heading ``ψ_r(0)``; pitch 0 and the starting velocity ``(0.1, 0, 0, 0, 0)`` of
  :class:`~auv_drake.scenario_sections.InitialState`.

:func:`mission_summary` reads the figures above back from a mission mapping (what the mission
table lists about each mission).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = [
    "FAMILIES",
    "MissionRanges",
    "draw_mission",
    "mission_summary",
    "mission_file_name",
]

#: The mission families, drawn uniformly; each maps to a shape of ``PATH_SHAPES``.
FAMILIES: dict[str, str] = {
    "line": "straight_line",
    "helix": "helix",
    "lawnmower": "lawnmower",
    "paper-sine": "paper_sine",
}


@dataclass(frozen=True)
class MissionRanges:
    """The ranges :func:`draw_mission` draws from (the module docstring; units in the names).

    Pairs are ``(low, high)``; single numbers are the largest magnitude (``U[0, x]`` or ``U[±x]``).
    """

    speed_m_s: tuple[float, float] = (0.8, 1.2)
    flight_path_angle_deg: float = 3.0
    helix_radius_m: tuple[float, float] = (15.0, 50.0)
    helix_vertical_rate_m_s: float = 0.04
    lawnmower_leg_m: tuple[float, float] = (40.0, 80.0)
    lawnmower_turn_radius_m: tuple[float, float] = (20.0, 35.0)
    current_speed_m_s: float = 0.3
    disturbance_frequency_rad_s: tuple[float, float] = (0.3, 1.5)
    delta_cd: float = 0.3
    release_distance_m: float = 5.0
    release_depth_m: float = 1.0
    release_yaw_deg: float = 90.0

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-ready, for the campaign manifest)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}


def mission_file_name(index: int) -> str:
    """``mission-0003.yaml``: the file of mission ``index`` under ``DIR/missions/``."""
    return f"mission-{int(index):04d}.yaml"


def _uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(low + (high - low) * rng.random())


def _trunc(value: float, step: float) -> float:
    """``value`` rounded towards zero to a multiple of ``step`` (never larger in magnitude)."""
    return float(round(math.trunc(value / step) * step, 10))


def _r(value: float, digits: int) -> float:
    return float(round(float(value), digits))


def _wrap_deg(angle: float) -> float:
    """Into ``(−180, 180]``."""
    wrapped = (angle + 180.0) % 360.0 - 180.0
    return 180.0 if wrapped == -180.0 else wrapped


def _line(rng: np.random.Generator, ranges: MissionRanges) -> tuple[dict[str, Any], str]:
    heading = _r(_uniform(rng, 0.0, 360.0), 1)
    gamma = _r(_uniform(rng, -ranges.flight_path_angle_deg, ranges.flight_path_angle_deg), 2)
    speed = _r(_uniform(rng, *ranges.speed_m_s), 3)
    h, g = math.radians(heading), math.radians(gamma)
    direction = [_r(math.cos(g) * math.cos(h), 6), _r(math.cos(g) * math.sin(h), 6), _r(-math.sin(g), 6)]
    sense = "level" if gamma == 0 else ("climbing" if gamma > 0 else "descending")
    angle = "" if gamma == 0 else f" {abs(gamma):.1f}°"
    text = f"line heading {heading:.0f}° {sense}{angle} at {speed:.2f} m/s"
    return {"start_m": [0.0, 0.0, 0.0], "direction": direction, "speed_m_s": speed}, text


def _helix(rng: np.random.Generator, ranges: MissionRanges) -> tuple[dict[str, Any], str]:
    radius = _r(_uniform(rng, *ranges.helix_radius_m), 1)
    rate = _r(_uniform(rng, -ranges.helix_vertical_rate_m_s, ranges.helix_vertical_rate_m_s), 3)
    sense = 1.0 if rng.random() < 0.5 else -1.0  # +: from north (+x) towards east (+y), clockwise seen from above
    speed = _uniform(rng, *ranges.speed_m_s)
    heading = _uniform(rng, 0.0, 360.0)
    omega = _r(sense * math.sqrt(speed**2 - rate**2) / radius, 6)
    start_angle = _r(math.radians(heading) - sense * math.pi / 2.0, 6)  # the tangent at the start is the heading
    centre = [_r(-radius * math.cos(start_angle), 4), _r(-radius * math.sin(start_angle), 4), 0.0]
    vertical = "level" if rate == 0 else ("descending" if rate > 0 else "climbing")
    turn = "turning to starboard" if sense > 0 else "turning to port"
    path_speed = math.hypot(radius * omega, rate)
    text = (f"helix r={radius:.0f} m {vertical}" + ("" if rate == 0 else f" {abs(rate) * 100:.1f} cm/s")
            + f", {turn} (ω {omega:+.4f} rad/s) at {path_speed:.2f} m/s")
    params = {"center_m": centre, "radius_m": radius, "angular_rate_rad_s": omega,
              "descent_rate_m_s": rate, "initial_angle_rad": start_angle}
    return params, text


def _lawnmower(rng: np.random.Generator, ranges: MissionRanges) -> tuple[dict[str, Any], str]:
    leg = _r(_uniform(rng, *ranges.lawnmower_leg_m), 1)
    turn = _r(_uniform(rng, *ranges.lawnmower_turn_radius_m), 1)
    speeds = [_r(_uniform(rng, *ranges.speed_m_s), 3), _r(_uniform(rng, *ranges.speed_m_s), 3)]
    text = f"lawn-mower legs {leg:.0f} m, turns r={turn:.0f} m, speeds {speeds[0]:.2f}/{speeds[1]:.2f} m/s"
    return {"start_m": [0.0, 0.0, 0.0], "leg_length_m": leg, "turn_radius_m": turn, "speeds_m_s": speeds}, text


def _paper_sine(rng: np.random.Generator, ranges: MissionRanges) -> tuple[dict[str, Any], str]:
    from auv_drake.model.reference import PaperSinePath

    defaults = PaperSinePath.Parameters()
    params = {f.name: getattr(defaults, f.name) for f in fields(defaults)}
    return params, "the paper's sine path (eq. 41)"


_SHAPE_DRAWS = {"line": _line, "helix": _helix, "lawnmower": _lawnmower, "paper-sine": _paper_sine}


def draw_mission(seed: int, index: int, ranges: MissionRanges | None = None) -> dict[str, Any]:
    """Draw mission ``index`` of campaign seed ``seed`` as a plain scenario mapping.

    Parameters
    ----------
    seed
        Campaign seed (non-negative).
    index
        Mission number (non-negative); the mission is ``mission-{index:04d}``.
    ranges
        The ranges (default :class:`MissionRanges`).

    Returns
    -------
    dict
        Sections ``name``, ``description``, ``vehicle``, ``initial``, ``reference``,
        ``disturbance`` (plain lists and floats): ``yaml.safe_dump`` writes it as a scenario file
        and ``load_dataclass(Scenario, mapping)`` loads it. The simulation duration is left to the
        scenario default (the campaign adds ``simulation.duration_s`` when ``--duration`` is given).
    """
    from auv_drake.scenario import make_path_shape
    from auv_drake.scenario_sections import DisturbanceConfig, ReferenceConfig

    ranges = ranges or MissionRanges()
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))
    family = list(FAMILIES)[int(rng.integers(len(FAMILIES)))]
    # the parts every family shares are drawn first, in a fixed order
    current_speed = _r(_uniform(rng, 0.0, ranges.current_speed_m_s), 3)
    current_from = _r(_uniform(rng, 0.0, 360.0), 1)
    paper_amplitude = np.abs(np.asarray(DisturbanceConfig().amplitude, float))
    amplitude = [float(f"{a:.4g}") for a in rng.random(5) * paper_amplitude]
    low, high = ranges.disturbance_frequency_rad_s
    frequency = [_r(low + (high - low) * u, 3) for u in rng.random(5)]
    phase = [min(_r(2.0 * math.pi * u, 3), 6.283) for u in rng.random(5)]  # inside [0, 2π)
    delta_cd = _r(_uniform(rng, -ranges.delta_cd, ranges.delta_cd), 3)
    dz = _trunc(_uniform(rng, -ranges.release_depth_m, ranges.release_depth_m), 0.01)
    # 1 mm short of the bound: the position is rounded to 0.1 mm below
    reach = _uniform(rng, 0.0, math.sqrt(max(ranges.release_distance_m**2 - dz**2, 0.0)) - 1e-3)
    bearing = _uniform(rng, 0.0, 2.0 * math.pi)
    dx, dy = _trunc(reach * math.cos(bearing), 0.01), _trunc(reach * math.sin(bearing), 0.01)
    yaw_offset = _trunc(_uniform(rng, -ranges.release_yaw_deg, ranges.release_yaw_deg), 0.1)
    parameters, path_text = _SHAPE_DRAWS[family](rng, ranges)

    reference = {"shape": FAMILIES[family], "parameters": parameters}
    start = make_path_shape(ReferenceConfig(shape=FAMILIES[family], parameters=parameters)).evaluate(0.0)
    position = [_r(float(start.pose[i]) + d, 4) for i, d in enumerate((dx, dy, dz))]
    path_heading = math.degrees(float(start.pose[4]))
    yaw = _r(_wrap_deg(path_heading + yaw_offset), 2)
    towards = math.radians(current_from + 180.0)
    current = [_trunc(current_speed * math.cos(towards), 1e-4), _trunc(current_speed * math.sin(towards), 1e-4), 0.0]
    release = math.sqrt(dx * dx + dy * dy + dz * dz)
    shares = zip(amplitude, paper_amplitude)
    description = (
        f"{path_text}, current {current_speed:.2f} m/s from {current_from:.0f}°, "
        f"δ_CD {delta_cd:+.2f}, disturbance rows at {', '.join(f'{a / p:.0%}' for a, p in shares)}"
        f" of the paper's amplitude, released {release:.1f} m off the path's start ({dz:+.2f} m in depth) "
        f"and {yaw_offset:+.0f}° off its heading"
    )
    return {
        "name": f"mission-{int(index):04d}-{family}",
        "description": description,
        "vehicle": {"delta_cd": delta_cd},
        "initial": {"position_m": position, "yaw_deg": yaw},
        "reference": reference,
        "disturbance": {
            "amplitude": amplitude,
            "angular_frequency_rad_s": frequency,
            "phase_rad": phase,
            "current_velocity_m_s": current,
        },
    }


def mission_summary(mission: dict[str, Any]) -> dict[str, Any]:
    """What the mission table lists about a mission, read back from its mapping.

    Returns
    -------
    dict
        ``mission_name``, ``mission_family``, ``mission_description``, ``path_speed_min_m_s`` /
        ``path_speed_max_m_s`` (over the first 200 s of the reference), ``current_speed_m_s``,
        ``current_from_deg`` (the bearing it comes from, clockwise from +x), ``delta_cd``,
        ``release_distance_m`` (from ``p(0)``), ``release_depth_offset_m`` and
        ``release_yaw_offset_deg`` (from ``ψ_r(0)``, wrapped into ``(−180°, 180°]``).
    """
    from auv_drake.config import load_dataclass
    from auv_drake.scenario import Scenario, make_path_shape

    scenario = load_dataclass(Scenario, mission)
    shape = make_path_shape(scenario.reference)
    start = shape.evaluate(0.0)
    _, velocity = shape.evaluate_many(np.linspace(0.0, 200.0, 2001))
    offset = np.asarray(scenario.initial.position_m, float) - start.pose[:3]
    north, east, _ = (float(c) for c in scenario.disturbance.current_velocity_m_s)
    speed = math.hypot(north, east)
    family = {v: k for k, v in FAMILIES.items()}.get(scenario.reference.shape, scenario.reference.shape)
    return {
        "mission_name": scenario.name,
        "mission_family": family,
        "mission_description": scenario.description,
        "path_speed_min_m_s": float(velocity[:, 0].min()),
        "path_speed_max_m_s": float(velocity[:, 0].max()),
        "current_speed_m_s": speed,
        "current_from_deg": float(math.degrees(math.atan2(-east, -north)) % 360.0) if speed > 0 else 0.0,
        "delta_cd": float(scenario.vehicle.delta_cd),
        "release_distance_m": float(np.linalg.norm(offset)),
        "release_depth_offset_m": float(offset[2]),
        "release_yaw_offset_deg": _wrap_deg(scenario.initial.yaw_deg - math.degrees(float(start.pose[4]))),
    }
