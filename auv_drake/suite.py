"""The scenario suite: every suite scenario with every controller (``auv-drake compare --suite``).

A suite is a small typed YAML file in ``auv_drake/scenarios/suites/`` (``default.yaml``: the
paper's sine, a helix, a straight line in a cross current, a helix in a current and a lawn-mower
survey with speed steps) naming scenarios and a duration. :func:`run_suite` runs
:func:`auv_drake.compare.run_comparison` on each (without figures and recordings), and writes one
table, scenario × controller, as ``suite.md`` and ``suite.json``, with a figure ``suite.png``.

Columns: the steady-phase maximum position deviation (``t ≥ simulation.steady_phase_start_s``), its
growth (the maximum over the last third of the run divided by that over the middle third: ≤ 1.1
means no drift), the steady-phase yaw and course deviations (under a current they differ by the
crab angle), the constraint violations over tube-mode steps (state / input / rate; the input and
rate counts are structural wherever a channel QP succeeds, the state count is measured on the
plant), the lowest tube containment over the channels, the fallbacks and the median controller
time per step; and the path-following figures (``docs/metrics.md``): the steady maximum cross-track
distance to the path's geometry, the along-track lag (steady maximum ``|lag|`` and at the end), and
the acquisition time (from which the cross-track stays ≤ ``simulation.acquisition_threshold_m``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from auv_drake.analysis.records import ChannelFigures, PathFollowing, Record, RunMetrics, ViolationCounts
from auv_drake.config import ConfigError, load_dataclass, load_yaml_file
from auv_drake.scenario import available_scenarios, load_scenario, scenario_directory

__all__ = ["SuiteConfig", "load_suite", "available_suites", "run_suite", "suite_markdown"]


@dataclass(frozen=True)
class SuiteConfig:
    """A named list of scenarios and the duration each runs for."""

    name: str = "default"
    scenarios: tuple[str, ...] = field(default=("paper",))
    duration_s: float = field(default=300.0, metadata={"positive": True})


def suite_directory() -> Path:
    """``auv_drake/scenarios/suites/`` (package data)."""
    return scenario_directory() / "suites"


def available_suites() -> list[str]:
    return sorted(p.stem for p in suite_directory().glob("*.yaml"))


def load_suite(name_or_path: str | Path = "default") -> SuiteConfig:
    """Load a suite by name or path; every scenario it names must exist (``suite.scenarios``)."""
    path = Path(name_or_path)
    if not (path.suffix in (".yaml", ".yml") or path.exists()):
        path = suite_directory() / f"{name_or_path}.yaml"
        if not path.exists():
            raise ConfigError(
                f"suite: unknown suite {str(name_or_path)!r} (available: {', '.join(available_suites())},"
                " or a path to a .yaml file)"
            )
    data = load_yaml_file(path) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a suite must be a mapping")
    data.setdefault("name", path.stem)
    suite = load_dataclass(SuiteConfig, data, "suite")
    if not suite.scenarios:
        raise ConfigError("suite.scenarios: must name at least one scenario")
    known = set(available_scenarios())
    for i, name in enumerate(suite.scenarios):
        if name not in known and not Path(name).exists():
            available = ", ".join(sorted(known))
            raise ConfigError(f"suite.scenarios[{i}]: unknown scenario {name!r} (available: {available})")
    return suite


def _row(metrics: Mapping[str, Any] | RunMetrics) -> dict[str, Any]:
    m = RunMetrics.from_json_dict(metrics)
    steady = m.phase("steady_phase")
    containment = [v for v in (m.tube_containment or ChannelFigures()).values() if v is not None]
    path = m.path_following or PathFollowing()

    def state(counts: ViolationCounts | None) -> int | None:
        return None if counts is None else counts.state

    def plain(record: Record | None) -> dict[str, Any] | None:
        return None if record is None else record.to_json_dict()

    return {
        "steady_max_position_deviation_m": steady.max_position_deviation_m,
        "position_deviation_growth": m.position_deviation_growth,
        "steady_max_yaw_deviation_deg": steady.max_yaw_deviation_deg,
        "steady_max_course_deviation_deg": steady.max_course_deviation_deg,
        "constraint_violations": plain(m.constraint_violations),
        "state_violations_all_steps": state(m.constraint_violations_all_steps),
        "state_violations_after_box_entry": state(m.constraint_violations_after_box_entry),
        "tube_containment_min": min(containment) if containment else None,
        "fallbacks": m.fallbacks,
        "step_time_median_ms": None if m.step_time_ms is None else m.step_time_ms.median,
        "trigger": plain(m.trigger),
        "cross_track_steady_max_m": path.cross_track_steady_max_m,
        "along_track_lag_steady_max_m": path.along_track_lag_steady_max_m,
        "along_track_lag_final_m": path.along_track_lag_final_m,
        "acquisition_time_s": path.acquisition_time_s,
        "lost_path": path.lost_path,
    }


def run_suite(
    suite: SuiteConfig,
    out_dir: Path,
    controllers: Sequence[str],
    duration_s: float | None = None,
    progress: Callable[[str, str, float], None] | None = None,
) -> dict[str, Any]:
    """Run every scenario of ``suite`` with every controller; write ``suite.md``, ``suite.json``, ``suite.png``."""
    from auv_drake.analysis.json_io import write_json
    from auv_drake.compare import run_comparison

    out_dir = Path(out_dir)
    duration = suite.duration_s if duration_s is None else float(duration_s)
    table: dict[str, dict[str, Any]] = {}
    for name in suite.scenarios:
        scenario = load_scenario(name)
        callback = (lambda c, t, s=scenario.name: progress(s, c, t)) if progress else None
        summary = run_comparison(scenario, out_dir / scenario.name, controllers, duration, progress=callback,
                                 figures=False, recording=False)
        table[scenario.name] = {c: _row(m) for c, m in summary["metrics"].items()}
    result = {"suite": suite.name, "duration_s": duration, "controllers": list(controllers), "table": table}
    write_json(out_dir / "suite.json", result)
    (out_dir / "suite.md").write_text(suite_markdown(result))
    from auv_drake.viz.figures import suite_figure

    suite_figure(result, out_dir / "suite.png")
    return result


def _f(value: Any, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _count(value: Any) -> str:
    return "–" if value is None else str(int(value))


def suite_markdown(result: dict[str, Any]) -> str:
    """The suite table as Markdown (one row per scenario and controller)."""
    lines = [
        f"# Scenario suite `{result['suite']}` ({result['duration_s']:.0f} s runs)",
        "",
        "Steady phase: t ≥ 30 s. Growth: maximum position deviation over the last third of the run divided"
        " by that over the middle third (≤ 1.1: no drift). Violations: tube-mode steps (`mpc`: after start-up),"
        " the state count measured on the plant's water-relative velocity; input and rate counts are"
        " structural wherever a channel QP succeeds. All steps: state-box violations over the whole run,"
        " start-up included, and in brackets from the first step the vehicle is inside the box (a vehicle"
        " released across a current starts outside it). Path following (`docs/metrics.md`): cross-track is the"
        " distance to the nearest point of the path's geometry, the lag the arc length from it to the timed"
        " reference point (positive: behind); acquisition: the time from which the cross-track stays within"
        " `simulation.acquisition_threshold_m`; their steady phase starts `simulation.steady_after_acquisition_s`"
        " later; `(lost)`: the cross-track exceeded `simulation.lost_path_cross_track_m` after the run first"
        " reached the path.",
        "",
        "| scenario | controller | steady max position (m) | growth | yaw (°) | course (°) |"
        " violations state / input / rate | all steps: state (after box entry) | containment (min) | fallbacks |"
        " step median (ms) | cross-track steady max (m) | lag steady max abs / final (m) | acquisition (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario, rows in result["table"].items():
        for controller, row in rows.items():
            cv = row["constraint_violations"] or {}
            violations = " / ".join(str(cv.get(k, "–")) for k in ("state", "input", "rate")) if cv else "–"
            lines.append(
                f"| {scenario} | {controller} | {_f(row['steady_max_position_deviation_m'])} |"
                f" {_f(row['position_deviation_growth'], 2)} | {_f(row['steady_max_yaw_deviation_deg'], 2)} |"
                f" {_f(row['steady_max_course_deviation_deg'], 2)} | {violations} |"
                f" {_count(row.get('state_violations_all_steps'))}"
                f" ({_count(row.get('state_violations_after_box_entry'))}) |"
                f" {_f(row['tube_containment_min'])} | {row['fallbacks'] if row['fallbacks'] is not None else '–'} |"
                f" {_f(row['step_time_median_ms'])} | {_f(row.get('cross_track_steady_max_m'))} |"
                f" {_f(row.get('along_track_lag_steady_max_m'))} / {_f(row.get('along_track_lag_final_m'))} |"
                f" {_f(row.get('acquisition_time_s'), 2)}{' (lost)' if row.get('lost_path') else ''} |"
            )
    return "\n".join(lines) + "\n"
