"""Offline tube synthesis for the three channels (paper Algorithm 1, ``docs/design.md`` §8): the entry point.

``synthesize(scenario)`` runs, per channel (surge first: its tube bounds the surge-speed residual
the heading and depth schedules see):

1. the LDI vertices and the additive mismatch bound (:mod:`auv_drake.synthesis.mismatch`);
2. for each LMI form (``vertex``, ``lipschitz``) a search over ``λ`` (log grid, then golden-section
   refinement) minimising the largest tightening normalised by the room left after the nominal's
   need (state, input and rate rows), then the better certifying form;
3. at the chosen ``λ`` a fixed point: the additive bound over the tightened nominal box ↔ the tube,
   and the sampled-data hold error ``ē`` ↔ the tube (:mod:`auv_drake.synthesis.lmi`);
4. the certified fraction (``docs/design.md`` §8.3): if the tube does not fit, mode ``strict`` raises
   :class:`SynthesisError`; mode ``auto`` finds the largest fraction of the bound that fits (the
   tube scales linearly with it at fixed nominal box; a safeguarded secant/bisection handles the
   box dependence) and warns;
5. tightened constraints (eq. 11), terminal set (eqs. 35–37), flexible tube tables (eqs. 38–39);
6. with ``synthesis.speed_cells > 1``, heading and depth once more per speed cell
   (:func:`speed_cell_ranges`, ``docs/design.md`` §11.1).

Results are cached per scenario (:mod:`auv_drake.synthesis.cache`).

The steps live in :mod:`~auv_drake.synthesis.channel_search` (steps 1–4),
:mod:`~auv_drake.synthesis.channel_synthesis` (step 5, and one channel end to end:
:func:`synthesize_channel`), :mod:`~auv_drake.synthesis.speed_cell_design` (step 6:
:func:`speed_cell_ranges`) and :mod:`~auv_drake.synthesis.binding` (the row that binds a
certificate). This module is the package's entry point: it re-exports :func:`synthesize_channel`,
:func:`speed_cell_ranges`, :class:`SynthesisError`, :class:`CertifiedFractionWarning` and
:class:`SpeedRangeWarning` from there.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace
from typing import Any

import numpy as np

from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import Scenario, design_uncertainty
from auv_drake.synthesis.channel_synthesis import CertifiedFractionWarning, SpeedRangeWarning, synthesize_channel
from auv_drake.synthesis.results import ChannelTube, SpeedCell, SynthesisError, TubeSynthesis
from auv_drake.synthesis.speed_cell_design import CellError, cell_tubes, design_cells_and_boxes, speed_cell_ranges

__all__ = ["synthesize", "synthesize_channel", "SynthesisError", "CertifiedFractionWarning", "SpeedRangeWarning",
           "SYNTHESIS_VERSION", "speed_cell_ranges"]

SYNTHESIS_VERSION = "2"
"""Bumped when the method changes, so cached results are recomputed."""


class PaperTubeWarning(UserWarning):
    """The paper's flexible-tube constants are not covered by any certificate.

    No longer emitted on every synthesis: no controller runs the paper's table (``tube_table``
    holds the certified values, ``paper_tube_table`` is flagged ``certified = False``), and
    ``summary.md`` states how far the paper's constants are from the certificate.
    """


def synthesize(scenario: Scenario, *, use_cache: bool = True) -> TubeSynthesis:
    """Offline synthesis of all three channels for ``scenario`` (paper Algorithm 1).

    Parameters
    ----------
    scenario
        The experiment; reads ``vehicle``, ``actuators``, ``disturbance``, ``synthesis``,
        ``controllers`` and ``simulation``.
    use_cache
        Load/store the result under the cache directory (``$AUV_DRAKE_CACHE_DIR`` or
        ``~/.cache/auv_drake``), keyed by a hash of those sections.

    Returns
    -------
    TubeSynthesis
        Frozen per-channel results; ``wall_time_s`` is the time this call took.

    Raises
    ------
    SynthesisError
        A channel cannot be certified as asked (message names the channel).
    """
    from auv_drake.synthesis.cache import cache_key, load_cached, store_cached
    from auv_drake.synthesis.mission import resolve_design

    start = time.perf_counter()
    scenario = resolve_design(scenario)
    requested = scenario
    key = cache_key(scenario)
    if use_cache:
        cached = load_cached(key)
        if cached is not None:
            for name, frac in cached.certified_fractions().items():
                if frac < 1.0:
                    warnings.warn(f"{name}: only {frac:.3f} of the computed mismatch bound is certified "
                                  "(cached result)", CertifiedFractionWarning, stacklevel=2)
            return _with_time(cached, time.perf_counter() - start, True)
    try:
        result = _synthesize_mission(scenario, requested, key, start)
    except SynthesisError as error:
        raise SynthesisError(f"{error} [{_mission_context(requested)}]") from error
    if use_cache:
        store_cached(result)
    return result


def _mission_context(scenario: Scenario) -> str:
    """The mission in the user's terms, for a refusal: the path's through-water speeds, the current,
    the design uncertainty and the disturbance scale."""
    from auv_drake.synthesis.mission import through_water_speeds

    speeds = through_water_speeds(scenario)
    current = float(np.linalg.norm(scenario.disturbance.current_velocity_m_s))
    return (f"mission {scenario.name!r}: the path needs {speeds.min():.3g}-{speeds.max():.3g} m/s through the water "
            f"in a {current:.3g} m/s current, design uncertainty delta_CD = +-{design_uncertainty(scenario):g}, "
            f"disturbance scale {scenario.disturbance.scale:g}, water track "
            f"{'on' if scenario.estimator.water_track else 'off'}")


def _synthesize_mission(scenario: Scenario, requested: Scenario, key: str, start: float) -> TubeSynthesis:
    """:func:`synthesize` without the cache: surge, heading and depth, the speed cells and state boxes."""
    vehicle = load_vehicle(scenario.vehicle.data)
    surge, surge_zdot = synthesize_channel(vehicle, scenario, "surge")
    cfg = scenario.synthesis
    period = scenario.simulation.control_period_s
    if cfg.speed_hold == "held":
        speed_change = period * cfg.surge_accel_max
    else:
        speed_change = period * surge_zdot
    surge_tube = float(surge.tightening.state_tube[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CertifiedFractionWarning)  # the fractions of the final design warn
        whole = {name: synthesize_channel(vehicle, scenario, name, speed_change)[0] for name in ("heading", "depth")}
        hints = dict(whole)
        trials: dict[tuple[str, tuple[float, float], tuple[float, float]], ChannelTube] = {}
        designed, count = design_cells_and_boxes(vehicle, scenario, speed_change, surge_tube, whole, trials)
        for name in ("heading", "depth"):  # the whole schedule again where the search chose another box
            if designed.synthesis.state_box(name) != scenario.synthesis.state_box(name):
                try:
                    whole[name] = synthesize_channel(vehicle, designed, name, speed_change, hint=whole[name])[0]
                except SynthesisError:
                    if count == 1:
                        raise
    largest = scenario
    scenario = designed
    cells: list[SpeedCell] = []
    while count > 1:
        try:
            cells = cell_tubes(vehicle, scenario, speed_change, surge_tube, count, whole, hints, trials)
            break
        except CellError as error:
            # a cell the searched box leaves no tube in: that channel keeps its largest box
            name = error.channel
            if scenario.synthesis.state_box(name) == largest.synthesis.state_box(name):
                raise error.error from None
            field_name = f"{name}_state_max"
            scenario = scenario.replace(synthesis=replace(scenario.synthesis,
                                                          **{field_name: getattr(largest.synthesis, field_name)}))
            whole[name] = hints[name]
    cfg = scenario.synthesis
    heading, depth = whole["heading"], whole["depth"]
    for tube in (heading, depth) if count <= 1 else [c.channel(n) for c in cells for n in ("heading", "depth")]:
        if tube.certified_fraction < 1.0:
            where = tube.channel if count <= 1 else (f"{tube.channel} (speed cell {tube.speed_range[0]:.4g}-"
                                                     f"{tube.speed_range[1]:.4g} m/s)")
            warnings.warn(f"{where}: only {tube.certified_fraction:.3f} of the computed mismatch bound (bound scale "
                          f"{cfg.bound_scale:g}) is certified; the tube carries that fraction (mode auto)",
                          CertifiedFractionWarning, stacklevel=2)
    design = _design_record(requested, scenario, count)
    return TubeSynthesis(surge, heading, depth, key, time.perf_counter() - start, False, tuple(cells), design)


def _design_record(requested: Scenario, designed: Scenario, count: int) -> dict[str, Any]:
    """How the design followed from the mission, as plain data (:attr:`TubeSynthesis.design`)."""
    from auv_drake.synthesis.mission import design_choices, mission_feasibility

    choices = [choice.to_dict() for choice in design_choices(requested)]
    asked, chosen = requested.synthesis, designed.synthesis
    choices.append({"field": "synthesis.speed_cells", "value": int(count), "derived": asked.speed_cells is None,
                    "reason": "with the boxes: the largest box whose slowest cell carries the whole bound, "
                              "fewer cells on a tie (docs/design.md section 14)"
                    if asked.speed_cells is None else "override"})
    for name in ("heading", "depth"):
        field_name = f"{name}_state_max"
        searched = getattr(asked, field_name) is None
        choices.append({"field": f"synthesis.{field_name}", "value": list(chosen.state_box(name)), "derived": searched,
                        "reason": "the largest box among synthesis.state_box_scales x the largest that carries the "
                                  "whole bound, else the one that certifies most"
                        if searched else "override"})
    return {"choices": choices, "feasibility": [issue.to_dict() for issue in mission_feasibility(designed)]}


def _with_time(result: TubeSynthesis, wall: float, cached: bool) -> TubeSynthesis:
    return replace(result, wall_time_s=wall, from_cache=cached)
