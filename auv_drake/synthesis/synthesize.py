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
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from auv_drake.model.channels import CHANNEL_STATES
from auv_drake.model.vehicle import VehicleParameters, load_vehicle
from auv_drake.scenario import Scenario, design_uncertainty, scheduled_speed_range
from auv_drake.synthesis.flexible import certified_table, paper_table
from auv_drake.synthesis.lmi import VERIFY_INFLATION, RpiProblem, RpiSolution, sample_error_bound, solve_rpi
from auv_drake.synthesis.mismatch import (
    AdditiveBound,
    ChannelSetup,
    additive_bound,
    channel_setup,
    current_bound,
    ldi_vertices,
)
from auv_drake.synthesis.results import (
    ChannelTube,
    SpeedCell,
    SynthesisError,
    TerminalSet,
    Tightening,
    TubeSynthesis,
)
from auv_drake.synthesis.terminal import solve_terminal

__all__ = ["synthesize", "synthesize_channel", "SynthesisError", "CertifiedFractionWarning", "SpeedRangeWarning",
           "ROW_NAMES", "SYNTHESIS_VERSION", "path_speed_range", "certified_decay", "speed_cell_ranges"]

SYNTHESIS_VERSION = "2"
"""Bumped when the method changes, so cached results are recomputed."""

ROW_NAMES: dict[str, tuple[str, ...]] = {
    "surge": ("u", "F_x", "ΔF_x"),
    "heading": ("v", "r", "δ_r", "Δδ_r"),
    "depth": ("w", "q", "δ_s", "Δδ_s"),
}


class CertifiedFractionWarning(UserWarning):
    """Mode ``auto`` certified only a fraction of the computed mismatch bound for a channel."""


class SpeedRangeWarning(UserWarning):
    """The surge nominal box (speed range minus the surge tube) does not contain the path speed."""


class PaperTubeWarning(UserWarning):
    """The paper's flexible-tube constants are not covered by any certificate.

    No longer emitted on every synthesis: no controller runs the paper's table (``tube_table``
    holds the certified values, ``paper_tube_table`` is flagged ``certified = False``), and
    ``summary.md`` states how far the paper's constants are from the certificate.
    """


@dataclass(frozen=True)
class _Evaluation:
    sol: RpiSolution
    bound: AdditiveBound
    sample_error: float
    state_tube: np.ndarray
    input_tube: float
    lower_used: np.ndarray
    upper_used: np.ndarray
    input_used: float
    lower_pub: np.ndarray
    upper_pub: np.ndarray
    input_pub: float
    rate_pub: float
    share: np.ndarray      # tube / room per row
    eff_share: np.ndarray  # (bound − published)/room per row
    input_weight: float

    @property
    def worst(self) -> float:
        return float(np.max(self.eff_share))


class _Channel:
    """Per-channel synthesis state (pure functions of the scenario; no globals)."""

    def __init__(self, vehicle: VehicleParameters, scenario: Scenario, name: str, speed_change: float,
                 schedule: tuple[float, float] | None = None) -> None:
        self.vehicle = vehicle
        self.scenario = scenario
        self.cfg = scenario.synthesis
        self.setup: ChannelSetup = channel_setup(vehicle, scenario, name, schedule)
        self.name = name
        self.speed_change = speed_change
        s = self.setup
        self.A, self.B = ldi_vertices(s, s.state_lower, s.state_upper)
        self._bounds: dict[tuple, AdditiveBound] = {}
        self._current = current_bound(vehicle, scenario, self.setup)

    # --- one SDP with a given bound -----------------------------------------------------------
    def _problem(self, bound: AdditiveBound, input_weight: float) -> tuple[RpiProblem, np.ndarray]:
        s = self.setup
        cols, _ = bound.columns(CHANNEL_STATES[self.name])
        b_w = s.model.mass_inverse @ cols
        prob = RpiProblem.from_unscaled(self.A, self.B, b_w, s.state_room,
                                        input_weight * (s.input_max - s.input_need), s.state_scale, s.input_max)
        return prob, b_w

    def _bound(self, lower: np.ndarray, upper: np.ndarray, u_nom: float, beta: float) -> AdditiveBound:
        key = (tuple(np.round(lower, 12)), tuple(np.round(upper, 12)), round(float(u_nom), 12))
        if key not in self._bounds:
            self._bounds[key] = additive_bound(self.vehicle, self.scenario, self.setup, lower, upper, u_nom,
                                               self.speed_change, self._current)
        return self._bounds[key].scaled(beta)

    def evaluate(self, lam: float, form: str, beta: float, lower: np.ndarray, upper: np.ndarray,
                 u_nom: float, input_weight: float = 1.0) -> _Evaluation | None:
        """One certificate at ``λ`` with the bound over the nominal box ``[lower, upper]``, ``|ū| ≤ u_nom``.

        ``input_weight < 1`` penalises the input tightening in the SDP (smaller gains, hence a smaller
        rate row: the gain penalty of ``docs/design.md`` §8.2).
        """
        s = self.setup
        bound = self._bound(lower, upper, u_nom, beta)
        prob, b_w = self._problem(bound, input_weight)
        sol = solve_rpi(prob, lam, form)
        if sol is None:
            return None
        ebar = sample_error_bound(self.A, self.B, b_w, sol.shape, sol.K, s.period)
        if not math.isfinite(ebar):
            return None
        t_x = sol.state_tightening()
        t_u = sol.input_tightening()
        lo_pub = np.maximum(lower, s.state_lower + t_x)
        hi_pub = np.minimum(upper, s.state_upper - t_x)
        u_pub = min(u_nom, s.input_max - t_u)
        r_pub = s.rate_max - ebar
        room = s.room
        share = np.concatenate([t_x, [t_u, ebar]]) / room
        side = np.maximum((lo_pub - s.state_lower) / (s.need_lower - s.state_lower),
                          (s.state_upper - hi_pub) / (s.state_upper - s.need_upper))
        eff = np.concatenate([np.maximum(side, share[:s.n]), [(s.input_max - u_pub) / room[s.n], share[-1]]])
        return _Evaluation(sol, bound, ebar, t_x, t_u, lower, upper, u_nom, lo_pub, hi_pub, u_pub, r_pub,
                           share, eff, input_weight)

    def search_box(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Nominal box used during the ``λ`` search: need plus half the room in every row."""
        s = self.setup
        half = 0.5 * s.state_room
        return s.need_lower - half, s.need_upper + half, s.input_need + 0.5 * (s.input_max - s.input_need)

    def search(self, form: str, lambda_hint: float | None = None) -> tuple[float, float, float]:
        """Minimise the largest normalised tightening (state, input, rate rows) over ``λ`` and the gain
        penalty: log grid in ``λ``, then the penalty at the best ``λ``, then golden section in ``λ``.

        ``lambda_hint`` (a neighbouring certificate's ``λ``, e.g. of the whole schedule for one of
        its speed cells): a three-point grid at ``λ/2, λ, 2λ`` replaces the log grid.

        Returns ``(λ, input_weight, cost)``.
        """
        lo, hi, u_nom = self.search_box()
        cache: dict[tuple[float, float], float] = {}

        def cost(log_lam: float, weight: float) -> float:
            key = (log_lam, weight)
            if key not in cache:
                ev = self.evaluate(math.exp(log_lam), form, 1.0, lo, hi, u_nom, weight)
                cache[key] = np.inf if ev is None else float(np.max(ev.share))
            return cache[key]

        if lambda_hint is not None and math.isfinite(lambda_hint) and lambda_hint > 0:
            grid = math.log(lambda_hint) + np.array([-math.log(2.0), 0.0, math.log(2.0)])
        else:
            grid = np.linspace(math.log(self.cfg.lambda_min), math.log(self.cfg.lambda_max), self.cfg.lambda_grid)
        values = [cost(g, 1.0) for g in grid]
        i = int(np.argmin(values))
        if not math.isfinite(values[i]):
            return math.nan, 1.0, np.inf
        weights = [1.0, *self.cfg.input_weights]
        weight = min(weights, key=lambda w: cost(grid[i], w))
        a = grid[max(i - 1, 0)]
        b = grid[min(i + 1, len(grid) - 1)]
        golden = 0.5 * (math.sqrt(5) - 1)
        c, d = b - golden * (b - a), a + golden * (b - a)
        for _ in range(self.cfg.lambda_refine):
            if cost(c, weight) <= cost(d, weight):
                b, d = d, c
                c = b - golden * (b - a)
            else:
                a, c = c, d
                d = a + golden * (b - a)
        best = min(cache, key=cache.get)
        return math.exp(best[0]), best[1], cache[best]

    def fixed_point(self, lam: float, form: str, beta: float, weight: float) -> _Evaluation | None:
        """Step 3: the additive bound over the tightened nominal box ↔ the tube."""
        s = self.setup
        lo, hi, u_nom = self.search_box()
        best: _Evaluation | None = None
        for it in range(self.cfg.fixed_point_iterations):
            ev = self.evaluate(lam, form, beta, lo, hi, u_nom, weight)
            if ev is None:
                return best
            best = ev  # the last iterate: the tightened box closest to X ⊖ Ω
            # the box the bound must cover: X ⊖ Ω (rigid), or X ⊖ s_1 Ω (largest flexible box)
            level = self.flexible_level(ev.sol) if self.cfg.nominal_box == "flexible" else 1.0
            new_lo = np.minimum(s.state_lower + level * ev.state_tube, s.need_lower)
            new_hi = np.maximum(s.state_upper - level * ev.state_tube, s.need_upper)
            new_u = max(s.input_max - level * ev.input_tube, s.input_need)
            if np.allclose(new_lo, lo, rtol=1e-3, atol=1e-9) and np.allclose(new_hi, hi, rtol=1e-3, atol=1e-9) \
                    and abs(new_u - u_nom) <= 1e-3 * abs(u_nom):
                break
            # first step undamped (from the search box to X ⊖ Ω), then damped N ← ½ (N + X ⊖ t(N)):
            # the undamped map oscillates (the tube grows with the box the bound is taken over)
            w = 1.0 if it == 0 else 0.5
            lo, hi, u_nom = lo + w * (new_lo - lo), hi + w * (new_hi - hi), u_nom + w * (new_u - u_nom)
        return best

    def flexible_level(self, sol: RpiSolution) -> float:
        """``s_1 = c_w = sqrt(1 − e^{−decay T})``: the smallest level of a flexible stage ≥ 1 (eq. 38,
        :func:`~auv_drake.synthesis.flexible.certified_table`), hence the largest flexible box."""
        return float(np.sqrt(1.0 - np.exp(-certified_decay(sol) * self.setup.period)))

    def certified(self, lam: float, form: str, weight: float) -> tuple[_Evaluation, float, _Evaluation]:
        """Step 4: the certified fraction (auto) or an error (strict).

        Returns the evaluation at the certified fraction, the fraction, and the evaluation at the
        whole bound (for :func:`binding_row`). In mode ``auto``, when no positive fraction fits but
        the tube for the parts of the bound that do not scale with it still leaves every tightened
        row non-empty, that tube is returned with fraction 0: the channel runs, certified for none
        of the disturbance, and the binding row says why.
        """
        ev1 = self.fixed_point(lam, form, 1.0, weight)
        if ev1 is None:
            raise SynthesisError(f"{self.name}: the {form} certificate at λ = {lam:.3g} failed its "
                                 "a-posteriori check")
        if ev1.worst <= 1.0:
            return ev1, 1.0, ev1
        if self.cfg.mode == "strict":
            row = int(np.argmax(ev1.eff_share))
            empty = self._empty_rows(ev1)
            raise SynthesisError(
                f"{self.name}: mode strict, bound scale {self.cfg.bound_scale:g}: the rigid tube needs "
                f"{ev1.worst:.0%} of the room left after the nominal's need in row "
                f"{ROW_NAMES[self.name][row]}" + (f"; tightened bound empty in {', '.join(empty)}" if empty else "")
                + " — no certificate for the whole computed bound")
        # safeguarded secant on worst(β) = 0.995 (parts of the tightening that do not shrink with β,
        # e.g. the rate row's hold part, make worst(β)/β far from constant), bisection as the guard
        lo_b, hi_b = 0.0, 1.0
        previous = (1.0, ev1.worst)
        beta = 0.995 / ev1.worst
        found: tuple[_Evaluation, float] | None = None
        for _ in range(12):
            ev = self.fixed_point(lam, form, beta, weight)
            if ev is not None and ev.worst <= 1.0:
                found = (ev, beta)
                lo_b = beta
                if ev.worst >= 0.99:
                    break
            else:
                hi_b = beta
            if ev is None:
                proposal = 0.5 * (lo_b + hi_b)
            else:
                slope = (ev.worst - previous[1]) / (beta - previous[0]) if beta != previous[0] else 0.0
                proposal = (beta + (0.995 - ev.worst) / slope if slope > 0.0
                            else beta * 0.995 / ev.worst)
                previous = (beta, ev.worst)
            beta = proposal if lo_b < proposal < hi_b else 0.5 * (lo_b + hi_b)
        if found is None:
            zero = self.fixed_point(lam, form, 0.0, weight)
            if zero is not None and not self._empty_rows(zero):
                return zero, 0.0, ev1
            binding = binding_row(self.setup, ev1)
            raise SynthesisError(f"{self.name}: no fraction of the disturbance bound could be certified "
                                 f"({form} form, λ = {lam:.3g}): {binding['message']}")
        return found[0], found[1], ev1

    def _empty_rows(self, ev: _Evaluation) -> list[str]:
        names = ROW_NAMES[self.name]
        out = [names[i] for i in range(self.setup.n) if ev.lower_pub[i] >= ev.upper_pub[i]]
        if ev.input_pub <= 0:
            out.append(names[self.setup.n])
        if ev.rate_pub <= 0:
            out.append(names[self.setup.n + 1])
        return out


_ROW_UNITS = {"surge": ("m/s", "N", "N/step"), "heading": ("m/s", "rad/s", "deg", "deg/step"),
              "depth": ("m/s", "rad/s", "deg", "deg/step")}
_ROW_KINDS = {"v": "sway-speed box", "r": "yaw-rate box", "w": "heave-speed box", "q": "pitch-rate box",
              "u": "surge-speed box", "F_x": "thrust limit", "δ_r": "rudder limit", "δ_s": "stern-plane limit",
              "ΔF_x": "thrust rate limit", "Δδ_r": "rudder rate limit", "Δδ_s": "stern-plane rate limit"}
_PART_CAUSES = {
    "tau_d": "the disturbance τ_d itself",
    "delta_h_nominal": "the hydrodynamic uncertainty δ_CD on the nominal's own hydrodynamic forces",
    "delta_known": "the hydrodynamic uncertainty δ_CD on the fed-forward terms",
    "coupling": "the coupling with the other channels",
    "speed_hold": "the surge speed changing within a control period",
    "known_hold": "the fed-forward terms held over a control period",
    "current": "the current-estimate error (the current's effect the estimate does not remove)",
}
_PART_FIXES = {
    "tau_d": "a smaller disturbance",
    "delta_h_nominal": "a smaller design uncertainty (vehicle.design_uncertainty) or a narrower speed schedule",
    "delta_known": "a smaller design uncertainty (vehicle.design_uncertainty)",
    "coupling": "gentler manoeuvres (the other channels' rates)",
    "speed_hold": "a smaller surge tube or speed_hold: predicted",
    "known_hold": "a shorter control period",
    "current": "the DVL water track (estimator.water_track: true) or a weaker design current",
}


def binding_row(setup: ChannelSetup, full: _Evaluation) -> dict[str, Any]:
    """The row that limits the channel's certificate, what causes it and what would lift it.

    From the evaluation at the whole computed bound: the row whose tightening takes the largest
    share of the room left after the nominal's need (state box, input or input rate), the limit it
    would need to carry the whole bound with the same tube (first order: the tube is held, so the
    fraction that limit gives is ≈ 1), and the largest part of the bound (:attr:`ChannelTube.bound_parts`)
    relative to the whole, with the mission-level change that shrinks it.
    """
    names = ROW_NAMES[setup.name]
    shares = np.asarray(full.eff_share, dtype=float)
    n = setup.n
    room = np.asarray(setup.room, dtype=float)
    if np.any(room <= 0.0):  # the nominal's need alone exceeds a limit: no tube fits at all
        j = int(np.argmin(room))
        shares = shares.copy()
        shares[j] = np.inf
    j = int(np.argmax(shares))
    if j < n:
        limit, need = float(setup.state_upper[j]), float(setup.need_upper[j])
    elif j == n:
        limit, need = float(setup.input_max), float(setup.input_need)
    else:
        limit, need = float(setup.rate_max), float(setup.rate_need)
    wanted = need + float(shares[j]) * (limit - need)
    unit = _ROW_UNITS[setup.name][j]
    scale = 180.0 / math.pi if unit.startswith("deg") else 1.0
    total = np.maximum(np.abs(np.asarray(full.bound.total, dtype=float)), 1e-12)
    parts = {key: float(np.max(np.abs(np.asarray(value, dtype=float)) / total))
             for key, value in full.bound.parts.items() if np.size(value)}
    dominant = max(parts, key=parts.get) if parts else "tau_d"
    row = names[j]
    kind = _ROW_KINDS.get(row, row)
    if not math.isfinite(shares[j]):
        message = (f"the {kind} ({row}) binds: what the path needs ({need * scale:.4g} {unit}) is at or beyond "
                   f"the limit ({limit * scale:.4g} {unit}), which leaves no room for a tube; a limit above "
                   f"{need * scale:.4g} {unit}, or a gentler path, is needed")
        wanted = math.inf
    elif shares[j] <= 1.0:
        message = (f"the {kind} ({row}) binds: the tube takes {shares[j]:.0%} of its room at the whole bound")
    else:
        message = (f"the {kind} ({row}) binds: with the whole bound the tube needs {shares[j]:.0%} of the room "
                   f"left after the nominal's need; a limit of {wanted * scale:.4g} {unit} (now "
                   f"{limit * scale:.4g} {unit}) would carry the whole bound (≈ 1.0); the largest part of the "
                   f"bound is {_PART_CAUSES.get(dominant, dominant)} ({parts.get(dominant, 0.0):.0%}): "
                   f"{_PART_FIXES.get(dominant, 'a smaller disturbance')} shrinks it")
    finite = math.isfinite(shares[j])
    return {"row": row, "kind": kind, "share_at_full_bound": float(shares[j]) if finite else None,
            "limit": limit * scale, "limit_for_full_bound": wanted * scale if finite else None, "unit": unit,
            "dominant_part": dominant, "part_shares": parts, "message": message}


def certified_decay(sol: RpiSolution) -> float:
    """The certified decay of ``V``: ``λ₀`` (Lipschitz form) or ``λ(1 − κ)`` (vertex form, eq. 31)."""
    return float(sol.lam0 if sol.form == "lipschitz" else sol.lam * (1 - VERIFY_INFLATION))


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


def _nominal_box(setup: ChannelSetup, scenario: Scenario, ev: _Evaluation) -> tuple[np.ndarray, np.ndarray]:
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
    (:func:`speed_cell_ranges`); default the whole scheduled range. ``hint``: a certificate of the
    same channel over a neighbouring range (the whole schedule, for a cell): only its LMI form is
    tried, and ``λ`` is searched around its ``λ``.

    Raises
    ------
    SynthesisError
        Naming the channel: no certificate at any ``λ``; strict mode and the whole bound does not
        fit; a tightened bound empty; the terminal SDP failed.
    """
    ch = _Channel(vehicle, scenario, name, speed_change, schedule)
    s = ch.setup
    cfg = ch.cfg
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
    ev, beta, ev_full = ch.certified(best_lam, best_form, best_weight)
    empty = ch._empty_rows(ev)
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
    computed = ch._bound(ev.lower_used, ev.upper_used, ev.input_used, 1.0)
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
        designed, count = _design_cells_and_boxes(vehicle, scenario, speed_change, surge_tube, whole, trials)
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
            cells = _cell_tubes(vehicle, scenario, speed_change, surge_tube, count, whole, hints, trials)
            break
        except _CellError as error:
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


def _design_cells_and_boxes(vehicle: VehicleParameters, scenario: Scenario, speed_change: float,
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


class _CellError(Exception):
    """A speed cell's channel has no tube (:func:`_cell_tubes`)."""

    def __init__(self, channel: str, error: SynthesisError) -> None:
        super().__init__(str(error))
        self.channel, self.error = channel, error


def _cell_tubes(vehicle: VehicleParameters, scenario: Scenario, speed_change: float, surge_tube: float, count: int,
                whole: dict[str, ChannelTube], hints: dict[str, ChannelTube],
                trials: dict[tuple[str, tuple[float, float], tuple[float, float]], ChannelTube]) -> list[SpeedCell]:
    """Heading and depth per speed cell; a channel whose whole-schedule certificate carries the whole
    bound keeps it in every cell, the search's trials are reused. Raises :class:`_CellError`."""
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
                    raise _CellError(name, SynthesisError(
                        f"speed cell {cell_range[0]:.4g}-{cell_range[1]:.4g} m/s: {error}")) from error
            tubes[name] = tube
        cells.append(SpeedCell(cell_range, tubes["heading"], tubes["depth"]))
    return cells


def _design_record(requested: Scenario, designed: Scenario, count: int) -> dict[str, Any]:
    """How the design followed from the mission, as plain data (:attr:`TubeSynthesis.design`)."""
    from auv_drake.synthesis.mission import design_choices, mission_feasibility

    choices = [choice.to_dict() for choice in design_choices(requested)]
    asked, chosen = requested.synthesis, designed.synthesis
    choices.append({"field": "synthesis.speed_cells", "value": int(count), "derived": asked.speed_cells is None,
                    "reason": "the fewest cells whose slowest cell carries the whole bound (docs/design.md section 14)"
                    if asked.speed_cells is None else "override"})
    for name in ("heading", "depth"):
        field_name = f"{name}_state_max"
        searched = getattr(asked, field_name) is None
        choices.append({"field": f"synthesis.{field_name}", "value": list(chosen.state_box(name)), "derived": searched,
                        "reason": "the box among synthesis.state_box_scales x the largest that certifies most"
                        if searched else "override"})
    return {"choices": choices, "feasibility": [issue.to_dict() for issue in mission_feasibility(designed)]}


def _with_time(result: TubeSynthesis, wall: float, cached: bool) -> TubeSynthesis:
    return replace(result, wall_time_s=wall, from_cache=cached)
