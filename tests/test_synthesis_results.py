"""The result records of the offline synthesis (:mod:`auv_drake.synthesis.results`), built directly
(no LMI): the certified fractions the online controller and ``metrics.json`` report."""

from __future__ import annotations

import numpy as np
import pytest

from auv_drake.synthesis.results import ChannelTube, SpeedCell, Tightening, TubeSynthesis


def _tube(channel: str, fraction: float) -> ChannelTube:
    n = 1 if channel == "surge" else 2
    box = np.full(n, 0.1)
    tightening = Tightening(-box, box, -0.5 * box, 0.5 * box, 10.0, 8.0, 2.0, 1.5)
    return ChannelTube(channel=channel, form="test", lambda_=0.1, mu=0.01, K=np.zeros((1, n)), P=np.eye(n),
                       gamma=1.0, disturbance_bound=box, tightening=tightening, terminal=None, tube_table=None,
                       paper_tube_table=None, certified_fraction=fraction, speed_range=(0.9, 1.2))


def test_certified_fraction_is_the_smallest_channel_fraction() -> None:
    result = TubeSynthesis(surge=_tube("surge", 1.0), heading=_tube("heading", 0.42), depth=_tube("depth", 0.9),
                           key="test")
    assert result.certified_fraction == pytest.approx(0.42)
    assert result.certified_fractions() == {"surge": 1.0, "heading": pytest.approx(0.42), "depth": 0.9}
    full = TubeSynthesis(surge=_tube("surge", 1.0), heading=_tube("heading", 1.0), depth=_tube("depth", 1.0),
                         key="test")
    assert full.certified_fraction == 1.0


def test_with_speed_cells_the_fraction_is_that_of_surge_and_the_cells() -> None:
    """The whole-schedule heading tube (fraction 1) is not what the controller runs with cells:
    the smallest cell (depth 0.3 in the second cell) sets the fraction."""
    cells = (SpeedCell((0.9, 1.05), _tube("heading", 0.8), _tube("depth", 1.0)),
             SpeedCell((1.0, 1.2), _tube("heading", 1.0), _tube("depth", 0.3)))
    assert cells[0].certified_fraction == pytest.approx(0.8)
    assert cells[1].certified_fraction == pytest.approx(0.3)
    result = TubeSynthesis(surge=_tube("surge", 0.95), heading=_tube("heading", 1.0), depth=_tube("depth", 1.0),
                           key="test", speed_cells=cells)
    assert result.certified_fraction == pytest.approx(0.3)
    assert result.certified_fractions() == {"surge": 0.95, "heading": pytest.approx(0.8), "depth": pytest.approx(0.3)}
