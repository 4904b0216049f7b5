"""One channel's certificate search (paper Algorithm 1, steps 2–4; ``docs/design.md`` §8.2–8.3).

:class:`ChannelSearch` holds a channel's setup, LDI vertices and additive bounds
(:mod:`auv_drake.synthesis.mismatch`) and evaluates one RPI certificate
(:mod:`auv_drake.synthesis.lmi`) at a given ``λ``, form, bound fraction and nominal box
(:class:`ChannelEvaluation`); on top of that it searches ``λ`` and the gain penalty, iterates the
nominal box ↔ tube fixed point, and finds the certified fraction of the bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_drake.model.channels import CHANNEL_STATES
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.scenario import Scenario
from auv_drake.synthesis.binding import ROW_NAMES, binding_row
from auv_drake.synthesis.channel_setup import ChannelSetup, channel_setup
from auv_drake.synthesis.lmi import VERIFY_INFLATION, RpiProblem, RpiSolution, sample_error_bound, solve_rpi
from auv_drake.synthesis.mismatch import AdditiveBound, additive_bound, current_bound, ldi_vertices
from auv_drake.synthesis.results import SynthesisError

__all__ = ["ChannelEvaluation", "ChannelSearch", "certified_decay"]


@dataclass(frozen=True)
class ChannelEvaluation:
    """One certificate of a channel at a given ``λ``, form, bound fraction and nominal box
    (:meth:`ChannelSearch.evaluate`): the RPI solution, its tube rows, the published (tightened)
    bounds and each row's share of the room left after the nominal's need."""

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


class ChannelSearch:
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

    def bound_over(self, lower: np.ndarray, upper: np.ndarray, u_nom: float, beta: float) -> AdditiveBound:
        """The additive bound over the nominal box ``[lower, upper]``, ``|ū| ≤ u_nom``, times ``beta`` (memoised)."""
        key = (tuple(np.round(lower, 12)), tuple(np.round(upper, 12)), round(float(u_nom), 12))
        if key not in self._bounds:
            self._bounds[key] = additive_bound(self.vehicle, self.scenario, self.setup, lower, upper, u_nom,
                                               self.speed_change, self._current)
        return self._bounds[key].scaled(beta)

    def evaluate(self, lam: float, form: str, beta: float, lower: np.ndarray, upper: np.ndarray,
                 u_nom: float, input_weight: float = 1.0) -> ChannelEvaluation | None:
        """One certificate at ``λ`` with the bound over the nominal box ``[lower, upper]``, ``|ū| ≤ u_nom``.

        ``input_weight < 1`` penalises the input tightening in the SDP (smaller gains, hence a smaller
        rate row: the gain penalty of ``docs/design.md`` §8.2).
        """
        s = self.setup
        bound = self.bound_over(lower, upper, u_nom, beta)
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
        return ChannelEvaluation(sol, bound, ebar, t_x, t_u, lower, upper, u_nom, lo_pub, hi_pub, u_pub, r_pub,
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

    def fixed_point(self, lam: float, form: str, beta: float, weight: float) -> ChannelEvaluation | None:
        """Step 3: the additive bound over the tightened nominal box ↔ the tube."""
        s = self.setup
        lo, hi, u_nom = self.search_box()
        best: ChannelEvaluation | None = None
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

    def certified(self, lam: float, form: str, weight: float) -> tuple[ChannelEvaluation, float, ChannelEvaluation]:
        """Step 4: the certified fraction (auto) or an error (strict).

        Returns the evaluation at the certified fraction, the fraction, and the evaluation at the
        whole bound (for :func:`~auv_drake.synthesis.binding.binding_row`). In mode ``auto``, when no
        positive fraction fits but the tube for the parts of the bound that do not scale with it still
        leaves every tightened row non-empty, that tube is returned with fraction 0: the channel runs,
        certified for none of the disturbance, and the binding row says why.
        """
        ev1 = self.fixed_point(lam, form, 1.0, weight)
        if ev1 is None:
            raise SynthesisError(f"{self.name}: the {form} certificate at λ = {lam:.3g} failed its "
                                 "a-posteriori check")
        if ev1.worst <= 1.0:
            return ev1, 1.0, ev1
        if self.cfg.mode == "strict":
            row = int(np.argmax(ev1.eff_share))
            empty = self.empty_rows(ev1)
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
        found: tuple[ChannelEvaluation, float] | None = None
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
            if zero is not None and not self.empty_rows(zero):
                return zero, 0.0, ev1
            binding = binding_row(self.setup, ev1)
            raise SynthesisError(f"{self.name}: no fraction of the disturbance bound could be certified "
                                 f"({form} form, λ = {lam:.3g}): {binding['message']}")
        return found[0], found[1], ev1

    def empty_rows(self, ev: ChannelEvaluation) -> list[str]:
        """Names of the rows whose tightened bound ``ev`` leaves empty."""
        names = ROW_NAMES[self.name]
        out = [names[i] for i in range(self.setup.n) if ev.lower_pub[i] >= ev.upper_pub[i]]
        if ev.input_pub <= 0:
            out.append(names[self.setup.n])
        if ev.rate_pub <= 0:
            out.append(names[self.setup.n + 1])
        return out


def certified_decay(sol: RpiSolution) -> float:
    """The certified decay of ``V``: ``λ₀`` (Lipschitz form) or ``λ(1 − κ)`` (vertex form, eq. 31)."""
    return float(sol.lam0 if sol.form == "lipschitz" else sol.lam * (1 - VERIFY_INFLATION))
