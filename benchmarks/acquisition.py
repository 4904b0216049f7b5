"""Bounds and acquisition measurements of the path-tracking controllers (``docs/design.md`` §7.1).

Two tables, each controller on each case:

``bounds``
    The shipped scenarios as they are: the largest surge speed through the water, the number of
    logged steps above the surge bound ``synthesis.surge_state_max``, the largest ``|r|`` and
    ``|q|`` against the heading and depth state boxes (``synthesis.heading_state_max`` /
    ``depth_state_max``), the steady-phase maximum position deviation of ``metrics.json`` and
    the path-geometry distance at the end of the run.
``release``
    The vehicle released ``--aside`` metres to port of the path's start point (the horizontal
    normal of the tangent) with its heading ``offset`` degrees off the path's heading, turned away
    from the path (to port: the vehicle points further away from the path it must reach). The
    table gives the acquisition time — the first time from which the distance to the nearest point
    of the path *curve* (not the timed reference point) stays ≤ ``--tolerance`` m for the rest of
    the run — the largest path distance after it, the timetable error ``|p − p_r(t)|`` at 30 s and
    at the end, and the largest surge speed and ``|r|``.

The path distance is a nearest-point search over the curve sampled every 0.01 s of path time
(a measurement, not a package metric)::

    python benchmarks/acquisition.py bounds --scenarios paper,lawnmower --controllers ilos-pid,mpc
    python benchmarks/acquisition.py release --scenarios paper,helix --offsets 0,45,90 --json out.json
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from auv_drake.metrics import compute_metrics
from auv_drake.metrics_signals import water_relative_velocity
from auv_drake.scenario import ConfigError, load_scenario, make_path_shape
from auv_drake.simulation import simulate
from auv_drake.synthesis.synthesize import synthesize

CONTROLLERS = ("mpc", "rtmpc", "atmpc", "ilos-pid")
_SAMPLE_S = 0.01


def path_distance(scenario, positions: np.ndarray, horizon_s: float) -> np.ndarray:
    """Distance of each position (K, 3) to the nearest point of the path curve over path times
    ``[0, horizon_s]`` (sampled every 0.01 s; the chord error is below 1e-4 m at 1 m/s)."""
    shape = make_path_shape(scenario.reference)
    times = np.arange(0.0, horizon_s + _SAMPLE_S, _SAMPLE_S)
    curve = shape.position(times).T
    distance, _ = cKDTree(curve).query(positions)
    return distance


def released(scenario_name: str, aside_m: float, offset_deg: float, duration_s: float | None):
    """The scenario with the vehicle released ``aside_m`` to port of the path start, its heading
    ``offset_deg`` to port of the path's (pointing away from the path), level, at the scenario's
    initial speed."""
    base = load_scenario(scenario_name)
    shape = make_path_shape(base.reference)
    point = shape.evaluate(0.0)
    psi_r = float(point.pose[4])
    port = np.array([np.sin(psi_r), -np.cos(psi_r), 0.0])  # NED: port of heading ψ is (sin ψ, −cos ψ)
    start = point.pose[:3] + aside_m * port
    overrides = {
        "initial": {"position_m": [float(c) for c in start], "pitch_deg": 0.0,
                    "yaw_deg": float(np.rad2deg(psi_r) - offset_deg)},
    }
    if duration_s is not None:
        overrides["simulation"] = {"duration_s": float(duration_s)}
    return load_scenario(scenario_name, overrides)


def run(scenario, controller: str, synthesis) -> dict:
    """One run and the figures of both tables."""
    log = simulate(scenario, controller, synthesis=synthesis) if controller != "ilos-pid" else simulate(
        scenario, controller)
    metrics = compute_metrics(log, scenario, synthesis)
    relative = water_relative_velocity(log, scenario)
    cfg = scenario.synthesis
    surge = relative[:, 0]
    distance = path_distance(scenario, log.state[:, :3], float(log.time[-1]) + 60.0)
    timetable = np.linalg.norm(log.state[:, :3] - log.reference_pose[:, :3], axis=1)
    tol = RUN_OPTIONS["tolerance"]
    outside = np.flatnonzero(distance > tol)
    if outside.size == 0:
        acquired = float(log.time[0])
    elif outside[-1] == len(distance) - 1:
        acquired = None
    else:
        acquired = float(log.time[outside[-1] + 1])
    after = distance[log.time >= acquired] if acquired is not None else np.zeros(0)
    at30 = int(np.searchsorted(log.time, 30.0 - 1e-9))
    return {
        "max_surge_m_s": float(surge.max()),
        "steps_above_surge_bound": int(np.sum(surge > cfg.surge_state_max + 1e-9)),
        "max_abs_r": float(np.abs(relative[:, 4]).max()),
        "max_abs_q": float(np.abs(relative[:, 3]).max()),
        "r_bound": float(cfg.state_box("heading")[1]),
        "q_bound": float(cfg.state_box("depth")[1]),
        "steady_max_m": metrics["steady_phase"].get("max_position_deviation_m"),
        "acquisition_s": acquired,
        "max_path_distance_after_m": float(after.max()) if after.size else None,
        "final_path_distance_m": float(distance[-1]),
        "timetable_at_30_m": float(timetable[at30]) if at30 < len(timetable) else None,
        "timetable_final_m": float(timetable[-1]),
    }


RUN_OPTIONS = {"tolerance": 0.1}


def _fmt(value, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def bounds_table(rows: list[tuple[str, str, dict]]) -> str:
    lines = ["| scenario | controller | max surge (m/s) | steps > bound | max abs r (rad/s) | max abs q (rad/s) "
             "| steady max (m) |", "|---|---|---|---|---|---|---|"]
    for case, controller, r in rows:
        lines.append(f"| {case} | {controller} | {r['max_surge_m_s']:.3f} | {r['steps_above_surge_bound']} | "
                     f"{r['max_abs_r']:.3f} (≤ {r['r_bound']:.2f}) | {r['max_abs_q']:.3f} (≤ {r['q_bound']:.2f}) | "
                     f"{_fmt(r['steady_max_m'])} |")
    return "\n".join(lines)


def release_table(rows: list[tuple[str, str, dict]]) -> str:
    lines = ["| case | controller | acquired (s) | max dist after (m) | timetable at 30 s (m) | timetable end (m) "
             "| max surge (m/s) | max abs r (rad/s) |", "|---|---|---|---|---|---|---|---|"]
    for case, controller, r in rows:
        lines.append(f"| {case} | {controller} | {_fmt(r['acquisition_s'], 1)} | "
                     f"{_fmt(r['max_path_distance_after_m'])} | {_fmt(r['timetable_at_30_m'], 2)} | "
                     f"{r['timetable_final_m']:.2f} | {r['max_surge_m_s']:.3f} | {r['max_abs_r']:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("table", choices=("bounds", "release"))
    parser.add_argument("--scenarios", default="paper,lawnmower")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--offsets", default="0,45,90", help="release: heading offsets (deg)")
    parser.add_argument("--aside", type=float, default=5.0, help="release: lateral offset (m)")
    parser.add_argument("--duration", type=float, default=None, help="run length (s); default the scenario's")
    parser.add_argument("--tolerance", type=float, default=0.1, help="path distance of acquisition (m)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    controllers = [c for c in args.controllers.split(",") if c]
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad:
        print(f"error: --controllers: unknown {bad[0]!r} (choose from {', '.join(CONTROLLERS)})", file=sys.stderr)
        return 2
    try:
        offsets = [float(o) for o in args.offsets.split(",") if o]
    except ValueError:
        print(f"error: --offsets: comma-separated degrees, got {args.offsets!r}", file=sys.stderr)
        return 2
    RUN_OPTIONS["tolerance"] = args.tolerance
    rows = []
    try:
        for name in args.scenarios.split(","):
            if args.table == "bounds":
                cases = [(name, load_scenario(name, {"simulation": {"duration_s": args.duration}}
                                              if args.duration else None))]
            else:
                cases = [(f"{name} {args.aside:g} m, {o:g}°", released(name, args.aside, o, args.duration))
                         for o in offsets]
            for label, scenario in cases:
                synthesis = None
                if any(c != "ilos-pid" for c in controllers):
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        synthesis = synthesize(scenario)
                for controller in controllers:
                    rows.append((label, controller, run(scenario, controller, synthesis)))
                    print(label, controller, json.dumps(rows[-1][2]), flush=True, file=sys.stderr)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(bounds_table(rows) if args.table == "bounds" else release_table(rows))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps([{"case": c, "controller": k, **r} for c, k, r in rows], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
