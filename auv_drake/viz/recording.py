"""Self-contained Meshcat recordings of one or more runs (static HTML, playable offline).

:func:`record_runs` draws, for every :class:`~auv_drake.simulation.SimulationLog`, a REMUS-shaped
vehicle (hull cylinder of the data file's length and diameter, an ellipsoidal nose, a conical tail
and four fins that deflect with ``δ_r`` and ``δ_s``), its actual path as a trail that grows during
playback and, when the controller logs a nominal trajectory, the nominal path as a thinner, lighter
trail (``/auv/<controller>/nominal``; see :func:`auv_drake.viz.common.nominal_pose`).
Everything of one controller sits under ``/auv/<controller>`` so it can be switched on and off in
the Meshcat tree. The animation has one frame per log sample (20 fps for ``T = 0.05 s``) and plays
in real time.

What the page shows
-------------------
- Each controller has one saturated colour, the colour of its matplotlib figures
  (:func:`auv_drake.viz.common.controller_color`): vehicle, trail and legend swatch.
- The vehicle body is drawn ``vehicle_scale`` times its real size (2 by default) so that it stays
  visible from a camera that also shows some of the path; the hull test data (``vehicle_scale=1``)
  are the data file's. Positions are never scaled.
- All runs start from the same initial state, so their vehicles would overlap. With
  ``lane_spacing`` > 0 (the default for more than one run) every controller is drawn in its own
  *lane*: ``/auv/<controller>`` is lifted by a constant display offset (first controller on top,
  lanes centred on the true depth), and a copy of the reference path is drawn in each lane
  (``/auv/<controller>/reference``), so the deviation from the reference seen in each lane is the
  true one. ``lane_spacing=0`` draws every run at its true position over one reference
  (``/reference/path``, hidden when there are lanes).
- Lines: in the static HTML every line is a screen-space "fat" line (three.js ``Line2``) of the
  requested pixel width — the reference a dark dashed line (3 px), each trail a solid line in the
  controller's colour (5 px), nominal paths lighter (2 px). WebGL ignores the width of plain lines,
  which is why the file is rewritten (:func:`~auv_drake.viz.recording_page.fat_lines`); a live
  ``meshcat`` shows 1-px lines.
- A legend panel (top left) names each controller next to its colour swatch, in lane order, with
  the reference line, the trigger-mode lamps when present and the lane spacing.

Camera
------
On load the camera frames the vehicles at their starting pose (``camera="start"``), seen from
behind, above and to the side. With ``follow_camera=True`` the page also carries a camera path: an
empty node ``/camera_follow`` is animated with the (1-s smoothed) displacement of the vehicles'
centroid since ``t = 0``, and a small script moves the camera and its orbit target by that node's
displacement before every rendered frame, so the vehicles stay in frame during playback and the
view can still be rotated and zoomed with the mouse.

Frames
------
The model is in NED (x north, y east, z down; body x forward, y starboard, z down). Meshcat (like
Drake) is z-up, so every pose is displayed through the rotation ``F = diag(1, −1, −1)`` (a half
turn about x): a point ``p`` is drawn at ``F p`` and a body pose ``X_NB`` as ``F X_NB F``, i.e.
display x = north, display y = west, display z = up (height above the surface ``z = 0``, which
is Meshcat's ground grid). Depth below the surface therefore shows as negative display z.

Controllers that log the event trigger's ``mode`` carry a lamp above the hull
(``vehicle/mode/*``): white during start-up, yellow in rigid-tube mode, cyan in adaptive mode.

Fins: the rudder pair turns about the body z axis by ``+δ_r`` (trailing edge to port for
``δ_r > 0``), the stern planes about the body y axis by ``+δ_s`` (trailing edge down), the
conventions of the vehicle data file.

The pieces: :mod:`auv_drake.viz.recording_scene` (display frame, vehicle, lamps, trails),
:mod:`auv_drake.viz.recording_camera` (lanes, views, follow camera) and
:mod:`auv_drake.viz.recording_page` (the HTML rewrite, the legend, decoding the commands).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat

from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog
from auv_drake.viz.common import control_period, controller_color
from auv_drake.viz.recording_camera import FOLLOW_PATH, animate_follow_camera, lane_offsets, set_camera_view
from auv_drake.viz.recording_page import static_page
from auv_drake.viz.recording_scene import VehicleShape, draw_background_and_reference, draw_run

__all__ = ["record_runs"]


def _checked_controller_names(
    logs: list[SimulationLog], camera: str | tuple[np.ndarray, np.ndarray], vehicle_scale: float
) -> list[str]:
    """The runs' controller names, after checking the arguments :func:`record_runs` checks first."""
    if not logs:
        raise ValueError("record_runs: no logs to record")
    names = [log.controller for log in logs]
    if len(set(names)) != len(names):
        raise ValueError(f"record_runs: controller names must be distinct, got {names}")
    if isinstance(camera, str) and camera not in ("start", "overview"):
        raise ValueError(f"camera: unknown mode {camera!r} (choose 'start' or 'overview')")
    if not (np.isfinite(vehicle_scale) and vehicle_scale > 0):
        raise ValueError(f"vehicle_scale: must be positive, got {vehicle_scale}")
    return names


def _lane_spacing(lane_spacing: float | None, runs: int, shape: VehicleShape) -> float:
    """The lane spacing (m): ``lane_spacing``, or 2.5 drawn body diameters for two or more runs."""
    spacing = float(2.5 * shape.diameter if lane_spacing is None and runs > 1 else lane_spacing or 0.0)
    if not (np.isfinite(spacing) and spacing >= 0):
        raise ValueError(f"lane_spacing: must be non-negative, got {lane_spacing}")
    return spacing


def _frame_rate(logs: list[SimulationLog], frames_per_second: float | None) -> float:
    """The animation frame rate: ``frames_per_second``, at least (and by default) one frame per sample."""
    sample_rate = 1.0 / min(control_period(log) for log in logs)
    fps = float(frames_per_second or np.ceil(sample_rate - 1e-6))
    if fps < sample_rate - 1e-9:
        raise ValueError(f"frames_per_second must be at least one frame per sample ({sample_rate:g})")
    return fps


def _cleared(meshcat: Meshcat) -> Meshcat:
    """``meshcat`` without its recording and its ``/auv``, ``/reference`` and follow-camera paths."""
    meshcat.DeleteRecording()
    for root in ("/auv", "/reference", FOLLOW_PATH):
        meshcat.Delete(root)
    return meshcat


def _record_animation(
    meshcat: Meshcat, logs: list[SimulationLog], colors: list[tuple[float, float, float]], offsets: np.ndarray,
    reference: np.ndarray, shape: VehicleShape, spacing: float, fps: float, trail_segments: int,
    fin_tolerance_deg: float, follow_camera: bool,
) -> None:
    """Record every run (:func:`~auv_drake.viz.recording_scene.draw_run`) and the follow camera, and
    publish the recording: autoplay once, holding the last frame."""
    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    for log, rgb, offset in zip(logs, colors, offsets):
        draw_run(meshcat, log, rgb, offset, reference, shape, spacing, trail_segments, fin_tolerance_deg)
    if follow_camera:
        animate_follow_camera(meshcat, logs, offsets)
    meshcat.StopRecording()
    animation = meshcat.get_mutable_recording()
    animation.set_autoplay(True)
    animation.set_repetitions(1)
    animation.set_clamp_when_finished(True)
    meshcat.PublishRecording()


def record_runs(
    logs: list[SimulationLog],
    scenario: Scenario,
    path: Path,
    meshcat: Meshcat | None = None,
    *,
    frames_per_second: float | None = None,
    trail_segments: int = 50,
    fin_tolerance_deg: float = 0.1,
    camera: str | tuple[np.ndarray, np.ndarray] = "start",
    follow_camera: bool = False,
    vehicle_scale: float = 2.0,
    lane_spacing: float | None = None,
    legend: bool = True,
) -> Path:
    """Write a self-contained Meshcat HTML file animating ``logs`` side by side.

    Parameters
    ----------
    logs
        One run per controller (controller names must differ; they name the tree entries).
    scenario
        The scenario of the runs (vehicle dimensions from its ``vehicle.data`` file).
    path
        The ``.html`` file to write (folders are created).
    meshcat
        A Meshcat instance to draw into; a new one (serving on localhost) by default. Its
        ``/auv``, ``/reference``, ``/camera_follow`` paths and its recording are replaced.
    frames_per_second
        Animation frame rate; default (and minimum) one frame per log sample, ``1 / T``.
    trail_segments
        The actual and the nominal paths are drawn as this many pieces that appear as the
        vehicle passes, so the trails grow during playback.
    fin_tolerance_deg
        Fin keyframes are kept where linear interpolation between them would miss the logged
        deflection by more than this (the vehicle pose has a keyframe at every sample).
    camera
        The camera on load: ``"start"`` (the vehicles at their starting pose, from behind, above
        and to the side), ``"overview"`` (the whole path, oblique view), or
        ``(camera_position, target)`` in the display (z-up) frame.
    follow_camera
        Add the follow view: the camera (and its orbit target) moves with the vehicles' smoothed
        centroid during playback, keeping them in frame (see the module docstring).
    vehicle_scale
        The vehicle body (hull, nose, tail, fins, lamps) is drawn this many times its real size,
        for visibility; positions, trails and paths are not scaled. ``1`` draws it to scale.
    lane_spacing
        Vertical display distance (m) between the controllers' lanes (see the module docstring);
        default 2.5 body diameters (as drawn) for two or more runs, 0 for one. 0 draws every run at
        its true position.
    legend
        Add the legend panel (controller names and colours) to the page.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        For an empty ``logs``, duplicate controller names, an unknown ``camera``, a non-positive
        ``vehicle_scale`` or a negative ``lane_spacing``.
    """
    names = _checked_controller_names(logs, camera, vehicle_scale)
    path = Path(path)
    meshcat = _cleared(meshcat or Meshcat())
    shape = VehicleShape.from_vehicle(scenario.vehicle.data).scaled(vehicle_scale)
    spacing = _lane_spacing(lane_spacing, len(logs), shape)
    offsets = lane_offsets(len(logs), spacing)
    fps = _frame_rate(logs, frames_per_second)
    reference = draw_background_and_reference(meshcat, logs, spacing)
    colors = [controller_color(log.controller, index) for index, log in enumerate(logs)]
    _record_animation(meshcat, logs, colors, offsets, reference, shape, spacing, fps, trail_segments,
                      fin_tolerance_deg, follow_camera)
    set_camera_view(meshcat, logs, camera, shape, offsets)
    page = static_page(meshcat, logs, list(zip(names, colors)), spacing, legend, follow_camera)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page)
    return path
