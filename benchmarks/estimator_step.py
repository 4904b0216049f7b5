"""Time one current-estimator step (``docs/performance.md``).

Run: ``python benchmarks/estimator_step.py [--steps N]``. Prints the median and the 90th percentile
of ``CurrentEstimator.step`` on a state taken from the plant in a 0.1 m/s cross current, beside the
median of one plant-derivative evaluation measured in the same run (the ratio is what carries over
between machines).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from auv_drake.control.estimation.current_estimator import CurrentEstimator
from auv_drake.control.estimation.estimator_config import EstimatorConfig
from auv_drake.model.dynamics import state_derivative
from auv_drake.model.vehicle import load_vehicle

PERIOD_S = 0.05
ACTUATION_LIMITS = np.array([15.0, np.deg2rad(20.0), np.deg2rad(14.0)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="estimator_step", description=__doc__)
    parser.add_argument("--steps", type=int, default=2000, help="timed steps (default 2000)")
    args = parser.parse_args(argv)
    vehicle = load_vehicle()
    state = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    actuation = np.array([6.0, 0.0, 0.0])
    current = np.array([0.0, 0.1, 0.0])
    estimator = CurrentEstimator(vehicle, EstimatorConfig(), PERIOD_S, ACTUATION_LIMITS)
    estimator.step(state, actuation)
    moved = state + PERIOD_S * state_derivative(vehicle, state, actuation, None, 0.0, current)
    step_times, derivative_times = [], []
    for _ in range(args.steps):
        start = time.perf_counter()
        estimator.step(moved, actuation)
        step_times.append(time.perf_counter() - start)
        start = time.perf_counter()
        state_derivative(vehicle, moved, actuation, None, 0.0, current)
        derivative_times.append(time.perf_counter() - start)
    step_ms = 1e3 * np.asarray(step_times)
    derivative_ms = 1e3 * np.asarray(derivative_times)
    print(f"estimator step: median {np.median(step_ms):.3f} ms, p90 {np.percentile(step_ms, 90):.3f} ms "
          f"({args.steps} steps)")
    print(f"plant derivative: median {np.median(derivative_ms):.3f} ms; "
          f"ratio step/derivative {np.median(step_ms) / np.median(derivative_ms):.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
