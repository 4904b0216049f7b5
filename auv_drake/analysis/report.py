"""The comparison's report: the tables of ``summary.md`` and its sections on the design and warnings.

Every table and sentence is built from the measured figures of the runs (``metrics.json`` per
controller, read as :class:`auv_drake.analysis.records.RunMetrics`), the scenario and the offline
synthesis: orderings and comparisons are computed, and a statement whose figures are missing (a run
shorter than a phase, a controller without a tube) is left out or says what is missing. The
"Analysis" lines are written by :mod:`auv_drake.analysis.report_notes`, on the values of
:mod:`auv_drake.analysis.report_values`; the runs themselves are made by
:func:`auv_drake.compare.run_comparison`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from auv_drake.analysis.records import (
    AxisDeviation,
    ChannelFigures,
    RunMetrics,
    TimingSummary,
    as_run_metrics,
)
from auv_drake.analysis.report_values import (
    CHANNELS,
    PAPER_ORDER,
    PAPER_TABLE_5,
    PAPER_TABLE_6,
    Runs,
    code_names,
    figure_per_controller,
    format_count,
    format_percent,
    format_value,
    path_figures,
    phase_label,
    ranked_text,
)
from auv_drake.scenario import Scenario

__all__ = [
    "design_section",
    "summary_markdown",
    "warnings_section",
]


def _ordering(runs: Runs, key: str, phase: str | None, digits: int = 3) -> str:
    """Whether the paper's ``atmpc < rtmpc < mpc`` holds for ``key``, with the measured values."""
    values = figure_per_controller(runs, key, phase, PAPER_ORDER)
    if len(values) < len(PAPER_ORDER):
        missing = [n for n in PAPER_ORDER if n not in values]
        return f"not measured (no figure for {code_names(missing)})"
    rounded = [round(values[n], digits) for n in PAPER_ORDER]
    holds = rounded[0] < rounded[1] < rounded[2]
    return f"{'holds' if holds else 'does not hold'}: measured {ranked_text(values, digits)}"


def _preconditions_line(name: str, m: RunMetrics) -> str | None:
    """One line per tube controller: how often each certificate precondition held (``metrics.json``)."""
    cert = m.certificate
    if cert is None or not cert.tube_steps:
        return None
    pre = cert.preconditions
    low, high = cert.speed_range_m_s
    box = " / ".join(format_percent(pre.nominal_box.of(c)) for c in CHANNELS)
    inputs = pre.nominal_input or ChannelFigures()
    input_text = " / ".join(format_percent(inputs.of(c)) for c in CHANNELS)
    hold = format_percent(pre.hold_error) if pre.hold_error is not None else "not computable from the logs"
    current = ""
    if pre.current_error is not None and cert.current_error_bound_m_s:
        along, across = cert.current_error_bound_m_s
        current = (f"; current error within the covered {along:.3g} m/s along and {across:.3g} m/s across "
                   f"the body {format_percent(pre.current_error)}")
    return (
        f"- `{name}`, {cert.tube_steps} tube-mode steps: surge speed (water-relative) in the certified "
        f"[{low:.3f}, {high:.3f}] m/s on {format_percent(pre.speed_range)}; nominal inside the box over which "
        f"the additive mismatch bound was computed surge / heading / depth {box}; nominal input "
        f"within its tightened bound {input_text}{current}; hold error: {hold} (the sampled-data argument is "
        "by simulation, `docs/design.md` §11)."
    )


def _table(headings: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    """A Markdown table: the heading row, the separator and one row of cells per entry of ``rows``."""
    lines = ["| " + " | ".join(headings) + " |", "|" + "---|" * len(headings)]
    lines += ["| " + " | ".join(cells) + " |" for cells in rows]
    return lines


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
    ]

    def row(name: str, m: RunMetrics) -> list[str]:
        pf = path_figures(m)
        lost = pf.lost_path
        return [name, format_value(pf.acquisition_time_s, 2), format_value(pf.cross_track_steady_max_m),
                format_value(pf.cross_track_steady_rms_m), format_value(pf.along_track_lag_steady_max_m),
                format_value(pf.along_track_lag_final_m), format_value(pf.along_track_lag_at_tracking_start_m),
                format_value(pf.cross_track_max_after_acquisition_m),
                "–" if lost is None else ("yes" if lost else "no")]

    headings = ("controller", "acquisition (s)", "cross-track steady max (m)", "cross-track steady RMS (m)",
                "lag steady max abs (m)", "lag final (m)", f"lag at t = {sim.tracking_phase_start_s:g} s (m)",
                "cross-track max after reaching (m)", "lost path")
    return lines + _table(headings, (row(name, m) for name, m in runs.items()))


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
        Analysis lines (:func:`auv_drake.analysis.report_notes.analysis_notes`), appended under "Analysis".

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
        f"{scenario.vehicle.delta_cd}; duration {format_value(first.duration_s, 0)} s. Tracking phase: "
        f"t ≥ {sim.tracking_phase_start_s:.0f} s, steady phase: t ≥ {sim.steady_phase_start_s:.0f} s (the vehicle "
        f"starts at u = {u0:.2f} m/s; `docs/design.md` §3). The paper's Table 5 is compared with the "
        "tracking-phase figures. Course: direction of the over-ground velocity against the path tangent.",
    ]


def _table5_lines(runs: Runs) -> list[str]:
    """The Table 5 analogue: maximum deviations, whole run and tracking phase, beside the paper's."""

    def row(name: str, m: RunMetrics) -> list[str]:
        paper = PAPER_TABLE_5.get(name, (None, None, None))
        tp = m.phase("tracking_phase")
        return [name, format_value(m.max_position_deviation_m), format_value(tp.max_position_deviation_m),
                format_value(paper[0], 2), format_value(tp.max_pitch_deviation_deg, 2), format_value(paper[1], 2),
                format_value(tp.max_yaw_deviation_deg, 2), format_value(paper[2], 2),
                format_value(tp.max_course_deviation_deg, 2)]

    headings = ("controller", "position (m) whole run", "position (m) tracking phase", "paper", "pitch (°) tracking",
                "paper", "yaw (°) tracking", "paper", "course (°) tracking")
    return ["", "## Table 5 analogue: maximum deviations", "",
            *_table(headings, (row(name, m) for name, m in runs.items()))]


def _steady_phase_lines(runs: Runs) -> list[str]:
    """The steady-phase maxima per controller."""

    def row(name: str, m: RunMetrics) -> list[str]:
        sp = m.phase("steady_phase")
        axes = sp.max_axis_deviation_m or AxisDeviation()
        return [name, format_value(sp.max_position_deviation_m),
                f"{format_value(axes.x)} / {format_value(axes.y)} / {format_value(axes.z)}",
                format_value(sp.max_pitch_deviation_deg, 2), format_value(sp.max_yaw_deviation_deg, 2),
                format_value(sp.max_course_deviation_deg, 2)]

    headings = ("controller", "position (m)", "x / y / z (m)", "pitch (°)", "yaw (°)", "course (°)")
    return ["", f"Steady phase ({phase_label(runs, 'steady_phase')}):", "",
            *_table(headings, (row(name, m) for name, m in runs.items()))]


def _table6_lines(runs: Runs) -> list[str]:
    """The per-axis tracking-phase line and the Table 6 analogue (controller time per step)."""

    def axes(m: RunMetrics) -> AxisDeviation:
        return m.phase("tracking_phase").max_axis_deviation_m or AxisDeviation()

    lines = [
        "",
        "Per axis, tracking phase (m): "
        + "; ".join(f"{n}: x {format_value(axes(m).x)}, y {format_value(axes(m).y)}, z {format_value(axes(m).z)}"
                    for n, m in runs.items()),
        "",
        "## Table 6 analogue: controller time per control step",
        "",
    ]

    def row(name: str, m: RunMetrics) -> list[str]:
        st = m.step_time_ms or TimingSummary()
        paper = PAPER_TABLE_6.get(name, (None, None))
        return [name, format_value(st.mean), format_value(st.median), format_value(st.p99), format_value(st.max),
                format_value(paper[0], 2), format_value(paper[1], 2), format_value(m.realtime_factor, 0)]

    headings = ("controller", "mean (ms)", "median (ms)", "p99 (ms)", "max (ms)", "paper mean", "paper max",
                "real-time factor")
    return lines + _table(headings, (row(name, m) for name, m in runs.items()))


def _robustness_table(runs: Runs) -> list[str]:
    """Violations, containment, fallbacks and trigger counts per controller."""

    def row(name: str, m: RunMetrics) -> list[str]:
        cv = m.constraint_violations
        tc = m.tube_containment or ChannelFigures()
        tr = m.trigger
        counts = ("– / – / –" if cv is None else
                  f"{format_count(cv.state)} / {format_count(cv.input)} / {format_count(cv.rate)}")
        steps = ("– / – / –" if tr is None else
                 f"{format_count(tr.startup_steps)} / {format_count(tr.rigid_steps)} / "
                 f"{format_count(tr.adaptive_steps)}")
        switches = ("– (– / –)" if tr is None else
                    f"{format_count(tr.switches)} ({format_count(tr.switches_to_rigid)} / "
                    f"{format_count(tr.switches_to_adaptive)})")
        containment = f"{format_value(tc.surge)} / {format_value(tc.heading)} / {format_value(tc.depth)}"
        return [name, counts, containment, format_count(m.fallbacks), format_count(m.qp_failures), steps, switches]

    headings = ("controller", "violations state / input / rate (tube-mode steps; mpc: after start-up)",
                "containment surge / heading / depth", "fallbacks", "QP failures", "steps startup / rigid / adaptive",
                "switches (to rigid / to adaptive)")
    return ["", "## Robustness", "", *_table(headings, (row(name, m) for name, m in runs.items()))]


def _robustness_lines(runs: Runs) -> list[str]:
    """The robustness table, what its counts mean, the certificate preconditions and fractions."""
    lines = _robustness_table(runs)
    counted = [n for n, m in runs.items() if m.constraint_violations is not None]
    if counted:
        feasibility = "; ".join(
            f"`{n}` {format_count(runs[n].qp_failures)} QP failures, {format_count(runs[n].fallbacks)} fallbacks"
            for n in counted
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
        lines += ["", f"Not counted (no offline synthesis behind the controller): {code_names(uncounted)}."]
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
    tracking, steady = phase_label(runs, "tracking_phase"), phase_label(runs, "steady_phase")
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
            values = figure_per_controller(runs, "max_position_deviation_m", phase)
            if len(values) > 1:
                lines.append(f"- Every controller, {label} position (not in the paper: {code_names(others)}): "
                             f"{ranked_text(values)}.")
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
