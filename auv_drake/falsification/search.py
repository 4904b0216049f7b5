"""The falsifier's search: one evaluation (a closed-loop run and its margins) and CMA-ES over them.

:func:`evaluate_scenario` simulates one scenario with the controller on a given design and
returns :func:`~auv_drake.falsification.objective.run_margins` with the metrics' certificate
blocks. :func:`search_worst` minimises that margin by CMA-ES (``cma``) on the normalised box
``[0, 1]^d`` of a :class:`~auv_drake.falsification.space.SearchSpace`, one generation at a time,
in this process or in ``spawn`` worker processes: the start point comes from
``numpy.random.default_rng(seed)`` and CMA-ES is seeded with ``seed + 1``, so the same seed,
budget and population size give the same evaluations in the same order whatever the number of
workers.
"""

from __future__ import annotations

import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

import numpy as np

from auv_drake.falsification.objective import DIVERGED_MARGIN, ROW_KINDS, margin_text, run_margins
from auv_drake.falsification.space import SearchSpace
from auv_drake.scenario import Scenario

__all__ = ["evaluate_scenario", "search_worst"]

_SYNTHESIS_CONTROLLERS = ("mpc", "rtmpc", "atmpc")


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



def _cma_strategy(rng: np.random.Generator, dimension: int, budget: int, seed: int, popsize: int | None,
                  sigma0: float) -> Any:
    """The CMA-ES strategy on ``[0, 1]^d`` from a start point drawn by ``rng`` (``None`` for ``d = 0``)."""
    import cma

    es = None
    if dimension > 0:
        options = {"bounds": [0.0, 1.0], "seed": int(seed) + 1, "verbose": -9, "maxfevals": int(budget)}
        if popsize is not None:
            options["popsize"] = int(popsize)
        es = cma.CMAEvolutionStrategy(rng.uniform(0.25, 0.75, dimension), float(sigma0), options)
    return es


def _start_workers(workers: int, space: SearchSpace, controller: str, design: Any, duration_s: float,
                   kinds: tuple[str, ...]) -> ProcessPoolExecutor | None:
    """``workers`` ``spawn`` processes set up for :func:`_evaluate_vector`, or ``None`` (set up in this process)."""
    executor = None
    if workers > 1:
        executor = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                       initializer=_init_worker,
                                       initargs=(space, controller, design, duration_s, kinds))
    else:
        _init_worker(space, controller, design, duration_s, kinds)
    return executor


def _evaluate_generation(todo: list[np.ndarray], generation: int, space: SearchSpace,
                         executor: ProcessPoolExecutor | None, evaluations: list[dict[str, Any]],
                         bar: Any) -> list[float]:
    """Evaluate one generation's vectors, append their records to ``evaluations`` in order and return
    the values CMA-ES is told (a margin of ``None`` counts as 1)."""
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
            bar.set_postfix_str(f"best margin {margin_text(min(known)) if known else 'n/a'}")
            bar.update(1)
    return values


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
    rng = np.random.default_rng(seed)
    es = _cma_strategy(rng, space.dimension, budget, seed, popsize, sigma0)
    evaluations: list[dict[str, Any]] = []
    executor = _start_workers(workers, space, controller, design, duration_s, kinds)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=budget, desc=f"falsify {label}", unit="eval", file=sys.stderr, leave=False)
    try:
        generation = 0
        while len(evaluations) < budget:
            population = ([np.clip(np.asarray(p, float), 0.0, 1.0) for p in es.ask()] if es is not None
                          else [np.zeros(0)])
            todo = population[: budget - len(evaluations)]
            values = _evaluate_generation(todo, generation, space, executor, evaluations, bar)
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
