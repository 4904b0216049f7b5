"""Time the path guidance's per-step update against its solve (``docs/performance.md``).

Run: ``python benchmarks/guidance_update.py [--scenario helix] [--duration 40] [--repeats 5]``.
Records every guidance call (memory and inputs) of a closed-loop ``mpc`` run, then replays them
through a fresh :class:`~auv_drake.control.guidance.path_guidance.UnderactuatedGuidance` whose
statistics time its steps, and prints the medians of ``guidance.update`` (everything but the
solver chain) and ``guidance.solve`` (the chain) and the median of their per-step ratio. Both are
measured in the same run: the ratio is what carries over between machines and loads.
"""

from __future__ import annotations

import argparse

import numpy as np

from auv_drake.control.statistics import Statistics
from auv_drake.scenario import load_scenario
from auv_drake.simulation import build_diagram, simulate
from auv_drake.systems.guidance import make_guidance_system


def record_guidance_calls(scenario_name: str, duration_s: float) -> list[tuple]:
    """``(memory, state, preview, current)`` of every guidance step of an ``mpc`` run."""
    scenario = load_scenario(scenario_name)
    built = build_diagram(scenario, "mpc", timing=False)
    guidance = built.controller.guidance.guidance
    calls: list[tuple] = []
    step = guidance.step

    def recording_step(state, preview, current=None):
        calls.append((guidance.get_memory(), np.array(state), np.array(preview),
                      None if current is None else np.array(current)))
        return step(state, preview, current)

    guidance.step = recording_step
    simulate(scenario, "mpc", duration_s, built=built)
    return calls


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="guidance_update", description=__doc__)
    parser.add_argument("--scenario", default="helix")
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds recorded (default 40)")
    parser.add_argument("--repeats", type=int, default=5, help="replays of the recorded calls (default 5)")
    args = parser.parse_args(argv)
    calls = record_guidance_calls(args.scenario, args.duration)
    guidance = make_guidance_system(load_scenario(args.scenario)).guidance
    guidance.stats = Statistics(timing=True)
    for _ in range(args.repeats):
        for memory, state, preview, current in calls:
            guidance.set_memory(memory)
            guidance.step(state, preview, current)
    update = np.asarray(guidance.stats.samples["guidance.update"]) * 1e3
    solve = np.asarray(guidance.stats.samples["guidance.solve"]) * 1e3
    print(f"{len(calls)} calls x {args.repeats}: update median {np.median(update):.4f} ms, "
          f"solve median {np.median(solve):.4f} ms, update / solve median {np.median(update / solve):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
