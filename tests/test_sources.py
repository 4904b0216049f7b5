"""Tests of ``auv_drake.systems.sources`` (disturbance and reference ports)."""

from __future__ import annotations

import numpy as np
import pytest

from auv_drake.config import ConfigError
from auv_drake.scenario import make_path_shape
from auv_drake.scenario_sections import DisturbanceConfig, ReferenceConfig
from auv_drake.systems.sources import CurrentDisturbance, ReferencePath

TIMES = np.array([0.0, 0.37, 3.3, 17.0, 42.5, 88.8, 100.0])


def _eval(system, port: str, t: float) -> np.ndarray:
    context = system.CreateDefaultContext()
    context.SetTime(t)
    return system.GetOutputPort(port).Eval(context)


def test_paper_disturbance_port_equals_paper_formula() -> None:
    system = CurrentDisturbance(DisturbanceConfig())
    for t in TIMES:
        expected = np.array([1.25, 0.785, 0.485, 0.0325, 0.325]) * np.sin(t)
        np.testing.assert_allclose(_eval(system, "generalized_force", t), expected, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(_eval(system, "current_velocity", 3.0), np.zeros(3))


def test_configured_disturbance_port_equals_its_formula() -> None:
    config = DisturbanceConfig(
        amplitude=(1.0, 2.0, 0.0, 0.1, -0.3),
        angular_frequency_rad_s=(0.5, 1.0, 2.0, 0.0, 3.0),
        phase_rad=(0.1, 0.2, 0.3, 0.4, 0.5),
        bias=(0.5, -0.5, 0.25, 0.0, 0.01),
        scale=0.8,
        current_velocity_m_s=(0.2, -0.1, 0.0),
    )
    system = CurrentDisturbance(config)
    a, w, phi, b = (
        np.array(getattr(config, f)) for f in ("amplitude", "angular_frequency_rad_s", "phase_rad", "bias")
    )
    for t in TIMES:
        np.testing.assert_allclose(
            _eval(system, "generalized_force", t), 0.8 * a * np.sin(w * t + phi) + b, atol=1e-15
        )
    np.testing.assert_array_equal(_eval(system, "current_velocity", 1.0), [0.2, -0.1, 0.0])


def test_paper_reference_equals_eq41_with_corrected_pitch() -> None:
    """Eq. (41) with 0.25 cos² in θ_r (docs/design.md §3), and u_sr the path speed (default) or 1 (paper)."""
    system = ReferencePath(make_path_shape(ReferenceConfig()))
    paper = ReferencePath(make_path_shape(ReferenceConfig(surge_speed="constant")))
    for t in TIMES:
        c = np.cos(0.1 * t)
        expected = [
            t,
            5 * np.sin(0.1 * t),
            0.01 * t,
            -np.arctan(0.01 / np.sqrt(1 + 0.25 * c * c)),
            np.arctan(0.5 * c),
        ]
        np.testing.assert_allclose(_eval(system, "pose", t), expected, atol=1e-12)
        speed = np.sqrt(1 + 0.25 * c * c + 1e-4)
        assert _eval(system, "velocity", t)[0] == pytest.approx(speed, abs=1e-12)
        assert _eval(paper, "velocity", t)[0] == 1.0


@pytest.mark.parametrize(
    "config",
    [
        ReferenceConfig(),
        ReferenceConfig(shape="straight_line", parameters={"direction": [1.0, 2.0, 0.3], "speed_m_s": 1.1}),
        ReferenceConfig(shape="helix"),
    ],
    ids=["paper_sine", "straight_line", "helix"],
)
def test_reference_attitude_and_rates_follow_the_tangent(config: ReferenceConfig) -> None:
    """ψ_r is the heading of the tangent, θ_r its (nose-down positive descent) pitch, and the
    rates in v_r are the time derivatives (q_r = θ̇_r, r_r = ψ̇_r cos θ_r), checked by finite differences
    of the reference port itself."""
    system = ReferencePath(make_path_shape(config))
    h = 1e-5
    for t in TIMES[1:]:
        before, after = _eval(system, "pose", t - h), _eval(system, "pose", t + h)
        tangent = (after[:3] - before[:3]) / (2 * h)
        pose = _eval(system, "pose", t)
        velocity = _eval(system, "velocity", t)
        assert pose[4] == pytest.approx(np.arctan2(tangent[1], tangent[0]), abs=1e-8)
        assert pose[3] == pytest.approx(-np.arctan2(tangent[2], np.hypot(tangent[0], tangent[1])), abs=1e-8)
        assert velocity[0] == pytest.approx(np.linalg.norm(tangent), abs=1e-7)
        assert velocity[3] == pytest.approx((after[3] - before[3]) / (2 * h), abs=1e-6)
        assert velocity[4] == pytest.approx((after[4] - before[4]) / (2 * h) * np.cos(pose[3]), abs=1e-6)


def test_reference_shape_parameters_are_checked() -> None:
    with pytest.raises(ConfigError, match=r"reference\.parameters\.radius_m"):
        make_path_shape(ReferenceConfig(shape="helix", parameters={"radius_m": -1.0}))
    with pytest.raises(ConfigError, match=r"reference\.parameters\.bogus"):
        make_path_shape(ReferenceConfig(parameters={"bogus": 1.0}))
    with pytest.raises(ConfigError, match=r"reference\.parameters\.direction"):
        make_path_shape(ReferenceConfig(shape="straight_line", parameters={"direction": [0, 0, 1]}))
