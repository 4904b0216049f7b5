"""The nearest point of a path's geometry to each logged position: cross-track distance and
along-track lag per sample (``docs/metrics.md``), for any :class:`~auv_drake.model.reference.PathShape`.

- the *nearest point* of the path's geometry, the curve ``{p_r(τ) : τ ∈ [τ_lo, τ_hi]}`` as a set,
  at parameter ``τ*``;
- the *cross-track* distance ``|p − p_r(τ*)|``, which is never larger than the timed deviation
  (the distance to a curve is at most the distance to one of its points);
- the *along-track lag* ``s(t) − s(τ*)``, the arc length from the nearest point to the timed point
  along the path (positive: the vehicle is behind the timetable), with ``s(τ) = ∫ |ṗ_r| dτ``.

The curve is the part of the path the run can reach: ``τ ∈ [t_0 − margin, t_end + margin]``
(:data:`PATH_MARGIN_S`), starting at ``τ = 0`` for a shape that does not extend before its start
(``PathShape.extends_before_start``, false for the lawn-mower survey). The search is global: every
sample's squared distance to a coarse grid over the whole window (spacing ≤ ``coarse_spacing_m``
of arc) gives its candidate basins (the ``candidates`` lowest local minima of the grid distance,
kept only when they can beat the best grid node by the grid's half spacing), so that on a
lawn-mower or a helix the nearest point may lie on another leg or turn than the timed point; each
candidate is refined by a vectorised golden-section search on ``τ`` between its grid neighbours
down to :data:`PARAMETER_TOLERANCE_S` and two safeguarded Newton steps on ``d/dτ |p − p_r(τ)|² = 0``
(with ``p̈_r``), to well below a micrometre along the path. The arc length is
the integral of ``|ṗ_r|`` by two-point Gauss–Legendre on the cells of a grid of ``arc_step_s``
(5 ms) that also has a node at every speed step of the shape (``PathShape.speed_breakpoints``,
the lawn-mower's), linearly interpolated inside a cell: exact for piecewise constant speed, below
a micrometre for the smooth shapes.

The figures built on the projection (acquisition, steady phase, lost path) are in
:mod:`auv_drake.analysis.path_following`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_drake.model.reference import PathShape

__all__ = [
    "PATH_MARGIN_S",
    "PARAMETER_TOLERANCE_S",
    "PathProjection",
    "curve_window",
    "project_onto_path",
]

#: Time (s) of path searched before the first and after the last sample: the vehicle may be this
#: far (in timetable time) behind the path's start or ahead of its end of run.
PATH_MARGIN_S = 30.0
#: Width (s) of the golden-section bracket at which the nearest-point refinement hands over to
#: Newton's method (:data:`_NEWTON_STEPS` safeguarded steps, each kept only where it is closer).
PARAMETER_TOLERANCE_S = 1e-4
_NEWTON_STEPS = 2
_INVERSE_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0
_CHUNK_ENTRIES = 250_000  # samples × grid nodes per block of the global search


@dataclass(frozen=True)
class PathProjection:
    """The nearest point of the path, cross-track distance and along-track lag per logged sample.

    Attributes
    ----------
    time
        (N,) sample times; the timed reference point of sample ``k`` is ``p_r(time[k])``.
    nearest_parameter
        (N,) ``τ*``: the path parameter (timetable time) of the nearest point.
    nearest_point
        (N, 3) ``p_r(τ*)``.
    cross_track_m
        (N,) ``|p − p_r(τ*)|`` (NaN for a non-finite position).
    along_track_lag_m
        (N,) ``s(time) − s(τ*)``, positive when the vehicle is behind the timetable.
    window_s
        ``(τ_lo, τ_hi)``: the part of the path searched.
    """

    time: np.ndarray
    nearest_parameter: np.ndarray
    nearest_point: np.ndarray
    cross_track_m: np.ndarray
    along_track_lag_m: np.ndarray
    window_s: tuple[float, float]


def curve_window(shape: PathShape, start_s: float, stop_s: float,
                 margin_s: float = PATH_MARGIN_S) -> tuple[float, float]:
    """The parameter interval of the path a run over ``[start_s, stop_s]`` can reach.

    Parameters
    ----------
    shape
        The reference path.
    start_s, stop_s
        First and last sample time of the run.
    margin_s
        Path time added on both sides.

    Returns
    -------
    tuple of float
        ``(max(start_s − margin_s, 0), stop_s + margin_s)``, without the clip at 0 for a shape whose
        ``extends_before_start`` is true.
    """
    low = float(start_s) - margin_s
    if not getattr(shape, "extends_before_start", True):
        low = max(low, 0.0)
    return low, float(stop_s) + margin_s


def _broadcast(values: np.ndarray, count: int) -> np.ndarray:
    """A shape's (3, K) or (3, 1) derivative array as (K, 3)."""
    return np.broadcast_to(values, (3, count)).T


def _positions(shape: PathShape, tau: np.ndarray) -> np.ndarray:
    """``p_r(τ)`` for an array of parameters of any shape, as ``(..., 3)``."""
    flat = np.ascontiguousarray(tau, float).ravel()
    return _broadcast(shape.position(flat), flat.size).reshape(*np.shape(tau), 3)


def _arc_length_grid(shape: PathShape, window: tuple[float, float], step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid ``τ_j`` over ``window`` (uniform, plus the shape's speed breakpoints) and
    ``s(τ_j) = ∫_{τ_lo}^{τ_j} |ṗ_r| dτ``, two-point Gauss–Legendre per cell (no node on a speed step)."""
    low, high = window
    count = max(int(np.ceil((high - low) / step_s)) + 1, 2)
    tau = np.union1d(np.linspace(low, high, count), shape.speed_breakpoints(low, high))
    middle, half = 0.5 * (tau[1:] + tau[:-1]), 0.5 * np.diff(tau)
    nodes = np.concatenate([middle - half / np.sqrt(3.0), middle + half / np.sqrt(3.0)])
    speed = np.linalg.norm(_broadcast(shape.velocity(nodes), nodes.size), axis=1)
    cells = half * (speed[:middle.size] + speed[middle.size:])
    return tau, np.concatenate([[0.0], np.cumsum(cells)])


def _candidate_basins(points: np.ndarray, grid: np.ndarray, slack_m: float, candidates: int) -> tuple[np.ndarray,
                                                                                                   np.ndarray]:
    """The grid nodes whose neighbourhoods may hold each point's nearest point of the curve.

    For each of ``points`` (n, 3): its nearest ``grid`` node (M, 3), and up to ``candidates − 1``
    more local minima of the distance along the grid that are within ``slack_m`` (half the grid's
    arc spacing: the curve between two nodes is within that of one of them) of the nearest node's
    distance. Returns the pairs as two index arrays (sample, node), sorted by sample.
    """
    m = grid.shape[0]
    k = min(candidates, m)
    grid_sq = np.sum(grid**2, axis=1)
    samples, nodes = [], []
    rows = max(1, _CHUNK_ENTRIES // m)
    for start in range(0, points.shape[0], rows):
        block = points[start:start + rows]
        dist = grid_sq[None, :] - 2.0 * (block @ grid.T)  # squared distance less |point|²
        dist += np.sum(block**2, axis=1)[:, None]
        best = np.argmin(dist, axis=1)
        index = np.arange(block.shape[0])
        limit = (np.sqrt(np.maximum(dist[index, best], 0.0)) + slack_m) ** 2
        # local minima along the grid within the limit (the nearest node is one of them)
        is_min = dist <= limit[:, None]
        is_min[:, 1:] &= dist[:, 1:] <= dist[:, :-1]
        is_min[:, :-1] &= dist[:, :-1] <= dist[:, 1:]
        is_min[index, best] = False
        extra_rows, extra_nodes = np.nonzero(is_min)
        if k > 1 and extra_rows.size:
            # at most k − 1 extra basins per sample, the closest ones
            order = np.lexsort((dist[extra_rows, extra_nodes], extra_rows))
            extra_rows, extra_nodes = extra_rows[order], extra_nodes[order]
            starts = np.r_[0, np.flatnonzero(np.diff(extra_rows)) + 1]
            rank = np.arange(extra_rows.size) - np.repeat(starts, np.diff(np.r_[starts, extra_rows.size]))
            keep = rank < k - 1
            extra_rows, extra_nodes = extra_rows[keep], extra_nodes[keep]
        else:
            extra_rows, extra_nodes = extra_rows[:0], extra_nodes[:0]
        samples += [start + index, start + extra_rows]
        nodes += [best, extra_nodes]
    sample, node = np.concatenate(samples), np.concatenate(nodes)
    order = np.argsort(sample, kind="stable")
    return sample[order], node[order]


def _golden_section(shape: PathShape, points: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray,
                                                                                                    np.ndarray]:
    """Minimise ``|points − p_r(τ)|²`` over ``τ ∈ [low, high]``, element-wise (vectorised golden section
    down to :data:`PARAMETER_TOLERANCE_S`, safeguarded Newton steps, then the better of the result
    and the bracket's ends).

    ``points`` is (n, 3), ``low`` and ``high`` are its (n,) brackets; returns ``τ`` and the squared
    distance, both (n,).
    """
    a, b = low.copy(), high.copy()
    target = points.reshape(*low.shape, 3)

    def cost(tau: np.ndarray) -> np.ndarray:
        return np.sum((_positions(shape, tau) - target) ** 2, axis=-1)

    x1 = b - _INVERSE_GOLDEN * (b - a)
    x2 = a + _INVERSE_GOLDEN * (b - a)
    f1, f2 = cost(x1), cost(x2)
    width = float(np.max(b - a)) if b.size else 0.0
    iterations = 0 if width <= PARAMETER_TOLERANCE_S else int(
        np.ceil(np.log(PARAMETER_TOLERANCE_S / width) / np.log(_INVERSE_GOLDEN)))
    for _ in range(iterations):
        left = f1 < f2  # the minimum is in [a, x2], else in [x1, b]
        b = np.where(left, x2, b)
        a = np.where(left, a, x1)
        new = np.where(left, b - _INVERSE_GOLDEN * (b - a), a + _INVERSE_GOLDEN * (b - a))
        f_new = cost(new)
        x1, f1, x2, f2 = (np.where(left, new, x2), np.where(left, f_new, f2),
                          np.where(left, x1, new), np.where(left, f1, f_new))
    tau = 0.5 * (a + b)
    value = cost(tau)
    for _ in range(_NEWTON_STEPS):  # Newton on d/dτ |x − p(τ)|² = 0, a step kept only where it is closer
        flat = tau.ravel()
        residual = target - _positions(shape, tau)
        velocity = _broadcast(shape.velocity(flat), flat.size).reshape(*tau.shape, 3)
        acceleration = _broadcast(shape.acceleration(flat), flat.size).reshape(*tau.shape, 3)
        slope = np.sum(residual * velocity, axis=-1)
        curvature = np.sum(velocity**2, axis=-1) - np.sum(residual * acceleration, axis=-1)
        step = np.where(curvature > 0.0, slope / np.where(curvature > 0.0, curvature, 1.0), 0.0)
        trial = np.clip(tau + step, low, high)
        at_trial = cost(trial)
        closer = at_trial < value
        tau, value = np.where(closer, trial, tau), np.where(closer, at_trial, value)
    for edge in (low, high):  # a minimum on the bracket's end (the window's end) is taken exactly
        at_edge = cost(edge)
        closer = at_edge < value
        tau, value = np.where(closer, edge, tau), np.where(closer, at_edge, value)
    return tau, value


def project_onto_path(
    shape: PathShape,
    time: np.ndarray,
    positions: np.ndarray,
    *,
    margin_s: float = PATH_MARGIN_S,
    window_s: tuple[float, float] | None = None,
    coarse_spacing_m: float = 0.5,
    arc_step_s: float = 5e-3,
    candidates: int = 4,
) -> PathProjection:
    """Nearest point of the path, cross-track distance and along-track lag of each logged position.

    Parameters
    ----------
    shape
        The reference path (its ``position`` and ``velocity``).
    time
        (N,) sample times (the timetable's parameter of the timed reference point).
    positions
        (N, 3) vehicle positions (NED, m); rows with a non-finite entry give NaN.
    margin_s
        Path time searched beyond the run (:func:`curve_window`).
    window_s
        The parameter interval searched, instead of :func:`curve_window`'s (the lag counts arc
        length inside it only).
    coarse_spacing_m
        Largest arc length between the nodes of the global search grid.
    arc_step_s
        Parameter step of the arc-length integration.
    candidates
        Basins of the coarse distance refined per sample.

    Returns
    -------
    PathProjection
    """
    time = np.asarray(time, float).ravel()
    positions = np.asarray(positions, float).reshape(-1, 3)
    if positions.shape[0] != time.size:
        raise ValueError(f"positions: expected {time.size} rows (one per time), got {positions.shape[0]}")
    n = time.size
    nan = np.full(n, np.nan)
    if n == 0:
        return PathProjection(time, nan, np.full((0, 3), np.nan), nan, nan, (0.0, 0.0))
    window = curve_window(shape, time.min(), time.max(), margin_s) if window_s is None else tuple(map(float, window_s))
    tau_fine, arc_fine = _arc_length_grid(shape, window, arc_step_s)
    steps = np.diff(arc_fine)
    stride = max(1, int(coarse_spacing_m / max(float(steps.max()), 1e-12))) if steps.size else 1
    index = np.unique(np.r_[np.arange(0, tau_fine.size, stride), tau_fine.size - 1])
    tau_grid, arc_grid = tau_fine[index], arc_fine[index]
    grid = _positions(shape, tau_grid)  # (M, 3)
    spacing = float(np.max(np.diff(arc_grid))) if arc_grid.size > 1 else 0.0

    finite = np.all(np.isfinite(positions), axis=1)
    if not finite.any():
        return PathProjection(time, nan, np.full((n, 3), np.nan), nan, nan.copy(), window)
    points = positions[finite]
    sample, node = _candidate_basins(points, grid, 0.5 * spacing, candidates)
    tau, cost = _golden_section(shape, points[sample], tau_grid[np.maximum(node - 1, 0)],
                                tau_grid[np.minimum(node + 1, tau_grid.size - 1)])
    order = np.lexsort((cost, sample))  # per sample, its cheapest candidate first
    first = order[np.r_[True, sample[order][1:] != sample[order][:-1]]]
    tau_star = tau[first]

    nearest_parameter = nan.copy()
    nearest_parameter[finite] = tau_star
    nearest_point = np.full((n, 3), np.nan)
    nearest_point[finite] = _positions(shape, tau_star)
    cross_track = nan.copy()
    cross_track[finite] = np.linalg.norm(points - nearest_point[finite], axis=1)
    lag = nan.copy()
    lag[finite] = np.interp(time[finite], tau_fine, arc_fine) - np.interp(tau_star, tau_fine, arc_fine)
    return PathProjection(time, nearest_parameter, nearest_point, cross_track, lag, window)
