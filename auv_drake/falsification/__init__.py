"""``auv-drake falsify``: a seeded worst-case search over the admissible set of the design.

- :mod:`~auv_drake.falsification.space` (pure): the search space read from the scenario and its
  offline synthesis, and the map from a normalised vector to the evaluated scenario;
- :mod:`~auv_drake.falsification.objective` (pure): the signed margins of one run;
- :mod:`~auv_drake.falsification.search`: one evaluation, and CMA-ES with parallel evaluations;
- :mod:`~auv_drake.falsification.outputs`: ``worst.yaml``, ``convergence.png``, ``falsify.md``;
- :mod:`~auv_drake.falsification.driver`: the configuration, the run and the worst case's checks.

See ``docs/falsify.md``. Wiring into :mod:`auv_drake.cli` (two lines in ``build_parser``)::

    from auv_drake.falsification import add_falsify_parser
    add_falsify_parser(commands)
"""

from __future__ import annotations

import argparse

from auv_drake.config import ConfigError, integer_flag, number_flag
from auv_drake.falsification.driver import (
    FALSIFY_CONTROLLERS,
    FalsifyConfig,
    FalsifyResult,
    default_workers,
    run_falsification,
)
from auv_drake.falsification.objective import margin_text, run_margins
from auv_drake.falsification.search import evaluate_scenario
from auv_drake.falsification.space import SearchBounds, SearchSpace, search_space

__all__ = ["FalsifyConfig", "FalsifyResult", "SearchBounds", "SearchSpace", "add_falsify_parser",
           "config_from_args", "evaluate_scenario", "run_falsification", "run_margins", "search_space"]


def add_falsify_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``falsify`` sub-command (values checked by :func:`config_from_args`: exit 2 on bad input)."""
    defaults = SearchBounds()
    p = subparsers.add_parser("falsify", help="seeded worst-case search (CMA-ES) over the admissible set of the design")
    p.add_argument("--scenario", default="paper", help="scenario name (auv_drake/scenarios/) or a YAML path")
    p.add_argument("--controller", default="rtmpc", help=f"one of {', '.join(FALSIFY_CONTROLLERS)} (default rtmpc)")
    p.add_argument("--budget", default="24", help="number of evaluations (simulations), default 24")
    p.add_argument("--seed", default="0", help="seed (default 0)")
    p.add_argument("--duration", default=None, help="simulated seconds per evaluation (default: scenario's)")
    p.add_argument("--out", default=None, help="output folder (default results/falsify/SCENARIO-CONTROLLER)")
    p.add_argument("--workers", default=None, help=f"worker processes (default {default_workers()})")
    p.add_argument("--popsize", default=None, help="CMA-ES population (default: cma's, 4 + 3 ln d)")
    p.add_argument("--frequency-range", default=None,
                   help=f"LOW,HIGH disturbance angular frequency, rad/s (default {defaults.frequency_rad_s[0]:g},"
                        f"{defaults.frequency_rad_s[1]:g})")
    p.add_argument("--position-offset", default=None,
                   help=f"release box half-width per axis, m (default {defaults.position_offset_m:g})")
    p.add_argument("--pitch-offset", default=None,
                   help=f"release pitch half-width, degrees (default {defaults.pitch_offset_deg:g})")
    p.add_argument("--yaw-offset", default=None,
                   help=f"release yaw half-width, degrees (default {defaults.yaw_offset_deg:g})")
    p.add_argument("--objective", default=None,
                   help="row kinds the searched margin is taken over: a comma-separated subset of "
                        "state,input,rate,tube (default all)")
    p.add_argument("--no-check", action="store_true", help="skip the replay and rerun of the worst case")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=run_falsify_command)


def config_from_args(args: argparse.Namespace) -> FalsifyConfig:
    """Check the flags and build the :class:`FalsifyConfig`.

    Raises
    ------
    ConfigError
        Naming the flag at fault.
    """
    if args.controller not in FALSIFY_CONTROLLERS:
        raise ConfigError(f"--controller: unknown {args.controller!r} (choose from {', '.join(FALSIFY_CONTROLLERS)})")
    changes: dict[str, object] = {}
    if args.frequency_range is not None:
        parts = str(args.frequency_range).split(",")
        if len(parts) != 2:
            raise ConfigError(f"--frequency-range: expected LOW,HIGH, got {args.frequency_range!r}")
        changes["frequency_rad_s"] = tuple(number_flag("--frequency-range", v) for v in parts)
    for flag, text, name in (("--position-offset", args.position_offset, "position_offset_m"),
                             ("--pitch-offset", args.pitch_offset, "pitch_offset_deg"),
                             ("--yaw-offset", args.yaw_offset, "yaw_offset_deg")):
        if text is not None:
            changes[name] = number_flag(flag, text)
    duration = None
    if args.duration is not None:
        duration = number_flag("--duration", args.duration)
        if duration <= 0:
            raise ConfigError(f"--duration: must be positive, got {args.duration!r}")
    objective = {}
    if args.objective is not None:
        objective["objective"] = tuple(k.strip() for k in str(args.objective).split(",") if k.strip())
    return FalsifyConfig(
        **objective,
        scenario=str(args.scenario),
        controller=str(args.controller),
        budget=integer_flag("--budget", args.budget),
        seed=integer_flag("--seed", args.seed),
        duration_s=duration,
        out=args.out,
        workers=integer_flag("--workers", args.workers) if args.workers is not None else default_workers(),
        bounds=SearchBounds(**changes),
        popsize=integer_flag("--popsize", args.popsize) if args.popsize is not None else None,
        check_worst=not args.no_check,
        progress=not args.no_progress,
    )


def run_falsify_command(args: argparse.Namespace) -> int:
    """Handler of ``auv-drake falsify``: search, write the outputs, print a one-line report."""
    result = run_falsification(config_from_args(args))
    worst = result.worst
    where = worst.get("worst") or {}
    margin = worst.get("margin")
    cross = worst.get("cross_track_max_m")
    print(f"falsify: {len(result.evaluations)} evaluations in {result.wall_time_s:.1f} s; smallest margin "
          f"{margin_text(margin)} ({where.get('channel')} {where.get('row')}), "
          f"cross-track {'n/a' if cross is None else f'{cross:.3f}'} m; wrote {result.out}/falsify.md, "
          "evaluations.json, worst.yaml, convergence.png")
    return 0
