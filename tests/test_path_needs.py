"""Tests of the path's steady-state needs (``auv_drake.synthesis.path_needs``)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from auv_drake.model.channels import channel_known_term, channel_model
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import load_scenario, make_path_shape
from auv_drake.simulation import simulate
from auv_drake.synthesis.channel_setup import scenario_path_needs
from auv_drake.synthesis.path_needs import path_turn_rate, steady_climb, steady_turn
from auv_drake.synthesis.synthesize import synthesize

VEHICLE = load_vehicle("remus100")
STEEP_DESCENT = {"reference": {"parameters": {"descent_rate_m_s": 0.05}}}


@pytest.mark.parametrize("speed, delta_cd", [(0.9, -0.2), (1.0, 0.0), (1.2, 0.3)])
@pytest.mark.parametrize("flight_path_deg", [-3.0, 0.0, 4.0])
def test_steady_climb_is_a_steady_state_of_the_depth_model(speed, delta_cd, flight_path_deg):
    gamma = math.radians(flight_path_deg)
    w, stern, pitch = steady_climb(VEHICLE, speed, gamma, delta_cd)
    model = channel_model(VEHICLE, "depth", speed)
    known = channel_known_term(VEHICLE, "depth", np.array([0, 0, 0, pitch, 0.0]), np.array([speed, 0, w, 0, 0.0]))
    np.testing.assert_allclose(model.f(np.array([w, 0.0]), stern, delta_cd) + known, 0.0, atol=1e-9)
    assert pitch - math.atan2(w, speed) == pytest.approx(gamma, abs=1e-9)


def test_steady_climb_needs_more_heave_for_a_steeper_path_and_a_less_draggy_vehicle():
    w = [abs(steady_climb(VEHICLE, 1.0, math.radians(g))[0]) for g in (1.0, 3.0, 5.0)]
    assert w[0] < w[1] < w[2]
    assert abs(steady_climb(VEHICLE, 1.0, math.radians(3.0), -0.2)[0]) > w[1]
    assert abs(steady_climb(VEHICLE, 0.9, math.radians(3.0))[0]) > w[1]


@pytest.mark.parametrize("yaw_rate", [0.02, 0.05, 0.08])
def test_steady_turn_is_a_steady_state_of_the_heading_model(yaw_rate):
    v, rudder = steady_turn(VEHICLE, 1.0, yaw_rate, -0.2)
    model = channel_model(VEHICLE, "heading", 1.0)
    np.testing.assert_allclose(model.f(np.array([v, yaw_rate]), rudder, -0.2), 0.0, atol=1e-10)


def _sampled(shape, times):
    return (np.broadcast_to(np.asarray(shape.velocity(times), float).reshape(3, -1), (3, times.size)),
            np.broadcast_to(np.asarray(shape.acceleration(times), float).reshape(3, -1), (3, times.size)))


def test_the_turn_through_the_water_is_the_path_flown_at_that_speed_in_the_current():
    """Fly the paper's sine at 1.15 m/s through the water in a 0.2 m/s current at 45°: integrate the
    pace that holds that speed, and differentiate the heading of the velocity through the water
    numerically; it matches :func:`path_turn_rate` at the same points, and its largest turn is
    faster than the path's own at the reference pace (still water: the speed ratio exactly)."""
    shape = make_path_shape(load_scenario("paper").reference)
    speed, current = 1.15, np.array([0.2 / math.sqrt(2.0), 0.2 / math.sqrt(2.0), 0.0])
    dt, sigma, sigmas = 0.01, 0.0, []
    for _ in range(6000):  # σ̇ = s(σ), |s ṗ(σ) − V_c| = speed (midpoint rule)
        sigmas.append(sigma)
        half = sigma + 0.5 * dt * _pace(shape, sigma, speed, current)
        sigma += dt * _pace(shape, half, speed, current)
    sigmas = np.asarray(sigmas)
    velocity = np.asarray(shape.velocity(sigmas), float).reshape(3, -1)
    water = np.gradient(np.asarray(shape.position(sigmas), float).reshape(3, -1), dt, axis=1) - current[:, None]
    heading_rate = np.gradient(np.unwrap(np.arctan2(water[1], water[0])), dt)
    yaw_rate = path_turn_rate(*_sampled(shape, sigmas), speed, current)
    inner = slice(5, -5)
    np.testing.assert_allclose(yaw_rate[inner], heading_rate[inner], atol=2e-4)
    own = np.abs(np.gradient(np.unwrap(np.arctan2(velocity[1], velocity[0])), sigmas)).max()
    assert np.abs(yaw_rate).max() > 1.1 * own
    still = path_turn_rate(*_sampled(shape, sigmas), speed)
    acceleration = np.asarray(shape.acceleration(sigmas), float).reshape(3, -1)
    own_rate = ((velocity[0] * acceleration[1] - velocity[1] * acceleration[0])
                / (velocity[0] ** 2 + velocity[1] ** 2))  # the heading rate of the path at its own pace
    np.testing.assert_allclose(still, speed / np.linalg.norm(velocity, axis=0) * own_rate, rtol=1e-9, atol=1e-12)


def _pace(shape, sigma, speed, current):
    pdot = np.asarray(shape.velocity(np.array([sigma])), float).reshape(3)
    a2, b = pdot @ pdot, pdot @ current
    return (b + math.sqrt(b * b - a2 * (current @ current - speed * speed))) / a2


def test_the_path_needs_the_turn_of_the_fastest_speed_in_the_current():
    """The heading need of the paper's sine is the turn of the path flown at the top of its speed
    range (1.2 × the path's own 0.05 rad/s at 1 m/s in still water), and more in a following
    current, where the same speed through the water flies the path faster over the ground."""
    scenario = load_scenario("paper")
    still = scenario_path_needs(VEHICLE, scenario, (0.9, 1.2))
    following = scenario_path_needs(VEHICLE, load_scenario(
        "paper", overrides={"disturbance": {"current_velocity_m_s": [0.2, 0.0, 0.0]}}), (0.9, 1.2))
    assert still.heading_state[1] == pytest.approx(1.2 * 0.05, rel=1e-3)
    assert following.heading_state[1] > 1.1 * still.heading_state[1]
    assert following.heading_state[0] > still.heading_state[0]


@pytest.mark.slow
def test_the_certified_nominal_box_contains_the_path_trim():
    """A helix descending at 5 cm/s needs more heave than the configured floor: the certified depth
    nominal box is widened to the trim times the margin; with a margin of almost nothing it is not
    (negative control)."""
    scenario = load_scenario("helix", overrides=STEEP_DESCENT)
    need = scenario_path_needs(VEHICLE, scenario)
    assert need.depth_state[0] > scenario.synthesis.depth_need_state[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        covered = synthesize(scenario, use_cache=False)
        floor_only = synthesize(load_scenario("helix", overrides={**STEEP_DESCENT,
                                                                   "synthesis": {"path_need_margin": 1e-6}}),
                                use_cache=False)
    margin = scenario.synthesis.path_need_margin
    assert covered.depth.nominal_box_upper[0] >= margin * need.depth_state[0] - 1e-9
    assert floor_only.depth.nominal_box_upper[0] < need.depth_state[0]


@pytest.mark.slow
def test_a_steep_descent_is_tracked_when_the_nominal_box_holds_its_trim():
    """Closed loop, a vehicle with 20 % less drag than modelled (it needs more heave than the model
    for the same trim): with the trim inside the nominal box the tube controller follows the
    descent; with only the floor (negative control) the nominal sits on the heave face and the depth
    error grows."""
    errors = {}
    for margin in (None, 1e-6):
        overrides = dict(STEEP_DESCENT, simulation={"duration_s": 60.0}, vehicle={"delta_cd": -0.2})
        if margin is not None:
            overrides["synthesis"] = {"path_need_margin": margin}
        scenario = load_scenario("helix", overrides=overrides)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            log = simulate(scenario, "rtmpc", synthesis=synthesize(scenario, use_cache=False))
        late = log.time >= 40.0
        errors[margin] = float(np.abs(log.state[late, 2] - log.reference_pose[late, 2]).max())
    assert errors[None] < 0.02
    assert errors[1e-6] > 0.1
