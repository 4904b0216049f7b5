"""Tests of the path's steady-state needs (``auv_drake.synthesis.path_needs``)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from auv_drake.model.channels import channel_known_term, channel_model
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import load_scenario
from auv_drake.simulation import simulate
from auv_drake.synthesis.channel_setup import scenario_path_needs
from auv_drake.synthesis.path_needs import steady_climb, steady_turn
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
