"""Speed cells and searched state boxes of the heading and depth certificates (``docs/design.md`` §11.1, §14).

:func:`speed_cell_ranges` splits the heading/depth speed schedule into overlapping cells;
:func:`design_cells_and_boxes` chooses the number of cells and the state boxes the scenario leaves
unset (trial certificates on the slowest cell); :func:`cell_tubes` certifies heading and depth once
per cell of the chosen layout.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from auv_drake.model.vehicle import VehicleParameters
from auv_drake.scenario import Scenario, scheduled_speed_range
from auv_drake.synthesis.channel_synthesis import CertifiedFractionWarning, synthesize_channel
from auv_drake.synthesis.results import ChannelTube, SpeedCell, SynthesisError

__all__ = ["speed_cell_ranges", "design_cells_and_boxes", "cell_tubes", "CellError"]


def speed_cell_ranges(scenario: Scenario, surge_tube: float, count: int | None = None) -> list[tuple[float, float]]:
    """``count`` overlapping cells of the heading/depth schedule (``docs/design.md`` §11.1).

    ``[a, b]`` = :func:`~auv_drake.scenario.scheduled_speed_range` is split at the geometric points
    ``c_i = a (b/a)^{i/n}`` (equal speed *ratios*: the fins' authority goes with ``u²``, so the slow
    cells, the hardest, are the narrow ones), and each cell is widened by half the overlap
    ``2 t_u + m`` on its inner sides (``t_u`` = ``surge_tube``, the surge tube's speed support;
    ``m`` = ``speed_cell_margin_m_s``): neighbours overlap by ``2 t_u + m``, so the surge nominal
    windows ``[lo + t_u, hi − t_u]`` of neighbouring cells overlap by ``m``. ``count`` defaults to
    ``synthesis.speed_cells`` (one cell when unset).

    Raises
    ------
    SynthesisError
        When a cell would be no wider than the overlap: neighbouring cells would coincide.
    """
    cfg = scenario.synthesis
    n = int(count if count is not None else (cfg.speed_cells or 1))
    a, b = scheduled_speed_range(scenario)
    if n <= 1:
        return [(a, b)]
    overlap = 2.0 * surge_tube + float(cfg.speed_cell_margin_m_s)
    cuts = a * (b / a) ** (np.arange(n + 1) / n)
    if float(np.min(np.diff(cuts))) <= 0.5 * overlap:
        raise SynthesisError(f"synthesis.speed_cells: {n} cells of the schedule {a:.4g}-{b:.4g} m/s would be no wider "
                             f"than the overlap of neighbouring cells, {overlap:.4g} m/s (twice the surge tube "
                             f"{surge_tube:.4g} m/s plus synthesis.speed_cell_margin_m_s); use fewer cells")
    half = 0.5 * overlap
    return [(float(a) if i == 0 else float(cuts[i] - half), float(b) if i == n - 1 else float(cuts[i + 1] + half))
            for i in range(n)]


def design_cells_and_boxes(vehicle: VehicleParameters, scenario: Scenario, speed_change: float,
                           surge_tube: float, whole: dict[str, ChannelTube],
                           trials: dict[tuple[str, tuple[float, float], tuple[float, float]], ChannelTube]
                           ) -> tuple[Scenario, int]:
    """The speed cells and the heading/depth state boxes the scenario leaves unset (``docs/design.md`` §14).

    Nothing to choose when one certificate over the whole schedule carries the whole bound in
    heading and depth. Otherwise, for one cell, two, … up to ``speed_cells_max`` (or only the
    scenario's ``speed_cells``): for every channel short of the whole bound, its state box is tried
    at each of ``state_box_scales`` times the largest box (``<channel>_state_box``), largest first,
    on the *slowest* cell of the layout — the hardest, as the fins' force goes with ``u²``. The
    channel takes the largest box that carries the whole bound there, else the one that carries
    most. A smaller box shrinks the LDI and the ``δ_CD h(x̄)`` part of the bound, so it certifies
    more, but it leaves the nominal less room to turn (the sway row binds first in a turn: the
    steady turn needs ``|v̄|`` in proportion to ``r̄``), and more cells narrow each cell's LDI, so
    they certify a larger box. The layouts are ranked by the slowest cell's fraction, then by the
    box (the smallest scale over the channels), then by fewer cells: once a layout carries the
    whole bound, a further cell is tried only with the boxes larger than its own, and the search
    stops at the first cell count that buys no larger box, at the largest box, or (short of the
    whole bound) when one more cell lifts the fraction by less than ``speed_cell_min_gain``. Each
    trial certifies one channel on one cell, searched around the whole schedule's ``λ``.

    ``trials`` collects every trial's tube by ``(channel, box, cell)``, for the caller to reuse.
    Returns the scenario with ``<channel>_state_max`` set where it was searched, and the count.
    """
    cfg = scenario.synthesis
    short = [name for name in ("heading", "depth") if whole[name].certified_fraction < 1.0]
    fixed_count = cfg.speed_cells
    if not short:
        return scenario, int(fixed_count or 1)
    counts = range(1, int(cfg.speed_cells_max) + 1) if fixed_count is None else (int(fixed_count),)
    scales = sorted(cfg.state_box_scales, reverse=True)
    # best layout: (fraction of the slowest cell, smallest box scale, count, boxes)
    best: tuple[float, float, int, dict[str, tuple[float, ...] | None]] | None = None
    for count in counts:
        try:
            slowest = speed_cell_ranges(scenario, surge_tube, count)[0]
        except SynthesisError:
            break
        carried = best is not None and best[0] >= 1.0
        boxes: dict[str, tuple[float, ...] | None] = {}
        fraction_min, scale_min = 1.0, scales[0]
        for name in short:
            field_name = f"{name}_state_max"
            largest = np.asarray(cfg.state_box(name))
            if getattr(cfg, field_name) is not None:
                candidates: list[tuple[float, tuple[float, ...] | None]] = [(scales[0], None)]
            else:
                candidates = [(scale, tuple(float(b) for b in scale * largest)) for scale in scales
                              if not carried or scale > best[1] + 1e-9]  # a carried layout: larger boxes only
            choice: tuple[float, float, tuple[float, ...] | None] = (-1.0, 0.0, None)
            for scale, box in candidates:
                fraction = _trial_fraction(vehicle, scenario, name, box, count, slowest, speed_change,
                                           whole, trials)
                if fraction > choice[0] + 1e-3:
                    choice = (fraction, scale, box)
                if fraction >= 1.0:
                    break
            boxes[name] = choice[2]
            fraction_min, scale_min = min(fraction_min, choice[0]), min(scale_min, choice[1])
        layout = (fraction_min, scale_min, count, boxes)
        improved = best is None or fraction_min > best[0] + 1e-3 or (
            fraction_min >= best[0] - 1e-3 and scale_min > best[1] + 1e-9)
        gain = fraction_min - best[0] if best is not None else 1.0
        if improved:
            best = layout
        if best[0] >= 1.0 and (best[1] >= scales[0] or (carried and not improved)):
            break  # the whole bound at the largest box, or one more cell buys no larger box
        if best[0] < 1.0 and count > 2 and gain < cfg.speed_cell_min_gain:
            break  # short of the whole bound, and one more cell buys too little
    if best is None:
        return scenario, int(fixed_count or 1)
    _, _, count, boxes = best
    chosen = {f"{name}_state_max": box for name, box in boxes.items() if box is not None}
    if chosen:
        scenario = scenario.replace(synthesis=replace(cfg, **chosen))
    return scenario, count


def _trial_fraction(vehicle: VehicleParameters, scenario: Scenario, name: str, box: tuple[float, ...] | None,
                    count: int, cell: tuple[float, float], speed_change: float, whole: dict[str, ChannelTube],
                    trials: dict[tuple[str, tuple[float, float], tuple[float, float]], ChannelTube]) -> float:
    """The certified fraction of channel ``name`` with state box ``box`` (``None``: the scenario's) on ``cell``."""
    cfg = scenario.synthesis
    trial = scenario if box is None else scenario.replace(synthesis=replace(cfg, **{f"{name}_state_max": box}))
    if count == 1 and trial.synthesis.state_box(name) == cfg.state_box(name):
        return whole[name].certified_fraction  # this very certificate is the whole schedule's
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CertifiedFractionWarning)
            tube, _ = synthesize_channel(vehicle, trial, name, speed_change, cell, hint=whole[name])
    except SynthesisError:
        return 0.0
    trials[(name, trial.synthesis.state_box(name), cell)] = tube
    return tube.certified_fraction


class CellError(Exception):
    """A speed cell's channel has no tube (:func:`cell_tubes`)."""

    def __init__(self, channel: str, error: SynthesisError) -> None:
        super().__init__(str(error))
        self.channel, self.error = channel, error


def cell_tubes(vehicle: VehicleParameters, scenario: Scenario, speed_change: float, surge_tube: float, count: int,
               whole: dict[str, ChannelTube], hints: dict[str, ChannelTube],
               trials: dict[tuple[str, tuple[float, float], tuple[float, float]], ChannelTube]) -> list[SpeedCell]:
    """Heading and depth per speed cell; a channel whose whole-schedule certificate carries the whole
    bound keeps it in every cell, the search's trials are reused. Raises :class:`CellError`."""
    cells = []
    for cell_range in speed_cell_ranges(scenario, surge_tube, count):
        tubes: dict[str, ChannelTube] = {}
        for name in ("heading", "depth"):
            if whole[name].certified_fraction >= 1.0:
                tubes[name] = whole[name]  # holds over every cell of its schedule
                continue
            tube = trials.get((name, scenario.synthesis.state_box(name), cell_range))
            if tube is None:
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", CertifiedFractionWarning)
                        tube = synthesize_channel(vehicle, scenario, name, speed_change, cell_range,
                                                  hint=hints[name])[0]
                except SynthesisError as error:
                    raise CellError(name, SynthesisError(
                        f"speed cell {cell_range[0]:.4g}-{cell_range[1]:.4g} m/s: {error}")) from error
            tubes[name] = tube
        cells.append(SpeedCell(cell_range, tubes["heading"], tubes["depth"]))
    return cells
