"""Figures: every file written and non-empty, optional signals used when present, tube sets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog, simulate
from auv_drake.viz.common import nominal_pose, signal
from auv_drake.viz.figure_layout import DPI
from auv_drake.viz.figures import FIGURE_NAMES, make_figures
from auv_drake.viz.samples import fake_closed_loop, hand_made_channel, hand_made_synthesis
from auv_drake.viz.tube_figures import ellipse_axes, input_tube_halfwidth, plot_tube_sets


@pytest.fixture(scope="module")
def open_loop_log(paper_scenario: Scenario) -> SimulationLog:
    return simulate(paper_scenario, "open-loop", 12.0)


def _check_png(path: Path) -> None:
    assert path.exists() and path.stat().st_size > 20_000
    image = imread(path)
    assert image.shape[0] >= 2.5 * DPI and image.shape[1] >= 5 * DPI  # ≥ 200 dpi on a ≥ 5 in figure
    assert len(np.unique(image.reshape(-1, image.shape[-1])[::97], axis=0)) > 10  # not blank


def test_open_loop_figures(tmp_path: Path, paper_scenario: Scenario, open_loop_log: SimulationLog) -> None:
    paths = make_figures([open_loop_log], paper_scenario, tmp_path / "figs")
    assert [p.name for p in paths] == list(FIGURE_NAMES)
    for path in paths:
        _check_png(path)


@pytest.mark.slow
def test_closed_loop_figures_with_synthesis(tmp_path: Path, paper_scenario: Scenario,
                                            open_loop_log: SimulationLog) -> None:
    logs = [fake_closed_loop(open_loop_log, name, 0.2 * i) for i, name in enumerate(("mpc", "rtmpc", "atmpc"))]
    paths = make_figures(logs, paper_scenario, tmp_path, synthesis=hand_made_synthesis())
    assert [p.name for p in paths] == [*FIGURE_NAMES, "tube_sets.png"]
    for path in paths:
        _check_png(path)


def test_bad_or_missing_signals_are_skipped(open_loop_log: SimulationLog) -> None:
    fake = fake_closed_loop(open_loop_log, "atmpc")
    fake.signals["speed_command"] = fake.signals["speed_command"][:-3]  # wrong length: ignored
    assert signal(fake, "speed_command") is None
    assert signal(fake, "mode").shape == (len(fake.time), 1)
    assert signal(open_loop_log, "nominal_velocity") is None
    assert nominal_pose(open_loop_log) is None


def test_nominal_pose_is_one_step_prediction(open_loop_log: SimulationLog) -> None:
    fake = fake_closed_loop(open_loop_log, "atmpc")
    nominal = nominal_pose(fake)
    assert nominal.shape == fake.pose.shape
    # nominal velocity = measured velocity here, so the prediction is the Euler step of the path
    assert np.max(np.abs(nominal[1:, :3] - fake.pose[1:, :3])) < 1e-3
    fake.signals["nominal_pose"] = fake.pose + 1.0
    assert np.allclose(nominal_pose(fake), fake.pose + 1.0)


def test_ellipse_axes() -> None:
    width, height, angle = ellipse_axes(np.diag([4.0, 1.0]), 4.0)
    assert sorted([width, height]) == pytest.approx([2.0, 4.0])
    with pytest.raises(ValueError):
        ellipse_axes(np.diag([1.0, -1.0]), 1.0)


def test_input_tube_halfwidth() -> None:
    tube = hand_made_channel("heading")
    K, P = tube.K, tube.P
    assert input_tube_halfwidth(tube) == pytest.approx(np.sqrt(tube.gamma * (K @ np.linalg.inv(P) @ K.T).item()))
    assert input_tube_halfwidth(hand_made_channel("surge")) == pytest.approx(30.0 / 20.0)


def test_tube_sets_from_channel_list(tmp_path: Path) -> None:
    path = plot_tube_sets([hand_made_channel("heading"), hand_made_channel("depth")], tmp_path / "t.png")
    _check_png(path)
