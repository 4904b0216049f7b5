"""Fault handling in the control loop (issue 7): injected faults are survived and counted."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from auv_drake.compare import resolve_synthesis
from auv_drake.metrics import compute_metrics
from auv_drake.scenario import load_scenario
from auv_drake.simulation import simulate


@pytest.fixture(scope="module")
def certified():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return resolve_synthesis(load_scenario("paper-certified"))


def test_nan_measurement_holds_the_command_and_is_counted(certified) -> None:
    scenario, synthesis = certified
    faulty = scenario.replace(
        faults=load_scenario("paper", {"faults": {"nan_measurement_times_s": [5.0, 12.0, 12.05, 25.0]}}).faults
    )
    log = simulate(faulty, "atmpc", 30.0, synthesis=synthesis)
    metrics = compute_metrics(log, faulty)
    assert metrics["faults"]["tube_mpc"]["non_finite_measurements"] == 4
    assert metrics["faults"]["lmpc"]["non_finite_measurements"] == 4
    assert np.all(np.isfinite(log.state)) and np.all(np.isfinite(log.actuation))
    k = int(round(12.0 / scenario.simulation.control_period_s))
    np.testing.assert_array_equal(log.actuation[k], log.actuation[k - 1])  # held over the faulty period
    assert metrics["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
