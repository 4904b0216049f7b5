"""Self-contained Meshcat recordings of one or more runs (static HTML, playable offline).

:func:`record_runs` draws, for every :class:`~auv_drake.simulation.SimulationLog`, a REMUS-shaped
vehicle (hull cylinder of the data file's length and diameter, an ellipsoidal nose, a conical tail
and four fins that deflect with ``δ_r`` and ``δ_s``), its actual path as a trail that grows during
playback and, when the controller logs a nominal trajectory, the nominal path as a thinner, lighter
trail (``/auv/<controller>/nominal``; see :func:`auv_drake.viz.common.nominal_pose`).
The reference path is a dark line. Everything of one controller sits under ``/auv/<controller>``
so it can be switched on and off in the Meshcat tree. The animation has one frame per log sample
(20 fps for ``T = 0.05 s``) and plays in real time.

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
import re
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

__all__ = ["VehicleShape", "record_runs", "display_pose", "recording_commands", "FIN_NAMES", "MODE_LAMPS"]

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
    position = _to_display(RigidTransform([0.15 * shape.length, 0.0, -(shape.radius + 0.08)]))
    values = np.nan_to_num(mode, nan=-1.0).round().astype(int)
    changes = np.flatnonzero(np.diff(values)) + 1
    for value, (name, rgba) in MODE_LAMPS.items():
        lamp = f"{path}/{name}"
        meshcat.SetObject(lamp, Sphere(0.06), rgba)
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


def _camera(meshcat: Meshcat, logs: list[SimulationLog], mode: str | tuple[np.ndarray, np.ndarray]) -> None:
    if not isinstance(mode, str):
        camera, target = (np.asarray(v, dtype=float).reshape(3) for v in mode)
        meshcat.SetCameraPose(camera, target)
        return
    points = np.vstack([log.reference_pose[:, :3] for log in logs] + [log.pose[:, :3] for log in logs])
    points = points[np.all(np.isfinite(points), axis=1)] @ _FLIP
    if mode == "start":
        start = display_pose(logs[0].pose[0])
        heading = start.rotation().matrix()[:, 0]
        target = start.translation() + 4.0 * heading
        camera = start.translation() - 5.0 * heading + np.array([0.0, 0.0, 2.5]) + 3.0 * np.cross(
            [0.0, 0.0, 1.0], heading
        )
    elif mode == "overview":
        low, high = points.min(axis=0), points.max(axis=0)
        target = 0.5 * (low + high)
        extent = float(max(np.max(high - low), 5.0))
        camera = target + extent * np.array([-0.25, -0.55, 0.35])
    else:
        raise ValueError(f"camera: unknown mode {mode!r} (choose 'start' or 'overview')")
    meshcat.SetCameraPose(np.asarray(camera, dtype=float), np.asarray(target, dtype=float))


def record_runs(
    logs: list[SimulationLog],
    scenario: Scenario,
    path: Path,
    meshcat: Meshcat | None = None,
    *,
    frames_per_second: float | None = None,
    trail_segments: int = 50,
    fin_tolerance_deg: float = 0.1,
    camera: str | tuple[np.ndarray, np.ndarray] = "overview",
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
        ``/auv``, ``/reference`` paths and its recording are replaced.
    frames_per_second
        Animation frame rate; default (and minimum) one frame per log sample, ``1 / T``.
    trail_segments
        The actual and the nominal paths are drawn as this many pieces that appear as the
        vehicle passes, so the trails grow during playback.
    fin_tolerance_deg
        Fin keyframes are kept where linear interpolation between them would miss the logged
        deflection by more than this (the vehicle pose has a keyframe at every sample).
    camera
        ``"overview"`` (the whole path, oblique view), ``"start"`` (behind the start point), or
        ``(camera_position, target)`` in the display (z-up) frame.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        For an empty ``logs``, duplicate controller names or an unknown ``camera``.
    """
    if not logs:
        raise ValueError("record_runs: no logs to record")
    names = [log.controller for log in logs]
    if len(set(names)) != len(names):
        raise ValueError(f"record_runs: controller names must be distinct, got {names}")
    path = Path(path)
    meshcat = meshcat or Meshcat()
    meshcat.DeleteRecording()
    for root in ("/auv", "/reference"):
        meshcat.Delete(root)
    shape = VehicleShape.from_vehicle(scenario.vehicle.data)
    sample_rate = 1.0 / min(control_period(log) for log in logs)
    fps = float(frames_per_second or np.ceil(sample_rate - 1e-6))
    if fps < sample_rate - 1e-9:
        raise ValueError(f"frames_per_second must be at least one frame per sample ({sample_rate:g})")

    meshcat.SetProperty("/Background/<object>", "top_color", [0.88, 0.91, 0.94])
    meshcat.SetProperty("/Background/<object>", "bottom_color", [0.50, 0.56, 0.62])
    longest = max(logs, key=lambda log: log.time[-1])
    meshcat.SetLine("/reference/path", _points_to_display(longest.reference_pose[:, :3]), 2.0,
                    Rgba(0.1, 0.1, 0.1, 1.0))

    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    for index, log in enumerate(logs):
        root = f"/auv/{log.controller}"
        rgb = controller_color(log.controller, index)
        vehicle = f"{root}/vehicle"
        _draw_vehicle(meshcat, vehicle, shape, rgb)
        times = np.asarray(log.time, dtype=float)
        finite = np.all(np.isfinite(log.pose), axis=1)
        for k in np.flatnonzero(finite):
            meshcat.SetTransform(vehicle, display_pose(log.pose[k]), float(times[k]))
        meshcat.SetTransform(vehicle, display_pose(log.pose[0]))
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
        _growing_line(meshcat, f"{root}/trail", log.pose[:, :3], times, trail_segments, 3.0, _rgba(rgb))
        nominal = nominal_pose(log)
        if nominal is not None:
            _growing_line(meshcat, f"{root}/nominal", nominal[:, :3], times, trail_segments, 1.0,
                          _rgba(rgb, alpha=0.6, scale=1.5))
    meshcat.StopRecording()
    animation = meshcat.get_mutable_recording()
    animation.set_autoplay(True)
    animation.set_repetitions(1)
    animation.set_clamp_when_finished(True)
    meshcat.PublishRecording()
    _camera(meshcat, logs, camera)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path


_EMBEDDED = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")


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
    import umsgpack  # a dependency of the meshcat package

    text = html.read_text() if isinstance(html, Path) else html
    return [umsgpack.unpackb(base64.b64decode(data)) for data in _EMBEDDED.findall(text)]
