"""The full falsification campaign over the scenario suite, and its table (``docs/falsify.md``).

Runs ``auv-drake falsify`` once per (suite scenario, controller) with a budget of at least 500
evaluations, then writes one Markdown table of the worst cases found::

    python benchmarks/falsify_suite.py --budget 500 --duration 40 --workers 2 --out results/falsify-suite
    python benchmarks/falsify_suite.py --table-only --out results/falsify-suite

Each run writes ``<out>/<scenario>-<controller>/`` (``falsify.md``, ``evaluations.json``,
``worst.yaml``, ``convergence.png``); a run whose ``evaluations.json`` already holds the budget is
skipped (the search is deterministic in its seed, so rerunning it gives the same evaluations).
Columns: evaluations, smallest margin and where (channel, row), largest cross-track error of the
worst case and over all evaluations, evaluations with a violation, wall time. A negative margin of
``rtmpc``/``atmpc`` is a certified channel leaving its limits or its tube in tube mode: a defect
of the certificate, to be reported with its ``worst.yaml``.

Cost: on two cores a 40 s evaluation takes 10–25 s of one core, so 500 evaluations of one
controller on one scenario take one to two hours with ``--workers 2``; the whole suite (five
scenarios, four controllers) takes one to two days.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from auv_drake.suite import load_suite

CONTROLLERS = ("mpc", "rtmpc", "atmpc", "ilos-pid")


def _row(scenario: str, controller: str, folder: Path) -> str:
    path = folder / "evaluations.json"
    if not path.exists():
        return f"| `{scenario}` | {controller} | – | – | – | – | – | – | – |"
    data = json.loads(path.read_text())
    evaluations = data["evaluations"]
    worst = evaluations[data["worst_index"]]
    where = worst.get("worst") or {}
    margins = [e["margin"] for e in evaluations if e.get("margin") is not None]
    crosses = [e["cross_track_max_m"] for e in evaluations if e.get("cross_track_max_m") is not None]
    margin = worst.get("margin")
    cross = worst.get("cross_track_max_m")
    return (f"| `{scenario}` | {controller} | {len(evaluations)} | "
            f"{'–' if margin is None else f'{margin:.4f}'} | {where.get('channel', '–')} {where.get('row', '')} | "
            f"{'–' if cross is None else f'{cross:.3f}'} | {max(crosses) if crosses else float('nan'):.3f} | "
            f"{sum(m < -1e-9 for m in margins)} | {data['wall_time_s']:.0f} |")


def table_markdown(out: Path, scenarios: tuple[str, ...], controllers: tuple[str, ...]) -> str:
    """One row per (scenario, controller) from the folders under ``out``."""
    lines = ["| scenario | controller | evaluations | smallest margin | where | cross-track of the worst case (m) |"
             " largest cross-track (m) | violations | wall time (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for scenario in scenarios:
        for controller in controllers:
            lines.append(_row(scenario, controller, out / f"{scenario}-{controller}"))
    return "\n".join(lines) + "\n"


def _done(folder: Path, budget: int) -> bool:
    path = folder / "evaluations.json"
    if not path.exists():
        return False
    try:
        return len(json.loads(path.read_text())["evaluations"]) >= budget
    except (ValueError, KeyError):
        return False


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="default", help="suite name or YAML path (default 'default')")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated controllers")
    parser.add_argument("--budget", type=int, default=500, help="evaluations per scenario and controller (>= 500)")
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds per evaluation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--popsize", type=int, default=None, help="CMA-ES population (default: cma's)")
    parser.add_argument("--out", default="results/falsify-suite")
    parser.add_argument("--table-only", action="store_true", help="only rebuild the table from the folders")
    parser.add_argument("--allow-small-budget", action="store_true",
                        help="accept a budget below 500 (for a trial of the script)")
    args = parser.parse_args(argv)
    if args.budget < 500 and not (args.table_only or args.allow_small_budget):
        parser.error("--budget: the full campaign uses at least 500 evaluations (--allow-small-budget for a trial)")
    suite = load_suite(args.suite)
    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    out = Path(args.out)
    if not args.table_only:
        for scenario in suite.scenarios:
            for controller in controllers:
                folder = out / f"{scenario}-{controller}"
                if _done(folder, args.budget):
                    print(f"{scenario} {controller}: done, skipped", file=sys.stderr)
                    continue
                command = [sys.executable, "-m", "auv_drake.cli", "falsify", "--scenario", scenario,
                           "--controller", controller, "--budget", str(args.budget), "--seed", str(args.seed),
                           "--duration", f"{args.duration:g}", "--workers", str(args.workers), "--out", str(folder)]
                if args.popsize:
                    command += ["--popsize", str(args.popsize)]
                print(" ".join(command[1:]), file=sys.stderr)
                subprocess.run(command, check=False)
    table = table_markdown(out, suite.scenarios, controllers)
    out.mkdir(parents=True, exist_ok=True)
    (out / "falsify-suite.md").write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
