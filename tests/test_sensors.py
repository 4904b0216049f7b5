"""Navigation sensors (``docs/design.md`` §7.2): error statistics, delay, dropouts, dead-reckoning drift,
and the closed loop on the measured state."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from auv_drake.config import ConfigError
from auv_drake.model.dynamics import rotation_earth_from_body
from auv_drake.model.sensors import (
    AhrsConfig,
    DepthConfig,
    DvlConfig,
    SensorsConfig,
    averaging_weight,
    dead_reckon,
    dead_reckoning_drift_rate,
    depth_fusion_step,
)
from auv_drake.scenario import load_scenario
from auv_drake.simulation import build_diagram, simulate
from auv_drake.systems.sensors import Ahrs, DeadReckoning, DepthSensor, DvlBottomTrack, MeasuredState

PERIOD = 0.05
STATE = np.array([3.0, -2.0, 5.0, 0.2, 2.3, 1.05, 0.04, -0.03, 0.01, -0.02])


def _samples(sensor, port: str, count: int, states: np.ndarray | None = None) -> np.ndarray:
    """The output ``port`` at ``t_k`` (what a controller's update at ``t_k`` reads), with the true
    state ``states[k]`` applied on ``[t_k, t_{k+1})`` (``STATE`` throughout when omitted)."""
    states = np.tile(STATE, (count, 1)) if states is None else states
    simulator = Simulator(sensor)
    context = simulator.get_mutable_context()
    state_port = sensor.GetInputPort("state")
    state_port.FixValue(context, states[0])
    simulator.Initialize()
    rows = []
    for k in range(count):
        simulator.AdvanceTo(k * PERIOD)  # the updates at t_{k-1} have run, the one at t_k not yet
        state_port.FixValue(context, states[k])
        rows.append(sensor.GetOutputPort(port).Eval(context).copy())
    return np.array(rows)


def _check_white(noise: np.ndarray, sigma: np.ndarray) -> None:
    n = len(noise)
    assert np.all(np.abs(noise.std(axis=0) / sigma - 1.0) < 0.08), noise.std(axis=0) / sigma
    assert np.all(np.abs(noise.mean(axis=0)) < 4.0 * sigma / math.sqrt(n)), noise.mean(axis=0)
    lag1 = [np.corrcoef(noise[:-1, i], noise[1:, i])[0, 1] for i in range(noise.shape[1])]
    assert np.all(np.abs(lag1) < 0.1), lag1


def test_dvl_noise_and_scale_bias_match_the_configuration() -> None:
    config = DvlConfig(enabled=True, noise_std_m_s=0.01, scale_bias=0.05, seed=4)
    rows = _samples(DvlBottomTrack(PERIOD, config), "velocity", 1500)
    expected = 1.05 * STATE[5:8]
    _check_white(rows - expected, np.full(3, 0.01))
    # the bias is there: the mean is (1 + s) v, 4.6 standard errors away from v in u
    assert abs(rows[:, 0].mean() - STATE[5]) > 0.04
    # reproducible from the seed, different for another seed
    np.testing.assert_array_equal(rows[:50], _samples(DvlBottomTrack(PERIOD, config), "velocity", 50))
    other = _samples(DvlBottomTrack(PERIOD, DvlConfig(enabled=True, noise_std_m_s=0.01, seed=5)), "velocity", 50)
    assert not np.allclose(other, rows[:50] / 1.05)


@pytest.mark.slow
def test_ahrs_and_depth_noise_and_bias_match_the_configuration() -> None:
    config = AhrsConfig(enabled=True, pitch_noise_deg=0.1, heading_noise_deg=0.5, rate_noise_deg_s=0.05,
                        heading_bias_deg=1.0, seed=9)
    sensor = Ahrs(PERIOD, config)
    attitude = _samples(sensor, "attitude", 1500)
    rates = _samples(Ahrs(PERIOD, config), "rates", 1500)
    noise = np.column_stack([attitude - STATE[3:5] - [0.0, np.deg2rad(1.0)], rates - STATE[8:10]])
    _check_white(noise, config.noise_std())
    assert abs(np.rad2deg((attitude[:, 1] - STATE[4]).mean()) - 1.0) < 0.05  # the heading bias
    depth = _samples(DepthSensor(PERIOD, DepthConfig(enabled=True, noise_std_m=0.02, bias_m=0.3)), "depth", 1500)
    _check_white(depth - STATE[2] - 0.3, np.array([0.02]))


def test_delayed_sensor_lags_exactly_one_period() -> None:
    ramp = np.tile(STATE, (40, 1))
    ramp[:, 5] = 1.0 + 0.01 * np.arange(40)  # u changes every period
    ramp[:, 2] = 5.0 + 0.1 * np.arange(40)
    for cls, config, port, column in ((DvlBottomTrack, DvlConfig(noise_std_m_s=0.0, scale_bias=0.0), "velocity", 0),
                                      (DepthSensor, DepthConfig(noise_std_m=0.0), "depth", 0)):
        true = ramp[:, 5] if cls is DvlBottomTrack else ramp[:, 2]
        now = _samples(cls(PERIOD, config), port, 40, ramp)[:, column]
        late = _samples(cls(PERIOD, dataclass_replace(config, delay=True)), port, 40, ramp)[:, column]
        np.testing.assert_array_equal(now, true)  # negative control: without the delay no lag
        np.testing.assert_array_equal(late[1:], true[:-1])
        assert late[0] == true[0]


def dataclass_replace(config, **changes):
    import dataclasses

    return dataclasses.replace(config, **changes)


def test_dropout_rate_and_the_consumer_holds_the_last_valid_sample() -> None:
    p = 0.2
    config = DvlConfig(enabled=True, noise_std_m_s=0.01, scale_bias=0.0, dropout_probability=p, seed=2)
    sensor = DvlBottomTrack(PERIOD, config)
    rows = _samples(sensor, "velocity", 2000)
    dropped = ~np.all(np.isfinite(rows), axis=1)
    assert not dropped[0]
    assert abs(dropped.mean() - p) < 4.0 * math.sqrt(p * (1 - p) / len(rows)), dropped.mean()
    assert np.all(np.isnan(rows[dropped]))
    # MeasuredState holds the last valid sample on the dropped steps and counts them
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    dvl = builder.AddSystem(DvlBottomTrack(PERIOD, config))
    assembler = builder.AddSystem(MeasuredState(PERIOD, STATE[5:8], dvl=True, ahrs=False, depth=False,
                                                navigation=False))
    builder.Connect(dvl.GetOutputPort("velocity"), assembler.GetInputPort("velocity"))
    builder.ExportInput(dvl.GetInputPort("state"), "dvl_state")
    builder.ExportInput(assembler.GetInputPort("state"), "state")
    builder.ExportOutput(assembler.GetOutputPort("measured_state"), "measured_state")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.get_input_port(0).FixValue(context, STATE)
    diagram.get_input_port(1).FixValue(context, STATE)
    simulator.Initialize()
    out = []
    for k in range(400):
        simulator.AdvanceTo(k * PERIOD)
        out.append(diagram.get_output_port(0).Eval(context)[5:8].copy())
    out = np.array(out)
    assert np.all(np.isfinite(out))
    held = np.flatnonzero(dropped[:400])
    np.testing.assert_array_equal(out[held], out[held - 1])
    valid = np.flatnonzero(~dropped[:400])
    np.testing.assert_array_equal(out[valid], rows[valid])
    simulator.AdvanceTo(400 * PERIOD)  # the update at t_399 counts the last step
    assert assembler.dropouts(assembler.GetMyContextFromRoot(context)) == len(held)


def test_dead_reckoning_drift_grows_with_distance_at_the_configured_rate() -> None:
    scale, heading_bias = 0.003, np.deg2rad(0.23)
    rate = dead_reckoning_drift_rate(scale, heading_bias)
    assert 0.0045 < rate < 0.0055  # ≈ sqrt(0.3² + 0.4²) %
    rng = np.random.default_rng(0)
    steps, dt, sigma = 4000, 0.05, 0.01
    psi = 0.3 * np.sin(0.01 * np.arange(steps))  # a gently weaving course at 1 m/s
    true_v = np.tile([1.0, 0.0, 0.0], (steps, 1))
    true = dead_reckon(np.zeros(3), np.column_stack([np.zeros(steps), psi]), true_v, dt)
    measured_v = (1 + scale) * true_v + sigma * rng.standard_normal((steps, 3))
    estimate = dead_reckon(np.zeros(3), np.column_stack([np.zeros(steps), psi + heading_bias]), measured_v, dt)
    error = np.linalg.norm((estimate - true)[:, :2], axis=1)
    distance = np.arange(steps + 1) * dt
    assert abs(error[-1] / distance[-1] / rate - 1.0) < 0.1
    assert abs(error[steps // 2] / error[-1] - 0.5) < 0.05  # linear in the distance
    # negative control: no bias, only white noise: a random walk far below the rate
    unbiased = dead_reckon(np.zeros(3), np.column_stack([np.zeros(steps), psi]),
                           true_v + sigma * rng.standard_normal((steps, 3)), dt)
    assert np.linalg.norm((unbiased - true)[-1, :2]) < 0.2 * rate * distance[-1]


def test_dead_reckoning_system_matches_the_pure_integration() -> None:
    states = np.tile(STATE, (60, 1))
    states[:, 4] = 2.3 + 0.01 * np.arange(60)
    states[:, 5] = 1.0 + 0.002 * np.arange(60)
    system = DeadReckoning(PERIOD, STATE[:3], STATE[5:8], velocity=False, attitude=False)
    out = _samples(system, "position", 60, states)
    expected = dead_reckon(STATE[:3], states[:-1, 3:5], states[:-1, 5:8], PERIOD)[:, :2]
    np.testing.assert_allclose(out, expected, rtol=0.0, atol=1e-12)


def _fused_depth(gain: float, depth: np.ndarray, rate: np.ndarray, start: float) -> np.ndarray:
    estimate, out = start, []
    for k in range(len(depth)):
        estimate = depth_fusion_step(estimate, rate[k - 1] if k else 0.0, depth[k], gain, PERIOD if k else 0.0)
        out.append(estimate)
    return np.array(out)


def test_depth_fusion_filters_the_depth_noise_at_its_predicted_level() -> None:
    rng = np.random.default_rng(3)
    steps, sigma_z, sigma_rate, climb = 6000, 0.01, 0.01, -0.1
    true = 5.0 + climb * PERIOD * np.arange(steps)
    depth = true + sigma_z * rng.standard_normal(steps)
    rate = climb + sigma_rate * rng.standard_normal(steps)
    gain = averaging_weight(PERIOD, 0.5)
    error = (_fused_depth(gain, depth, rate, 5.0) - true)[200:]
    keep = (1.0 - gain) ** 2
    predicted = math.sqrt(gain / (2.0 - gain) * sigma_z**2 + keep / (1.0 - keep) * (sigma_rate * PERIOD) ** 2)
    assert abs(error.std() / predicted - 1.0) < 0.15, (error.std(), predicted)
    assert error.std() < 0.3 * sigma_z
    assert abs(error.mean()) < 0.1 * sigma_z  # no lag on a steady climb: the rate carries it
    # a constant rate bias b leaves b T (1 - K) / K
    biased = (_fused_depth(gain, true, np.full(steps, climb + 0.02), 5.0) - true)[200:]
    np.testing.assert_allclose(biased, 0.02 * PERIOD * (1.0 - gain) / gain, rtol=1e-6)
    # negative control: K = 1 is the raw sensor
    np.testing.assert_allclose(_fused_depth(1.0, depth, rate, 5.0), depth, rtol=0.0, atol=1e-15)


def test_dead_reckoning_fuses_the_depth_sensor_as_the_pure_step() -> None:
    rng = np.random.default_rng(5)
    states = np.tile(STATE, (80, 1))
    states[:, 3] = 0.1  # climbing at 1.05 m/s under 0.1 rad of pitch
    depth = STATE[2] + 0.01 * rng.standard_normal(80)
    gain = averaging_weight(PERIOD, 0.5)
    system = DeadReckoning(PERIOD, STATE[:3], STATE[5:8], velocity=False, attitude=False, depth_gain=gain)
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.GetInputPort("state").FixValue(context, states[0])
    system.GetInputPort("depth").FixValue(context, depth[:1])
    simulator.Initialize()
    rows = []
    for k in range(80):
        simulator.AdvanceTo(k * PERIOD)
        rows.append(system.GetOutputPort("depth").Eval(context)[0])
        system.GetInputPort("depth").FixValue(context, depth[k:k + 1])
    rate = np.array([(rotation_earth_from_body(0.1, STATE[4]) @ STATE[5:8])[2]] * 80)
    # the output at t_k is the prediction from the fused estimate at t_{k-1}
    fused = _fused_depth(gain, depth, rate, STATE[2])
    np.testing.assert_allclose(rows[1:], fused[:-1] + PERIOD * rate[:-1], rtol=0.0, atol=1e-12)
    with pytest.raises(ValueError, match="depth_gain"):
        DeadReckoning(PERIOD, STATE[:3], STATE[5:8], depth_gain=0.0)


def test_navigation_depth_is_fused_in_the_closed_loop() -> None:
    sensors = {"depth": {"enabled": True, "noise_std_m": 0.01}, "navigation": {"enabled": True}}
    errors = {}
    for tau in (0.5, 0.0):
        scenario = load_scenario("paper", {"sensors": {**sensors, "navigation": {"enabled": True,
                                                                                 "depth_time_constant_s": tau}}})
        log = simulate(scenario, "mpc", duration_s=6.0)
        errors[tau] = np.std(log.signals["measured_state"][20:, 2] - log.state[20:, 2])
    assert errors[0.0] > 0.008  # the raw sensor's 1 cm
    assert errors[0.5] < 0.4 * errors[0.0], errors


def test_bad_sensor_configuration_is_named() -> None:
    with pytest.raises(ConfigError, match=r"sensors\.dvl\.dropout_probability"):
        load_scenario("paper", {"sensors": {"dvl": {"dropout_probability": 1.5}}})
    with pytest.raises(ConfigError, match=r"sensors\.ahrs\.heading_noise_deg"):
        load_scenario("paper", {"sensors": {"ahrs": {"heading_noise_deg": -1.0}}})
    assert not SensorsConfig().measured


def _short(scenario, sensors: dict | None) -> object:
    if sensors is not None:
        scenario = scenario.replace(sensors=load_scenario("paper", {"sensors": sensors}).sensors)
    return simulate(scenario, "ilos-pid", duration_s=2.0)


@pytest.mark.slow
def test_sensors_off_run_is_identical_and_noiseless_sensors_pass_the_true_state(paper_scenario) -> None:
    built = build_diagram(paper_scenario, "ilos-pid")
    assert not built.sensors
    names = {system.get_name() for system in built.diagram.GetSystems()}
    assert "measured_state" not in names
    base = _short(paper_scenario, None)
    assert "measured_state" not in base.signals
    # off sections with other magnitudes: the same run, bit for bit
    off = _short(paper_scenario, {"dvl": {"noise_std_m_s": 0.5}, "ahrs": {"heading_bias_deg": 5.0}})
    np.testing.assert_array_equal(off.state, base.state)
    # every sensor but navigation on with zero error: the controller reads exactly the true state
    exact = {"dvl": {"enabled": True, "noise_std_m_s": 0.0, "scale_bias": 0.0},
             "ahrs": {"enabled": True, "pitch_noise_deg": 0.0, "heading_noise_deg": 0.0, "rate_noise_deg_s": 0.0},
             "depth": {"enabled": True, "noise_std_m": 0.0}}
    passed = _short(paper_scenario, exact)
    np.testing.assert_array_equal(passed.state, base.state)
    np.testing.assert_array_equal(passed.signals["measured_state"], passed.state)
    # negative control: with the noise on, the run differs
    noisy = _short(paper_scenario, {**exact, "dvl": {"enabled": True}})
    assert not np.array_equal(noisy.state, base.state)
    assert 0.0 < np.abs(noisy.signals["measured_state"][:, 5] - noisy.state[:, 5]).max() < 0.02


BENCH_SENSORS = {"dvl": {"enabled": True, "noise_std_m_s": 0.01, "scale_bias": 0.003},
                 "ahrs": {"enabled": True, "heading_bias_deg": 0.23},
                 "depth": {"enabled": True}, "navigation": {"enabled": True}}


@pytest.mark.slow
def test_closed_loop_on_measurements_stays_on_the_path() -> None:
    """``atmpc`` on the benchmark sensors (DVL 1 cm/s per axis): the noise in ``K z`` moves the fins
    by more than their rate limit on some steps, where the tube QPs are answered with the nominal's
    own stage-0 rows (``input_rows_relaxed``) instead of the shifted plan (``docs/design.md`` §7.2)."""
    from auv_drake.metrics import compute_metrics

    scenario = load_scenario("helix-current", {"sensors": BENCH_SENSORS})
    log = simulate(scenario, "atmpc", duration_s=40.0)
    steady = log.time >= 20.0
    measured = log.signals["measured_state"]
    nav = np.linalg.norm(measured[steady, :3] - log.reference_pose[steady, :3], axis=1)
    true = np.linalg.norm(log.state[steady, :3] - log.reference_pose[steady, :3], axis=1)
    assert nav.max() < 0.1, nav.max()
    drift = np.linalg.norm(measured[-1, :2] - log.state[-1, :2])
    assert drift < 0.02 * 40.0  # below 2 % of the distance travelled
    assert true.max() < nav.max() + drift + 0.05
    metrics = compute_metrics(log, scenario)
    pre = metrics["certificate"]["preconditions"]
    assert pre["measurement_error"] is not None and 0.9 < pre["measurement_error"] <= 1.0
    assert "measurement_error" in pre["note"]
    assert metrics["fallbacks"] < 0.05 * len(log.time)
    assert metrics["input_rows_relaxed"] > 0  # the noise did need the relaxed rows
    assert metrics["constraint_violations"]["rate"] == 0  # the clipped actual input keeps the rate limit
    assert metrics["certificate"]["measurement_error"]["navigation_error_max_m"] > 0.0


def test_measurement_error_precondition_on_a_contrived_log() -> None:
    from types import SimpleNamespace

    from auv_drake.metrics_certificate import certificate_figures
    from auv_drake.simulation import SimulationLog

    n = 40
    time = PERIOD * np.arange(n)
    velocity = np.tile([1.05, 0.0, 0.0, 0.0, 0.01], (n, 1))
    pose = np.column_stack([1.05 * time, np.zeros((n, 4))])
    measured = np.hstack([pose, velocity])
    measured[:, 0] += 0.2  # navigation 0.2 m off
    measured[12, 6] += 0.05  # sway: beyond 3 σ = 0.03 m/s once in tube mode
    measured[30, 5] += 0.025  # surge: inside its bound 0.03 + 0.003 · 1.05
    mode = np.full(n, 2.0)
    mode[:10] = 0.0
    log = SimulationLog("atmpc", "contrived", time, np.hstack([pose, velocity]), np.zeros((n, 3)), pose.copy(),
                        np.zeros((n, 5)), np.zeros((n, 5)),
                        signals={"mode": mode[:, None], "nominal_velocity": velocity.copy(),
                                 "measured_state": measured})

    def channel(name: str) -> SimpleNamespace:
        size = 1 if name == "surge" else 2
        tightening = SimpleNamespace(state_lower_tightened=np.full(size, -5.0),
                                     state_upper_tightened=np.full(size, 5.0), input_max_tightened=10.0)
        return SimpleNamespace(tightening=tightening, speed_range=(0.5, 1.5), P=np.eye(size), gamma=0.04 ** 2)

    scenario = load_scenario("paper", {"sensors": {"dvl": {"enabled": True, "noise_std_m_s": 0.01,
                                                           "scale_bias": 0.003}}})
    cert = certificate_figures(log, scenario, SimpleNamespace(channel=channel))
    assert cert["preconditions"]["measurement_error"] == pytest.approx(29 / 30)
    figures = cert["measurement_error"]
    assert figures["channels"]["heading"]["max"][0] == pytest.approx(0.05)
    assert figures["channels"]["heading"]["tube_ratio"][0] == pytest.approx(0.05 / 0.04)
    assert figures["channels"]["heading"]["true_containment"] == 1.0  # the true error is zero
    assert figures["navigation_error_max_m"] == pytest.approx(0.2)
    assert "true state" in cert["preconditions"]["note"]
    # negative control: the same log without the measured state reports nothing
    del log.signals["measured_state"]
    cert = certificate_figures(log, scenario, SimpleNamespace(channel=channel))
    assert cert["preconditions"]["measurement_error"] is None and "measurement_error" not in cert


def test_dvl_dropouts_in_the_loop_are_held_and_counted(paper_scenario) -> None:
    sensors = {"dvl": {"enabled": True, "dropout_probability": 0.3}, "ahrs": {"enabled": True},
               "navigation": {"enabled": True}}
    log = _short(paper_scenario, sensors)
    counters = log.controller_stats["sensors"]
    held = counters["measured_state_held_steps"]
    assert held > 5  # about 0.3 of the 40 steps
    # the sample drawn at the last update is never read: at most one more dropped than held
    assert held <= counters["dvl_dropped_samples"] <= held + 1
    assert counters["dead_reckoning_held_steps"] == held
    assert np.all(np.isfinite(log.signals["measured_state"])) and np.all(np.isfinite(log.state))
    # negative control: without dropouts nothing is held
    assert _short(paper_scenario, {**sensors, "dvl": {"enabled": True}}).controller_stats["sensors"] == {
        "dvl_dropped_samples": 0, "dead_reckoning_held_steps": 0, "measured_state_held_steps": 0}


@pytest.mark.slow
def test_dvl_averaging_scales_the_noise_and_lags_a_ramp() -> None:
    from auv_drake.model.sensors import averaging_weight

    tau = 0.5
    alpha = averaging_weight(PERIOD, tau)
    assert alpha == pytest.approx(1.0 - math.exp(-0.1)) and averaging_weight(PERIOD, 0.0) == 1.0
    config = DvlConfig(enabled=True, noise_std_m_s=0.01, scale_bias=0.0, averaging_time_s=tau, seed=7)
    rows = _samples(DvlBottomTrack(PERIOD, config), "velocity", 4000)[200:]
    ratio = (rows - STATE[5:8]).std(axis=0) / 0.01
    assert np.all(np.abs(ratio / math.sqrt(alpha / (2.0 - alpha)) - 1.0) < 0.15), ratio  # ≈ 0.23, not 1
    # noiseless ramp: the average lags by T (1 − α)/α ≈ τ once settled; the raw output does not lag
    ramp = np.tile(STATE, (200, 1))
    ramp[:, 5] = 1.0 + 0.01 * np.arange(200)
    quiet = DvlConfig(noise_std_m_s=0.0, scale_bias=0.0, averaging_time_s=tau)
    averaged = _samples(DvlBottomTrack(PERIOD, quiet), "velocity", 200, ramp)[:, 0]
    lag_steps = (ramp[-1, 5] - averaged[-1]) / 0.01
    assert lag_steps * PERIOD == pytest.approx(PERIOD * (1.0 - alpha) / alpha, rel=1e-3)
    raw = _samples(DvlBottomTrack(PERIOD, dataclass_replace(quiet, averaging_time_s=0.0)), "velocity", 200, ramp)
    np.testing.assert_array_equal(raw[:, 0], ramp[:, 5])
    pings = _samples(DvlBottomTrack(PERIOD, quiet), "ping_velocity", 200, ramp)  # what dead reckoning reads
    np.testing.assert_array_equal(pings[:, 0], ramp[:, 5])
