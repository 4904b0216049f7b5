"""Run a Monte Carlo campaign on Dask ``distributed``: one task per (run, controller), resumable.

Execution
---------
:func:`run_campaign` starts a ``LocalCluster`` (worker *processes*, ``threads_per_worker=1``,
``n_workers = workers``) or connects a ``Client`` to ``scheduler`` (``tcp://HOST:PORT``). It
submits one task per pending ``(run_id, controller)`` at the campaign's scale; each task
(:func:`~auv_drake.campaign.tasks.run_task`) rebuilds the scenario from plain data plus the run's
sampled overrides (:mod:`auv_drake.campaign.sampling`), simulates, computes ``metrics.json`` and
returns one flat row. The client writes each row as its own part file when it arrives
(:mod:`auv_drake.campaign.store`), consolidates ``runs.parquet`` every ``consolidate_every``
rows and at the end, and writes ``summary.md`` and ``summary.png``.

Missions
--------
With ``CampaignConfig.missions`` (``--missions N``) the runs are drawn missions
(:mod:`auv_drake.campaign.missions`) instead of perturbations of one scenario: ``run_id`` is the
mission index, each mission's YAML is written to ``out/missions/``, one
:func:`~auv_drake.campaign.designs.synthesize_mission` task per mission feeds the rows of
``mpc``/``rtmpc``/``atmpc`` (a refusal makes them ``refused`` rows,
:class:`~auv_drake.campaign.designs.MissionDesign`), and ``missions.md`` is written at the end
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

The pieces: :mod:`auv_drake.campaign.config` (the flags), :mod:`auv_drake.campaign.tasks` (one
task and its row), :mod:`auv_drake.campaign.designs` (the offline designs, a mission's synthesis).
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from auv_drake.campaign.config import CampaignConfig
from auv_drake.campaign.designs import SYNTHESIS_CONTROLLERS, MissionPlan
from auv_drake.campaign.store import RowStore, row_key
from auv_drake.campaign.tasks import RunTask, make_tasks, run_task
from auv_drake.config import ConfigError

__all__ = ["CampaignResult", "run_campaign"]


@dataclass(frozen=True)
class CampaignResult:
    """What :func:`run_campaign` returns."""

    table: pd.DataFrame
    out: Path
    ran: int
    skipped: int
    complete: bool
    wall_time_s: float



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



def _progress_bar(total: int, initial: int, enabled: bool) -> Any:
    """The campaign's tqdm bar on stderr (disabled unless ``enabled``)."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="run",
        desc="campaign",
        file=sys.stderr,
        disable=not enabled,
        dynamic_ncols=True,
    )


def _submit_tasks(client: Any, pending: list[RunTask], tubes: Any, plan: MissionPlan | None,
                  futures: dict[Any, tuple[int, str, float]]) -> None:
    """Submit every pending task (and, in a mission campaign, the missions' syntheses first);
    ``futures`` receives each task's future with its row key as it is submitted."""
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


def _finished_row(future: Any, task: RunTask) -> dict[str, Any]:
    """The row a finished future returned, or a ``failed`` row of kind ``worker`` when it was lost."""
    try:
        return future.result()
    except BaseException as error:  # noqa: BLE001 - KilledWorker, CancelledError, comm errors
        if isinstance(error, (KeyboardInterrupt, SystemExit)):
            raise
        return _lost_row(task, error)


def _run_pending(
    config: CampaignConfig, client: Any, store: RowStore, pending: list[RunTask], tubes: Any,
    plan: MissionPlan | None, total: int, skipped: int,
    on_row: Callable[[int, Mapping[str, Any]], None] | None, stop_after: int | None,
) -> tuple[int, bool]:
    """Run the pending tasks on ``client`` (or on a client of ``config``'s, closed at the end) and store
    each row as it arrives; returns the number of rows stored and whether every pending task ran."""
    from distributed import as_completed

    by_key = {row_key(t.base_row()): t for t in pending}
    ran = 0
    complete = True
    own_client, own_cluster = client is None, None
    if own_client:
        client, own_cluster = _open_client(config)
    bar = _progress_bar(total, skipped, config.progress)
    futures: dict[Any, tuple[int, str, float]] = {}
    try:
        _submit_tasks(client, pending, tubes, plan, futures)
        for future in as_completed(list(futures)):
            row = _finished_row(future, by_key[futures[future]])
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
    return ran, complete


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
    from auv_drake.campaign.report import write_summary

    start = time.perf_counter()
    tasks, manifest, tubes = make_tasks(config)
    store = RowStore(Path(config.out))
    store.check_manifest(manifest)
    plan = tubes if isinstance(tubes, MissionPlan) else None
    if plan is not None:
        plan.write_files(Path(config.out))
    pending = [t for t in tasks if _needs_run(store.rows.get(row_key(t.base_row())), config.retry)]
    skipped = len(tasks) - len(pending)
    ran = 0
    complete = True
    if pending:
        ran, complete = _run_pending(config, client, store, pending, tubes, plan, len(tasks), skipped, on_row,
                                     stop_after)
    table = store.consolidate()
    write_summary(table, Path(config.out))
    if plan is not None:
        from auv_drake.campaign.mission_report import write_mission_table

        write_mission_table(table, Path(config.out), manifest)
    return CampaignResult(table, Path(config.out), ran, skipped, complete, time.perf_counter() - start)
