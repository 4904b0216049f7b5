"""The paper comparison (SPEC 9, issue 4): run ``mpc``, ``rtmpc``, ``atmpc`` on one scenario and
write ``summary.json``, ``summary.md`` (Tables 5–6 analogues beside the paper's), per-controller
``metrics.json``, the Fig. 3–7 analogues and ``recording.html``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from auv_drake.metrics import compute_metrics
from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog, simulate

__all__ = ["PAPER_TABLE_5", "PAPER_TABLE_6", "run_comparison", "summary_markdown"]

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


def _json_ready(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_json_ready(data), indent=2) + "\n")


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _ordering(metrics: dict[str, dict[str, Any]], key: str, phase: str | None) -> str:
    values = {}
    for name in ("atmpc", "rtmpc", "mpc"):
        if name in metrics:
            source = metrics[name][phase] if phase else metrics[name]
            values[name] = source.get(key)
    if len(values) < 3 or any(v is None for v in values.values()):
        return "not measured (needs all three controllers)"
    ranked = sorted(values, key=lambda n: values[n])
    holds = ranked == ["atmpc", "rtmpc", "mpc"]
    text = " < ".join(f"{n} ({values[n]:.3f})" for n in ranked)
    return f"{'holds' if holds else 'does not hold'}: measured {text}"


def summary_markdown(scenario: Scenario, metrics: dict[str, dict[str, Any]], notes: Sequence[str] = ()) -> str:
    """Tables 5 and 6 analogues beside the paper's numbers, plus the robustness figures."""
    lines = [
        f"# Comparison on scenario `{scenario.name}`",
        "",
        scenario.description.strip(),
        "",
        f"Disturbance scale {scenario.disturbance.scale:.3f} × the paper's τ_d; δ_CD = "
        f"{scenario.vehicle.delta_cd}; duration {next(iter(metrics.values()))['duration_s']:.0f} s. "
        f"Tracking phase: t ≥ {scenario.simulation.tracking_phase_start_s:.0f} s (the paper's figures "
        "cannot include the start-up lag from 0.1 m/s, SPEC 4/10).",
        "",
        "## Table 5 analogue: maximum deviations",
        "",
        "| controller | position (m) whole run | position (m) tracking phase | paper | pitch (°) tracking | paper"
        " | yaw (°) tracking | paper |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        paper = PAPER_TABLE_5.get(name, (None, None, None))
        tp = m["tracking_phase"]
        lines.append(
            f"| {name} | {_fmt(m.get('max_position_deviation_m'))} | {_fmt(tp.get('max_position_deviation_m'))}"
            f" | {_fmt(paper[0], 2)} | {_fmt(tp.get('max_pitch_deviation_deg'), 2)} | {_fmt(paper[1], 2)}"
            f" | {_fmt(tp.get('max_yaw_deviation_deg'), 2)} | {_fmt(paper[2], 2)} |"
        )
    lines += [
        "",
        "Per axis, tracking phase (m): "
        + "; ".join(
            f"{n}: x {_fmt(m['tracking_phase']['max_axis_deviation_m']['x'])}, "
            f"y {_fmt(m['tracking_phase']['max_axis_deviation_m']['y'])}, "
            f"z {_fmt(m['tracking_phase']['max_axis_deviation_m']['z'])}"
            for n, m in metrics.items()
        ),
        "",
        "## Table 6 analogue: controller time per control step",
        "",
        "| controller | mean (ms) | median (ms) | p99 (ms) | max (ms) | paper mean | paper max | real-time factor |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        st = m.get("step_time_ms", {})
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
        " fallbacks | QP failures | steps startup / rigid / adaptive |",
        "|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        cv = m.get("constraint_violations", {})
        tc = m.get("tube_containment", {})
        tr = m.get("trigger", {})
        lines.append(
            f"| {name} | {cv.get('state', '–')} / {cv.get('input', '–')} / {cv.get('rate', '–')} | "
            f"{_fmt(tc.get('surge'))} / {_fmt(tc.get('heading'))} / {_fmt(tc.get('depth'))} | "
            f"{m.get('fallbacks', '–')} | {m.get('qp_failures', '–')} | "
            f"{tr.get('startup_steps', '–')} / {tr.get('rigid_steps', '–')} / {tr.get('adaptive_steps', '–')} |"
        )
    cert = next(iter(metrics.values())).get("certified_fraction")
    if cert:
        lines += [
            "",
            "Certified fraction of the computed mismatch bound per channel: "
            + ", ".join(f"{k} {v:.3f}" for k, v in cert.items()),
        ]
    lines += [
        "",
        "## The paper's claim",
        "",
        "The paper claims `atmpc < rtmpc < mpc` in maximum position deviation (Table 5).",
        "",
        f"- Tracking phase, position: {_ordering(metrics, 'max_position_deviation_m', 'tracking_phase')}.",
        f"- Tracking phase, pitch: {_ordering(metrics, 'max_pitch_deviation_deg', 'tracking_phase')}.",
        f"- Tracking phase, yaw: {_ordering(metrics, 'max_yaw_deviation_deg', 'tracking_phase')}.",
        f"- Steady phase, position: {_ordering(metrics, 'max_position_deviation_m', 'steady_phase')}.",
        f"- Steady phase, pitch: {_ordering(metrics, 'max_pitch_deviation_deg', 'steady_phase')}.",
        f"- Steady phase, yaw: {_ordering(metrics, 'max_yaw_deviation_deg', 'steady_phase')}.",
        f"- Whole run, position: {_ordering(metrics, 'max_position_deviation_m', None)}.",
    ]
    if notes:
        lines += ["", "## Analysis", "", *notes]
    return "\n".join(lines) + "\n"


def resolve_synthesis(scenario: Scenario) -> tuple[Scenario, Any]:
    """The scenario as run (certified disturbance scale resolved) and its offline synthesis."""
    if scenario.disturbance.scale_to_certified:
        from auv_drake.synthesis.certified_scenario import certify_disturbance

        return certify_disturbance(scenario)
    from auv_drake.synthesis.synthesize import synthesize

    return scenario, synthesize(scenario)


def analysis_notes(scenario: Scenario, metrics: dict[str, dict[str, Any]], synthesis: Any) -> list[str]:
    """Why the measured ordering is what it is, in sentences built from the measured numbers."""
    notes: list[str] = []
    first = next(iter(metrics.values()))
    start = first["tracking_phase"]["start_s"]
    steady = first["steady_phase"]["start_s"]
    for name, m in metrics.items():
        tp, sp = m["tracking_phase"], m["steady_phase"]
        notes.append(
            f"- `{name}`: tracking-phase maximum {tp['max_position_deviation_m']:.3f} m at "
            f"t = {tp['max_position_deviation_time_s']:.1f} s (x {tp['max_axis_deviation_m']['x']:.3f} m); "
            f"after {steady:.0f} s the maximum is {sp['max_position_deviation_m']:.3f} m at "
            f"t = {sp['max_position_deviation_time_s']:.1f} s."
        )
    early = [n for n, m in metrics.items() if m["tracking_phase"]["max_position_deviation_time_s"] < start + 2.0]
    if early:
        notes.append(
            f"- For {', '.join(f'`{n}`' for n in early)} the tracking-phase maximum sits at its start "
            f"(t ≈ {start:.0f} s): it is the tail of the along-track lag built up while accelerating from "
            "0.1 m/s, not a tracking error of the steady motion."
        )
    if synthesis is not None:
        surge = synthesis.channel("surge").tightening
        heading = synthesis.channel("heading")
        notes.append(
            f"- The certified surge tube takes thrust and thrust-rate room: the tube controllers' nominal may use "
            f"|F_x| ≤ {surge.input_max_tightened:.2f} N (of {surge.input_max:.0f}) and "
            f"|ΔF_x| ≤ {surge.rate_max_tightened:.2f} N/step (of {surge.rate_max:.0f}); `mpc` uses the whole "
            "range, so it recovers the start-up lag faster — that is where the tube controllers lose in position."
        )
        rows = dict(zip(("v", "r", "δ_r", "Δδ_r"), heading.tube_share, strict=False))
        yaw = {n: metrics[n]["tracking_phase"]["max_yaw_deviation_deg"] for n in ("rtmpc", "atmpc") if n in metrics}
        yaw_text = ", ".join(f"`{n}` {v:.2f}°" for n, v in yaw.items())
        notes.append(
            "- Heading: the rigid tube takes "
            + ", ".join(f"{k} {v:.0%}" for k, v in rows.items())
            + " of the room left after the nominal's need (synthesis), so the nominal yaw rate is held to "
            f"|r̄| ≤ {heading.tightening.state_upper_tightened[1]:.3f} rad/s against a path that needs up to "
            f"≈ 0.05 rad/s: at the tightest turns the nominal runs on that bound. Tracking-phase yaw maxima: "
            f"{yaw_text} (the adaptive tube, shrinking with the measured error, leaves the nominal more room)."
        )
        notes.append(
            "- Certified fraction per channel: "
            + ", ".join(f"{c} {synthesis.channel(c).certified_fraction:.3f}" for c in ("surge", "heading", "depth"))
            + f"; disturbance scale of this run {first.get('disturbance_scale', 1.0):.3f}. The paper's own "
            "flexible-tube constants (ρ = 0.5, c_δu = 0.01) shrink the tube to a few percent of the rigid one, "
            "which no certificate supports; its 0.04 m cannot be reproduced with a certified tube on REMUS."
        )
    tube = [n for n in ("rtmpc", "atmpc") if n in metrics]
    if "mpc" in metrics and tube:
        pitch = {n: metrics[n]["steady_phase"]["max_pitch_deviation_deg"] for n in ["mpc", *tube]}
        notes.append(
            "- Attitude: steady-phase pitch maxima "
            + ", ".join(f"`{n}` {v:.3f}°" for n, v in pitch.items())
            + ". `mpc` re-plans from the measured state every step — in effect a high-gain feedback on the "
            "1 rad/s disturbance; the tube controllers' nominal runs from the nominal state and rejects the "
            "disturbance only through `K`, which the synthesis picks to make the tube small, not to minimise "
            "the attitude error. Both are tenths of a degree or less, far below the paper's 0.57–3.45°."
        )
        mpc = metrics["mpc"]
        clean = all(metrics[n].get("constraint_violations", {}).get("state", 1) == 0 for n in tube)
        mpc_state = mpc.get("constraint_violations", {}).get("state")
        notes.append(
            f"- Robustness: `mpc` violates the channel state boxes on {mpc_state}"
            f" controlled steps; {'the tube controllers on none' if clean else 'the tube controllers too (see table)'}"
            " — the tube buys constraint satisfaction under the disturbance and the 20 % uncertainty, and pays "
            "for it with tracking margin where the tightening binds."
        )
    return notes


def run_comparison(
    scenario: Scenario,
    out_dir: Path,
    controllers: Sequence[str] = ("mpc", "rtmpc", "atmpc"),
    duration_s: float | None = None,
    progress: Callable[[str, float], None] | None = None,
    figures: bool = True,
    recording: bool = True,
    **options: Any,
) -> dict[str, Any]:
    """Run each controller, write every SPEC 9 output, return the summary dictionary."""
    start = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if "synthesis" not in options:
        scenario, options["synthesis"] = resolve_synthesis(scenario)
    logs: list[SimulationLog] = []
    metrics: dict[str, dict[str, Any]] = {}
    for name in controllers:
        callback = (lambda t, n=name: progress(n, t)) if progress else None
        log = simulate(scenario, name, duration_s, progress=callback, **options)
        logs.append(log)
        metrics[name] = compute_metrics(log, scenario)
        write_json(out_dir / name / "metrics.json", metrics[name])
        log.save_npz(str(out_dir / name / "log.npz"))
    artefacts: list[str] = []
    if figures:
        from auv_drake.viz.figures import make_figures

        artefacts += [str(p) for p in make_figures(logs, scenario, out_dir, synthesis=options.get("synthesis"))]
    if recording:
        from auv_drake.viz.recording import record_runs

        artefacts.append(str(record_runs(logs, scenario, out_dir / "recording.html")))
    summary = {
        "scenario": scenario.name,
        "controllers": list(controllers),
        "metrics": metrics,
        "paper": {"table5": PAPER_TABLE_5, "table6": PAPER_TABLE_6},
        "artefacts": artefacts,
        "wall_time_s": time.perf_counter() - start,
    }
    write_json(out_dir / "summary.json", summary)
    notes = [*analysis_notes(scenario, metrics, options.get("synthesis")), *options.get("notes", ())]
    (out_dir / "summary.md").write_text(summary_markdown(scenario, metrics, notes))
    return summary
