"""RTMPC: LMPC guidance, event trigger and rigid-tube MPC tracking the paper's path, wired by hand.

The paper's rigid-tube baseline (Chen & Bian 2023) as eight Drake ``LeafSystem``s in one
``DiagramBuilder``: the REMUS 100 plant, the sinusoidal disturbance with the ocean current, the
reference path, the ocean-current estimator, the LMPC guidance (speed commands), the
water-relative velocity transform, the event trigger with the ``rigid`` policy (start-up mode,
then the rigid tube from offline LMIs for good, never the flexible tube) and the three channels'
tube MPC. Every connection is made by port name. This is the diagram
``auv_drake.simulation.build_diagram(scenario, "rtmpc")`` builds (there the guidance, trigger and
tube MPC sit in a ``PathTrackingController`` subdiagram), and it gives the same run. It differs
from ``diagrams/atmpc.py`` only in the trigger's policy.

Run it from the repository root::

    python diagrams/rtmpc.py                      # 20 s of the paper scenario
    python diagrams/rtmpc.py --duration 100 --scenario paper-certified

It prints the tracking figures and writes ``results/diagrams/rtmpc/recording.html`` (Meshcat,
plays offline), ``log.npz`` and ``diagrams/rtmpc.svg`` (needs Graphviz ``dot``).
"""

from __future__ import annotations

import sys

from _tube_loop import build_tube_loop, run_example
from pydrake.systems.framework import Diagram
from pydrake.systems.primitives import VectorLogSink

from auv_drake.scenario import Scenario
from auv_drake.synthesis.results import TubeSynthesis

POLICY = "rigid"  # the trigger: start-up, then the rigid tube for good, never the flexible tube


def build(scenario: Scenario, synthesis: TubeSynthesis) -> tuple[Diagram, dict[str, VectorLogSink]]:
    """The closed loop with the rigid-tube MPC, and its loggers by signal name (the wiring is
    :func:`_tube_loop.build_tube_loop`, shared with the other tube example)."""
    return build_tube_loop(scenario, synthesis, "rtmpc", POLICY)


def main(argv: list[str] | None = None) -> int:
    """Build, run for ``--duration`` seconds, report; returns the exit code."""
    return run_example("rtmpc", __doc__, build, argv)


if __name__ == "__main__":
    sys.exit(main())
