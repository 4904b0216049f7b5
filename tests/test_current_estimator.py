"""The online ocean-current estimator: pure filter, Drake system, closed loop with the ``mpc`` controller."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from auv_drake.cli import main
from auv_drake.config import ConfigError
from auv_drake.control.estimation.current_bound import bounded_current
from auv_drake.control.estimation.current_estimator import CurrentEstimator
from auv_drake.control.estimation.estimator_config import EstimatorConfig
from auv_drake.control.estimation.filter_model import hydrodynamic_jacobian
from auv_drake.model.dynamics import hydrodynamic_forces, state_derivative
from auv_drake.scenario import load_scenario
from auv_drake.simulation import build_diagram, simulate

PERIOD = 0.05
LIMITS = np.array([15.0, np.deg2rad(20.0), np.deg2rad(14.0)])
CROSS_CURRENT = np.array([0.0, 0.1, 0.0])


@pytest.fixture(scope="module")
def synthesis():
    """The paper scenario's (cached) synthesis: the ``mpc`` baseline only uses its untightened data."""
    from auv_drake.synthesis.synthesize import synthesize

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return synthesize(load_scenario("paper"))


def _straight_line(delta_cd: float, current: np.ndarray, scale: float = 1.0, estimator: dict | None = None):
    overrides = {
        "vehicle": {"delta_cd": delta_cd},
        "disturbance": {"scale": scale, "current_velocity_m_s": [float(c) for c in current]},
        "reference": {"shape": "straight_line", "parameters": {"direction": [1.0, 0.0, 0.0], "speed_m_s": 1.0}},
        "initial": {"yaw_deg": 0.0},
    }
    # the hydrodynamics-only filter unless the test asks for the water track (a current would turn it on)
    overrides["estimator"] = {"water_track": False, **(estimator or {})}
    return load_scenario("paper", overrides=overrides)


def _open_loop_plant(
    current: np.ndarray, actuation: np.ndarray, steps: int, delta_cd: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """States at ``t_k`` of the true plant (no τ_d) under a constant actuation."""
    from auv_drake.model.vehicle import load_vehicle

    vehicle = load_vehicle()
    state = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    states = [state]
    for _ in range(steps):
        sol = solve_ivp(
            lambda t, x: state_derivative(vehicle, x, actuation, None, delta_cd, current),
            (0.0, PERIOD),
            states[-1],
            rtol=1e-9,
            atol=1e-11,
        )
        states.append(sol.y[:, -1])
    return np.array(states), vehicle


# -- pure filter ---------------------------------------------------------------------------------


def test_hydrodynamic_and_filter_jacobians_match_finite_differences(vehicle) -> None:
    velocity = np.array([1.1, -0.07, 0.04, 0.02, -0.05])
    numeric = np.zeros((5, 5))
    for j in range(5):
        d = np.zeros(5)
        d[j] = 1e-6
        numeric[:, j] = (hydrodynamic_forces(vehicle, velocity + d) - hydrodynamic_forces(vehicle, velocity - d)) / 2e-6
    assert np.allclose(hydrodynamic_jacobian(vehicle, velocity), numeric, atol=1e-6)

    estimator = CurrentEstimator(vehicle, EstimatorConfig(), PERIOD, LIMITS)
    pose = np.array([1.0, 2.0, 3.0, 0.1, 0.7])
    tau = np.array([5.0, 0.1, -0.05])
    x = np.concatenate([velocity, [0.1, -0.2, 0.02], [0.3, -0.2, 0.1, 0.01, -0.02], [-0.15]])
    analytic = np.zeros((14, 14))
    model = estimator.process_model
    f0 = model.derivative_and_jacobian(pose, x, tau, analytic)
    # the filter model is the plant's with the same current, the biases as τ_d and the scale error as δ_CD
    plant = state_derivative(vehicle, np.concatenate([pose, velocity]), tau, x[8:13], x[13], x[5:8])[5:]
    assert np.allclose(f0, plant, atol=1e-12)
    numeric = np.zeros((5, 14))
    for j in range(14):
        d = np.zeros(14)
        d[j] = 1e-6
        numeric[:, j] = (
            model.derivative_and_jacobian(pose, x + d, tau) - model.derivative_and_jacobian(pose, x - d, tau)
        ) / 2e-6
    assert np.allclose(analytic[:5], numeric, atol=1e-6)


def test_open_loop_turn_exact_model_recovers_the_full_current() -> None:
    """Exact model (δ_CD = 0, no τ_d), the scale error pinned at 0 (zero initial standard deviation and
    random walk: the filter without ``s``), surge equation trusted: the whole 3-D current is recovered."""
    current = np.array([0.1, -0.05, 0.0])
    states, vehicle = _open_loop_plant(current, np.array([8.0, np.deg2rad(5.0), 0.0]), 200)
    config = EstimatorConfig(
        update_along_body=True,
        force_bias_random_walk=(0.0,) * 5,
        initial_force_bias_std=(0.0,) * 5,
        initial_hydrodynamic_scale_std=0.0,
        hydrodynamic_scale_random_walk=0.0,
    )
    estimator = CurrentEstimator(vehicle, config, PERIOD, LIMITS)
    tau = np.array([8.0, np.deg2rad(5.0), 0.0])
    estimates = np.array([estimator.step(s, tau) for s in states])
    errors = np.linalg.norm(estimates - current, axis=1)
    assert errors[0] == pytest.approx(np.linalg.norm(current))  # the prior, before any prediction
    assert np.all(errors[40:] < 2e-3), errors[40:].max()  # within 2 mm/s after 2 s
    assert estimator.steps == len(states) and estimator.faults == 0
    # pinned: the scale error stays exactly 0 and uncorrelated with the rest
    assert estimator.hydrodynamic_scale_estimate == 0.0 and estimator.hydrodynamic_scale_std == 0.0
    assert not np.any(estimator.covariance[13]) and not np.any(estimator.covariance[:, 13])


@pytest.mark.parametrize("delta_cd", [0.2, -0.2])
def test_open_loop_turn_learns_the_hydrodynamic_scale_and_the_current(delta_cd) -> None:
    """True plant with δ_CD = ±0.2 (no τ_d), 5° rudder turn, default filter: the scale error ``s``
    converges to δ_CD and the whole current is recovered (measured from 6 s on: |ŝ − δ_CD| ≤ 0.0015,
    current error ≤ 0.5 mm/s, either sign)."""
    current = np.array([0.1, -0.05, 0.0])
    tau = np.array([8.0, np.deg2rad(5.0), 0.0])
    states, vehicle = _open_loop_plant(current, tau, 200, delta_cd)
    estimator = CurrentEstimator(vehicle, EstimatorConfig(), PERIOD, LIMITS)
    assert estimator.hydrodynamic_scale_std == pytest.approx(0.3)  # the prior
    scales, errors = [], []
    for s in states:
        errors.append(np.linalg.norm(estimator.step(s, tau) - current))
        scales.append(estimator.hydrodynamic_scale_estimate)
    scales, errors = np.array(scales), np.array(errors)
    assert np.all(np.abs(scales[120:] - delta_cd) < 3e-3), np.abs(scales[120:] - delta_cd).max()
    assert np.all(errors[120:] < 1e-3), errors[120:].max()
    assert estimator.hydrodynamic_scale_std < 0.05


def test_schmidt_filter_takes_the_lateral_current_and_keeps_the_along_body_prior() -> None:
    """Open-loop run, fins centred, ``update_along_body`` off with a free surge bias: the body-lateral
    current is found; the along-body one stays uncertain."""
    current = np.array([0.04, 0.1, 0.0])
    states, vehicle = _open_loop_plant(current, np.array([6.0, 0.0, 0.0]), 200)
    config = EstimatorConfig(update_along_body=False, force_bias_random_walk=(1.0, 0.0, 0.0, 0.0, 0.0),
                             initial_force_bias_std=(5.0, 0.0, 0.0, 0.0, 0.0))
    estimator = CurrentEstimator(vehicle, config, PERIOD, LIMITS)
    for s in states:
        estimate = estimator.step(s, np.array([6.0, 0.0, 0.0]))
    psi = states[-1, 4]
    lateral = np.array([-np.sin(psi), np.cos(psi), 0.0])
    assert lateral @ estimate == pytest.approx(lateral @ current, abs=2e-3)
    assert abs(estimate[2]) < 2e-3
    # the along-body direction is only learnt as the heading drifts: it stays far less certain
    along = np.array([np.cos(psi), np.sin(psi), 0.0])
    covariance = estimator.covariance[5:8, 5:8]
    assert along @ covariance @ along > 100.0 * (lateral @ covariance @ lateral)


def test_memory_round_trip_and_nan_handling(vehicle) -> None:
    states, _ = _open_loop_plant(CROSS_CURRENT, np.array([6.0, 0.0, 0.0]), 20)
    tau = np.array([6.0, 0.0, 0.0])
    a = CurrentEstimator(vehicle, EstimatorConfig(), PERIOD, LIMITS)
    for s in states[:10]:
        a.step(s, tau)
    b = CurrentEstimator(vehicle, EstimatorConfig(), PERIOD, LIMITS)
    b.set_memory(a.get_memory())
    assert np.array_equal(a.step(states[10], tau), b.step(states[10], tau))
    with pytest.raises(ValueError, match="memory"):
        b.set_memory(np.zeros(3))

    before = a.get_memory()
    held = a.step(np.full(10, np.nan), tau)
    assert np.array_equal(held, before[CurrentEstimator.memory_current_slice()])
    assert a.faults == 1
    layout = CurrentEstimator.memory_layout
    for name in ("x", "P", "previous_pose", "water_track_faults"):  # filter state and covariance untouched
        assert np.array_equal(layout.get(a.get_memory(), name), layout.get(before, name))
    bad_tau = a.step(states[11], np.array([np.inf, 0.0, 0.0]))
    assert np.array_equal(bad_tau, held) and a.faults == 2
    # the next finite measurement re-seeds the velocity (no prediction across the gap), then filtering resumes
    steps = a.steps
    assert np.array_equal(a.step(states[12], tau), held)
    assert a.velocity_estimate == pytest.approx(states[12, 5:])
    a.step(states[13], tau)
    assert a.steps == steps + 2 and np.all(np.isfinite(a.get_memory()))


def _water_track_samples(states: np.ndarray, current: np.ndarray, sigma: float, seed: int = 0) -> np.ndarray:
    """What ``WaterTrackSensor`` hands the filter at each ``t_k``: the true water-relative velocity
    plus its noise sample ``k``."""
    from auv_drake.systems.water_track import WaterTrackSensor, water_relative_velocity

    sensor = WaterTrackSensor(PERIOD, sigma, seed)
    truth = np.array([water_relative_velocity(s, current) for s in states])
    return truth + sigma * np.array([np.random.default_rng((sensor.seed, k)).standard_normal(3)
                                     for k in range(len(states))])


def _along_body_error(states: np.ndarray, estimates: np.ndarray, current: np.ndarray) -> np.ndarray:
    """``e_x`` of ``R(η)ᵀ (V_c − V̂_c)`` per row."""
    from auv_drake.model.dynamics import body_current_velocity

    return np.array([body_current_velocity(s[:5], current - e)[0] for s, e in zip(states, estimates)])


def test_open_loop_straight_line_water_track_observes_the_whole_current() -> None:
    """Straight, fins centred, δ_CD = 0.2, a head and cross current, the default water track (2 mm/s
    noise per sample): the whole current is within 1 mm/s from 1 s on, and the filter knows it
    (standard deviation below 0.5 mm/s in every direction, above 2 mm/s without the water track
    after the same 10 s)."""
    current = np.array([-0.06, 0.08, 0.0])
    tau = np.array([6.0, 0.0, 0.0])
    states, vehicle = _open_loop_plant(current, tau, 200, delta_cd=0.2)
    config = EstimatorConfig(water_track=True)
    water = _water_track_samples(states, current, config.water_track_noise_std_m_s)
    with_track = CurrentEstimator(vehicle, config, PERIOD, LIMITS)
    without = CurrentEstimator(vehicle, EstimatorConfig(), PERIOD, LIMITS)
    tracked = np.array([with_track.step(s, tau, w) for s, w in zip(states, water)])
    plain = np.array([without.step(s, tau) for s in states])
    assert np.all(np.abs(tracked[20:] - current) < 1e-3), np.abs(tracked[20:] - current).max()
    assert with_track.water_track_faults == 0 and with_track.steps == len(states)
    # the filter's own uncertainty of the current is sub-millimetre per second in every direction
    assert np.all(with_track.current_std < 5e-4) and without.current_std.max() > 2e-3
    # a filter without the option ignores the sample
    ignored = CurrentEstimator(vehicle, EstimatorConfig(), PERIOD, LIMITS)
    assert np.array_equal(np.array([ignored.step(s, tau, w) for s, w in zip(states, water)]), plain)


def test_water_track_non_finite_sample_skips_its_rows(vehicle) -> None:
    """A missing or non-finite water-track sample: the step runs on ``ν`` alone and is counted; the
    filter is not held."""
    current = CROSS_CURRENT
    tau = np.array([6.0, 0.0, 0.0])
    states, _ = _open_loop_plant(current, tau, 12)
    config = EstimatorConfig(water_track=True, water_track_noise_std_m_s=0.0)  # noiseless: 1e-6 in the filter
    water = _water_track_samples(states, current, 0.0)
    a = CurrentEstimator(vehicle, config, PERIOD, LIMITS)
    plain = CurrentEstimator(vehicle, dataclasses.replace(config, water_track=False), PERIOD, LIMITS)
    for s, w in zip(states[:6], water[:6]):
        a.step(s, tau, w)
    plain.set_memory(a.get_memory())
    steps = a.steps
    skipped = a.step(states[6], tau, np.array([np.nan, 0.0, 0.0]))
    assert a.water_track_faults == 1 and a.faults == 0 and a.steps == steps + 1
    # the ν-only update, with the water-track filter's own (slower) current random walk
    replay = CurrentEstimator(vehicle, dataclasses.replace(config, water_track=False,
                                                           current_random_walk_m_s=config.water_track_current_random_walk_m_s),
                              PERIOD, LIMITS)
    replay.set_memory(plain.get_memory())
    assert np.array_equal(skipped, replay.step(states[6], tau))
    a.step(states[7], tau, None)
    assert a.water_track_faults == 2 and a.steps == steps + 2
    for s, w in zip(states[8:], water[8:]):
        estimate = a.step(s, tau, w)
    assert a.water_track_faults == 2 and np.linalg.norm(estimate - current) < 1e-4
    with pytest.raises(ValueError, match="water-track"):
        a.step(states[-1], tau, np.zeros(2))
    assert CurrentEstimator.memory_counters(a.get_memory())["water_track_faults"] == 2


# -- configuration -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("section", "field"),
    [
        ({"velocity_noise_std": [1e-3, 0.0, 1e-3, 1e-4, 1e-4]}, "estimator.velocity_noise_std[1]"),
        ({"current_random_walk_m_s": [0.001, -1.0, 0.0]}, "estimator.current_random_walk_m_s[1]"),
        ({"initial_current_m_s": [0.0, 0.0]}, "estimator.initial_current_m_s"),
        ({"initial_hydrodynamic_scale_std": -0.1}, "estimator.initial_hydrodynamic_scale_std"),
        ({"enabled": "yes"}, "estimator.enabled"),
        ({"water_track_noise_std_m_s": -0.001}, "estimator.water_track_noise_std_m_s"),
        ({"water_track_current_random_walk_m_s": [1e-4, 1e-4]}, "estimator.water_track_current_random_walk_m_s"),
        ({"bogus": 1}, "estimator.bogus"),
    ],
)
def test_bad_estimator_values_name_the_field(section: dict, field: str, tmp_path: Path, capsys) -> None:
    with pytest.raises(ConfigError) as error:
        load_scenario("paper", overrides={"estimator": section})
    assert str(error.value).startswith(field + ":")
    key, value = next(iter(section.items()))
    path = tmp_path / "bad.yaml"
    path.write_text(f"estimator:\n  {key}: {value!r}\n".replace("'", '"'))
    code = main(["simulate", "--scenario", str(path), "--duration", "0.1", "--out", str(tmp_path / "out")])
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2
    assert len(lines) == 1 and field in lines[0], lines


# -- Drake system and closed loop ----------------------------------------------------------------


def test_wiring_open_loop_and_disabled_have_no_estimator(synthesis) -> None:
    scenario = _straight_line(0.0, CROSS_CURRENT)
    assert build_diagram(scenario, "open-loop").estimator is None
    off = scenario.replace(estimator=dataclasses.replace(scenario.estimator, enabled=False))
    assert build_diagram(off, "mpc", synthesis=synthesis).estimator is None
    built = build_diagram(scenario, "mpc", synthesis=synthesis)
    assert built.estimator is not None and built.estimator.get_name() == "current_estimator"
    port = built.estimator.GetOutputPort("current_estimate")
    assert port.size() == 3
    assert not built.estimator.HasDirectFeedthrough(0, 0) and not built.estimator.HasDirectFeedthrough(1, 0)


def test_wiring_water_track_sensor(synthesis) -> None:
    """With ``estimator.water_track`` the diagram carries ``water_track_sensor`` fed by the plant
    state and the disturbance's current, its output into the estimator's extra port; without it,
    neither the sensor nor the port."""
    scenario = _straight_line(0.0, CROSS_CURRENT)
    plain = build_diagram(scenario, "mpc", synthesis=synthesis)
    names = {system.get_name() for system in plain.diagram.GetSystems()}
    assert "water_track_sensor" not in names and not plain.estimator.HasInputPort("water_relative_velocity")
    tracked = _straight_line(0.0, CROSS_CURRENT, estimator={"water_track": True})
    built = build_diagram(tracked, "mpc", synthesis=synthesis)
    sensors = [s for s in built.diagram.GetSystems() if s.get_name() == "water_track_sensor"]
    assert len(sensors) == 1
    sensor = sensors[0]
    assert sensor.noise_std == tracked.estimator.water_track_noise_std_m_s
    connections = {
        (dst.get_name(), dst.get_input_port(int(i)).get_name()):
            (src.get_name(), src.get_output_port(int(j)).get_name())
        for (dst, i), (src, j) in built.diagram.connection_map().items()
    }
    assert connections[("water_track_sensor", "state")] == ("auv_plant", "state")
    assert connections[("water_track_sensor", "current_velocity")] == ("current_disturbance", "current_velocity")
    assert connections[("current_estimator", "water_relative_velocity")] == (
        "water_track_sensor", "water_relative_velocity")
    port = built.estimator.GetInputPort("water_relative_velocity")
    assert not built.estimator.HasDirectFeedthrough(port.get_index(), 0)


def test_estimate_is_held_inside_the_design_current_ball(vehicle) -> None:
    """The system's output is the filter's estimate projected onto ``|V̂_c| ≤ c̄``; the filter itself
    is not constrained."""
    from auv_drake.systems.estimator import CurrentEstimatorSystem

    assert np.allclose(bounded_current(np.array([0.03, -0.04, 0.0]), 0.1), [0.03, -0.04, 0.0])
    assert np.allclose(bounded_current(np.array([0.3, -0.4, 0.0]), 0.1), [0.06, -0.08, 0.0])
    assert np.allclose(bounded_current(np.array([0.3, -0.4, 0.0]), None), [0.3, -0.4, 0.0])
    assert not np.any(bounded_current(np.array([0.3, -0.4, 0.0]), 0.0))

    filter_ = CurrentEstimator(vehicle, EstimatorConfig(initial_current_m_s=(0.3, -0.4, 0.0)), PERIOD, LIMITS)
    for bound, expected in ((None, [0.3, -0.4, 0.0]), (0.1, [0.06, -0.08, 0.0]), (0.0, [0.0, 0.0, 0.0])):
        system = CurrentEstimatorSystem(filter_, current_speed_max=bound)
        context = system.CreateDefaultContext()
        output = system.GetOutputPort("current_estimate").Eval(context)
        assert np.allclose(output, expected), (bound, output)
        assert np.allclose(system.memory(context)[CurrentEstimator.memory_current_slice()], [0.3, -0.4, 0.0])
    with pytest.raises(ValueError, match="current_speed_max"):
        CurrentEstimatorSystem(filter_, current_speed_max=-0.1)


def test_still_water_design_hands_the_controllers_no_current(synthesis) -> None:
    """``paper`` has no current: the filter reads the drag mismatch of δ_CD = −0.3 as current along
    the body, but the design covers none, so the controllers run on ground-relative velocities; a
    design bound ``estimator.current_speed_max_m_s`` lets the estimate through up to that speed."""
    scenario = load_scenario("paper", overrides={"vehicle": {"delta_cd": -0.3}})
    log = simulate(scenario, "mpc", duration_s=8.0, synthesis=synthesis)
    assert not np.any(log.signals["current_estimate"])
    loose = load_scenario("paper", overrides={"vehicle": {"delta_cd": -0.3},
                                              "estimator": {"current_speed_max_m_s": 0.05}})
    log = simulate(loose, "mpc", duration_s=8.0, synthesis=synthesis)
    speed = np.linalg.norm(log.signals["current_estimate"], axis=1)
    assert speed.max() > 0.0 and speed.max() <= 0.05 + 1e-12


@pytest.mark.parametrize("delta_cd", [0.2, -0.2])
@pytest.mark.slow
def test_closed_loop_current_converges_in_turns_with_uncertainty_and_paper_disturbance(delta_cd) -> None:
    """The ``helix-current`` scenario (0.1 m/s current, the paper's τ_d) with δ_CD = ±0.2, nominal MPC,
    45 s: within 0.01 m/s of the true current from 30 s on, and the hydrodynamic scale estimate on the
    side of the true δ_CD.

    Measured (60 s runs), largest error over t ≥ 30 s: 0.0037 m/s (δ_CD = 0.2), 0.0040 (0), 0.0044
    (−0.2); within 0.01 m/s from 16–17 s on; ŝ = 0.16 and −0.23 at 60 s.
    """
    scenario = load_scenario("helix-current", overrides={"vehicle": {"delta_cd": delta_cd}})
    truth = np.asarray(scenario.disturbance.current_velocity_m_s)
    log = simulate(scenario, "mpc", duration_s=45.0)
    estimate = log.signals["current_estimate"]
    assert estimate.shape == (len(log.time), 3)
    error = np.linalg.norm(estimate - truth, axis=1)
    assert error[0] == pytest.approx(0.1)  # the prior
    assert np.all(error[log.time >= 30.0] < 0.01), error[log.time >= 30.0].max()

    from auv_drake.model.vehicle import load_vehicle

    replay = CurrentEstimator(load_vehicle(), scenario.estimator, PERIOD, LIMITS)
    for k in range(len(log.time)):
        replay.step(log.state[k], log.actuation[k - 1] if k else np.zeros(3))
    assert abs(replay.hydrodynamic_scale_estimate - delta_cd) < 0.1, replay.hydrodynamic_scale_estimate
    assert replay.hydrodynamic_scale_std < 0.05


@pytest.mark.parametrize("delta_cd", [0.2, -0.2])
@pytest.mark.slow
def test_closed_loop_cross_current_on_a_straight_line(synthesis, delta_cd) -> None:
    """Straight line, 0.1 m/s cross current, the paper's τ_d and δ_CD = ±0.2, nominal MPC, 45 s. The
    lateral component is exact; the along-body one enters the surge equation only together with the
    hydrodynamic scale error (no turn: not observable), hence the looser bound. Measured: largest
    error over t ≥ 30 s 0.010 m/s (0.021–0.022 m/s in 60 s runs: the along-body error drifts);
    lateral component 0.002 m/s.
    """
    scenario = _straight_line(delta_cd, CROSS_CURRENT)
    log = simulate(scenario, "mpc", duration_s=45.0, synthesis=synthesis)
    estimate = log.signals["current_estimate"]
    error = np.linalg.norm(estimate - CROSS_CURRENT, axis=1)
    assert np.all(error[log.time >= 30.0] < 0.05), error[log.time >= 30.0].max()
    lateral = np.abs(estimate[:, 1] - CROSS_CURRENT[1])
    assert np.all(lateral[log.time >= 30.0] < 0.01), lateral[log.time >= 30.0].max()

    # row k is the estimate given the measurements up to t_k: replaying the log through the pure filter
    # (state row k, actuation row k−1) reproduces it exactly (the last row repeats the one before)
    from auv_drake.model.vehicle import load_vehicle

    # the controllers see the estimate held inside the design's current ball |V̂_c| ≤ 0.1 m/s
    replay = CurrentEstimator(load_vehicle(), scenario.estimator, PERIOD, LIMITS)
    rows = [bounded_current(replay.step(log.state[k], log.actuation[k - 1] if k else np.zeros(3)), 0.1)
            for k in range(len(log.time))]
    assert np.allclose(np.array(rows)[:-1], estimate[:-1], rtol=0.0, atol=1e-12)
    assert np.all(np.linalg.norm(estimate, axis=1) <= 0.1 + 1e-12)


def test_closed_loop_nan_measurements_are_held_and_counted(synthesis) -> None:
    scenario = _straight_line(0.0, CROSS_CURRENT, scale=0.0)
    scenario = scenario.replace(faults=dataclasses.replace(scenario.faults, nan_measurement_times_s=(2.0, 3.0)))
    built = build_diagram(scenario, "mpc", synthesis=synthesis)
    log = simulate(scenario, "mpc", duration_s=6.0, built=built)
    estimate = log.signals["current_estimate"]
    assert np.all(np.isfinite(estimate))
    k = int(round(2.0 / PERIOD))
    assert np.array_equal(estimate[k], estimate[k - 1])  # held over the faulty sample
    # the run's context is gone; rebuild and count through the system's own context
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(built.diagram)
    simulator.Initialize()
    simulator.AdvanceTo(4.0)
    faults = built.estimator.faults(built.estimator.GetMyContextFromRoot(simulator.get_context()))
    assert faults["non_finite_inputs"] == 2 and faults["exceptions"] == 0
    # without τ_d and δ_CD the estimate is at the true current within 2 mm/s well before the end
    assert np.linalg.norm(estimate[-2] - CROSS_CURRENT) < 2e-3


def _body_errors(log, scenario) -> np.ndarray:
    from auv_drake.metrics_signals import current_error

    return current_error(log, scenario)


@pytest.mark.slow
def test_closed_loop_cross_current_water_track_observes_the_along_body_current(synthesis) -> None:
    """``line-cross-current`` (straight, 0.1 m/s across, the paper's τ_d, δ_CD = 0.2), nominal MPC,
    25 s. With the water track the estimate the controller used is within 1 mm/s of the true current
    in every body component from 2 s on (measured, 100 s runs, any δ_CD and ``mpc``/``atmpc``: along
    ≤ 0.79 mm/s, across ≤ 0.64 mm/s after 1 s); without it the along-body component, unobservable on
    the straight line, is off by several mm/s (the negative control)."""
    overrides = {"simulation": {"duration_s": 25.0}}
    tracked = load_scenario("line-cross-current", {**overrides, "estimator": {"water_track": True}})
    log = simulate(tracked, "mpc", synthesis=synthesis)
    errors = _body_errors(log, tracked)
    late = log.time >= 2.0
    assert np.all(np.abs(errors[late]) < 1e-3), np.abs(errors[late]).max(axis=0)
    plain = load_scenario("line-cross-current", {**overrides, "estimator": {"water_track": False}})
    log = simulate(plain, "mpc", synthesis=synthesis)
    along = np.abs(_body_errors(log, plain)[:, 0])
    assert along[log.time >= 2.0].max() > 3e-3, along[log.time >= 2.0].max()
    assert np.median(along[log.time >= 10.0]) > 5e-3, np.median(along[log.time >= 10.0])
