"""The mission table of a ``--missions`` campaign: ``missions.md``, ``missions.json``, ``missions.parquet``.

Every figure is read from the campaign table (``runs.parquet``: ``metrics.json`` flattened with
underscores, :func:`auv_drake.campaign.tasks.flatten_metrics`); nothing is recomputed here. A
figure the metrics do not (yet) report is shown as ``n/a``. The columns are found by name:
:data:`PATH_FIGURES` and :data:`CERTIFICATE_FIGURES` list the figures always shown (``n/a`` when
absent), and every other column starting with one of :data:`FIGURE_PREFIXES` is shown too, so a new
``path_following.*`` or ``certificate_binding.*`` key appears without a change here
(``docs/campaign.md``, *Missions*).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from auv_drake.analysis.json_io import json_text

__all__ = [
    "PATH_FIGURES",
    "TIMED_FIGURES",
    "CERTIFICATE_FIGURES",
    "FIGURE_PREFIXES",
    "CROSS_TRACK_GOAL_M",
    "mission_rows",
    "aggregate",
    "write_mission_table",
]

#: Path-following figures (the ``path_following`` block of ``metrics.json``), always shown.
PATH_FIGURES: tuple[str, ...] = (
    "path_following_cross_track_steady_max_m",
    "path_following_cross_track_max_after_acquisition_m",
    "path_following_acquisition_time_s",
    "path_following_along_track_lag_steady_max_m",
    "path_following_lost_path",
)

#: Deviation from the *timed* reference that ``metrics.json`` reports today, shown after the path-following
#: figures for context (a vehicle released off the path or behind it is far from the timed point even
#: when it follows the path).
TIMED_FIGURES: tuple[str, ...] = (
    "tracking_phase_max_position_deviation_m",
    "max_position_deviation_m",
)

#: Certificate and tube figures, always shown (``n/a`` for a controller without them).
CERTIFICATE_FIGURES: tuple[str, ...] = (
    "certified_fraction_surge",
    "certified_fraction_heading",
    "certified_fraction_depth",
    "certificate_binding_surge_row",
    "certificate_binding_heading_row",
    "certificate_binding_depth_row",
    "constraint_violations_state",
    "constraint_violations_input",
    "constraint_violations_rate",
    "certificate_preconditions_lowest",
    "tube_containment_surge",
    "tube_containment_heading",
    "tube_containment_depth",
    "fallbacks",
)

#: Any other column with one of these prefixes is shown as well (after the listed ones). The binding
#: constraint's other details (its message, limits, cell) stay in the JSON/parquet table only.
FIGURE_PREFIXES: tuple[str, ...] = ("path_following_", "certified_fraction_", "tube_containment_")

#: The cross-track goal of the aggregate: the fraction of missions with a steady maximum at most this (m).
CROSS_TRACK_GOAL_M = 0.05

_MISSION_COLUMNS = (
    "mission_family", "mission_description", "path_speed_min_m_s", "path_speed_max_m_s", "current_speed_m_s",
    "current_from_deg", "delta_cd", "release_distance_m", "release_depth_offset_m", "release_yaw_offset_deg",
    "synthesis_status", "synthesis_message", "synthesis_wall_time_s", "synthesis_certified_fraction_surge",
    "synthesis_certified_fraction_heading", "synthesis_certified_fraction_depth",
)
_PRECONDITION_PREFIX = "certificate_preconditions_"


def _lowest_precondition(table: pd.DataFrame) -> tuple[pd.Series, pd.Series]:
    """Per row, the smallest ``certificate.preconditions.*`` fraction and its name (NaN/"" without)."""
    names = [c for c in table.columns
             if c.startswith(_PRECONDITION_PREFIX) and pd.api.types.is_numeric_dtype(table[c])]
    if not names:
        return pd.Series(math.nan, index=table.index), pd.Series("", index=table.index)
    values = table[names].apply(pd.to_numeric, errors="coerce").astype(float)
    lowest = values.min(axis=1, skipna=True)
    which = values.fillna(np.inf).idxmin(axis=1).str.removeprefix(_PRECONDITION_PREFIX).where(lowest.notna(), "")
    return lowest, which


def figure_columns(table: pd.DataFrame) -> tuple[list[str], list[str]]:
    """The path-following and the certificate columns to show: the listed ones, then any other present
    column with one of :data:`FIGURE_PREFIXES` (path-following ones with the first group)."""
    listed = set(PATH_FIGURES) | set(CERTIFICATE_FIGURES) | set(TIMED_FIGURES)
    extra = sorted(c for c in table.columns if c.startswith(FIGURE_PREFIXES) and c not in listed)
    path = list(PATH_FIGURES) + [c for c in extra if c.startswith("path_following_")]
    path += [c for c in TIMED_FIGURES if c in table]
    certificate = list(CERTIFICATE_FIGURES) + [c for c in extra if not c.startswith("path_following_")]
    return path, certificate


def mission_rows(table: pd.DataFrame) -> pd.DataFrame:
    """One row per (mission, controller): key, status, error, the mission's columns and every figure.

    Missing figures are absent columns of the campaign table; they become NaN here (``n/a`` in the
    Markdown).
    """
    table = table.copy()
    lowest, which = _lowest_precondition(table)
    table["certificate_preconditions_lowest"] = lowest
    table["certificate_preconditions_lowest_name"] = which
    path, certificate = figure_columns(table)
    leading = ["run_id", "mission_name", "controller", "status", "error"]
    columns = leading + [c for c in _MISSION_COLUMNS if c in table] + path + certificate
    columns += ["certificate_preconditions_lowest_name"]
    out = pd.DataFrame({c: (table[c] if c in table else pd.Series(math.nan, index=table.index)) for c in columns})
    return out.rename(columns={"run_id": "mission"}).sort_values(["mission", "controller"]).reset_index(drop=True)


def mission_level(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per mission: its columns (:data:`_MISSION_COLUMNS`), each the first value any of its rows
    has (the synthesis columns are on the rows of the controllers that use the synthesis)."""
    present = [c for c in ("mission_name", *_MISSION_COLUMNS) if c in rows]
    data = rows[["mission", *present]].copy()
    for name in present:
        if not pd.api.types.is_numeric_dtype(data[name]):
            data[name] = data[name].where(data[name].astype("string").fillna("") != "", None)
    return data.groupby("mission", sort=True).first().reset_index()


def _numeric(series: pd.Series) -> np.ndarray:
    if pd.api.types.is_bool_dtype(series):
        return series.astype(float).to_numpy(float)
    values = pd.to_numeric(series, errors="coerce").to_numpy(float)
    return values[np.isfinite(values)]


def aggregate(rows: pd.DataFrame) -> dict[str, Any]:
    """Per controller, over missions: median, p10, p90 and max of every numeric figure (rows that ran),
    the fraction of missions with ``path_following_cross_track_steady_max_m`` ≤ :data:`CROSS_TRACK_GOAL_M`
    (of all missions, refused ones counting as misses; ``None`` without the figure), and status counts;
    plus the synthesis' median certified fractions over missions."""
    path, certificate = figure_columns(rows)
    out: dict[str, Any] = {"controllers": {}, "synthesis": {}}
    for controller, group in rows.groupby("controller", sort=True):
        ran = group[group["status"].isin(["ok", "diverged"])]
        figures = {}
        for name in path + certificate:
            if name not in ran or ran[name].dtype == object or pd.api.types.is_string_dtype(ran[name]):
                continue
            values = _numeric(ran[name].dropna())
            values = values[np.isfinite(values)]
            if len(values):
                figures[name] = {"n": int(len(values)), "median": float(np.median(values)),
                                 "p10": float(np.percentile(values, 10)), "p90": float(np.percentile(values, 90)),
                                 "max": float(values.max())}
        goal = None
        name = "path_following_cross_track_steady_max_m"
        steady = pd.to_numeric(group[name], errors="coerce") if name in group else pd.Series(dtype=float)
        if steady.notna().any():
            goal = float((steady <= CROSS_TRACK_GOAL_M).sum() / len(group))
        out["controllers"][str(controller)] = {
            "missions": int(group["mission"].nunique()),
            "status": {str(k): int(v) for k, v in group["status"].value_counts().items()},
            "cross_track_goal_fraction": goal,
            "figures": figures,
        }
    missions = mission_level(rows)
    if "synthesis_status" in missions:
        with_synthesis = missions[missions["synthesis_status"].notna()]
        counts = with_synthesis["synthesis_status"].value_counts().to_dict()
        out["synthesis"] = {
            "missions": int(len(with_synthesis)),
            "status": {str(k): int(v) for k, v in counts.items()},
            **{f"median_certified_fraction_{c}": _median(with_synthesis.get(f"synthesis_certified_fraction_{c}"))
               for c in ("surge", "heading", "depth")},
        }
    return out


def _median(series: pd.Series | None) -> float | None:
    if series is None:
        return None
    values = _numeric(series)
    return float(np.median(values)) if len(values) else None


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)) or value is pd.NA:
        return "n/a"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.4g}"
    text = str(value).replace("|", "\\|").replace("\n", " ")
    return text if text else "n/a"


def _short(name: str) -> str:
    for prefix in ("path_following_", "certificate_"):
        name = name.removeprefix(prefix)
    return name


def _table(header: list[str], lines: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header), *("| " + " | ".join(r) + " |" for r in lines)]


def _markdown(rows: pd.DataFrame, summary: Mapping[str, Any], manifest: Mapping[str, Any]) -> str:
    path, certificate = figure_columns(rows)
    missions = mission_level(rows)
    controllers = sorted(rows["controller"].unique())
    lines = [
        "# Mission campaign",
        "",
        f"{len(missions)} missions drawn with seed {manifest.get('seed')} (`auv_drake.campaign.missions.draw_mission`),"
        f" {manifest.get('duration_s'):g} s each, controllers {', '.join(controllers)}; {len(rows)} rows. "
        "Every figure is read from the run's `metrics.json`; `n/a`: not reported (a figure the metrics do not "
        "have yet, or a controller without it). Each mission's scenario is `missions/mission-XXXX.yaml` "
        "(`auv-drake compare --scenario missions/mission-XXXX.yaml` reruns it).",
        "",
        "## Missions",
        "",
    ]
    body = [_mission_row(m) for _, m in missions.iterrows()]
    lines += _table(["#", "name", "mission", "synthesis (surge / heading / depth)"], body)

    lines += ["", "## Path following", ""]
    header = ["#", "controller", "status", *(_short(c) for c in path)]
    lines += _table(header, [[str(int(r["mission"])), r["controller"], _cell(r["status"]),
                              *(_cell(r.get(c)) for c in path)] for _, r in rows.iterrows()])

    lines += ["", "## Certificate and tube (`constraint_violations`: tube-mode steps)", ""]
    header = ["#", "controller", *(_short(c) for c in certificate)]
    lines += _table(header, [_certificate_row(r, certificate) for _, r in rows.iterrows()])

    not_ok = rows[rows["status"] != "ok"]
    lines += ["", "## Refusals and failures", ""]
    if len(not_ok):
        lines += _table(["#", "controller", "status", "message"],
                        [[str(int(r["mission"])), r["controller"], r["status"], _cell(r.get("error"))[:400]]
                         for _, r in not_ok.iterrows()])
    else:
        lines.append("None: every row ran and passed the sanity check.")
    lines += _aggregate_lines(summary, controllers, path + certificate)
    return "\n".join(lines) + "\n"


def _mission_row(m: pd.Series) -> list[str]:
    """A row of the missions table: number, name, description and the synthesis' outcome."""
    synthesis = m.get("synthesis_status")
    if synthesis == "ok":
        text = "certified " + " / ".join(_cell(m.get(f"synthesis_certified_fraction_{c}"))
                                         for c in ("surge", "heading", "depth"))
    elif isinstance(synthesis, str) and synthesis:
        text = f"{synthesis}: {_cell(m.get('synthesis_message'))[:300]}"
    else:
        text = "not run (no controller needs it)"
    return [str(int(m["mission"])), _cell(m.get("mission_name")), _cell(m.get("mission_description")), text]


def _certificate_row(r: pd.Series, certificate: list[str]) -> list[str]:
    """A row of the certificate table; the lowest precondition below 1 names which one it is."""
    cells = []
    for c in certificate:
        cell = _cell(r.get(c))
        if c == "certificate_preconditions_lowest" and cell != "n/a" and float(r.get(c)) < 1.0:
            cell += f" ({_cell(r.get('certificate_preconditions_lowest_name'))})"
        cells.append(cell)
    return [str(int(r["mission"])), r["controller"], *cells]


def _aggregate_lines(summary: Mapping[str, Any], controllers: list[str], figures: list[str]) -> list[str]:
    """The aggregate section: per controller the goal fraction, the synthesis medians, and per figure
    the median (p10–p90; max) over the missions."""
    lines = ["", "## Aggregate over missions", ""]
    goal_cells = []
    for c in controllers:
        entry = summary["controllers"].get(c, {})
        status = ", ".join(f"{k} {v}" for k, v in sorted(entry.get("status", {}).items()))
        goal_cells.append([c, str(entry.get("missions", 0)), status, _cell(entry.get("cross_track_goal_fraction"))])
    goal = f"fraction with cross-track steady max ≤ {CROSS_TRACK_GOAL_M:g} m"
    lines += _table(["controller", "missions", "status", goal], goal_cells)
    synthesis = summary.get("synthesis") or {}
    if synthesis:
        status = ", ".join(f"{k} {v}" for k, v in sorted(synthesis.get("status", {}).items()))
        lines += ["", f"Synthesis over {synthesis.get('missions', 0)} missions ({status}): median certified fraction "
                  f"surge {_cell(synthesis.get('median_certified_fraction_surge'))}, heading "
                  f"{_cell(synthesis.get('median_certified_fraction_heading'))}, depth "
                  f"{_cell(synthesis.get('median_certified_fraction_depth'))}."]
    lines += ["", "Per figure over the missions each controller ran (status ok or diverged): median (p10–p90; max) "
              "[missions]; figures no controller reports are left out, except the path-following ones:", ""]
    body = []
    for name in figures:
        cells = []
        for c in controllers:
            figure = summary["controllers"].get(c, {}).get("figures", {}).get(name)
            cells.append("n/a" if figure is None else
                         f"{_cell(figure['median'])} ({_cell(figure['p10'])}–{_cell(figure['p90'])}; "
                         f"max {_cell(figure['max'])}) [{figure['n']}]")
        if name in PATH_FIGURES or any(cell != "n/a" for cell in cells):
            body.append([_short(name), *cells])
    lines += _table(["figure", *controllers], body)
    return lines


def write_mission_table(table: pd.DataFrame, out: Path, manifest: Mapping[str, Any]) -> Path:
    """Write ``out/missions.md``, ``out/missions.json`` (rows and aggregate) and ``out/missions.parquet``
    (the rows); returns the Markdown path."""
    from auv_drake.campaign.store import _normalise, atomic_write_bytes

    out = Path(out)
    if table.empty:
        rows = pd.DataFrame(columns=["mission", "controller", "status"])
        text = "# Mission campaign\n\nNo rows.\n"
        summary: dict[str, Any] = {"controllers": {}, "synthesis": {}}
    else:
        rows = mission_rows(table)
        summary = aggregate(rows)
        text = _markdown(rows, summary, manifest)
    data = {"manifest": dict(manifest), "aggregate": summary, "rows": rows.to_dict("records")}
    atomic_write_bytes(out / "missions.md", lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    atomic_write_bytes(out / "missions.json",
                       lambda tmp: Path(tmp).write_text(json_text(data, indent=1, fallback=str)))
    frame = _normalise(rows.copy())
    atomic_write_bytes(out / "missions.parquet", lambda tmp: frame.to_parquet(tmp, index=False))
    return out / "missions.md"
