"""``auv-drake bench``: controller timing on the closed-loop paper scenario (``docs/performance.md``).

For each controller the scenario runs through :func:`auv_drake.simulation.simulate` with the
synthesis of :func:`auv_drake.synthesis.certified_scenario.resolve_synthesis`. Every figure is read from the
controller's :class:`~auv_drake.control.statistics.Statistics` (``PathTrackingController.stats``,
reset by the systems at initialization): nothing is wrapped or patched. Reported per control step:

- ``step_time_ms``: the project's figure (``PathTrackingController.statistics``: the guidance
  system's step including its port evaluation and memory, plus ``TubeController.step``) —
  median/p99/max;
- ``breakdown_ms``: guidance (system step), trigger, per channel the OCP update (linearise,
  condense, bounds, cost, rows) and solve (the solver chain), the guidance's own update (everything
  but its solver chain) and solve, the tube glue (the tube step less its
  channel calls), and the mean Drake framework overhead per step (wall time less the open-loop
  plant run less the controller);
- ``realtime_factor``: simulated time / wall time of the whole run;
- ``cvxpy_ratio``: median per-step time of the cvxpy reference (:mod:`.cvxpy_reference`) over
  ours, both replaying the same recorded calls from the same memories, in the same run. The
  channel calls are recorded by the statistics object (:meth:`Statistics.record_calls
  <auv_drake.control.statistics.Statistics.record_calls>`); the LMPC calls are rebuilt from the
  logged poses and the reference path by re-running the LMPC from its initial memory (it is a
  deterministic function of memory and inputs).

Plus a scaling table: step time against the channel horizon (N = 5, 9, 20, 40) and against the
number of control steps (1 000, 10 000).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["PAPER_TABLE_6", "instrument", "replay_against_cvxpy", "run_bench", "machine_info", "format_report"]

PAPER_TABLE_6 = {"mpc": (7.27, 7.25), "rtmpc": (7.34, 7.88), "atmpc": (10.25, 11.35)}  # mean, max (ms)


def _stats(values_s) -> dict[str, float | None]:
    v = np.asarray(values_s, float) * 1e3
    if v.size == 0:
        return {"mean": None, "median": None, "p99": None, "max": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max())}


def machine_info() -> dict[str, Any]:
    """CPU model, cores, load, Python, Drake and numpy versions."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import pydrake

    try:
        load = os.getloadavg()
    except OSError:
        load = None
    try:
        import cvxpy

        cvx = cvxpy.__version__
    except ImportError:
        cvx = None
    return {"cpu": cpu, "cores": os.cpu_count(), "load_average": load, "python": platform.python_version(),
            "drake": _drake_version(pydrake), "numpy": np.__version__, "cvxpy": cvx,
            "platform": platform.platform()}


def _drake_version(pydrake) -> str:
    try:
        from importlib.metadata import version

        return version("drake")
    except Exception:  # noqa: BLE001 - a source build has no distribution metadata
        return getattr(pydrake, "__version__", "unknown")


# ---------------------------------------------------------------------------- recording
class Recorder:
    """The OCP calls of one run, per control step: ``{"lmpc": [...], "surge": [...], ...}``.

    Each call is ``(memory, args, kwargs, None)``. Channel calls come from the controller's
    statistics (recording switched on by :func:`instrument`); LMPC calls are rebuilt after the run
    by :meth:`add_lmpc_calls`.
    """

    def __init__(self, built) -> None:
        self.built = built
        self.tube = built.controller.tube_mpc.controller
        self.stats = built.controller.stats
        self.calls: list[dict[str, list]] = []

    def collect(self, log) -> None:
        """Group the recorded channel calls by step and rebuild the LMPC calls from ``log``."""
        steps: list[dict[str, list]] = []
        for entry in self.stats.calls or ():
            if entry[0] == "step":
                steps.append({})
            elif steps:
                name, mem, a, k = entry
                steps[-1].setdefault(name, []).append((mem, a, k, None))
        self.calls = steps
        self.add_lmpc_calls(log)

    def add_lmpc_calls(self, log) -> None:
        """The LMPC call of every step, from its initial memory, the logged poses and the reference."""
        from auv_drake.control.guidance.lmpc import LmpcGuidance

        system = self.built.controller.guidance
        guidance = system.guidance
        if not isinstance(guidance, LmpcGuidance):
            return  # another guidance law: no cvxpy twin
        context = system.CreateDefaultContext()
        memory = context.get_discrete_state(0).get_value().copy()
        reference = self.built.reference
        period = self.built.scenario.simulation.control_period_s
        for k, step in enumerate(self.calls):
            t = k * period
            preview = reference.preview(t)
            args = (t, log.state[k, :5].copy(), preview[:, :5].copy(), preview[:, 5].copy())
            step["lmpc"] = [(memory.copy(), args, {}, None)]
            guidance.set_memory(memory)
            guidance.step(*args)
            memory = guidance.get_memory()


def instrument(built, record: bool = True) -> Recorder:
    """Switch on call recording in the controller of ``built`` (a :class:`~auv_drake.simulation.BuiltDiagram`)."""
    built.controller.stats.record_calls(record)
    return Recorder(built)


# ---------------------------------------------------------------------------- cvxpy replay
def replay_against_cvxpy(recorder: Recorder, scenario, synthesis, max_steps: int = 200,
                         solver: str = "CLARABEL") -> dict[str, Any]:
    """Replay recorded control steps through fresh fast objects and their cvxpy twins.

    Each recorded call is run from its recorded memory by our object and by the cvxpy reference
    (interleaved, same process); a step's time is the sum over its LMPC and channel calls.
    Returns medians, the ratio and the largest first-input difference.
    """
    from auv_drake.bench.cvxpy_reference import CvxpyChannelOcp, CvxpyLmpc
    from auv_drake.control.guidance.lmpc import LmpcGuidance
    from auv_drake.control.tube.channel_ocp import ChannelOcp
    from auv_drake.model.vehicle import load_vehicle

    period = scenario.simulation.control_period_s
    vehicle = load_vehicle(scenario.vehicle.data)
    fast = {"lmpc": LmpcGuidance(scenario.guidance, period)} if any("lmpc" in s for s in recorder.calls) else {}
    for c in recorder.tube.ocps:
        fast[c] = ChannelOcp(c, vehicle, synthesis.channel(c), getattr(scenario.controllers, c), period)
    ref = {"lmpc": CvxpyLmpc(fast["lmpc"], solver)} if "lmpc" in fast else {}
    for c in recorder.tube.ocps:
        ref[c] = CvxpyChannelOcp(fast[c], solver)
    steps = [s for s in recorder.calls if s]
    stride = max(1, len(steps) // max_steps)
    chosen = steps[::stride][:max_steps]
    worst = {k: 0.0 for k in fast}
    skipped = 0  # calls our OCP declared infeasible (e.g. deferred-engagement trials): not compared
    lmpc_solvers: list[str] = []

    def run(objects, is_ref):
        """One pass over the chosen steps (the first one twice: cvxpy compiles on its first solve)."""
        times, outputs = [], []
        for j, step in enumerate([chosen[0], *chosen]):
            total, outs = 0.0, []
            for name, calls in step.items():
                for mem, a, k, _recorded in calls:
                    fast[name].set_memory(mem)
                    obj = objects[name]
                    t0 = time.perf_counter()
                    if name == "lmpc":
                        out = obj.step(*a, **k)
                        ok = True if is_ref else obj.last_result.success
                        if not is_ref:
                            lmpc_solvers.append(obj.last_result.solver)
                    elif is_ref:
                        out, ok = obj.solve(*a, **k)
                    else:
                        sol = obj.solve(*a, **k)
                        out, ok = sol.u0, sol.success
                    total += time.perf_counter() - t0
                    outs.append((name, np.asarray(out, float), ok))
            if j:
                times.append(total)
                outputs.append(outs)
        return times, outputs

    # two passes on the same recorded calls, ours then cvxpy (interleaving them per call would
    # charge each with the other's cache misses)
    ours, out_o = run(fast, False)
    theirs, out_r = run(ref, True)
    for step_o, step_r in zip(out_o, out_r):
        for (name, mine, ok), (_, other, _) in zip(step_o, step_r):
            diff = float(np.max(np.abs(mine - other)))
            if not ok:
                skipped += 1
            elif np.isfinite(diff):
                worst[name] = max(worst[name], diff)
    med_o, med_r = float(np.median(ours)), float(np.median(theirs))
    return {"steps": len(ours), "ours_median_ms": med_o * 1e3, "cvxpy_median_ms": med_r * 1e3,
            "ours_p99_ms": float(np.percentile(ours, 99)) * 1e3, "cvxpy_p99_ms": float(np.percentile(theirs, 99)) * 1e3,
            "ratio": med_r / med_o, "solver": solver, "max_first_input_difference": worst,
            "not_compared_infeasible_calls": skipped,
            "lmpc_warm_start_hit_rate": (lmpc_solvers.count("active_set") / len(lmpc_solvers) if lmpc_solvers
                                         else None)}


# ---------------------------------------------------------------------------- runs
def _run_one(scenario, synthesis, controller: str, steps: int, record: bool) -> tuple[dict, Recorder]:
    from auv_drake.simulation import build_diagram, simulate

    built = build_diagram(scenario, controller, synthesis=synthesis)
    rec = instrument(built, record)
    duration = steps * scenario.simulation.control_period_s
    log = simulate(scenario, controller, duration, built=built)
    if record:
        rec.collect(log)
    stats = log.controller_stats
    samples, counts = built.controller.stats.samples, built.controller.stats.counts
    tube = np.asarray(samples["tube.step"], float)
    channel_steps = [np.asarray(samples[f"{c}.step"], float) for c in rec.tube.ocps]
    breakdown = {
        "lmpc": _stats(samples["guidance.step"]),
        "guidance": {part: _stats(samples[f"guidance.{part}"]) for part in ("update", "solve")},
        "trigger": _stats(samples["trigger.step"]),
        "tube_step": _stats(tube),
        **{c: {part: _stats(samples[f"{c}.{part}"]) for part in ("update", "solve", "total")} for c in rec.tube.ocps},
    }
    if tube.size and all(v.size == tube.size for v in channel_steps):
        breakdown["tube_glue"] = _stats(tube - sum(channel_steps))
    warm = {c: (counts[f"{c}.warm_hits"] / counts[f"{c}.solves"] if counts[f"{c}.solves"] else None)
            for c in rec.tube.ocps}
    result = {
        "step_time_ms": stats["step_time_ms"],
        "realtime_factor": duration / log.wall_time_s,
        "wall_time_s": log.wall_time_s,
        "control_steps": int(tube.size),
        "breakdown_ms": breakdown,
        "warm_start_hit_rate": warm,
        "qp_failures": stats["qp_failures"],
        "fallbacks": stats["fallbacks"],
    }
    return result, rec


def _open_loop_wall(scenario, steps: int) -> float:
    from auv_drake.simulation import simulate

    return simulate(scenario, "open-loop", steps * scenario.simulation.control_period_s).wall_time_s


def run_bench(scenario_name: str = "paper", steps: int = 2000, controllers=("mpc", "rtmpc", "atmpc"),
              cvxpy: bool = True, cvxpy_steps: int = 200, scaling: bool = True, scaling_steps: int = 400,
              long_steps=(1000, 10000), horizons=(5, 9, 20, 40), progress=print) -> dict[str, Any]:
    """Run the benchmark; returns the JSON-ready report (see the module docstring)."""
    import warnings

    from auv_drake.scenario import load_scenario
    from auv_drake.synthesis.certified_scenario import resolve_synthesis

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenario, synthesis = resolve_synthesis(load_scenario(scenario_name))
    report: dict[str, Any] = {"scenario": scenario.name, "steps": steps, "machine": machine_info(),
                              "controllers": {}, "cvxpy_ratio": {}, "cvxpy": {},
                              "paper_table6_ms": {k: {"mean": v[0], "max": v[1]} for k, v in PAPER_TABLE_6.items()}}
    open_wall = _open_loop_wall(scenario, steps)
    report["open_loop_wall_time_s"] = open_wall
    for name in controllers:
        progress(f"bench: {name}, {steps} control steps")
        result, _ = _run_one(scenario, synthesis, name, steps, record=False)  # timing run: no recording
        per_step_framework = (result["wall_time_s"] - open_wall) / max(1, result["control_steps"]) \
            - result["step_time_ms"]["mean"] * 1e-3
        result["breakdown_ms"]["drake_framework_mean"] = per_step_framework * 1e3
        report["controllers"][name] = result
        if cvxpy:  # a second run records every OCP call with its memory, then both replay them
            progress(f"bench: {name}, cvxpy replay of {cvxpy_steps} recorded steps")
            _, rec = _run_one(scenario, synthesis, name, steps, record=True)
            cv = replay_against_cvxpy(rec, scenario, synthesis, cvxpy_steps)
            report["cvxpy"][name] = cv
            report["cvxpy_ratio"][name] = cv["ratio"]
            result["warm_start_hit_rate"]["lmpc"] = cv["lmpc_warm_start_hit_rate"]
    if scaling:
        rows = []
        for N in horizons:
            progress(f"bench: scaling, channel horizon N = {N}")
            ctl = scenario.controllers
            cfg = dataclasses.replace(ctl, surge=dataclasses.replace(ctl.surge, horizon=N),
                                      heading=dataclasses.replace(ctl.heading, horizon=N),
                                      depth=dataclasses.replace(ctl.depth, horizon=N))
            sc_n = dataclasses.replace(scenario, controllers=cfg)
            r, _ = _run_one(sc_n, synthesis, "atmpc", scaling_steps, record=False)
            rows.append({"horizon": N, **{k: r["step_time_ms"][k] for k in ("median", "p99", "max")},
                         "fallbacks": r["fallbacks"], "realtime_factor": r["realtime_factor"]})
        long_rows = []
        for n_steps in long_steps:
            progress(f"bench: scaling, {n_steps} control steps")
            r, _ = _run_one(scenario, synthesis, "atmpc", n_steps, record=False)
            long_rows.append({"control_steps": n_steps, **{k: r["step_time_ms"][k] for k in ("median", "p99", "max")},
                              "wall_per_step_ms": r["wall_time_s"] / n_steps * 1e3,
                              "realtime_factor": r["realtime_factor"]})
        report["scaling"] = {"controller": "atmpc", "horizon": rows, "control_steps": long_rows}
    return report


def _f(v, d=3) -> str:
    return "–" if v is None else f"{v:.{d}f}"


def format_report(report: dict[str, Any]) -> str:
    """The printed tables (Table 6 analogue beside the paper's, breakdown, cvxpy, scaling)."""
    m = report["machine"]
    lines = [f"auv-drake bench — scenario {report['scenario']}, {report['steps']} control steps per controller",
             f"machine: {m['cpu']}, {m['cores']} cores, load {m['load_average']}, Python {m['python']}, "
             f"Drake {m['drake']}", "",
             "controller | median ms | p99 ms | max ms | mean ms | paper mean | paper max | real-time × | "
             "cvxpy median ms | cvxpy/ours",
             "---|---|---|---|---|---|---|---|---|---"]
    for name, r in report["controllers"].items():
        st = r["step_time_ms"]
        paper = PAPER_TABLE_6.get(name, (None, None))
        cv = report["cvxpy"].get(name, {})
        lines.append(f"{name} | {_f(st['median'])} | {_f(st['p99'])} | {_f(st['max'])} | {_f(st['mean'])} | "
                     f"{_f(paper[0], 2)} | {_f(paper[1], 2)} | {_f(r['realtime_factor'], 1)} | "
                     f"{_f(cv.get('cvxpy_median_ms'))} | {_f(cv.get('ratio'), 1)}")
    lines += ["", "breakdown (medians, ms): guidance | trigger | surge upd/solve | heading upd/solve | "
              "depth upd/solve | tube glue | framework mean | warm-start hits (lmpc/surge/heading/depth)"]
    for name, r in report["controllers"].items():
        b = r["breakdown_ms"]
        ch = " | ".join(f"{_f(b[c]['update']['median'])}/{_f(b[c]['solve']['median'])}"
                        for c in ("surge", "heading", "depth"))
        w = r["warm_start_hit_rate"]
        lines.append(f"{name}: {_f(b['lmpc']['median'])} | "
                     f"{_f(b['trigger']['median'])} | {ch} | {_f(b.get('tube_glue', {}).get('median'))} | "
                     f"{_f(b['drake_framework_mean'])} | "
                     + "/".join(_f(w.get(k), 3) for k in ("lmpc", "surge", "heading", "depth")))
    if "scaling" in report:
        lines += ["", "scaling (atmpc): channel horizon N | median | p99 | max | fallbacks"]
        for row in report["scaling"]["horizon"]:
            lines.append(f"N = {row['horizon']} | {_f(row['median'])} | {_f(row['p99'])} | {_f(row['max'])} | "
                         f"{row['fallbacks']}")
        lines += ["control steps | median | p99 | max | wall per step ms | real-time ×"]
        for row in report["scaling"]["control_steps"]:
            lines.append(f"{row['control_steps']} | {_f(row['median'])} | {_f(row['p99'])} | {_f(row['max'])} | "
                         f"{_f(row['wall_per_step_ms'])} | {_f(row['realtime_factor'], 1)}")
    return "\n".join(lines) + "\n"


def write_report(report: dict[str, Any], path: str | Path) -> None:
    from auv_drake.analysis.json_io import write_json

    write_json(Path(path), report)


def _json_ready(report):  # pragma: no cover - convenience for notebooks
    return json.loads(json.dumps(report, default=float))
