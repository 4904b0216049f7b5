"""Monte Carlo campaigns on Dask ``distributed``: ``auv-drake campaign`` (``docs/campaign.md``).

Wiring into :mod:`auv_drake.cli` (two lines in ``build_parser``)::

    from auv_drake.campaign import add_campaign_parser
    add_campaign_parser(commands)

``add_campaign_parser`` sets ``handler=run_campaign_command``; bad flags and inputs raise
:class:`auv_drake.config.ConfigError` (a ``ValueError``) naming the flag or file, which the CLI
maps to exit code 2. See ``docs/campaign.md``.
"""

from __future__ import annotations

import argparse
import os
import sys

from auv_drake.campaign.config import CampaignConfig, SanityBounds
from auv_drake.campaign.runner import CampaignResult, run_campaign
from auv_drake.campaign.sampling import SamplingBounds
from auv_drake.config import ConfigError, integer_flag, number_flag

__all__ = [
    "CampaignConfig",
    "CampaignResult",
    "SamplingBounds",
    "SanityBounds",
    "add_campaign_parser",
    "config_from_args",
    "run_campaign",
    "run_campaign_command",
]


def add_campaign_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``campaign`` sub-command to an ``add_subparsers()`` object.

    Values are parsed as text and checked by :func:`config_from_args`, so every bad value is a
    :class:`ConfigError` (exit 2) whatever parser class the CLI uses.
    """
    parser = subparsers.add_parser(
        "campaign", help="Monte Carlo campaign of disturbed, uncertain runs on Dask (resumable)"
    )
    parser.add_argument("--runs", default=None,
                        help="number of sampled runs N of --scenario (each runs every controller)")
    parser.add_argument("--missions", default=None,
                        help="number of missions N drawn at random (auv_drake.campaign.missions), each with its own "
                             "synthesis and every controller; instead of --runs")
    parser.add_argument("--controllers", default="mpc,rtmpc,atmpc", help="comma-separated controllers")
    parser.add_argument("--workers", default=None, help="local worker processes (default: CPU count)")
    parser.add_argument("--scheduler", default=None, help="existing Dask scheduler, tcp://HOST:PORT")
    parser.add_argument("--seed", default="0", help="campaign seed (default 0)")
    parser.add_argument("--out", default=None,
                        help="campaign folder (default results/campaign/SCENARIO; with --missions results/missions)")
    parser.add_argument("--scale", default=None, help="disturbance budget multiplier (default 1)")
    parser.add_argument("--scenario", default=None,
                        help="scenario name (auv_drake/scenarios/) or a YAML path (default paper)")
    parser.add_argument("--duration", default=None, help="simulated seconds per run (default: scenario's)")
    parser.add_argument(
        "--retry", default="crashed", help="failed rows a resumed campaign reruns: crashed (default), all, none"
    )
    parser.add_argument(
        "--bound",
        default=None,
        help="disturbance budget: auto (certified by synthesis when available; the default), certified, scenario",
    )
    defaults = SamplingBounds()
    parser.add_argument("--position-offset", default=None,
                        help="half-width of the initial position offset per axis, m "
                             f"(default {defaults.position_offset_m:g})")
    parser.add_argument("--yaw-offset", default=None,
                        help=f"half-width of the initial yaw offset, degrees (default {defaults.yaw_offset_deg:g})")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(handler=run_campaign_command)


def config_from_args(args: argparse.Namespace) -> CampaignConfig:
    """Check the flags and build the :class:`CampaignConfig` (scenario loading is checked too).

    Raises
    ------
    ConfigError
        Naming the flag (``--runs``, ``--scale``, ``--workers``, ``--scheduler`` ...) or the
        scenario file/field at fault.
    """
    from auv_drake.scenario import load_scenario
    from auv_drake.simulation import CONTROLLERS

    if args.workers is not None and args.scheduler is not None:
        raise ConfigError("--workers and --scheduler: give one or the other, not both")
    missions = getattr(args, "missions", None)
    if missions is not None and args.runs is not None:
        raise ConfigError("--runs and --missions: give one or the other, not both")
    if missions is None and args.runs is None:
        raise ConfigError("--runs or --missions: give the number of sampled runs (--runs N) or of drawn missions "
                          "(--missions N)")
    if missions is not None:
        for flag, name in (("--scenario", "scenario"), ("--scale", "scale"), ("--bound", "bound"),
                           ("--position-offset", "position_offset"), ("--yaw-offset", "yaw_offset")):
            if getattr(args, name, None) is not None:
                raise ConfigError(f"{flag}: not used with --missions (each mission is its own scenario, "
                                  "drawn with its own disturbance and release)")
    controllers = tuple(c.strip() for c in str(args.controllers).split(",") if c.strip())
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise ConfigError(f"--controllers: unknown {unknown[0]!r} (choose from {', '.join(CONTROLLERS)})")
    seed = integer_flag("--seed", args.seed)
    if seed < 0:
        raise ConfigError(f"--seed: must be non-negative, got {seed}")
    workers = integer_flag("--workers", args.workers) if args.workers is not None else min(os.cpu_count() or 1, 8)
    if missions is not None:
        return CampaignConfig(
            missions=integer_flag("--missions", missions),
            controllers=controllers,
            out=args.out or "results/missions",
            seed=seed,
            duration_s=number_flag("--duration", args.duration) if args.duration is not None else None,
            workers=workers,
            scheduler=args.scheduler,
            retry=str(args.retry),
            progress=not getattr(args, "no_progress", False),
        )
    scenario_name = "paper" if args.scenario is None else args.scenario
    scenario = load_scenario(scenario_name)  # ConfigError names the file or field
    offsets = {}
    for flag, text, name in (("--position-offset", getattr(args, "position_offset", None), "position_offset_m"),
                             ("--yaw-offset", getattr(args, "yaw_offset", None), "yaw_offset_deg")):
        if text is not None:
            offsets[name] = number_flag(flag, text)
            if offsets[name] < 0:
                raise ConfigError(f"{flag}: must be non-negative, got {text!r}")
    return CampaignConfig(
        runs=integer_flag("--runs", args.runs),
        controllers=controllers,
        out=args.out or f"results/campaign/{scenario.name}",
        scenario=str(scenario_name),
        seed=seed,
        scale=number_flag("--scale", "1" if args.scale is None else args.scale),
        duration_s=number_flag("--duration", args.duration) if args.duration is not None else None,
        workers=workers,
        scheduler=args.scheduler,
        retry=str(args.retry),
        bound=str(getattr(args, "bound", None) or "auto"),
        progress=not getattr(args, "no_progress", False),
        bounds=SamplingBounds(**offsets),
    )


def run_campaign_command(args: argparse.Namespace) -> int:
    """Handler of ``auv-drake campaign``: run or resume, print a one-line report, return 0.

    Failed or diverged rows are results, not errors: the exit code is 0 when the campaign ran to
    the end. Bad input raises :class:`ConfigError` (exit 2 in the CLI).
    """
    config = config_from_args(args)
    result = run_campaign(config)
    table = result.table
    counts = table["status"].value_counts().to_dict() if len(table) else {}
    refused = f", refused {counts.get('refused', 0)}" if config.missions is not None else ""
    wrote = "runs.parquet, summary.md and missions.md" if config.missions is not None else "runs.parquet and summary.md"
    print(
        f"campaign: {result.ran} rows run, {result.skipped} already done; table has {len(table)} rows "
        f"(ok {counts.get('ok', 0)}, diverged {counts.get('diverged', 0)}, failed {counts.get('failed', 0)}{refused}) "
        f"in {result.wall_time_s:.1f} s; wrote {result.out}/{wrote}",
        file=sys.stdout,
    )
    return 0
