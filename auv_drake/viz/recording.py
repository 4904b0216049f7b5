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
  which is why the file is rewritten (:func:`fat_lines`); a live ``meshcat`` shows 1-px lines.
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
"""

from __future__ import annotations

import base64
import dataclasses
import html as html_text
import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Box, Cylinder, Ellipsoid, Meshcat, MeshcatCone, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from auv_drake.model.dynamics import rotation_earth_from_body
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog
from auv_drake.viz.common import control_period, controller_color, nominal_pose, signal

__all__ = [
    "FIN_NAMES",
    "LEGEND_ID",
    "MODE_LAMPS",
    "VehicleShape",
    "display_pose",
    "fat_lines",
    "lane_offsets",
    "legend_box",
    "record_runs",
    "recording_commands",
]

_FLIP = np.diag([1.0, -1.0, -1.0])
#: Fin paths below ``/auv/<controller>/vehicle``: ``rudder`` and ``stern`` are the hinge frames
#: of the two fin pairs (animated with ``δ_r`` and ``δ_s``), the fins are their children.
FIN_NAMES = ("rudder/upper", "rudder/lower", "stern/port", "stern/starboard")


@dataclass(frozen=True)
class VehicleShape:
    """Display dimensions of a torpedo AUV (m), body frame origin at mid-length.

    ``nose_fraction`` and ``tail_fraction`` of the length are REMUS 100's Myring proportions
    (nose 0.191 m, tail 0.541 m of 1.33 m, Prestero 2001).
    """

    length: float
    diameter: float
    nose_fraction: float = 0.144
    tail_fraction: float = 0.407
    fin_chord: float = 0.09
    fin_span: float = 0.085
    fin_thickness: float = 0.008
    fin_offset_from_tail: float = 0.14

    @classmethod
    def from_vehicle(cls, vehicle_data: str) -> VehicleShape:
        """The shape of the vehicle of a scenario's ``vehicle.data`` file."""
        vehicle = load_vehicle(vehicle_data)
        return cls(length=vehicle.length, diameter=vehicle.diameter)

    def scaled(self, factor: float) -> VehicleShape:
        """The same shape ``factor`` times larger (every dimension; the fractions are unchanged)."""
        return dataclasses.replace(
            self, length=factor * self.length, diameter=factor * self.diameter,
            fin_chord=factor * self.fin_chord, fin_span=factor * self.fin_span,
            fin_thickness=factor * self.fin_thickness, fin_offset_from_tail=factor * self.fin_offset_from_tail,
        )

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def nose_length(self) -> float:
        return self.nose_fraction * self.length

    @property
    def tail_length(self) -> float:
        return self.tail_fraction * self.length

    @property
    def fin_station(self) -> float:
        """Body x of the fin hinge line (m)."""
        return -0.5 * self.length + self.fin_offset_from_tail

    @property
    def fin_root_radius(self) -> float:
        """Hull radius at the fin station (the tail cone's radius there)."""
        return self.radius * self.fin_offset_from_tail / self.tail_length


def _to_display(X_ned: RigidTransform) -> RigidTransform:
    """``F X F`` with ``F = diag(1, −1, −1)``: an NED (or FRD body) pose in Meshcat's z-up frame."""
    R = _FLIP @ X_ned.rotation().matrix() @ _FLIP
    return RigidTransform(RotationMatrix(R), _FLIP @ X_ned.translation())


def display_pose(pose: np.ndarray) -> RigidTransform:
    """The display (z-up) transform of a vehicle pose ``η = (x, y, z, θ, ψ)`` in NED."""
    R = rotation_earth_from_body(pose[3], pose[4])
    return RigidTransform(RotationMatrix(_FLIP @ R @ _FLIP), _FLIP @ np.asarray(pose[:3], dtype=float))


def _three_quaternion(X: RigidTransform) -> list[float]:
    """The orientation of ``X`` as a three.js quaternion ``[x, y, z, w]``."""
    q = X.rotation().ToQuaternion()
    return [float(q.x()), float(q.y()), float(q.z()), float(q.w())]


def _points_to_display(positions: np.ndarray) -> np.ndarray:
    """N×3 NED positions → 3×N display vertices (rows with NaN dropped)."""
    positions = np.asarray(positions, dtype=float)
    positions = positions[np.all(np.isfinite(positions), axis=1)]
    return np.ascontiguousarray((positions @ _FLIP).T)


def _rgba(rgb: tuple[float, float, float], alpha: float = 1.0, scale: float = 1.0) -> Rgba:
    r, g, b = (min(1.0, c * scale) for c in rgb)
    return Rgba(r, g, b, alpha)


def _rudder_transform(shape: VehicleShape, delta_r: float) -> RigidTransform:
    return _to_display(RigidTransform(RotationMatrix.MakeZRotation(delta_r), [shape.fin_station, 0.0, 0.0]))


def _stern_transform(shape: VehicleShape, delta_s: float) -> RigidTransform:
    return _to_display(RigidTransform(RotationMatrix.MakeYRotation(delta_s), [shape.fin_station, 0.0, 0.0]))


def _draw_vehicle(meshcat: Meshcat, path: str, shape: VehicleShape, rgb: tuple[float, float, float]) -> None:
    """Hull, nose, tail and fins below ``path`` (whose transform is the body pose)."""
    hull = _rgba(rgb)
    fin = _rgba(rgb, scale=0.6)
    along_x = RotationMatrix.MakeYRotation(np.pi / 2)  # maps a shape's z axis onto body x (display)
    half = 0.5 * shape.length
    nose_start = half - shape.nose_length
    tail_end = -half + shape.tail_length
    cylinder = tail_end, nose_start
    meshcat.SetObject(f"{path}/hull", Cylinder(shape.radius, cylinder[1] - cylinder[0]), hull)
    middle = RigidTransform([0.5 * sum(cylinder), 0.0, 0.0])
    meshcat.SetTransform(f"{path}/hull", RigidTransform(along_x, _FLIP @ middle.translation()))
    meshcat.SetObject(f"{path}/nose", Ellipsoid(shape.nose_length, shape.radius, shape.radius), hull)
    meshcat.SetTransform(f"{path}/nose", _to_display(RigidTransform([nose_start, 0.0, 0.0])))
    meshcat.SetObject(f"{path}/tail", MeshcatCone(shape.tail_length, shape.radius, shape.radius), hull)
    # The cone's apex is at its origin and it opens along its own +z, which must map onto body +x
    # in the display frame itself (conjugating by F would turn it round).
    meshcat.SetTransform(f"{path}/tail", RigidTransform(along_x, _FLIP @ np.array([-half, 0.0, 0.0])))
    offset = shape.fin_root_radius + 0.5 * shape.fin_span
    rudder_box = Box(shape.fin_chord, shape.fin_thickness, shape.fin_span)
    stern_box = Box(shape.fin_chord, shape.fin_span, shape.fin_thickness)
    for name, box, position in (
        ("rudder/upper", rudder_box, [0.0, 0.0, -offset]),  # body z down: the upper fin is at −z
        ("rudder/lower", rudder_box, [0.0, 0.0, offset]),
        ("stern/port", stern_box, [0.0, -offset, 0.0]),
        ("stern/starboard", stern_box, [0.0, offset, 0.0]),
    ):
        meshcat.SetObject(f"{path}/{name}", box, fin)
        meshcat.SetTransform(f"{path}/{name}", _to_display(RigidTransform(position)))


#: Event-trigger mode lamps above the hull (``mode`` signal): name and colour per mode value.
MODE_LAMPS = {0: ("startup", Rgba(0.95, 0.95, 0.95, 1.0)), 1: ("rigid", Rgba(1.0, 0.85, 0.0, 1.0)),
              2: ("adaptive", Rgba(0.0, 0.85, 0.95, 1.0))}


def _draw_mode_lamps(
    meshcat: Meshcat, path: str, shape: VehicleShape, times: np.ndarray, mode: np.ndarray
) -> None:
    """One small sphere per trigger mode above the hull, visible while that mode is active."""
    size = 0.5 * shape.radius  # 0.05 m on the real REMUS 100
    position = _to_display(RigidTransform([0.15 * shape.length, 0.0, -(shape.radius + 1.4 * size)]))
    values = np.nan_to_num(mode, nan=-1.0).round().astype(int)
    changes = np.flatnonzero(np.diff(values)) + 1
    for value, (name, rgba) in MODE_LAMPS.items():
        lamp = f"{path}/{name}"
        meshcat.SetObject(lamp, Sphere(size), rgba)
        meshcat.SetTransform(lamp, position)
        meshcat.SetProperty(lamp, "visible", bool(values[0] == value))
        meshcat.SetProperty(lamp, "visible", bool(values[0] == value), 0.0)
        for k in changes:
            if (values[k] == value) != (values[k - 1] == value):
                meshcat.SetProperty(lamp, "visible", bool(values[k] == value), float(times[k]))


def _segments(count: int, pieces: int) -> list[tuple[int, int]]:
    """Split ``range(count)`` into ≤ ``pieces`` overlapping index ranges ``[start, stop]``."""
    edges = np.unique(np.linspace(0, count - 1, pieces + 1).round().astype(int))
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def _growing_line(
    meshcat: Meshcat, path: str, positions: np.ndarray, times: np.ndarray, pieces: int, width: float,
    rgba: Rgba,
) -> None:
    """A polyline in ``pieces`` parts under ``path``; part ``j`` appears when the run reaches it."""
    for j, (a, b) in enumerate(_segments(len(times), pieces)):
        piece = f"{path}/{j:04d}"
        vertices = _points_to_display(positions[a : b + 1])
        if vertices.shape[1] < 2:
            continue
        meshcat.SetLine(piece, vertices, width, rgba)
        meshcat.SetProperty(piece, "visible", a == 0)
        if a > 0:
            meshcat.SetProperty(piece, "visible", False, 0.0)
            meshcat.SetProperty(piece, "visible", True, float(times[a]))


def _keyframe_indices(values: np.ndarray, tolerance: float) -> list[int]:
    """Indices of the samples to keep so that linear interpolation stays within ``tolerance``.

    Greedy piecewise-linear simplification of a sampled signal (NaN samples are skipped). The first
    and last finite samples are always kept; a signal that never moves keeps only those two.
    """
    finite = np.flatnonzero(np.isfinite(values))
    if len(finite) <= 2:
        return [int(i) for i in finite]
    kept = [int(finite[0])]
    anchor = 0
    j = 2
    while j < len(finite):
        i0, i1 = finite[anchor], finite[j]
        inner = finite[anchor + 1 : j]
        line = values[i0] + (values[i1] - values[i0]) * (inner - i0) / (i1 - i0)
        if np.max(np.abs(values[inner] - line)) > tolerance:
            anchor = j - 1
            kept.append(int(finite[anchor]))
        j += 1
    kept.append(int(finite[-1]))
    return kept


#: Pixel widths of the lines in the static HTML.
REFERENCE_WIDTH_PX = 3.0
TRAIL_WIDTH_PX = 5.0
NOMINAL_WIDTH_PX = 2.0
_REFERENCE_RGBA = Rgba(0.05, 0.05, 0.10, 1.0)
#: Dash and gap lengths of the reference line (m, along the path).
_DASH_M, _GAP_M = 0.5, 0.3
#: Emissive share of a vehicle's colour (keeps the shaded side of the hull bright and saturated).
_GLOW = 0.55
#: Vertical field of view of Meshcat's default camera (degrees).
_FOV_DEG = 75.0
_FOLLOW_PATH = "/camera_follow"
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


def _first_finite(pose: np.ndarray) -> np.ndarray:
    finite = np.flatnonzero(np.all(np.isfinite(pose), axis=1))
    return pose[finite[0]] if len(finite) else np.zeros(5)


def _start_view(
    logs: list[SimulationLog], shape: VehicleShape, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target framing every vehicle (in its lane) at its starting pose."""
    starts = np.array([display_pose(_first_finite(log.pose)).translation() for log in logs])
    starts[:, 2] += offsets
    heading = _heading(_first_finite(logs[0].pose))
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


def _camera(
    meshcat: Meshcat, logs: list[SimulationLog], mode: str | tuple[np.ndarray, np.ndarray],
    shape: VehicleShape, offsets: np.ndarray,
) -> None:
    if not isinstance(mode, str):
        camera, target = (np.asarray(v, dtype=float).reshape(3) for v in mode)
    elif mode == "start":
        camera, target = _start_view(logs, shape, offsets)
    elif mode == "overview":
        points = np.vstack([log.reference_pose[:, :3] for log in logs] + [log.pose[:, :3] for log in logs])
        points = points[np.all(np.isfinite(points), axis=1)] @ _FLIP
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
        points = log.pose[finite, :3] @ _FLIP
        tracks.append(np.column_stack([np.interp(times, t, points[:, i]) for i in range(3)]) + [0, 0, offset])
    centroid = np.mean(tracks, axis=0)
    half = max(1, int(round(0.5 * _FOLLOW_WINDOW_S / _FOLLOW_STEP_S)))
    smooth = np.array([centroid[max(0, k - half) : k + half + 1].mean(axis=0) for k in range(len(times))])
    return times, smooth - smooth[0]


_FOLLOW_SCRIPT = """<script>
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

#: ``id`` of the legend panel in the static HTML.
LEGEND_ID = "auv-drake-legend"
_LEGEND_LEFT_PX, _LEGEND_TOP_PX, _LEGEND_WIDTH_PX, _LEGEND_ROW_PX, _LEGEND_PAD_PX = 10, 10, 290, 24, 8


def legend_box(controllers: int) -> tuple[int, int, int, int]:
    """The largest page area (``x0, y0, x1, y1`` in CSS pixels) the legend can cover.

    The panel has a fixed width and fixed row heights: a title, one row per controller and at
    most three more (reference, mode lamps, lane note). Screenshot checks leave it out when they
    count the vehicles' pixels.
    """
    rows = 1 + controllers + 3
    height = 2 * _LEGEND_PAD_PX + rows * _LEGEND_ROW_PX
    return (0, 0, _LEGEND_LEFT_PX + _LEGEND_WIDTH_PX + 4, _LEGEND_TOP_PX + height + 4)


def _css(rgb: tuple[float, float, float]) -> str:
    return "#" + "".join(f"{int(round(255 * min(1.0, max(0.0, c)))):02x}" for c in rgb)


def _legend_html(entries: list[tuple[str, tuple[float, float, float]]], lamps: bool, spacing: float) -> str:
    """The legend panel: controllers with their colours, the reference, lamps and lane note.

    The panel's ``data-controllers`` attribute lists the controllers in drawing order (JSON).
    """
    row = (f"display:flex;align-items:center;height:{_LEGEND_ROW_PX}px;overflow:hidden;"
           "white-space:nowrap;")
    swatch = "display:inline-block;flex:none;width:34px;height:12px;margin-right:10px;border-radius:6px;"
    lines = [f'<div style="{row}font-weight:bold;">controllers</div>']
    for name, rgb in entries:
        lines.append(f'<div style="{row}"><span style="{swatch}background:{_css(rgb)};"></span>'
                     f"{html_text.escape(name)}</div>")
    dashed = ("display:inline-block;flex:none;width:34px;height:0;margin-right:10px;"
              f"border-top:3px dashed {_css((0.05, 0.05, 0.10))};")
    lines.append(f'<div style="{row}"><span style="{dashed}"></span>reference path</div>')
    if lamps:
        dots = "".join(
            f'<span style="display:inline-block;width:9px;height:9px;border-radius:5px;margin-right:2px;'
            f'background:{_css((rgba.r(), rgba.g(), rgba.b()))};border:1px solid #555;"></span>'
            for _, rgba in MODE_LAMPS.values())
        lines.append(f'<div style="{row}"><span style="display:inline-block;flex:none;width:34px;'
                     f'margin-right:10px;">{dots}</span>lamp: start-up / rigid / adaptive</div>')
    if spacing > 0:
        lines.append(f'<div style="{row}font-size:12px;">lanes {spacing:.2f} m apart (display only)</div>')
    box = (f"position:fixed;left:{_LEGEND_LEFT_PX}px;top:{_LEGEND_TOP_PX}px;width:{_LEGEND_WIDTH_PX}px;"
           f"box-sizing:border-box;padding:{_LEGEND_PAD_PX}px {_LEGEND_PAD_PX + 2}px;"
           "background:rgba(255,255,255,0.88);border:1px solid #445;border-radius:6px;color:#111;"
           "font:14px/1.2 'DejaVu Sans',Arial,sans-serif;z-index:10;pointer-events:none;")
    order = html_text.escape(json.dumps([name for name, _ in entries]), quote=True)
    return (f'<div id="{LEGEND_ID}" data-controllers="{order}" style="{box}">\n  ' + "\n  ".join(lines)
            + "\n</div>\n")


_EMBEDDED = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")


def _rewrite_commands(text: str, rewrite: Callable[[dict[str, Any]], dict[str, Any] | None]) -> str:
    """Apply ``rewrite`` to every embedded command; ``None`` keeps a command unchanged."""
    import umsgpack  # u-msgpack-python, declared in pyproject.toml (meshcat uses it too)

    def replace(match: re.Match[str]) -> str:
        command = umsgpack.unpackb(base64.b64decode(match.group(1)))
        changed = rewrite(command)
        if changed is None:
            return match.group(0)
        return "data:application/octet-binary;base64," + base64.b64encode(umsgpack.packb(changed)).decode()

    return _EMBEDDED.sub(replace, text)


def _is_reference(path: str) -> bool:
    """``/reference/…`` and the lane copies ``/auv/<controller>/reference``."""
    return path.startswith("/reference/") or re.fullmatch(r"/auv/[^/]+/reference", path) is not None


def _to_fat_line(command: dict[str, Any]) -> dict[str, Any] | None:
    """A ``set_object`` of a plain polyline as the same polyline in ``Line2`` form (else ``None``)."""
    if command.get("type") != "set_object":
        return None
    data = command.get("object", {})
    obj = data.get("object", {})
    if obj.get("type") != "Line" or len(data.get("geometries", ())) != 1 or len(data.get("materials", ())) != 1:
        return None
    geometry, material = data["geometries"][0], data["materials"][0]
    position = geometry.get("data", {}).get("attributes", {}).get("position")
    if position is None:
        return None
    fat_material = {
        "uuid": material["uuid"],
        "type": "LineMaterial",
        "color": material.get("color", 0),
        "linewidth": float(material.get("linewidth", 1.0)),
        "worldUnits": False,
    }
    if material.get("transparent") or float(material.get("opacity", 1.0)) < 1.0:
        fat_material.update(transparent=True, opacity=float(material.get("opacity", 1.0)))
    if _is_reference(command["path"]):
        fat_material.update(dashed=True, dashSize=_DASH_M, gapSize=_GAP_M)
    fat = dict(data)
    fat["geometries"] = [{"uuid": geometry["uuid"], "type": "LineGeometry", "position": {"array": position["array"]}}]
    fat["materials"] = [fat_material]
    fat["object"] = {k: v for k, v in obj.items() if k in ("uuid", "name", "matrix", "visible")}
    fat["object"].update(type="Line2", geometry=geometry["uuid"], material=material["uuid"])
    return dict(command, object=fat)


def _glowing(command: dict[str, Any]) -> dict[str, Any] | None:
    """A vehicle part's ``set_object`` with an emissive term of ``_GLOW`` × its colour (else ``None``)."""
    if command.get("type") != "set_object" or not re.match(r"/auv/[^/]+/vehicle/", command.get("path", "")):
        return None
    materials = command.get("object", {}).get("materials", ())
    if not materials or any(m.get("type") != "MeshPhongMaterial" for m in materials):
        return None
    glowing = []
    for material in materials:
        colour = int(material.get("color", 0))
        channels = [(colour >> shift) & 0xFF for shift in (16, 8, 0)]
        r, g, b = (int(round(_GLOW * c)) for c in channels)
        glowing.append(dict(material, emissive=(r << 16) | (g << 8) | b))
    return dict(command, object=dict(command["object"], materials=glowing))


def fat_lines(html: str) -> str:
    """Rewrite every Meshcat polyline of a static HTML page as a ``Line2`` of the same pixel width.

    Drake's ``Meshcat.SetLine`` sends a ``THREE.Line`` with a ``LineBasicMaterial``, whose width
    WebGL ignores (always 1 px). The Meshcat viewer also understands three.js' screen-space
    ``Line2``/``LineGeometry``/``LineMaterial``; this keeps the vertices, colour, opacity and
    ``line_width`` (now honoured, in pixels) and dashes the reference paths.

    Parameters
    ----------
    html
        The text of a ``Meshcat.StaticHtml()`` page.

    Returns
    -------
    str
        The page with its lines replaced.
    """
    return _rewrite_commands(html, _to_fat_line)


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
    if not logs:
        raise ValueError("record_runs: no logs to record")
    names = [log.controller for log in logs]
    if len(set(names)) != len(names):
        raise ValueError(f"record_runs: controller names must be distinct, got {names}")
    if isinstance(camera, str) and camera not in ("start", "overview"):
        raise ValueError(f"camera: unknown mode {camera!r} (choose 'start' or 'overview')")
    if not (np.isfinite(vehicle_scale) and vehicle_scale > 0):
        raise ValueError(f"vehicle_scale: must be positive, got {vehicle_scale}")
    path = Path(path)
    meshcat = meshcat or Meshcat()
    meshcat.DeleteRecording()
    for root in ("/auv", "/reference", _FOLLOW_PATH):
        meshcat.Delete(root)
    shape = VehicleShape.from_vehicle(scenario.vehicle.data).scaled(vehicle_scale)
    spacing = float(2.5 * shape.diameter if lane_spacing is None and len(logs) > 1 else lane_spacing or 0.0)
    if not (np.isfinite(spacing) and spacing >= 0):
        raise ValueError(f"lane_spacing: must be non-negative, got {lane_spacing}")
    offsets = lane_offsets(len(logs), spacing)
    sample_rate = 1.0 / min(control_period(log) for log in logs)
    fps = float(frames_per_second or np.ceil(sample_rate - 1e-6))
    if fps < sample_rate - 1e-9:
        raise ValueError(f"frames_per_second must be at least one frame per sample ({sample_rate:g})")

    meshcat.SetProperty("/Background/<object>", "top_color", [0.88, 0.91, 0.94])
    meshcat.SetProperty("/Background/<object>", "bottom_color", [0.50, 0.56, 0.62])
    meshcat.SetProperty("/Axes", "visible", False)
    longest = max(logs, key=lambda log: log.time[-1])
    reference = _points_to_display(longest.reference_pose[:, :3])
    meshcat.SetLine("/reference/path", reference, REFERENCE_WIDTH_PX, _REFERENCE_RGBA)
    meshcat.SetProperty("/reference/path", "visible", spacing == 0)
    colors = [controller_color(log.controller, index) for index, log in enumerate(logs)]

    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    for log, rgb, offset in zip(logs, colors, offsets):
        root = f"/auv/{log.controller}"
        meshcat.SetTransform(root, RigidTransform([0.0, 0.0, float(offset)]))
        if spacing > 0:
            meshcat.SetLine(f"{root}/reference", reference, REFERENCE_WIDTH_PX, _REFERENCE_RGBA)
        vehicle = f"{root}/vehicle"
        _draw_vehicle(meshcat, vehicle, shape, rgb)
        times = np.asarray(log.time, dtype=float)
        finite = np.all(np.isfinite(log.pose), axis=1)
        for k in np.flatnonzero(finite):
            meshcat.SetTransform(vehicle, display_pose(log.pose[k]), float(times[k]))
        meshcat.SetTransform(vehicle, display_pose(_first_finite(log.pose)))
        actuation = np.asarray(log.actuation, dtype=float)
        tolerance = np.deg2rad(fin_tolerance_deg)
        for pair, column, make in (("rudder", 1, _rudder_transform), ("stern", 2, _stern_transform)):
            angles = actuation[:, column]
            # the hinge position is fixed: animate only the orientation (half the bytes of a pose)
            for k in _keyframe_indices(angles, tolerance):
                meshcat.SetProperty(f"{vehicle}/{pair}", "quaternion",
                                    _three_quaternion(make(shape, float(angles[k]))), float(times[k]))
            meshcat.SetTransform(f"{vehicle}/{pair}", make(shape, float(np.nan_to_num(angles[0]))))

        mode = signal(log, "mode")
        if mode is not None and len(times):
            _draw_mode_lamps(meshcat, f"{vehicle}/mode", shape, times, mode[:, 0])
        _growing_line(meshcat, f"{root}/trail", log.pose[:, :3], times, trail_segments, TRAIL_WIDTH_PX,
                      _rgba(rgb))
        nominal = nominal_pose(log)
        if nominal is not None:
            _growing_line(meshcat, f"{root}/nominal", nominal[:, :3], times, trail_segments, NOMINAL_WIDTH_PX,
                          _rgba(rgb, alpha=0.8, scale=1.5))
    if follow_camera:
        for t, shift in zip(*_follow_path(logs, offsets)):
            meshcat.SetTransform(_FOLLOW_PATH, RigidTransform(shift), float(t))
        meshcat.SetTransform(_FOLLOW_PATH, RigidTransform())
    meshcat.StopRecording()
    animation = meshcat.get_mutable_recording()
    animation.set_autoplay(True)
    animation.set_repetitions(1)
    animation.set_clamp_when_finished(True)
    meshcat.PublishRecording()
    _camera(meshcat, logs, camera, shape, offsets)
    page = _rewrite_commands(fat_lines(meshcat.StaticHtml()), _glowing)
    extra = ""
    if legend:
        lamps = any(signal(log, "mode") is not None for log in logs)
        extra += _legend_html(list(zip(names, colors)), lamps, spacing)
    if follow_camera:
        extra += _FOLLOW_SCRIPT
    if extra:
        end = page.rfind("</body>")
        page = page[:end] + extra + page[end:] if end >= 0 else page + extra
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page)
    return path


def recording_commands(html: str | Path) -> list[dict[str, Any]]:
    """Decode the Meshcat commands embedded in a static HTML file (for checks and tests).

    Parameters
    ----------
    html
        The HTML text, or the path of the file.

    Returns
    -------
    list[dict]
        One msgpack-decoded command per embedded message (``set_object``, ``set_transform``,
        ``set_property``, ``set_animation``, ``set_target`` …), in file order.
    """
    import umsgpack  # u-msgpack-python, declared in pyproject.toml (meshcat uses it too)

    text = html.read_text() if isinstance(html, Path) else html
    return [umsgpack.unpackb(base64.b64decode(data)) for data in _EMBEDDED.findall(text)]
