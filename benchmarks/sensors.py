"""The controllers on measurements: the table of ``docs/results.md``, "Measurements behind the design", §7.2.

Each suite scenario runs each controller twice for 100 s, on the true state (sensors off) and on
the measured state with the benchmark sensors (DVL bottom track 1 cm/s per axis and a 0.3 % scale
bias, AHRS 0.1° noise and a 0.23° heading bias, depth 1 cm, navigation by dead reckoning: drift
``sqrt(0.3² + 0.4²) ≈ 0.5 %`` of the distance). The table gives the steady-phase (t ≥ 30 s) maximum
position deviation on the true state, on the measured state relative to the navigation estimate
and relative to the true position, the navigation error at the end over the distance travelled,
the wall time per simulated second, and for the tube controllers the measurement-error
precondition and the containment of the true error::

    python benchmarks/sensors.py                                   # the whole table
    python benchmarks/sensors.py --scenarios helix-current --controllers mpc
    python benchmarks/sensors.py --json results/sensors.json
    python benchmarks/sensors.py --controllers atmpc --dvl-averaging 0.5   # the DVL averaging its pings
    python benchmarks/sensors.py --table results/sensors-a.json results/sensors-b.json   # table of saved rows
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from auv_drake.metrics import compute_metrics
from auv_drake.scenario import load_scenario
from auv_drake.simulation import simulate

SCENARIOS = ("paper", "helix", "line-cross-current", "helix-current", "lawnmower")
CONTROLLERS = ("mpc", "atmpc", "ilos-pid")
SENSORS = {
    "dvl": {"enabled": True, "noise_std_m_s": 0.01, "scale_bias": 0.003},
    "ahrs": {"enabled": True, "pitch_noise_deg": 0.1, "heading_noise_deg": 0.1, "heading_bias_deg": 0.23},
    "depth": {"enabled": True, "noise_std_m": 0.01},
    "navigation": {"enabled": True},
}


def _steady_max(position: np.ndarray, reference: np.ndarray, steady: np.ndarray) -> float:
    return float(np.linalg.norm(position[steady] - reference[steady], axis=1).max())


def run_case(name: str, controller: str, duration: float) -> dict[str, object]:
    """One scenario and controller, sensors off and on: the figures of one table row."""
    row: dict[str, object] = {"scenario": name, "controller": controller}
    for label, overrides in (("off", {}), ("on", {"sensors": SENSORS})):
        scenario = load_scenario(name, overrides)
        start = time.perf_counter()
        log = simulate(scenario, controller, duration_s=duration)
        wall = time.perf_counter() - start
        metrics = compute_metrics(log, scenario)
        steady = log.time >= scenario.simulation.steady_phase_start_s
        reference = log.reference_pose[:, :3]
        row[f"{label}_true_m"] = _steady_max(log.state[:, :3], reference, steady)
        row[f"{label}_wall_s_per_s"] = wall / duration
        step = metrics.get("step_time_ms")
        row[f"{label}_step_ms"] = step.get("mean") if isinstance(step, dict) else None
        row[f"{label}_breakdown_ms"] = {k: v.get("mean") for k, v in (metrics.get("breakdown_ms") or {}).items()}
        row[f"{label}_fallbacks"] = metrics.get("fallbacks")
        if label == "on":
            measured = log.signals["measured_state"][:, :3]
            row["on_navigation_m"] = _steady_max(measured, reference, steady)
            distance = float(np.linalg.norm(np.diff(log.state[:, :3], axis=0), axis=1).sum())
            row["distance_m"] = distance
            row["drift_fraction"] = float(np.linalg.norm(measured[-1, :2] - log.state[-1, :2]) / distance)
            certificate = metrics.get("certificate") or {}
            row["measurement_error"] = (certificate.get("preconditions") or {}).get("measurement_error")
            channels = (certificate.get("measurement_error") or {}).get("channels") or {}
            contained = [c.get("true_containment") for c in channels.values() if c.get("true_containment") is not None]
            row["true_containment_min"] = min(contained) if contained else None
            row["measured_containment_min"] = min(
                (v for v in (metrics.get("tube_containment") or {}).values() if v is not None), default=None)
    row["navigation_ratio"] = row["on_navigation_m"] / row["off_true_m"]
    return row


def _fmt(value: object, spec: str = ".3f") -> str:
    return "—" if value is None else format(value, spec)


def table(rows: list[dict[str, object]]) -> str:
    """The markdown table of ``docs/results.md``, "Measurements behind the design", §7.2."""
    lines = [
        "| scenario | controller | true state, off (m) | navigation, on (m) | ratio | true position, on (m) "
        "| drift / distance | measurement_error | true / measured containment | wall s per s, off / on |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        containment = (f"{_fmt(r['true_containment_min'], '.2f')} / {_fmt(r['measured_containment_min'], '.2f')}"
                       if r["controller"] in ("rtmpc", "atmpc") else "—")
        lines.append(
            f"| `{r['scenario']}` | `{r['controller']}` | {_fmt(r['off_true_m'])} | {_fmt(r['on_navigation_m'])} "
            f"| {_fmt(r['navigation_ratio'], '.2f')} | {_fmt(r['on_true_m'])} "
            f"| {_fmt(100 * r['drift_fraction'], '.2f')} % "
            f"| {_fmt(r['measurement_error'], '.3f')} | {containment} "
            f"| {_fmt(r['off_wall_s_per_s'], '.2f')} / {_fmt(r['on_wall_s_per_s'], '.2f')} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    parser.add_argument("--controllers", nargs="+", default=["mpc", "atmpc"], choices=CONTROLLERS)
    parser.add_argument("--duration", type=float, default=100.0, help="simulated time per run (s)")
    parser.add_argument("--json", type=Path, help="write the rows here (rewritten after every case)")
    parser.add_argument("--table", nargs="+", type=Path, help="print the table of rows saved with --json and exit")
    parser.add_argument("--dvl-averaging", type=float, default=0.0,
                        help="sensors.dvl.averaging_time_s of the measured runs (s; 0: raw pings)")
    args = parser.parse_args(argv)
    if not args.dvl_averaging >= 0.0:
        print("--dvl-averaging: must be a non-negative number of seconds", file=sys.stderr)
        return 2
    SENSORS["dvl"] = {**SENSORS["dvl"], "averaging_time_s": args.dvl_averaging}
    if args.table:
        print(table([row for path in args.table for row in json.loads(path.read_text())]))
        return 0
    if not args.duration > 30.0:
        print("--duration: must exceed the 30 s steady-phase start", file=sys.stderr)
        return 2
    rows = []
    for name in args.scenarios:
        for controller in args.controllers:
            rows.append(run_case(name, controller, args.duration))
            print(json.dumps(rows[-1]), flush=True)
            if args.json:
                args.json.parent.mkdir(parents=True, exist_ok=True)
                args.json.write_text(json.dumps(rows, indent=2))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
