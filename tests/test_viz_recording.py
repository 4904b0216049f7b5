"""The Meshcat recording: self-contained, animated at ≥ 1 frame per control period, named objects,
fat lines, lanes, a legend, a camera that frames the vehicles and an optional follow view."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog, simulate
from auv_drake.viz.browser import colour_coverage, hue_deg
from auv_drake.viz.common import CONTROLLER_COLORS, controller_color
from auv_drake.viz.recording import record_runs
from auv_drake.viz.recording_camera import lane_offsets
from auv_drake.viz.recording_page import LEGEND_ID, recording_commands
from auv_drake.viz.recording_scene import FIN_NAMES, MODE_LAMPS, display_pose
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


def _hull(path: Path, controller: str) -> dict:
    (hull,) = [c for c in recording_commands(path)
               if c["type"] == "set_object" and c["path"] == f"/auv/{controller}/vehicle/hull"]
    return hull["object"]["geometries"][0]


def test_vehicle_hull_has_data_file_dimensions(recording: Path, tmp_path: Path, paper_scenario: Scenario,
                                               open_loop_log: SimulationLog) -> None:
    from auv_drake.model.vehicle import load_vehicle

    vehicle = load_vehicle(paper_scenario.vehicle.data)
    nose_tail = vehicle.length * (1 - 0.144 - 0.407)
    true_size = record_runs([open_loop_log], paper_scenario, tmp_path / "one.html", vehicle_scale=1.0)
    geometry = _hull(true_size, "open-loop")
    assert geometry["radiusTop"] == pytest.approx(vehicle.diameter / 2)
    assert geometry["height"] == pytest.approx(nose_tail, rel=1e-6)
    # by default the body is drawn twice its size, for visibility
    geometry = _hull(recording, "atmpc")
    assert geometry["radiusTop"] == pytest.approx(vehicle.diameter)
    assert geometry["height"] == pytest.approx(2 * nose_tail, rel=1e-6)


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
    with pytest.raises(ValueError, match="vehicle_scale"):
        record_runs([open_loop_log], paper_scenario, tmp_path / "x.html", vehicle_scale=0.0)
    with pytest.raises(ValueError, match="lane_spacing"):
        record_runs([open_loop_log], paper_scenario, tmp_path / "x.html", lane_spacing=-1.0)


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


def _camera_pose(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target in the display (z-up) frame, from the three.js (y-up) commands."""
    commands = recording_commands(path)
    (position,) = [c["value"] for c in commands if c["type"] == "set_property"
                   and c["path"] == "/Cameras/default/rotated/<object>" and c["property"] == "position"]
    (target,) = [c["value"] for c in commands if c["type"] == "set_target"]
    def to_display(v: list[float]) -> np.ndarray:
        return np.array([v[0], -v[2], v[1]])
    return to_display(position), to_display(target)


def test_start_camera_frames_the_vehicles(recording: Path, open_loop_log: SimulationLog) -> None:
    """Default camera: every vehicle (in its lane) at its start is near the view axis, a few metres off."""
    camera, target = _camera_pose(recording)
    axis = (target - camera) / np.linalg.norm(target - camera)
    start = display_pose(open_loop_log.pose[0]).translation()
    for offset in lane_offsets(3, 2.5 * 2 * 0.191):
        for y_shift in (0.0, 0.3, 0.6):  # the fake logs are shifted 0.3 and 0.6 m east
            point = start + np.array([0.0, -y_shift, offset])
            direction = point - camera
            angle = np.degrees(np.arccos(direction @ axis / np.linalg.norm(direction)))
            assert angle < 20.0  # well inside the 75 degree field of view
            assert 3.0 < np.linalg.norm(direction) < 15.0


def test_lines_are_fat_and_the_reference_dashed(recording: Path) -> None:
    objects = {c["path"]: c["object"] for c in recording_commands(recording) if c["type"] == "set_object"}
    for path, width, dashed in (("/reference/path", 3.0, True), ("/auv/rtmpc/reference", 3.0, True),
                                ("/auv/rtmpc/trail/0000", 5.0, False), ("/auv/rtmpc/nominal/0000", 2.0, False)):
        obj = objects[path]
        assert obj["object"]["type"] == "Line2", path
        assert obj["geometries"][0]["type"] == "LineGeometry"
        (material,) = obj["materials"]
        assert material["type"] == "LineMaterial"
        assert material["linewidth"] == pytest.approx(width)
        assert bool(material.get("dashed")) == dashed
    trail = objects["/auv/rtmpc/trail/0000"]["materials"][0]["color"]
    rgb = np.array([(trail >> s) & 0xFF for s in (16, 8, 0)]) / 255
    assert np.allclose(rgb, controller_color("rtmpc"), atol=1 / 255)
    # vehicle parts glow in their colour (bright on the shaded side too)
    hull = objects["/auv/rtmpc/vehicle/hull"]["materials"][0]
    assert hull["emissive"] > 0


def test_lanes_separate_the_controllers(recording: Path) -> None:
    commands = recording_commands(recording)
    lifts = {c["path"]: c["matrix"][14] for c in commands
             if c["type"] == "set_transform" and c["path"] in ("/auv/open-loop", "/auv/rtmpc", "/auv/atmpc")}
    spacing = 2.5 * 2 * 0.191  # 2.5 diameters of the body as drawn (twice REMUS 100's 0.191 m)
    assert [lifts[p] for p in ("/auv/open-loop", "/auv/rtmpc", "/auv/atmpc")] == pytest.approx(
        [spacing, 0.0, -spacing], abs=1e-3)
    visible = [c["value"] for c in commands if c["type"] == "set_property" and c["path"] == "/reference/path"]
    assert visible == [False]  # one dashed reference per lane instead


def test_true_positions_without_lanes(tmp_path: Path, paper_scenario: Scenario, open_loop_log: SimulationLog) -> None:
    logs = [open_loop_log, fake_closed_loop(open_loop_log, "rtmpc")]
    path = record_runs(logs, paper_scenario, tmp_path / "flat.html", lane_spacing=0.0)
    commands = recording_commands(path)
    assert all(c["matrix"][14] == 0.0 for c in commands
               if c["type"] == "set_transform" and c["path"] in ("/auv/open-loop", "/auv/rtmpc"))
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    assert "/auv/rtmpc/reference" not in objects
    assert [c["value"] for c in commands if c["type"] == "set_property" and c["path"] == "/reference/path"] == [True]


def test_legend_names_every_controller(recording: Path) -> None:
    text = recording.read_text()
    legend = text.split(f'<div id="{LEGEND_ID}"', 1)[1].split("</body>", 1)[0]
    for index, name in enumerate(("open-loop", "rtmpc", "atmpc")):
        rgb = controller_color(name, index)
        assert "#" + "".join(f"{round(255 * c):02x}" for c in rgb) in legend
        assert f"{name}</div>" in legend
    assert "reference path" in legend and "lamp" in legend


def test_follow_camera(tmp_path: Path, recording: Path, paper_scenario: Scenario,
                       open_loop_log: SimulationLog) -> None:
    assert "camera_follow" not in recording.read_text().split("</script>")[-2]  # off by default
    assert not any(p.startswith("/camera_follow") for p in _animations(recording))
    path = record_runs([open_loop_log], paper_scenario, tmp_path / "follow.html", follow_camera=True)
    tracks = _animations(path)["/camera_follow"]
    keys = tracks[".position"]["keys"]
    values = np.array([k["value"] for k in keys])
    assert np.allclose(values[0], 0.0)  # no jump at load
    # the path ends where the (smoothed) vehicle went, in display coordinates
    travelled = (open_loop_log.pose[-1, :3] - open_loop_log.pose[0, :3]) * np.array([1.0, -1.0, -1.0])
    assert np.linalg.norm(values[-1] - travelled) < 0.1 * np.linalg.norm(travelled) + 0.2
    assert "viewer.render_callback" in path.read_text()


def test_controller_colours_are_saturated_and_distinct() -> None:
    names = ["mpc", "rtmpc", "atmpc", "open-loop", *(f"other-{i}" for i in range(8))]
    colours = [np.array(controller_color(name, i)) for i, name in enumerate(names)]
    assert [tuple(c) for c in colours[:4]] == list(CONTROLLER_COLORS.values())
    for c in colours:
        assert c.max() - c.min() > 0.45 and (c.max() - c.min()) / c.max() > 0.6  # saturated
    hues = hue_deg(np.array(colours))
    gaps = np.abs(hues[:, None] - hues[None, :])
    gaps = np.minimum(gaps, 360 - gaps) + 360 * np.eye(len(hues))
    assert gaps.min() > 10.0


def test_colour_coverage_counts_saturated_pixels_of_each_hue() -> None:
    image = np.full((100, 200, 3), 0.6)  # grey background
    image[10:20, 10:60] = 0.4 * np.array(controller_color("mpc"))  # shaded red: 500 px
    image[50:60, 10:30] = np.array(controller_color("rtmpc"))  # 200 px
    image[70:80, 10:30] = 0.05  # black line: nothing
    image[0:5, 150:200] = controller_color("atmpc")  # 250 px, in the excluded box
    colours = {n: controller_color(n) for n in ("mpc", "rtmpc", "atmpc")}
    coverage = colour_coverage(image, colours, exclude=[(140, 0, 200, 10)])
    assert coverage == pytest.approx({"mpc": 500 / 20000, "rtmpc": 200 / 20000, "atmpc": 0.0})
