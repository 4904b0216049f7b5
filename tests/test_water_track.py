"""The DVL water-track sensor system: the body-frame velocity through the water, with its noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from auv_drake.systems.water_track import WaterTrackSensor

PERIOD = 0.05
STATE = np.array([3.0, -2.0, 5.0, 0.2, 2.3, 1.05, 0.04, -0.03, 0.01, -0.02])  # pitched 0.2 rad, yaw 2.3 rad
CURRENT = np.array([0.08, -0.06, 0.02])


def _expected() -> np.ndarray:
    """``(u, v, w) − R(η)ᵀ V_c`` with ``R = R_z(ψ) R_y(θ)`` written out here."""
    theta, psi = STATE[3], STATE[4]
    r_z = np.array([[math.cos(psi), -math.sin(psi), 0.0], [math.sin(psi), math.cos(psi), 0.0], [0.0, 0.0, 1.0]])
    r_y = np.array([[math.cos(theta), 0.0, math.sin(theta)], [0.0, 1.0, 0.0], [-math.sin(theta), 0.0, math.cos(theta)]])
    return STATE[5:8] - (r_z @ r_y).T @ CURRENT


def _samples(sensor: WaterTrackSensor, count: int) -> np.ndarray:
    """The output at ``t_k`` (what a periodic update at ``t_k`` reads), ``k = 0 … count − 1``."""
    simulator = Simulator(sensor)
    context = simulator.get_mutable_context()
    sensor.GetInputPort("state").FixValue(context, STATE)
    sensor.GetInputPort("current_velocity").FixValue(context, CURRENT)
    simulator.Initialize()
    port = sensor.GetOutputPort("water_relative_velocity")
    rows = []
    for k in range(count):
        simulator.AdvanceTo(k * PERIOD)
        rows.append(port.Eval(context).copy())
    return np.array(rows)


def test_noiseless_output_is_the_body_frame_velocity_through_the_water() -> None:
    sensor = WaterTrackSensor(PERIOD, noise_std=0.0)
    assert sensor.GetOutputPort("water_relative_velocity").size() == 3
    assert sensor.GetInputPort("state").size() == 10 and sensor.GetInputPort("current_velocity").size() == 3
    expected = _expected()
    # the rotation matters here: the earth-frame difference would be off by centimetres per second
    assert np.linalg.norm(expected - (STATE[5:8] - CURRENT)) > 0.05
    rows = _samples(sensor, 5)
    np.testing.assert_allclose(rows, np.tile(expected, (5, 1)), rtol=0.0, atol=1e-15)


def test_noise_is_white_with_the_configured_std_and_reproducible() -> None:
    sigma = 0.002
    rows = _samples(WaterTrackSensor(PERIOD, noise_std=sigma, seed=3), 600)
    noise = rows - _expected()
    assert np.all(np.abs(noise.std(axis=0) / sigma - 1.0) < 0.1), noise.std(axis=0)
    assert np.all(np.abs(noise.mean(axis=0)) < 4.0 * sigma / math.sqrt(len(noise))), noise.mean(axis=0)
    lag1 = [np.corrcoef(noise[:-1, i], noise[1:, i])[0, 1] for i in range(3)]
    assert np.all(np.abs(lag1) < 0.15), lag1  # a new sample every period, not a held one
    cross = np.corrcoef(noise.T)[np.triu_indices(3, 1)]
    assert np.all(np.abs(cross) < 0.15), cross  # independent axes
    # the sequence depends on the seed only, not on how many sensors were built before
    again = _samples(WaterTrackSensor(PERIOD, noise_std=sigma, seed=3), 600)
    np.testing.assert_array_equal(again, rows)
    other = _samples(WaterTrackSensor(PERIOD, noise_std=sigma, seed=4), 600)
    assert not np.allclose(other, rows)


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="period"):
        WaterTrackSensor(0.0)
    with pytest.raises(ValueError, match="noise_std"):
        WaterTrackSensor(PERIOD, noise_std=-1e-3)
