"""The falsifier's outputs: ``worst.yaml``, ``convergence.png`` and the ``falsify.md`` summary.

:func:`write_scenario_yaml` writes a scenario that :func:`auv_drake.scenario.load_scenario`
reloads equal, under a comment header (:func:`worst_yaml_header`); :func:`convergence_plot` draws
the smallest margin so far against the evaluations; :func:`summary_markdown` is ``falsify.md``
(the search space, the worst case, the smallest margin per channel and row, how to reproduce it).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from auv_drake.analysis.json_io import json_text
from auv_drake.falsification.objective import TUBE_CONTROLLERS, VIOLATION_TOLERANCE, margin_text
from auv_drake.scenario import Scenario

if TYPE_CHECKING:
    from auv_drake.falsification.driver import FalsifyConfig, FalsifyResult

__all__ = ["OBJECTIVE_NOTE", "convergence_plot", "summary_markdown", "worst_yaml_header", "write_scenario_yaml"]


def write_scenario_yaml(scenario: Scenario, path: Path, header: str = "") -> None:
    """Write ``scenario`` as a YAML file that :func:`auv_drake.scenario.load_scenario` reloads equal."""
    import yaml

    text = yaml.safe_dump(scenario.to_dict(), sort_keys=False, default_flow_style=None, width=110)
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(comment + text)

#: What the searched margin is (``evaluations.json`` and ``falsify.md``).
OBJECTIVE_NOTE = (
    "margin = smallest normalised signed margin over the counted steps and the certified channels: state rows "
    "min(x-lo, hi-x)/half-width of the water-relative velocity, input 1-|cmd|/max, rate 1-|du|/max per step, and "
    "for rtmpc/atmpc the tube 1-z'Pz/gamma; counted steps: tube mode (rtmpc/atmpc), or from the first step "
    "with the water-relative surge speed in the certified speed range on (mpc, ilos-pid); negative = violated")


def _where(entry: dict[str, Any]) -> str:
    w = entry.get("worst") or {}
    t = w.get("time_s")
    return f"{w.get('channel', '?')} {w.get('row', '?')}" + (f" at t = {t:.2f} s" if t is not None else "")


def worst_yaml_header(command: str, worst: dict[str, Any], duration: float, config: FalsifyConfig) -> str:
    """The comment at the top of ``worst.yaml``: the search command, the worst evaluation, how to rerun it."""
    return (f"Worst case found by: {command}\n"
            f"evaluation {worst['index']}, margin {margin_text(worst['margin'])} ({_where(worst)}).\n"
            f"Rerun: auv-drake compare --scenario worst.yaml --duration {duration:g} "
            f"--controllers {config.controller}\n"
            f"(the design is that of '{config.scenario}': the plant's delta_cd, disturbance and current are in\n"
            " the plant section, which the synthesis does not read; see falsify.md).")


def convergence_plot(evaluations: list[dict[str, Any]], path: Path, title: str) -> None:
    """``convergence.png``: every evaluation's margin and the smallest so far against the evaluations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    margins = np.array([e["margin"] if e["margin"] is not None else np.nan for e in evaluations], float)
    index = np.arange(1, len(margins) + 1)
    best = np.fmin.accumulate(np.where(np.isnan(margins), np.inf, margins))
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(index, margins, ".", color="0.6", label="evaluation")
    ax.step(index, np.where(np.isfinite(best), best, np.nan), where="post", color="C0", label="smallest so far")
    ax.axhline(0.0, color="C3", lw=0.8, ls="--", label="limit")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("margin (normalised)")
    ax.set_title(f"falsify: {title}")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary_markdown(result: FalsifyResult, config: FalsifyConfig, command: str, duration: float,
             popsize: int | None) -> str:
    """The text of ``falsify.md`` for a search's result."""
    space, worst, evals = result.space, result.worst, result.evaluations
    ran = [e for e in evals if "error" not in e]
    per_eval = np.mean([e["wall_time_s"] for e in evals]) if evals else float("nan")
    lines = [f"# Falsification: `{config.controller}` on `{space.scenario.name}`", "",
             f"Command: `{command}`", "",
             f"- Budget: {len(evals)} evaluations of {duration:g} s (CMA-ES, population {popsize}, seed "
             f"{config.seed}), {config.workers} worker(s); wall time {result.wall_time_s:.1f} s, "
             f"{per_eval:.1f} s of simulation per evaluation.",
             f"- Design: the offline synthesis of `{space.scenario.name}` (certified fractions "
             + ", ".join(f"{c} {f:.3f}" for c, f in space.certified_fractions.items()) + "); every evaluation uses it.",
             f"- Objective: {OBJECTIVE_NOTE}; rows counted: {', '.join(config.objective)}.", "",
             "## Search space (exactly what the design covers)", "",
             "| coordinate | range | unit | note |", "|---|---|---|---|"]
    for c in space.coordinates:
        lines.append(f"| `{c.name}` | [{c.low:.4g}, {c.high:.4g}] | {c.unit} | {c.note} |")
    if space.fixed:
        lines += ["", "Fixed: " + "; ".join(space.fixed) + "."]
    lines += ["", "Waveforms: " + "; ".join(
        f"`{g.label}` rows {', '.join('XYZMN'[i] for i in g.rows)} ({g.structure})" for g in space.groups) + ".",
        "A `direction` channel's rows share one amplitude fraction, frequency and phase: the certificate covers "
        "their periodic part only on the segment along the scenario's amplitude vector (docs/design.md §8.1, §11).",
        "", "## Worst case found", ""]
    margin = worst.get("margin")
    lines.append(f"- Smallest margin **{margin_text(margin)}** ({_where(worst)}), evaluation {worst['index']}"
                 f"{'; error: ' + worst['error'] if 'error' in worst else ''}.")
    lines.append(f"- Largest cross-track error (t ≥ {space.scenario.simulation.tracking_phase_start_s:g} s): worst "
                 f"case {margin_text(worst.get('cross_track_max_m'))} m; over all evaluations "
                 f"{margin_text(max((e.get('cross_track_max_m') or 0.0) for e in ran) if ran else None)} m.")
    violated = [e for e in evals if e.get("margin") is not None and e["margin"] < -VIOLATION_TOLERANCE]
    lines.append(f"- Evaluations with a violation (margin < −1e-9): {len(violated)} of {len(evals)}; failed runs: "
                 f"{sum('error' in e for e in evals)}.")
    lines += ["", "Smallest margin per channel and row over all evaluations:", "",
              "| channel | row | smallest margin |", "|---|---|---|"]
    for channel in ("surge", "heading", "depth"):
        rows: dict[str, float] = {}
        for e in ran:
            for row, value in (e.get("channels", {}).get(channel, {}).get("rows", {}) or {}).items():
                if value is not None:
                    rows[row] = min(rows.get(row, np.inf), value)
        for row, value in rows.items():
            lines.append(f"| {channel} | {row} | {margin_text(value)} |")
    if "preconditions" in worst and config.controller in TUBE_CONTROLLERS:
        pre = json_text(worst["preconditions"], indent=None)
        lines += ["", f"Certificate preconditions on the worst case's tube steps: `{pre}`."]
    if config.controller in TUBE_CONTROLLERS and margin is not None:
        if margin < -VIOLATION_TOLERANCE:
            lines += ["", "**Defect**: a certified channel left its limits or its tube in tube mode "
                      f"({_where(worst)}); the scenario is `worst.yaml`."]
        else:
            lines += ["", "No violation found in the certified channels in tube mode within this budget."]
    lines += ["", "## Worst case parameters", "", "| coordinate | value |", "|---|---|"]
    lines += [f"| `{k}` | {v:.6g} |" for k, v in worst.get("parameters", {}).items()]
    checks = result.checks
    lines += ["", "## Reproduce", "",
              "`worst.yaml` is the evaluated plant on the nominal design (the found δ_CD, τ_d and current in its "
              f"`plant` section; `load_scenario` reloads it equal: {checks.get('yaml_reloads_equal', 'not checked')}).",
              f"- Replay on the design of `{config.scenario}` (what the search evaluated): margin "
              f"{margin_text(checks.get('replay_margin'))}.",
              f"- `auv-drake compare --scenario worst.yaml --duration {duration:g} --controllers {config.controller}`: "
              "compare synthesises the file's design, the nominal one "
              f"({checks.get('rerun_design_is_nominal', 'not checked')}; certified fractions "
              f"{checks.get('rerun_certified_fractions')}); margin "
              f"{margin_text(checks.get('rerun_margin'))}"
              + (f" ({checks['rerun_worst'].get('channel')} {checks['rerun_worst'].get('row')})"
                 if checks.get("rerun_worst") else "") + ".",
              "", "Files: `evaluations.json` (every evaluation), `worst.yaml`, `convergence.png`.", ""]
    return "\n".join(lines)
