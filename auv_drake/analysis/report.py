"""The comparison's report: the sentences and tables of ``summary.md``.

Every sentence is built from the measured figures of the runs (``metrics.json`` per controller, read
as :class:`auv_drake.analysis.records.RunMetrics`), the scenario and the offline synthesis:
orderings and comparisons are computed, and a statement whose figures are missing (a run shorter
than a phase, a controller without a tube) is left out or says what is missing. The runs themselves
are made by :func:`auv_drake.compare.run_comparison`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from auv_drake.analysis.records import (
    AxisDeviation,
    ChannelFigures,
    PathFollowing,
    RunMetrics,
    TimingSummary,
    as_run_metrics,
)
from auv_drake.scenario import Scenario

__all__ = [
    "PAPER_TABLE_5",
    "PAPER_TABLE_6",
    "PAPER_ORDER",
    "analysis_notes",
    "design_section",
    "summary_markdown",
    "warnings_section",
]

Runs = Mapping[str, RunMetrics]

PAPER_TABLE_5 = {  # max position deviation (m), max pitch (deg), max yaw (deg)
    "mpc": (0.38, 3.45, 3.45),
    "rtmpc": (0.12, 0.58, 1.07),
    "atmpc": (0.04, 0.57, 0.45),
}
PAPER_TABLE_6 = {  # mean, max controller time per step (ms), MATLAB quadprog on a Threadripper 3995WX
    "mpc": (7.27, 7.25),
    "rtmpc": (7.34, 7.88),
    "atmpc": (10.25, 11.35),
}
PAPER_ORDER = ("atmpc", "rtmpc", "mpc")  # the paper's claim: atmpc < rtmpc < mpc (Table 5)
TUBE_CONTROLLERS = ("rtmpc", "atmpc")
CHANNELS = ("surge", "heading", "depth")
EARLY_PEAK_S = 2.0  # a phase maximum this close to the phase start counts as "at its start"
BOUND_TOLERANCE = 1e-3  # relative: a peak within 0.1 % of its bound is "on the bound"


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, (float, np.floating)):
        return f"{value:.{digits}f}" if np.isfinite(value) else "–"
    return str(value)


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100.0 * value:.1f} %"


def _code(names: Sequence[str]) -> str:
    return ", ".join(f"`{n}`" for n in names)


def _ranked(values: Mapping[str, float], digits: int = 3, unit: str = "") -> str:
    """``a (0.100) < b (0.200) ≈ c (0.200)``: ascending, ``≈`` where equal at the shown precision."""
    ranked = sorted(values, key=lambda n: values[n])
    parts = [f"{ranked[0]} ({values[ranked[0]]:.{digits}f}{unit})"]
    for before, name in zip(ranked, ranked[1:]):
        sign = "<" if round(values[before], digits) < round(values[name], digits) else "≈"
        parts.append(f"{sign} {name} ({values[name]:.{digits}f}{unit})")
    return " ".join(parts)


def _count(value: Any) -> str:
    """A count or figure as text, ``–`` where missing."""
    return "–" if value is None else str(value)


def _path(m: RunMetrics) -> PathFollowing:
    return m.path_following or PathFollowing()


def _figure(runs: Runs, name: str, key: str, phase: str | None) -> Any:
    """The deviation figure ``key`` of ``phase`` of controller ``name`` (``None`` without that run)."""
    return runs[name].figure(key, phase) if name in runs else None


def _values(runs: Runs, key: str, phase: str | None, names: Sequence[str] | None = None) -> dict[str, float]:
    """The measured ``key`` (in ``phase``, or the whole run) per controller, where present."""
    out = {}
    for name in names if names is not None else runs:
        value = _figure(runs, name, key, phase)
        if value is not None:
            out[name] = float(value)
    return out


def _ordering(runs: Runs, key: str, phase: str | None, digits: int = 3) -> str:
    """Whether the paper's ``atmpc < rtmpc < mpc`` holds for ``key``, with the measured values."""
    values = _values(runs, key, phase, PAPER_ORDER)
    if len(values) < len(PAPER_ORDER):
        missing = [n for n in PAPER_ORDER if n not in values]
        return f"not measured (no figure for {_code(missing)})"
    rounded = [round(values[n], digits) for n in PAPER_ORDER]
    holds = rounded[0] < rounded[1] < rounded[2]
    return f"{'holds' if holds else 'does not hold'}: measured {_ranked(values, digits)}"


def _phase_label(runs: Runs, phase: str) -> str:
    start = next((m.phase(phase).start_s for m in runs.values() if m.phase(phase).start_s is not None), None)
    return f"t ≥ {start:.0f} s" if start is not None else phase.replace("_", " ")


def _preconditions_line(name: str, m: RunMetrics) -> str | None:
    """One line per tube controller: how often each certificate precondition held (``metrics.json``)."""
    cert = m.certificate
    if cert is None or not cert.tube_steps:
        return None
    pre = cert.preconditions
    low, high = cert.speed_range_m_s
    box = " / ".join(_pct(pre.nominal_box.of(c)) for c in CHANNELS)
    inputs = pre.nominal_input or ChannelFigures()
    input_text = " / ".join(_pct(inputs.of(c)) for c in CHANNELS)
    hold = _pct(pre.hold_error) if pre.hold_error is not None else "not computable from the logs"
    current = ""
    if pre.current_error is not None and cert.current_error_bound_m_s:
        along, across = cert.current_error_bound_m_s
        current = (f"; current error within the covered {along:.3g} m/s along and {across:.3g} m/s across "
                   f"the body {_pct(pre.current_error)}")
    return (
        f"- `{name}`, {cert.tube_steps} tube-mode steps: surge speed (water-relative) in the certified "
        f"[{low:.3f}, {high:.3f}] m/s on {_pct(pre.speed_range)}; nominal inside the box over which "
        f"the additive mismatch bound was computed surge / heading / depth {box}; nominal input "
        f"within its tightened bound {input_text}{current}; hold error: {hold} (the sampled-data argument is "
        "by simulation, `docs/design.md` §11)."
    )


def _path_following_table(scenario: Scenario, runs: Runs) -> list[str]:
    """The per-controller path-following table (``metrics.json`` ``path_following``, ``docs/metrics.md``)."""
    sim = scenario.simulation
    lines = [
        "",
        "Path following (`docs/metrics.md`): cross-track is the distance to the nearest point of the path's "
        "geometry, the along-track lag the arc length from that point to the timed reference point (positive: "
        f"behind the timetable). Acquired from the first time after which the cross-track stays ≤ "
        f"{sim.acquisition_threshold_m:g} m to the end of the run; steady from acquisition + "
        f"{sim.steady_after_acquisition_s:g} s; lost: cross-track above {sim.lost_path_cross_track_m:g} m after the "
        "path was first reached.",
        "",
        "| controller | acquisition (s) | cross-track steady max (m) | cross-track steady RMS (m) |"
        " lag steady max abs (m) | lag final (m) |"
        f" lag at t = {sim.tracking_phase_start_s:g} s (m) | cross-track max after reaching (m) | lost path |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in runs.items():
        pf = _path(m)
        lost = pf.lost_path
        lines.append(
            f"| {name} | {_fmt(pf.acquisition_time_s, 2)} | {_fmt(pf.cross_track_steady_max_m)} |"
            f" {_fmt(pf.cross_track_steady_rms_m)} | {_fmt(pf.along_track_lag_steady_max_m)} |"
            f" {_fmt(pf.along_track_lag_final_m)} | {_fmt(pf.along_track_lag_at_tracking_start_m)} |"
            f" {_fmt(pf.cross_track_max_after_acquisition_m)} |"
            f" {'–' if lost is None else ('yes' if lost else 'no')} |"
        )
    return lines


def _path_following_note(runs: Runs) -> str | None:
    """Steady cross-track against steady along-track lag (``docs/metrics.md``), acquisition and lost path."""
    cross = {n: v for n, m in runs.items() if (v := _path(m).cross_track_steady_max_m) is not None}
    if not cross:
        return None
    never = [n for n, m in runs.items() if _path(m).acquisition_time_s is None]
    lost = [n for n, m in runs.items() if _path(m).lost_path]
    lag = {n: _path(runs[n]).along_track_lag_steady_max_m for n in cross}
    text = (f"- Path following, steady cross-track maxima: {_ranked(cross)}; steady along-track lag maxima "
            + ", ".join(f"`{n}` {v:.3f} m" for n, v in lag.items() if v is not None) + ".")
    lateness = [n for n in cross if lag.get(n) is not None and lag[n] > cross[n]]
    if lateness:
        text += (f" For {_code(lateness)} the steady lag exceeds the steady cross-track: more of the timed deviation "
                 "is lateness along the path than distance from it.")
    if never:
        text += f" Never acquired (cross-track above the threshold at the end): {_code(never)}."
    if lost:
        text += f" Lost the path after reaching it: {_code(lost)}."
    return text


def summary_markdown(scenario: Scenario, metrics: Mapping[str, Mapping[str, Any] | RunMetrics],
                     notes: Sequence[str] = ()) -> str:
    """Tables 5 and 6 analogues beside the paper's numbers, the robustness figures and the notes.

    Parameters
    ----------
    scenario
        The scenario as run (disturbance scale resolved).
    metrics
        ``metrics.json`` per controller, as mappings or :class:`RunMetrics` (any subset of ``mpc``,
        ``rtmpc``, ``atmpc``, ``ilos-pid``; figures a run lacks are shown as ``–``).
    notes
        Analysis lines (:func:`analysis_notes`), appended under "Analysis".

    Returns
    -------
    str
        The Markdown text of ``summary.md``.
    """
    runs = as_run_metrics(metrics)
    lines = [*_header_lines(scenario, runs), *_table5_lines(runs), *_steady_phase_lines(runs)]
    lines += _path_following_table(scenario, runs)
    lines += _table6_lines(runs)
    lines += _robustness_lines(runs)
    lines += _claim_lines(runs)
    if notes:
        lines += ["", "## Analysis", "", *notes]
    return "\n".join(lines) + "\n"


def _header_lines(scenario: Scenario, runs: Runs) -> list[str]:
    """Title, description and the run's settings."""
    first = next(iter(runs.values()), RunMetrics())
    sim = scenario.simulation
    u0 = float(scenario.initial.state()[5])
    return [
        f"# Comparison on scenario `{scenario.name}`",
        "",
        scenario.description.strip(),
        "",
        f"Disturbance scale {scenario.disturbance.scale:.3f} × the paper's τ_d; δ_CD = "
        f"{scenario.vehicle.delta_cd}; duration {_fmt(first.duration_s, 0)} s. Tracking phase: "
        f"t ≥ {sim.tracking_phase_start_s:.0f} s, steady phase: t ≥ {sim.steady_phase_start_s:.0f} s (the vehicle "
        f"starts at u = {u0:.2f} m/s; `docs/design.md` §3). The paper's Table 5 is compared with the "
        "tracking-phase figures. Course: direction of the over-ground velocity against the path tangent.",
    ]


def _table5_lines(runs: Runs) -> list[str]:
    """The Table 5 analogue: maximum deviations, whole run and tracking phase, beside the paper's."""
    lines = [
        "",
        "## Table 5 analogue: maximum deviations",
        "",
        "| controller | position (m) whole run | position (m) tracking phase | paper | pitch (°) tracking | paper"
        " | yaw (°) tracking | paper | course (°) tracking |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in runs.items():
        paper = PAPER_TABLE_5.get(name, (None, None, None))
        tp = m.phase("tracking_phase")
        lines.append(
            f"| {name} | {_fmt(m.max_position_deviation_m)} | {_fmt(tp.max_position_deviation_m)}"
            f" | {_fmt(paper[0], 2)} | {_fmt(tp.max_pitch_deviation_deg, 2)} | {_fmt(paper[1], 2)}"
            f" | {_fmt(tp.max_yaw_deviation_deg, 2)} | {_fmt(paper[2], 2)}"
            f" | {_fmt(tp.max_course_deviation_deg, 2)} |"
        )
    return lines


def _steady_phase_lines(runs: Runs) -> list[str]:
    """The steady-phase maxima per controller."""
    lines = [
        "",
        f"Steady phase ({_phase_label(runs, 'steady_phase')}):",
        "",
        "| controller | position (m) | x / y / z (m) | pitch (°) | yaw (°) | course (°) |",
        "|---|---|---|---|---|---|",
    ]
    for name, m in runs.items():
        sp = m.phase("steady_phase")
        axes = sp.max_axis_deviation_m or AxisDeviation()
        lines.append(
            f"| {name} | {_fmt(sp.max_position_deviation_m)} | "
            f"{_fmt(axes.x)} / {_fmt(axes.y)} / {_fmt(axes.z)} | "
            f"{_fmt(sp.max_pitch_deviation_deg, 2)} | {_fmt(sp.max_yaw_deviation_deg, 2)} | "
            f"{_fmt(sp.max_course_deviation_deg, 2)} |"
        )
    return lines


def _table6_lines(runs: Runs) -> list[str]:
    """The per-axis tracking-phase line and the Table 6 analogue (controller time per step)."""

    def axes(m: RunMetrics) -> AxisDeviation:
        return m.phase("tracking_phase").max_axis_deviation_m or AxisDeviation()

    lines = [
        "",
        "Per axis, tracking phase (m): "
        + "; ".join(f"{n}: x {_fmt(axes(m).x)}, y {_fmt(axes(m).y)}, z {_fmt(axes(m).z)}" for n, m in runs.items()),
        "",
        "## Table 6 analogue: controller time per control step",
        "",
        "| controller | mean (ms) | median (ms) | p99 (ms) | max (ms) | paper mean | paper max | real-time factor |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, m in runs.items():
        st = m.step_time_ms or TimingSummary()
        paper = PAPER_TABLE_6.get(name, (None, None))
        lines.append(
            f"| {name} | {_fmt(st.mean)} | {_fmt(st.median)} | {_fmt(st.p99)} | "
            f"{_fmt(st.max)} | {_fmt(paper[0], 2)} | {_fmt(paper[1], 2)} | "
            f"{_fmt(m.realtime_factor, 0)} |"
        )
    return lines


def _robustness_table(runs: Runs) -> list[str]:
    """Violations, containment, fallbacks and trigger counts per controller."""
    lines = [
        "",
        "## Robustness",
        "",
        "| controller | violations state / input / rate (tube-mode steps; mpc: after start-up)"
        " | containment surge / heading / depth |"
        " fallbacks | QP failures | steps startup / rigid / adaptive | switches (to rigid / to adaptive) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in runs.items():
        cv = m.constraint_violations
        tc = m.tube_containment or ChannelFigures()
        tr = m.trigger
        counts = "– / – / –" if cv is None else f"{_count(cv.state)} / {_count(cv.input)} / {_count(cv.rate)}"
        steps = ("– / – / –" if tr is None else
                 f"{_count(tr.startup_steps)} / {_count(tr.rigid_steps)} / {_count(tr.adaptive_steps)}")
        switches = ("– (– / –)" if tr is None else
                    f"{_count(tr.switches)} ({_count(tr.switches_to_rigid)} / {_count(tr.switches_to_adaptive)})")
        lines.append(
            f"| {name} | {counts} | {_fmt(tc.surge)} / {_fmt(tc.heading)} / {_fmt(tc.depth)} | "
            f"{_count(m.fallbacks)} | {_count(m.qp_failures)} | {steps} | {switches} |"
        )
    return lines


def _robustness_lines(runs: Runs) -> list[str]:
    """The robustness table, what its counts mean, the certificate preconditions and fractions."""
    lines = _robustness_table(runs)
    counted = [n for n, m in runs.items() if m.constraint_violations is not None]
    if counted:
        feasibility = "; ".join(
            f"`{n}` {_count(runs[n].qp_failures)} QP failures, {_count(runs[n].fallbacks)} fallbacks" for n in counted
        )
        lines += [
            "",
            "The input and rate counts are structural: each channel QP imposes its stage-0 input and rate rows on "
            "the applied input (`ū_0 + K z_k` in tube mode, `docs/design.md` §9), so wherever a channel QP "
            f"succeeds they hold by construction and the counts show feasibility ({feasibility}). The state "
            "count is the measured one.",
        ]
    uncounted = [n for n, m in runs.items() if m.constraint_violations is None]
    if uncounted:
        lines += ["", f"Not counted (no offline synthesis behind the controller): {_code(uncounted)}."]
    precondition_lines = [line for n, m in runs.items() if (line := _preconditions_line(n, m))]
    if precondition_lines:
        lines += [
            "",
            "Certificate preconditions (`docs/design.md` §11), fraction of tube-mode steps on which each held:",
            "",
            *precondition_lines,
        ]
    cert = next((m.certified_fraction for m in runs.values() if m.certified_fraction is not None), None)
    if cert is not None:
        lines += [
            "",
            "Certified fraction of the computed mismatch bound per channel: "
            + ", ".join(f"{c} {cert.of(c):.3f}" for c in CHANNELS),
        ]
    return lines


def _claim_lines(runs: Runs) -> list[str]:
    """Whether the paper's ordering ``atmpc < rtmpc < mpc`` holds, per phase and figure."""
    tracking, steady = _phase_label(runs, "tracking_phase"), _phase_label(runs, "steady_phase")
    lines = [
        "",
        "## The paper's claim",
        "",
        "The paper claims `atmpc < rtmpc < mpc` in maximum position deviation (Table 5).",
        "",
        f"- Tracking phase ({tracking}), position: {_ordering(runs, 'max_position_deviation_m', 'tracking_phase')}.",
        f"- Tracking phase, pitch: {_ordering(runs, 'max_pitch_deviation_deg', 'tracking_phase')}.",
        f"- Tracking phase, yaw: {_ordering(runs, 'max_yaw_deviation_deg', 'tracking_phase')}.",
        f"- Tracking phase, course: {_ordering(runs, 'max_course_deviation_deg', 'tracking_phase')}.",
        f"- Steady phase ({steady}), position: {_ordering(runs, 'max_position_deviation_m', 'steady_phase')}.",
        f"- Steady phase, pitch: {_ordering(runs, 'max_pitch_deviation_deg', 'steady_phase')}.",
        f"- Steady phase, yaw: {_ordering(runs, 'max_yaw_deviation_deg', 'steady_phase')}.",
        f"- Steady phase, course: {_ordering(runs, 'max_course_deviation_deg', 'steady_phase')}.",
        f"- Whole run, position: {_ordering(runs, 'max_position_deviation_m', None)}.",
    ]
    others = [n for n in runs if n not in PAPER_ORDER]
    if others:
        for phase, label in (("tracking_phase", "tracking phase"), ("steady_phase", "steady phase")):
            values = _values(runs, "max_position_deviation_m", phase)
            if len(values) > 1:
                lines.append(f"- Every controller, {label} position (not in the paper: {_code(others)}): "
                             f"{_ranked(values)}.")
    return lines


def design_section(synthesis: Any) -> list[str]:
    """``summary.md`` lines: how the design followed from the mission, and what binds each certificate
    (``docs/design.md`` §14)."""
    design = dict(getattr(synthesis, "design", {}) or {})
    if not design:
        return []
    lines = ["", "## Design from the mission", "", "| knob | value | how |", "|---|---|---|"]
    for choice in design.get("choices", ()):
        value = choice["value"]
        if isinstance(value, list):
            shown = ", ".join(f"{v:.4g}" for v in value)
        elif isinstance(value, float):
            shown = f"{value:.4g}"
        else:
            shown = str(value)
        how = choice["reason"] if choice["derived"] else "override (set in the scenario)"
        lines.append(f"| `{choice['field']}` | {shown} | {how} |")
    from auv_drake.metrics_certificate import binding_figures

    lines += ["", "What binds each certificate (the smallest fraction over the speed cells):", ""]
    for name, entry in binding_figures(synthesis).items():
        lines.append(f"- **{name}**: certified fraction {entry['certified_fraction']:.3f}; {entry.get('message', '')}")
    return lines


def warnings_section(warning_texts: Sequence[str]) -> list[str]:
    """``summary.md`` lines listing the run's warnings (empty list when there are none)."""
    if not warning_texts:
        return []
    return ["", "## Warnings", "", *[f"- {text}" for text in warning_texts]]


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


def _startup_notes(runs: Runs) -> list[str]:
    """Per run, where the tracking- and steady-phase maxima lie; then :func:`_early_peak_note`."""
    notes = []
    for name, m in runs.items():
        tp, sp = m.phase("tracking_phase"), m.phase("steady_phase")
        parts = []
        if tp.max_position_deviation_m is None:
            notes.append(f"- `{name}`: the run ({_fmt(m.duration_s, 0)} s) ends before the tracking phase "
                         f"(t ≥ {_fmt(tp.start_s, 0)} s): no phase figures.")
            continue
        axes = tp.max_axis_deviation_m or AxisDeviation()
        parts.append(
            f"tracking-phase maximum {tp.max_position_deviation_m:.3f} m at "
            f"t = {tp.max_position_deviation_time_s:.1f} s (x {_fmt(axes.x)} m, "
            f"y {_fmt(axes.y)} m, z {_fmt(axes.z)} m)"
        )
        if sp.max_position_deviation_m is None:
            parts.append(f"the run ends before the steady phase (t ≥ {_fmt(sp.start_s, 0)} s)")
        else:
            parts.append(f"steady-phase (t ≥ {sp.start_s:.0f} s) maximum {sp.max_position_deviation_m:.3f} m "
                         f"at t = {sp.max_position_deviation_time_s:.1f} s")
        notes.append(f"- `{name}`: " + "; ".join(parts) + ".")
    early = _early_peak_note(runs)
    return notes + ([early] if early else [])


def _early_peak_note(runs: Runs) -> str | None:
    """The runs whose tracking-phase maximum lies right at the phase start, against their steady maximum."""
    early = {}
    for name, m in runs.items():
        tp = m.phase("tracking_phase")
        if tp.max_position_deviation_time_s is not None and \
                tp.max_position_deviation_time_s < tp.start_s + EARLY_PEAK_S:
            steady = m.phase("steady_phase").max_position_deviation_m
            early[name] = None if steady is None else steady / tp.max_position_deviation_m
    if not early:
        return None
    start = runs[next(iter(early))].phase("tracking_phase").start_s
    text = (f"- For {_code(list(early))} the tracking-phase maximum lies within {EARLY_PEAK_S:.0f} s of the "
            f"phase start (t = {start:.0f} s)")
    ratios = {n: r for n, r in early.items() if r is not None}
    if ratios:
        text += ("; the steady-phase maximum is "
                 + ", ".join(f"{r:.0%} of it (`{n}`)" for n, r in ratios.items()))
        decayed = [n for n, r in ratios.items() if r < 0.5]
        if decayed:
            text += (f". For {_code(decayed)} the tracking-phase figure is therefore set by the decay of the "
                     "start-up error, not by the steady tracking")
    return text + "."


def _peaks(runs: Runs, channel: str, item: str, index: int | None = None) -> dict[str, float]:
    out = {}
    for name in TUBE_CONTROLLERS:
        cert = runs[name].certificate if name in runs else None
        peak = None if cert is None else cert.nominal_peak(channel, item)
        if peak is not None:
            out[name] = float(peak if index is None else peak[index])
    return out


def _surge_note(runs: Runs, synthesis: Any) -> str:
    surge = synthesis.channel("surge").tightening
    text = (f"- Surge: the certified tube leaves the tube controllers' nominal |F̄_x| ≤ "
            f"{surge.input_max_tightened:.2f} N (of {surge.input_max:.0f}) and |ΔF̄_x| ≤ "
            f"{surge.rate_max_tightened:.2f} N/step (of {surge.rate_max:.0f})"
            + ("; `mpc` may use the whole range." if "mpc" in runs else "."))
    peaks = _peaks(runs, "surge", "input")
    if peaks:
        text += " Nominal thrust peaks in tube mode: " + ", ".join(
            f"`{n}` {_bound_text(p, surge.input_max_tightened, 'N', 2)}" for n, p in peaks.items()) + "."
    mpc = _figure(runs, "mpc", "max_position_deviation_m", "tracking_phase")
    tube = _values(runs, "max_position_deviation_m", "tracking_phase", TUBE_CONTROLLERS)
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


def _heading_note(runs: Runs, synthesis: Any) -> str:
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
    yaw = _values(runs, "max_yaw_deviation_deg", "tracking_phase", TUBE_CONTROLLERS)
    course = _values(runs, "max_course_deviation_deg", "tracking_phase", TUBE_CONTROLLERS)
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


def _certificate_note(runs: Runs, synthesis: Any) -> str:
    fractions = synthesis.certified_fractions()
    partial = [c for c, f in fractions.items() if f < 1.0 - 1e-9]
    scale = next(iter(runs.values()), RunMetrics()).disturbance_scale
    cells = getattr(synthesis, "speed_cells", ())
    text = ("- Certified fraction of the computed mismatch bound: "
            + ", ".join(f"{c} {f:.3f}" for c, f in fractions.items())
            + (f" (heading and depth: the smallest over {len(cells)} speed cells)" if cells else "")
            + f" (disturbance scale of this run {_fmt(scale)}). ")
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
                 + (f"certified in {_code(certified)}." if certified else "no channel certifies them."))
    return text


def _paper_figure_note(runs: Runs, synthesis: Any) -> str | None:
    if "atmpc" not in runs:
        return None
    paper = PAPER_TABLE_5["atmpc"][0]
    steady = _figure(runs, "atmpc", "max_position_deviation_m", "steady_phase")
    tracking = _figure(runs, "atmpc", "max_position_deviation_m", "tracking_phase")
    if steady is None:
        return (f"- The run ends before the steady phase, so `atmpc`'s steady-phase position is not measured and "
                f"is not compared with the paper's {paper:.2f} m.")
    relation = "above" if round(steady, 3) > paper else "below" if round(steady, 3) < paper else "equal to"
    text = (f"- `atmpc`'s steady-phase position maximum, {steady:.3f} m ({steady / paper:.1f} × the paper's "
            f"{paper:.2f} m), is {relation} the paper's figure")
    if tracking is not None:
        text += f" (tracking phase: {tracking:.3f} m)"
    if synthesis is not None:
        certified = synthesis.certified_fraction >= 1.0 - 1e-9
        text += (", with every channel certified for the whole bound" if certified
                 else ", in a run whose tube is not certified for the whole bound in every channel")
    return text + "."


def _attitude_note(runs: Runs, current: bool = False) -> str | None:
    phase = "steady_phase"
    pitch = _values(runs, "max_pitch_deviation_deg", phase)
    if not pitch:
        phase = "tracking_phase"
        pitch = _values(runs, "max_pitch_deviation_deg", phase)
    if not pitch:
        return None
    label = phase.replace("_", "-")
    paper = [p[1] for p in PAPER_TABLE_5.values()]
    low, high = min(paper), max(paper)
    largest = max(pitch, key=pitch.get)
    text = f"- Attitude, {label} pitch maxima: {_ranked(pitch, 2, '°')}. "
    every = "All are" if len(pitch) > 1 else "It is"
    if pitch[largest] < low:
        text += f"{every} below the paper's smallest pitch figure ({low:.2f}°)."
    elif min(pitch.values()) > high:
        text += f"{every} above the paper's largest pitch figure ({high:.2f}°)."
    else:
        inside = [n for n, v in pitch.items() if low <= v <= high]
        above = [n for n, v in pitch.items() if v > high]
        below = [n for n, v in pitch.items() if v < low]
        groups = ((below, f"below {low:.2f}°"), (inside, f"within {low:.2f}–{high:.2f}°"),
                  (above, f"above {high:.2f}°"))
        parts = [f"{_code(group)} {where}" for group, where in groups if group]
        text += "Against the paper's pitch range: " + "; ".join(parts) + "."
    yaw = _values(runs, "max_yaw_deviation_deg", phase)
    course = _values(runs, "max_course_deviation_deg", phase)
    both = [n for n in yaw if n in course]
    if both:
        text += (f" {label.capitalize()} yaw / course maxima: "
                 + ", ".join(f"`{n}` {yaw[n]:.2f}° / {course[n]:.2f}°" for n in both) + ".")
        crab = [n for n in both if round(course[n], 2) < round(yaw[n], 2)]
        if crab:
            text += (f" For {_code(crab)} the course follows the tangent more closely than the yaw: the difference "
                     "is the angle between heading and the direction of travel ("
                     + ("sideslip and the crab angle against this run's current)." if current
                        else "sideslip; this run has no current)."))
    return text


def _robustness_note(runs: Runs) -> str | None:
    counted = {n: m for n, m in runs.items() if m.constraint_violations is not None}
    if not counted:
        return None
    states = {n: int(m.constraint_violations.state) for n, m in counted.items()}
    bad = [n for n, v in states.items() if v > 0]
    clean = [n for n, v in states.items() if v == 0]
    parts = [f"`{n}` on {states[n]} of {_count(counted[n].controlled_steps)} counted steps" for n in bad]
    steps = ", ".join(f"`{n}` {_count(counted[n].controlled_steps)}" for n in clean)
    text = "- Robustness: measured state-box violations: " + (
        "; ".join(parts) if parts else f"none (counted steps: {steps})")
    if clean and bad:
        text += f"; {_code(clean)} on none"
    text += "."
    tube_clean = [n for n in TUBE_CONTROLLERS if n in clean]
    if "mpc" in bad and tube_clean:
        mpc = _figure(runs, "mpc", "max_position_deviation_m", "tracking_phase")
        tube = _values(runs, "max_position_deviation_m", "tracking_phase", tube_clean)
        text += f" {_code(tube_clean)} keep the state boxes where `mpc` does not"
        if mpc is not None and tube:
            worse = [n for n, v in tube.items() if round(v, 3) > round(mpc, 3)]
            text += (f"; {_code(worse)} {'has' if len(worse) == 1 else 'have'} a larger tracking-phase position "
                     f"maximum than `mpc` ({mpc:.3f} m)" if worse
                     else f", without a larger tracking-phase position maximum than `mpc` ({mpc:.3f} m)")
        text += "."
    structural = [n for n, m in counted.items() if m.constraint_violations.any_structural()]
    if structural:
        text += (f" {_code(structural)} also count input or rate violations, which a succeeding channel QP excludes: "
                 + ", ".join(f"`{n}` {_count(runs[n].qp_failures)} QP failures / "
                             f"{_count(runs[n].fallbacks)} fallbacks" for n in structural) + ".")
    return text


def _trigger_note(runs: Runs) -> list[str]:
    notes = []
    for name, m in runs.items():
        tr = m.trigger
        if tr is None:
            continue
        startup = tr.startup_steps or 0
        if tr.tube_steps == 0:
            notes.append(f"- Trigger, `{name}`: start-up (no tube) on all {startup} steps.")
            continue
        notes.append(
            f"- Trigger, `{name}`: {startup} start-up steps, then rigid on "
            f"{tr.rigid_steps or 0} and adaptive on {tr.adaptive_steps or 0} of {tr.tube_steps} tube-mode "
            f"steps; {_count(tr.switches)} switches ({_count(tr.switches_to_rigid)} to rigid, "
            f"{_count(tr.switches_to_adaptive)} to adaptive)."
        )
    return notes


def _speed_cell_note(runs: Runs) -> list[str]:
    """Per tube controller: the speed cells it ran in and how often it switched between them."""
    notes = []
    for name, m in runs.items():
        cert = m.certificate
        cells = None if cert is None else cert.speed_cells
        if cells is None or len(cells.speed_ranges_m_s or ()) < 2 or not cert.tube_steps:
            continue
        ranges = cells.speed_ranges_m_s
        used = [f"{lo:.3g}–{hi:.3g} m/s: {n}" for (lo, hi), n in zip(ranges, cells.tube_steps, strict=False) if n]
        speed_ok = None if cert.preconditions is None else cert.preconditions.speed_range
        held = ("held on every tube step" if speed_ok == 1.0 else
                f"held on {_pct(speed_ok)} of the tube steps" if speed_ok is not None else "not measured")
        notes.append(f"- Speed cells, `{name}`: {cells.switches or 0} switches between {len(ranges)} cells "
                     f"(tube steps per cell used: {'; '.join(used)}); the speed range of the active cell {held}.")
    return notes


def _others_note(runs: Runs) -> list[str]:
    notes = []
    for name in (n for n in runs if n not in PAPER_ORDER):
        parts = []
        for phase, label in (("tracking_phase", "tracking"), ("steady_phase", "steady")):
            values = _values(runs, "max_position_deviation_m", phase)
            if name in values and len(values) > 1:
                rank = sorted(values, key=lambda n: values[n]).index(name) + 1
                parts.append(f"{label}-phase position rank {rank} of {len(values)} ({values[name]:.3f} m)")
        if parts:
            notes.append(f"- `{name}` (no tube, no paper figures): " + "; ".join(parts) + ".")
    return notes


def analysis_notes(scenario: Scenario, metrics: Mapping[str, Mapping[str, Any] | RunMetrics],
                   synthesis: Any) -> list[str]:
    """Why the measured ordering is what it is, in sentences built from the measured numbers.

    Every sentence is computed from ``metrics`` (``metrics.json`` per controller), the scenario and
    the offline synthesis: orderings and comparisons are evaluated, and a sentence whose figures are
    missing (a phase the run does not reach, a controller without tube entries) is left out or says
    what is missing.

    Parameters
    ----------
    scenario
        The scenario as run.
    metrics
        ``metrics.json`` per controller, as mappings or :class:`RunMetrics` (any subset of ``mpc``,
        ``rtmpc``, ``atmpc``, ``ilos-pid``).
    synthesis
        The offline synthesis (``TubeSynthesis``) or ``None``, which leaves out the sentences on the
        tube sets.

    Returns
    -------
    list of str
        Markdown bullet lines.
    """
    if not metrics:
        return []
    runs = as_run_metrics(metrics)
    notes = _startup_notes(runs)
    if synthesis is not None:
        notes.append(_surge_note(runs, synthesis))
        notes.append(_heading_note(runs, synthesis))
        notes.append(_certificate_note(runs, synthesis))
    current = bool(np.any(np.asarray(scenario.disturbance.current_velocity_m_s, float)))
    for note in (_paper_figure_note(runs, synthesis), _attitude_note(runs, current),
                 _path_following_note(runs), _robustness_note(runs)):
        if note:
            notes.append(note)
    notes += _trigger_note(runs)
    notes += _speed_cell_note(runs)
    notes += _others_note(runs)
    return notes

