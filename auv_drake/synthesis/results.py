"""Frozen offline results of the tube synthesis (SPEC 7), one per channel.

Owned by the synthesis layer; the online controllers read them. Units: the channel's SI state
units (surge: m/s; heading: (v m/s, r rad/s); depth: (w m/s, q rad/s)) and SI inputs (N, rad).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Tightening", "TerminalSet", "TubeTable", "ChannelTube", "TubeSynthesis"]


@dataclass(frozen=True)
class Tightening:
    """Original and tightened box bounds (eq. 11): ``|x̄_i| ≤ state_tightened_i`` etc.

    Bounds are symmetric magnitudes except the surge state box, which carries explicit lower and
    upper bounds (``state_lower``/``state_upper``, tightened versions likewise).
    """

    state_lower: np.ndarray
    state_upper: np.ndarray
    state_lower_tightened: np.ndarray
    state_upper_tightened: np.ndarray
    input_max: float
    input_max_tightened: float
    rate_max: float
    rate_max_tightened: float


@dataclass(frozen=True)
class TerminalSet:
    """``X_f = {x : (x − x_s)' P_T (x − x_s) ≤ level}`` with terminal law ``K_f`` (eqs. 33–37)."""

    P_T: np.ndarray
    level: float
    K_f: np.ndarray


@dataclass(frozen=True)
class TubeTable:
    """Flexible tube (eqs. 38–39): ``s_k`` per prediction step and per-row tightening ``c_j s_k``.

    ``row_tightening[k, j]`` is the amount subtracted from row ``j`` at step ``k``; the rows are
    ``(state rows..., input, rate)`` in the order of :class:`Tightening`.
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
    """Everything the online tube MPC needs for one channel."""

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


@dataclass(frozen=True)
class TubeSynthesis:
    """The three channels' results plus the cache key they were computed for."""

    surge: ChannelTube
    heading: ChannelTube
    depth: ChannelTube
    key: str

    def channel(self, name: str) -> ChannelTube:
        return {"surge": self.surge, "heading": self.heading, "depth": self.depth}[name]

    @property
    def certified_fraction(self) -> float:
        return min(self.surge.certified_fraction, self.heading.certified_fraction,
                   self.depth.certified_fraction)
