"""One channel's tube synthesis end to end (paper Algorithm 1 for one channel, ``docs/design.md`` §8).

:func:`synthesize_channel` searches the LMI forms and ``λ``
(:class:`~auv_drake.synthesis.channel_search.ChannelSearch`), takes the certified fraction of the
bound, then builds the tightened constraints (eq. 11), the terminal set (eqs. 35–37), the flexible
tube tables (eqs. 38–39) and the nominal box into a :class:`~auv_drake.synthesis.results.ChannelTube`.
The warnings it emits are defined here.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from auv_drake.model.channels import CHANNEL_STATES
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.scenario import Scenario, scheduled_speed_range
from auv_drake.synthesis.binding import binding_row
from auv_drake.synthesis.channel_search import ChannelEvaluation, ChannelSearch, certified_decay
from auv_drake.synthesis.channel_setup import ChannelSetup
from auv_drake.synthesis.flexible import certified_table, paper_table
from auv_drake.synthesis.lmi import VERIFY_INFLATION
from auv_drake.synthesis.mismatch import ldi_vertices
from auv_drake.synthesis.results import ChannelTube, SynthesisError, TerminalSet, Tightening
from auv_drake.synthesis.terminal import solve_terminal

__all__ = ["synthesize_channel", "path_speed_range", "CertifiedFractionWarning", "SpeedRangeWarning"]


class CertifiedFractionWarning(UserWarning):
    """Mode ``auto`` certified only a fraction of the computed mismatch bound for a channel."""


class SpeedRangeWarning(UserWarning):
    """The surge nominal box (speed range minus the surge tube) does not contain the path speed."""


def path_speed_range(scenario: Scenario) -> tuple[float, float]:
    """``synthesis.path_speed``, or the range of the speeds through the water the path needs in the
    mission's current over the run, up to the guidance's surge cap
    (:func:`auv_drake.synthesis.mission.flyable_speeds`)."""
    cfg = scenario.synthesis
    if len(cfg.path_speed) == 2:
        return float(cfg.path_speed[0]), float(cfg.path_speed[1])
    if len(cfg.path_speed) not in (0, 2):
        raise SynthesisError(f"surge: synthesis.path_speed needs two speeds (low, high), got {cfg.path_speed}")
    from auv_drake.synthesis.mission import flyable_speeds, through_water_speeds

    speeds = flyable_speeds(scenario, through_water_speeds(scenario))
    return float(np.min(speeds)), float(np.max(speeds))


def _nominal_box(setup: ChannelSetup, scenario: Scenario, ev: ChannelEvaluation) -> tuple[np.ndarray, np.ndarray]:
    """The box the nominal must keep in every tube mode (``ChannelTube.nominal_box_*``).

    Heading, depth: the box ``N`` the additive bound was computed over. Surge: ``N`` intersected
    with ``[speed_min + t_u, speed_max − t_u]`` so that the measured speed ``x̄ + z`` stays in the
    heading/depth scheduling range (precondition 2 of ``docs/design.md`` §11 by construction). An
    empty window is a :class:`SynthesisError`; a window without ``path_speed`` is one in mode
    ``strict`` and a :class:`SpeedRangeWarning` in mode ``auto``.
    """
    cfg = scenario.synthesis
    lo, hi = ev.lower_used.copy(), ev.upper_used.copy()
    if setup.name == "surge":
        t_u = float(ev.state_tube[0])
        speed_min, speed_max = scheduled_speed_range(scenario)
        lo[0] = max(lo[0], ev.lower_pub[0], speed_min + t_u)
        hi[0] = min(hi[0], ev.upper_pub[0], speed_max - t_u)
        need_lo, need_hi = path_speed_range(scenario)
        window = (f"speed range [{speed_min:g}, {speed_max:g}] m/s with the surge tube ±{t_u:.4g} m/s "
                  f"leaves the surge nominal [{lo[0]:.4g}, {hi[0]:.4g}] m/s")
        if lo[0] > hi[0]:
            raise SynthesisError(f"surge: {window}: empty — the speed range is too narrow for the surge tube")
        if not (lo[0] <= need_lo and need_hi <= hi[0]):
            message = (f"surge: {window}, which does not contain the path speed [{need_lo:.4g}, {need_hi:.4g}] "
                       "m/s — speed range too narrow")
            if cfg.mode == "strict":
                raise SynthesisError(message)
            warnings.warn(message + "; the online side clips the surge nominal to the nominal box (mode auto)",
                          SpeedRangeWarning, stacklevel=4)
    return lo, hi


def synthesize_channel(vehicle: VehicleParameters, scenario: Scenario, name: str,
                       speed_change: float = 0.0, schedule: tuple[float, float] | None = None,
                       hint: ChannelTube | None = None) -> tuple[ChannelTube, float]:
    """Synthesise one channel; return its result and the bound on ``|ż|`` of its error (surge: for the
    speed-schedule residual of the other channels).

    ``schedule`` (heading, depth): the measured surge-speed range to certify over, one speed cell
    (:func:`~auv_drake.synthesis.speed_cell_design.speed_cell_ranges`); default the whole scheduled
    range. ``hint``: a certificate of the same channel over a neighbouring range (the whole schedule,
    for a cell): only its LMI form is tried, and ``λ`` is searched around its ``λ``.

    Raises
    ------
    SynthesisError
        Naming the channel: no certificate at any ``λ``; strict mode and the whole bound does not
        fit; a tightened bound empty; the terminal SDP failed.
    """
    ch = ChannelSearch(vehicle, scenario, name, speed_change, schedule)
    s = ch.setup
    cfg = ch.cfg
    best_form, best_lam, best_weight, forms_tried = _best_form(ch, hint)
    ev, beta, ev_full = ch.certified(best_lam, best_form, best_weight)
    empty = ch.empty_rows(ev)
    if empty:
        raise SynthesisError(f"{name}: tightened bound empty in {', '.join(empty)}: "
                             f"{binding_row(s, ev_full)['message']}")
    if beta < 1.0:
        where = f"{name}" if schedule is None else f"{name} (speed cell {schedule[0]:.4g}-{schedule[1]:.4g} m/s)"
        warnings.warn(f"{where}: only {beta:.3f} of the computed mismatch bound (bound scale "
                      f"{cfg.bound_scale:g}) is certified; the tube carries that fraction "
                      "(mode auto)", CertifiedFractionWarning, stacklevel=3)
    sol = ev.sol
    # terminal set: nominal LDI (δ = 0) over the published box
    a_nom, b_nom = ldi_vertices(s, ev.lower_pub, ev.upper_pub, delta_range=(0.0, 0.0))
    half = 0.5 * (ev.upper_pub - ev.lower_pub)
    term = solve_terminal(s.model, a_nom, b_nom, s.Q, s.R, half, ev.input_pub, s.input_max,
                          cfg.terminal_shrink)
    if term is None:
        raise SynthesisError(f"{name}: the terminal-set SDP (eqs. 35–37) failed or its certificate did not "
                             "verify")
    decay = certified_decay(sol)
    nominal_lo, nominal_hi = _nominal_box(s, scenario, ev)
    cols, col_names = ev.bound.columns(CHANNEL_STATES[name])
    rows = np.concatenate([ev.state_tube, [ev.input_tube, ev.sample_error]])
    horizon = getattr(scenario.controllers, name).horizon
    table = certified_table(decay, s.period, horizon, rows)
    c_w = float(np.sqrt(1.0 - np.exp(-decay * s.period)))
    ptable = paper_table(cfg.paper_rho, cfg.paper_c_delta_u, tuple(cfg.paper_a), c_w, horizon, rows)
    computed = ch.bound_over(ev.lower_used, ev.upper_used, ev.input_used, 1.0)
    tight = Tightening(s.state_lower.copy(), s.state_upper.copy(), ev.lower_pub, ev.upper_pub, s.input_max,
                       ev.input_pub, s.rate_max, ev.rate_pub, ev.state_tube, ev.input_tube, ev.sample_error)
    mu = sol.mu * (1 + VERIFY_INFLATION)
    tube = ChannelTube(
        channel=name, form=sol.form, lambda_=sol.lam, mu=float(np.sum(mu)), K=sol.K, P=sol.P, gamma=sol.gamma,
        disturbance_bound=ev.bound.total, tightening=tight,
        terminal=TerminalSet(term.P_T, term.level, term.K_f, term.half_width, term.input_bound),
        tube_table=table, paper_tube_table=ptable, certified_fraction=float(beta),
        speed_range=s.schedule_range, decay=float(decay), mu_components=mu, room=s.room, tube_share=ev.share,
        sample_error=ev.sample_error, bound_parts=ev.bound.parts, computed_bound=computed.total,
        forms_tried=forms_tried, vertices=len(ch.A), period=s.period, input_weight=ev.input_weight,
        disturbance_columns=cols, disturbance_column_names=col_names, nominal_box_lower=nominal_lo,
        nominal_box_upper=nominal_hi, nominal_input_max=float(ev.input_used), nominal_box_mode=cfg.nominal_box,
        ldi_speed_range=s.speed_range, current_model=s.current_model, schedule_speed_change=float(speed_change),
        current_error_bound=(float(s.along_current), float(s.lateral_current)),
        binding=binding_row(s, ev_full),
    )
    k = float(abs(sol.K[0, 0])) if s.n == 1 else float(np.linalg.norm(sol.K))
    zdot = ev.sample_error / (s.period * k) if s.n == 1 and k > 0 else math.inf
    return tube, zdot


def _best_form(ch: ChannelSearch, hint: ChannelTube | None) -> tuple[str, float, float, dict[str, float]]:
    """Step 2: the ``λ`` search (:meth:`ChannelSearch.search`) for each LMI form of ``synthesis.forms``
    (only ``hint``'s form when given), and the form of the smallest cost.

    Returns ``(form, λ, input_weight, forms_tried)``, ``forms_tried`` the cost of each form.

    Raises
    ------
    SynthesisError
        An unknown form, or no certificate at any ``λ`` with any form.
    """
    name, cfg = ch.name, ch.cfg
    forms_tried: dict[str, float] = {}
    best_form, best_lam, best_weight, best_cost = "", math.nan, 1.0, np.inf
    forms = cfg.forms if hint is None else (hint.form,)
    for form in forms:
        if form not in ("vertex", "lipschitz"):
            raise SynthesisError(f"{name}: unknown LMI form {form!r} (vertex, lipschitz)")
        lam, weight, cost = ch.search(form, None if hint is None else hint.lambda_)
        forms_tried[form] = float(cost)
        if cost < best_cost:
            best_form, best_lam, best_weight, best_cost = form, lam, weight, cost
    if not math.isfinite(best_cost):
        raise SynthesisError(f"{name}: no RPI certificate at any λ in [{cfg.lambda_min:g}, {cfg.lambda_max:g}] "
                             f"with the forms {', '.join(cfg.forms)}")
    return best_form, best_lam, best_weight, forms_tried
