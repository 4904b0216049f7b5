"""Beyond the bound: every controller on a plant k× the certified disturbance and beyond δ̄.

The table of ``docs/beyond_the_bound.md``. The design stays the scenario's own — synthesised
once at the disturbance the scenario names, never re-synthesised — while the plant's ``τ_d`` is
scaled by ``plant.disturbance_scale`` (read by the plant's disturbance source only,
``auv_drake/scenario_sections.py``). ``k×`` the certified disturbance is
``plant.disturbance_scale = k · β_min``, with ``β_min`` the smallest certified fraction of the
design over the channels (surge, heading, depth; 1 on ``paper``). The δ_CD cases run the plant at
``plant.delta_cd = ± f · δ̄`` (``--delta-factor``, default 1.5) at 1× the certified disturbance.

Every run is checked against one divergence definition (:func:`divergence`): the simulation raised,
a logged state is non-finite, the path was lost (the cross-track rose above
``simulation.lost_path_cross_track_m`` = 1 m after first reaching the acquisition threshold) or the
vehicle is off the path at the end (the cross-track over the last :data:`END_WINDOW_S` exceeds 1 m).
An exception in a run is not swallowed: it is recorded with its traceback, printed, and counted in
the table (and the exit status is 1)::

    python benchmarks/beyond_the_bound.py --scenarios paper --duration 30
    python benchmarks/beyond_the_bound.py --duration 60 --workers 2 --out results/beyond_the_bound
    python benchmarks/beyond_the_bound.py --table results/beyond_the_bound/beyond_the_bound.json

Writes ``beyond_the_bound.json`` (every run's figures, the design of every scenario) and
``beyond_the_bound.md`` (the table) into ``--out``; with an existing JSON, the runs already in it
are not repeated.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import traceback
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tqdm import tqdm

CONTROLLERS = ("mpc", "rtmpc", "atmpc", "ilos-pid")
#: The cross-track over this final window of a run must stay within the lost-path distance (s).
END_WINDOW_S = 10.0


def suite_scenarios() -> list[str]:
    """The scenarios of ``auv_drake/scenarios/suites/default.yaml`` (``paper`` among them)."""
    from auv_drake.scenario import scenario_directory

    return list(yaml.safe_load((scenario_directory() / "suites" / "default.yaml").read_text())["scenarios"])


def design_of(scenario_name: str) -> dict[str, Any]:
    """The scenario's design, synthesised once at its own disturbance: cache key, certified fractions
    per channel, ``β_min``, ``δ̄``. The scenario is loaded as shipped (the run's shorter duration is
    passed to ``simulate``, not written into the scenario, whose ``simulation`` section the cache key
    reads), so this is the cached design ``compare`` uses."""
    from auv_drake.scenario import design_uncertainty, load_scenario
    from auv_drake.synthesis.cache import cache_key
    from auv_drake.synthesis.synthesize import synthesize

    scenario = load_scenario(scenario_name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesis = synthesize(scenario)
    fractions = {c: float(f) for c, f in synthesis.certified_fractions().items()}
    return {"key": cache_key(scenario), "synthesis_key": str(synthesis.key), "certified_fractions": fractions,
            "beta_min": min(fractions.values()), "design_uncertainty": design_uncertainty(scenario),
            "disturbance_scale": float(scenario.disturbance.scale)}


def cases(design: dict[str, Any], multiples: list[float], delta_factor: float | None) -> list[tuple[str, dict]]:
    """``(label, overrides)`` of one scenario: ``k×`` the certified disturbance for every multiple, and
    the plant at ``± delta_factor · δ̄`` at 1×."""
    beta = design["beta_min"]
    out = [(f"{k:g}× τ_d", {"plant": {"disturbance_scale": k * beta}}) for k in multiples]
    if delta_factor is not None:
        radius = design["design_uncertainty"]
        for sign in (1.0, -1.0):
            delta = sign * delta_factor * radius
            out.append((f"δ_CD {delta:+.2f} ({delta_factor:g} δ̄), 1× τ_d",
                        {"plant": {"disturbance_scale": beta, "delta_cd": delta}}))
    return out


def divergence(metrics: dict[str, Any], cross_track: np.ndarray, time_s: np.ndarray,
               lost_path_m: float) -> list[str]:
    """Why a finished run diverged (empty: it did not). See the module docstring."""
    reasons = []
    if metrics.get("diverged"):
        reasons.append("non-finite state")
    path = metrics.get("path_following") or {}
    if path.get("lost_path"):
        reasons.append(f"path lost (cross-track > {lost_path_m:g} m after acquisition)")
    end = time_s >= time_s[-1] - END_WINDOW_S
    tail = cross_track[end]
    if not np.all(np.isfinite(tail)) or float(np.max(tail)) > lost_path_m:
        reasons.append(f"off the path at the end (cross-track > {lost_path_m:g} m over the last {END_WINDOW_S:g} s)")
    return reasons


def _lowest(values: Any) -> float | None:
    present = [float(v) for v in (values or {}).values() if v is not None]
    return min(present) if present else None


def run_one(scenario_name: str, overrides: dict[str, Any], controller: str, duration_s: float,
            design_key: str) -> dict[str, Any]:
    """One controller on one case: its figures, or the exception it raised (never swallowed)."""
    from auv_drake.analysis.path_projection import project_onto_path
    from auv_drake.metrics import compute_metrics
    from auv_drake.scenario import load_scenario, make_path_shape
    from auv_drake.simulation import simulate
    from auv_drake.synthesis.cache import cache_key
    from auv_drake.synthesis.synthesize import synthesize

    start = time.perf_counter()
    try:
        scenario = load_scenario(scenario_name, overrides)
        key = cache_key(scenario)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            synthesis = None if controller == "ilos-pid" else synthesize(scenario)
            options = {"synthesis": synthesis} if synthesis else {}
            log = simulate(scenario, controller, duration_s, **options)
            metrics = compute_metrics(log, scenario, synthesis)
        projection = project_onto_path(make_path_shape(scenario.reference), log.time, log.pose[:, :3])
        cross = np.asarray(projection.cross_track_m, float)
    except Exception as error:  # a finding: recorded with its traceback, reported, counted
        return {"exception": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc(),
                "wall_s": time.perf_counter() - start}
    path = metrics.get("path_following") or {}
    violations = metrics.get("constraint_violations")
    after_entry = metrics.get("constraint_violations_after_box_entry") or {}
    tube_steps = (metrics.get("certificate") or {}).get("tube_steps")
    reasons = divergence(metrics, cross, log.time, scenario.simulation.lost_path_cross_track_m)
    return {
        "plant_disturbance_scale": metrics["plant"]["disturbance_scale"],
        "plant_delta_cd": metrics["plant"]["delta_cd"],
        "design_key_unchanged": key == design_key and (synthesis is None or str(synthesis.key) == design_key),
        "certified_fractions": (None if synthesis is None else
                                {c: float(f) for c, f in synthesis.certified_fractions().items()}),
        "acquisition_time_s": path.get("acquisition_time_s"),
        "cross_track_after_acquisition_max_m": path.get("cross_track_max_after_acquisition_m"),
        "cross_track_steady_max_m": path.get("cross_track_steady_max_m"),
        "cross_track_max_m": float(np.nanmax(cross)) if np.any(np.isfinite(cross)) else None,
        "max_position_deviation_tracking_m": metrics["tracking_phase"].get("max_position_deviation_m"),
        "max_position_deviation_steady_m": metrics["steady_phase"].get("max_position_deviation_m"),
        "constraint_violations": violations,
        "violations_after_box_entry": after_entry or None,
        "tube_steps": tube_steps,
        "steps": len(log.time),
        "tube_containment": metrics.get("tube_containment"),
        "containment_lowest": _lowest(metrics.get("tube_containment")),
        "qp_failures": metrics.get("qp_failures"),
        "fallbacks": metrics.get("fallbacks"),
        "fallbacks_by_channel": metrics.get("fallbacks_by_channel"),
        "faults": metrics.get("faults"),
        "model_precondition": ((metrics.get("certificate") or {}).get("preconditions") or {}).get("model"),
        "tube_hand_back": metrics.get("tube_hand_back"),
        "finite": bool(np.all(np.isfinite(log.state))),
        "diverged": bool(reasons),
        "divergence_reasons": reasons,
        "warnings": sorted({str(w.message).splitlines()[0][:160] for w in caught}),
        "wall_s": time.perf_counter() - start,
    }


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "nan" if not math.isfinite(value) else f"{value:.{digits}f}"
    return str(value)


def _violations(r: dict[str, Any]) -> str:
    counts = r.get("constraint_violations")
    text = "–" if not counts else "/".join(str(counts.get(k, 0)) for k in ("state", "input", "rate"))
    after = (r.get("violations_after_box_entry") or {}).get("state")
    return text if after is None else f"{text} ({after})"


def table(results: dict[str, Any]) -> str:
    """Markdown: one line per scenario, case and controller."""
    lines = [
        "| scenario | case | controller | acquired (s) | cross-track after acq. max (m) | steady cross-track max (m) "
        "| steady max deviation (m) | violations s/i/r (state after box entry) | containment (lowest) "
        "| tube steps | QP failures | fallbacks | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario, runs in results["runs"].items():
        for label, by_controller in runs.items():
            for controller in CONTROLLERS:
                r = by_controller.get(controller)
                if r is None:
                    continue
                if "exception" in r:
                    lines.append(f"| {scenario} | {label} | {controller} | **exception: "
                                 f"{r['exception'].splitlines()[0][:120]}** |" + " |" * 9)
                    continue
                tube = None if r.get("tube_steps") is None else f"{r['tube_steps']}/{r['steps']}"
                diverged = "**yes: " + "; ".join(r["divergence_reasons"]) + "**" if r["diverged"] else "no"
                lines.append(
                    f"| {scenario} | {label} | {controller} | {_fmt(r['acquisition_time_s'], 1)} | "
                    f"{_fmt(r['cross_track_after_acquisition_max_m'])} | {_fmt(r['cross_track_steady_max_m'])} | "
                    f"{_fmt(r['max_position_deviation_steady_m'])} | {_violations(r)} | "
                    f"{_fmt(r['containment_lowest'])} | {_fmt(tube)} | {_fmt(r['qp_failures'])} | "
                    f"{_fmt(r['fallbacks'])} | {diverged} |")
    return "\n".join(lines)


def degradation(results: dict[str, Any]) -> str:
    """Markdown: per case and controller, the worst over the scenarios (the largest cross-track and
    deviation, the summed violations, QP failures and fallbacks, the lowest containment, the
    divergences and exceptions)."""
    lines = [
        "| case | controller | runs | cross-track after acq. max (m) | steady cross-track max (m) "
        "| steady max deviation (m) | tube-mode violations s/i/r | state after box entry | containment (lowest) "
        "| handed back | QP failures | fallbacks | diverged | raised |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    labels: list[str] = []
    for runs in results["runs"].values():
        labels += [label for label in runs if label not in labels]

    def worst(values: list[Any], pick: Any = max) -> float | None:
        present = [float(v) for v in values if v is not None]
        return pick(present) if present else None

    for label in labels:
        for controller in CONTROLLERS:
            rows = [runs[label][controller] for runs in results["runs"].values()
                    if controller in runs.get(label, {})]
            if not rows:
                continue
            done = [r for r in rows if "exception" not in r]
            counts = [r["constraint_violations"] for r in done if r.get("constraint_violations")]
            violations = ("–" if not counts else
                          "/".join(str(sum(c.get(k, 0) for c in counts)) for k in ("state", "input", "rate")))
            after = [(r.get("violations_after_box_entry") or {}).get("state") for r in done]
            after_sum = None if all(v is None for v in after) else sum(v or 0 for v in after)
            diverged = sum(r["diverged"] for r in done)
            lines.append(
                f"| {label} | {controller} | {len(rows)} | "
                f"{_fmt(worst([r['cross_track_after_acquisition_max_m'] for r in done]))} | "
                f"{_fmt(worst([r['cross_track_steady_max_m'] for r in done]))} | "
                f"{_fmt(worst([r['max_position_deviation_steady_m'] for r in done]))} | {violations} | "
                f"{_fmt(after_sum)} | {_fmt(worst([r['containment_lowest'] for r in done], min))} | "
                f"{_hand_backs(controller, done)} | {sum(r['qp_failures'] or 0 for r in done)} | "
                f"{sum(r['fallbacks'] or 0 for r in done)} | "
                f"{'**' + str(diverged) + '**' if diverged else 0} | {len(rows) - len(done)} |")
    return "\n".join(lines)


def _hand_backs(controller: str, runs: list[dict[str, Any]]) -> str:
    """How many of the runs handed their tube back to the start-up OCP (``tube_hand_back``), and the
    earliest time; ``–`` for controllers without a tube (and for runs from before the hand-back)."""
    if controller not in ("rtmpc", "atmpc") or not any("tube_hand_back" in r for r in runs):
        return "–"
    times = [r["tube_hand_back"]["time_s"] for r in runs if r.get("tube_hand_back")]
    return f"{len(times)} (from {min(times):.1f} s)" if times else "0"


def summary(results: dict[str, Any]) -> str:
    """Counts over every run: exceptions, divergences, design changes."""
    runs = [r for by_case in results["runs"].values() for by_c in by_case.values() for r in by_c.values()]
    exceptions = sum("exception" in r for r in runs)
    done = [r for r in runs if "exception" not in r]
    diverged = sum(r["diverged"] for r in done)
    changed = sum(not r["design_key_unchanged"] for r in done)
    return (f"{len(runs)} runs: {exceptions} raised, {diverged} diverged, {changed} with a design other than the "
            f"scenario's own; QP failures {sum(r['qp_failures'] or 0 for r in done)}, fallbacks "
            f"{sum(r['fallbacks'] or 0 for r in done)} in all.")


def report(results: dict[str, Any]) -> str:
    """The summary line, the degradation table (worst over the scenarios) and the table of every run."""
    return (summary(results) + "\n\nWorst over the scenarios:\n\n" + degradation(results)
            + "\n\nEvery run:\n\n" + table(results))


def _parse_multiples(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or any(not (math.isfinite(v) and v >= 0) for v in values):
        raise SystemExit(f"error: --multiples: comma-separated numbers >= 0, got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default=None, help="comma-separated (default: the default suite's)")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated (default: all four)")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (default 60)")
    parser.add_argument("--multiples", default="1,1.5,2,3", help="multiples of the certified disturbance")
    parser.add_argument("--delta-factor", type=float, default=1.5,
                        help="plant delta_CD = +-factor x the design's delta-bar at 1x (0: no delta_CD cases)")
    parser.add_argument("--workers", type=int, default=1, help="parallel runs (processes)")
    parser.add_argument("--out", type=Path, default=Path("results/beyond_the_bound"))
    parser.add_argument("--table", type=Path, default=None, help="print the table of a stored JSON and exit")
    args = parser.parse_args(argv)
    if args.table is not None:
        results = json.loads(args.table.read_text())
        print(report(results))
        return 0
    multiples = _parse_multiples(args.multiples)
    controllers = [c for c in args.controllers.split(",") if c]
    if not controllers or any(c not in CONTROLLERS for c in controllers):
        print(f"error: --controllers: choose from {', '.join(CONTROLLERS)}, got {args.controllers!r}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.duration) and args.duration > 0) or args.workers < 1:
        print("error: --duration must be > 0 and --workers >= 1", file=sys.stderr)
        return 2
    scenarios = args.scenarios.split(",") if args.scenarios else suite_scenarios()
    path = args.out / "beyond_the_bound.json"
    results: dict[str, Any] = {"runs": {}, "designs": {}}
    if path.exists():
        results = json.loads(path.read_text())
    results.update({"duration_s": args.duration, "multiples": multiples, "delta_factor": args.delta_factor,
                    "end_window_s": END_WINDOW_S})
    tasks = []
    for name in scenarios:
        design = results["designs"].get(name) or design_of(name)
        results["designs"][name] = design
        for label, overrides in cases(design, multiples, args.delta_factor or None):
            for controller in controllers:
                if controller not in results["runs"].get(name, {}).get(label, {}):
                    tasks.append((name, label, overrides, controller, design["key"]))
    start = time.perf_counter()

    def record(task: tuple, figures: dict[str, Any]) -> None:
        name, label, _, controller, _ = task
        results["runs"].setdefault(name, {}).setdefault(label, {})[controller] = figures
        if "exception" in figures:
            print(f"\n{name} / {label} / {controller} raised:\n{figures['traceback']}", file=sys.stderr, flush=True)
        args.out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, indent=1))

    with tqdm(total=len(tasks), desc="beyond the bound", unit="run") as bar:
        if args.workers == 1:
            for task in tasks:
                bar.set_postfix_str(f"{task[0]} {task[1]} {task[3]}")
                record(task, run_one(task[0], task[2], task[3], args.duration, task[4]))
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=args.workers) as pool:
                futures = {pool.submit(run_one, t[0], t[2], t[3], args.duration, t[4]): t for t in tasks}
                for future in as_completed(futures):
                    record(futures[future], future.result())
                    bar.update()
    results["wall_time_s"] = results.get("wall_time_s", 0.0) + (time.perf_counter() - start)
    path.write_text(json.dumps(results, indent=1))
    text = report(results)
    (args.out / "beyond_the_bound.md").write_text(text + "\n")
    print(text)
    raised = any("exception" in r for c in results["runs"].values() for by in c.values() for r in by.values())
    return 1 if raised else 0


if __name__ == "__main__":
    raise SystemExit(main())
