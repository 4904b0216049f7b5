"""``metrics.json`` figures on hand-built :class:`SimulationLog` objects: trigger switches, the
certificate preconditions (``docs/design.md`` §11) and the reference figures, each with a negative
control whose count or fraction is known in advance."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from auv_drake.compare import write_json
from auv_drake.metrics import compute_metrics, reference_figures
from auv_drake.metrics_certificate import certificate_figures
from auv_drake.metrics_constraints import constraint_figures, mode_switches
from auv_drake.scenario import load_scenario
from auv_drake.simulation import SimulationLog

PERIOD = 0.05
CHANNELS = ("surge", "heading", "depth")
SURGE_SPEED = 1.05
# rigid tightened boxes of the fake synthesis (heading: v, r; depth: w, q)
TIGHT = {"surge": (np.array([0.04]), np.array([1.16])),
         "heading": (np.array([-0.05, -0.055]), np.array([0.05, 0.055])),
         "depth": (np.array([-0.05, -0.05]), np.array([0.05, 0.05]))}
INPUT_TIGHT = {"surge": 12.0, "heading": 0.2, "depth": 0.2}


def _synthesis() -> SimpleNamespace:
    def channel(name: str) -> SimpleNamespace:
        lower, upper = TIGHT[name]
        tightening = SimpleNamespace(
            state_lower=lower - 0.01, state_upper=upper + 0.01,
            state_lower_tightened=lower, state_upper_tightened=upper,
            input_max_tightened=INPUT_TIGHT[name],
        )
        speed_range = (0.0, 1.2) if name == "surge" else (0.96, 1.16)
        return SimpleNamespace(tightening=tightening, speed_range=speed_range)

    return SimpleNamespace(channel=channel)


def _log(mode: list[int] | np.ndarray, controller: str = "atmpc") -> SimulationLog:
    """A run at constant ``u = 1.05`` m/s on the x axis with the given mode sequence; nominal equal to the
    measured velocity, small inputs: every precondition holds on every step until a test breaks one."""
    mode = np.asarray(mode, float)
    n = len(mode)
    time = PERIOD * np.arange(n)
    velocity = np.tile([SURGE_SPEED, 0.0, 0.0, 0.0, 0.01], (n, 1))
    pose = np.column_stack([SURGE_SPEED * time, np.zeros((n, 4))])
    reference_velocity = np.tile([1.0, 0.0, 0.0, 0.0, 0.0], (n, 1))
    reference_velocity[:, 4] = 0.03 * np.sin(0.1 * time)
    reference_velocity[n // 2, 4] = -0.047  # the largest |r_r|
    actuation = np.tile([5.0, 0.01, 0.0], (n, 1))
    return SimulationLog(
        controller=controller,
        scenario="synthetic",
        time=time,
        state=np.hstack([pose, velocity]),
        actuation=actuation,
        reference_pose=pose.copy(),
        reference_velocity=reference_velocity,
        disturbance=np.zeros((n, 5)),
        signals={
            "mode": mode[:, None],
            "tube_level": np.full((n, 3), 0.5),
            "nominal_velocity": velocity.copy(),
            "nominal_actuation": actuation.copy(),
            "unsaturated_actuation": actuation.copy(),
        },
        wall_time_s=1.0,
        synthesis=_synthesis(),
    )


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper")


def _tube_mode(n: int = 40, startup: int = 10) -> np.ndarray:
    mode = np.full(n, 2)
    mode[:startup] = 0
    return mode


def test_mode_switches_count_rigid_adaptive_changes_only() -> None:
    # 0→2 and 2→0 and 0→1 are not switches; 2→1, 1→2, 1→2 (after 1,1), 2→1 are
    mode = [0, 0, 2, 2, 1, 1, 2, 0, 1, 1, 2, 2, 1]
    assert mode_switches(np.array(mode)) == {"switches": 4, "switches_to_rigid": 2, "switches_to_adaptive": 2}
    assert mode_switches(np.array([0, 1, 1, 1])) == {"switches": 0, "switches_to_rigid": 0, "switches_to_adaptive": 0}
    assert mode_switches(np.array([0, 1, 2, 1, 2, 1, 2]))["switches_to_adaptive"] == 3
    assert mode_switches(np.array([], int))["switches"] == 0


def test_trigger_entry_keeps_its_keys_and_adds_switches(scenario) -> None:
    mode = [0] * 5 + [1] * 5 + [2] * 5 + [1] * 5 + [2] * 5
    figures = constraint_figures(_log(mode), scenario, _synthesis())
    assert figures["trigger"] == {"startup_steps": 5, "rigid_steps": 10, "adaptive_steps": 10,
                                  "switches": 3, "switches_to_rigid": 1, "switches_to_adaptive": 2}
    for key in ("constraint_violations", "constraint_violations_all_steps", "controlled_steps",
                "tube_containment", "certificate"):
        assert key in figures
    assert figures["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
    assert figures["controlled_steps"] == 20


def test_violations_after_box_entry_skip_only_an_initial_state_outside_the_box(scenario) -> None:
    """A run that starts with 0.08 m/s of sway (the heading box is |v| ≤ 0.06) decaying over 4 steps,
    then leaves the box again for 2 steps: the all-steps count is 6, the count after entry 2."""
    log = _log(_tube_mode())
    log.state[:4, 6] = 0.08
    log.state[20:22, 6] = 0.07
    figures = constraint_figures(log, scenario, _synthesis())
    assert figures["constraint_violations_all_steps"]["state"] == 6
    assert figures["initial_state_in_box"] is False
    assert figures["box_entry_time_s"] == pytest.approx(4 * PERIOD)
    assert figures["constraint_violations_after_box_entry"] == {"state": 2, "input": 0, "rate": 0}
    clean = constraint_figures(_log(_tube_mode()), scenario, _synthesis())
    assert clean["initial_state_in_box"] is True and clean["box_entry_time_s"] == 0.0
    assert clean["constraint_violations_after_box_entry"] == clean["constraint_violations_all_steps"]


def test_preconditions_hold_on_a_clean_log(scenario) -> None:
    cert = certificate_figures(_log(_tube_mode()), scenario, _synthesis())
    pre = cert["preconditions"]
    assert cert["tube_steps"] == 30
    assert cert["speed_range_m_s"] == [0.96, 1.16]
    assert pre["speed_range"] == 1.0
    assert pre["nominal_box"] == {c: 1.0 for c in CHANNELS}
    assert pre["nominal_input"] == {c: 1.0 for c in CHANNELS}
    assert pre["hold_error"] is None and "simulation" in pre["note"]
    assert cert["nominal_max_abs"]["heading"]["state"] == pytest.approx([0.0, 0.01])
    assert cert["nominal_max_abs"]["surge"]["input"] == pytest.approx(5.0)


def test_speed_outside_the_range_lowers_the_fraction(scenario) -> None:
    log = _log(_tube_mode())
    log.state[12:15, 5] = 0.9  # 3 of 30 tube-mode steps below 0.96 m/s
    log.state[15, 5] = 1.2  # 1 above 1.16 m/s
    log.state[2:8, 5] = 0.1  # start-up steps are not counted
    pre = certificate_figures(log, scenario, _synthesis())["preconditions"]
    assert pre["speed_range"] == pytest.approx(26 / 30)
    assert pre["speed_range"] < 1.0


def test_speed_range_uses_the_water_relative_speed(scenario) -> None:
    log = _log(_tube_mode())
    current = dataclasses.replace(scenario, disturbance=dataclasses.replace(
        scenario.disturbance, current_velocity_m_s=(0.3, 0.0, 0.0)))
    # over ground 1.05 m/s (inside), through the water 0.75 m/s (outside) on every step
    assert certificate_figures(log, scenario, _synthesis())["preconditions"]["speed_range"] == 1.0
    assert certificate_figures(log, current, _synthesis())["preconditions"]["speed_range"] == 0.0


def test_current_error_counts_the_steps_outside_the_covered_bound(scenario) -> None:
    """The estimate the controller used at step k is row k − 1; its body-frame error against the
    true current is checked per component against the synthesis' ``current_error_bound``."""
    log = _log(_tube_mode())
    current = dataclasses.replace(scenario, disturbance=dataclasses.replace(
        scenario.disturbance, current_velocity_m_s=(0.0, 0.1, 0.0)))
    synthesis = _synthesis()
    channel = synthesis.channel
    synthesis.channel = lambda name: SimpleNamespace(**vars(channel(name)), current_error_bound=(0.1, 0.015))
    estimate = np.tile([0.0, 0.1, 0.0], (len(log.time), 1))
    estimate[19, 1] = 0.08  # 0.02 across the body: used at step 20
    estimate[24, 0] = 0.05  # 0.05 along: inside the along-body bound
    estimate[2:8, 1] = 0.0  # used only by start-up steps
    log.signals["current_estimate"] = estimate
    cert = certificate_figures(log, current, synthesis)
    assert cert["preconditions"]["current_error"] == pytest.approx(29 / 30)
    assert cert["current_error_bound_m_s"] == [0.1, 0.015]
    assert cert["current_error_max_m_s"] == pytest.approx([0.05, 0.02, 0.0])
    # the controller ran on ground-relative velocities: the whole 0.1 m/s cross current is the error
    del log.signals["current_estimate"]
    assert certificate_figures(log, current, synthesis)["preconditions"]["current_error"] == 0.0
    # still water, no estimate: nothing to check, holds
    assert certificate_figures(log, scenario, synthesis)["preconditions"]["current_error"] == 1.0


def test_nominal_outside_the_tightened_box_is_counted_per_channel(scenario) -> None:
    log = _log(_tube_mode())
    log.signals["nominal_velocity"][20:26, 4] = 0.06  # heading r̄ above 0.055 on 6 of 30 tube steps
    log.signals["nominal_velocity"][30, 2] = -0.07  # depth w̄ below −0.05 on 1 step
    log.signals["nominal_velocity"][3, 0] = 2.0  # start-up: not counted
    log.signals["nominal_actuation"][35:37, 0] = 13.0  # surge ū above 12 N on 2 steps
    cert = certificate_figures(log, scenario, _synthesis())
    box = cert["preconditions"]["nominal_box"]
    assert box["surge"] == 1.0
    assert box["heading"] == pytest.approx(24 / 30)
    assert box["depth"] == pytest.approx(29 / 30)
    assert cert["preconditions"]["nominal_input"] == {"surge": pytest.approx(28 / 30), "heading": 1.0, "depth": 1.0}
    assert cert["nominal_max_abs"]["heading"]["state"][1] == pytest.approx(0.06)


def test_a_nominal_on_its_box_to_the_solvers_feasibility_is_inside_and_beyond_it_is_not(scenario) -> None:
    """The online QPs hold their rows to ≈ 1e-9 (the nominal at its bound reads up to that beyond
    it): counted inside; 1e-6 beyond is a nominal outside its box."""
    log = _log(_tube_mode())
    upper = float(TIGHT["surge"][1][0])
    log.signals["nominal_velocity"][20, 0] = upper + 1.007e-9
    log.signals["nominal_velocity"][25, 0] = upper + 1e-6
    box = certificate_figures(log, scenario, _synthesis())["preconditions"]["nominal_box"]
    assert box["surge"] == pytest.approx(29 / 30)


def test_nominal_input_is_checked_against_the_covered_bound_when_published(scenario) -> None:
    """A synthesis whose additive bound covers ``|ū| ≤ nominal_input_max`` (here 13 N of surge, above
    the rigid tightening's 12 N): 12.5 N is inside the covered bound, 13.5 N is not."""
    base = _synthesis()

    def channel(name: str) -> SimpleNamespace:
        data = base.channel(name)
        return SimpleNamespace(**vars(data), nominal_input_max=13.0) if name == "surge" else data

    covered = SimpleNamespace(channel=channel)
    log = _log(_tube_mode())
    log.signals["nominal_actuation"][20:23, 0] = 12.5
    def surge_fraction(synthesis) -> float:
        return certificate_figures(log, scenario, synthesis)["preconditions"]["nominal_input"]["surge"]

    assert surge_fraction(covered) == 1.0
    assert surge_fraction(base) == pytest.approx(27 / 30)
    log.signals["nominal_actuation"][24, 0] = 13.5
    assert surge_fraction(covered) == pytest.approx(29 / 30)


def test_no_tube_steps_gives_no_fractions(scenario) -> None:
    cert = certificate_figures(_log(np.zeros(20), controller="mpc"), scenario, _synthesis())
    assert cert["tube_steps"] == 0
    assert cert["preconditions"]["speed_range"] is None
    assert cert["preconditions"]["nominal_box"] == {c: None for c in CHANNELS}


def test_reference_figures_and_compute_metrics_on_a_synthetic_log(scenario, tmp_path) -> None:
    log = _log([0] * 5 + [1] * 10 + [2] * 10 + [1] * 5)
    ref = reference_figures(log)
    assert ref["max_yaw_rate_rad_s"] == pytest.approx(0.047)
    assert ref["min_surge_speed_m_s"] == pytest.approx(1.0)
    metrics = compute_metrics(log, scenario)
    assert metrics["reference"] == ref
    assert metrics["trigger"]["switches"] == 2
    assert metrics["trigger"]["switches_to_rigid"] == 1
    assert metrics["certificate"]["tube_steps"] == 25
    write_json(tmp_path / "metrics.json", metrics)  # serialisable
    assert "certificate" not in compute_metrics(dataclasses.replace(log, controller="ilos-pid"), scenario)


def test_tube_containment_is_the_fraction_of_tube_steps_inside_the_tube(scenario) -> None:
    """30 tube-mode steps, 3 of them with the heading error outside its tube (``tube_level`` 1.2 > 1)
    and one start-up step far outside (not counted): heading containment 27/30, the others 1."""
    log = _log(_tube_mode(n=40, startup=10))
    log.signals["tube_level"][[20, 21, 22], 1] = 1.2
    log.signals["tube_level"][3, :] = 5.0  # start-up: no tube
    containment = constraint_figures(log, scenario, _synthesis())["tube_containment"]
    assert containment == {"surge": 1.0, "heading": pytest.approx(27 / 30), "depth": 1.0}


def test_tube_mode_violations_are_counted_on_the_tube_steps(scenario) -> None:
    """Sway 0.2 m/s (the heading box is |v| ≤ 0.06) on 4 tube-mode steps and 2 start-up steps, and a
    commanded surge force above the actuator limit on 2 tube-mode steps: the tube-mode counts are
    4 state and 2 input violations, the all-steps state count 6."""
    log = _log(_tube_mode(n=40, startup=10))
    log.state[[12, 13, 30, 31], 6] = 0.2
    log.state[[1, 2], 6] = 0.2
    log.signals["unsaturated_actuation"][[25, 26], 0] = 10.0 * scenario.actuators.magnitude()[0]
    figures = constraint_figures(log, scenario, _synthesis())
    assert figures["controlled_steps"] == 30
    assert figures["constraint_violations"] == {"state": 4, "input": 2, "rate": 0}
    assert figures["constraint_violations_all_steps"]["state"] == 6


def test_a_tube_controller_that_never_engaged_has_no_tube_mode_steps(scenario) -> None:
    """A tube controller in start-up for the whole run (its guidance never acquired the path): no
    tube-mode steps and no tube-mode violations, its violations are in the all-steps figures; the
    same log as ``mpc`` counts them from the speed-range entry on (the negative control)."""
    log = _log(np.zeros(40))
    log.state[[12, 13, 30], 6] = 0.2
    figures = constraint_figures(log, scenario, _synthesis())
    assert figures["controlled_steps"] == 0 and figures["constraint_violations"]["state"] == 0
    assert figures["constraint_violations_all_steps"]["state"] == 3
    as_mpc = constraint_figures(_log(np.zeros(40), controller="mpc"), scenario, _synthesis())
    assert as_mpc["controlled_steps"] == 40
    log_mpc = _log(np.zeros(40), controller="mpc")
    log_mpc.state[[12, 13, 30], 6] = 0.2
    assert constraint_figures(log_mpc, scenario, _synthesis())["constraint_violations"]["state"] == 3
