"""The plant beyond the certified disturbance (``plant.disturbance_scale``, ``docs/beyond_the_bound.md``).

Fast: the field scales what the plant's disturbance source emits and nothing the design reads (the
synthesis cache key and result are those of the scenario without it); a bad value names the field.
Slow: ``mpc`` and ``atmpc`` on ``paper`` at 3× the certified disturbance for 30 s — no exception,
finite states, the path not lost, the fallback counter present, the design the one of 1×.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from auv_drake.config import ConfigError
from auv_drake.metrics import compute_metrics
from auv_drake.scenario import load_scenario
from auv_drake.scenario_sections import DisturbanceConfig
from auv_drake.simulation import build_diagram, simulate
from auv_drake.synthesis.cache import cache_key
from auv_drake.synthesis.synthesize import synthesize
from auv_drake.systems.sources import CurrentDisturbance

BIAS = {"bias": [0.2, -0.1, 0.05, 0.01, -0.02]}


def _synthesize(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return synthesize(scenario)


def test_plant_disturbance_scale_multiplies_the_plants_tau_d_bias_included() -> None:
    base = load_scenario("paper", {"disturbance": BIAS})
    tripled = load_scenario("paper", {"disturbance": BIAS, "plant": {"disturbance_scale": 3.0}})
    assert base.plant.disturbance_scale == 1.0 and tripled.plant.disturbance_scale == 3.0
    times = np.linspace(0.0, 7.0, 15)
    one = build_diagram(base, "open-loop").disturbance
    three = build_diagram(tripled, "open-loop").disturbance
    np.testing.assert_allclose([three.force(t) for t in times], [3.0 * one.force(t) for t in times], atol=1e-12)
    # the logged signal the plant receives, and the plant block of metrics.json
    short = {"simulation": {"duration_s": 1.0}}
    log_one = simulate(load_scenario("paper", {**short, "disturbance": BIAS}), "open-loop")
    scenario = load_scenario("paper", {**short, "disturbance": BIAS, "plant": {"disturbance_scale": 3.0}})
    log_three = simulate(scenario, "open-loop")
    np.testing.assert_allclose(log_three.disturbance, 3.0 * log_one.disturbance, atol=1e-12)
    assert compute_metrics(log_three, scenario)["plant"]["disturbance_scale"] == 3.0
    assert log_three.disturbance_scale == 1.0  # the design's disturbance.scale, unchanged
    assert np.all(CurrentDisturbance(DisturbanceConfig(), 0.0).force(1.3) == 0.0)


def test_metrics_flag_a_plant_disturbance_beyond_the_designs() -> None:
    short = {"simulation": {"duration_s": 0.5}}
    for scale, holds in ((1.0, True), (0.5, True), (3.0, False)):
        scenario = load_scenario("paper", {**short, "plant": {"disturbance_scale": scale}})
        synthesis = _synthesize(load_scenario("paper"))
        metrics = compute_metrics(simulate(scenario, "mpc", synthesis=synthesis), scenario, synthesis)
        pre = metrics["certificate"]["preconditions"]
        assert pre["plant_disturbance"] is holds and pre["model"] is True
        assert ("does not hold" in pre["plant_disturbance_note"]) is not holds


def test_the_synthesis_does_not_see_plant_disturbance_scale() -> None:
    base = load_scenario("paper")
    beyond = load_scenario("paper", {"plant": {"disturbance_scale": 3.0}})
    assert cache_key(beyond) == cache_key(base)
    one, three = _synthesize(base), _synthesize(beyond)
    assert three.key == one.key and three.certified_fractions() == one.certified_fractions()
    for channel in ("surge", "heading", "depth"):
        a, b = one.channel(channel), three.channel(channel)
        assert a.gamma == b.gamma
        np.testing.assert_array_equal(a.P, b.P)
        np.testing.assert_array_equal(a.disturbance_bound, b.disturbance_bound)


def test_scale_to_certified_keeps_the_plant_scale_on_top() -> None:
    from auv_drake.synthesis.certified_scenario import certify_disturbance

    plain, _ = certify_disturbance(load_scenario("paper-certified"))
    scaled, _ = certify_disturbance(load_scenario("paper-certified", {"plant": {"disturbance_scale": 2.0}}))
    assert scaled.disturbance.scale == plain.disturbance.scale and scaled.plant.disturbance_scale == 2.0
    built = build_diagram(load_scenario("paper-certified", {"plant": {"disturbance_scale": 2.0}}), "open-loop")
    reference = CurrentDisturbance(plain.disturbance)
    np.testing.assert_allclose(built.disturbance.force(0.7), 2.0 * reference.force(0.7), atol=1e-12)


@pytest.mark.parametrize("value", [-1.0, math.nan, math.inf, "large", [1.0, 2.0]])
def test_an_invalid_plant_disturbance_scale_names_the_field(value) -> None:
    with pytest.raises(ConfigError, match=r"plant\.disturbance_scale"):
        load_scenario("paper", {"plant": {"disturbance_scale": value}})
    with pytest.raises(ValueError, match=r"plant\.disturbance_scale"):
        CurrentDisturbance(DisturbanceConfig(), -0.5)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["mpc", "atmpc"])
def test_three_times_the_certified_disturbance_is_graceful(controller: str) -> None:
    duration = 30.0
    at_one = load_scenario("paper")  # as shipped: its cached design (the duration is simulate's, not the key's)
    scenario = load_scenario("paper", {"plant": {"disturbance_scale": 3.0}})
    design = _synthesize(at_one)
    assert design.certified_fractions() == {"surge": 1.0, "heading": 1.0, "depth": 1.0}  # 3 = 3× the certified
    log = simulate(scenario, controller, duration, synthesis=_synthesize(scenario))  # raises nothing
    metrics = compute_metrics(log, scenario)
    # the design was not re-synthesised for the larger disturbance
    used = log.synthesis
    assert used.key == design.key and used.certified_fractions() == design.certified_fractions()
    for channel in ("surge", "heading", "depth"):
        assert used.channel(channel).gamma == design.channel(channel).gamma
        np.testing.assert_array_equal(used.channel(channel).P, design.channel(channel).P)
    # the plant did run at 3×
    np.testing.assert_allclose(np.abs(log.disturbance).max(axis=0), 3.0 * np.abs(at_one.disturbance.amplitude),
                               rtol=1e-3)
    # graceful: the whole run, finite, the path acquired and not lost, the fallbacks counted
    assert log.time[-1] == pytest.approx(duration) and np.all(np.isfinite(log.state))
    assert not metrics["diverged"]
    path = metrics["path_following"]
    assert path["acquisition_time_s"] is not None and not path["lost_path"]
    assert path["cross_track_max_after_acquisition_m"] < scenario.simulation.lost_path_cross_track_m
    assert isinstance(metrics["fallbacks"], int) and metrics["fallbacks"] >= 0
    assert isinstance(metrics["qp_failures"], int) and metrics["qp_failures"] >= 0
    assert metrics["plant"]["disturbance_scale"] == 3.0
