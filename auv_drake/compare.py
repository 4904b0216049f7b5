"""The paper comparison: run ``mpc``, ``rtmpc``, ``atmpc`` (and the ``ilos-pid`` baseline) on one
scenario and write ``summary.json``, ``summary.md`` (Tables 5–6 analogues beside the paper's),
per-controller ``metrics.json``, the Fig. 3–7 analogues and ``recording.html``.

This module runs the controllers; the tables of ``summary.md`` are written by
:mod:`auv_drake.analysis.report` (``summary_markdown``) and its sentences by
:mod:`auv_drake.analysis.report_notes` (``analysis_notes``), both re-exported here.
"""

from __future__ import annotations

import contextlib
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from auv_drake.analysis.json_io import write_json
from auv_drake.analysis.records import RunMetrics
from auv_drake.analysis.report import design_section, summary_markdown, warnings_section
from auv_drake.analysis.report_notes import analysis_notes
from auv_drake.analysis.report_values import PAPER_TABLE_5, PAPER_TABLE_6
from auv_drake.metrics import run_metrics
from auv_drake.scenario import Scenario
from auv_drake.simulation import SimulationLog, simulate
from auv_drake.synthesis.certified_scenario import resolve_synthesis

__all__ = [
    "PAPER_TABLE_5",
    "PAPER_TABLE_6",
    "analysis_notes",
    "feasibility_warnings",
    "recorded_warnings",
    "resolve_synthesis",
    "run_comparison",
    "summary_markdown",
    "write_json",
]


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
    logs, records = _run_controllers(scenario, out_dir, controllers, duration_s, progress, design_warnings, options)
    artefacts = _write_artefacts(logs, scenario, out_dir, options.get("synthesis"), figures, recording)
    every_warning = list(dict.fromkeys(w for m in records.values() for w in m.warnings))
    metrics = {name: m.to_json_dict() for name, m in records.items()}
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
    notes = analysis_notes(scenario, records, options.get("synthesis"))
    markdown = summary_markdown(scenario, records, notes).rstrip("\n")
    sections = [*design_section(options.get("synthesis")), *warnings_section(every_warning)]
    (out_dir / "summary.md").write_text("\n".join([markdown, *sections]) + "\n")
    return summary


def _run_controllers(scenario: Scenario, out_dir: Path, controllers: Sequence[str], duration_s: float | None,
                     progress: Callable[[str, float], None] | None, design_warnings: Sequence[str],
                     options: dict[str, Any]) -> tuple[list[SimulationLog], dict[str, RunMetrics]]:
    """Simulate each controller; write its ``metrics.json`` (with the run's warnings) and ``log.npz``."""
    logs: list[SimulationLog] = []
    records: dict[str, RunMetrics] = {}
    for name in controllers:
        callback = (lambda t, n=name: progress(n, t)) if progress else None
        run_warnings = list(design_warnings)
        with recorded_warnings(run_warnings):
            log = simulate(scenario, name, duration_s, progress=callback, **options)
            logs.append(log)
            record = run_metrics(log, scenario)
        records[name] = record.with_values(warnings=run_warnings)
        write_json(out_dir / name / "metrics.json", records[name])
        log.save_npz(str(out_dir / name / "log.npz"))
    return logs, records


def _write_artefacts(logs: Sequence[SimulationLog], scenario: Scenario, out_dir: Path, synthesis: Any,
                     figures: bool, recording: bool) -> list[str]:
    """The Fig. 3–7 analogues and the Meshcat recording, as asked; returns their paths."""
    artefacts: list[str] = []
    if figures:
        from auv_drake.viz.figures import make_figures

        artefacts += [str(p) for p in make_figures(list(logs), scenario, out_dir, synthesis=synthesis)]
    if recording:
        from auv_drake.viz.recording import record_runs

        artefacts.append(str(record_runs(list(logs), scenario, out_dir / "recording.html", follow_camera=True)))
    return artefacts
