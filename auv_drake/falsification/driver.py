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

A scenario YAML cannot carry a design, but it can pin one: ``worst.yaml`` is
:meth:`SearchSpace.pinned_scenario_for` — the nominal scenario's design sections (``vehicle`` with
``δ̄`` written out as ``design_uncertainty``, ``disturbance``, ``estimator``, …) and the found plant
in the ``plant`` section (``plant.delta_cd``, ``plant.disturbance``: the evaluated ``τ_d`` and
current), so ``auv-drake compare --scenario worst.yaml`` synthesises the nominal design (the same
cache key) and reruns the found case. The driver checks it after the search: *replay* (the YAML
reloaded, the nominal design passed in) and *rerun* (the YAML as ``compare`` runs it, its own
synthesis, which must be the nominal design), both must reproduce the evaluation's margin, and
writes both to ``falsify.md``.

The search is in :mod:`auv_drake.falsification.search`, the outputs' formats in
:mod:`auv_drake.falsification.outputs`.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from auv_drake.analysis.json_io import write_json
from auv_drake.falsification.objective import ROW_KINDS, TUBE_CONTROLLERS
from auv_drake.falsification.outputs import (
    OBJECTIVE_NOTE,
    convergence_plot,
    summary_markdown,
    worst_yaml_header,
    write_scenario_yaml,
)
from auv_drake.falsification.search import evaluate_scenario, search_worst
from auv_drake.falsification.space import SearchBounds, SearchSpace, search_space
from auv_drake.scenario import Scenario

__all__ = ["FALSIFY_CONTROLLERS", "FalsifyConfig", "FalsifyResult", "run_falsification"]

FALSIFY_CONTROLLERS = ("mpc", "rtmpc", "atmpc", "ilos-pid")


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


def _default_out(scenario: str, controller: str) -> Path:
    return Path("results/falsify") / f"{Path(scenario).stem}-{controller}"


def _check_config(config: FalsifyConfig) -> None:
    """Raise :class:`~auv_drake.config.ConfigError` naming the flag of the first bad value of ``config``."""
    from auv_drake.config import ConfigError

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


def _search_command(config: FalsifyConfig, duration: float) -> str:
    """The ``auv-drake falsify`` command line that reproduces the search."""
    return (f"auv-drake falsify --scenario {config.scenario} --controller {config.controller} "
            f"--budget {config.budget} --seed {config.seed} --duration {duration:g} --workers {config.workers}"
            + (f" --popsize {config.popsize}" if config.popsize else "")
            + (f" --objective {','.join(config.objective)}" if tuple(config.objective) != ROW_KINDS else ""))


def _check_worst(config: FalsifyConfig, out: Path, worst_scenario: Scenario, design: Any, duration: float,
                 space: SearchSpace) -> dict[str, Any]:
    """Replay ``worst.yaml`` on the nominal design and rerun it as ``compare`` would (its own synthesis)."""
    from auv_drake.scenario import load_scenario
    from auv_drake.synthesis.certified_scenario import resolve_synthesis

    checks: dict[str, Any] = {}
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
    checks["rerun_design_is_nominal"] = bool(rerun_design.key == design.key)
    return checks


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
    from auv_drake.scenario import load_scenario
    from auv_drake.synthesis.certified_scenario import resolve_synthesis

    _check_config(config)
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
    worst_scenario = space.pinned_scenario_for(np.asarray(worst["x"]),
                                               name=f"{nominal.name}-worst-{config.controller}")
    command = _search_command(config, duration)
    write_scenario_yaml(worst_scenario, out / "worst.yaml", worst_yaml_header(command, worst, duration, config))
    checks: dict[str, Any] = {}
    if config.check_worst and ranked:
        checks = _check_worst(config, out, worst_scenario, design, duration, space)

    data = {
        "command": command,
        "config": {"scenario": config.scenario, "controller": config.controller, "budget": config.budget,
                   "seed": config.seed, "duration_s": duration, "workers": config.workers,
                   "popsize": popsize, "sigma0": config.sigma0, "objective": list(config.objective)},
        "design": {"key": design.key, "certified_fractions": design.certified_fractions(),
                   "speed_cells": len(getattr(design, "speed_cells", ()))},
        "search_space": space.describe(),
        "objective": OBJECTIVE_NOTE,
        "wall_time_s": wall,
        "worst_index": worst["index"],
        "checks": checks,
        "evaluations": evaluations,
    }
    write_json(out / "evaluations.json", data, indent=1)
    convergence_plot(evaluations, out / "convergence.png", f"{config.controller} on {nominal.name}")
    result = FalsifyResult(out, space, tuple(evaluations), worst, worst_scenario, wall, checks)
    (out / "falsify.md").write_text(summary_markdown(result, config, command, duration, data["config"]["popsize"]))
    return result


def default_workers() -> int:
    """Worker processes when ``--workers`` is not given: the CPU count, at most 2."""
    return max(1, min(os.cpu_count() or 1, 2))
