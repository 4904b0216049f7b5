"""Plant speed figures: wall time of a 100 s open-loop run, derivative evaluations per second.

Run: ``python benchmarks/bench_plant.py`` (medians of repeated runs).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from auv_drake.model.dynamics import state_derivative
from auv_drake.scenario import load_scenario
from auv_drake.simulation import build_diagram, simulate


def main(repeats: int = 5) -> None:
    scenario = load_scenario("paper")
    walls = [simulate(scenario, "open-loop", 100.0).wall_time_s for _ in range(repeats)]
    built = build_diagram(scenario, "open-loop")
    context = built.diagram.CreateDefaultContext()
    n = 20000
    start = time.perf_counter()
    for _ in range(n):
        built.diagram.EvalTimeDerivatives(context)
        context.SetTime(context.get_time() + 1e-9)  # invalidate the cache so each call recomputes
    diagram_rate = n / (time.perf_counter() - start)
    vehicle = built.plant.vehicle
    x = scenario.initial.state()
    tau = np.array([10.0, 0.0, 0.0])
    start = time.perf_counter()
    for _ in range(n):
        state_derivative(vehicle, x, tau, None, 0.2)
    numpy_rate = n / (time.perf_counter() - start)
    print(f"100 s open-loop simulation: median wall time {statistics.median(walls):.3f} s over {repeats} runs")
    print(f"diagram derivative evaluations: {diagram_rate:,.0f} /s (plant + sources through Drake)")
    print(f"numpy state_derivative:         {numpy_rate:,.0f} /s")


if __name__ == "__main__":
    main()
