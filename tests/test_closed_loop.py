"""Closed-loop tests of ``auv_drake.systems.controllers`` through the diagram (issue 4)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from auv_drake.compare import resolve_synthesis, run_comparison
from auv_drake.metrics import compute_metrics
from auv_drake.scenario import load_scenario
from auv_drake.simulation import build_diagram, simulate


@pytest.fixture(scope="module")
def paper_certified():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return resolve_synthesis(load_scenario("paper-certified"))


@pytest.fixture(scope="module")
def paper():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return resolve_synthesis(load_scenario("paper"))


@pytest.mark.parametrize("controller", ["mpc", "atmpc"])
def test_input_at_step_k_depends_on_measurement_at_step_k(paper, controller: str) -> None:
    """Turn the vehicle's heading by 0.1 rad exactly at t_k (before the update at t_k fires): the
    actuation the plant receives on [t_k, t_{k+1}) must already differ. The tube MPC itself reads only
    velocities, so a change of pose reaches it only through the LMPC (and the trigger): a chain that
    added a sample of delay per stage would leave this step's input bit-for-bit unchanged."""
    scenario, synthesis = paper
    period = scenario.simulation.control_period_s
    t_k = 400 * period  # 20 s: the tube is engaged
    applied = []
    for offset in (0.0, 0.1):
        built = build_diagram(scenario, controller, synthesis=synthesis)
        simulator = Simulator(built.diagram)
        simulator.Initialize()
        simulator.AdvanceTo(t_k)  # stops at t_k before handling the events at t_k
        context = simulator.get_mutable_context()
        plant_context = built.plant.GetMyMutableContextFromRoot(context)
        before = built.plant.GetInputPort("actuation").Eval(plant_context).copy()
        state = plant_context.get_continuous_state_vector().CopyToVector()
        state[4] += offset
        built.plant.set_state(plant_context, state)
        simulator.AdvanceTo(t_k + 0.5 * period)
        plant_context = built.plant.GetMyContextFromRoot(simulator.get_context())
        applied.append((before, built.plant.GetInputPort("actuation").Eval(plant_context).copy()))
    (before_a, step_a), (before_b, step_b) = applied
    np.testing.assert_array_equal(before_a, before_b)  # same history up to t_k
    assert abs(step_a[1] - step_b[1]) > 1e-2, "the rudder command of step k ignored the step-k pose"


@pytest.mark.parametrize("controller", ["rtmpc", "atmpc"])
def test_paper_certified_tube_guarantees_hold_in_simulation(paper_certified, controller: str) -> None:
    """Full 100 s on ``paper-certified``: in tube mode the actual system violates no state, input or
    rate constraint, the error stays in Ω on ≥ 99 % of tube-mode steps per channel, and nothing
    falls back; ``atmpc`` runs the adaptive tube on most steps after start-up."""
    scenario, synthesis = paper_certified
    assert 0.0 < scenario.disturbance.scale <= 1.0
    assert synthesis.certified_fraction == pytest.approx(1.0)
    log = simulate(scenario, controller, 100.0, synthesis=synthesis)
    metrics = compute_metrics(log, scenario)
    assert metrics["duration_s"] == pytest.approx(100.0)
    assert metrics["controlled_steps"] > 1800
    assert metrics["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
    for channel, fraction in metrics["tube_containment"].items():
        assert fraction >= 0.99, channel
    assert metrics["fallbacks"] == 0
    trigger = metrics["trigger"]
    if controller == "atmpc":
        assert trigger["adaptive_steps"] > 0.5 * (trigger["adaptive_steps"] + trigger["rigid_steps"])
    else:
        assert trigger["adaptive_steps"] == 0


SPEC9_KEYS = (
    "controller",
    "scenario",
    "duration_s",
    "max_position_deviation_m",
    "max_axis_deviation_m",
    "max_pitch_deviation_deg",
    "max_yaw_deviation_deg",
    "integral_deviation",
    "step_time_ms",
    "realtime_factor",
    "constraint_violations",
    "tube_containment",
    "qp_failures",
    "fallbacks",
    "trigger",
    "certified_fraction",
    "tracking_phase",
)


def test_compare_on_paper_runs_all_three_and_writes_every_output(paper, tmp_path) -> None:
    """``paper`` (full disturbance, heading only partly certified): all three controllers finish
    100 s and every SPEC 9 output is written; what they measure is reported, not asserted good."""
    scenario, synthesis = paper
    summary = run_comparison(scenario, tmp_path, synthesis=synthesis)
    for name in ("mpc", "rtmpc", "atmpc"):
        metrics = summary["metrics"][name]
        assert set(SPEC9_KEYS) <= set(metrics), set(SPEC9_KEYS) - set(metrics)
        assert metrics["duration_s"] == pytest.approx(100.0)
        assert not metrics["diverged"]
        assert (tmp_path / name / "metrics.json").stat().st_size > 0
        assert set(metrics["step_time_ms"]) == {"mean", "median", "p99", "max"}
    for name in (
        "summary.json",
        "summary.md",
        "recording.html",
        "fig3_trajectory.png",
        "fig4_deviation.png",
        "fig5_integral_deviation.png",
        "fig6_speeds.png",
        "fig7_inputs.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    text = (tmp_path / "summary.md").read_text()
    assert "Table 5" in text and "Table 6" in text and "0.38" in text and "10.25" in text
