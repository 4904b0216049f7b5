"""The ``auv-drake`` command line.

Exit codes: 0 success; 2 bad input (a one-line message naming the field or file, no traceback);
1 internal failure.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from auv_drake.analysis.json_io import write_json
from auv_drake.config import ConfigError

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2


class UsageError(ValueError):
    """A command-line argument is invalid."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        raise UsageError(f"{self.prog}: {message}")


def _positive_float(name: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not value > 0 or value != value or value == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a positive finite number, got {text!r}")
        return value

    return parse


def _progress_bar(total: float, description: str):
    from tqdm import tqdm

    bar = tqdm(
        total=total,
        desc=description,
        unit="sim s",
        leave=False,
        file=sys.stderr,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]",
    )
    state = {"last": 0.0}

    def update(t: float) -> None:
        bar.update(t - state["last"])
        state["last"] = t

    return bar, update


def _or_nan(value: float | None) -> float:
    return float("nan") if value is None else value


def _cmd_simulate(args: argparse.Namespace) -> int:
    from auv_drake.compare import feasibility_warnings, recorded_warnings
    from auv_drake.metrics import run_metrics
    from auv_drake.scenario import load_scenario
    from auv_drake.simulation import simulate

    scenario = load_scenario(args.scenario)
    duration = args.duration or scenario.simulation.duration_s
    out = Path(args.out or f"results/{scenario.name}/{args.controller}")
    bar, update = _progress_bar(duration, f"{args.controller} on {scenario.name}")
    run_warnings: list[str] = []
    with bar, recorded_warnings(run_warnings):
        log = simulate(scenario, args.controller, duration, progress=update)
    out.mkdir(parents=True, exist_ok=True)
    log.save_npz(str(out / "log.npz"))
    log.save_csv(str(out / "log.csv"))
    with recorded_warnings(run_warnings):
        record = run_metrics(log, scenario)
    metrics = record.with_values(warnings=run_warnings + feasibility_warnings(scenario, run_warnings))
    for text in metrics.warnings:
        print(f"warning: {text}", file=sys.stderr)
    write_json(out / "metrics.json", metrics)
    if getattr(args, "record", False):
        from auv_drake.viz.recording import record_runs

        record_runs([log], scenario, out / "recording.html")
    print(
        f"{args.controller} on {scenario.name}: {metrics.duration_s:.1f} s simulated in "
        f"{log.wall_time_s:.2f} s ({metrics.realtime_factor:.0f}x real time); "
        f"max position deviation {_or_nan(metrics.max_position_deviation_m):.3f} m; "
        f"wrote {out}/metrics.json, log.npz, log.csv"
    )
    return EXIT_OK


def _cmd_synthesize(args: argparse.Namespace) -> int:
    from auv_drake.scenario import load_scenario
    from auv_drake.synthesis.report import format_design, format_synthesis_table, synthesis_to_json
    from auv_drake.synthesis.synthesize import synthesize

    scenario = load_scenario(args.scenario)
    if args.strict or args.bound_scale is not None:
        changes = {"mode": "strict"} if args.strict else {}
        if args.bound_scale is not None:
            changes["bound_scale"] = args.bound_scale
        import dataclasses

        scenario = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, **changes))
    result = synthesize(scenario, use_cache=not args.no_cache)
    print(format_synthesis_table(result))
    print(format_design(result))
    if args.out:
        write_json(Path(args.out), synthesis_to_json(result))
        print(f"wrote {args.out}")
    return EXIT_OK


def _controller_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    allowed = ("mpc", "rtmpc", "atmpc", "ilos-pid", "open-loop")
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"--controllers must be a comma-separated subset of {','.join(allowed)}, got {text!r}"
        )
    return names


def _cmd_suite(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from auv_drake.suite import load_suite, run_suite

    suite = load_suite(args.suite)
    duration = args.duration or suite.duration_s
    out = Path(args.out or f"results/suite-{suite.name}")
    done: dict[tuple[str, str], float] = {}
    with tqdm(total=duration * len(args.controllers) * len(suite.scenarios), desc="suite", unit="sim s",
              file=sys.stderr, leave=False, mininterval=0.5,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]") as bar:

        def progress(scenario: str, name: str, t: float) -> None:
            bar.set_description(f"suite ({scenario}, {name})")
            bar.update(t - done.get((scenario, name), 0.0))
            done[(scenario, name)] = t

        run_suite(suite, out, args.controllers, duration, progress=progress)
    print((out / "suite.md").read_text())
    print(f"wrote {out}/suite.md, suite.json, suite.png and one folder per scenario")
    return EXIT_OK


def _cmd_compare(args: argparse.Namespace) -> int:
    from auv_drake.compare import run_comparison
    from auv_drake.scenario import load_scenario

    if args.suite is not None:
        return _cmd_suite(args)
    scenario = load_scenario(args.scenario)
    duration = args.duration or scenario.simulation.duration_s
    out = Path(args.out or f"results/{scenario.name}")
    from tqdm import tqdm

    total = duration * len(args.controllers)
    done: dict[str, float] = {}
    with tqdm(
        total=total,
        desc="compare",
        unit="sim s",
        file=sys.stderr,
        leave=False,
        mininterval=0.5,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]",
    ) as bar:

        def progress(name: str, t: float) -> None:
            bar.set_description(f"compare ({name})")
            bar.update(t - done.get(name, 0.0))
            done[name] = t

        summary = run_comparison(scenario, out, args.controllers, duration, progress=progress)
    for text in summary.get("warnings", ()):  # after the progress bar has closed
        print(f"warning: {text}", file=sys.stderr)
    print((out / "summary.md").read_text())
    print(
        f"wrote {out}/summary.json, summary.md, */metrics.json, figures and recording.html "
        f"in {summary['wall_time_s']:.1f} s"
    )
    return EXIT_OK


def _cmd_diagram(args: argparse.Namespace) -> int:
    from auv_drake.scenario import load_scenario
    from auv_drake.simulation import build_diagram
    from auv_drake.viz.diagram_graph import render_diagram_svg

    scenario = load_scenario(args.scenario)
    built = build_diagram(scenario, args.controller)
    default = f"diagrams/{args.controller.replace('-', '_')}.svg"  # the name of the example script
    path = render_diagram_svg(built.diagram, Path(args.out or default), max_depth=2)
    print(f"wrote {path}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    from auv_drake.simulation import CONTROLLERS

    parser = _Parser(prog="auv-drake", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    simulate = commands.add_parser("simulate", help="run one controller on one scenario")
    simulate.add_argument("--controller", default="open-loop", choices=CONTROLLERS)
    simulate.add_argument("--scenario", default="paper", help="scenario name (auv_drake/scenarios/) or a YAML path")
    simulate.add_argument("--duration", type=_positive_float("--duration"), help="simulated seconds")
    simulate.add_argument("--out", help="output folder (default results/SCENARIO/CONTROLLER)")
    simulate.add_argument("--record", action="store_true", help="also write a Meshcat recording.html")
    simulate.set_defaults(handler=_cmd_simulate)

    compare = commands.add_parser(
        "compare", help="the paper comparison: mpc, rtmpc, atmpc and the ilos-pid baseline (the main job)"
    )
    compare.add_argument("--scenario", default="paper", help="scenario name (auv_drake/scenarios/) or a YAML path")
    compare.add_argument("--out", help="output folder (default results/SCENARIO)")
    compare.add_argument("--duration", type=_positive_float("--duration"), help="simulated seconds")
    compare.add_argument(
        "--controllers",
        type=_controller_list,
        default=["mpc", "rtmpc", "atmpc", "ilos-pid"],
        help="comma-separated, default mpc,rtmpc,atmpc,ilos-pid",
    )
    compare.add_argument(
        "--suite",
        nargs="?",
        const="default",
        help="run every scenario of a suite (name in auv_drake/scenarios/suites/ or a YAML path; default"
        " 'default') with every controller and write suite.md, suite.json, suite.png",
    )
    compare.set_defaults(handler=_cmd_compare)

    synth = commands.add_parser("synthesize", help="offline tube synthesis; prints a table, writes JSON")
    synth.add_argument("--scenario", default="paper", help="scenario name (auv_drake/scenarios/) or a YAML path")
    synth.add_argument("--out", help="JSON file to write")
    synth.add_argument("--strict", action="store_true", help="fail instead of certifying a fraction")
    synth.add_argument(
        "--bound-scale",
        type=_positive_float("--bound-scale"),
        help="certify exactly this multiple of the computed mismatch bound (or fail)",
    )
    synth.add_argument("--no-cache", action="store_true", help="recompute even if cached")
    synth.set_defaults(handler=_cmd_synthesize)

    diagram = commands.add_parser("diagram", help="render the system diagram of a controller to SVG")
    diagram.add_argument("--controller", default="atmpc", choices=CONTROLLERS)
    diagram.add_argument("--scenario", default="paper")
    diagram.add_argument("--out", help="SVG file (default diagrams/CONTROLLER.svg, with _ for -: open_loop.svg)")
    diagram.set_defaults(handler=_cmd_diagram)

    from auv_drake.bench import add_bench_parser
    from auv_drake.campaign import add_campaign_parser
    from auv_drake.falsification import add_falsify_parser

    add_campaign_parser(commands)
    add_bench_parser(commands)
    add_falsify_parser(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``auv-drake`` console script."""
    try:
        args = build_parser().parse_args(argv)
        return int(args.handler(args))
    except (UsageError, ConfigError) as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as error:  # noqa: BLE001 - the CLI's last line of defence
        bad_input = _bad_input_types()
        if isinstance(error, bad_input):
            print(f"error: {error}", file=sys.stderr)
            return EXIT_BAD_INPUT
        traceback.print_exc()
        print(f"internal error: {type(error).__name__}: {error}", file=sys.stderr)
        return EXIT_INTERNAL


def _bad_input_types() -> tuple[type[BaseException], ...]:
    types: list[type[BaseException]] = []
    try:
        from auv_drake.synthesis.synthesize import SynthesisError

        types.append(SynthesisError)
    except ImportError:
        pass
    return tuple(types)


if __name__ == "__main__":
    sys.exit(main())
