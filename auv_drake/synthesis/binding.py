"""The binding row of a channel's certificate: which tightened row limits it, why, and what lifts it.

:data:`ROW_NAMES` names a channel's tightened rows (state rows, then the input, then the input
rate, ``docs/design.md`` §8.2); :func:`binding_row` reads the evaluation at the whole computed bound
and says which row takes the largest share of its room, which part of the additive bound dominates
(:attr:`~auv_drake.synthesis.results.ChannelTube.bound_parts`), and the mission-level change that
shrinks it (:attr:`~auv_drake.synthesis.results.ChannelTube.binding`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from auv_drake.synthesis.channel_setup import ChannelSetup

if TYPE_CHECKING:
    from auv_drake.synthesis.channel_search import ChannelEvaluation

__all__ = ["ROW_NAMES", "binding_row"]

ROW_NAMES: dict[str, tuple[str, ...]] = {
    "surge": ("u", "F_x", "ΔF_x"),
    "heading": ("v", "r", "δ_r", "Δδ_r"),
    "depth": ("w", "q", "δ_s", "Δδ_s"),
}
"""Names of each channel's tightened rows: the state rows, then the input, then the input rate."""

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


def binding_row(setup: ChannelSetup, full: ChannelEvaluation) -> dict[str, Any]:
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
