"""The falsifier's driver: CMA-ES over the admissible set, evaluations in parallel, the outputs.

One evaluation is one closed-loop simulation of the scenario :meth:`SearchSpace.scenario_for`
maps the search vector to, with the controller built on the **nominal design** (the offline
synthesis of the nominal scenario, passed as ``synthesis=``): the certificate is a claim of that
design over its admissible set (``docs/design.md`` §11), so every evaluation faces the same tubes
while the disturbance, ``δ_CD``, the current and the release vary. The objective is the smallest
normalised margin (:func:`auv_drake.falsification.objective.run_margins`), minimised by CMA-ES
(``cma``) on the normalised box ``[0, 1]^d`` with box bounds; reproducible: the start point comes
from ``numpy.random.default_rng(seed)`` and CMA-ES is seeded with ``seed + 1`` (``cma`` reads a
seed of 0 as "from the clock"); the simulations are deterministic, so the same seed, budget and
population size give the same evaluations in the same order whatever the number of workers.

A scenario YAML cannot carry a design: ``auv-drake compare --scenario worst.yaml`` re-synthesises
the tubes for the YAML's own disturbance amplitudes, ``|δ_CD|`` and current. The driver therefore
checks the worst case twice after the search: *replay* (the YAML reloaded, the nominal design:
must reproduce the evaluation exactly) and *rerun* (the YAML as ``compare`` runs it, its own
synthesis), and writes both to ``falsify.md``.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from auv_drake.analysis.json_io import json_text, write_json
from auv_drake.falsification.objective import (
    DIVERGED_MARGIN,
    ROW_KINDS,
    TUBE_CONTROLLERS,
    VIOLATION_TOLERANCE,
    run_margins,
)
from auv_drake.falsification.space import SearchBounds, SearchSpace, search_space
from auv_drake.scenario import Scenario

__all__ = ["FALSIFY_CONTROLLERS", "FalsifyConfig", "FalsifyResult", "evaluate_scenario", "run_falsification",
           "search_worst", "write_scenario_yaml"]

FALSIFY_CONTROLLERS = ("mpc", "rtmpc", "atmpc", "ilos-pid")
_SYNTHESIS_CONTROLLERS = ("mpc", "rtmpc", "atmpc")


@dataclass(frozen=True)
class FalsifyConfig:
    """One falsification run (``auv-drake falsify``).

    Parameters
    ----------
    scenario
        Name or YAML path of the nominal scenario (the design's).
    controller
        One of :data:`FALSIFY_CONTROLLERS`.
    budget
        Number of evaluations (simulations).
    seed
        Seed of the start point and of CMA-ES.
    duration_s
        Simulated seconds per evaluation (``None``: the scenario's).
    out
        Output folder (``None``: ``results/falsify/<scenario>-<controller>``).
    workers
        Parallel worker processes (1: in this process).
    bounds
        Frequency range and release box.
    popsize
        CMA-ES population (``None``: ``cma``'s default ``4 + ⌊3 ln d⌋``).
    sigma0
        CMA-ES initial step size on the normalised box.
    objective
        The row kinds the searched margin is taken over (:data:`~auv_drake.falsification.objective.ROW_KINDS`;
        default all); every row's margin is recorded either way.
    check_worst
        Replay and rerun the worst case after the search (two more simulations).
    progress
        A tqdm bar on stderr.
    """

    scenario: str = "paper"
    controller: str = "rtmpc"
    budget: int = 24
    seed: int = 0
    duration_s: float | None = None
    out: str | None = None
    workers: int = 1
    bounds: SearchBounds = field(default_factory=SearchBounds)
    popsize: int | None = None
    sigma0: float = 0.3
    objective: tuple[str, ...] = ROW_KINDS
    check_worst: bool = True
    progress: bool = True


@dataclass(frozen=True)
class FalsifyResult:
    """What :func:`run_falsification` found and wrote."""

    out: Path
    space: SearchSpace
    evaluations: tuple[dict[str, Any], ...]
    worst: dict[str, Any]
    worst_scenario: Scenario
    wall_time_s: float
    checks: dict[str, Any]


def evaluate_scenario(scenario: Scenario, controller: str, design: Any, duration_s: float,
                      certified: dict[str, float] | None = None, kinds: tuple[str, ...] = ROW_KINDS
                      ) -> dict[str, Any]:
    """Simulate ``scenario`` with ``controller`` on the design ``design`` and return its margins.

    Returns :func:`~auv_drake.falsification.objective.run_margins` plus ``wall_time_s``, and, from
    :func:`auv_drake.metrics.compute_metrics`, the tube-mode ``constraint_violations``,
    ``tube_containment`` and certificate ``preconditions`` when they apply, and the
    ``path_following`` block when the metrics provide one. A simulation that raises is recorded
    with ``error`` and the margin :data:`~auv_drake.falsification.objective.DIVERGED_MARGIN`.
    """
    from auv_drake.metrics import run_metrics
    from auv_drake.simulation import simulate

    start = time.perf_counter()
    options = {"synthesis": design} if controller in _SYNTHESIS_CONTROLLERS else {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            log = simulate(scenario, controller, duration_s, **options)
            record = run_margins(log, scenario, design, certified, kinds)
            metrics = run_metrics(log, scenario, design)
    except Exception as error:  # noqa: BLE001 - a failed run is a result of the search, recorded
        return {"margin": DIVERGED_MARGIN, "violation": -DIVERGED_MARGIN, "worst": {"channel": "all", "row": "error",
                "time_s": None}, "error": f"{type(error).__name__}: {error}",
                "wall_time_s": time.perf_counter() - start}
    record["wall_time_s"] = time.perf_counter() - start
    for key, section in (("constraint_violations", metrics.constraint_violations),
                         ("tube_containment", metrics.tube_containment),
                         ("path_following", metrics.path_following)):
        if section is not None:
            record[key] = section.to_json_dict()
    if metrics.certificate is not None:
        pre = metrics.certificate.preconditions.to_json_dict()
        pre.pop("note", None)
        record["preconditions"] = pre
    return record


# ----------------------------------------------------------------------------------------------
# worker side
_WORKER: dict[str, Any] = {}


def _init_worker(space: SearchSpace, controller: str, design: Any, duration_s: float,
                 kinds: tuple[str, ...] = ROW_KINDS) -> None:
    _WORKER.update(space=space, controller=controller, design=design, duration=duration_s, kinds=kinds)


def _evaluate_vector(x: list[float]) -> dict[str, Any]:
    space: SearchSpace = _WORKER["space"]
    scenario = space.scenario_for(np.asarray(x))
    return evaluate_scenario(scenario, _WORKER["controller"], _WORKER["design"], _WORKER["duration"],
                             space.certified_fractions, _WORKER["kinds"])


def search_worst(space: SearchSpace, controller: str, design: Any, budget: int, seed: int, duration_s: float, *,
                 workers: int = 1, popsize: int | None = None, sigma0: float = 0.3, progress: bool = False,
                 label: str = "", kinds: tuple[str, ...] = ROW_KINDS) -> tuple[list[dict[str, Any]], int | None]:
    """CMA-ES on ``[0, 1]^d`` minimising the margin of ``controller`` on the design ``design``.

    Parameters
    ----------
    space
        The search space (:func:`~auv_drake.falsification.space.search_space`).
    controller, design
        What is falsified: the controller and the synthesis it runs on (the design the space was
        read from, or a deliberately different one in a negative control).
    budget, seed, duration_s
        Evaluations, seed (start point ``default_rng(seed)``, CMA-ES seed ``seed + 1``), seconds per run.
    workers
        Worker processes (``spawn``); 1 evaluates in this process. One generation is evaluated at a
        time, in parallel; the order of the results does not depend on the number of workers.
    popsize, sigma0
        CMA-ES population (``None``: ``cma``'s default) and initial step size.
    progress, label
        A tqdm bar on stderr, and its label.
    kinds
        The row kinds the minimised margin is taken over.

    Returns
    -------
    evaluations
        One record per evaluation (``index``, ``generation``, ``x``, ``parameters`` and
        :func:`evaluate_scenario`'s record), in order.
    popsize
        The population size used (``None`` for an empty search space: one evaluation).
    """
    import cma

    rng = np.random.default_rng(seed)
    d = space.dimension
    evaluations: list[dict[str, Any]] = []
    executor = None
    if workers > 1:
        executor = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                       initializer=_init_worker,
                                       initargs=(space, controller, design, duration_s, kinds))
    else:
        _init_worker(space, controller, design, duration_s, kinds)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=budget, desc=f"falsify {label}", unit="eval", file=sys.stderr, leave=False)
    es = None
    if d > 0:
        options = {"bounds": [0.0, 1.0], "seed": int(seed) + 1, "verbose": -9, "maxfevals": int(budget)}
        if popsize is not None:
            options["popsize"] = int(popsize)
        es = cma.CMAEvolutionStrategy(rng.uniform(0.25, 0.75, d), float(sigma0), options)
    try:
        generation = 0
        while len(evaluations) < budget:
            population = ([np.clip(np.asarray(p, float), 0.0, 1.0) for p in es.ask()] if es is not None
                          else [np.zeros(0)])
            todo = population[: budget - len(evaluations)]
            vectors = [list(map(float, p)) for p in todo]
            results = executor.map(_evaluate_vector, vectors) if executor else map(_evaluate_vector, vectors)
            values = []
            for x, record in zip(vectors, results):
                entry = {"index": len(evaluations), "generation": generation, "x": x,
                         "parameters": space.parameters(np.asarray(x)), **record}
                evaluations.append(entry)
                values.append(entry["margin"] if entry["margin"] is not None else 1.0)
                if bar is not None:
                    known = [e["margin"] for e in evaluations if e["margin"] is not None]
                    bar.set_postfix_str(f"best margin {min(known) if known else float('nan'):.4f}")
                    bar.update(1)
            if es is not None and len(todo) == len(population):
                es.tell(population, values)
            generation += 1
            if es is None:
                break
    finally:
        if bar is not None:
            bar.close()
        if executor is not None:
            executor.shutdown()
    return evaluations, (es.popsize if es is not None else None)


# ----------------------------------------------------------------------------------------------
def write_scenario_yaml(scenario: Scenario, path: Path, header: str = "") -> None:
    """Write ``scenario`` as a YAML file that :func:`auv_drake.scenario.load_scenario` reloads equal."""
    import yaml

    text = yaml.safe_dump(scenario.to_dict(), sort_keys=False, default_flow_style=None, width=110)
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(comment + text)


def _default_out(scenario: str, controller: str) -> Path:
    return Path("results/falsify") / f"{Path(scenario).stem}-{controller}"


def run_falsification(config: FalsifyConfig) -> FalsifyResult:
    """Search the admissible set for the smallest margin and write the outputs.

    Writes into ``config.out``: ``evaluations.json`` (the search space and every evaluation:
    vector, parameters, margins per channel and row, cross-track), ``worst.yaml`` (the worst
    evaluated scenario), ``convergence.png`` (smallest margin so far against evaluations) and
    ``falsify.md`` (summary).

    Raises
    ------
    ConfigError
        Bad configuration values, naming the flag.
    """
    from auv_drake.config import ConfigError
    from auv_drake.scenario import load_scenario
    from auv_drake.synthesis.certified_scenario import resolve_synthesis

    if config.controller not in FALSIFY_CONTROLLERS:
        raise ConfigError(f"--controller: unknown {config.controller!r} (choose from {', '.join(FALSIFY_CONTROLLERS)})")
    if config.budget < 1:
        raise ConfigError(f"--budget: must be at least 1, got {config.budget}")
    if config.workers < 1:
        raise ConfigError(f"--workers: must be at least 1, got {config.workers}")
    if config.seed < 0:
        raise ConfigError(f"--seed: must be non-negative, got {config.seed}")
    bad = [k for k in config.objective if k not in ROW_KINDS]
    if bad or not config.objective:
        raise ConfigError(f"--objective: expected a comma-separated subset of {','.join(ROW_KINDS)}, got "
                          f"{','.join(config.objective)!r}")
    if set(config.objective) == {"tube"} and config.controller not in TUBE_CONTROLLERS:
        raise ConfigError(f"--objective: tube margins exist for {', '.join(TUBE_CONTROLLERS)} only, "
                          f"not {config.controller}")
    if config.popsize is not None and config.popsize < 2:
        raise ConfigError(f"--popsize: must be at least 2, got {config.popsize}")
    nominal = load_scenario(config.scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nominal, design = resolve_synthesis(nominal)
    space = search_space(nominal, design, config.bounds)
    duration = float(config.duration_s or nominal.simulation.duration_s)
    out = Path(config.out) if config.out else _default_out(config.scenario, config.controller)
    out.mkdir(parents=True, exist_ok=True)

    start = time.perf_counter()
    evaluations, popsize = search_worst(space, config.controller, design, config.budget, config.seed, duration,
                                        workers=config.workers, popsize=config.popsize, sigma0=config.sigma0,
                                        progress=config.progress, label=f"{config.controller} on {nominal.name}",
                                        kinds=config.objective)
    wall = time.perf_counter() - start

    ranked = [e for e in evaluations if e["margin"] is not None]
    worst = min(ranked, key=lambda e: e["margin"]) if ranked else evaluations[0]
    worst_scenario = space.scenario_for(np.asarray(worst["x"]), name=f"{nominal.name}-worst-{config.controller}")
    command = (f"auv-drake falsify --scenario {config.scenario} --controller {config.controller} "
               f"--budget {config.budget} --seed {config.seed} --duration {duration:g} --workers {config.workers}"
               + (f" --popsize {config.popsize}" if config.popsize else "")
               + (f" --objective {','.join(config.objective)}" if tuple(config.objective) != ROW_KINDS else ""))
    header = (f"Worst case found by: {command}\n"
              f"evaluation {worst['index']}, margin {_fmt(worst['margin'])} ({_where(worst)}).\n"
              f"Rerun: auv-drake compare --scenario worst.yaml --duration {duration:g} "
              f"--controllers {config.controller}\n"
              "(compare re-synthesises the tubes for this file's own disturbance, |delta_cd| and current;\n"
              f" the search evaluated it on the design of '{config.scenario}', see falsify.md).")
    write_scenario_yaml(worst_scenario, out / "worst.yaml", header)

    checks: dict[str, Any] = {}
    if config.check_worst and ranked:
        reloaded = load_scenario(out / "worst.yaml")
        checks["yaml_reloads_equal"] = bool(reloaded == worst_scenario)
        replay = evaluate_scenario(reloaded, config.controller, design, duration, space.certified_fractions,
                                   config.objective)
        checks["replay_margin"] = replay["margin"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rerun_scenario, rerun_design = resolve_synthesis(reloaded)
        rerun = evaluate_scenario(rerun_scenario, config.controller, rerun_design, duration,
                                  {c: float(f) for c, f in rerun_design.certified_fractions().items()},
                                  config.objective)
        checks["rerun_margin"] = rerun["margin"]
        checks["rerun_worst"] = rerun.get("worst")
        checks["rerun_cross_track_max_m"] = rerun.get("cross_track_max_m")
        checks["rerun_certified_fractions"] = rerun_design.certified_fractions()

    data = {
        "command": command,
        "config": {"scenario": config.scenario, "controller": config.controller, "budget": config.budget,
                   "seed": config.seed, "duration_s": duration, "workers": config.workers,
                   "popsize": popsize, "sigma0": config.sigma0, "objective": list(config.objective)},
        "design": {"key": design.key, "certified_fractions": design.certified_fractions(),
                   "speed_cells": len(getattr(design, "speed_cells", ()))},
        "search_space": space.describe(),
        "objective": _OBJECTIVE_NOTE,
        "wall_time_s": wall,
        "worst_index": worst["index"],
        "checks": checks,
        "evaluations": evaluations,
    }
    write_json(out / "evaluations.json", data, indent=1)
    _convergence_plot(evaluations, out / "convergence.png", f"{config.controller} on {nominal.name}")
    result = FalsifyResult(out, space, tuple(evaluations), worst, worst_scenario, wall, checks)
    (out / "falsify.md").write_text(_summary(result, config, command, duration, data["config"]["popsize"]))
    return result


_OBJECTIVE_NOTE = (
    "margin = smallest normalised signed margin over the counted steps and the certified channels: state rows "
    "min(x-lo, hi-x)/half-width of the water-relative velocity, input 1-|cmd|/max, rate 1-|du|/max per step, and "
    "for rtmpc/atmpc the tube 1-z'Pz/gamma; counted steps: tube mode (rtmpc/atmpc), or from the first step "
    "with the water-relative surge speed in the certified speed range on (mpc, ilos-pid); negative = violated")


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "n/a"
    return f"{float(value):.{digits}f}"


def _where(entry: dict[str, Any]) -> str:
    w = entry.get("worst") or {}
    t = w.get("time_s")
    return f"{w.get('channel', '?')} {w.get('row', '?')}" + (f" at t = {t:.2f} s" if t is not None else "")


def _convergence_plot(evaluations: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    margins = np.array([e["margin"] if e["margin"] is not None else np.nan for e in evaluations], float)
    index = np.arange(1, len(margins) + 1)
    best = np.fmin.accumulate(np.where(np.isnan(margins), np.inf, margins))
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(index, margins, ".", color="0.6", label="evaluation")
    ax.step(index, np.where(np.isfinite(best), best, np.nan), where="post", color="C0", label="smallest so far")
    ax.axhline(0.0, color="C3", lw=0.8, ls="--", label="limit")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("margin (normalised)")
    ax.set_title(f"falsify: {title}")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _summary(result: FalsifyResult, config: FalsifyConfig, command: str, duration: float,
             popsize: int | None) -> str:
    space, worst, evals = result.space, result.worst, result.evaluations
    ran = [e for e in evals if "error" not in e]
    per_eval = np.mean([e["wall_time_s"] for e in evals]) if evals else float("nan")
    lines = [f"# Falsification: `{config.controller}` on `{space.scenario.name}`", "",
             f"Command: `{command}`", "",
             f"- Budget: {len(evals)} evaluations of {duration:g} s (CMA-ES, population {popsize}, seed "
             f"{config.seed}), {config.workers} worker(s); wall time {result.wall_time_s:.1f} s, "
             f"{per_eval:.1f} s of simulation per evaluation.",
             f"- Design: the offline synthesis of `{space.scenario.name}` (certified fractions "
             + ", ".join(f"{c} {f:.3f}" for c, f in space.certified_fractions.items()) + "); every evaluation uses it.",
             f"- Objective: {_OBJECTIVE_NOTE}; rows counted: {', '.join(config.objective)}.", "",
             "## Search space (exactly what the design covers)", "",
             "| coordinate | range | unit | note |", "|---|---|---|---|"]
    for c in space.coordinates:
        lines.append(f"| `{c.name}` | [{c.low:.4g}, {c.high:.4g}] | {c.unit} | {c.note} |")
    if space.fixed:
        lines += ["", "Fixed: " + "; ".join(space.fixed) + "."]
    lines += ["", "Waveforms: " + "; ".join(
        f"`{g.label}` rows {', '.join('XYZMN'[i] for i in g.rows)} ({g.structure})" for g in space.groups) + ".",
        "A `direction` channel's rows share one amplitude fraction, frequency and phase: the certificate covers "
        "their periodic part only on the segment along the scenario's amplitude vector (docs/design.md §8.1, §11).",
        "", "## Worst case found", ""]
    margin = worst.get("margin")
    lines.append(f"- Smallest margin **{_fmt(margin)}** ({_where(worst)}), evaluation {worst['index']}"
                 f"{'; error: ' + worst['error'] if 'error' in worst else ''}.")
    lines.append(f"- Largest cross-track error (t ≥ {space.scenario.simulation.tracking_phase_start_s:g} s): worst "
                 f"case {_fmt(worst.get('cross_track_max_m'))} m; over all evaluations "
                 f"{_fmt(max((e.get('cross_track_max_m') or 0.0) for e in ran) if ran else None)} m.")
    violated = [e for e in evals if e.get("margin") is not None and e["margin"] < -VIOLATION_TOLERANCE]
    lines.append(f"- Evaluations with a violation (margin < −1e-9): {len(violated)} of {len(evals)}; failed runs: "
                 f"{sum('error' in e for e in evals)}.")
    lines += ["", "Smallest margin per channel and row over all evaluations:", "",
              "| channel | row | smallest margin |", "|---|---|---|"]
    for channel in ("surge", "heading", "depth"):
        rows: dict[str, float] = {}
        for e in ran:
            for row, value in (e.get("channels", {}).get(channel, {}).get("rows", {}) or {}).items():
                if value is not None:
                    rows[row] = min(rows.get(row, np.inf), value)
        for row, value in rows.items():
            lines.append(f"| {channel} | {row} | {value:.4f} |")
    if "preconditions" in worst and config.controller in TUBE_CONTROLLERS:
        pre = json_text(worst["preconditions"], indent=None)
        lines += ["", f"Certificate preconditions on the worst case's tube steps: `{pre}`."]
    if config.controller in TUBE_CONTROLLERS and margin is not None:
        if margin < -VIOLATION_TOLERANCE:
            lines += ["", "**Defect**: a certified channel left its limits or its tube in tube mode "
                      f"({_where(worst)}); the scenario is `worst.yaml`."]
        else:
            lines += ["", "No violation found in the certified channels in tube mode within this budget."]
    lines += ["", "## Worst case parameters", "", "| coordinate | value |", "|---|---|"]
    lines += [f"| `{k}` | {v:.6g} |" for k, v in worst.get("parameters", {}).items()]
    checks = result.checks
    lines += ["", "## Reproduce", "",
              f"`worst.yaml` is the evaluated scenario (`load_scenario` reloads it equal: "
              f"{checks.get('yaml_reloads_equal', 'not checked')}).",
              f"- Replay on the design of `{config.scenario}` (what the search evaluated): margin "
              f"{_fmt(checks.get('replay_margin'))}.",
              f"- `auv-drake compare --scenario worst.yaml --duration {duration:g} --controllers {config.controller}`: "
              "compare re-synthesises the tubes for the file's own disturbance amplitudes, |δ_CD| and current "
              f"(certified fractions {checks.get('rerun_certified_fractions')}); margin "
              f"{_fmt(checks.get('rerun_margin'))}"
              + (f" ({checks['rerun_worst'].get('channel')} {checks['rerun_worst'].get('row')})"
                 if checks.get("rerun_worst") else "") + ".",
              "", "Files: `evaluations.json` (every evaluation), `worst.yaml`, `convergence.png`.", ""]
    return "\n".join(lines)


def default_workers() -> int:
    """Worker processes when ``--workers`` is not given: the CPU count, at most 2."""
    return max(1, min(os.cpu_count() or 1, 2))
