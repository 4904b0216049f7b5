"""The paper comparison: run ``mpc``, ``rtmpc``, ``atmpc`` (and the ``ilos-pid`` baseline) on one
scenario and write ``summary.json``, ``summary.md`` (Tables 5–6 analogues beside the paper's),
per-controller ``metrics.json``, the Fig. 3–7 analogues and ``recording.html``.

Every sentence of ``summary.md`` is built from the measured figures of the run (``metrics.json``),
the scenario and the offline synthesis: orderings and comparisons are computed, and a statement
whose figures are missing (a run shorter than a phase, a controller without a tube) is left out or
says what is missing.
"""

from __future__ import annotations

import contextlib
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from auv_drake.analysis.json_io import write_json
from auv_drake.metrics import compute_metrics
from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog, simulate
from auv_drake.synthesis.certified_scenario import resolve_synthesis

__all__ = ["PAPER_TABLE_5", "PAPER_TABLE_6", "analysis_notes", "run_comparison", "summary_markdown"]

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


def _get(metrics: Mapping[str, Any] | None, *path: str) -> Any:
    """``metrics[path[0]][path[1]]…``, or ``None`` where a level is missing."""
    value: Any = metrics
    for key in path:
        if not isinstance(value, Mapping) or key not in value:
            return None
        value = value[key]
    return value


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


def _values(metrics: Mapping[str, Mapping[str, Any]], key: str, phase: str | None,
            names: Sequence[str] | None = None) -> dict[str, float]:
    """The measured ``key`` (in ``phase``, or the whole run) per controller, where present."""
    out = {}
    for name in names if names is not None else metrics:
        if name in metrics:
            value = _get(metrics[name], *((phase, key) if phase else (key,)))
            if value is not None:
                out[name] = float(value)
    return out


def _ordering(metrics: Mapping[str, Mapping[str, Any]], key: str, phase: str | None, digits: int = 3) -> str:
    """Whether the paper's ``atmpc < rtmpc < mpc`` holds for ``key``, with the measured values."""
    values = _values(metrics, key, phase, PAPER_ORDER)
    if len(values) < len(PAPER_ORDER):
        missing = [n for n in PAPER_ORDER if n not in values]
        return f"not measured (no figure for {_code(missing)})"
    rounded = [round(values[n], digits) for n in PAPER_ORDER]
    holds = rounded[0] < rounded[1] < rounded[2]
    return f"{'holds' if holds else 'does not hold'}: measured {_ranked(values, digits)}"


def _phase_label(metrics: Mapping[str, Mapping[str, Any]], phase: str) -> str:
    start = next((_get(m, phase, "start_s") for m in metrics.values() if _get(m, phase, "start_s") is not None),
                 None)
    return f"t ≥ {start:.0f} s" if start is not None else phase.replace("_", " ")


def _preconditions_line(name: str, m: Mapping[str, Any]) -> str | None:
    """One line per tube controller: how often each certificate precondition held (``metrics.json``)."""
    cert = m.get("certificate")
    if not cert or not cert.get("tube_steps"):
        return None
    pre = cert["preconditions"]
    low, high = cert["speed_range_m_s"]
    box = " / ".join(_pct(pre["nominal_box"].get(c)) for c in CHANNELS)
    inputs = pre.get("nominal_input") or {}
    input_text = " / ".join(_pct(inputs.get(c)) for c in CHANNELS)
    hold = _pct(pre["hold_error"]) if pre.get("hold_error") is not None else "not computable from the logs"
    current = ""
    if pre.get("current_error") is not None and cert.get("current_error_bound_m_s"):
        along, across = cert["current_error_bound_m_s"]
        current = (f"; current error within the covered {along:.3g} m/s along and {across:.3g} m/s across "
                   f"the body {_pct(pre['current_error'])}")
    return (
        f"- `{name}`, {cert['tube_steps']} tube-mode steps: surge speed (water-relative) in the certified "
        f"[{low:.3f}, {high:.3f}] m/s on {_pct(pre['speed_range'])}; nominal inside the box over which "
        f"the additive mismatch bound was computed surge / heading / depth {box}; nominal input "
        f"within its tightened bound {input_text}{current}; hold error: {hold} (the sampled-data argument is "
        "by simulation, `docs/design.md` §11)."
    )


def _path_following_table(scenario: Scenario, metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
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
    for name, m in metrics.items():
        pf = m.get("path_following") or {}
        lost = pf.get("lost_path")
        lines.append(
            f"| {name} | {_fmt(pf.get('acquisition_time_s'), 2)} | {_fmt(pf.get('cross_track_steady_max_m'))} |"
            f" {_fmt(pf.get('cross_track_steady_rms_m'))} | {_fmt(pf.get('along_track_lag_steady_max_m'))} |"
            f" {_fmt(pf.get('along_track_lag_final_m'))} | {_fmt(pf.get('along_track_lag_at_tracking_start_m'))} |"
            f" {_fmt(pf.get('cross_track_max_after_acquisition_m'))} |"
            f" {'–' if lost is None else ('yes' if lost else 'no')} |"
        )
    return lines


def _path_following_note(metrics: Mapping[str, Mapping[str, Any]]) -> str | None:
    """Steady cross-track against steady along-track lag (``docs/metrics.md``), acquisition and lost path."""
    cross = {n: v for n, m in metrics.items()
             if (v := _get(m, "path_following", "cross_track_steady_max_m")) is not None}
    if not cross:
        return None
    never = [n for n, m in metrics.items() if _get(m, "path_following", "acquisition_time_s") is None]
    lost = [n for n, m in metrics.items() if _get(m, "path_following", "lost_path")]
    lag = {n: _get(metrics[n], "path_following", "along_track_lag_steady_max_m") for n in cross}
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


def summary_markdown(scenario: Scenario, metrics: dict[str, dict[str, Any]], notes: Sequence[str] = ()) -> str:
    """Tables 5 and 6 analogues beside the paper's numbers, the robustness figures and the notes.

    Parameters
    ----------
    scenario
        The scenario as run (disturbance scale resolved).
    metrics
        ``metrics.json`` per controller (any subset of ``mpc``, ``rtmpc``, ``atmpc``, ``ilos-pid``;
        figures a run lacks are shown as ``–``).
    notes
        Analysis lines (:func:`analysis_notes`), appended under "Analysis".

    Returns
    -------
    str
        The Markdown text of ``summary.md``.
    """
    first = next(iter(metrics.values()), {})
    duration = first.get("duration_s")
    sim = scenario.simulation
    u0 = float(scenario.initial.state()[5])
    lines = [
        f"# Comparison on scenario `{scenario.name}`",
        "",
        scenario.description.strip(),
        "",
        f"Disturbance scale {scenario.disturbance.scale:.3f} × the paper's τ_d; δ_CD = "
        f"{scenario.vehicle.delta_cd}; duration {_fmt(duration, 0)} s. Tracking phase: "
        f"t ≥ {sim.tracking_phase_start_s:.0f} s, steady phase: t ≥ {sim.steady_phase_start_s:.0f} s (the vehicle "
        f"starts at u = {u0:.2f} m/s; `docs/design.md` §3). The paper's Table 5 is compared with the "
        "tracking-phase figures. Course: direction of the over-ground velocity against the path tangent.",
        "",
        "## Table 5 analogue: maximum deviations",
        "",
        "| controller | position (m) whole run | position (m) tracking phase | paper | pitch (°) tracking | paper"
        " | yaw (°) tracking | paper | course (°) tracking |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        paper = PAPER_TABLE_5.get(name, (None, None, None))
        tp = m.get("tracking_phase", {})
        lines.append(
            f"| {name} | {_fmt(m.get('max_position_deviation_m'))} | {_fmt(tp.get('max_position_deviation_m'))}"
            f" | {_fmt(paper[0], 2)} | {_fmt(tp.get('max_pitch_deviation_deg'), 2)} | {_fmt(paper[1], 2)}"
            f" | {_fmt(tp.get('max_yaw_deviation_deg'), 2)} | {_fmt(paper[2], 2)}"
            f" | {_fmt(tp.get('max_course_deviation_deg'), 2)} |"
        )
    lines += [
        "",
        f"Steady phase ({_phase_label(metrics, 'steady_phase')}):",
        "",
        "| controller | position (m) | x / y / z (m) | pitch (°) | yaw (°) | course (°) |",
        "|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        sp = m.get("steady_phase", {})
        axes = sp.get("max_axis_deviation_m", {})
        lines.append(
            f"| {name} | {_fmt(sp.get('max_position_deviation_m'))} | "
            f"{_fmt(axes.get('x'))} / {_fmt(axes.get('y'))} / {_fmt(axes.get('z'))} | "
            f"{_fmt(sp.get('max_pitch_deviation_deg'), 2)} | {_fmt(sp.get('max_yaw_deviation_deg'), 2)} | "
            f"{_fmt(sp.get('max_course_deviation_deg'), 2)} |"
        )
    lines += _path_following_table(scenario, metrics)
    lines += [
        "",
        "Per axis, tracking phase (m): "
        + "; ".join(
            f"{n}: x {_fmt(_get(m, 'tracking_phase', 'max_axis_deviation_m', 'x'))}, "
            f"y {_fmt(_get(m, 'tracking_phase', 'max_axis_deviation_m', 'y'))}, "
            f"z {_fmt(_get(m, 'tracking_phase', 'max_axis_deviation_m', 'z'))}"
            for n, m in metrics.items()
        ),
        "",
        "## Table 6 analogue: controller time per control step",
        "",
        "| controller | mean (ms) | median (ms) | p99 (ms) | max (ms) | paper mean | paper max | real-time factor |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        st = m.get("step_time_ms") or {}
        paper = PAPER_TABLE_6.get(name, (None, None))
        lines.append(
            f"| {name} | {_fmt(st.get('mean'))} | {_fmt(st.get('median'))} | {_fmt(st.get('p99'))} | "
            f"{_fmt(st.get('max'))} | {_fmt(paper[0], 2)} | {_fmt(paper[1], 2)} | "
            f"{_fmt(m.get('realtime_factor'), 0)} |"
        )
    lines += [
        "",
        "## Robustness",
        "",
        "| controller | violations state / input / rate (tube-mode steps; mpc: after start-up)"
        " | containment surge / heading / depth |"
        " fallbacks | QP failures | steps startup / rigid / adaptive | switches (to rigid / to adaptive) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        cv = m.get("constraint_violations") or {}
        tc = m.get("tube_containment") or {}
        tr = m.get("trigger") or {}
        lines.append(
            f"| {name} | {cv.get('state', '–')} / {cv.get('input', '–')} / {cv.get('rate', '–')} | "
            f"{_fmt(tc.get('surge'))} / {_fmt(tc.get('heading'))} / {_fmt(tc.get('depth'))} | "
            f"{m.get('fallbacks', '–')} | {m.get('qp_failures', '–')} | "
            f"{tr.get('startup_steps', '–')} / {tr.get('rigid_steps', '–')} / {tr.get('adaptive_steps', '–')} | "
            f"{tr.get('switches', '–')} ({tr.get('switches_to_rigid', '–')} / "
            f"{tr.get('switches_to_adaptive', '–')}) |"
        )
    counted = [n for n, m in metrics.items() if m.get("constraint_violations")]
    if counted:
        feasibility = "; ".join(
            f"`{n}` {metrics[n].get('qp_failures', '–')} QP failures, {metrics[n].get('fallbacks', '–')} fallbacks"
            for n in counted
        )
        lines += [
            "",
            "The input and rate counts are structural: each channel QP imposes its stage-0 input and rate rows on "
            "the applied input (`ū_0 + K z_k` in tube mode, `docs/design.md` §9), so wherever a channel QP "
            f"succeeds they hold by construction and the counts show feasibility ({feasibility}). The state "
            "count is the measured one.",
        ]
    uncounted = [n for n, m in metrics.items() if not m.get("constraint_violations")]
    if uncounted:
        lines += ["", f"Not counted (no offline synthesis behind the controller): {_code(uncounted)}."]
    precondition_lines = [line for n, m in metrics.items() if (line := _preconditions_line(n, m))]
    if precondition_lines:
        lines += [
            "",
            "Certificate preconditions (`docs/design.md` §11), fraction of tube-mode steps on which each held:",
            "",
            *precondition_lines,
        ]
    cert = next((m["certified_fraction"] for m in metrics.values() if m.get("certified_fraction")), None)
    if cert:
        lines += [
            "",
            "Certified fraction of the computed mismatch bound per channel: "
            + ", ".join(f"{k} {v:.3f}" for k, v in cert.items()),
        ]
    tracking, steady = _phase_label(metrics, "tracking_phase"), _phase_label(metrics, "steady_phase")
    lines += [
        "",
        "## The paper's claim",
        "",
        "The paper claims `atmpc < rtmpc < mpc` in maximum position deviation (Table 5).",
        "",
        f"- Tracking phase ({tracking}), position: {_ordering(metrics, 'max_position_deviation_m', 'tracking_phase')}.",
        f"- Tracking phase, pitch: {_ordering(metrics, 'max_pitch_deviation_deg', 'tracking_phase')}.",
        f"- Tracking phase, yaw: {_ordering(metrics, 'max_yaw_deviation_deg', 'tracking_phase')}.",
        f"- Tracking phase, course: {_ordering(metrics, 'max_course_deviation_deg', 'tracking_phase')}.",
        f"- Steady phase ({steady}), position: {_ordering(metrics, 'max_position_deviation_m', 'steady_phase')}.",
        f"- Steady phase, pitch: {_ordering(metrics, 'max_pitch_deviation_deg', 'steady_phase')}.",
        f"- Steady phase, yaw: {_ordering(metrics, 'max_yaw_deviation_deg', 'steady_phase')}.",
        f"- Steady phase, course: {_ordering(metrics, 'max_course_deviation_deg', 'steady_phase')}.",
        f"- Whole run, position: {_ordering(metrics, 'max_position_deviation_m', None)}.",
    ]
    others = [n for n in metrics if n not in PAPER_ORDER]
    if others:
        for phase, label in (("tracking_phase", "tracking phase"), ("steady_phase", "steady phase")):
            values = _values(metrics, "max_position_deviation_m", phase)
            if len(values) > 1:
                lines.append(f"- Every controller, {label} position (not in the paper: {_code(others)}): "
                             f"{_ranked(values)}.")
    if notes:
        lines += ["", "## Analysis", "", *notes]
    return "\n".join(lines) + "\n"


@contextlib.contextmanager
def recorded_warnings(sink: list[str]) -> Iterator[None]:
    """Record the warnings raised inside the block into ``sink`` (``"Category: message"``, each once)
    instead of printing them, so they reach ``metrics.json`` and ``summary.md`` and never interleave
    with a progress bar; the command line prints them after the bar closes."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        yield
    for item in caught:
        if issubclass(item.category, UserWarning):
            text = f"{item.category.__name__}: {item.message}"
            if text not in sink:
                sink.append(text)
        else:
            warnings.warn_explicit(item.message, item.category, item.filename, item.lineno)


def feasibility_warnings(scenario: Scenario, known: Sequence[str] = ()) -> list[str]:
    """The stretches where the timetable needs more than the vehicle can give (``docs/design.md`` §14),
    as warnings (``TimetableWarning: …``)."""
    from auv_drake.synthesis.mission import mission_feasibility

    texts = [f"TimetableWarning: {issue.message()}" for issue in mission_feasibility(scenario)]
    return [t for t in texts if t not in known]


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
    from auv_drake.metrics import binding_figures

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


def _startup_notes(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    notes = []
    for name, m in metrics.items():
        tp, sp = m.get("tracking_phase") or {}, m.get("steady_phase") or {}
        parts = []
        if tp.get("max_position_deviation_m") is None:
            notes.append(f"- `{name}`: the run ({_fmt(m.get('duration_s'), 0)} s) ends before the tracking phase "
                         f"(t ≥ {_fmt(tp.get('start_s'), 0)} s): no phase figures.")
            continue
        axes = tp.get("max_axis_deviation_m", {})
        parts.append(
            f"tracking-phase maximum {tp['max_position_deviation_m']:.3f} m at "
            f"t = {tp['max_position_deviation_time_s']:.1f} s (x {_fmt(axes.get('x'))} m, "
            f"y {_fmt(axes.get('y'))} m, z {_fmt(axes.get('z'))} m)"
        )
        if sp.get("max_position_deviation_m") is None:
            parts.append(f"the run ends before the steady phase (t ≥ {_fmt(sp.get('start_s'), 0)} s)")
        else:
            parts.append(f"steady-phase (t ≥ {sp['start_s']:.0f} s) maximum {sp['max_position_deviation_m']:.3f} m "
                         f"at t = {sp['max_position_deviation_time_s']:.1f} s")
        notes.append(f"- `{name}`: " + "; ".join(parts) + ".")
    early = {}
    for name, m in metrics.items():
        tp = m.get("tracking_phase") or {}
        if tp.get("max_position_deviation_time_s") is not None and \
                tp["max_position_deviation_time_s"] < tp["start_s"] + EARLY_PEAK_S:
            steady = _get(m, "steady_phase", "max_position_deviation_m")
            early[name] = None if steady is None else steady / tp["max_position_deviation_m"]
    if early:
        start = _get(metrics[next(iter(early))], "tracking_phase", "start_s")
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
        notes.append(text + ".")
    return notes


def _peaks(metrics: Mapping[str, Mapping[str, Any]], channel: str, item: str,
           index: int | None = None) -> dict[str, float]:
    out = {}
    for name in TUBE_CONTROLLERS:
        peak = _get(metrics.get(name), "certificate", "nominal_max_abs", channel, item)
        if peak is not None:
            out[name] = float(peak if index is None else peak[index])
    return out


def _surge_note(metrics: Mapping[str, Mapping[str, Any]], synthesis: Any) -> str:
    surge = synthesis.channel("surge").tightening
    text = (f"- Surge: the certified tube leaves the tube controllers' nominal |F̄_x| ≤ "
            f"{surge.input_max_tightened:.2f} N (of {surge.input_max:.0f}) and |ΔF̄_x| ≤ "
            f"{surge.rate_max_tightened:.2f} N/step (of {surge.rate_max:.0f})"
            + ("; `mpc` may use the whole range." if "mpc" in metrics else "."))
    peaks = _peaks(metrics, "surge", "input")
    if peaks:
        text += " Nominal thrust peaks in tube mode: " + ", ".join(
            f"`{n}` {_bound_text(p, surge.input_max_tightened, 'N', 2)}" for n, p in peaks.items()) + "."
    mpc = _get(metrics.get("mpc"), "tracking_phase", "max_position_deviation_m")
    tube = _values(metrics, "max_position_deviation_m", "tracking_phase", TUBE_CONTROLLERS)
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


def _heading_note(metrics: Mapping[str, Mapping[str, Any]], synthesis: Any) -> str:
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
    need = next((_get(m, "reference", "max_yaw_rate_rad_s") for m in metrics.values()
                 if _get(m, "reference", "max_yaw_rate_rad_s") is not None), None)
    if need is not None:
        if need > bound:
            text += (f" The path needs up to |r_r| = {need:.3f} rad/s, more than {which}: at its tightest turns "
                     "the rigid-tube nominal cannot follow the reference yaw rate.")
        else:
            text += f" The path needs up to |r_r| = {need:.3f} rad/s, {need / bound:.0%} of {which}."
    peaks = _peaks(metrics, "heading", "state", 1)
    if peaks and len(tubes) == 1:
        text += " Nominal yaw-rate peaks in tube mode: " + ", ".join(
            f"`{n}` {_bound_text(p, bound, 'rad/s')}" for n, p in peaks.items()) + "."
    elif peaks:
        text += " Nominal yaw-rate peaks in tube mode: " + ", ".join(
            f"`{n}` {p:.3f} rad/s" for n, p in peaks.items()) + (
            " (each step is checked against its own cell's bound: the nominal-box precondition).")
    yaw = _values(metrics, "max_yaw_deviation_deg", "tracking_phase", TUBE_CONTROLLERS)
    course = _values(metrics, "max_course_deviation_deg", "tracking_phase", TUBE_CONTROLLERS)
    if yaw:
        text += " Tracking-phase yaw maxima: " + ", ".join(f"`{n}` {v:.2f}°" for n, v in yaw.items())
        if course:
            text += "; course maxima: " + ", ".join(f"`{n}` {v:.2f}°" for n, v in course.items())
        text += "."
        if len(yaw) == 2:
            a, r = round(yaw["atmpc"], 2), round(yaw["rtmpc"], 2)
            relation = "smaller than" if a < r else "larger than" if a > r else "equal to"
            text += f" `atmpc`'s yaw maximum is {relation} `rtmpc`'s."
    return text


def _certificate_note(metrics: Mapping[str, Mapping[str, Any]], synthesis: Any) -> str:
    fractions = synthesis.certified_fractions()
    partial = [c for c, f in fractions.items() if f < 1.0 - 1e-9]
    scale = next(iter(metrics.values()), {}).get("disturbance_scale")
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


def _paper_figure_note(metrics: Mapping[str, Mapping[str, Any]], synthesis: Any) -> str | None:
    if "atmpc" not in metrics:
        return None
    paper = PAPER_TABLE_5["atmpc"][0]
    steady = _get(metrics["atmpc"], "steady_phase", "max_position_deviation_m")
    tracking = _get(metrics["atmpc"], "tracking_phase", "max_position_deviation_m")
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


def _attitude_note(metrics: Mapping[str, Mapping[str, Any]], current: bool = False) -> str | None:
    phase = "steady_phase"
    pitch = _values(metrics, "max_pitch_deviation_deg", phase)
    if not pitch:
        phase = "tracking_phase"
        pitch = _values(metrics, "max_pitch_deviation_deg", phase)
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
    yaw = _values(metrics, "max_yaw_deviation_deg", phase)
    course = _values(metrics, "max_course_deviation_deg", phase)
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


def _robustness_note(metrics: Mapping[str, Mapping[str, Any]]) -> str | None:
    counted = {n: m for n, m in metrics.items() if m.get("constraint_violations")}
    if not counted:
        return None
    states = {n: int(m["constraint_violations"]["state"]) for n, m in counted.items()}
    bad = [n for n, v in states.items() if v > 0]
    clean = [n for n, v in states.items() if v == 0]
    parts = [f"`{n}` on {states[n]} of {counted[n].get('controlled_steps', '–')} counted steps" for n in bad]
    steps = ", ".join(f"`{n}` {counted[n].get('controlled_steps', '–')}" for n in clean)
    text = "- Robustness: measured state-box violations: " + (
        "; ".join(parts) if parts else f"none (counted steps: {steps})")
    if clean and bad:
        text += f"; {_code(clean)} on none"
    text += "."
    tube_clean = [n for n in TUBE_CONTROLLERS if n in clean]
    if "mpc" in bad and tube_clean:
        mpc = _get(metrics["mpc"], "tracking_phase", "max_position_deviation_m")
        tube = _values(metrics, "max_position_deviation_m", "tracking_phase", tube_clean)
        text += f" {_code(tube_clean)} keep the state boxes where `mpc` does not"
        if mpc is not None and tube:
            worse = [n for n, v in tube.items() if round(v, 3) > round(mpc, 3)]
            text += (f"; {_code(worse)} {'has' if len(worse) == 1 else 'have'} a larger tracking-phase position "
                     f"maximum than `mpc` ({mpc:.3f} m)" if worse
                     else f", without a larger tracking-phase position maximum than `mpc` ({mpc:.3f} m)")
        text += "."
    structural = [n for n, m in counted.items()
                  if m["constraint_violations"].get("input") or m["constraint_violations"].get("rate")]
    if structural:
        text += (f" {_code(structural)} also count input or rate violations, which a succeeding channel QP excludes: "
                 + ", ".join(f"`{n}` {metrics[n].get('qp_failures', '–')} QP failures / "
                             f"{metrics[n].get('fallbacks', '–')} fallbacks" for n in structural) + ".")
    return text


def _trigger_note(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    notes = []
    for name, m in metrics.items():
        tr = m.get("trigger")
        if not tr:
            continue
        tube_steps = tr.get("rigid_steps", 0) + tr.get("adaptive_steps", 0)
        if tube_steps == 0:
            notes.append(f"- Trigger, `{name}`: start-up (no tube) on all {tr.get('startup_steps', 0)} steps.")
            continue
        notes.append(
            f"- Trigger, `{name}`: {tr.get('startup_steps', 0)} start-up steps, then rigid on "
            f"{tr.get('rigid_steps', 0)} and adaptive on {tr.get('adaptive_steps', 0)} of {tube_steps} tube-mode "
            f"steps; {tr.get('switches', '–')} switches ({tr.get('switches_to_rigid', '–')} to rigid, "
            f"{tr.get('switches_to_adaptive', '–')} to adaptive)."
        )
    return notes


def _speed_cell_note(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Per tube controller: the speed cells it ran in and how often it switched between them."""
    notes = []
    for name, m in metrics.items():
        cells = _get(m, "certificate", "speed_cells")
        if not cells or len(cells.get("speed_ranges_m_s", ())) < 2 or not _get(m, "certificate", "tube_steps"):
            continue
        ranges = cells["speed_ranges_m_s"]
        used = [f"{lo:.3g}–{hi:.3g} m/s: {n}" for (lo, hi), n in zip(ranges, cells["tube_steps"], strict=False) if n]
        speed_ok = _get(m, "certificate", "preconditions", "speed_range")
        held = ("held on every tube step" if speed_ok == 1.0 else
                f"held on {_pct(speed_ok)} of the tube steps" if speed_ok is not None else "not measured")
        notes.append(f"- Speed cells, `{name}`: {cells.get('switches', 0)} switches between {len(ranges)} cells "
                     f"(tube steps per cell used: {'; '.join(used)}); the speed range of the active cell {held}.")
    return notes


def _others_note(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    notes = []
    for name in (n for n in metrics if n not in PAPER_ORDER):
        parts = []
        for phase, label in (("tracking_phase", "tracking"), ("steady_phase", "steady")):
            values = _values(metrics, "max_position_deviation_m", phase)
            if name in values and len(values) > 1:
                rank = sorted(values, key=lambda n: values[n]).index(name) + 1
                parts.append(f"{label}-phase position rank {rank} of {len(values)} ({values[name]:.3f} m)")
        if parts:
            notes.append(f"- `{name}` (no tube, no paper figures): " + "; ".join(parts) + ".")
    return notes


def analysis_notes(scenario: Scenario, metrics: dict[str, dict[str, Any]], synthesis: Any) -> list[str]:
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
        ``metrics.json`` per controller (any subset of ``mpc``, ``rtmpc``, ``atmpc``, ``ilos-pid``).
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
    notes = _startup_notes(metrics)
    if synthesis is not None:
        notes.append(_surge_note(metrics, synthesis))
        notes.append(_heading_note(metrics, synthesis))
        notes.append(_certificate_note(metrics, synthesis))
    current = bool(np.any(np.asarray(scenario.disturbance.current_velocity_m_s, float)))
    for note in (_paper_figure_note(metrics, synthesis), _attitude_note(metrics, current),
                 _path_following_note(metrics), _robustness_note(metrics)):
        if note:
            notes.append(note)
    notes += _trigger_note(metrics)
    notes += _speed_cell_note(metrics)
    notes += _others_note(metrics)
    return notes


def run_comparison(
    scenario: Scenario,
    out_dir: Path,
    controllers: Sequence[str] = ("mpc", "rtmpc", "atmpc", "ilos-pid"),
    duration_s: float | None = None,
    progress: Callable[[str, float], None] | None = None,
    figures: bool = True,
    recording: bool = True,
    **options: Any,
) -> dict[str, Any]:
    """Run each controller, write every output of the comparison, return the summary dictionary.

    Parameters
    ----------
    scenario
        The experiment (a certified disturbance scale is resolved here).
    out_dir
        Output folder: ``summary.json``, ``summary.md``, ``<controller>/metrics.json`` and ``log.npz``,
        the figures and ``recording.html``.
    controllers
        Which controllers to run, in table order.
    duration_s
        Overrides ``scenario.simulation.duration_s``.
    progress
        Called with ``(controller, simulated time)`` about once per simulated second.
    figures, recording
        Whether to write the Fig. 3–7 analogues and the Meshcat recording.
    **options
        Passed to :func:`auv_drake.simulation.simulate` (e.g. a precomputed ``synthesis``).

    Returns
    -------
    dict
        The content of ``summary.json``: ``metrics`` per controller, and ``path_following``, each
        controller's ``path_following`` block of its metrics (``docs/metrics.md``) side by side.
    """
    start = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    design_warnings: list[str] = []
    with recorded_warnings(design_warnings):
        if "synthesis" not in options:
            scenario, options["synthesis"] = resolve_synthesis(scenario)
    design_warnings += feasibility_warnings(scenario, design_warnings)
    logs: list[SimulationLog] = []
    metrics: dict[str, dict[str, Any]] = {}
    for name in controllers:
        callback = (lambda t, n=name: progress(n, t)) if progress else None
        run_warnings = list(design_warnings)
        with recorded_warnings(run_warnings):
            log = simulate(scenario, name, duration_s, progress=callback, **options)
            logs.append(log)
            metrics[name] = compute_metrics(log, scenario)
        metrics[name]["warnings"] = run_warnings
        write_json(out_dir / name / "metrics.json", metrics[name])
        log.save_npz(str(out_dir / name / "log.npz"))
    artefacts: list[str] = []
    if figures:
        from auv_drake.viz.figures import make_figures

        artefacts += [str(p) for p in make_figures(logs, scenario, out_dir, synthesis=options.get("synthesis"))]
    if recording:
        from auv_drake.viz.recording import record_runs

        artefacts.append(str(record_runs(logs, scenario, out_dir / "recording.html", follow_camera=True)))
    every_warning = list(dict.fromkeys(w for m in metrics.values() for w in m["warnings"]))
    summary = {
        "scenario": scenario.name,
        "controllers": list(controllers),
        "warnings": every_warning,
        "metrics": metrics,
        "path_following": {name: m.get("path_following") for name, m in metrics.items()},
        "paper": {"table5": PAPER_TABLE_5, "table6": PAPER_TABLE_6},
        "artefacts": artefacts,
        "wall_time_s": time.perf_counter() - start,
    }
    write_json(out_dir / "summary.json", summary)
    notes = analysis_notes(scenario, metrics, options.get("synthesis"))
    markdown = summary_markdown(scenario, metrics, notes).rstrip("\n")
    sections = [*design_section(options.get("synthesis")), *warnings_section(every_warning)]
    (out_dir / "summary.md").write_text("\n".join([markdown, *sections]) + "\n")
    return summary
