"""Run a Monte Carlo campaign on Dask ``distributed``: one task per (run, controller), resumable.

Execution
---------
:func:`run_campaign` starts a ``LocalCluster`` (worker *processes*, ``threads_per_worker=1``,
``n_workers = workers``) or connects a ``Client`` to ``scheduler`` (``tcp://HOST:PORT``). It
submits one task per pending ``(run_id, controller)`` at the campaign's scale; each task
(:func:`run_task`) rebuilds the scenario from plain data plus the run's sampled overrides
(:mod:`auv_drake.campaign.sampling`), simulates, computes ``metrics.json`` and returns one flat
row. The client writes each row as its own part file when it arrives
(:mod:`auv_drake.campaign.store`), consolidates ``runs.parquet`` every ``consolidate_every``
rows and at the end, and writes ``summary.md`` and ``summary.png``.

Missions
--------
With ``CampaignConfig.missions`` (``--missions N``) the runs are drawn missions
(:mod:`auv_drake.campaign.missions`) instead of perturbations of one scenario: ``run_id`` is the
mission index, each mission's YAML is written to ``out/missions/``, one :func:`synthesize_mission`
task per mission feeds the rows of ``mpc``/``rtmpc``/``atmpc`` (a refusal makes them ``refused``
rows, :class:`MissionDesign`), and ``missions.md`` is written at the end
(:mod:`auv_drake.campaign.mission_report`). The store, resumption and fault handling are the same.

Row status
----------
- ``ok``: the run finished and passed the sanity check.
- ``diverged``: non-finite state (``metrics["diverged"]``), a position error above
  ``SanityBounds.position_error_m`` or a body velocity component above ``SanityBounds.velocity``,
  or Drake's integrator giving up with its "step smaller than minimum allowed" error (the state is
  blowing up). The metrics computed from the log (if any) are kept; ``error`` says why.
- ``refused`` (missions only): the mission's synthesis refused it (``SynthesisError`` or
  ``ConfigError``) and the controller needs the synthesis; ``error`` holds the message.
- ``failed``: the run raised (``failure_kind = "exception"``, ``error`` = ``Type: message``,
  ``traceback`` = the worker's traceback), or the infrastructure lost it (``failure_kind =
  "worker"``: Dask gave up with ``KilledWorker`` after the task's workers died
  ``distributed.scheduler.allowed-failures`` times, or the task was cancelled / lost).

Faults and resumption
---------------------
- A worker process that dies mid-campaign: the nanny restarts it and the scheduler reschedules
  its tasks; a task whose workers keep dying ends as ``KilledWorker``, which becomes a ``failed``
  row with ``failure_kind = "worker"`` (it is *not* retried in the client process: a task that
  kills its worker would kill the client too). So every row is present exactly once at the end.
- Re-running the same command resumes: rows already stored are skipped, except, by default
  (``retry="crashed"``), ``failed`` rows with ``failure_kind = "worker"``, which are run again
  and replaced; ``retry="all"`` also reruns ``exception`` failures, ``retry="none"`` nothing.
  Rows are keyed by ``(run_id, controller, scale)``, so campaigns at several ``--scale`` values
  can share one folder; the seed, scenario, duration and bounds must match (``campaign.json``).
"""

from __future__ import annotations

import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from auv_drake.campaign.sampling import (
    SamplingBounds,
    certified_fractions,
    design_synthesis,
    disturbance_budget,
    sample_run,
)
from auv_drake.campaign.store import RowStore, row_key
from auv_drake.config import ConfigError

__all__ = [
    "CampaignConfig",
    "SanityBounds",
    "RunTask",
    "MissionDesign",
    "MissionPlan",
    "CampaignResult",
    "flatten_metrics",
    "make_tasks",
    "make_mission_tasks",
    "run_task",
    "synthesize_mission",
    "run_campaign",
]

_DIVERGENCE_MESSAGES = ("step smaller than minimum allowed",)

#: Controllers that receive the campaign's shared design synthesis (``synthesis=`` option of
#: :func:`~auv_drake.simulation.simulate`, as ``auv_drake.compare`` passes it): one design for the
#: whole campaign, and no per-run synthesis (each run's sampled scenario would miss the cache).
SYNTHESIS_CONTROLLERS = ("mpc", "rtmpc", "atmpc")


@dataclass(frozen=True)
class SanityBounds:
    """Beyond these the state is called diverged even if it is finite.

    Parameters
    ----------
    position_error_m
        Largest admissible Euclidean position error (m).
    velocity
        Largest admissible magnitude of any body velocity component (m/s or rad/s).
    """

    position_error_m: float = 1000.0
    velocity: float = 50.0


@dataclass(frozen=True)
class CampaignConfig:
    """What a campaign runs (the ``auv-drake campaign`` flags).

    Parameters
    ----------
    runs
        Number of sampled runs ``N`` (``run_id = 0 … N−1``) of ``scenario``; each runs every
        controller. Exactly one of ``runs`` and ``missions`` is given.
    missions
        Number of drawn missions ``N`` (``run_id`` = mission index ``0 … N−1``,
        :mod:`auv_drake.campaign.missions`); ``scenario``, ``scale``, ``bound`` and ``bounds`` are
        not used: each mission is its own scenario with its own synthesis.
    controllers
        Controller names (:data:`auv_drake.simulation.CONTROLLERS`).
    out
        Campaign folder.
    scenario
        Scenario name or YAML path (the nominal experiment the runs perturb).
    seed
        Campaign seed.
    scale
        Multiplies the disturbance budget (``--scale``).
    duration_s
        Simulated seconds per run (``None``: the scenario's).
    workers
        Local worker processes (ignored when ``scheduler`` is given).
    scheduler
        Address of an existing Dask scheduler, e.g. ``tcp://10.0.0.2:8786``.
    bound
        Disturbance budget: ``auto`` (certified fractions when the synthesis is importable),
        ``certified`` (required) or ``scenario`` (the scenario's amplitudes); see
        :mod:`auv_drake.campaign.sampling`.
    retry
        Which stored ``failed`` rows a resumed campaign reruns: ``crashed`` (worker deaths only),
        ``all`` or ``none``.
    consolidate_every
        Rewrite ``runs.parquet`` after this many new rows.
    bounds, sanity
        Sampling ranges and the divergence check.
    progress
        Show a tqdm progress bar on stderr.
    """

    runs: int | None = None
    controllers: tuple[str, ...] = ("mpc", "rtmpc", "atmpc")
    out: str = "results/campaign"
    scenario: str = "paper"
    seed: int = 0
    scale: float = 1.0
    duration_s: float | None = None
    workers: int = 2
    scheduler: str | None = None
    retry: str = "crashed"
    bound: str = "auto"
    consolidate_every: int = 20
    bounds: SamplingBounds = field(default_factory=SamplingBounds)
    sanity: SanityBounds = field(default_factory=SanityBounds)
    progress: bool = True
    missions: int | None = None

    def __post_init__(self) -> None:
        if self.runs is not None and self.missions is not None:
            raise ConfigError("--runs and --missions: give one or the other, not both")
        if self.runs is None and self.missions is None:
            raise ConfigError("--runs or --missions: give the number of sampled runs or of drawn missions")
        for flag, value in (("--runs", self.runs), ("--missions", self.missions)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ConfigError(f"{flag}: must be a positive integer, got {value!r}")
        if not self.controllers or any(not c for c in self.controllers):
            raise ConfigError(f"--controllers: need at least one controller name, got {self.controllers!r}")
        if len(set(self.controllers)) != len(self.controllers):
            raise ConfigError(f"--controllers: duplicate names in {','.join(self.controllers)}")
        if not (math.isfinite(self.scale) and self.scale >= 0):
            raise ConfigError(f"--scale: must be a non-negative finite number, got {self.scale!r}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f"--duration: must be a positive finite number, got {self.duration_s!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ConfigError(f"--workers: must be a positive integer, got {self.workers!r}")
        if self.scheduler is not None and "://" not in self.scheduler:
            raise ConfigError(f"--scheduler: expected an address like tcp://HOST:PORT, got {self.scheduler!r}")
        if self.retry not in ("crashed", "all", "none"):
            raise ConfigError(f"--retry: must be crashed, all or none, got {self.retry!r}")
        if self.bound not in ("auto", "certified", "scenario"):
            raise ConfigError(f"--bound: must be auto, certified or scenario, got {self.bound!r}")
        if self.consolidate_every < 1:
            raise ConfigError(f"consolidate_every: must be positive, got {self.consolidate_every!r}")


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


@dataclass(frozen=True)
class MissionDesign:
    """The offline synthesis of one drawn mission (:func:`synthesize_mission`), or why there is none.

    Parameters
    ----------
    synthesis
        The mission's ``TubeSynthesis`` (``None`` when refused or failed).
    refusal
        The ``SynthesisError`` or ``ConfigError`` message: the design refused the mission.
    failure
        ``Type: message`` of any other exception of the synthesis.
    wall_time_s
        Time the synthesis took in its worker (a cache hit is fast).
    """

    synthesis: Any | None
    refusal: str = ""
    failure: str = ""
    wall_time_s: float = 0.0

    def columns(self) -> dict[str, Any]:
        """``synthesis_status`` (``ok``/``refused``/``failed``), ``synthesis_message``,
        ``synthesis_wall_time_s`` and ``synthesis_certified_fraction_{surge,heading,depth}``."""
        fractions = self.synthesis.certified_fractions() if self.synthesis is not None else {}
        status = "ok" if self.synthesis is not None else ("refused" if self.refusal else "failed")
        return {
            "synthesis_status": status,
            "synthesis_message": (self.refusal or self.failure)[:4000],
            "synthesis_wall_time_s": float(self.wall_time_s),
            **{f"synthesis_certified_fraction_{c}": float(fractions.get(c, math.nan))
               for c in ("surge", "heading", "depth")},
        }

    def unusable_row(self, controller: str) -> dict[str, Any]:
        """Status and error of a row of ``controller`` (one of :data:`SYNTHESIS_CONTROLLERS`), which
        cannot run without the synthesis: even ``mpc`` takes its terminal weights and boxes from it."""
        if self.refusal:
            return {"status": "refused",
                    "error": f"{controller} needs the mission's synthesis, which refused: {self.refusal}"[:4000]}
        return {"status": "failed", "failure_kind": "exception",
                "error": f"{controller} needs the mission's synthesis, which failed: {self.failure}"[:4000]}


def synthesize_mission(scenario_data: Mapping[str, Any]) -> MissionDesign:
    """Run :func:`auv_drake.synthesis.synthesize.synthesize` on one mission (in a worker); never raises.

    A ``SynthesisError`` or ``ConfigError`` is a refusal (``MissionDesign.refusal``), any other
    exception a failure; the certified-fraction warnings are silenced (the fractions are columns).
    """
    import warnings

    from auv_drake.config import load_dataclass
    from auv_drake.scenario import Scenario
    from auv_drake.synthesis.results import SynthesisError

    start = time.perf_counter()
    try:
        from auv_drake.synthesis.synthesize import synthesize

        scenario = load_dataclass(Scenario, dict(scenario_data))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tubes = synthesize(scenario)
    except (SynthesisError, ConfigError) as error:
        return MissionDesign(None, refusal=str(error).strip()[:4000], wall_time_s=time.perf_counter() - start)
    except Exception as error:  # noqa: BLE001 - a failed synthesis is a result, never a lost mission
        return MissionDesign(None, failure=f"{type(error).__name__}: {error}".strip()[:4000],
                             wall_time_s=time.perf_counter() - start)
    return MissionDesign(tubes, wall_time_s=time.perf_counter() - start)


@dataclass(frozen=True)
class MissionPlan:
    """The drawn missions of a ``--missions`` campaign, by index (plain scenario mappings)."""

    missions: Mapping[int, Mapping[str, Any]]

    def write_files(self, out: Path) -> list[Path]:
        """Write ``out/missions/mission-XXXX.yaml`` (atomically) and load each back as a scenario.

        Raises
        ------
        ConfigError
            If a written file does not load (names the file and field).
        """
        import yaml

        from auv_drake.campaign.missions import mission_file_name
        from auv_drake.campaign.store import atomic_write_bytes
        from auv_drake.scenario import load_scenario

        paths = []
        for index, mission in self.missions.items():
            path = Path(out) / "missions" / mission_file_name(index)
            text = (f"# Mission {index} of an `auv-drake campaign --missions` campaign; rerun it with\n"
                    f"# auv-drake compare --scenario {path}\n"
                    + yaml.safe_dump(dict(mission), sort_keys=False, default_flow_style=None, allow_unicode=True,
                                     width=100))
            atomic_write_bytes(path, lambda tmp, text=text: Path(tmp).write_text(text, encoding="utf-8"))
            load_scenario(path)
            paths.append(path)
        return paths

    def submit(self, client: Any, tasks: list[RunTask]) -> dict[int, Any]:
        """Submit one :func:`synthesize_mission` per mission that has a pending row of a
        :data:`SYNTHESIS_CONTROLLERS` controller; returns the futures by mission index."""
        indices = sorted({t.run_id for t in tasks if t.controller in SYNTHESIS_CONTROLLERS})
        return {
            i: client.submit(synthesize_mission, dict(self.missions[i]), pure=False,
                             key=f"synthesis-{i}-{os.urandom(4).hex()}", priority=10)
            for i in indices
        }


@dataclass(frozen=True)
class CampaignResult:
    """What :func:`run_campaign` returns."""

    table: pd.DataFrame
    out: Path
    ran: int
    skipped: int
    complete: bool
    wall_time_s: float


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
    the error text and traceback; Drake's integrator blow-up becomes ``diverged``.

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
        row.update(error=message[:4000], traceback=traceback.format_exc()[-8000:])
        if any(m in str(error) for m in _DIVERGENCE_MESSAGES):
            row.update(status="diverged")
        else:
            row.update(status="failed", failure_kind="exception")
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


def _needs_run(row: Mapping[str, Any] | None, retry: str) -> bool:
    if row is None:
        return True
    if row.get("status") == "refused":
        return retry == "all"
    if row.get("status") != "failed" or retry == "none":
        return False
    return retry == "all" or row.get("failure_kind") == "worker"


def _lost_row(task: RunTask, error: BaseException) -> dict[str, Any]:
    row = task.base_row()
    row.update(
        status="failed",
        failure_kind="worker",
        error=f"{type(error).__name__}: {error}"[:4000],
        traceback="".join(traceback.format_exception(error))[-8000:],
    )
    return row


def _open_client(config: CampaignConfig) -> tuple[Any, Any]:
    from distributed import Client, LocalCluster

    if config.scheduler:
        try:
            return Client(config.scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as error:
            raise ConfigError(f"--scheduler: cannot connect to {config.scheduler} ({error})") from None
    cluster = LocalCluster(
        n_workers=config.workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=40,
    )
    return Client(cluster), cluster


def run_campaign(
    config: CampaignConfig,
    *,
    client: Any = None,
    on_row: Callable[[int, Mapping[str, Any]], None] | None = None,
    stop_after: int | None = None,
) -> CampaignResult:
    """Run (or resume) a campaign and write ``runs.parquet``, ``summary.md`` and ``summary.png``.

    Parameters
    ----------
    config
        The campaign.
    client
        An existing ``distributed.Client`` to use (not closed); otherwise one is made from
        ``config`` and closed at the end.
    on_row
        Called in the client after each stored row with the number of rows stored in this call
        and the row (tests use it to kill workers mid-campaign).
    stop_after
        Stop (cancel the rest, as an interruption would) after this many new rows.

    Returns
    -------
    CampaignResult
        The consolidated table and counts; ``complete`` is false when stopped early.
    """
    from distributed import as_completed

    from auv_drake.campaign.report import write_summary

    start = time.perf_counter()
    tasks, manifest, tubes = make_tasks(config)
    store = RowStore(Path(config.out))
    store.check_manifest(manifest)
    plan = tubes if isinstance(tubes, MissionPlan) else None
    if plan is not None:
        plan.write_files(Path(config.out))
    pending = [t for t in tasks if _needs_run(store.rows.get(row_key(t.base_row())), config.retry)]
    by_key = {row_key(t.base_row()): t for t in pending}
    skipped = len(tasks) - len(pending)
    ran = 0
    complete = True
    if pending:
        own_client, own_cluster = client is None, None
        if own_client:
            client, own_cluster = _open_client(config)
        from tqdm import tqdm

        bar = tqdm(
            total=len(tasks),
            initial=skipped,
            unit="run",
            desc="campaign",
            file=sys.stderr,
            disable=not config.progress,
            dynamic_ncols=True,
        )
        futures = {}
        try:
            designs = plan.submit(client, pending) if plan is not None else {}
            for task in pending:
                name = f"run-{task.run_id}-{task.controller}-s{task.scale:.12g}-{os.urandom(4).hex()}"
                # the design synthesis is small (~10 kB): sent with each task rather than scattered, so a
                # restarted worker never misses it; a mission's rows take its synthesis task's result
                design = tubes
                if plan is not None:
                    design = designs.get(task.run_id) if task.controller in SYNTHESIS_CONTROLLERS else None
                future = client.submit(run_task, task, design, pure=False, key=name)
                futures[future] = row_key(task.base_row())
            for future in as_completed(list(futures)):
                key = futures[future]
                try:
                    row = future.result()
                except BaseException as error:  # noqa: BLE001 - KilledWorker, CancelledError, comm errors
                    if isinstance(error, (KeyboardInterrupt, SystemExit)):
                        raise
                    row = _lost_row(by_key[key], error)
                store.add(row)
                ran += 1
                bar.update(1)
                bar.set_postfix_str(f"{row['controller']} #{row['run_id']}: {row['status']}", refresh=False)
                if on_row is not None:
                    on_row(ran, row)
                if ran % config.consolidate_every == 0:
                    store.consolidate()
                if stop_after is not None and ran >= stop_after and ran < len(pending):
                    complete = False
                    break
        finally:
            bar.close()
            if not complete or sys.exc_info()[0] is not None:
                client.cancel([f for f in futures if not f.done()])
            store.consolidate()
            if own_client:
                client.close()
            if own_cluster is not None:
                own_cluster.close()
    table = store.consolidate()
    write_summary(table, Path(config.out))
    if plan is not None:
        from auv_drake.campaign.mission_report import write_mission_table

        write_mission_table(table, Path(config.out), manifest)
    return CampaignResult(table, Path(config.out), ran, skipped, complete, time.perf_counter() - start)
