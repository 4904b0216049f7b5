"""Tests of the underactuated path-following guidance (``auv_drake.control.guidance.path_guidance``).

The closed-loop tests use the comparison the project's no-drift criterion is built on: on a 100 s
run, the maximum position deviation over [65, 100] s may exceed that over [30, 65] s by at most 10 %.
The paper's literal guidance (``guidance.model: paper``) fails it on the helix; the default passes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auv_drake.config import ConfigError
from auv_drake.control.guidance.catch_up import CatchUpReference
from auv_drake.control.guidance.command_limits import steady_turn_rate_per_speed
from auv_drake.control.guidance.path_guidance import UnderactuatedGuidance
from auv_drake.control.guidance.path_prediction import steady_sideslip_ratios
from auv_drake.metrics_signals import water_relative_velocity
from auv_drake.model.channels import channel_model
from auv_drake.model.dynamics import STATE_SIZE, kinematics_matrix
from auv_drake.model.reference import HelixPath
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import load_scenario
from auv_drake.simulation import simulate
from auv_drake.synthesis.path_needs import steady_turn
from auv_drake.systems.guidance import held_yaw_rate


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("remus100")


def _windows(log) -> tuple[float, float]:
    error = np.linalg.norm(log.state[:, :3] - log.reference_pose[:, :3], axis=1)
    middle = error[(log.time >= 30.0) & (log.time < 65.0)].max()
    last = error[log.time >= 65.0].max()
    return float(middle), float(last)


@pytest.mark.parametrize("speed", [0.8, 1.0, 1.2])
def test_steady_sideslip_ratios_are_steady_states_of_the_channel_models(vehicle, speed):
    """``v = k_v r`` (``w = k_w q``) with some fin angle zeroes the channel model of eqs. (19)–(23)."""
    k_v, k_w = steady_sideslip_ratios(vehicle)
    for name, ratio in (("heading", k_v), ("depth", k_w)):
        model = channel_model(vehicle, name, speed)
        rate = 0.04
        x = np.array([ratio * rate, rate])
        fin = -(model.A[1] @ x) / model.B[1, 0]  # the second row fixes the fin angle
        residual = model.A @ x + model.B[:, 0] * fin
        assert np.abs(residual).max() < 1e-12
    # the REMUS figure: ≈ −0.43 m of sway per rad/s of yaw rate (it side-slips outwards in a turn)
    assert -0.5 < k_v < -0.35 and 0.35 < k_w < 0.5


def _nonlinear_prediction(guidance, state, preview, moves, current=None):
    """The same discrete model as the guidance's (body velocities held over each step of ``h``),
    but with the kinematics ``J(η)`` integrated finely within the step (the vehicle turns while it
    moves), the sway over ground turning with the heading in a horizontal ``current`` exactly, and
    the exact path-frame errors (no small-angle linearisation)."""
    current = np.zeros(3) if current is None else current
    h = guidance.step_length
    substeps = 50
    pose = state[:5].copy()
    rates = state[[5, 8, 9]].copy()
    v_m, w_m, q_m, r_m = state[6], state[7], state[8], state[9]

    def current_sway(psi):  # the current's body-frame sway component
        return -math.sin(psi) * current[0] + math.cos(psi) * current[1]

    v_water = v_m - current_sway(state[4])
    errors = []
    for k in range(guidance.horizon):
        command = moves[guidance._stage_move[k]]
        for _ in range(substeps):
            nu = np.array([rates[0], v_water + current_sway(pose[4]) + guidance.k_v * (rates[2] - r_m),
                           w_m + guidance.k_w * (rates[1] - q_m), rates[1], rates[2]])
            pose = pose + (h / substeps) * kinematics_matrix(pose) @ nu
        rates = rates + guidance._path_model.lag * (command - rates)
        state_k = np.concatenate([pose, np.zeros(5)])
        errors.append(guidance.reference_frame_errors(state_k, preview[k + 1, :5])[:3])
    return np.array(errors)


def test_linear_prediction_matches_the_exact_kinematics_near_the_path(vehicle):
    """Near the path (decimetres, a few degrees) the condensed prediction ``y = y0 + Y z`` of the
    position errors equals the exact-kinematics prediction to 2 cm over the 6 s horizon (the
    residual is second order in the attitude errors; a frame-stepping error of one Euler step
    of the reference arc gives 7 cm)."""
    scenario = load_scenario("helix")
    guidance = UnderactuatedGuidance(scenario.guidance, vehicle, scenario.simulation.control_period_s)
    shape = HelixPath(HelixPath.Parameters())
    t0 = 12.0
    times = t0 + guidance.step_length * np.arange(guidance.horizon + 1)
    poses, speeds = shape.evaluate_many(times)
    preview = np.column_stack([poses, speeds[:, 0]])
    rng = np.random.default_rng(3)
    for _ in range(5):
        state = np.zeros(STATE_SIZE)
        state[:3] = poses[0, :3] + rng.uniform(-0.3, 0.3, 3)
        state[3] = poses[0, 3] + math.radians(rng.uniform(-2, 2))
        state[4] = poses[0, 4] + math.radians(rng.uniform(-3, 3))
        state[5:] = [1.0 + rng.uniform(-0.05, 0.05), -0.02, 0.003, 0.002, 0.05]
        moves = np.column_stack([1.0 + rng.uniform(-0.05, 0.05, guidance.n_moves),
                                 rng.uniform(-0.01, 0.01, guidance.n_moves),
                                 0.05 + rng.uniform(-0.02, 0.02, guidance.n_moves)])
        guidance._plan_u[:] = moves[guidance._stage_move, 0]
        Y, y0, _, _, _ = guidance.prediction(state, preview, np.zeros(3))
        linear = (y0 + Y @ moves.reshape(-1)).reshape(-1, 5)[:, :3]
        exact = _nonlinear_prediction(guidance, state, preview, moves)
        assert np.abs(linear - exact).max() < 0.02


@pytest.mark.parametrize("crab_deg", [-18.0, 12.0])
def test_linear_prediction_matches_the_exact_kinematics_while_crabbing(vehicle, crab_deg):
    """Crabbing 12–18° on a straight line in the cross current that holds its course there
    (0.22–0.34 m/s at 1 m/s), the prediction is linearised about the measured course error, so the
    position errors equal the exact kinematics to 1 cm over the horizon. Linearised about the path's
    tangent instead, the model reads a drift ``v̄ ē²/2`` and an along-track speed ``u (1 + ē²)`` the
    vehicle does not have (2–6 cm across and 0.15–0.28 m along over the 6 s horizon)."""
    scenario = load_scenario("line-cross-current")
    guidance = UnderactuatedGuidance(scenario.guidance, vehicle, scenario.simulation.control_period_s)
    times = guidance.step_length * np.arange(guidance.horizon + 1)
    preview = np.zeros((times.size, 6))
    preview[:, 0], preview[:, 5] = times, 1.0
    crab = math.radians(crab_deg)
    rng = np.random.default_rng(5)
    for _ in range(5):
        state = np.zeros(STATE_SIZE)
        state[1] = rng.uniform(-0.2, 0.2)
        state[4] = crab + math.radians(rng.uniform(-1, 1))
        state[5:] = [1.0, -math.tan(crab), 0.0, 0.0, 0.0]  # no drift over ground at the crab
        current = np.array([0.0, -math.tan(crab) / math.cos(crab), 0.0])  # all of the sway over ground
        moves = np.column_stack([1.0 + rng.uniform(-0.05, 0.05, guidance.n_moves),
                                 np.zeros(guidance.n_moves), rng.uniform(-0.01, 0.01, guidance.n_moves)])
        guidance._plan_u[:] = moves[guidance._stage_move, 0]
        Y, y0, _, _, _ = guidance.prediction(state, preview, current)
        linear = (y0 + Y @ moves.reshape(-1)).reshape(-1, 5)[:, :3]
        exact = _nonlinear_prediction(guidance, state, preview, moves, current)
        assert np.abs(linear - exact).max() < 0.01


@pytest.mark.slow
def test_default_guidance_does_not_drift_on_the_helix_where_the_papers_does():
    """Helix, no current, nominal MPC below: the paper's literal LMPC (commanding sway and heave)
    lets the cross-track error grow; the default guidance converges and stays within 10 cm."""
    scenario = load_scenario("helix")
    middle, last = _windows(simulate(scenario, "mpc", duration_s=100.0))
    assert last <= 1.1 * middle
    assert max(middle, last) <= 0.10
    paper = load_scenario("helix", overrides={"guidance": {"model": "paper"}})
    middle, last = _windows(simulate(paper, "mpc", duration_s=100.0))
    assert last > 1.1 * middle  # the drift the underactuated model removes
    assert last > 0.5


@pytest.mark.slow
def test_straight_line_in_a_cross_current_is_held_within_3_cm():
    """0.1 m/s across the line: the vehicle crabs (its yaw leaves the tangent), its course does not."""
    log = simulate(load_scenario("line-cross-current"), "atmpc", duration_s=100.0)
    middle, last = _windows(log)
    assert max(middle, last) <= 0.03
    assert last <= 1.1 * middle or last <= 0.01
    steady = log.time >= 30.0
    crab = np.degrees(np.abs(log.state[steady, 4] - log.reference_pose[steady, 4])).mean()
    assert crab > 3.0  # ≈ atan(0.1 / 1) = 5.7°: heading into the current


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["mpc", "rtmpc", "atmpc"])
def test_helix_in_a_current_is_held_within_10_cm(controller):
    log = simulate(load_scenario("helix-current"), controller, duration_s=100.0)
    middle, last = _windows(log)
    assert max(middle, last) <= 0.10
    assert last <= 1.1 * middle or last <= 0.02


def test_surge_command_through_the_water_is_capped_in_a_head_current(vehicle):
    """The channel controllers receive ``u_d − u_c``: far behind the path, the surge command over
    ground saturates at ``surge_command_max + u_c``, so that the command through the water is the
    cap (1.15 m/s) whatever the current along the body (and at most the guidance's surge speed
    bound over ground, 1.2 m/s, with a following current)."""
    scenario = load_scenario("line-cross-current")
    cap = scenario.guidance.underactuated.surge_command_max
    times = 2.0 + 0.5 * np.arange(13)
    preview = np.zeros((13, 6))
    preview[:, 0], preview[:, 5] = times, 1.0  # along +x (north) at 1 m/s
    state = np.zeros(STATE_SIZE)
    state[0], state[5] = -5.0, 1.0  # 7 m behind the reference, heading north at 1 m/s
    ground_max = scenario.guidance.speed_max[0]
    for current, through_water in ((np.zeros(3), cap), (np.array([-0.1, 0.0, 0.0]), cap),
                                   (np.array([0.02, 0.03, 0.0]), cap),
                                   (np.array([0.08, 0.03, 0.0]), ground_max - 0.08)):
        guidance = UnderactuatedGuidance(scenario.guidance, vehicle, scenario.simulation.control_period_s,
                                         initial_speed=np.array([1.0, 0, 0, 0, 0]))
        for _ in range(60):  # past the per-step increment limit
            v_d = guidance.step(state, preview, current)
        assert v_d[0] - current[0] == pytest.approx(through_water, abs=1e-9), current


@pytest.mark.parametrize("reference", [False, True])
def test_surge_floor_is_through_the_water_in_a_current(vehicle, reference):
    """A vehicle ahead of its timetable slows to the surge floor, and the floor (the certified
    window's bottom, the rudder's turn speed) is a speed through the water: over ground the command
    settles at ``floor + u_c``, below the floor in a head current and above it in a following one,
    in the compiled update and in the numpy reference. The yaw-rate command keeps to what the rudder
    holds at the speed through the water. Negative control: with the current at zero the command is
    the floor itself, so a floor over ground would hold the vehicle 0.1 m/s faster through a head
    current than certified."""
    scenario = load_scenario("helix")
    law = scenario.guidance.underactuated
    rudder_max = float(scenario.actuators.magnitude()[1])
    yaw_rate_max = 0.6 * law.turn_box_fraction * scenario.synthesis.state_box("heading")[1]
    floor = 1.0
    slope = steady_turn_rate_per_speed(vehicle) * law.turn_rudder_fraction * rudder_max
    preview = np.zeros((13, 6))
    preview[:, 0], preview[:, 5] = 0.5 * np.arange(13), 1.0  # along +x (north) at 1 m/s
    state = np.zeros(STATE_SIZE)
    state[0], state[5] = 1.0, 1.0  # 1 m ahead of the reference, on the path, heading north
    for along_body in (-0.1, 0.0, 0.08):
        current = np.array([along_body, 0.0, 0.0])
        guidance = UnderactuatedGuidance(scenario.guidance, vehicle, scenario.simulation.control_period_s,
                                         initial_speed=np.array([1.0, 0, 0, 0, 0]), yaw_rate_max=yaw_rate_max,
                                         rudder_max=rudder_max, surge_min=floor, reference=reference)
        commands = np.array([guidance.step(state, preview, current) for _ in range(60)])
        assert guidance.path_acquired
        assert commands[-1, 0] - along_body == pytest.approx(floor, abs=1e-9), along_body
        assert np.all(np.abs(commands[:, 4]) <= slope * (commands[:, 0] - along_body) + 1e-9)


@pytest.mark.parametrize("reference", [False, True])
def test_on_the_timetable_the_turn_speed_floor_yields_to_the_timetables_speed(vehicle, reference):
    """The nominal MPC's guidance (no certified window): the turn speed of its yaw-rate bound,
    0.8 x 0.18 rad/s, is 0.74 m/s through the water. A path at 0.8 m/s in a 0.2 m/s following
    current needs 0.6 m/s through the water; a vehicle ahead of its timetable on the acquired path
    slows to that, in the compiled update and in the numpy reference. Held at the turn speed it
    would fly 0.14 m/s faster than its timetable and run away from it."""
    scenario = load_scenario("helix")
    law = scenario.guidance.underactuated
    rudder_max = float(scenario.actuators.magnitude()[1])
    yaw_rate_max = law.turn_box_fraction * scenario.synthesis.heading_state_box[1]
    slope = steady_turn_rate_per_speed(vehicle) * law.turn_rudder_fraction * rudder_max
    turn_speed = yaw_rate_max / slope
    path_speed, following = 0.8, 0.2
    assert turn_speed > path_speed - following + 0.1  # the case: the turn speed is above the need
    preview = np.zeros((13, 6))
    preview[:, 0], preview[:, 5] = path_speed * 0.5 * np.arange(13), path_speed  # along +x (north)
    state = np.zeros(STATE_SIZE)
    state[0], state[5] = 1.0, 0.8  # 1 m ahead of the reference, on the path, heading north
    current = np.array([following, 0.0, 0.0])
    guidance = UnderactuatedGuidance(scenario.guidance, vehicle, scenario.simulation.control_period_s,
                                     initial_speed=np.array([0.8, 0, 0, 0, 0]), yaw_rate_max=yaw_rate_max,
                                     rudder_max=rudder_max, reference=reference)
    commands = np.array([guidance.step(state, preview, current) for _ in range(60)])
    assert guidance.path_acquired
    assert commands[-1, 0] - following == pytest.approx(path_speed - following, abs=1e-6)
    assert np.all(np.abs(commands[:, 4]) <= slope * (commands[:, 0] - following) + 1e-9)


@pytest.mark.parametrize("reference", [False, True])
def test_acquisition_step_keeps_the_command_box_valid_in_a_head_current(vehicle, reference):
    """On the step the path is acquired the surge floor rises to the certified window's bottom; in
    a head current that floor over ground (``floor + u_c``) is below the cap over ground
    (``cap + u_c``), but the floor through the water alone is above it. The box the QP receives on
    that step must be the shifted one: no QP failure, no held command, and the command through the
    water at least the floor. (Before, the latch wrote the unshifted floor, the box was empty and
    every solver failed: one guidance fallback per run in a head current.)"""
    scenario = load_scenario("helix")
    law = scenario.guidance.underactuated
    rudder_max = float(scenario.actuators.magnitude()[1])
    approach = law.turn_box_fraction * scenario.synthesis.state_box("heading")[1]
    floor, cap, head = 1.1, 1.15, -0.2
    guidance = UnderactuatedGuidance(scenario.guidance, vehicle, scenario.simulation.control_period_s,
                                     initial_speed=np.array([1.0, 0, 0, 0, 0]), yaw_rate_max=0.6 * approach,
                                     rudder_max=rudder_max, surge_min=floor, approach_yaw_rate_max=approach,
                                     surge_max=cap, reference=reference)
    preview = np.zeros((13, 6))
    preview[:, 0], preview[:, 5] = 0.5 * np.arange(13), 1.0  # along +x (north) at 1 m/s
    state = np.zeros(STATE_SIZE)
    state[5] = 1.0  # on the path, aligned: acquired at the first step
    current = np.array([head, 0.0, 0.0])
    commands = np.array([guidance.step(state, preview, current) for _ in range(40)])
    assert guidance.path_acquired
    assert guidance.qp_failures == 0 and guidance.fallbacks == 0
    assert np.all(commands[:, 0] - head >= floor - 1e-9)


def _arc_pose(radius: float, arc: np.ndarray) -> np.ndarray:
    """Poses ``(x, y, z, θ, ψ)`` at arc lengths ``arc`` of a level circle to starboard from the origin,
    heading north (``radius = inf``: the straight line north)."""
    pose = np.zeros((np.size(arc), 5))
    if math.isinf(radius):
        pose[:, 0] = arc
        return pose
    angle = np.asarray(arc) / radius
    pose[:, 0], pose[:, 1], pose[:, 4] = radius * np.sin(angle), radius * (1.0 - np.cos(angle)), angle
    return pose


@pytest.mark.parametrize("reference", [False, True])
def test_catch_up_keeps_the_turn_the_yaw_rate_bound_holds(vehicle, reference):
    """A vehicle 3 m behind its timetable on a tight circle (radius ``R``) catches up along the path
    (a vehicle on the path that flies the commanded surge through the prediction's lag and turns
    with the path), and the acquired guidance caps its surge command over ground at the speed at which the yaw-rate
    bound ``r̄`` holds the path's turn: ``r̄ R`` in still water (``r̄_h R`` with a held turn rate
    ``r̄_h < r̄``); lower in a current that follows the path (the crab angle turns with the course),
    higher in a head current. Negative control: on a straight line the same catch-up takes the
    command to the guidance's cap."""
    scenario = load_scenario("helix")
    law = scenario.guidance.underactuated
    rudder_max = float(scenario.actuators.magnitude()[1])
    period = scenario.simulation.control_period_s
    yaw_rate_max, floor, radius, speed, behind = 0.06, 0.6, 15.0, 1.0, 3.0
    offsets = law.prediction_period_s * speed * np.arange(sum(law.move_blocks) + 1)
    top = {}
    for case, curve_radius, north, held in (("still", radius, 0.0, None), ("following", radius, 0.1, None),
                                            ("head", radius, -0.1, None), ("held", radius, 0.0, 0.045),
                                            ("line", math.inf, 0.0, None)):
        guidance = UnderactuatedGuidance(scenario.guidance, vehicle, period,
                                         initial_speed=np.array([1.0, 0, 0, 0, 0]), yaw_rate_max=yaw_rate_max,
                                         rudder_max=rudder_max, surge_min=floor, reference=reference,
                                         held_yaw_rate=held)
        current = np.array([north, 0.0, 0.0])  # the circle starts northwards: along the path at first
        commands, caught_up, arc, surge = [], [], 0.0, 1.0
        for k in range(160):
            timetable = speed * period * k
            preview = np.column_stack([_arc_pose(curve_radius, timetable + offsets), np.full(offsets.size, speed)])
            # on the path and aligned, at the start until its timed point is 3 m out, then flying
            # along the path at the surge that follows the command through the prediction's lag
            if commands:
                surge += period / law.response_time_s[0] * (commands[-1] - surge)
            if timetable > behind:
                arc += period * surge
            state = np.zeros(STATE_SIZE)
            state[:5] = _arc_pose(curve_radius, np.array([arc]))[0]
            state[5], state[9] = surge, surge / curve_radius
            commands.append(guidance.step(state, preview, current)[0])
            caught_up.append(guidance.catch_up_lag_s > 0.0)
        assert guidance.path_acquired and guidance.qp_failures == 0
        assert all(caught_up[120:]), case
        top[case] = float(np.max(commands[120:]))  # in catch-up, past the ramp (per-step increment limit)
    assert top["still"] == pytest.approx(yaw_rate_max * radius, rel=1e-3)  # κ over chords, not arcs
    assert top["held"] == pytest.approx(0.045 * radius, rel=1e-3)  # the held turn, not the bound
    assert top["following"] < top["still"] - 0.05 and top["head"] > top["still"] + 0.05
    cap = min(scenario.guidance.speed_max[0], law.surge_command_max)  # over ground, in still water
    assert top["line"] == pytest.approx(cap, abs=1e-6) and top["still"] < cap - 0.2


def _sine_preview(times: np.ndarray, speed: float, amplitude: float, omega: float) -> np.ndarray:
    """``(η_r, u_sr)`` of the level sine ``(U t, A sin ωt)`` at ``times``."""
    preview = np.zeros((np.size(times), 6))
    slope = amplitude * omega * np.cos(omega * np.asarray(times))
    preview[:, 0], preview[:, 1] = speed * np.asarray(times), amplitude * np.sin(omega * np.asarray(times))
    preview[:, 4], preview[:, 5] = np.arctan2(slope, speed), np.hypot(speed, slope)
    return preview


@pytest.mark.parametrize("reference", [False, True])
def test_catch_up_stays_on_the_bends_of_a_sine(vehicle, reference):
    """A timetable faster than the surge cap (1.3 m/s on the paper's sine, cap 1.15 m/s) keeps the
    vehicle in catch-up for the whole run; it must still fly on the path's geometry through every
    bend. A kinematic vehicle follows the surge and yaw-rate commands through the prediction's lags.
    On the timetable's pace with the along-track term shifted instead (the earlier catch-up), the QP
    bought along-track progress with cross-track error and flew 0.12 m inside the bends."""
    scenario = load_scenario("helix")
    law = scenario.guidance.underactuated
    period = scenario.simulation.control_period_s
    speed, amplitude, omega = 1.3, 5.0, 0.1
    guidance = UnderactuatedGuidance(scenario.guidance, vehicle, period, initial_speed=np.array([1.0, 0, 0, 0, 0]),
                                     yaw_rate_max=0.08, rudder_max=float(scenario.actuators.magnitude()[1]),
                                     surge_min=0.6, reference=reference)
    grid = law.prediction_period_s * np.arange(sum(law.move_blocks) + 1)
    curve = _sine_preview(np.linspace(0.0, 60.0, 60001), speed, amplitude, omega)[:, :2]
    state = np.zeros(STATE_SIZE)
    state[4], state[5] = _sine_preview(np.zeros(1), speed, amplitude, omega)[0, 4], 1.0
    distance, lags = [], []
    for k in range(int(55.0 / period)):  # the bend at t = 47 s
        v_d = guidance.step(state, _sine_preview(period * k + grid, speed, amplitude, omega), np.zeros(3))
        state[5] += period / law.response_time_s[0] * (v_d[0] - state[5])
        state[9] += period / law.response_time_s[2] * (v_d[4] - state[9])
        state[4] += period * state[9]
        state[:2] += period * state[5] * np.array([math.cos(state[4]), math.sin(state[4])])
        if k * period >= 30.0 and k % 10 == 0:  # past the start-up
            near = curve[np.abs(curve[:, 0] - state[0]) < 2.0]
            distance.append(float(np.min(np.hypot(*(near - state[:2]).T))))
            lags.append(guidance.catch_up_lag_s)
    assert min(lags) > 0.0  # in catch-up throughout
    assert guidance.qp_failures == 0
    assert max(distance) < 0.02


@pytest.mark.parametrize("reference", [False, True])
@pytest.mark.parametrize("release_m, held_at_top", [(None, True), (1.5, False)])
def test_catch_up_hands_over_to_the_timetable_below_the_certified_top(vehicle, reference, release_m, held_at_top):
    """Released 3 m behind its timed point on a 1 m/s line, the vehicle catches up at the certified
    top (1.08 m/s) and the timed reference takes over once the lag is below ``catch_up_release_m``
    (5 cm): the surge command never leaves the certified window and the lag closes to a few
    centimetres. Negative control: released at ``along_track_error_max_m`` (1.5 m) the QP meets a
    1.5 m along-track error and the timetable's surge cap (1.15 m/s) in one step, and flies at that
    cap, above the window where the tube engages, for seconds."""
    scenario = load_scenario("helix")
    law = scenario.guidance.underactuated
    if release_m is not None:
        law = dataclasses.replace(law, catch_up_release_m=release_m)
    config = dataclasses.replace(scenario.guidance, underactuated=law)
    period = scenario.simulation.control_period_s
    guidance = UnderactuatedGuidance(config, vehicle, period, initial_speed=np.array([1.0, 0, 0, 0, 0]),
                                     yaw_rate_max=0.08, rudder_max=float(scenario.actuators.magnitude()[1]),
                                     surge_min=0.6, surge_max=1.08, reference=reference)
    grid = law.prediction_period_s * np.arange(sum(law.move_blocks) + 1)
    state = np.zeros(STATE_SIZE)
    state[0], state[5] = -3.0, 1.0
    commands, lags = [], []
    for k in range(int(60.0 / period)):
        v_d = guidance.step(state, _sine_preview(period * k + grid, 1.0, 0.0, 0.0), np.zeros(3))
        state[5] += period / law.response_time_s[0] * (v_d[0] - state[5])
        state[0] += period * state[5]
        commands.append(v_d[0])
        lags.append(period * k + period - state[0])
    assert guidance.path_acquired and guidance.qp_failures == 0
    assert abs(lags[-1]) < 0.05
    above_top_s = period * np.count_nonzero(np.array(commands[int(1.0 / period):]) > 1.08 + 1e-6)
    assert (above_top_s == 0.0) == held_at_top, above_top_s
    assert held_at_top or above_top_s > 5.0


@pytest.mark.parametrize("reference", [False, True])
def test_a_timetable_out_of_reach_is_caught_up_on_the_path_not_chased(vehicle, reference):
    """A line at 1.25 m/s in still water needs more than the 1.15 m/s surge cap through the water:
    the vehicle falls behind whatever it does. The catch-up engages once the lag exceeds
    ``catch_up_release_m`` (5 cm), long before ``along_track_error_max_m`` (1.5 m), and the surge
    flies at the cap. Negative control: at 1.1 m/s the timetable is in reach and the timed
    reference is kept (no catch-up)."""
    scenario = load_scenario("helix")
    law = scenario.guidance.underactuated
    period = scenario.simulation.control_period_s
    grid = law.prediction_period_s * np.arange(sum(law.move_blocks) + 1)
    for path_speed, out_of_reach in ((1.25, True), (1.1, False)):
        guidance = UnderactuatedGuidance(scenario.guidance, vehicle, period,
                                         initial_speed=np.array([path_speed, 0, 0, 0, 0]), yaw_rate_max=0.08,
                                         rudder_max=float(scenario.actuators.magnitude()[1]), reference=reference)
        state = np.zeros(STATE_SIZE)
        state[5] = min(path_speed, law.surge_command_max)
        engaged_lags = []
        for k in range(int(10.0 / period)):
            v_d = guidance.step(state, _sine_preview(period * k + grid, path_speed, 0.0, 0.0), np.zeros(3))
            state[5] += period / law.response_time_s[0] * (v_d[0] - state[5])
            state[0] += period * state[5]
            lag = path_speed * period * (k + 1) - state[0]
            if guidance.catch_up_lag_s > 0.0:
                engaged_lags.append(lag)
        assert guidance.qp_failures == 0
        if out_of_reach:
            assert engaged_lags and max(engaged_lags) < law.along_track_error_max_m, engaged_lags[-3:]
            assert v_d[0] == pytest.approx(law.surge_command_max, abs=1e-6)
        else:
            assert not engaged_lags


class _HeadingTube:
    """The two facts :func:`held_yaw_rate` reads of a heading tube: its nominal box and speed range."""

    def __init__(self, sway_max: float, yaw_rate_max: float, speed_range: tuple[float, float]) -> None:
        self.speed_range = speed_range
        self._upper = np.array([sway_max, yaw_rate_max])

    def rigid_state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return -self._upper, self._upper


def test_held_yaw_rate_keeps_the_steady_sway_inside_the_nominal_box(vehicle):
    """The held turn is the fastest steady turn whose sway fills the nominal box's sway row at the
    tube's slowest speed; where the sway row leaves room, it is the yaw-rate bound itself."""
    bound, speed = 0.08, 0.9
    held = held_yaw_rate(vehicle, _HeadingTube(0.03, bound, (speed, 1.2)), bound)
    assert 0.0 < held < bound
    assert abs(steady_turn(vehicle, speed, held)[0]) == pytest.approx(0.03, abs=1e-6)
    assert abs(steady_turn(vehicle, 1.2, held)[0]) < 0.03  # the slowest speed needs the most sway
    assert held_yaw_rate(vehicle, _HeadingTube(0.2, bound, (speed, 1.2)), bound) == bound


@pytest.mark.parametrize("pitch_max_deg, keeps_box", [(None, True), (90.0, False)])
@pytest.mark.slow
def test_a_climb_from_a_depth_offset_keeps_the_heave_bound(pitch_max_deg, keeps_box):
    """Released 1 m below the path, level and at rest, the vehicle climbs at the guidance's pitch
    bound: the trim heave of that attitude stays inside the depth channel's heave bound on every
    step, start-up included. Negative control: without the bound (90°) it climbs at ≈ 8° and the
    heave leaves the box."""
    overrides = {"vehicle": {"delta_cd": -0.2}, "initial": {"position_m": [0.0, 2.0, 1.0]}}
    if pitch_max_deg is not None:
        overrides["guidance"] = {"underactuated": {"pitch_max_deg": pitch_max_deg}}
    scenario = load_scenario("paper", overrides=overrides)
    log = simulate(scenario, "rtmpc", duration_s=20.0)
    heave = np.abs(water_relative_velocity(log, scenario)[:, 2])
    heave_bound = scenario.synthesis.state_box("depth")[0]
    assert bool(heave.max() <= heave_bound) == keeps_box
    pitch_max = math.radians(scenario.guidance.underactuated.pitch_max_deg)
    if keeps_box:
        assert np.abs(log.state[:, 3]).max() <= pitch_max + math.radians(0.3)
        assert log.controller_stats["qp_failures_by_channel"]["lmpc"] == 0


def test_pitch_rows_stay_feasible_beyond_the_bound(vehicle):
    """Released pitched up at 8° and still pitching up, beyond the 4° bound that no command can
    reach at once: the rows are relaxed to the least violation and the guidance pitches down."""
    scenario = load_scenario("paper")
    guidance = UnderactuatedGuidance(scenario.guidance, vehicle, scenario.simulation.control_period_s,
                                     initial_speed=np.array([1.0, 0, 0, 0.02, 0]))
    times = 0.5 * np.arange(guidance.horizon + 1)
    preview = np.zeros((guidance.horizon + 1, 6))
    preview[:, 0], preview[:, 5] = times, 1.0
    state = np.zeros(STATE_SIZE)
    state[3], state[5], state[8] = math.radians(8.0), 1.0, 0.02
    for _ in range(20):
        v_d = guidance.step(state, preview)
    assert guidance.qp_failures == 0 and guidance.fallbacks == 0
    assert v_d[3] < 0.0


def test_a_non_finite_measurement_holds_the_command_and_is_counted():
    scenario = load_scenario("helix", overrides={"faults": {"nan_measurement_times_s": [4.0]}})
    log = simulate(scenario, "mpc", duration_s=8.0)
    assert log.controller_stats["faults"]["lmpc"]["non_finite_measurements"] >= 1
    assert np.all(np.isfinite(log.state))
    k = int(round(4.0 / scenario.simulation.control_period_s))
    command = log.signals["speed_command"]
    np.testing.assert_array_equal(command[k], command[k - 1])


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"guidance": {"model": "literal"}}, "guidance.model"),
        ({"guidance": {"underactuated": {"prediction_period_s": 0.0}}}, "guidance.underactuated.prediction_period_s"),
        ({"guidance": {"underactuated": {"move_blocks": [1, 0, 2]}}}, "guidance.underactuated.move_blocks"),
        ({"guidance": {"underactuated": {"Q_position": [1.0, 2.0]}}}, "guidance.underactuated.Q_position"),
        ({"guidance": {"underactuated": {"response_time_s": [1.0, -1.0, 1.0]}}},
         "guidance.underactuated.response_time_s"),
    ],
)
def test_bad_guidance_fields_name_themselves(overrides, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_scenario("paper", overrides=overrides)


@pytest.mark.slow
def test_paper_scenario_atmpc_within_5_cm_and_depth_bounded():
    """The paper's experiment (100 s): ``atmpc``'s steady-phase (t ≥ 30 s) maximum position deviation
    is at most 0.05 m (the paper reports 0.04 m; measured 0.036 m over 300 s) and neither window
    grows; the depth error stays below 1 cm. Before the guidance took the vehicle's direction at
    mid-step the cross-track error followed the path curvature and the figure was 0.059 m."""
    log = simulate(load_scenario("paper"), "atmpc", duration_s=100.0)
    middle, last = _windows(log)
    assert max(middle, last) <= 0.05  # growth: over 300 s in the suite (the 62.8 s sine period
    # puts different curvature in the two 35 s windows of a 100 s run)
    depth_error = np.abs(log.state[:, 2] - log.reference_pose[:, 2])[log.time >= 30.0]
    assert depth_error.max() < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("delta_cd", [-0.2, 0.2])
def test_tube_controller_has_no_along_track_drift_with_either_sign_of_the_uncertainty(delta_cd):
    """Helix with less and with more drag than modelled (``atmpc``, 100 s): no along-track drift. With
    less drag the surge feedback leaves the vehicle a few mm/s faster than its nominal; the surge
    nominal must be free to go below the path speed to take that back (speed range 0.90–1.16 m/s).
    With the range starting at 0.96 m/s the along-track error grew to 0.32 m at δ_CD = −0.15 and
    kept growing. Measured: last window 0.015 m (δ_CD = −0.2, whose start-up transient is still
    0.11 m at 30 s) and 0.02 m (+0.2)."""
    log = simulate(load_scenario("helix", overrides={"vehicle": {"delta_cd": delta_cd}}), "atmpc",
                   duration_s=100.0)
    middle, last = _windows(log)
    assert last <= 0.05
    assert last <= 1.1 * middle or last <= 0.02


@pytest.mark.parametrize("speed", [0.6, 1.0, 1.2])
def test_steady_turn_rate_scales_with_speed_and_rudder(vehicle, speed):
    """``r = c_r ū δ_r`` is the steady turn of the heading channel model at any speed."""
    c_r = steady_turn_rate_per_speed(vehicle)
    model = channel_model(vehicle, "heading", speed)
    rudder = math.radians(12.0)
    steady = -np.linalg.solve(model.A, model.B[:, 0] * rudder)
    assert abs(steady[1]) == pytest.approx(c_r * speed * rudder, rel=1e-9)
    assert 0.15 < c_r * 1.0 * math.radians(15.0) < 0.25  # REMUS at 1 m/s and 15°: ≈ 0.19 rad/s


def _released_off_a_line(guidance, steps: int = 30) -> np.ndarray:
    """Steps the guidance with the vehicle 5 m to port of a northbound line, heading 45° further to
    port at 0.1 m/s (the measurement held); returns every command (steps, 5)."""
    preview = np.zeros((guidance.horizon + 1, 6))
    preview[:, 0], preview[:, 5] = 0.5 * np.arange(guidance.horizon + 1), 1.0
    state = np.zeros(STATE_SIZE)
    state[1], state[4], state[5] = -5.0, math.radians(-45.0), 0.1
    return np.array([guidance.step(state, preview) for _ in range(steps)])


def test_turn_rate_command_follows_the_vehicles_capability(vehicle):
    """With the capability limits the yaw-rate command stays within ``yaw_rate_max`` and never
    exceeds what the rudder can hold at the commanded speed (``|r| ≤ c_r f_δ δ̄ u``, the ramp from
    0.1 m/s included), and the surge command is at least the speed that holds the bounded turn
    (released pointing away from the path the QP cannot plan to turn on the spot); at speed it turns
    faster than the fixed 0.08 rad/s box allows. Negative control: the fixed box stays at 0.08 rad/s."""
    scenario = load_scenario("helix")
    law = scenario.guidance.underactuated
    rudder_max = float(scenario.actuators.magnitude()[1])
    yaw_rate_max = law.turn_box_fraction * scenario.synthesis.state_box("heading")[1]
    capable = UnderactuatedGuidance(scenario.guidance, vehicle, scenario.simulation.control_period_s,
                                    initial_speed=np.array([0.1, 0, 0, 0, 0]), yaw_rate_max=yaw_rate_max,
                                    rudder_max=rudder_max)
    commands = _released_off_a_line(capable)
    slope = steady_turn_rate_per_speed(vehicle) * law.turn_rudder_fraction * rudder_max
    fixed_box = scenario.guidance.speed_max[4]
    assert np.all(np.abs(commands[:, 4]) <= slope * commands[:, 0] + 1e-9)
    assert np.all(np.abs(commands[:, 4]) <= yaw_rate_max + 1e-12)
    assert commands[-1, 0] >= yaw_rate_max / slope - 1e-9
    assert commands[-1, 4] > fixed_box + 0.03  # turning to starboard, towards the path, faster
    assert capable.qp_failures == 0 and capable.fallbacks == 0
    fixed = UnderactuatedGuidance(scenario.guidance, vehicle, scenario.simulation.control_period_s,
                                  initial_speed=np.array([0.1, 0, 0, 0, 0]))
    assert np.abs(_released_off_a_line(fixed)[:, 4]).max() <= fixed_box + 1e-12


def test_approach_bound_until_the_path_is_acquired_then_the_tube_bound(vehicle):
    """Released off a line, a guidance given a tighter (tube) yaw-rate bound and a wider approach
    bound turns at the approach bound, with the surge floor of that turn only; on the path (errors
    and course within the acquisition limits) it latches acquisition, and from then on keeps the
    tube bound and the certified surge window — through a memory round trip as the Drake system
    does it. Negative control: without an approach bound it never exceeds the tube bound."""
    scenario = load_scenario("helix")
    law = scenario.guidance.underactuated
    rudder_max = float(scenario.actuators.magnitude()[1])
    approach = law.turn_box_fraction * scenario.synthesis.state_box("heading")[1]
    tube_bound, floor, cap = 0.6 * approach, 1.0, 1.05
    period = scenario.simulation.control_period_s

    def guidance(approach_bound):
        return UnderactuatedGuidance(scenario.guidance, vehicle, period, initial_speed=np.array([0.1, 0, 0, 0, 0]),
                                     yaw_rate_max=tube_bound, rudder_max=rudder_max, surge_min=floor,
                                     approach_yaw_rate_max=approach_bound, surge_max=cap)

    approaching = guidance(approach)
    commands = _released_off_a_line(approaching)
    assert not approaching.path_acquired
    assert np.abs(commands[:, 4]).max() > tube_bound + 0.01
    assert np.abs(commands[:, 4]).max() <= approach + 1e-12
    assert np.abs(_released_off_a_line(guidance(None))[:, 4]).max() <= tube_bound + 1e-12
    # on the path, aligned: acquired at the first step, the tube bound and floor from then on
    restored = guidance(approach)
    memory = restored.get_memory()
    restored.set_memory(memory)
    preview = np.zeros((restored.horizon + 1, 6))
    preview[:, 0], preview[:, 5] = 0.5 * np.arange(restored.horizon + 1), 1.0
    on_path = np.zeros(STATE_SIZE)
    on_path[5] = 1.0
    restored.step(on_path, preview)
    assert restored.path_acquired
    latched = restored.get_memory()
    fresh = guidance(approach)
    fresh.set_memory(latched)
    assert fresh.path_acquired
    off_path = np.zeros(STATE_SIZE)
    off_path[1], off_path[4], off_path[5] = -5.0, math.radians(-45.0), 1.0
    off_path[0] = -5.0  # 5 m behind its timed point: catch-up
    commands = np.array([fresh.step(off_path, preview) for _ in range(60)])
    assert fresh.path_acquired  # latched: leaving the path does not return to the approach bound
    assert np.abs(commands[:, 4]).max() <= tube_bound + 1e-12
    assert commands[-1, 0] >= floor - 1e-12  # the surge ramps up to the certified floor
    assert commands[:, 0].max() <= cap + 1e-12  # in catch-up, below the certified window's top (no current)


@pytest.mark.parametrize("reference", [False, True])
def test_the_acquired_yaw_rate_bound_is_the_active_speed_cells(vehicle, reference):
    """A tube controller with two speed cells keeps a larger heading nominal box in its fast cell:
    once the path is acquired, the yaw-rate command is bounded by the bound of the cell selected
    (the cell the tube controller ran in), on both update paths. Negative control: with the slow
    cell selected, and without per-cell bounds, the command stays on the smallest bound."""
    scenario = load_scenario("helix")
    rudder_max = float(scenario.actuators.magnitude()[1])
    slow, fast = 0.05, 0.07
    period = scenario.simulation.control_period_s

    def guidance(cells):
        return UnderactuatedGuidance(scenario.guidance, vehicle, period, initial_speed=np.array([1.0, 0, 0, 0, 0]),
                                     yaw_rate_max=slow, rudder_max=rudder_max, surge_min=1.0,
                                     approach_yaw_rate_max=0.15, surge_max=1.1, reference=reference,
                                     cell_yaw_rate_max=cells, cell_held_yaw_rate=cells)

    preview = np.zeros((guidance(None).horizon + 1, 6))
    preview[:, 0], preview[:, 5] = 0.5 * np.arange(preview.shape[0]), 1.0
    on_path = np.zeros(STATE_SIZE)
    on_path[5] = 1.0
    off_path = on_path.copy()
    off_path[1], off_path[4] = -3.0, math.radians(-30.0)  # 3 m to port, pointing away: a hard turn back

    def largest_turn(cell, cells):
        g = guidance(cells)
        g.step(on_path, preview)
        assert g.path_acquired
        turns = []
        for _ in range(20):
            g.select_speed_cell(cell)
            turns.append(abs(g.step(off_path, preview)[4]))
        return max(turns)

    assert largest_turn(1, (slow, fast)) == pytest.approx(fast, abs=1e-9)
    assert largest_turn(0, (slow, fast)) == pytest.approx(slow, abs=1e-9)
    assert largest_turn(1, None) == pytest.approx(slow, abs=1e-9)


@pytest.mark.parametrize("reference", [False, True])
def test_after_the_tube_is_handed_back_the_guidance_has_the_nominal_mpcs_limits(vehicle, reference):
    """Once the tube controller has handed its tube back to the start-up OCP, the acquired path's
    yaw-rate command is bounded by the nominal MPC's bound (the approach's, 0.15 rad/s here), not by
    the tube nominal's (0.05), and neither the certified window's floor (1.0 m/s) nor its catch-up cap
    (1.1 m/s) holds; the flag cleared restores the tube controller's limits (on both update paths)."""
    scenario = load_scenario("helix")
    rudder_max = float(scenario.actuators.magnitude()[1])
    period = scenario.simulation.control_period_s
    g = UnderactuatedGuidance(scenario.guidance, vehicle, period, initial_speed=np.array([1.0, 0, 0, 0, 0]),
                              yaw_rate_max=0.05, rudder_max=rudder_max, surge_min=1.0, approach_yaw_rate_max=0.15,
                              surge_max=1.1, reference=reference, cell_yaw_rate_max=(0.05, 0.07),
                              cell_held_yaw_rate=(0.05, 0.07))
    preview = np.zeros((g.horizon + 1, 6))
    preview[:, 0], preview[:, 5] = 0.5 * np.arange(preview.shape[0]), 1.0
    on_path = np.zeros(STATE_SIZE)
    on_path[5] = 1.0
    g.step(on_path, preview)
    assert g.path_acquired
    off_path = on_path.copy()
    off_path[1], off_path[4] = -3.0, math.radians(-30.0)  # 3 m to port, pointing away: a hard turn back

    def commands(handed_back):
        out = []
        for _ in range(30):
            g.select_speed_cell(0)
            g.hand_back_limits(handed_back)
            out.append(g.step(off_path, preview))
        return np.array(out)

    tube = commands(False)
    assert np.abs(tube[:, 4]).max() == pytest.approx(0.05, abs=1e-9)
    released = commands(True)
    assert np.abs(released[:, 4]).max() > 0.05 + 0.02
    assert np.abs(released[:, 4]).max() <= 0.15 + 1e-12
    assert released[:, 0].min() < 1.0 - 1e-3  # below the certified window's floor: turning at the MPC's speed
    again = commands(False)  # back on the tube's bound once the command has ramped down to it
    assert np.abs(again[-20:, 4]).max() <= 0.05 + 1e-12


def test_catch_up_reference_is_abeam_of_a_lagging_vehicle(vehicle):
    """The vehicle held at the start of a northbound line while the timed point moves on at 1 m/s:
    up to ``along_track_error_max_m`` behind the guidance uses the timed reference; beyond it, the
    reference from the vehicle's projection onto the path (the lag is the timed point's whole lead),
    with the along-track term held at its bound."""
    scenario = load_scenario("helix")
    period = scenario.simulation.control_period_s
    limit = scenario.guidance.underactuated.along_track_error_max_m
    guidance = UnderactuatedGuidance(scenario.guidance, vehicle, period, initial_speed=np.array([1.0, 0, 0, 0, 0]))
    state = np.zeros(STATE_SIZE)
    state[5] = 1.0
    lags = []
    for k in range(int(round(6.0 / period)) + 1):
        t = k * period
        preview = np.zeros((guidance.horizon + 1, 6))
        preview[:, 0], preview[:, 5] = t + 0.5 * np.arange(guidance.horizon + 1), 1.0
        guidance.step(state, preview)
        lags.append(guidance.catch_up_lag_s)
    times = period * np.arange(len(lags))
    lags = np.array(lags)
    assert np.all(lags[times <= limit - 1e-9] == 0.0)
    ahead = times > limit + 1e-9
    np.testing.assert_allclose(lags[ahead], times[ahead], atol=1e-9)
    assert guidance.qp_failures == 0


def _catch_up_on_a_stepped_line(speeds: tuple[float, float], step_s: float, lag_m: float, pace: float,
                                 until_s: float, engaged: bool = False) -> tuple[CatchUpReference, np.ndarray,
                                                                                 np.ndarray]:
    """A :class:`CatchUpReference` fed, every control period until ``until_s``, the timed preview of a
    line along +x whose timetable runs at ``speeds[0]`` until ``step_s``, then at ``speeds[1]``, with
    the vehicle ``lag_m`` behind its timed point (``engaged``: latched as if engaged earlier).
    Returns it, the last catch-up preview and the last timed preview."""
    scenario = load_scenario("helix")
    period, step_length, horizon = scenario.simulation.control_period_s, 0.5, 12
    catch_up = CatchUpReference(scenario.guidance.underactuated, period, step_length, horizon)

    def arc(t):
        t = np.asarray(t, float)
        return np.where(t < step_s, speeds[0] * t, speeds[0] * step_s + speeds[1] * (t - step_s))

    out = preview = None
    for k in range(int(round(until_s / period)) + 1):
        t = k * period
        times = t + step_length * np.arange(horizon + 1)
        preview = np.zeros((horizon + 1, 6))
        preview[:, 0] = arc(times)
        preview[:, 5] = np.where(times < step_s, speeds[0], speeds[1])
        state = np.zeros(STATE_SIZE)
        state[0] = float(arc(t)) - lag_m
        if engaged:
            catch_up.engaged = True
        out = catch_up.preview(state, preview, pace)
    return catch_up, out, preview


def test_catch_up_stages_are_evenly_spaced_across_a_speed_step_of_the_timetable():
    """A line whose timetable steps from 1.2 to 0.8 m/s inside the horizon, the vehicle 3 m behind
    its timed point: the catch-up preview's stages lie ``U_c h`` apart along the path on both sides
    of the step (re-sampled in time at the pace of the projection's speed they were 0.8 / 1.2 as far
    apart beyond it, and the feed-forward speed and turn rate jumped as the projection crossed it)."""
    catch_up, out, _ = _catch_up_on_a_stepped_line((1.2, 0.8), 10.0, 3.0, 1.1, 8.0)
    assert catch_up.engaged
    assert out[0, 0] < 12.0 < out[-1, 0]  # the stages span the step (12 m along, at 10 s)
    np.testing.assert_allclose(np.diff(out[:, 0]), 1.1 * catch_up.step_length, atol=1e-6)


def test_catch_up_meets_the_timetable_as_the_lag_closes():
    """Engaged 0.1 m behind the timed point of a line whose timetable runs at 0.82 m/s and steps to
    1.17 m/s 2 s ahead, catching up at 0.97 m/s: no stage of the catch-up preview passes the timed
    preview's own stage, and from where the catch-up meets the timetable the stages of its 0.82 m/s
    section are the timed ones, so the hand-over (5 cm on) finds the reference at the timetable's
    speed; beyond the step they keep the catch-up's pace. Bounded by the preview's end alone, the
    stages ran at 0.97 m/s through the 0.82 m/s section, up to 0.2 m ahead of the timetable."""
    catch_up, out, preview = _catch_up_on_a_stepped_line((0.82, 1.17), 12.0, 0.1, 0.97, 10.0, engaged=True)
    assert catch_up.engaged
    assert np.all(out[:, 0] <= preview[:, 0] + 1e-9)
    met = np.flatnonzero(np.abs(out[:, 0] - preview[:, 0]) < 1e-6)
    assert met.size and met[0] <= 2  # 0.1 m at 0.15 m/s of closing speed: met within 0.7 s
    slow = preview[:, 5] < 1.0  # the 0.82 m/s section: on the timetable from the meeting on
    np.testing.assert_allclose(out[met[0]:, 0][slow[met[0]:]], preview[met[0]:, 0][slow[met[0]:]], atol=1e-6)
    # beyond the step the timetable pulls away at 1.17 m/s: the last stages keep the catch-up's pace
    np.testing.assert_allclose(np.diff(out[-4:, 0]), 0.97 * catch_up.step_length, atol=1e-6)


def _path_distance(scenario, positions: np.ndarray, horizon_s: float) -> np.ndarray:
    from scipy.spatial import cKDTree

    from auv_drake.scenario import make_path_shape

    curve = make_path_shape(scenario.reference).position(np.arange(0.0, horizon_s, 0.01)).T
    return cKDTree(curve).query(positions)[0]


@pytest.mark.slow
def test_released_off_a_helix_the_mpc_reaches_the_path_no_later_than_ilos_pid():
    """Released 5 m outside the helix and 45° off its heading, turned away from it: the nominal
    MPC reaches the path curve (≤ 0.1 m from its nearest point, and stays) no later than
    ``ilos-pid`` under the same surge and turn-rate bounds (measured: 29.6 s against 70.5 s; before
    the capability limits and the catch-up reference it had not reached it after 100 s)."""
    overrides = {"initial": {"position_m": [0.0, -5.0, 0.0], "yaw_deg": -45.0}}
    scenario = load_scenario("helix", overrides=overrides)
    reached = {}
    for controller in ("mpc", "ilos-pid"):
        log = simulate(scenario, controller, duration_s=60.0)
        distance = _path_distance(scenario, log.state[:, :3], 120.0)
        outside = np.flatnonzero(distance > 0.1)
        reached[controller] = np.inf if outside[-1] == len(distance) - 1 else log.time[outside[-1] + 1]
    assert reached["mpc"] < 45.0
    assert reached["mpc"] <= reached["ilos-pid"]


def _held_offset_run(vehicle, integral_gain: float, offset_m: float = 0.02, steps: int = 200):
    """The guidance on a northbound line with the vehicle held ``offset_m`` east of it, on time, its
    yaw and pitch rates following the commands (so the anti-windup lets the error integrate), no
    current (the estimator off). Returns the guidance and the commands ``v_d`` per step."""
    import dataclasses

    scenario = load_scenario("helix")
    period = scenario.simulation.control_period_s
    law = dataclasses.replace(scenario.guidance.underactuated, integral_gain=integral_gain)
    guidance = UnderactuatedGuidance(dataclasses.replace(scenario.guidance, underactuated=law), vehicle, period,
                                     initial_speed=np.array([1.0, 0, 0, 0, 0]))
    v_d = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    commands = []
    for k in range(steps):
        t = k * period
        state = np.zeros(STATE_SIZE)
        state[0], state[1], state[5] = t, offset_m, 1.0
        state[8], state[9] = v_d[3], v_d[4]
        preview = np.zeros((guidance.horizon + 1, 6))
        preview[:, 0], preview[:, 5] = t + 0.5 * np.arange(guidance.horizon + 1), 1.0
        v_d = guidance.step(state, preview)
        commands.append(v_d)
    return guidance, np.array(commands), period


def test_integral_state_integrates_a_constant_cross_track_offset(vehicle):
    """A constant 2 cm cross-track offset (a bias the proportional law leaves): the integral state
    σ_y grows by ``period × 0.02`` per step (200 steps: 0.2 m s), σ_x and σ_z stay 0, and the
    integral term turns the yaw-rate command further toward the path than the same law without
    it (κ = 0: σ stays 0)."""
    guidance, commands, period = _held_offset_run(vehicle, integral_gain=0.1)
    sigma = guidance.memory_layout.get(guidance.get_memory(), "sigma")
    np.testing.assert_allclose(np.abs(sigma), [0.0, 200 * period * 0.02, 0.0], atol=1e-12)
    plain, plain_commands, _ = _held_offset_run(vehicle, integral_gain=0.0)
    np.testing.assert_array_equal(plain.memory_layout.get(plain.get_memory(), "sigma"), np.zeros(3))
    assert commands[-1, 4] < plain_commands[-1, 4] - 1e-4
    assert guidance.qp_failures == 0


def test_a_catch_up_release_beyond_its_engagement_is_named():
    with pytest.raises(ConfigError, match=r"guidance\.underactuated\.catch_up_release_m"):
        load_scenario("paper", {"guidance": {"underactuated": {"catch_up_release_m": 2.0}}})
    assert load_scenario("paper", {"guidance": {"underactuated": {"catch_up_release_m": 1.5}}})


@pytest.mark.parametrize("reference", [False, True])
def test_a_depth_offset_held_at_the_pitch_bound_does_not_wind_up_the_integral(vehicle, reference):
    """A level line, the vehicle held 0.1 m below it, on time, its pitch rate following the command
    (so the pitch-rate test of the anti-windup passes). Pitched at the row's bound (4°), it closes
    the offset no faster whatever the integral asks, so ``σ_z`` stays 0 and the integral cannot
    overshoot the depth once the offset is closed (a descending helix released 0.8 m off in depth
    overshot by 0.2 m, never acquired). Negative control: pitched 1° clear of the bound, ``σ_z``
    grows by ``period × 0.1`` per step; in the compiled update and in the numpy reference."""
    scenario = load_scenario("helix")
    period = scenario.simulation.control_period_s
    bound = math.radians(scenario.guidance.underactuated.pitch_max_deg)
    sigma_z = {}
    for pitch in (bound, bound - math.radians(1.0)):
        guidance = UnderactuatedGuidance(scenario.guidance, vehicle, period, initial_speed=np.array([1.0, 0, 0, 0, 0]),
                                         reference=reference)
        v_d = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
        for k in range(100):
            t = k * period
            state = np.zeros(STATE_SIZE)
            state[0], state[2], state[3], state[5] = t, 0.1, pitch, 1.0  # 0.1 m below, pitched up
            state[8], state[9] = v_d[3], v_d[4]
            preview = np.zeros((guidance.horizon + 1, 6))
            preview[:, 0], preview[:, 5] = t + 0.5 * np.arange(guidance.horizon + 1), 1.0
            v_d = guidance.step(state, preview)
        sigma_z[pitch] = guidance.memory_layout.get(guidance.get_memory(), "sigma")[2]
    assert sigma_z[bound] == 0.0
    assert abs(sigma_z[bound - math.radians(1.0)]) == pytest.approx(100 * period * 0.1, rel=1e-9)
