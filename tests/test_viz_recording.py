"""The Meshcat recording: self-contained, animated at ≥ 1 frame per control period, named objects."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog, simulate
from auv_drake.viz.recording import FIN_NAMES, MODE_LAMPS, display_pose, record_runs, recording_commands
from auv_drake.viz.samples import fake_closed_loop

DURATION_S = 6.0


@pytest.fixture(scope="module")
def open_loop_log(paper_scenario: Scenario) -> SimulationLog:
    return simulate(paper_scenario, "open-loop", DURATION_S)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory, paper_scenario: Scenario,
              open_loop_log: SimulationLog) -> Path:
    logs = [open_loop_log, fake_closed_loop(open_loop_log, "rtmpc"), fake_closed_loop(open_loop_log, "atmpc", 0.6)]
    return record_runs(logs, paper_scenario, tmp_path_factory.mktemp("rec") / "sub" / "recording.html")


def _animations(path: Path) -> dict[str, dict[str, dict]]:
    (command,) = [c for c in recording_commands(path) if c["type"] == "set_animation"]
    return {a["path"]: {t["name"]: t for t in a["clip"]["tracks"]} | {"fps": a["clip"]["fps"]}
            for a in command["animations"]}


def test_html_is_self_contained(recording: Path) -> None:
    text = recording.read_text()
    assert text.lstrip().lower().startswith("<!doctype html>")
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.IGNORECASE), "external script reference"
    assert not re.search(r"<link[^>]*\bhref\s*=\s*['\"]https?:", text, re.IGNORECASE)
    assert "fetch(\"http" not in text and "import(\"http" not in text
    assert len(recording_commands(recording)) > 50


def test_animation_has_a_frame_per_control_period(recording: Path, paper_scenario: Scenario,
                                                  open_loop_log: SimulationLog) -> None:
    animations = _animations(recording)
    period = paper_scenario.simulation.control_period_s
    samples = len(open_loop_log.time)
    for controller in ("open-loop", "rtmpc", "atmpc"):
        tracks = animations[f"/auv/{controller}/vehicle"]
        assert tracks["fps"] >= 1.0 / period - 1e-9
        for name in (".position", ".quaternion"):
            keys = tracks[name]["keys"]
            assert len(keys) >= samples  # one keyframe per logged control period
            frames = np.array([k["time"] for k in keys])
            assert frames[-1] / tracks["fps"] == pytest.approx(open_loop_log.time[-1], abs=period)
            assert np.all(np.diff(frames) <= 1)  # no gap longer than one frame
    # the fake tube controllers move their fins: keyframes on the fin hinge frames, and linear
    # interpolation between them reproduces the logged deflection within 0.1 deg
    fake = fake_closed_loop(open_loop_log, "rtmpc")
    for pair, column, axis in (("rudder", 1, 2), ("stern", 2, 1)):
        keys = animations[f"/auv/rtmpc/vehicle/{pair}"][".quaternion"]["keys"]
        assert len(keys) > 3
        frames = np.array([k["time"] for k in keys]) / tracks["fps"]
        quaternion = np.array([k["value"] for k in keys])  # three.js order (x, y, z, w)
        # display rotation F R(δ) F = R(−δ) about the display z (rudder) or y (stern) axis
        angle = -2 * np.arctan2(quaternion[:, axis], quaternion[:, 3])
        logged = fake.actuation[:, column]
        assert np.max(np.abs(np.interp(open_loop_log.time, frames, angle) - logged)) < np.deg2rad(0.11)
    # the trail grows: later pieces are switched on during playback
    trail = [p for p in animations if p.startswith("/auv/atmpc/trail/")]
    assert len(trail) >= 10
    assert all(".visible" in animations[p] for p in trail)


def test_recording_names_the_expected_objects(recording: Path) -> None:
    objects = {c["path"] for c in recording_commands(recording) if c["type"] == "set_object"}
    assert "/reference/path" in objects
    for controller in ("open-loop", "rtmpc", "atmpc"):
        for part in ("hull", "nose", "tail", *FIN_NAMES):
            assert f"/auv/{controller}/vehicle/{part}" in objects
        assert f"/auv/{controller}/trail/0000" in objects
    assert "/auv/rtmpc/nominal/0000" in objects  # fake closed loop logs nominal_velocity
    assert not any(p.startswith("/auv/open-loop/nominal") for p in objects)  # open loop: no nominal


def test_vehicle_hull_has_data_file_dimensions(recording: Path, paper_scenario: Scenario) -> None:
    from auv_drake.model.vehicle import load_vehicle

    vehicle = load_vehicle(paper_scenario.vehicle.data)
    (hull,) = [c for c in recording_commands(recording)
               if c["type"] == "set_object" and c["path"] == "/auv/atmpc/vehicle/hull"]
    geometry = hull["object"]["geometries"][0]
    assert geometry["radiusTop"] == pytest.approx(vehicle.diameter / 2)
    nose_tail = vehicle.length * (1 - 0.144 - 0.407)
    assert geometry["height"] == pytest.approx(nose_tail, rel=1e-6)


def test_display_frame_is_z_up() -> None:
    # NED: 2 m deep, heading east; display: z = −2, nose pointing to −y (west is +y)
    X = display_pose(np.array([1.0, 2.0, 2.0, 0.0, np.pi / 2]))
    assert np.allclose(X.translation(), [1.0, -2.0, -2.0])
    assert np.allclose(X.rotation().matrix()[:, 0], [0.0, -1.0, 0.0], atol=1e-12)
    # θ > 0 is nose up (NED body x = (cθ, 0, −sθ)): the nose points to display z > 0
    up = display_pose(np.array([0.0, 0.0, 0.0, 0.3, 0.0]))
    assert up.rotation().matrix()[2, 0] > 0


def test_size_budget(tmp_path: Path, paper_scenario: Scenario) -> None:
    """A 100 s run of three controllers records into at most ~4 MB."""
    log = simulate(paper_scenario, "open-loop", 100.0)
    logs = [log, fake_closed_loop(log, "mpc"), fake_closed_loop(log, "atmpc")]
    size = record_runs(logs, paper_scenario, tmp_path / "three.html").stat().st_size
    assert size < 4.5e6


def test_bad_input(tmp_path: Path, paper_scenario: Scenario, open_loop_log: SimulationLog) -> None:
    with pytest.raises(ValueError, match="no logs"):
        record_runs([], paper_scenario, tmp_path / "x.html")
    with pytest.raises(ValueError, match="distinct"):
        record_runs([open_loop_log, open_loop_log], paper_scenario, tmp_path / "x.html")
    with pytest.raises(ValueError, match="camera"):
        record_runs([open_loop_log], paper_scenario, tmp_path / "x.html", camera="nowhere")


def test_camera_on_load(tmp_path: Path, paper_scenario: Scenario, open_loop_log: SimulationLog) -> None:
    for camera in ("overview", "start", (np.array([-6.0, 9.0, 9.0]), np.array([4.0, -7.0, 2.0]))):
        path = record_runs([open_loop_log], paper_scenario, tmp_path / "c.html", camera=camera)
        targets = [c for c in recording_commands(path) if c["type"] == "set_target"]
        assert len(targets) == 1
    # three.js is y-up: Meshcat's target (x, y, z) is sent as (x, z, −y)
    assert targets[0]["value"] == pytest.approx([4.0, 2.0, 7.0])


def test_mode_lamps_follow_the_trigger(recording: Path, open_loop_log: SimulationLog) -> None:
    animations = _animations(recording)
    mode = fake_closed_loop(open_loop_log, "atmpc").signals["mode"][:, 0]
    times = open_loop_log.time
    for value, (name, _) in MODE_LAMPS.items():
        keys = animations[f"/auv/atmpc/vehicle/mode/{name}"][".visible"]["keys"]
        frames = np.array([k["time"] for k in keys]) / 20.0
        shown = np.array([k["value"] for k in keys])
        # replay the discrete track at every sample: the lamp is on exactly in its mode
        index = np.searchsorted(frames, times + 1e-9, side="right") - 1
        assert np.array_equal(shown[index], mode == value)
    objects = {c["path"] for c in recording_commands(recording) if c["type"] == "set_object"}
    assert not any(p.startswith("/auv/open-loop/vehicle/mode") for p in objects)
