"""Scenarios no default was tuned on: the table of ``docs/results.md``, "Measurements behind the design", §13.1.

Each case is a shipped scenario with overrides it was not tuned for (the other sign and size of
δ_CD, tighter and steeper helices, initial offsets, an untuned current). Every controller runs each
case for the scenario's 100 s; the table gives the steady-phase (t ≥ 30 s) maximum position
deviation, the state-box violations after box entry and, for the tube controllers, the tube-mode
violations, the lowest containment and the lowest certificate precondition::

    python benchmarks/untuned_scenarios.py                 # every case, every controller
    python benchmarks/untuned_scenarios.py --cases 0,4     # some of them
    python benchmarks/untuned_scenarios.py --json results/untuned.json
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from tqdm import tqdm

from auv_drake.metrics import compute_metrics
from auv_drake.scenario import load_scenario
from auv_drake.simulation import simulate
from auv_drake.synthesis.synthesize import synthesize

CONTROLLERS = ("mpc", "rtmpc", "atmpc", "ilos-pid")
HELIX_15 = {"radius_m": 15.0, "angular_rate_rad_s": 0.0667, "center_m": [0.0, 15.0, 0.0]}
HELIX_20 = {"radius_m": 20.0, "angular_rate_rad_s": 0.05, "center_m": [0.0, 20.0, 0.0]}
LINE_NORTH = {
    "shape": "straight_line",
    "parameters": {"start_m": [0.0, 0.0, 0.0], "direction": [1.0, 0.0, 0.0], "speed_m_s": 1.0},
}

#: (label, scenario, overrides)
CASES: tuple[tuple[str, str, dict], ...] = (
    ("paper, delta_CD = -0.3", "paper", {"vehicle": {"delta_cd": -0.3}}),
    (
        "paper, delta_CD = -0.2, released 1 m below the path",
        "paper",
        {"vehicle": {"delta_cd": -0.2}, "initial": {"position_m": [0.0, 2.0, 1.0]}},
    ),
    ("paper, 0.05 m/s current from the north", "paper", {"disturbance": {"current_velocity_m_s": [0.0, -0.05, 0.0]}}),
    (
        "paper, delta_CD = +0.3, released 60 deg off",
        "paper",
        {"vehicle": {"delta_cd": 0.3}, "initial": {"yaw_deg": 60.0}},
    ),
    (
        "helix of radius 15 m, delta_CD = -0.2",
        "helix",
        {"vehicle": {"delta_cd": -0.2}, "reference": {"parameters": HELIX_15}},
    ),
    (
        "helix of radius 20 m, delta_CD = -0.2",
        "helix",
        {"vehicle": {"delta_cd": -0.2}, "reference": {"parameters": HELIX_20}},
    ),
    (
        "helix climbing at 6 cm/s, delta_CD = -0.2",
        "helix",
        {"vehicle": {"delta_cd": -0.2}, "reference": {"parameters": {"descent_rate_m_s": -0.06}}},
    ),
    (
        "helix descending at 5 cm/s, delta_CD = +0.2",
        "helix",
        {"vehicle": {"delta_cd": 0.2}, "reference": {"parameters": {"descent_rate_m_s": 0.05}}},
    ),
    (
        "straight line, released 3 m aside and 1 m above",
        "helix",
        {
            "vehicle": {"delta_cd": 0.2},
            "reference": LINE_NORTH,
            "initial": {"position_m": [0.0, 3.0, -1.0], "yaw_deg": 0.0},
        },
    ),
    ("lawnmower, delta_CD = -0.3", "lawnmower", {"vehicle": {"delta_cd": -0.3}}),
    (
        "helix-current, current turned south, delta_CD = +0.3",
        "helix-current",
        {"vehicle": {"delta_cd": 0.3}, "disturbance": {"current_velocity_m_s": [0.0, -0.1, 0.0]}},
    ),
    (
        "line-cross-current, current reversed, delta_CD = -0.3",
        "line-cross-current",
        {"vehicle": {"delta_cd": -0.3}, "disturbance": {"current_velocity_m_s": [0.0, -0.1, 0.0]}},
    ),
)


def run_case(scenario_name: str, overrides: dict) -> dict:
    """Every controller on one case; the figures of the table, per controller."""
    scenario = load_scenario(scenario_name, overrides)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesis = synthesize(scenario)
    out = {"certified_fraction": list(synthesis.certified_fractions().values())}
    for controller in CONTROLLERS:
        uses_synthesis = controller != "ilos-pid"
        log = simulate(scenario, controller, synthesis=synthesis) if uses_synthesis else simulate(scenario, controller)
        metrics = compute_metrics(log, scenario, synthesis)
        row = {
            "steady_max_m": metrics["steady_phase"]["max_position_deviation_m"],
            "growth": metrics["position_deviation_growth"],
            "after_box_entry": (metrics.get("constraint_violations_after_box_entry") or {}).get("state"),
        }
        if controller in ("rtmpc", "atmpc"):
            pre = metrics["certificate"]["preconditions"]
            values = [
                pre["speed_range"],
                pre["current_error"],
                *pre["nominal_box"].values(),
                *pre["nominal_input"].values(),
            ]
            row.update(
                tube_violations=sum(metrics["constraint_violations"].values()),
                containment=min(metrics["tube_containment"].values()),
                preconditions=min(v for v in values if v is not None),
            )
        out[controller] = row
    return out


def table(results: list[tuple[str, dict]]) -> str:
    """Markdown table of :func:`run_case` results."""
    lines = [
        "| case | certified (surge / heading / depth) | mpc | rtmpc | atmpc | ilos-pid "
        "| after box entry (rtmpc / atmpc) | tube violations / containment / preconditions (atmpc) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, r in results:
        a = r["atmpc"]
        lines.append(
            f"| {label} | {' / '.join(f'{f:.2f}' for f in r['certified_fraction'])} | "
            + " | ".join(f"{r[c]['steady_max_m']:.3f}" for c in CONTROLLERS)
            + f" | {r['rtmpc']['after_box_entry']} / {a['after_box_entry']} | "
            f"{a['tube_violations']} / {a['containment']:.3f} / {a['preconditions']:.3f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default=None, help="comma-separated case indices (default: all)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    args = parser.parse_args(argv)
    try:
        chosen = [int(i) for i in args.cases.split(",")] if args.cases else list(range(len(CASES)))
        if any(not 0 <= i < len(CASES) for i in chosen):
            raise ValueError
    except ValueError:
        print(f"error: --cases: indices in 0..{len(CASES) - 1}, comma-separated, got {args.cases!r}", file=sys.stderr)
        return 2
    results = [(CASES[i][0], run_case(CASES[i][1], CASES[i][2])) for i in tqdm(chosen, desc="untuned cases")]
    print(table(results))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(dict(results), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
