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
    at each of ``state_box_scales`` times the largest box (``<channel>_state_box``; a smaller box
    shrinks the LDI and the ``δ_CD h(x̄)`` part of the bound but leaves less room for the nominal
    and the tube, so the fraction has an interior optimum) on the *slowest* cell of the layout —
    the hardest, as the fins' force goes with ``u²``. The first layout whose slowest cell carries
    the whole bound is kept, else the one that carries most (the fewer cells, the larger box on a
    tie); the search stops when one more cell lifts the slowest cell's fraction by less than
    ``speed_cell_min_gain``. Each trial certifies one channel on one cell, searched around the whole
    schedule's ``λ``; the box the previous layout chose is tried first.

    ``trials`` collects every trial's tube by ``(channel, box, cell)``, for the caller to reuse.
    Returns the scenario with ``<channel>_state_max`` set where it was searched, and the count.
    """
    cfg = scenario.synthesis
    short = [name for name in ("heading", "depth") if whole[name].certified_fraction < 1.0]
    fixed_count = cfg.speed_cells
    if not short:
        return scenario, int(fixed_count or 1)
    counts = range(1, int(cfg.speed_cells_max) + 1) if fixed_count is None else (int(fixed_count),)
    best: tuple[float, int, dict[str, tuple[float, ...] | None]] | None = None
    previous_boxes: dict[str, tuple[float, ...] | None] = {}
    for count in counts:
        try:
            slowest = speed_cell_ranges(scenario, surge_tube, count)[0]
        except SynthesisError:
            break
        boxes: dict[str, tuple[float, ...] | None] = {}
        score = 1.0
        for name in short:
            field_name = f"{name}_state_max"
            searched = getattr(cfg, field_name) is None
            largest = np.asarray(cfg.state_box(name))
            boxes_tried: list[tuple[float, ...] | None] = (
                [tuple(float(b) for b in scale * largest) for scale in sorted(cfg.state_box_scales, reverse=True)]
                if searched else [None])
            if name in previous_boxes and previous_boxes[name] in boxes_tried:  # the previous choice first
                boxes_tried.remove(previous_boxes[name])
                boxes_tried.insert(0, previous_boxes[name])
            best_box: tuple[float, tuple[float, ...] | None] = (-1.0, None)
            for box in boxes_tried:
                trial = scenario if box is None else scenario.replace(synthesis=replace(cfg, **{field_name: box}))
                if count == 1 and (box is None or trial.synthesis.state_box(name) == cfg.state_box(name)):
                    fraction = whole[name].certified_fraction  # this very certificate is the whole schedule's
                else:
                    try:
                        with warnings.catch_warnings():
                            warnings.simplefilter("ignore", CertifiedFractionWarning)
                            tube, _ = synthesize_channel(vehicle, trial, name, speed_change, slowest,
                                                         hint=whole[name])
                        trials[(name, trial.synthesis.state_box(name), slowest)] = tube
                        fraction = tube.certified_fraction
                    except SynthesisError:
                        fraction = 0.0
                if fraction > best_box[0] + 1e-3:
                    best_box = (fraction, box)
                if fraction >= 1.0:
                    break
            boxes[name] = best_box[1]
            score = min(score, best_box[0])
        previous_boxes = boxes
        gain = score - best[0] if best is not None else 1.0
        if best is None or score > best[0] + 1e-3:
            best = (score, count, boxes)
        if score >= 1.0 or (count > 2 and gain < cfg.speed_cell_min_gain):
            break  # whole bound carried, or one more cell buys too little
    if best is None:
        return scenario, int(fixed_count or 1)
    _, count, boxes = best
    chosen = {f"{name}_state_max": box for name, box in boxes.items() if box is not None}
    if chosen:
        scenario = scenario.replace(synthesis=replace(cfg, **chosen))
    return scenario, count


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
