"""Fault handling in the control loop: injected faults are survived and counted."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pydrake.solvers import MathematicalProgramResult, SolverInterface

from auv_drake.compare import resolve_synthesis
from auv_drake.metrics import compute_metrics
from auv_drake.scenario import load_scenario
from auv_drake.simulation import build_diagram, simulate


@pytest.fixture(scope="module")
def certified():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return resolve_synthesis(load_scenario("paper-certified"))


class _FaultySolver:
    """Wraps a real Drake solver: the next ``budget`` calls fail (or raise), then it solves again."""

    def __init__(self, solver, budget: int, raise_error: bool) -> None:
        self._solver, self.budget, self._raise = solver, budget, raise_error

    def Solve(self, *args, **kwargs):  # noqa: N802 - Drake's name
        if self.budget > 0:
            self.budget -= 1
            if self._raise:
                raise RuntimeError("injected solver exception")
            return MathematicalProgramResult()  # not solved: is_success() is False
        return self._solver.Solve(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._solver, name)


def _inject(objects, budget: int, raise_error: bool) -> int:
    """Replace every Drake solver held by the given controller objects; return how many."""
    count = 0
    for obj in objects:
        for name, value in list(vars(obj).items()):
            if isinstance(value, SolverInterface):
                setattr(obj, name, _FaultySolver(value, budget, raise_error))
                count += 1
    return count


def _miss_warm_start(warm, budget: int) -> None:
    """Make the active-set warm start report a miss for ``budget`` calls (so the solvers run)."""
    solve = warm.solve
    left = {"n": budget}

    def missing(*args, **kwargs):
        if left["n"] > 0:
            left["n"] -= 1
            return None
        return solve(*args, **kwargs)

    warm.solve = missing


def _run_with_injection(scenario, synthesis, raise_error: bool, duration: float = 30.0):
    built = build_diagram(scenario, "atmpc", synthesis=synthesis)
    tube = built.controller.tube_mpc.controller
    injected = {"n": 0}

    def progress(t: float) -> None:
        if t == 15.0:  # in tube mode: every channel's solvers (warm start included) fail 10 calls
            chains = [ocp.solvers for ocp in tube.ocps.values()]
            injected["n"] = _inject(chains, 10, raise_error)
            for chain in chains:  # the active-set warm start (LAPACK, no Drake solver) misses too
                if chain.warm is not None:
                    _miss_warm_start(chain.warm, 10)

    log = simulate(scenario, "atmpc", duration, progress=progress, built=built)
    assert injected["n"] >= 3  # at least one solver per channel was replaced
    return log, compute_metrics(log, scenario)


def test_forced_solver_failure_falls_back_and_is_counted(certified) -> None:
    scenario, synthesis = certified
    log, metrics = _run_with_injection(scenario, synthesis, raise_error=False)
    assert metrics["duration_s"] == pytest.approx(30.0)
    assert np.all(np.isfinite(log.state))
    assert metrics["qp_failures"] >= 3 and metrics["fallbacks"] >= 3
    assert metrics["constraint_violations"]["input"] == 0


def test_solver_exception_is_survived_and_counted(certified) -> None:
    scenario, synthesis = certified
    log, metrics = _run_with_injection(scenario, synthesis, raise_error=True)
    assert metrics["duration_s"] == pytest.approx(30.0)
    assert np.all(np.isfinite(log.state))
    assert metrics["faults"]["tube_mpc"]["solver_exceptions"] >= 1
    assert metrics["fallbacks"] >= metrics["faults"]["tube_mpc"]["solver_exceptions"]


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


def test_a_plant_the_integrator_gives_up_on_ends_the_run_as_diverged_not_as_an_exception() -> None:
    """A mission written as a user might (a climbing helix whose start lies 68 m from the release, a
    0.3 m/s current from the south-west): ``ilos-pid`` reverses and pitches the vehicle towards the
    vertical, where the Euler-angle kinematics is singular, and Drake's integrator gives up at about
    25 s. ``simulate`` returns the log up to there with one non-finite last row, ``metrics.json``
    says ``diverged`` and when it stopped, and ``summary.md``'s analysis says so."""
    from auv_drake.analysis.records import RunMetrics
    from auv_drake.analysis.report_notes import analysis_notes

    scenario = load_scenario("helix", {
        "vehicle": {"delta_cd": -0.25},
        "initial": {"position_m": [3.0, -2.0, 1.0], "yaw_deg": -40.0},
        "reference": {"shape": "helix", "parameters": {"center_m": [0.0, -35.0, 0.0], "radius_m": 35.0,
                                                       "angular_rate_rad_s": -0.03, "descent_rate_m_s": -0.01}},
        "disturbance": {"current_velocity_m_s": [0.21, 0.21, 0.0]}})
    log = simulate(scenario, "ilos-pid", 40.0)
    metrics = compute_metrics(log, scenario)
    stopped = metrics["simulation_stopped"]
    assert 5.0 < stopped["time_s"] < 40.0 and "step smaller than minimum allowed" in stopped["message"]
    assert metrics["diverged"] and log.time[-1] == pytest.approx(stopped["time_s"])
    assert np.all(np.isfinite(log.state[:-1])) and not np.any(np.isfinite(log.state[-1]))
    assert all(len(array) == len(log.time) for array in (log.actuation, log.reference_pose, log.disturbance,
                                                           *log.signals.values()))
    notes = analysis_notes(scenario, {"ilos-pid": RunMetrics.from_json_dict(metrics)}, None)
    assert notes[0].startswith("- **`ilos-pid` diverged**: the simulation stopped at")
