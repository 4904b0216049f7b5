"""The ``auv-drake`` command line (SPEC 9).

Exit codes: 0 success; 2 bad input (a one-line message naming the field or file, no traceback);
1 internal failure.
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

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


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, default=_json_default) + "\n")


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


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


def _cmd_simulate(args: argparse.Namespace) -> int:
    from auv_drake.metrics import compute_metrics
    from auv_drake.scenario import load_scenario
    from auv_drake.simulation import simulate

    scenario = load_scenario(args.scenario)
    duration = args.duration or scenario.simulation.duration_s
    out = Path(args.out or f"results/{scenario.name}/{args.controller}")
    bar, update = _progress_bar(duration, f"{args.controller} on {scenario.name}")
    with bar:
        log = simulate(scenario, args.controller, duration, progress=update)
    out.mkdir(parents=True, exist_ok=True)
    log.save_npz(str(out / "log.npz"))
    log.save_csv(str(out / "log.csv"))
    metrics = compute_metrics(log, scenario)
    _write_json(out / "metrics.json", metrics)
    if getattr(args, "record", False):
        from auv_drake.viz.recording import record_runs

        record_runs([log], scenario, out / "recording.html")
    print(
        f"{args.controller} on {scenario.name}: {metrics['duration_s']:.1f} s simulated in "
        f"{log.wall_time_s:.2f} s ({metrics['realtime_factor']:.0f}x real time); "
        f"max position deviation {metrics.get('max_position_deviation_m', float('nan')):.3f} m; "
        f"wrote {out}/metrics.json, log.npz, log.csv"
    )
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    from auv_drake.simulation import CONTROLLERS

    parser = _Parser(prog="auv-drake", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    simulate = commands.add_parser("simulate", help="run one controller on one scenario")
    simulate.add_argument("--controller", default="open-loop", choices=CONTROLLERS)
    simulate.add_argument("--scenario", default="paper", help="scenario name in diagrams/ or a YAML path")
    simulate.add_argument("--duration", type=_positive_float("--duration"), help="simulated seconds")
    simulate.add_argument("--out", help="output folder (default results/SCENARIO/CONTROLLER)")
    simulate.add_argument("--record", action="store_true", help="also write a Meshcat recording.html")
    simulate.set_defaults(handler=_cmd_simulate)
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
