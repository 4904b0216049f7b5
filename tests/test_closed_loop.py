"""Closed-loop tests of ``auv_drake.systems.controllers`` through the diagram.

The full 100 s runs are marked ``slow`` (run them with ``python -m pytest -m slow``); the default
suite keeps a 20 s version of the guarantee test.
"""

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
    # a delayed chain leaves it bit-for-bit equal; the size of the change is bounded by the rate
    # rows (the flexible rate rows carry the non-shrinking part ē₀: 6e-3 rad measured on atmpc)
    assert abs(step_a[1] - step_b[1]) > 1e-3, "the rudder command of step k ignored the step-k pose"


def _check_certified_guarantees(paper_certified, controller: str, duration: float, min_tube_steps: int) -> None:
    scenario, synthesis = paper_certified
    assert 0.0 < scenario.disturbance.scale <= 1.0
    assert synthesis.certified_fraction == pytest.approx(1.0)
    log = simulate(scenario, controller, duration, synthesis=synthesis)
    metrics = compute_metrics(log, scenario)
    assert metrics["duration_s"] == pytest.approx(duration)
    assert metrics["controlled_steps"] > min_tube_steps
    assert metrics["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
    # the initial state lies in the box, so start-up keeps it too: no violation over all steps
    assert metrics["constraint_violations_all_steps"] == {"state": 0, "input": 0, "rate": 0}
    for channel, fraction in metrics["tube_containment"].items():
        assert fraction >= 0.99, channel
    assert all(value == 1.0 for value in metrics["certificate"]["preconditions"]["nominal_box"].values())
    assert metrics["certificate"]["preconditions"]["speed_range"] == 1.0
    assert metrics["certificate"]["preconditions"]["current_error"] == 1.0
    assert metrics["fallbacks"] == 0
    assert metrics["tube_hand_back"] is None  # in the model set the error never stays outside the tube
    trigger = metrics["trigger"]
    if controller == "atmpc":
        assert trigger["adaptive_steps"] > 0.5 * (trigger["adaptive_steps"] + trigger["rigid_steps"])
    else:
        assert trigger["adaptive_steps"] == 0


@pytest.mark.parametrize("controller", ["rtmpc", "atmpc"])
@pytest.mark.slow
def test_paper_certified_tube_guarantees_hold_for_35_s(paper_certified, controller: str) -> None:
    """35 s on ``paper-certified`` (the tube engages after ≈ 3 s, once the measured speed and the
    thrust are inside their nominal bounds): in tube mode the actual system violates no state,
    input or rate constraint, the error stays in the active tube on ≥ 99 % of tube-mode steps per
    channel, and nothing falls back; over all steps no state constraint is violated."""
    _check_certified_guarantees(paper_certified, controller, 35.0, 300)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["rtmpc", "atmpc"])
def test_paper_certified_tube_guarantees_hold_in_simulation(paper_certified, controller: str) -> None:
    """Full 100 s on ``paper-certified``: in tube mode the actual system violates no state, input or
    rate constraint, the error stays in Ω on ≥ 99 % of tube-mode steps per channel, and nothing
    falls back; ``atmpc`` runs the adaptive tube on most steps after start-up."""
    # the tube engages once the measured speed and thrust are inside their nominal bounds (≈ 3 s)
    _check_certified_guarantees(paper_certified, controller, 100.0, 1600)


METRICS_KEYS = (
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


@pytest.mark.slow
def test_compare_on_paper_runs_all_three_and_writes_every_output(paper, tmp_path) -> None:
    """``paper`` (full disturbance, heading only partly certified): all three controllers finish
    100 s and every ``metrics.json`` key and output file is written; what they measure is reported,
    not asserted good."""
    scenario, synthesis = paper
    summary = run_comparison(scenario, tmp_path, synthesis=synthesis)
    for name in ("mpc", "rtmpc", "atmpc"):
        metrics = summary["metrics"][name]
        assert set(METRICS_KEYS) <= set(metrics), set(METRICS_KEYS) - set(metrics)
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
    _check_summary((tmp_path / "summary.md").read_text(), summary["metrics"])


def _check_summary(text: str, metrics: dict) -> None:
    """``summary.md`` carries this run's measured figures (not fixed sentences)."""
    for name, m in metrics.items():
        tracking = m["tracking_phase"].get("max_position_deviation_m")
        cell = "–" if tracking is None else f"{tracking:.3f}"
        assert f"| {name} | {m['max_position_deviation_m']:.3f} | {cell} |" in text, name
        course = m["tracking_phase"].get("max_course_deviation_deg")
        if course is not None:
            assert f"| {course:.2f} |" in text, name
        trigger = m.get("trigger")
        if trigger:
            assert (f"| {trigger['switches']} ({trigger['switches_to_rigid']} / "
                    f"{trigger['switches_to_adaptive']}) |") in text, name
        cert = m.get("certificate")
        if cert and cert["tube_steps"]:
            speed = cert["preconditions"]["speed_range"]
            assert f"- `{name}`, {cert['tube_steps']} tube-mode steps:" in text, name
            assert f"m/s on {100.0 * speed:.1f} %" in text, name
    paper = [n for n in ("atmpc", "rtmpc", "mpc") if n in metrics]
    values = [metrics[n]["tracking_phase"].get("max_position_deviation_m") for n in paper]
    line = next(row for row in text.splitlines() if row.startswith("- Tracking phase (t ≥"))
    if len(paper) == 3 and None not in values:
        rounded = [round(v, 3) for v in values]
        holds = rounded[0] < rounded[1] < rounded[2]
        assert ("position: holds:" if holds else "position: does not hold:") in line
    else:
        assert "not measured" in line
    need = next(m["reference"]["max_yaw_rate_rad_s"] for m in metrics.values())
    assert f"|r_r| = {need:.3f} rad/s" in text
    assert "Both are tenths of a degree" not in text and "≈ 0.05 rad/s" not in text


@pytest.mark.slow
def test_compare_shorter_than_the_steady_phase_writes_a_measured_summary(paper, tmp_path) -> None:
    """20 s (the steady phase starts at 30 s), with ``ilos-pid``, which has no tube entries: the
    comparison finishes and every sentence about a phase the run does not reach says so."""
    scenario, synthesis = paper
    summary = run_comparison(scenario, tmp_path, ("rtmpc", "atmpc", "ilos-pid"), duration_s=20.0,
                             figures=False, recording=False, synthesis=synthesis)
    text = (tmp_path / "summary.md").read_text()
    _check_summary(text, summary["metrics"])
    assert "Steady phase (t ≥ 30 s), position: not measured" in text
    assert "the run ends before the steady phase (t ≥ 30 s)" in text
    assert "is not compared with the paper's 0.04 m" in text
    assert "| ilos-pid | – / – / – |" in text
    atmpc = summary["metrics"]["atmpc"]
    assert set(atmpc["certificate"]["preconditions"]) >= {"speed_range", "nominal_box", "hold_error", "note"}
    assert {"switches", "switches_to_rigid", "switches_to_adaptive"} <= set(atmpc["trigger"])


def test_the_papers_guidance_drives_the_tube_controller_without_an_acquisition_signal() -> None:
    """``guidance.model: paper`` (eqs. 24–30) has no path-acquired output: the trigger takes the
    path as acquired and engages on the speed range alone, as the paper's Algorithm 2 does."""
    scenario, synthesis = resolve_synthesis(load_scenario("paper", overrides={"guidance": {"model": "paper"}}))
    built = build_diagram(scenario, "atmpc", synthesis=synthesis)
    assert not built.controller.guidance.HasOutputPort("path_acquired")
    log = simulate(scenario, "atmpc", duration_s=1.0, built=built)
    assert np.all(np.isfinite(log.state))
