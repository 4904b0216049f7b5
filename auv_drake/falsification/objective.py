"""The falsifier's objective: the smallest normalised signed margin of one run (pure numerics).

Per certified channel (surge ``u``; heading ``v, r``; depth ``w, q``) and over the *counted* steps:

- **state** row ``i``: ``min(x_i − lo_i, hi_i − x_i) / ((hi_i − lo_i)/2)`` with ``x`` the plant's
  water-relative velocity (:func:`auv_drake.metrics_signals.water_relative_velocity`) and ``[lo, hi]`` the
  channel's original state box (``Tightening.state_lower/upper``): 1 at the centre, 0 on the
  boundary, negative outside;
- **input**: ``1 − |τ_cmd| / τ_max`` with the commanded (unsaturated) input when the controller
  logs it (``unsaturated_actuation``), else the applied one;
- **rate**: ``1 − |τ_k − τ_{k−1}| / Δτ_max`` of the applied input;
- **tube** (``rtmpc``/``atmpc`` only): ``1 − zᵀPz/γ`` (the ``tube_level`` signal squared), against
  the tube of the speed cell the step ran in.

Counted steps: for the tube controllers the tube-mode steps (applied mode rigid or adaptive; the
start-up before engagement is not certified); for ``mpc`` and ``ilos-pid``, which claim no tube,
every step from the first one at which the water-relative surge speed is inside the certified
speed range (the intersection of the channels' ``speed_range``; 0.90–1.18 m/s on ``paper``, reached
about 2 s after the release at 0.1 m/s) — the settling time ``metrics.json`` counts ``mpc``'s
violations from, so that the controllers are compared over the same phase as the tube mode —
state, input and rate margins only. The run's margin is the smallest
over the channels (negative = a limit was violated; ``violation = −margin``); ``kinds`` restricts
it to some of the row kinds (state, input, rate, tube), e.g. to the tube rows, the certificate's
own invariant, when the state margin of one row dominates every run.

Also the largest cross-track error: the distance from the vehicle's position to the nearest point
of the reference path (the path sampled every control period over the run plus 20 s, distance to
the polyline), over ``t ≥ tracking_phase_start_s`` and over the whole run.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from auv_drake.metrics_signals import water_relative_velocity
from auv_drake.scenario import Scenario, make_path_shape
from auv_drake.simulation import SimulationLog

__all__ = ["DIVERGED_MARGIN", "VIOLATION_TOLERANCE", "CHANNEL_ROWS", "ROW_KINDS", "ROW_LABELS", "TUBE_CONTROLLERS",
           "cross_track_errors", "margin_text", "row_kind", "run_margins"]

CHANNEL_ROWS = {"surge": (0,), "heading": (1, 4), "depth": (2, 3)}  # indices into ν = (u, v, w, q, r)
ROW_LABELS = {
    "surge": ("u", "F_x", "rate F_x", "tube"),
    "heading": ("v", "r", "delta_r", "rate delta_r", "tube"),
    "depth": ("w", "q", "delta_s", "rate delta_s", "tube"),
}
TUBE_CONTROLLERS = ("rtmpc", "atmpc")
#: Kinds of rows a margin is taken over.
ROW_KINDS = ("state", "input", "rate", "tube")
#: A margin above ``−VIOLATION_TOLERANCE`` is not a violation (a rate exactly at its limit gives −1e-16).
VIOLATION_TOLERANCE = 1e-9
#: Margin given to a non-finite sample (a diverged run): a finite number, so the search can rank it.
DIVERGED_MARGIN = -10.0
_INPUT = {"surge": 0, "heading": 1, "depth": 2}


def margin_text(margin: float | None, digits: int = 4) -> str:
    """A margin for a report: ``n/a`` for None, and a margin within :data:`VIOLATION_TOLERANCE` below
    zero (a rate exactly at its limit) as ``0.0000``, not ``-0.0000``, since it is no violation."""
    if margin is None:
        return "n/a"
    value = float(margin)
    if -VIOLATION_TOLERANCE <= value < 0.0:
        value = 0.0
    return f"{value:.{digits}f}"


def cross_track_errors(log: SimulationLog, scenario: Scenario, horizon_s: float = 20.0) -> np.ndarray:
    """Per logged step, the distance (m) from the vehicle's position to the nearest point of the path.

    The path is sampled every control period over ``[0, t_end + horizon_s]`` and the distance is
    taken to that polyline (segment projections); NaN where the run diverged.
    """
    position = np.asarray(log.state[:, :3], float)
    if len(position) == 0:
        return np.zeros(0)
    shape = make_path_shape(scenario.reference)
    period = scenario.simulation.control_period_s
    times = np.arange(0.0, float(log.time[-1]) + horizon_s + period, period)
    path, _ = shape.evaluate_many(times)
    a, b = path[:-1, :3], path[1:, :3]
    seg = b - a
    length2 = np.maximum(np.sum(seg * seg, axis=1), 1e-18)
    out = np.empty(len(position))
    chunk = max(1, 2_000_000 // max(len(a), 1))
    for start in range(0, len(position), chunk):
        p = position[start:start + chunk, None, :]
        s = np.clip(np.sum((p - a[None]) * seg[None], axis=2) / length2[None], 0.0, 1.0)
        nearest = a[None] + s[..., None] * seg[None]
        out[start:start + chunk] = np.sqrt(np.min(np.sum((p - nearest) ** 2, axis=2), axis=1))
    out[~np.all(np.isfinite(position), axis=1)] = np.nan
    return out


def _counted_steps(log: SimulationLog, synthesis: Any, velocity: np.ndarray) -> np.ndarray:
    """Tube-mode steps (tube controllers), else every step from the first one with the
    water-relative surge speed inside the certified speed range (module docstring)."""
    steps = len(log.time)
    if log.controller in TUBE_CONTROLLERS:
        mode = log.signals.get("mode", np.zeros((steps, 1)))[:, 0].round().astype(int)
        return mode > 0
    low = max(synthesis.channel(c).speed_range[0] for c in CHANNEL_ROWS)
    high = min(synthesis.channel(c).speed_range[1] for c in CHANNEL_ROWS)
    inside = (velocity[:, 0] >= low) & (velocity[:, 0] <= high)
    first = int(np.argmax(inside)) if inside.any() else steps
    return np.arange(steps) >= first


def row_kind(label: str) -> str:
    """``state``, ``input``, ``rate`` or ``tube`` for a row label of :data:`ROW_LABELS`."""
    if label == "tube":
        return "tube"
    if label.startswith("rate"):
        return "rate"
    return "input" if label in ("F_x", "delta_r", "delta_s") else "state"


def _row_series(name: str, j: int, rows: tuple[int, ...], synthesis: Any, scenario: Scenario, velocity: np.ndarray,
                command: np.ndarray, rate: np.ndarray, tube_level: np.ndarray | None) -> list[np.ndarray]:
    """Per-step margins of channel ``name`` (``j``-th), one array per row of :data:`ROW_LABELS`:
    the state rows ``rows`` of ``velocity``, the input ``command``, the input ``rate`` per step
    and, with a ``tube_level``, the tube (module docstring)."""
    limits = scenario.actuators.magnitude()
    rate_limits = scenario.actuators.rate_per_step()
    tightening = synthesis.channel(name).tightening
    lo, hi = np.asarray(tightening.state_lower, float), np.asarray(tightening.state_upper, float)
    series: list[np.ndarray] = []
    for k, i in enumerate(rows):
        x = velocity[:, i]
        half = 0.5 * (hi[k] - lo[k])
        series.append(np.minimum(x - lo[k], hi[k] - x) / half)
    series.append(1.0 - np.abs(command[:, _INPUT[name]]) / limits[_INPUT[name]])
    series.append(1.0 - rate[:, _INPUT[name]] / rate_limits[_INPUT[name]])
    if tube_level is not None:
        series.append(1.0 - tube_level[:, j] ** 2)
    return series


def _smallest_margins(name: str, labels: tuple[str, ...], series: list[np.ndarray], counted: np.ndarray,
                      time: np.ndarray, kinds: tuple[str, ...]) -> tuple[dict[str, float | None], float, Any]:
    """The smallest margin of every row over the counted steps (a rate from the second step on; NaN
    counts as :data:`DIVERGED_MARGIN`), and the channel's smallest over ``kinds`` with where it is
    (``None`` when no row of those kinds has a counted step)."""
    steps = len(time)
    row_margins: dict[str, float | None] = {}
    channel_min, channel_worst = np.inf, None
    for label, values in zip(labels, series):
        values = np.where(np.isfinite(values), values, DIVERGED_MARGIN)
        if label.startswith("rate"):
            mask = counted & (np.arange(steps) > 0)
        else:
            mask = counted
        if not mask.any():
            row_margins[label] = None
            continue
        masked = np.where(mask, values, np.inf)
        k = int(np.argmin(masked))
        row_margins[label] = float(masked[k])
        if row_kind(label) in kinds and masked[k] < channel_min:
            channel_min, channel_worst = float(masked[k]), {"channel": name, "row": label, "time_s": float(time[k])}
    return row_margins, channel_min, channel_worst


def run_margins(log: SimulationLog, scenario: Scenario, synthesis: Any,
                certified: dict[str, float] | None = None, kinds: tuple[str, ...] = ROW_KINDS) -> dict[str, Any]:
    """Margins of one run (module docstring).

    Parameters
    ----------
    log
        The run.
    scenario
        The scenario it ran (true current, actuator limits, tracking phase start, path).
    synthesis
        The design the controller used (state boxes; the tube controllers' ``tube_level`` is
        relative to its tubes).
    certified
        Certified fraction per channel; a channel with fraction 0 is reported but not counted in
        ``margin``. Default: every channel counts.
    kinds
        The row kinds (:data:`ROW_KINDS`) that count in ``margin`` and ``worst`` (the search's
        objective); every row is reported in ``channels`` either way.

    Returns
    -------
    dict
        ``margin`` (smallest over the counted channels and kinds; ``None`` without counted steps),
        ``violation`` (``−margin`` when below ``−``:data:`VIOLATION_TOLERANCE`, else 0), ``worst``
        (channel, row, time of the smallest margin),
        ``channels`` (per channel ``margin`` and per-row ``rows``), ``counted_steps``,
        ``counted_from_s`` (first counted step), ``cross_track_max_m`` (``t ≥`` tracking phase
        start) and ``cross_track_max_all_m``, ``diverged``.
    """
    finite = np.all(np.isfinite(log.state), axis=1)
    velocity = water_relative_velocity(log, scenario) if finite.all() else np.where(
        finite[:, None], water_relative_velocity_safe(log, scenario, finite), np.nan)
    counted = _counted_steps(log, synthesis, velocity)
    command = log.signals.get("unsaturated_actuation", log.actuation)
    rate = np.vstack([np.zeros((1, 3)), np.abs(np.diff(log.actuation, axis=0))])
    tube_level = log.signals.get("tube_level") if log.controller in TUBE_CONTROLLERS else None
    channels: dict[str, Any] = {}
    overall, worst = np.inf, None
    time = np.asarray(log.time, float)
    for j, (name, rows) in enumerate(CHANNEL_ROWS.items()):
        series = _row_series(name, j, rows, synthesis, scenario, velocity, command, rate, tube_level)
        labels = ROW_LABELS[name][:len(series)]
        row_margins, channel_min, channel_worst = _smallest_margins(name, labels, series, counted, time, kinds)
        counts = bool(certified is None or certified.get(name, 1.0) > 0.0)
        channels[name] = {"margin": None if channel_worst is None else channel_min, "rows": row_margins,
                          "counted": counts}
        if counts and channel_worst is not None and channel_min < overall:
            overall, worst = channel_min, channel_worst
    diverged = bool(not finite.all())
    margin = None if worst is None else float(overall)
    if diverged:
        first = float(time[int(np.argmin(finite))])
        margin = DIVERGED_MARGIN if margin is None else min(margin, DIVERGED_MARGIN)
        worst = {"channel": "all", "row": "diverged", "time_s": first}
    cross = cross_track_errors(log, scenario)
    tracking = time >= scenario.simulation.tracking_phase_start_s - 1e-9
    first_counted = float(time[int(np.argmax(counted))]) if counted.any() else None
    return {
        "margin": margin,
        "violation": None if margin is None else (float(-margin) if margin < -VIOLATION_TOLERANCE else 0.0),
        "worst": worst,
        "channels": channels,
        "counted_steps": int(counted.sum()),
        "counted_from_s": first_counted,
        "cross_track_max_m": _nanmax(cross[tracking]),
        "cross_track_max_all_m": _nanmax(cross),
        "diverged": diverged,
    }


def _nanmax(values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else None


def water_relative_velocity_safe(log: SimulationLog, scenario: Scenario, finite: np.ndarray) -> np.ndarray:
    """:func:`auv_drake.metrics_signals.water_relative_velocity` on the finite rows of a diverged run
    (NaN elsewhere)."""
    out = np.full((len(log.time), 5), np.nan)
    state = np.where(finite[:, None], log.state, 0.0)
    clean = SimulationLog(log.controller, log.scenario, log.time, state, log.actuation, log.reference_pose,
                          log.reference_velocity, log.disturbance)
    out[finite] = water_relative_velocity(clean, scenario)[finite]
    return out
