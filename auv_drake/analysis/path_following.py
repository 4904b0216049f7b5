"""Path-following figures of a logged run: cross-track distance and along-track lag (``docs/metrics.md``).

The timed deviation ``|p − p_r(t)|`` of ``metrics.json`` compares the vehicle with the point the
timetable asks for at ``t``; it mixes staying on the path with being late. The two are separated by
:mod:`auv_drake.analysis.path_projection` (the nearest point of the path's geometry, the cross-track
distance to it and the along-track lag behind the timed point, for any
:class:`~auv_drake.model.reference.PathShape`); this module turns the per-sample cross-track and lag
into the ``path_following`` figures of ``metrics.json``: acquisition, the steady phase after it, the
largest cross-track after the path is first reached and whether the path was lost.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from auv_drake.analysis.path_projection import PathProjection
from auv_drake.model.reference import PathShape

__all__ = [
    "PathFollowingFigures",
    "course_aligned",
    "acquisition_index",
    "path_following_figures",
]


@dataclass(frozen=True)
class PathFollowingFigures:
    """The ``path_following`` block of ``metrics.json`` (definitions in ``docs/metrics.md``).

    Attributes
    ----------
    acquisition_threshold_m
        The cross-track distance that counts as on the path.
    acquisition_time_s
        First sample time from which the cross-track stays ≤ the threshold to the end of the run;
        ``None`` if it never does.
    steady_start_s
        ``acquisition_time_s + steady_after_acquisition_s``; ``None`` if never acquired or past the
        last sample.
    cross_track_max_after_acquisition_m
        Largest cross-track from the first sample on the path (cross-track ≤ threshold) on; ``None``
        if the path is never reached.
    cross_track_steady_max_m, cross_track_steady_rms_m
        Largest and RMS cross-track over ``t ≥ steady_start_s`` (``None`` without a steady phase).
    along_track_lag_steady_max_m
        Largest ``|lag|`` over the steady phase.
    along_track_lag_final_m
        Signed lag at the last sample (NaN for an empty or diverged log: ``null`` in JSON).
    along_track_lag_at_tracking_start_m
        Signed lag at the first sample with ``t ≥ simulation.tracking_phase_start_s`` (``None`` if
        the run ends before).
    lost_path
        Whether the cross-track exceeded ``simulation.lost_path_cross_track_m`` on any sample after
        the path was first reached.
    """

    acquisition_threshold_m: float
    acquisition_time_s: float | None
    steady_start_s: float | None
    cross_track_max_after_acquisition_m: float | None
    cross_track_steady_max_m: float | None
    cross_track_steady_rms_m: float | None
    along_track_lag_steady_max_m: float | None
    along_track_lag_final_m: float
    along_track_lag_at_tracking_start_m: float | None
    lost_path: bool

    def to_dict(self) -> dict[str, float | bool | None]:
        """The figures as a plain mapping, in the order of ``metrics.json``."""
        return asdict(self)


def acquisition_index(cross_track: np.ndarray, threshold_m: float) -> int | None:
    """Index of the first sample from which ``cross_track ≤ threshold_m`` holds to the end.

    A non-finite cross-track counts as off the path. ``None`` when the last sample is off the path
    (or the array is empty).
    """
    on = np.asarray(cross_track, float) <= threshold_m  # NaN compares False
    if on.size == 0 or not on[-1]:
        return None
    off = np.flatnonzero(~on)
    return 0 if off.size == 0 else int(off[-1]) + 1


def _max(values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else None


def course_aligned(shape: PathShape, projection: PathProjection, positions: np.ndarray,
                   course_error_max_deg: float) -> np.ndarray:
    """Whether each sample's ground track (the finite-difference velocity of the logged positions)
    points along the path at its nearest point, within ``course_error_max_deg`` (3-D angle).

    A sample with a non-finite position or nearest point, or at rest, is not aligned.
    """
    positions = np.asarray(positions, float)
    time = np.asarray(projection.time, float)
    if positions.shape[0] < 2:
        return np.zeros(positions.shape[0], bool)
    ground = np.gradient(positions, time, axis=0)
    tau = np.asarray(projection.nearest_parameter, float)
    tangent = np.full_like(ground, np.nan)
    finite = np.isfinite(tau)
    if np.any(finite):
        tangent[finite] = np.asarray(shape.velocity(tau[finite]), float).reshape(3, -1).T
    dot = np.einsum("ki,ki->k", ground, tangent)
    norms = np.linalg.norm(ground, axis=1) * np.linalg.norm(tangent, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cosine = dot / norms
    return np.isfinite(cosine) & (cosine >= np.cos(np.radians(course_error_max_deg)))


def path_following_figures(
    time: np.ndarray,
    cross_track_m: np.ndarray,
    along_track_lag_m: np.ndarray,
    *,
    acquisition_threshold_m: float,
    steady_after_acquisition_s: float,
    lost_path_cross_track_m: float,
    tracking_phase_start_s: float,
    aligned: np.ndarray | None = None,
) -> PathFollowingFigures:
    """Acquisition, steady-phase and lost-path figures from per-sample cross-track and lag.

    Parameters
    ----------
    time, cross_track_m, along_track_lag_m
        (N,) per sample (:func:`auv_drake.analysis.path_projection.project_onto_path`).
    acquisition_threshold_m, steady_after_acquisition_s, lost_path_cross_track_m, tracking_phase_start_s
        The scenario's ``simulation`` fields of the same names.
    aligned
        (N,) whether each sample's ground track is along the path (:func:`course_aligned`); the path
        is reached at the first sample within the threshold that is also aligned. ``None``: every
        sample counts as aligned.

    Returns
    -------
    PathFollowingFigures
    """
    time = np.asarray(time, float)
    cross = np.asarray(cross_track_m, float)
    lag = np.asarray(along_track_lag_m, float)
    acquired = acquisition_index(cross, acquisition_threshold_m)
    acquisition = None if acquired is None else float(time[acquired])
    steady_start = None
    if acquisition is not None and acquisition + steady_after_acquisition_s <= time[-1]:
        steady_start = acquisition + steady_after_acquisition_s
    near = cross <= acquisition_threshold_m
    reached = np.flatnonzero(near if aligned is None else near & np.asarray(aligned, bool))
    after = cross[reached[0]:] if reached.size else np.zeros(0)
    max_after = _max(after) if reached.size else None
    lost = bool(reached.size and np.any(~(after <= lost_path_cross_track_m)))  # NaN after reaching: lost
    steady_cross = steady_lag = None
    rms = None
    if steady_start is not None:
        steady = time >= steady_start
        steady_cross = _max(cross[steady])
        steady_lag = _max(np.abs(lag[steady]))
        finite = cross[steady][np.isfinite(cross[steady])]
        rms = float(np.sqrt(np.mean(finite**2))) if finite.size else None
    tracking = np.flatnonzero(time >= tracking_phase_start_s)
    at_tracking = float(lag[tracking[0]]) if tracking.size and np.isfinite(lag[tracking[0]]) else None
    final = float(lag[-1]) if lag.size else float("nan")
    return PathFollowingFigures(
        acquisition_threshold_m=float(acquisition_threshold_m),
        acquisition_time_s=acquisition,
        steady_start_s=steady_start,
        cross_track_max_after_acquisition_m=max_after,
        cross_track_steady_max_m=steady_cross,
        cross_track_steady_rms_m=rms,
        along_track_lag_steady_max_m=steady_lag,
        along_track_lag_final_m=final,
        along_track_lag_at_tracking_start_m=at_tracking,
        lost_path=lost,
    )
