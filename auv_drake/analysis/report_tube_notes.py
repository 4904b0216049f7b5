"""The analysis notes on the offline synthesis' tubes against the measured runs (``summary.md``,
"Analysis"): what the certified surge and heading tubes leave the tube controllers' nominal, the
nominal peaks against those bounds, the yaw rate the path needs, and the certified fraction of
the computed mismatch bound per channel. Each is computed from the synthesis and ``metrics.json``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from auv_drake.analysis.records import RunMetrics
from auv_drake.analysis.report_values import (
    CHANNELS,
    TUBE_CONTROLLERS,
    Runs,
    code_names,
    controller_figure,
    figure_per_controller,
    format_value,
)

__all__ = ["surge_note", "heading_note", "certificate_note"]

BOUND_TOLERANCE = 1e-3  # relative: a peak within 0.1 % of its bound is "on the bound"


def _bound_text(peak: float, bound: float, unit: str, digits: int = 3) -> str:
    """``0.050 rad/s, on the bound`` / ``91 % of the bound`` / ``above the bound``."""
    if bound <= 0.0:
        return f"{peak:.{digits}f} {unit}"
    ratio = peak / bound
    if abs(ratio - 1.0) <= BOUND_TOLERANCE:
        where = "on the bound"
    elif ratio > 1.0:
        where = f"{ratio:.0%} of the bound, outside it"
    else:
        where = f"{ratio:.0%} of the bound"
    return f"{peak:.{digits}f} {unit} ({where})"


def _peaks(runs: Runs, channel: str, item: str, index: int | None = None) -> dict[str, float]:
    out = {}
    for name in TUBE_CONTROLLERS:
        cert = runs[name].certificate if name in runs else None
        peak = None if cert is None else cert.nominal_peak(channel, item)
        if peak is not None:
            out[name] = float(peak if index is None else peak[index])
    return out


def surge_note(runs: Runs, synthesis: Any) -> str:
    surge = synthesis.channel("surge").tightening
    text = (f"- Surge: the certified tube leaves the tube controllers' nominal |F̄_x| ≤ "
            f"{surge.input_max_tightened:.2f} N (of {surge.input_max:.0f}) and |ΔF̄_x| ≤ "
            f"{surge.rate_max_tightened:.2f} N/step (of {surge.rate_max:.0f})"
            + ("; `mpc` may use the whole range." if "mpc" in runs else "."))
    peaks = _peaks(runs, "surge", "input")
    if peaks:
        text += " Nominal thrust peaks in tube mode: " + ", ".join(
            f"`{n}` {_bound_text(p, surge.input_max_tightened, 'N', 2)}" for n, p in peaks.items()) + "."
    mpc = controller_figure(runs, "mpc", "max_position_deviation_m", "tracking_phase")
    tube = figure_per_controller(runs, "max_position_deviation_m", "tracking_phase", TUBE_CONTROLLERS)
    if mpc is not None and tube:
        behind = {n: v for n, v in tube.items() if round(v, 3) > round(mpc, 3)}
        level = {n: v for n, v in tube.items() if n not in behind}
        text += f" Tracking-phase position maximum: `mpc` {mpc:.3f} m"
        if behind:
            text += ", smaller than " + ", ".join(f"`{n}` ({v:.3f} m)" for n, v in behind.items())
        if level:
            text += (", and not smaller than " if behind else ", not smaller than ") + ", ".join(
                f"`{n}` ({v:.3f} m)" for n, v in level.items())
        text += "."
    return text


def _hand_back_text(runs: Runs) -> str:
    """The tube controllers that handed their tube back to the start-up OCP (``tube_hand_back``,
    ``docs/design.md`` §9, "Hand-back"), with when and why; empty if none did."""
    events = {name: runs[name].extra.get("tube_hand_back") for name in TUBE_CONTROLLERS if name in runs}
    events = {name: event for name, event in events.items() if event}
    if not events:
        return ""
    window = next(iter(events.values()))["after_breach_s"]
    parts = [f"`{name}` at {event['time_s']:.1f} s ({event['channel']})" for name, event in events.items()]
    return (f" Handed back to the start-up OCP after the measured error stayed outside the tube for {window:g} s: "
            + ", ".join(parts) + "; the certificate does not cover these runs from then on (the plant or the "
            "disturbance is outside what the design assumed).")


def heading_note(runs: Runs, synthesis: Any) -> str:
    cells = getattr(synthesis, "speed_cells", ())
    tubes = [cell.heading for cell in cells] or [synthesis.channel("heading")]
    bounds = [float(t.tightening.state_upper_tightened[1]) for t in tubes]
    bound, loosest = min(bounds), max(bounds)
    shares = np.max([np.asarray(t.tube_share, float) for t in tubes], axis=0)
    rows = dict(zip(("v", "r", "δ_r", "Δδ_r"), shares, strict=False))
    if len(tubes) == 1:
        text = ("- Heading: the rigid tube takes " + ", ".join(f"{k} {v:.0%}" for k, v in rows.items())
                + " of the room left after the nominal's need (synthesis), so the rigid-tube nominal yaw rate is "
                  f"held to |r̄| ≤ {bound:.3f} rad/s.")
        which = "that bound"
    else:
        text = (f"- Heading ({len(tubes)} speed cells): the cells' rigid tubes take up to "
                + ", ".join(f"{k} {v:.0%}" for k, v in rows.items())
                + " of the room left after the nominal's need (synthesis), so the rigid-tube nominal yaw rate is "
                  f"held to |r̄| ≤ {bound:.3f}–{loosest:.3f} rad/s, depending on the cell.")
        which = "the tightest cell's bound"
    text += _yaw_rate_need_text(runs, bound, which)
    peaks = _peaks(runs, "heading", "state", 1)
    if peaks and len(tubes) == 1:
        text += " Nominal yaw-rate peaks in tube mode: " + ", ".join(
            f"`{n}` {_bound_text(p, bound, 'rad/s')}" for n, p in peaks.items()) + "."
    elif peaks:
        text += " Nominal yaw-rate peaks in tube mode: " + ", ".join(
            f"`{n}` {p:.3f} rad/s" for n, p in peaks.items()) + (
            " (each step is checked against its own cell's bound: the nominal-box precondition).")
    return text + _tube_yaw_text(runs)


def _yaw_rate_need_text(runs: Runs, bound: float, which: str) -> str:
    """What yaw rate the path needs (``reference.max_yaw_rate_rad_s``) against the nominal's bound."""
    need = next((m.reference.max_yaw_rate_rad_s for m in runs.values()
                 if m.reference is not None and m.reference.max_yaw_rate_rad_s is not None), None)
    if need is None:
        return ""
    if need > bound:
        return (f" The path needs up to |r_r| = {need:.3f} rad/s, more than {which}: at its tightest turns "
                "the rigid-tube nominal cannot follow the reference yaw rate.")
    return f" The path needs up to |r_r| = {need:.3f} rad/s, {need / bound:.0%} of {which}."


def _tube_yaw_text(runs: Runs) -> str:
    """The tube controllers' tracking-phase yaw (and course) maxima, ``atmpc`` against ``rtmpc``."""
    yaw = figure_per_controller(runs, "max_yaw_deviation_deg", "tracking_phase", TUBE_CONTROLLERS)
    course = figure_per_controller(runs, "max_course_deviation_deg", "tracking_phase", TUBE_CONTROLLERS)
    if not yaw:
        return ""
    text = " Tracking-phase yaw maxima: " + ", ".join(f"`{n}` {v:.2f}°" for n, v in yaw.items())
    if course:
        text += "; course maxima: " + ", ".join(f"`{n}` {v:.2f}°" for n, v in course.items())
    text += "."
    if len(yaw) == 2:
        a, r = round(yaw["atmpc"], 2), round(yaw["rtmpc"], 2)
        relation = "smaller than" if a < r else "larger than" if a > r else "equal to"
        text += f" `atmpc`'s yaw maximum is {relation} `rtmpc`'s."
    return text


def certificate_note(runs: Runs, synthesis: Any) -> str:
    fractions = synthesis.certified_fractions()
    partial = [c for c, f in fractions.items() if f < 1.0 - 1e-9]
    scale = next(iter(runs.values()), RunMetrics()).disturbance_scale
    cells = getattr(synthesis, "speed_cells", ())
    text = ("- Certified fraction of the computed mismatch bound: "
            + ", ".join(f"{c} {f:.3f}" for c, f in fractions.items())
            + (f" (heading and depth: the smallest over {len(cells)} speed cells)" if cells else "")
            + f" (disturbance scale of this run {format_value(scale)}). ")
    if partial:
        text += (f"{', '.join(partial).capitalize()} {'is' if len(partial) == 1 else 'are'} certified for only part "
                 "of the bound, so the tube guarantee does not cover this run's disturbance there.")
    else:
        text += "Every channel is certified for the whole computed bound."
    tables = {c: synthesis.channel(c).paper_tube_table for c in CHANNELS}
    ends = [float(t.s[-1]) for t in tables.values() if len(t.s)]
    if ends:
        table = tables["surge"]
        certified = [c for c, t in tables.items() if t.certified]
        text += (f" The paper's flexible-tube constants (ρ = {table.rho:g}, c_δu = {table.c_delta_u:g}) end at "
                 f"s = {min(ends):.3f}–{max(ends):.3f} of the rigid tube; "
                 + (f"certified in {code_names(certified)}." if certified else "no channel certifies them."))
    return text + _hand_back_text(runs)
