"""The "Analysis" lines of ``summary.md``: why the measured ordering is what it is, in sentences built
from the measured numbers (``metrics.json`` per controller), the scenario and the offline synthesis.

Orderings and comparisons are evaluated, and a sentence whose figures are missing (a phase the run
does not reach, a controller without tube entries) is left out or says what is missing. The notes
on the synthesis' tubes are in :mod:`auv_drake.analysis.report_tube_notes`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from auv_drake.analysis.records import AxisDeviation, RunMetrics, TriggerCounts, as_run_metrics
from auv_drake.analysis.report_tube_notes import certificate_note, heading_note, surge_note
from auv_drake.analysis.report_values import (
    PAPER_ORDER,
    PAPER_TABLE_5,
    TUBE_CONTROLLERS,
    Runs,
    code_names,
    controller_figure,
    figure_per_controller,
    format_count,
    format_percent,
    format_value,
    path_figures,
    ranked_text,
)
from auv_drake.scenario import Scenario

__all__ = ["EARLY_PEAK_S", "analysis_notes"]

EARLY_PEAK_S = 2.0  # a phase maximum this close to the phase start counts as "at its start"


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
    notes = _diverged_notes(runs) + _startup_notes(runs)
    if synthesis is not None:
        notes.append(surge_note(runs, synthesis))
        notes.append(heading_note(runs, synthesis))
        notes.append(certificate_note(runs, synthesis))
    current = bool(np.any(np.asarray(scenario.disturbance.current_velocity_m_s, float)))
    for note in (_paper_figure_note(runs, synthesis), _attitude_note(runs, current),
                 _path_following_note(runs), _robustness_note(runs)):
        if note:
            notes.append(note)
    notes += _trigger_note(runs)
    notes += _speed_cell_note(runs)
    notes += _others_note(runs)
    return notes


def _diverged_notes(runs: Runs) -> list[str]:
    """One line per run whose state diverged: when the simulation stopped and why
    (``simulation_stopped``), or that a logged state is non-finite; its figures cover the run up to then."""
    notes = []
    for name, run in runs.items():
        if not run.diverged:
            continue
        stopped = run.extra.get("simulation_stopped")
        where = (f"the simulation stopped at {stopped['time_s']:.1f} s, the integrator giving up on the "
                 "diverging plant" if stopped else "a logged state is non-finite")
        notes.append(f"- **`{name}` diverged**: {where}; its figures cover the run up to then (`nan` or `–` where "
                     "a figure needs the rest).")
    return notes


def _startup_notes(runs: Runs) -> list[str]:
    """Per run, where the tracking- and steady-phase maxima lie; then :func:`_early_peak_note`."""
    notes = []
    for name, m in runs.items():
        tp, sp = m.phase("tracking_phase"), m.phase("steady_phase")
        parts = []
        if tp.max_position_deviation_m is None:
            notes.append(f"- `{name}`: the run ({format_value(m.duration_s, 0)} s) ends before the tracking phase "
                         f"(t ≥ {format_value(tp.start_s, 0)} s): no phase figures.")
            continue
        axes = tp.max_axis_deviation_m or AxisDeviation()
        parts.append(
            f"tracking-phase maximum {tp.max_position_deviation_m:.3f} m at "
            f"t = {tp.max_position_deviation_time_s:.1f} s (x {format_value(axes.x)} m, "
            f"y {format_value(axes.y)} m, z {format_value(axes.z)} m)"
        )
        if sp.max_position_deviation_m is None:
            parts.append(f"the run ends before the steady phase (t ≥ {format_value(sp.start_s, 0)} s)")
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
    text = (f"- For {code_names(list(early))} the tracking-phase maximum lies within {EARLY_PEAK_S:.0f} s of the "
            f"phase start (t = {start:.0f} s)")
    ratios = {n: r for n, r in early.items() if r is not None}
    if ratios:
        text += ("; the steady-phase maximum is "
                 + ", ".join(f"{r:.0%} of it (`{n}`)" for n, r in ratios.items()))
        decayed = [n for n, r in ratios.items() if r < 0.5]
        if decayed:
            text += (f". For {code_names(decayed)} the tracking-phase figure is therefore set by the decay of the "
                     "start-up error, not by the steady tracking")
    return text + "."


def _paper_figure_note(runs: Runs, synthesis: Any) -> str | None:
    if "atmpc" not in runs:
        return None
    paper = PAPER_TABLE_5["atmpc"][0]
    steady = controller_figure(runs, "atmpc", "max_position_deviation_m", "steady_phase")
    tracking = controller_figure(runs, "atmpc", "max_position_deviation_m", "tracking_phase")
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
    pitch = figure_per_controller(runs, "max_pitch_deviation_deg", phase)
    if not pitch:
        phase = "tracking_phase"
        pitch = figure_per_controller(runs, "max_pitch_deviation_deg", phase)
    if not pitch:
        return None
    label = phase.replace("_", "-")
    paper = [p[1] for p in PAPER_TABLE_5.values()]
    low, high = min(paper), max(paper)
    largest = max(pitch, key=pitch.get)
    text = f"- Attitude, {label} pitch maxima: {ranked_text(pitch, 2, '°')}. "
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
        parts = [f"{code_names(group)} {where}" for group, where in groups if group]
        text += "Against the paper's pitch range: " + "; ".join(parts) + "."
    yaw = figure_per_controller(runs, "max_yaw_deviation_deg", phase)
    course = figure_per_controller(runs, "max_course_deviation_deg", phase)
    both = [n for n in yaw if n in course]
    if both:
        text += (f" {label.capitalize()} yaw / course maxima: "
                 + ", ".join(f"`{n}` {yaw[n]:.2f}° / {course[n]:.2f}°" for n in both) + ".")
        crab = [n for n in both if round(course[n], 2) < round(yaw[n], 2)]
        if crab:
            text += (f" For {code_names(crab)} the course follows the tangent more closely than the yaw: the "
                     "difference is the angle between heading and the direction of travel ("
                     + ("sideslip and the crab angle against this run's current)." if current
                        else "sideslip; this run has no current)."))
    return text


def _path_following_note(runs: Runs) -> str | None:
    """Steady cross-track against steady along-track lag (``docs/metrics.md``), acquisition and lost path."""
    cross = {n: v for n, m in runs.items() if (v := path_figures(m).cross_track_steady_max_m) is not None}
    if not cross:
        return None
    never = [n for n, m in runs.items() if path_figures(m).acquisition_time_s is None]
    lost = [n for n, m in runs.items() if path_figures(m).lost_path]
    lag = {n: path_figures(runs[n]).along_track_lag_steady_max_m for n in cross}
    text = (f"- Path following, steady cross-track maxima: {ranked_text(cross)}; steady along-track lag maxima "
            + ", ".join(f"`{n}` {v:.3f} m" for n, v in lag.items() if v is not None) + ".")
    lateness = [n for n in cross if lag.get(n) is not None and lag[n] > cross[n]]
    if lateness:
        text += (f" For {code_names(lateness)} the steady lag exceeds the steady cross-track: more of the timed "
                 "deviation is lateness along the path than distance from it.")
    if never:
        text += f" Never acquired (cross-track above the threshold at the end): {code_names(never)}."
    if lost:
        text += f" Lost the path after reaching it: {code_names(lost)}."
    return text


def _robustness_note(runs: Runs) -> str | None:
    counted = {n: m for n, m in runs.items() if m.constraint_violations is not None}
    if not counted:
        return None
    states = {n: int(m.constraint_violations.state) for n, m in counted.items()}
    bad = [n for n, v in states.items() if v > 0]
    clean = [n for n, v in states.items() if v == 0]
    parts = [f"`{n}` on {states[n]} of {format_count(counted[n].controlled_steps)} counted steps" for n in bad]
    steps = ", ".join(f"`{n}` {format_count(counted[n].controlled_steps)}" for n in clean)
    text = "- Robustness: measured state-box violations: " + (
        "; ".join(parts) if parts else f"none (counted steps: {steps})")
    if clean and bad:
        text += f"; {code_names(clean)} on none"
    text += "."
    tube_clean = [n for n in TUBE_CONTROLLERS if n in clean]
    if "mpc" in bad and tube_clean:
        mpc = controller_figure(runs, "mpc", "max_position_deviation_m", "tracking_phase")
        tube = figure_per_controller(runs, "max_position_deviation_m", "tracking_phase", tube_clean)
        text += f" {code_names(tube_clean)} keep the state boxes where `mpc` does not"
        if mpc is not None and tube:
            worse = [n for n, v in tube.items() if round(v, 3) > round(mpc, 3)]
            text += (f"; {code_names(worse)} {'has' if len(worse) == 1 else 'have'} a larger tracking-phase position "
                     f"maximum than `mpc` ({mpc:.3f} m)" if worse
                     else f", without a larger tracking-phase position maximum than `mpc` ({mpc:.3f} m)")
        text += "."
    structural = [n for n, m in counted.items() if m.constraint_violations.any_structural()]
    if structural:
        text += (f" {code_names(structural)} also count input or rate violations, which a succeeding channel QP "
                 "excludes: "
                 + ", ".join(f"`{n}` {format_count(runs[n].qp_failures)} QP failures / "
                             f"{format_count(runs[n].fallbacks)} fallbacks" for n in structural) + ".")
    return text


def _trigger_note(runs: Runs) -> list[str]:
    """Per run with trigger counts, :func:`_trigger_sentence`."""
    return [_trigger_sentence(name, m.trigger) for name, m in runs.items() if m.trigger is not None]


def _trigger_sentence(name: str, tr: TriggerCounts) -> str:
    """The run's start-up, rigid and adaptive steps and its switches between the tube modes."""
    startup = tr.startup_steps or 0
    if tr.tube_steps == 0:
        return f"- Trigger, `{name}`: start-up (no tube) on all {startup} steps."
    return (f"- Trigger, `{name}`: {startup} start-up steps, then rigid on "
            f"{tr.rigid_steps or 0} and adaptive on {tr.adaptive_steps or 0} of {tr.tube_steps} tube-mode "
            f"steps; {format_count(tr.switches)} switches ({format_count(tr.switches_to_rigid)} to rigid, "
            f"{format_count(tr.switches_to_adaptive)} to adaptive).")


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
                f"held on {format_percent(speed_ok)} of the tube steps" if speed_ok is not None else "not measured")
        notes.append(f"- Speed cells, `{name}`: {cells.switches or 0} switches between {len(ranges)} cells "
                     f"(tube steps per cell used: {'; '.join(used)}); the speed range of the active cell {held}.")
    return notes


def _others_note(runs: Runs) -> list[str]:
    notes = []
    for name in (n for n in runs if n not in PAPER_ORDER):
        parts = []
        for phase, label in (("tracking_phase", "tracking"), ("steady_phase", "steady")):
            values = figure_per_controller(runs, "max_position_deviation_m", phase)
            if name in values and len(values) > 1:
                rank = sorted(values, key=lambda n: values[n]).index(name) + 1
                parts.append(f"{label}-phase position rank {rank} of {len(values)} ({values[name]:.3f} m)")
        if parts:
            notes.append(f"- `{name}` (no tube, no paper figures): " + "; ".join(parts) + ".")
    return notes
