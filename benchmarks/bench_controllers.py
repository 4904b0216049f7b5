"""Controller timing (``docs/performance.md``): the same code as ``auv-drake bench``.

Run: ``python benchmarks/bench_controllers.py [--steps N] [--out FILE] [--no-cvxpy] [--no-scaling]``.
Prints the Table 6 analogue beside the paper's numbers, the breakdown, the cvxpy ratio and the
scaling table; writes the JSON report with ``--out``.
"""

from __future__ import annotations

import argparse
import sys

from auv_drake.bench import add_bench_parser


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_controllers")
    commands = parser.add_subparsers(dest="command")
    add_bench_parser(commands)
    args = parser.parse_args(["bench", *(sys.argv[1:] if argv is None else argv)])
    return int(args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
