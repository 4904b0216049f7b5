"""Controller benchmark (``docs/performance.md``): ``auv-drake bench`` and the cvxpy reference of the online OCPs.

The CLI wires it with::

    from auv_drake.bench import add_bench_parser
    add_bench_parser(commands)          # in build_parser(); the handler is run_bench_command

``run_bench_command(args) -> int`` prints the tables and writes the JSON report (``--out``).

Also here, because the tests and benchmarks use them and the control loop never does:
:mod:`.cvxpy_reference` (the online OCPs in cvxpy), :mod:`.flexible_nlp` (the flexible-tube OCP of
eq. 38 written out, the reference of the fast QP), :mod:`.stand_in` (made-up channel tubes) and
:mod:`.timing` (``python -m auv_drake.bench.timing``: OSQP against Clarabel per OCP).
"""

from __future__ import annotations

import argparse

__all__ = ["add_bench_parser", "run_bench_command"]


def _positive_int(name: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {text!r}") from None
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{name}: must be positive, got {value}")
        return value

    return parse


def _controllers(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in ("mpc", "rtmpc", "atmpc")]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"--controllers: unknown {', '.join(bad) or '(empty)'}; "
                                         "choose from mpc, rtmpc, atmpc")
    return names


def add_bench_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``bench`` sub-command to an ``argparse`` sub-parsers object; returns its parser."""
    bench = subparsers.add_parser("bench", help="controller timing per control step, cvxpy ratio, scaling")
    bench.add_argument("--scenario", default="paper", help="scenario name (auv_drake/scenarios/) or a YAML path")
    bench.add_argument("--steps", type=_positive_int("--steps"), default=2000,
                       help="control steps per controller run (default 2000 = 100 s)")
    bench.add_argument("--out", help="JSON report to write")
    bench.add_argument("--controllers", type=_controllers, default=["mpc", "rtmpc", "atmpc"],
                       help="comma-separated, default mpc,rtmpc,atmpc")
    bench.add_argument("--cvxpy-steps", type=_positive_int("--cvxpy-steps"), default=200,
                       help="recorded steps replayed against the cvxpy reference per controller")
    bench.add_argument("--no-cvxpy", action="store_true", help="skip the cvxpy comparison")
    bench.add_argument("--no-scaling", action="store_true", help="skip the scaling table")
    bench.set_defaults(handler=run_bench_command)
    return bench


def run_bench_command(args: argparse.Namespace) -> int:
    """Handler of ``auv-drake bench``: run, print the tables, write ``--out``; returns the exit code."""
    import sys

    from auv_drake.bench.runner import format_report, run_bench, write_report

    report = run_bench(args.scenario, args.steps, tuple(args.controllers), cvxpy=not args.no_cvxpy,
                       cvxpy_steps=args.cvxpy_steps, scaling=not args.no_scaling,
                       progress=lambda text: print(text, file=sys.stderr))
    print(format_report(report), end="")
    if args.out:
        write_report(report, args.out)
        print(f"wrote {args.out}")
    return 0
