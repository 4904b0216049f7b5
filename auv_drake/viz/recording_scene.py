"""What a recording draws in Meshcat: the display frame, the vehicle, its lamps and the trails.

The model is in NED (x north, y east, z down; body x forward, y starboard, z down). Meshcat (like
Drake) is z-up, so every pose is displayed through the rotation ``F = diag(1, −1, −1)``
(:data:`DISPLAY_FLIP`, a half turn about x): a point ``p`` is drawn at ``F p`` and a body pose
``X_NB`` as ``F X_NB F``. The vehicle is REMUS-shaped (:class:`VehicleShape`: hull cylinder, an
ellipsoidal nose, a conical tail and four fins that deflect with ``δ_r`` and ``δ_s``); the
trigger-mode lamps (:data:`MODE_LAMPS`) sit above the hull, and the actual and nominal paths are
drawn as trails that grow during playback. :func:`draw_run` animates one run below
``/auv/<controller>``; :mod:`auv_drake.viz.recording` puts the runs together.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Box, Cylinder, Ellipsoid, Meshcat, MeshcatCone, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from auv_drake.model.dynamics import rotation_earth_from_body
from auv_drake.model.vehicle import load_vehicle
from auv_drake.simulation import SimulationLog
from auv_drake.viz.common import nominal_pose, signal

__all__ = [
    "DISPLAY_FLIP",
    "FIN_NAMES",
    "MODE_LAMPS",
    "NOMINAL_WIDTH_PX",
    "REFERENCE_WIDTH_PX",
    "TRAIL_WIDTH_PX",
    "VehicleShape",
    "display_pose",
    "draw_background_and_reference",
    "draw_run",
    "first_finite_pose",
]

#: ``F = diag(1, −1, −1)``: NED (and FRD body) coordinates → Meshcat's z-up display frame.
DISPLAY_FLIP = np.diag([1.0, -1.0, -1.0])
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
    R = DISPLAY_FLIP @ X_ned.rotation().matrix() @ DISPLAY_FLIP
    return RigidTransform(RotationMatrix(R), DISPLAY_FLIP @ X_ned.translation())


def display_pose(pose: np.ndarray) -> RigidTransform:
    """The display (z-up) transform of a vehicle pose ``η = (x, y, z, θ, ψ)`` in NED."""
    R = rotation_earth_from_body(pose[3], pose[4])
    return RigidTransform(RotationMatrix(DISPLAY_FLIP @ R @ DISPLAY_FLIP),
                          DISPLAY_FLIP @ np.asarray(pose[:3], dtype=float))


def _three_quaternion(X: RigidTransform) -> list[float]:
    """The orientation of ``X`` as a three.js quaternion ``[x, y, z, w]``."""
    q = X.rotation().ToQuaternion()
    return [float(q.x()), float(q.y()), float(q.z()), float(q.w())]


def _points_to_display(positions: np.ndarray) -> np.ndarray:
    """N×3 NED positions → 3×N display vertices (rows with NaN dropped)."""
    positions = np.asarray(positions, dtype=float)
    positions = positions[np.all(np.isfinite(positions), axis=1)]
    return np.ascontiguousarray((positions @ DISPLAY_FLIP).T)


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
    meshcat.SetTransform(f"{path}/hull", RigidTransform(along_x, DISPLAY_FLIP @ middle.translation()))
    meshcat.SetObject(f"{path}/nose", Ellipsoid(shape.nose_length, shape.radius, shape.radius), hull)
    meshcat.SetTransform(f"{path}/nose", _to_display(RigidTransform([nose_start, 0.0, 0.0])))
    meshcat.SetObject(f"{path}/tail", MeshcatCone(shape.tail_length, shape.radius, shape.radius), hull)
    # The cone's apex is at its origin and it opens along its own +z, which must map onto body +x
    # in the display frame itself (conjugating by F would turn it round).
    meshcat.SetTransform(f"{path}/tail", RigidTransform(along_x, DISPLAY_FLIP @ np.array([-half, 0.0, 0.0])))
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


def first_finite_pose(pose: np.ndarray) -> np.ndarray:
    """The first row of ``pose`` without NaN (zeros when there is none)."""
    finite = np.flatnonzero(np.all(np.isfinite(pose), axis=1))
    return pose[finite[0]] if len(finite) else np.zeros(5)


def draw_background_and_reference(meshcat: Meshcat, logs: list[SimulationLog], spacing: float) -> np.ndarray:
    """The sky gradient, no axes, and the reference path ``/reference/path`` of the longest run.

    The path is hidden when the runs are drawn in lanes (``spacing > 0``); returns its display
    vertices (3×N), which each lane then draws again.
    """
    meshcat.SetProperty("/Background/<object>", "top_color", [0.88, 0.91, 0.94])
    meshcat.SetProperty("/Background/<object>", "bottom_color", [0.50, 0.56, 0.62])
    meshcat.SetProperty("/Axes", "visible", False)
    longest = max(logs, key=lambda log: log.time[-1])
    reference = _points_to_display(longest.reference_pose[:, :3])
    meshcat.SetLine("/reference/path", reference, REFERENCE_WIDTH_PX, _REFERENCE_RGBA)
    meshcat.SetProperty("/reference/path", "visible", spacing == 0)
    return reference


def draw_run(
    meshcat: Meshcat, log: SimulationLog, rgb: tuple[float, float, float], offset: float, reference: np.ndarray,
    shape: VehicleShape, spacing: float, trail_segments: int, fin_tolerance_deg: float,
) -> None:
    """Draw and animate one run below ``/auv/<controller>`` (inside a Meshcat recording).

    Parameters
    ----------
    meshcat
        The Meshcat instance, recording.
    log
        The run.
    rgb
        The controller's colour.
    offset
        The display height of the controller's lane (m).
    reference
        Display vertices of the reference path, copied into the lane when ``spacing > 0``.
    shape
        The vehicle's display shape (already scaled).
    spacing
        The lane spacing (m); 0 draws the run at its true position.
    trail_segments
        Number of pieces of the growing actual and nominal trails.
    fin_tolerance_deg
        Largest interpolation error of the fin keyframes (deg).
    """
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
    meshcat.SetTransform(vehicle, display_pose(first_finite_pose(log.pose)))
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
