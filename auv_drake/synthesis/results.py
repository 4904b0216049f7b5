"""Frozen offline results of the tube synthesis (paper Algorithm 1), one per channel.

Owned by the synthesis layer; the online controllers read them. Units: the channel's SI state
units (surge: m/s; heading: (v m/s, r rad/s); depth: (w m/s, q rad/s)) and SI inputs (N, rad).
Row order wherever rows are listed: ``(state rows..., input, rate)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Tightening", "TerminalSet", "TubeTable", "ChannelTube", "SpeedCell", "TubeSynthesis", "SynthesisError"]


class SynthesisError(ValueError):
    """The offline synthesis cannot certify a channel; the message names the channel and what failed.

    The CLI maps it to exit code 2.
    """


@dataclass(frozen=True)
class Tightening:
    """Original and tightened box bounds (eq. 11): ``state_lower_tightened ≤ x̄ ≤ state_upper_tightened``,
    ``|ū| ≤ input_max_tightened``, ``|Δū| ≤ rate_max_tightened`` per step.

    ``state_tube``, ``input_tube``, ``rate_tube`` are the amounts the rigid tube takes (the support
    of ``Ω`` in each row, and the per-step change of ``K z``). The tightened state box can be a little
    smaller than ``X ⊖ Ω`` because the additive bound was computed over it (``docs/design.md`` §8.1 c).
    """

    state_lower: np.ndarray
    state_upper: np.ndarray
    state_lower_tightened: np.ndarray
    state_upper_tightened: np.ndarray
    input_max: float
    input_max_tightened: float
    rate_max: float
    rate_max_tightened: float
    state_tube: np.ndarray = field(default_factory=lambda: np.zeros(0))
    input_tube: float = 0.0
    rate_tube: float = 0.0


@dataclass(frozen=True)
class TerminalSet:
    """``X_f = {x : (x − x_s)' P_T (x − x_s) ≤ level}`` with terminal law ``u = u_s + K_f (x − x_s)``
    (eqs. 33–37). ``half_width``/``input_bound``: the rows it was sized for (see
    :mod:`auv_drake.synthesis.terminal` for the level scaling when ``x_s`` is off-centre).
    """

    P_T: np.ndarray
    level: float
    K_f: np.ndarray
    half_width: np.ndarray = field(default_factory=lambda: np.zeros(0))
    input_bound: float = 0.0


@dataclass(frozen=True)
class TubeTable:
    """Flexible tube (eqs. 38–39): ``s_k`` per prediction step and per-row tightening ``c_j s_k``.

    ``s`` is in rigid-tube units (``s = 1`` is ``Ω``). ``row_tightening[k, j]`` is the amount
    subtracted from row ``j`` at step ``k``; rows ``(state rows..., input, rate)``.
    """

    rho: float
    c_w: float
    c_delta_u: float
    a: np.ndarray
    s: np.ndarray
    row_coefficients: np.ndarray
    row_tightening: np.ndarray
    certified: bool


@dataclass(frozen=True)
class ChannelTube:
    """Everything the online tube MPC needs for one channel.

    ``Ω = {z : zᵀ P z ≤ gamma}``, feedback ``u = ū + K z`` (held over the period),
    ``disturbance_bound``: the additive mismatch bound actually certified (force units per channel
    row, i.e. ``certified_fraction`` times the computed bound), ``bound_parts`` its split (``docs/design.md`` §8.1),
    ``tube_share``: each row's tightening over the room left after the nominal's need.
    ``lambda_`` is the LMI decay, ``decay`` the certified decay of ``V`` (``λ`` or ``λ₀``),
    ``mu = Σ μ_i`` (so ``gamma = mu/decay``), ``sample_error`` the bound ``ē`` of ``|K Δz|`` per period.

    Certificate data (``docs/design.md`` §11):

    - ``disturbance_columns`` (``n × m``, force units) and ``disturbance_column_names``: the
      certified disturbance set ``{F ω : ω ∈ [−1, 1]^m}`` of eq. (31) — ``tau_d`` a direction column
      (the periodic ``τ_d`` of the channel's rows, common waveform), ``row <state>`` a per-row box;
      ``disturbance_bound`` is its per-row support ``Σ_j |F_ij|``.
    - ``nominal_box_lower/upper`` and ``nominal_input_max``: the box of ``x̄`` and bound on ``|ū|``
      the additive bound covers. **The nominal must stay inside it in every tube mode**: the rigid
      tightened box lies inside it; the flexible rows ``X ⊖ s_k Ω`` must be clipped to it
      (:meth:`flexible_state_bounds`) unless ``nominal_box_mode == "flexible"`` (then it contains
      every flexible box). For surge it is also inside ``[speed_min + t_u, speed_max − t_u]``, so
      the measured speed stays in the heading/depth ``speed_range``.
    - ``speed_range``: the measured (scheduled) surge speed the certificate assumes;
      ``ldi_speed_range`` the water-relative speed range the LDI covers (wider by the along-body
      current error when the estimator is used); ``current_model``: ``none``, ``ground`` (whole
      current on ground-relative velocities) or ``estimate`` (estimation error only);
      ``current_error_bound`` the ``(along-body, cross-body)`` bound of the current error the
      bound covers, per body component (m/s): the whole design current ``c̄`` for ``ground``; the
      estimation error for ``estimate``.
    - ``binding``: the row that limits the certificate (:func:`auv_drake.synthesis.binding.binding_row`):
      its name and kind (state box, input, input rate), the share of its room the tube needs at the
      whole computed bound, its limit and the limit that would carry the whole bound, and the
      largest part of the bound.
    """

    channel: str
    form: str
    lambda_: float
    mu: float
    K: np.ndarray
    P: np.ndarray
    gamma: float
    disturbance_bound: np.ndarray
    tightening: Tightening
    terminal: TerminalSet
    tube_table: TubeTable
    paper_tube_table: TubeTable
    certified_fraction: float
    speed_range: tuple[float, float]
    decay: float = 0.0
    mu_components: np.ndarray = field(default_factory=lambda: np.zeros(0))
    room: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tube_share: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sample_error: float = 0.0
    bound_parts: dict[str, np.ndarray] = field(default_factory=dict)
    computed_bound: np.ndarray = field(default_factory=lambda: np.zeros(0))
    forms_tried: dict[str, float] = field(default_factory=dict)
    vertices: int = 0
    period: float = 0.05
    input_weight: float = 1.0
    disturbance_columns: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    disturbance_column_names: tuple[str, ...] = ()
    nominal_box_lower: np.ndarray = field(default_factory=lambda: np.zeros(0))
    nominal_box_upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    nominal_input_max: float = 0.0
    nominal_box_mode: str = "rigid"
    ldi_speed_range: tuple[float, float] = (0.0, 0.0)
    current_model: str = "none"
    schedule_speed_change: float = 0.0
    current_error_bound: tuple[float, float] = (0.0, 0.0)
    binding: dict[str, Any] = field(default_factory=dict)

    def disturbance_matrix(self) -> np.ndarray:
        """Force columns of the certified disturbance, ``d = F ω`` with ``ω ∈ [−1, 1]^m`` (eq. 31).

        ``disturbance_columns`` if recorded, else the per-row box ``diag(disturbance_bound)``.
        """
        if self.disturbance_columns.size:
            return np.asarray(self.disturbance_columns, dtype=float)
        return np.diag(np.asarray(self.disturbance_bound, dtype=float))

    def rigid_state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Rigid state box (eq. 11) clipped to the nominal box: a no-op for heading and depth; for
        surge the speed window ``[speed_min + t_u, speed_max − t_u]``."""
        t = self.tightening
        return (np.maximum(t.state_lower_tightened, self.nominal_box_lower),
                np.minimum(t.state_upper_tightened, self.nominal_box_upper))

    def flexible_state_bounds(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """State box of a flexible stage at tube level ``s`` (eq. 38) clipped to the nominal box.

        ``max(X_lo + c s, N_lo) ≤ x̄ ≤ min(X_hi − c s, N_hi)`` with ``c`` the rigid state
        tightenings and ``N = [nominal_box_lower, nominal_box_upper]``: the box the additive bound
        was computed over, which the nominal must keep in every tube mode (``docs/design.md`` §11).
        """
        t = self.tightening
        c = np.asarray(t.state_tube, dtype=float)
        lo = np.maximum(t.state_lower + c * s, self.nominal_box_lower)
        hi = np.minimum(t.state_upper - c * s, self.nominal_box_upper)
        return lo, hi

    def in_tube(self, z: np.ndarray, tolerance: float = 1e-9) -> bool:
        """Whether ``zᵀPz ≤ gamma (1 + tolerance)``."""
        z = np.asarray(z, dtype=float)
        return bool(z @ self.P @ z <= self.gamma * (1 + tolerance))


@dataclass(frozen=True)
class SpeedCell:
    """Heading and depth certified over one cell of the surge-speed schedule (``docs/design.md`` §11.1).

    ``speed_range`` is the measured (water-relative) surge speed the two certificates assume; the
    online controller runs the cell's tubes while the surge nominal is held in the cell's window
    ``[lo + t_u, hi − t_u]`` (``t_u`` the surge tube), and moves to a neighbouring cell only where
    the two windows overlap.
    """

    speed_range: tuple[float, float]
    heading: ChannelTube
    depth: ChannelTube

    def channel(self, name: str) -> ChannelTube:
        return {"heading": self.heading, "depth": self.depth}[name]

    @property
    def certified_fraction(self) -> float:
        return min(self.heading.certified_fraction, self.depth.certified_fraction)


@dataclass(frozen=True)
class TubeSynthesis:
    """The three channels' results plus the cache key they were computed for.

    ``heading`` and ``depth`` are certified over the whole schedule ``speed_range``. With
    ``synthesis.speed_cells > 1`` the schedule is also split into overlapping ``speed_cells``, each
    with its own heading and depth certificate; the online controller then uses the cells, and
    :attr:`certified_fraction` is that of surge and the cells. ``design`` records how the design
    followed from the mission (the derived knobs, the speed cells and state boxes the synthesis
    chose, the timetable's feasibility; ``docs/design.md`` §14), as plain data.
    """

    surge: ChannelTube
    heading: ChannelTube
    depth: ChannelTube
    key: str
    wall_time_s: float = 0.0
    from_cache: bool = False
    speed_cells: tuple[SpeedCell, ...] = ()
    design: dict[str, Any] = field(default_factory=dict)

    def channel(self, name: str) -> ChannelTube:
        return {"surge": self.surge, "heading": self.heading, "depth": self.depth}[name]

    def cell_channel(self, name: str, cell: int) -> ChannelTube:
        """Channel ``name`` as the online controller runs it in speed cell ``cell`` (surge has one
        tube; without cells every index gives the whole-schedule tube)."""
        if name == "surge" or not self.speed_cells:
            return self.channel(name)
        return self.speed_cells[cell].channel(name)

    def certified_fractions(self) -> dict[str, float]:
        """Per channel, the certified fraction of the tubes the online controller uses: with speed
        cells, heading's and depth's smallest over the cells."""
        if not self.speed_cells:
            return {c: float(self.channel(c).certified_fraction) for c in ("surge", "heading", "depth")}
        return {"surge": float(self.surge.certified_fraction),
                **{c: float(min(cell.channel(c).certified_fraction for cell in self.speed_cells))
                   for c in ("heading", "depth")}}

    @property
    def certified_fraction(self) -> float:
        """The smallest certified fraction among the tubes the online controller uses."""
        if self.speed_cells:
            return min(self.surge.certified_fraction, *(c.certified_fraction for c in self.speed_cells))
        return min(self.surge.certified_fraction, self.heading.certified_fraction,
                   self.depth.certified_fraction)
