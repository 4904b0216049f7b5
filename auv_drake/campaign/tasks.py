"""One campaign task: the plain data a worker needs (:class:`RunTask`), the run and its row.

:func:`make_tasks` lists every ``(run_id, controller)`` task of a campaign (sampled runs of one
scenario, or drawn missions with :func:`make_mission_tasks`) with its ``campaign.json`` manifest;
:func:`run_task` rebuilds the scenario from plain data plus the run's sampled overrides
(:mod:`auv_drake.campaign.sampling`), simulates, computes ``metrics.json`` and returns one flat row
(:func:`flatten_metrics`), never raising for a failing run.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from auv_drake.campaign.config import CampaignConfig, SanityBounds
from auv_drake.campaign.designs import SYNTHESIS_CONTROLLERS, MissionDesign, MissionPlan
from auv_drake.campaign.sampling import (
    certified_fractions,
    design_synthesis,
    disturbance_budget,
    sample_run,
)

__all__ = ["RunTask", "flatten_metrics", "make_mission_tasks", "make_tasks", "run_task"]


@dataclass(frozen=True)
class RunTask:
    """Everything one worker task needs, as plain picklable data."""

    run_id: int
    seed: int
    controller: str
    scale: float
    scenario_data: Mapping[str, Any]
    overrides: Mapping[str, Any]
    duration_s: float
    parameters: Mapping[str, Any]
    sanity: SanityBounds
    keep_strings: bool = False

    def base_row(self) -> dict[str, Any]:
        return {
            "run_id": self.run_id,
            "seed": self.seed,
            "controller": self.controller,
            "scale": float(self.scale),
            "status": "ok",
            "failure_kind": "",
            "error": "",
            "traceback": "",
            "scenario": str(self.scenario_data.get("name", "")),
            **self.parameters,
        }


def flatten_metrics(metrics: Mapping[str, Any], prefix: str = "", keep_strings: bool = False) -> dict[str, Any]:
    """``{"a": {"b": 1}}`` → ``{"a_b": 1}``; lists (``final_state``) and strings are skipped.

    ``None`` becomes NaN so the column stays numeric. ``keep_strings`` keeps the strings (the
    mission campaigns do, for figures such as a certificate's binding constraint).
    """
    flat: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten_metrics(value, f"{name}_", keep_strings))
        elif isinstance(value, str) and keep_strings:
            flat[name] = value
        elif isinstance(value, (list, tuple, str)):
            continue
        elif value is None:
            flat[name] = float("nan")
        elif isinstance(value, bool):
            flat[name] = value
        elif isinstance(value, (int, float)):
            flat[name] = value
        else:
            try:
                flat[name] = float(value)
            except (TypeError, ValueError):
                continue
    return flat


def _sanity_reason(log: Any, metrics: Mapping[str, Any], sanity: SanityBounds) -> str:
    import numpy as np

    stopped = metrics.get("simulation_stopped")
    if stopped:  # simulate ended the run where the integrator gave up on the diverging plant
        return f"simulation stopped at {stopped['time_s']:.3g} s: {stopped['message']}"
    if metrics.get("diverged") or not np.all(np.isfinite(log.state)):
        return "non-finite state"
    deviation = float(metrics.get("max_position_deviation_m", 0.0))
    if not deviation <= sanity.position_error_m:
        return f"position error {deviation:.3g} m above the sanity bound {sanity.position_error_m:g} m"
    speed = float(np.abs(log.velocity).max()) if len(log.velocity) else 0.0
    if not speed <= sanity.velocity:
        return f"body velocity {speed:.3g} above the sanity bound {sanity.velocity:g}"
    return ""


def run_task(task: RunTask, synthesis: Any = None) -> dict[str, Any]:
    """Simulate one (run, controller) and return its row; never raises for a failing run.

    Runs inside a Dask worker (or in-process). Exceptions of the run become a ``failed`` row with
    the error text and traceback; Drake's integrator blow-up, which ``simulate`` ends as a diverged
    run (``simulation_stopped``), becomes ``diverged``.

    Parameters
    ----------
    task
        The run.
    synthesis
        The campaign's design ``TubeSynthesis``, passed to ``mpc``/``rtmpc``/``atmpc`` as ``synthesis=``.
    """
    row = task.base_row()
    start, cpu_start = time.perf_counter(), time.process_time()
    if isinstance(synthesis, MissionDesign):
        row.update(synthesis.columns())
        if synthesis.synthesis is None and task.controller in SYNTHESIS_CONTROLLERS:
            row.update(synthesis.unusable_row(task.controller))
            row["task_wall_time_s"], row["task_cpu_time_s"] = 0.0, 0.0
            return row
        synthesis = synthesis.synthesis
    try:
        from auv_drake.config import load_dataclass
        from auv_drake.metrics import compute_metrics
        from auv_drake.scenario import Scenario
        from auv_drake.simulation import simulate

        data = {k: dict(v) if isinstance(v, Mapping) else v for k, v in task.scenario_data.items()}
        for key, value in task.overrides.items():
            data[key] = {**data.get(key, {}), **value} if isinstance(value, Mapping) else value
        scenario = load_dataclass(Scenario, data)
        options = {"synthesis": synthesis} if synthesis is not None and task.controller in SYNTHESIS_CONTROLLERS else {}
        log = simulate(scenario, task.controller, task.duration_s, **options)
        metrics = compute_metrics(log, scenario)
        row.update(flatten_metrics(metrics, keep_strings=task.keep_strings))
        reason = _sanity_reason(log, metrics, task.sanity)
        if reason:
            row.update(status="diverged", error=reason)
    except Exception as error:  # noqa: BLE001 - a failed run is a row, never a lost one
        message = f"{type(error).__name__}: {error}".strip()
        row.update(error=message[:4000], traceback=traceback.format_exc()[-8000:], status="failed",
                   failure_kind="exception")
    row["task_wall_time_s"] = time.perf_counter() - start
    row["task_cpu_time_s"] = time.process_time() - cpu_start
    return row


def make_tasks(config: CampaignConfig) -> tuple[list[RunTask], dict[str, Any], Any]:
    """All tasks of the campaign (pending or not), its ``campaign.json`` manifest, and the design
    synthesis (``None`` without one).

    Raises
    ------
    ConfigError
        For a bad scenario (the message names the file or field).
    """
    from auv_drake.scenario import load_scenario

    if config.missions is not None:
        return make_mission_tasks(config)
    scenario = load_scenario(config.scenario)
    duration = scenario.simulation.duration_s if config.duration_s is None else float(config.duration_s)
    tubes = design_synthesis(scenario, config.bounds, config.bound)
    fractions = certified_fractions(tubes)
    budget = disturbance_budget(scenario, config.scale, fractions)
    scenario_data = scenario.to_dict()
    manifest = {
        "seed": config.seed,
        "scenario": scenario.name,
        "scenario_digest": scenario.digest(),
        "duration_s": duration,
        "bound": "scenario" if fractions is None else "certified",
        "bounds": config.bounds.to_dict(),
        "sanity": {"position_error_m": config.sanity.position_error_m, "velocity": config.sanity.velocity},
    }
    fraction_columns = {
        f"bound_fraction_{c}": (math.nan if fractions is None else fractions[c]) for c in ("surge", "heading", "depth")
    }
    tasks = []
    for run_id in range(config.runs):
        params = sample_run(config.seed, run_id, budget, config.bounds, config.scale)
        overrides = params.scenario_overrides(scenario)
        columns = {**params.columns(), **fraction_columns}
        for controller in config.controllers:
            tasks.append(
                RunTask(
                    run_id,
                    config.seed,
                    controller,
                    float(config.scale),
                    scenario_data,
                    overrides,
                    duration,
                    columns,
                    config.sanity,
                )
            )
    return tasks, manifest, tubes


def make_mission_tasks(config: CampaignConfig) -> tuple[list[RunTask], dict[str, Any], MissionPlan]:
    """The tasks of a ``--missions`` campaign: mission ``i`` (:func:`~auv_drake.campaign.missions.draw_mission`
    of ``(seed, i)``, with ``simulation.duration_s`` set when ``duration_s`` is given) times every
    controller, its manifest, and the :class:`MissionPlan` (each mission's synthesis runs in a worker)."""
    from auv_drake.campaign.missions import MissionRanges, draw_mission, mission_summary
    from auv_drake.scenario_sections import SimulationConfig

    duration = SimulationConfig().duration_s if config.duration_s is None else float(config.duration_s)
    ranges = MissionRanges()
    missions: dict[int, dict[str, Any]] = {}
    tasks = []
    for index in range(int(config.missions or 0)):
        mission = draw_mission(config.seed, index, ranges)
        if config.duration_s is not None:
            mission["simulation"] = {"duration_s": duration}
        missions[index] = mission
        columns = mission_summary(mission)
        for controller in config.controllers:
            tasks.append(RunTask(index, config.seed, controller, 1.0, mission, {}, duration, columns, config.sanity,
                                 keep_strings=True))
    manifest = {
        "mode": "missions",
        "seed": config.seed,
        "duration_s": duration,
        "mission_ranges": ranges.to_dict(),
        "sanity": {"position_error_m": config.sanity.position_error_m, "velocity": config.sanity.velocity},
    }
    return tasks, manifest, MissionPlan(missions)
