"""Tests of the ``ilos-pid`` baseline: the ILOS law, its Drake system and closed-loop runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from auv_drake.cli import main
from auv_drake.config import ConfigError
from auv_drake.control.baselines.ilos_laws import (
    ilos_angle,
    ilos_integral_rate,
    path_frame_errors,
    rate_limited,
    steady_turn_feedforward,
)
from auv_drake.control.baselines.ilos_pid import IlosPid
from auv_drake.model.dynamics import STATE_SIZE
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import load_scenario
from auv_drake.simulation import CONTROLLERS, build_diagram, simulate
from auv_drake.systems.ilos_pid import make_ilos_pid_controller

_LINE = {"shape": "straight_line", "parameters": {"start_m": [0.0, 0.0, 0.0], "direction": [1.0, 0.0, 0.0]}}


def _position_error(log) -> np.ndarray:
    return np.linalg.norm(log.pose[:, :3] - log.reference_pose[:, :3], axis=1)


def _law(scenario=None) -> IlosPid:
    scenario = scenario or load_scenario("paper")
    return IlosPid(
        scenario.ilos_pid,
        load_vehicle(),
        scenario.simulation.control_period_s,
        scenario.actuators.magnitude(),
        scenario.actuators.rate_per_step(),
    )


def test_ilos_angle_and_integral_rate_on_hand_computed_cases() -> None:
    # atan((e + κ y_int)/Δ) and Δ e / ((e + κ y_int)² + Δ²) (Børhaug et al. 2008, eqs. 9-10).
    assert ilos_angle(1.0, 0.0, 2.0, 0.5) == pytest.approx(np.arctan(0.5))
    assert ilos_angle(0.5, 1.0, 2.0, 0.5) == pytest.approx(np.arctan(0.5))  # (0.5 + 0.5) / 2
    assert ilos_angle(-2.0, 0.0, 2.0, 0.3) == pytest.approx(-np.pi / 4)
    assert ilos_integral_rate(1.0, 0.0, 2.0, 0.5) == pytest.approx(0.4)  # 2 * 1 / (1 + 4)
    assert ilos_integral_rate(1.0, 2.0, 2.0, 0.5) == pytest.approx(2.0 / 8.0)  # shifted error 2
    assert ilos_integral_rate(0.0, 3.0, 2.0, 0.5) == 0.0  # the integral only moves with the error
    # Clipped approach angle.
    assert ilos_angle(100.0, 0.0, 2.0, 0.0, np.deg2rad(20.0)) == pytest.approx(np.deg2rad(20.0))


def test_ilos_angle_with_integral_state() -> None:
    # e = 0.5, κ y_int = 1.5: tan⁻¹(2 / 2) = π/4.
    assert ilos_angle(0.5, 3.0, 2.0, 0.5) == pytest.approx(np.pi / 4)


def test_path_frame_errors_on_hand_computed_cases() -> None:
    state = np.zeros(STATE_SIZE)
    state[:3] = (1.0, 2.0, 3.0)
    # Path along north: e = p - p_r directly.
    errors = path_frame_errors(state, np.zeros(5), np.array([1.0, 0, 0, 0, 0]))
    np.testing.assert_allclose(errors.error, [1.0, 2.0, 3.0], atol=1e-12)
    # Path along east (ψ_r = 90°, tangent (0, 1, 0), starboard normal (−1, 0, 0)): p − p_r = (1, −2, 0)
    # is 2 m behind the reference point and 1 m to port of the path.
    state[:3] = (1.0, -2.0, 0.0)
    errors = path_frame_errors(state, np.array([0, 0, 0, 0, np.pi / 2]), np.array([1.0, 0, 0, 0, 0]))
    np.testing.assert_allclose(errors.error, [-2.0, -1.0, 0.0], atol=1e-12)  # behind, to port
    # Rates: vehicle at rest on a path moving at 1 m/s: it falls behind at 1 m/s.
    state[:3] = 0.0
    errors = path_frame_errors(state, np.zeros(5), np.array([1.0, 0, 0, 0, 0]))
    np.testing.assert_allclose(errors.rate, [-1.0, 0.0, 0.0], atol=1e-12)
    # Sway at 0.1 m/s on a straight path: cross-track rate 0.1.
    state[5:] = (1.0, 0.1, 0.0, 0.0, 0.0)
    errors = path_frame_errors(state, np.zeros(5), np.array([1.0, 0, 0, 0, 0]))
    np.testing.assert_allclose(errors.rate, [0.0, 0.1, 0.0], atol=1e-12)


def test_steady_turn_feedforward_solves_the_nominal_sway_and_yaw_equations(vehicle) -> None:
    u, r = 1.2, 0.05
    rudder, sway = steady_turn_feedforward(vehicle, u, r)
    p = vehicle
    assert p.Y_uv * u * sway + (p.Y_ur - p.mass) * u * r + p.Y_uudr * u * u * rudder == pytest.approx(0.0, abs=1e-12)
    assert p.N_uv * u * sway + p.N_ur * u * r + p.N_uudr * u * u * rudder == pytest.approx(0.0, abs=1e-12)
    assert rudder > 0.0  # turning to starboard on the Munk-unstable REMUS needs δ_r > 0 here


def test_rate_limited_respects_magnitude_and_rate() -> None:
    out = rate_limited(
        np.array([100.0, -1.0, 0.01]), np.array([14.0, 0.0, 0.0]), np.array([15.0, 0.3, 0.2]), np.array([2.0, 0.1, 0.1])
    )
    np.testing.assert_allclose(out, [15.0, -0.1, 0.01])


def test_los_law_turns_towards_the_path() -> None:
    # Vehicle 5 cm to starboard of a north-going path: ψ_d = ψ_r − atan(e/Δ) (port turn), and
    # 5 cm below it θ_d = θ_r + atan(e/Δ_z) (nose up); small enough for no clip to act.
    law = _law()
    cfg = law.config
    state = np.array([0.0, 0.05, 0.05, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    _, info = law.step(state, np.zeros(5), np.array([1.0, 0, 0, 0, 0]))
    psi_d, theta_d = info["desired"]
    assert psi_d == pytest.approx(-np.arctan(0.05 / cfg.lookahead_m))
    assert theta_d == pytest.approx(np.arctan(0.05 / cfg.vertical_lookahead_m))
    # The integrators moved by T Δ e / (e² + Δ²) (forward Euler of eq. 10).
    memory = law.memory_layout.unpack(law.get_memory())
    expected = law.period * cfg.lookahead_m * 0.05 / (0.0025 + cfg.lookahead_m**2)
    assert memory["y_int"] == pytest.approx(expected)
    assert memory["z_int"] == pytest.approx(
        law.period * cfg.vertical_lookahead_m * 0.05 / (0.0025 + cfg.vertical_lookahead_m**2)
    )


def test_straight_line_cross_current_steady_cross_track_below_2cm() -> None:
    """Requirement: 0.1 m/s current across a straight line, the steady cross-track error < 2 cm
    (the integral action removes the crab angle a pure LOS law would leave: Δ·tan β ≈ 0.2 m)."""
    scenario = load_scenario(
        "paper",
        overrides={
            "reference": _LINE,
            "initial": {"yaw_deg": 0.0},
            "disturbance": {"current_velocity_m_s": [0.0, 0.1, 0.0], "scale": 0.0},
        },
    )
    log = simulate(scenario, "ilos-pid", 60.0)
    steady = log.time >= 40.0
    cross = np.abs(log.pose[steady, 1] - log.reference_pose[steady, 1])
    assert cross.max() < 0.02
    assert _position_error(log)[steady].max() < 0.02
    heading = np.rad2deg(log.pose[steady, 4])
    assert np.all(heading < -3.0)  # it does crab into the current (about −5.7°), not just drift


def test_paper_scenario_tracks_within_5cm_without_growth() -> None:
    log = simulate(load_scenario("paper"), "ilos-pid", 100.0)
    error = _position_error(log)
    first = error[(log.time >= 30.0) & (log.time < 65.0)].max()
    second = error[log.time >= 65.0].max()
    assert max(first, second) < 0.05
    assert second <= 1.1 * first
    assert log.controller_stats["qp_failures"] == 0
    assert log.controller_stats["step_time_ms"]["median"] is not None


def test_paper_run_keeps_the_surge_bound_the_mpc_controllers_keep() -> None:
    """Released at 0.1 m/s, ``ilos-pid`` catches up with the timetable at the guidance's surge cap
    (``guidance.underactuated.surge_command_max``) and never exceeds the surge state bound
    ``synthesis.surge_state_max`` (1.2 m/s), measured on the run; negative control: with the cap
    raised out of the way the same run goes beyond the bound (the catch-up then peaks near 1.6 m/s)."""
    scenario = load_scenario("paper")
    bound = scenario.synthesis.surge_state_max
    cap = scenario.guidance.underactuated.surge_command_max
    log = simulate(scenario, "ilos-pid", 20.0)
    surge = log.velocity[:, 0]  # still water: over ground = through the water
    assert surge.max() <= bound
    assert surge.max() == pytest.approx(cap, abs=0.02)  # it does run at the cap while catching up
    uncapped = load_scenario("paper", overrides={"guidance": {"underactuated": {"surge_command_max": 5.0}}})
    assert simulate(uncapped, "ilos-pid", 20.0).velocity[:, 0].max() > bound


def test_turn_and_pitch_rate_commands_stay_inside_the_state_boxes() -> None:
    """The yaw-rate and pitch-rate commands are bounded by the synthesis' heading and depth state
    boxes shrunk by ``state_box_margin``; released 63° off a helix and 5 m aside, the realised yaw
    rate stays inside the heading box (``synthesis.state_box("heading")[1]`` = 0.18 rad/s; with the
    10°/s turn-rate bound alone it reaches 0.21 rad/s over 40 s)."""
    scenario = load_scenario("helix", overrides={"initial": {"position_m": [0.0, -5.0, 0.0], "yaw_deg": -63.0}})
    controller = make_ilos_pid_controller(scenario)
    margin = 1.0 - scenario.ilos_pid.state_box_margin
    assert controller.law.yaw_rate_max == pytest.approx(margin * scenario.synthesis.state_box("heading")[1])
    assert controller.law.pitch_rate_max == pytest.approx(margin * scenario.synthesis.state_box("depth")[1])
    assert controller.law.surge_speed_max == scenario.guidance.underactuated.surge_command_max
    log = simulate(scenario, "ilos-pid", 25.0)
    yaw_rate = np.abs(log.velocity[:, 4])
    assert yaw_rate.max() <= scenario.synthesis.state_box("heading")[1]
    assert yaw_rate.max() > 0.9 * controller.law.yaw_rate_max  # it turned near the bound: the check could fail


def test_applied_actuation_respects_magnitude_and_rate_limits() -> None:
    """A 5 m lateral, 2 m vertical and 40° heading offset drives the fins and thrust into their
    limits; the applied τ (and the plant's input) never exceeds magnitude or per-step rate."""
    scenario = load_scenario("paper", overrides={"initial": {"position_m": [0.0, 5.0, -2.0], "yaw_deg": -13.0}})
    log = simulate(scenario, "ilos-pid", 30.0)
    magnitude = scenario.actuators.magnitude()
    rate = scenario.actuators.rate_per_step()
    applied = log.actuation
    unsaturated = log.signals["unsaturated_actuation"]
    assert np.all(np.abs(applied) <= magnitude + 1e-12)
    steps = np.abs(np.diff(np.vstack([np.zeros(3), applied]), axis=0))  # from τ = 0 before t = 0
    assert np.all(steps <= rate + 1e-9)
    # The limits were active, so the checks above had something to catch.
    assert np.any(np.abs(unsaturated) > magnitude + 1e-6)
    assert np.any(np.isclose(np.abs(applied[:, 1]), magnitude[1]))
    assert np.any(np.isclose(steps, rate[None, :], atol=1e-9))
    assert np.all(np.isfinite(log.state))


def test_input_at_step_k_depends_on_measurement_at_step_k() -> None:
    scenario = load_scenario("paper")
    built = build_diagram(scenario, "ilos-pid")
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    t_k = 200 * scenario.simulation.control_period_s
    simulator.Initialize()
    simulator.AdvanceTo(t_k - 1e-9)
    plant_context = built.plant.GetMyContextFromRoot(context)
    state = plant_context.get_continuous_state_vector().CopyToVector()

    def applied_after(heading_change: float) -> np.ndarray:
        trial = Simulator(built.diagram, context.Clone())
        trial_context = trial.get_mutable_context()
        changed = state.copy()
        changed[4] += heading_change
        built.plant.GetMyMutableContextFromRoot(trial_context).SetContinuousState(changed)
        trial.AdvanceTo(t_k + 1e-6)
        plant = built.plant.GetMyContextFromRoot(trial_context)
        return built.plant.GetInputPort("actuation").Eval(plant).copy()

    assert not np.allclose(applied_after(0.0), applied_after(0.1))


def test_nan_measurement_holds_the_command_and_is_counted() -> None:
    scenario = load_scenario("paper", overrides={"faults": {"nan_measurement_times_s": [5.0, 12.0]}})
    log = simulate(scenario, "ilos-pid", 15.0)
    assert log.controller_stats["faults"]["ilos_pid"]["non_finite_measurements"] == 2
    k = int(round(5.0 / scenario.simulation.control_period_s))
    np.testing.assert_array_equal(log.actuation[k], log.actuation[k - 1])
    assert np.all(np.isfinite(log.actuation))


def test_ilos_pid_is_a_cli_controller(tmp_path: Path) -> None:
    assert "ilos-pid" in CONTROLLERS
    code = main(["simulate", "--controller", "ilos-pid", "--duration", "1", "--out", str(tmp_path / "run")])
    assert code == 0
    assert (tmp_path / "run" / "metrics.json").exists()


@pytest.mark.parametrize(
    "text, field",
    [
        ("ilos_pid:\n  lookahead_m: 0\n", "ilos_pid.lookahead_m"),
        ("ilos_pid:\n  heading_kp: -1.0\n", "ilos_pid.heading_kp"),
        ("ilos_pid:\n  surge_kp: fast\n", "ilos_pid.surge_kp"),
        ("ilos_pid:\n  gain: 1.0\n", "ilos_pid.gain"),
        ("ilos_pid:\n  state_box_margin: 1.0\n", "ilos_pid.state_box_margin"),
    ],
)
def test_bad_ilos_pid_config_exits_2_naming_the_field(text: str, field: str, tmp_path: Path, capsys) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=f"^{field}"):
        load_scenario(path)
    code = main(["simulate", "--controller", "ilos-pid", "--scenario", str(path), "--out", str(tmp_path / "o")])
    captured = capsys.readouterr()
    assert code == 2
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1 and field in lines[0], captured.err
    assert not (tmp_path / "o").exists()
