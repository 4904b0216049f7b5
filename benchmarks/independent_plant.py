"""Controllers designed on Prestero's model, run on an independent plant: the table of ``docs/design.md`` §13.2.

Every controller (``mpc``, ``rtmpc``, ``atmpc``, ``ilos-pid``) keeps its design on
``vehicle.data = remus100`` (Prestero 2001, ``δ̄`` from the scenario) and runs on the REMUS 100 of
Fossen's MSS Python Vehicle Simulator (``plant: {data: remus100_mss, delta_cd: 0}``,
``docs/design.md`` §2.1) across the scenarios of the default suite, for 100 s each. The table gives
the steady-phase (t ≥ 30 s) maximum position deviation (and the cross-track error after acquisition
when the metrics have a ``path_following`` block), whether the path was lost, the state-box
violations after box entry, the tube-mode violations, the lowest run-time certificate precondition
and the model precondition, and the fallbacks. ``--pair`` adds the run pair of a ``δ̄ = 0.2``
design against a ``δ_CD = 0.2`` and a ``δ_CD = 0.3`` plant (Prestero's model) on ``paper``::

    python benchmarks/independent_plant.py --json results/independent_plant.json          # suite on MSS
    python benchmarks/independent_plant.py --pair --json results/independent_plant.json   # and the pair
    python benchmarks/independent_plant.py --table results/independent_plant.json        # print a stored table

With ``--json`` every finished run is written at once and runs already in the file are not repeated.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import yaml

from auv_drake.config import ConfigError
from auv_drake.metrics import compute_metrics
from auv_drake.scenario import load_scenario, scenario_directory
from auv_drake.simulation import simulate
from auv_drake.synthesis.synthesize import synthesize

CONTROLLERS = ("mpc", "rtmpc", "atmpc", "ilos-pid")
DURATION_S = 100.0
#: A run whose steady-phase maximum position deviation exceeds this has lost the path (m).
LOST_M = 2.0
MSS_PLANT = {"data": "remus100_mss", "delta_cd": 0.0}


def suite_scenarios() -> list[str]:
    """The scenarios of ``auv_drake/scenarios/suites/default.yaml``."""
    data = yaml.safe_load((scenario_directory() / "suites" / "default.yaml").read_text())
    return list(data["scenarios"])


def cases(pair: bool) -> list[tuple[str, str, dict[str, Any]]]:
    """``(label, scenario, overrides)``: the suite on the MSS plant, and optionally the ``δ̄`` pair."""
    out = [(f"{name} on MSS", name, {"plant": MSS_PLANT}) for name in suite_scenarios()]
    if pair:
        for delta in (0.2, 0.3):
            out.append((f"paper, design 0.2, plant delta_CD {delta}", "paper",
                        {"vehicle": {"design_uncertainty": 0.2}, "plant": {"delta_cd": delta}}))
    return out


def _lowest(values: list[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return min(present) if present else None


def row(metrics: dict[str, Any]) -> dict[str, Any]:
    """The table's figures of one run's ``metrics.json``."""
    steady = metrics["steady_phase"]["max_position_deviation_m"]
    path = metrics.get("path_following") or {}
    cross = path.get("cross_track_after_acquisition_max_m", path.get("max_cross_track_m"))
    out: dict[str, Any] = {
        "steady_max_m": steady,
        "cross_track_m": cross,
        "lost": bool(metrics["diverged"] or steady is None or not math.isfinite(steady) or steady > LOST_M),
        "after_box_entry": (metrics.get("constraint_violations_after_box_entry") or {}).get("state"),
        "fallbacks": metrics.get("fallbacks"),
        "beyond_design": metrics["plant"]["beyond_design"],
    }
    cert = metrics.get("certificate")
    if cert:
        pre = cert["preconditions"]
        out["tube_violations"] = sum((metrics.get("constraint_violations") or {}).values())
        out["containment"] = _lowest(list((metrics.get("tube_containment") or {}).values()))
        out["preconditions"] = _lowest([pre["speed_range"], pre["current_error"], *pre["nominal_box"].values(),
                                        *pre["nominal_input"].values()])
        out["model_precondition"] = pre["model"]
    return out


def run_case(scenario_name: str, overrides: dict[str, Any], controller: str) -> dict[str, Any]:
    """One controller on one case (100 s); its row."""
    scenario = load_scenario(scenario_name, {**overrides, "simulation": {"duration_s": DURATION_S}})
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesis = None if controller == "ilos-pid" else synthesize(scenario)
        log = simulate(scenario, controller, synthesis=synthesis) if synthesis else simulate(scenario, controller)
    metrics = compute_metrics(log, scenario, synthesis)
    return {**row(metrics), "wall_s": time.perf_counter() - start}


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def table(results: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Markdown table: one line per case and controller."""
    lines = [
        "| case | controller | steady max (m) | cross-track (m) | lost | after box entry | tube violations "
        "| containment (lowest) | preconditions (lowest) | model precondition | fallbacks |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, runs in results.items():
        for controller in CONTROLLERS:
            r = runs.get(controller)
            if r is None:
                continue
            if "error" in r:
                lines.append(f"| {label} | {controller} | error: {r['error']} |" + " |" * 8)
                continue
            lines.append(
                f"| {label} | {controller} | {_fmt(r['steady_max_m'])} | {_fmt(r['cross_track_m'])} | "
                f"{_fmt(r['lost'])} | {_fmt(r['after_box_entry'])} | {_fmt(r.get('tube_violations'))} | "
                f"{_fmt(r.get('containment'))} | {_fmt(r.get('preconditions'))} | "
                f"{_fmt(r.get('model_precondition'))} | {_fmt(r['fallbacks'])} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pair", action="store_true", help="also the delta-bar 0.2 design against 0.2 / 0.3 plants")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated (default: all four)")
    parser.add_argument("--json", type=Path, default=None, help="write (and resume from) the figures as JSON")
    parser.add_argument("--table", type=Path, default=None, help="print the table of a stored JSON and exit")
    args = parser.parse_args(argv)
    if args.table is not None:
        try:
            print(table(json.loads(args.table.read_text())))
        except (OSError, ValueError) as error:
            print(f"error: --table: cannot read {args.table}: {error}", file=sys.stderr)
            return 2
        return 0
    chosen = [c for c in args.controllers.split(",") if c]
    if not chosen or any(c not in CONTROLLERS for c in chosen):
        print(f"error: --controllers: choose from {', '.join(CONTROLLERS)}, got {args.controllers!r}", file=sys.stderr)
        return 2
    results: dict[str, dict[str, dict[str, Any]]] = {}
    if args.json is not None and args.json.exists():
        results = json.loads(args.json.read_text())
    for label, name, overrides in cases(args.pair):
        for controller in chosen:
            if controller in results.get(label, {}):
                continue
            try:
                figures = run_case(name, overrides, controller)
            except (ConfigError, RuntimeError, ValueError) as error:
                figures = {"error": str(error).splitlines()[0]}
            results.setdefault(label, {})[controller] = figures
            print(f"{label} / {controller}: {figures}", file=sys.stderr, flush=True)
            if args.json is not None:
                args.json.parent.mkdir(parents=True, exist_ok=True)
                args.json.write_text(json.dumps(results, indent=1))
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
