"""Where a recording's camera looks: the lanes, the view on load and the follow camera.

Every controller is drawn in its own *lane*, lifted by a constant display offset
(:func:`lane_offsets`). On load the camera frames the vehicles at their starting pose from behind,
above and to the side (``"start"``), or the whole path (``"overview"``) (:func:`set_camera_view`).
The follow camera is an empty node :data:`FOLLOW_PATH` animated with the smoothed displacement of
the vehicles' centroid (:func:`animate_follow_camera`) and a page script (:data:`FOLLOW_SCRIPT`)
that moves the camera and its orbit target by that node's displacement before every frame.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform

from auv_drake.simulation import SimulationLog
from auv_drake.viz.recording_scene import DISPLAY_FLIP, VehicleShape, display_pose, first_finite_pose

__all__ = ["FOLLOW_PATH", "FOLLOW_SCRIPT", "animate_follow_camera", "lane_offsets", "set_camera_view"]

#: Vertical field of view of Meshcat's default camera (degrees).
_FOV_DEG = 75.0
#: Meshcat path of the (empty) node the follow camera moves with.
FOLLOW_PATH = "/camera_follow"
#: Keyframe spacing (s) and smoothing window (s) of the follow-camera path.
_FOLLOW_STEP_S, _FOLLOW_WINDOW_S = 0.25, 1.0


def lane_offsets(count: int, spacing: float) -> np.ndarray:
    """Display heights (m) of the lanes of ``count`` controllers: first on top, centred on zero."""
    return spacing * (0.5 * (count - 1) - np.arange(count, dtype=float))


def _heading(pose: np.ndarray) -> np.ndarray:
    """The horizontal display direction of the vehicle's nose (unit vector)."""
    forward = display_pose(pose).rotation().matrix()[:, 0]
    forward[2] = 0.0
    norm = float(np.linalg.norm(forward))
    return forward / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])


def _start_view(
    logs: list[SimulationLog], shape: VehicleShape, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target framing every vehicle (in its lane) at its starting pose."""
    starts = np.array([display_pose(first_finite_pose(log.pose)).translation() for log in logs])
    starts[:, 2] += offsets
    heading = _heading(first_finite_pose(logs[0].pose))
    up = np.array([0.0, 0.0, 1.0])
    side = np.cross(up, heading)
    stack = float(np.ptp(starts[:, 2])) + shape.diameter
    spread = float(np.max(np.linalg.norm(starts[:, :2] - starts[:, :2].mean(axis=0), axis=1)))
    size = max(1.6 * shape.length + 2 * spread, 1.5 * stack, 3.0)
    # the framed size fills about 45 % of the picture height
    distance = size / (2.0 * np.tan(np.deg2rad(_FOV_DEG) / 2.0)) / 0.45
    direction = -0.75 * heading + 0.6 * side + 0.35 * up
    target = starts.mean(axis=0) + 0.6 * shape.length * heading
    return target + distance * direction / np.linalg.norm(direction), target


def set_camera_view(
    meshcat: Meshcat, logs: list[SimulationLog], mode: str | tuple[np.ndarray, np.ndarray],
    shape: VehicleShape, offsets: np.ndarray,
) -> None:
    """Set the camera on load: ``"start"``, ``"overview"`` or ``(camera_position, target)`` (display frame)."""
    if not isinstance(mode, str):
        camera, target = (np.asarray(v, dtype=float).reshape(3) for v in mode)
    elif mode == "start":
        camera, target = _start_view(logs, shape, offsets)
    elif mode == "overview":
        points = np.vstack([log.reference_pose[:, :3] for log in logs] + [log.pose[:, :3] for log in logs])
        points = points[np.all(np.isfinite(points), axis=1)] @ DISPLAY_FLIP
        low, high = points.min(axis=0), points.max(axis=0)
        target = 0.5 * (low + high)
        extent = float(max(np.max(high - low), 5.0))
        camera = target + extent * np.array([-0.25, -0.55, 0.35])
    else:
        raise ValueError(f"camera: unknown mode {mode!r} (choose 'start' or 'overview')")
    meshcat.SetCameraPose(np.asarray(camera, dtype=float), np.asarray(target, dtype=float))


def _follow_path(logs: list[SimulationLog], offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe times and display displacements (K×3) of the vehicles' smoothed centroid.

    Every vehicle's display position is interpolated at the keyframe times (held at its last
    finite sample after its run ends), the centroid is smoothed by a centred moving average of
    ``_FOLLOW_WINDOW_S`` and returned relative to its value at ``t = 0`` (so the first displacement
    is exactly zero and the camera does not jump at load).
    """
    end = max(float(log.time[-1]) for log in logs)
    times = np.arange(0.0, end + 0.5 * _FOLLOW_STEP_S, _FOLLOW_STEP_S)
    times[-1] = min(times[-1], end)
    tracks = []
    for log, offset in zip(logs, offsets):
        finite = np.all(np.isfinite(log.pose[:, :3]), axis=1)
        if finite.sum() < 1:
            continue
        t = np.asarray(log.time, dtype=float)[finite]
        points = log.pose[finite, :3] @ DISPLAY_FLIP
        tracks.append(np.column_stack([np.interp(times, t, points[:, i]) for i in range(3)]) + [0, 0, offset])
    centroid = np.mean(tracks, axis=0)
    half = max(1, int(round(0.5 * _FOLLOW_WINDOW_S / _FOLLOW_STEP_S)))
    smooth = np.array([centroid[max(0, k - half) : k + half + 1].mean(axis=0) for k in range(len(times))])
    return times, smooth - smooth[0]


#: The page script that moves the camera and its orbit target with :data:`FOLLOW_PATH`.
FOLLOW_SCRIPT = """<script>
/* auv_drake follow camera: move the camera and its orbit target with /camera_follow. */
(function () {
  "use strict";
  var last = null, here = null;
  function follow() {
    var camera = viewer.camera, controls = viewer.controls;
    if (!camera || !controls || !camera.parent) { return; }
    var node = viewer.scene_tree.find(["camera_follow"]).object;
    if (here === null) { here = camera.position.clone(); }
    node.getWorldPosition(here);
    camera.parent.worldToLocal(here);
    if (last === null) { last = here.clone(); return; }
    var dx = here.x - last.x, dy = here.y - last.y, dz = here.z - last.z;
    if (dx !== 0 || dy !== 0 || dz !== 0) {
      camera.position.set(camera.position.x + dx, camera.position.y + dy, camera.position.z + dz);
      controls.target.set(controls.target.x + dx, controls.target.y + dy, controls.target.z + dz);
      camera.updateMatrixWorld();
    }
    last.copy(here);
  }
  var previous = viewer.render_callback || function () {};
  viewer.render_callback = function () { previous(); follow(); };
})();
</script>
"""


def animate_follow_camera(meshcat: Meshcat, logs: list[SimulationLog], offsets: np.ndarray) -> None:
    """Keyframes of :data:`FOLLOW_PATH` along the smoothed centroid path (inside a recording)."""
    for t, shift in zip(*_follow_path(logs, offsets)):
        meshcat.SetTransform(FOLLOW_PATH, RigidTransform(shift), float(t))
    meshcat.SetTransform(FOLLOW_PATH, RigidTransform())
