"""Event trigger (paper section 4.2) and start-up mode."""

from __future__ import annotations

import numpy as np
import pytest

from auv_drake.control.tube.trigger import EventTrigger, TubeMode


def test_startup_until_speed_enters_certified_range_then_latched():
    trig = EventTrigger(0.05, (0.9, 1.15))
    modes = [trig.step(1.0, u) for u in (0.1, 0.5, 0.89)]
    assert modes == [TubeMode.STARTUP] * 3
    assert trig.step(1.0, 0.95) == TubeMode.FLEXIBLE and trig.engaged_now
    assert trig.step(1.0, 1.2) == TubeMode.FLEXIBLE and not trig.engaged_now  # latched
    assert trig.step(1.0, 0.5) == TubeMode.FLEXIBLE


def test_tube_engages_only_once_the_path_is_acquired():
    """In the certified speed range but off the path the mode stays start-up; the first step with
    the path acquired engages (and latches)."""
    trig = EventTrigger(0.05, (0.9, 1.15))
    assert [trig.step(1.0, 1.0, path_acquired=False) for _ in range(3)] == [TubeMode.STARTUP] * 3
    assert not trig.engaged_now
    assert trig.step(1.0, 1.0, path_acquired=True) == TubeMode.FLEXIBLE and trig.engaged_now
    assert trig.step(1.0, 1.0, path_acquired=False) == TubeMode.FLEXIBLE


def test_threshold_switches_between_flexible_and_rigid():
    trig = EventTrigger(0.05, (0.0, 2.0))
    assert trig.step(1.0, 1.0) == TubeMode.FLEXIBLE        # first step: no previous command
    assert trig.step(1.05, 1.0) == TubeMode.FLEXIBLE       # |Δu_s| = 0.05 ≤ 0.05
    assert trig.step(1.1001, 1.0) == TubeMode.RIGID        # 0.0501 > 0.05
    assert trig.last_step_change == pytest.approx(0.0501)
    assert trig.step(1.11, 1.0) == TubeMode.FLEXIBLE


@pytest.mark.parametrize("policy, expected", [("rigid", TubeMode.RIGID), ("flexible", TubeMode.FLEXIBLE),
                                              ("startup", TubeMode.STARTUP)])
def test_policies(policy, expected):
    trig = EventTrigger(0.05, (0.9, 1.15), policy)
    trig.step(1.0, 0.5)
    assert trig.step(1.3, 1.0) == expected


def test_memory_roundtrip_and_bad_policy():
    a = EventTrigger()
    a.step(0.3, 0.2)
    a.step(0.4, 1.0)
    b = EventTrigger()
    b.set_memory(a.get_memory())
    assert np.array_equal(a.get_memory(), b.get_memory())
    assert a.step(0.5, 1.0) == b.step(0.5, 1.0) == TubeMode.RIGID
    with pytest.raises(ValueError):
        EventTrigger(policy="sometimes")


def test_range_from_tubes_is_the_intersection():
    from types import SimpleNamespace

    tubes = {"surge": SimpleNamespace(speed_range=(0.0, 1.2)), "heading": SimpleNamespace(speed_range=(0.96, 1.16)),
             "depth": SimpleNamespace(speed_range=(0.9, 1.15))}
    assert EventTrigger.from_tubes(tubes).speed_range == (0.96, 1.15)
