"""ATMPC: LMPC guidance, event trigger and tube MPC tracking the paper's path, wired by hand.

The paper's controller (Chen & Bian 2023, Algorithm 2) as eight Drake ``LeafSystem``s in one
``DiagramBuilder``: the REMUS 100 plant, the sinusoidal disturbance with the ocean current, the
reference path, the ocean-current estimator, the LMPC guidance (speed commands), the
water-relative velocity transform, the event trigger (start-up / rigid / flexible tube) and the
three channels' tube MPC. Every connection is made by port name. This is the diagram
``auv_drake.simulation.build_diagram(scenario, "atmpc")`` builds (there the guidance, trigger and
tube MPC sit in a ``PathTrackingController`` subdiagram), and it gives the same run.

Run it from the repository root::

    python diagrams/atmpc.py                      # 20 s of the paper scenario
    python diagrams/atmpc.py --duration 100 --scenario paper-certified

It prints the tracking figures and writes ``results/diagrams/atmpc/recording.html`` (Meshcat,
plays offline), ``log.npz`` and ``diagrams/atmpc.svg`` (needs Graphviz ``dot``).
"""

from __future__ import annotations

import sys

from _tube_loop import build_tube_loop, run_example
from pydrake.systems.framework import Diagram
from pydrake.systems.primitives import VectorLogSink

from auv_drake.scenario import Scenario
from auv_drake.synthesis.results import TubeSynthesis

POLICY = "event"  # the trigger: start-up, then the rigid or the flexible tube as the events say


def build(scenario: Scenario, synthesis: TubeSynthesis) -> tuple[Diagram, dict[str, VectorLogSink]]:
    """The closed loop with the event-triggered tube MPC, and its loggers by signal name (the wiring is
    :func:`_tube_loop.build_tube_loop`, shared with the other tube example)."""
    return build_tube_loop(scenario, synthesis, "atmpc", POLICY)


def main(argv: list[str] | None = None) -> int:
    """Build, run for ``--duration`` seconds, report; returns the exit code."""
    return run_example("atmpc", __doc__, build, argv)


if __name__ == "__main__":
    sys.exit(main())
