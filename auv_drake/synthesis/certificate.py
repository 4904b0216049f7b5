"""A-posteriori check of the certificate's preconditions from a stored result (``docs/design.md`` §11).

:func:`verify_channel` re-derives, from the numbers of a :class:`~auv_drake.synthesis.results.ChannelTube`
and the scenario alone (no solver):

1. **eq. (31)** at every LDI vertex (vertex form) or at the centre with the corrected decay
   ``λ₀ = λ − 2L‖P‖/α_min(P)`` (Lipschitz form), with the certified disturbance columns;
2. **the additive bound covers the nominal box**: the bound recomputed over
   ``nominal_box_lower/upper`` and ``nominal_input_max`` (times the certified fraction) is within
   the certified per-row bound;
3. **every mode's nominal box lies in the covered box**: the rigid tightened box (eq. 11), and the
   flexible boxes ``X ⊖ s_k Ω`` for the table's levels ``s_1 … s_N`` (eq. 38) — clipped to the
   nominal box when the online side clips (``clipped``), raw otherwise.

:func:`verify_synthesis` adds the cross-channel precondition: the surge nominal box widened by the
surge tube lies in the heading and depth ``speed_range``; with speed cells it checks every cell's
certificates (over the cell's range) and that neighbouring surge windows overlap. Each function returns the list of
violations (empty: the preconditions hold); a test deliberately breaks each one.
"""

from __future__ import annotations

import numpy as np

from auv_drake.model.channels import CHANNELS
from auv_drake.model.vehicle import VehicleParameters, load_vehicle
from auv_drake.scenario import Scenario
from auv_drake.synthesis.channel_setup import channel_setup
from auv_drake.synthesis.lmi import verify_rpi
from auv_drake.synthesis.mismatch import additive_bound, current_bound, ldi_vertices
from auv_drake.synthesis.results import ChannelTube, TubeSynthesis

__all__ = ["verify_channel", "verify_synthesis"]

_TOL = 1e-9


def verify_channel(tube: ChannelTube, scenario: Scenario, vehicle: VehicleParameters | None = None, *,
                   clipped: bool = True) -> list[str]:
    """Violations of the certificate of one channel (module docstring, checks 1–3).

    Parameters
    ----------
    tube
        The stored result.
    scenario
        The scenario it was synthesised for.
    vehicle
        Vehicle data (default: the scenario's).
    clipped
        Whether the online state rows are clipped to the nominal box (rigid:
        :meth:`ChannelTube.rigid_state_bounds`, flexible: :meth:`ChannelTube.flexible_state_bounds`);
        then the clipped boxes must be non-empty, else every raw box must lie inside the nominal box.
    """
    vehicle = vehicle or load_vehicle(scenario.vehicle.data)
    name = tube.channel
    # heading and depth are checked over the schedule they were certified for (a speed cell or all of it)
    schedule = None if name == "surge" else (float(tube.speed_range[0]), float(tube.speed_range[1]))
    setup = channel_setup(vehicle, scenario, name, schedule)
    problems: list[str] = []
    # 1. eq. (31)
    A, B = ldi_vertices(setup, setup.state_lower, setup.state_upper)
    b_w = setup.model.mass_inverse @ tube.disturbance_matrix()
    if tube.form == "vertex":
        ok, worst = verify_rpi(A, B, b_w, tube.P, tube.K, tube.decay, tube.mu_components, inflation=0.0)
    else:
        ok, worst = verify_rpi([np.mean(A, axis=0)], [np.mean(B, axis=0)], b_w, tube.P, tube.K, tube.lambda_,
                               tube.mu_components, inflation=0.0)
        ok = ok and 0.0 < tube.decay < tube.lambda_
    if not ok:
        problems.append(f"{name}: eq. (31) fails a posteriori (largest normalised eigenvalue {worst:.2e})")
    # 2. the additive bound over the nominal box
    lo, hi = np.asarray(tube.nominal_box_lower, float), np.asarray(tube.nominal_box_upper, float)
    if lo.size != setup.n or np.any(lo > hi):
        return problems + [f"{name}: no nominal box recorded"]
    bound = additive_bound(vehicle, scenario, setup, lo, hi, tube.nominal_input_max, tube.schedule_speed_change,
                           current_bound(vehicle, scenario, setup)).scaled(tube.certified_fraction)
    excess = bound.total - np.asarray(tube.disturbance_bound, float)
    if np.any(excess > _TOL * np.maximum(1.0, np.abs(bound.total))):
        problems.append(f"{name}: the additive bound over the nominal box {lo} .. {hi} is {bound.total}, above the "
                        f"certified {tube.disturbance_bound} (δ_CD h part {bound.parts['delta_h_nominal']})")
    # 3. every mode's box inside the covered box
    t = tube.tightening
    r_lo, r_hi = tube.rigid_state_bounds() if clipped else (t.state_lower_tightened, t.state_upper_tightened)
    if np.any(r_lo < lo - _TOL) or np.any(r_hi > hi + _TOL) or np.any(r_lo > r_hi):
        problems.append(f"{name}: rigid tightened box {r_lo} .. {r_hi} not inside the nominal box {lo} .. {hi}"
                        + ("" if clipped else " (unclipped)"))
    if t.input_max_tightened > tube.nominal_input_max * (1 + _TOL):
        problems.append(f"{name}: rigid input bound {t.input_max_tightened:.4g} above the covered "
                        f"{tube.nominal_input_max:.4g}")
    c = np.asarray(t.state_tube, float)
    for k, s in enumerate(np.asarray(tube.tube_table.s, float)[1:], start=1):
        if clipped:
            f_lo, f_hi = tube.flexible_state_bounds(float(s))
        else:
            f_lo, f_hi = t.state_lower + c * s, t.state_upper - c * s
        if np.any(f_lo < lo - _TOL) or np.any(f_hi > hi + _TOL) or np.any(f_lo > f_hi):
            problems.append(f"{name}: flexible box at s_{k} = {s:.3g} ({f_lo} .. {f_hi}) not covered by the bound's "
                            f"nominal box {lo} .. {hi}")
            break
    return problems


def designed_scenario(result: TubeSynthesis, scenario: Scenario) -> Scenario:
    """``scenario`` with the state boxes the synthesis chose for it (``docs/design.md`` §14): the
    scenario the stored certificates were computed for, so that they can be re-derived."""
    import dataclasses

    from auv_drake.synthesis.mission import resolve_design

    scenario = resolve_design(scenario)
    boxes = {f"{name}_state_max": tuple(float(b) for b in result.channel(name).tightening.state_upper)
             for name in ("heading", "depth")}
    return scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, **boxes))


def verify_synthesis(result: TubeSynthesis, scenario: Scenario, *, clipped: bool = True) -> list[str]:
    """:func:`verify_channel` for every channel plus the speed-range precondition (``docs/design.md`` §11, 2),
    against the scenario with the state boxes the synthesis chose (:func:`designed_scenario`)."""
    scenario = designed_scenario(result, scenario)
    vehicle = load_vehicle(scenario.vehicle.data)
    problems = [p for n in CHANNELS for p in verify_channel(result.channel(n), scenario, vehicle,
                                                            clipped=clipped)]
    surge = result.surge
    t_u = float(surge.tightening.state_tube[0])
    speeds = (float(surge.nominal_box_lower[0]) - t_u, float(surge.nominal_box_upper[0]) + t_u)
    for name in ("heading", "depth"):
        lo, hi = result.channel(name).speed_range
        if speeds[0] < lo - _TOL or speeds[1] > hi + _TOL:
            problems.append(f"{name}: speed range [{lo:g}, {hi:g}] m/s does not contain the surge nominal box "
                            f"with the surge tube [{speeds[0]:.4g}, {speeds[1]:.4g}] m/s")
    # speed cells: each cell's certificates, and neighbouring surge windows [lo + t_u, hi − t_u] overlap
    for i, cell in enumerate(result.speed_cells):
        where = f"speed cell {i} ({cell.speed_range[0]:.4g}-{cell.speed_range[1]:.4g} m/s)"
        for name in ("heading", "depth"):
            problems += [f"{where}: {p}" for p in verify_channel(cell.channel(name), scenario, vehicle,
                                                                 clipped=clipped)]
        if i + 1 < len(result.speed_cells):
            upper = cell.speed_range[1] - t_u
            lower = result.speed_cells[i + 1].speed_range[0] + t_u
            if lower > upper + _TOL:
                problems.append(f"{where}: its surge window ends at {upper:.4g} m/s, below the start of the next "
                                f"cell's window {lower:.4g} m/s: the controller cannot switch cells")
    return problems
