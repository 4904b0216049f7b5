"""``summary.md`` and ``summary.png`` of a campaign table (percentiles, containment, violations)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["KEY_FIGURES", "PATH_FOLLOWING_FIGURES", "summarise", "write_summary"]

#: Figures whose distribution the summary reports (those present in the table).
KEY_FIGURES: tuple[str, ...] = (
    "max_position_deviation_m",
    "tracking_phase_max_position_deviation_m",
    "max_pitch_deviation_deg",
    "max_yaw_deviation_deg",
    "integral_deviation_x",
    "integral_deviation_y",
    "integral_deviation_z",
    "step_time_ms_p99",
    "step_time_ms_max",
    "realtime_factor",
)
_CONTAINMENT = ("tube_containment_surge", "tube_containment_heading", "tube_containment_depth")
_VIOLATIONS = ("constraint_violations_state", "constraint_violations_input", "constraint_violations_rate")
_EVENTS = ("fallbacks", "qp_failures", "rigid_retries", "input_rows_relaxed")
#: The flattened ``tube_hand_back`` of ``metrics.json``: its time, NaN for a run whose tube was not
#: handed back (``docs/design.md`` §9, "Hand-back"); counted as the event ``tube_hand_backs``.
_HAND_BACK_TIME = "tube_hand_back_time_s"
_HAND_BACK_EVENT = "tube_hand_backs"
_PERCENTILES = (50, 90, 99)
#: Path-following figures (``docs/metrics.md``; ``metrics.json`` ``path_following`` flattened by
#: ``flatten_metrics``) reported as median and 95th percentile over the runs that have them.
PATH_FOLLOWING_FIGURES: tuple[str, ...] = (
    "path_following_cross_track_steady_max_m",
    "path_following_acquisition_time_s",
    "path_following_along_track_lag_steady_max_m",
    "path_following_along_track_lag_final_m",
)
_ACQUIRED = "path_following_acquisition_time_s"
_LOST = "path_following_lost_path"


def _groups(table: pd.DataFrame):
    return table.groupby(["controller", "scale"], sort=True)


def summarise(table: pd.DataFrame) -> dict[tuple[str, float], dict[str, object]]:
    """Per (controller, scale): counts by status, percentiles, containment and violation figures.

    Percentiles are over rows with status ``ok`` or ``diverged`` (finite values only).
    ``path_following`` has, per figure of :data:`PATH_FOLLOWING_FIGURES`, the median ``p50``, the
    ``p95`` and the number of runs ``n`` with a value (a run never acquired has no acquisition time
    and no steady figures), plus ``runs_acquired`` and ``runs_lost_path``.
    Containment rate is the mean over runs of the per-run fraction of tube-mode steps inside the
    tube, per channel; also the share of runs with every channel at 100 % and the smallest
    per-run, per-channel fraction.
    """
    out: dict[tuple[str, float], dict[str, object]] = {}
    if table.empty:
        return out
    for (controller, scale), group in _groups(table):
        status = group["status"].value_counts().to_dict()
        ran = group[group["status"].isin(["ok", "diverged"])]
        entry: dict[str, object] = {
            "rows": len(group),
            "ok": int(status.get("ok", 0)),
            "diverged": int(status.get("diverged", 0)),
            "failed": int(status.get("failed", 0)),
            "percentiles": {},
            "containment": {},
            "violations": {},
            "path_following": {},
        }
        for name in KEY_FIGURES:
            if name in ran:
                values = pd.to_numeric(ran[name], errors="coerce").to_numpy(float)
                values = values[np.isfinite(values)]
                if len(values):
                    entry["percentiles"][name] = {
                        **{f"p{p}": float(np.percentile(values, p)) for p in _PERCENTILES},
                        "max": float(values.max()),
                    }
        entry["path_following"] = _path_following(ran)
        present = [c for c in _CONTAINMENT if c in ran]
        for name in present:
            values = pd.to_numeric(ran[name], errors="coerce")
            entry["containment"][name.removeprefix("tube_containment_")] = float(values.mean())
        if present:
            full = (ran[present].apply(pd.to_numeric, errors="coerce") >= 1.0).all(axis=1)
            entry["containment"]["runs_fully_contained"] = float(full.mean()) if len(full) else float("nan")
            worst = ran[present].apply(pd.to_numeric, errors="coerce").min(axis=1).min()
            entry["containment"]["worst_run"] = float(worst)
        for name in (*_VIOLATIONS, *_EVENTS):
            if name in ran:
                values = pd.to_numeric(ran[name], errors="coerce").fillna(0)
                entry["violations"][name] = {
                    "total": float(values.sum()),
                    "runs_with_any": int((values > 0).sum()),
                }
        if _HAND_BACK_TIME in ran or "tube_hand_back" in ran:  # the metrics have the key (null when not handed back)
            handed = (int(np.isfinite(pd.to_numeric(ran[_HAND_BACK_TIME], errors="coerce").to_numpy(float)).sum())
                      if _HAND_BACK_TIME in ran else 0)
            entry["violations"][_HAND_BACK_EVENT] = {"total": float(handed), "runs_with_any": handed}
        out[(str(controller), float(scale))] = entry
    return out


def _path_following(ran: pd.DataFrame) -> dict[str, object]:
    """Median and p95 of each path-following figure over ``ran``; runs acquired and lost."""
    out: dict[str, object] = {}
    for name in PATH_FOLLOWING_FIGURES:
        if name in ran:
            values = pd.to_numeric(ran[name], errors="coerce").to_numpy(float)
            values = values[np.isfinite(values)]
            out[name] = ({"p50": float(np.median(values)), "p95": float(np.percentile(values, 95)), "n": len(values)}
                         if len(values) else {"p50": float("nan"), "p95": float("nan"), "n": 0})
    if _ACQUIRED in ran:
        out["runs_acquired"] = int(np.isfinite(pd.to_numeric(ran[_ACQUIRED], errors="coerce").to_numpy(float)).sum())
    if _LOST in ran:
        out["runs_lost_path"] = int((pd.to_numeric(ran[_LOST], errors="coerce").fillna(0) > 0).sum())
    return out


def _fmt(value: float) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.4g}"


def _markdown(table: pd.DataFrame, summary: dict[tuple[str, float], dict[str, object]]) -> str:
    lines = ["# Campaign summary", ""]
    if table.empty:
        return "\n".join([*lines, "No rows.", ""])
    lines += [
        f"{len(table)} rows; {table['run_id'].nunique()} runs; controllers "
        f"{', '.join(sorted(table['controller'].unique()))}; scales "
        f"{', '.join(f'{s:g}' for s in sorted(table['scale'].unique()))}.",
        "",
        "## Status",
        "",
        "| controller | scale | rows | ok | diverged | failed |",
        "|---|---|---|---|---|---|",
    ]
    for (c, s), e in summary.items():
        lines.append(f"| {c} | {s:g} | {e['rows']} | {e['ok']} | {e['diverged']} | {e['failed']} |")
    lines += ["", "## Tube containment (mean fraction of tube-mode steps inside the tube)", ""]
    if any(e["containment"] for e in summary.values()):
        lines += [
            "| controller | scale | surge | heading | depth | runs fully contained | lowest run containment |",
            "|---|---|---|---|---|---|---|",
        ]
        for (c, s), e in summary.items():
            k = e["containment"]
            cells = [
                _fmt(k.get(n, float("nan"))) for n in ("surge", "heading", "depth", "runs_fully_contained", "worst_run")
            ]
            lines.append(f"| {c} | {s:g} | " + " | ".join(cells) + " |")
    else:
        lines.append("No containment figures (no tube controller in this table).")
    lines += ["", "## Constraint violations and fault events (total over runs / runs with any)", ""]
    names = [n for n in (*_VIOLATIONS, *_EVENTS) if n in table]
    if any(_HAND_BACK_EVENT in e["violations"] for e in summary.values()):
        names.append(_HAND_BACK_EVENT)
    if names:
        lines += ["| controller | scale | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
        for (c, s), e in summary.items():
            v = e["violations"]
            cells = [f"{v[n]['total']:g} / {v[n]['runs_with_any']}" if n in v else "–" for n in names]
            lines.append(f"| {c} | {s:g} | " + " | ".join(cells) + " |")
    else:
        lines.append("No violation counts in this table (controllers that do not report them).")
    lines += ["", "## Path following (median / p95 over the runs with a value, `docs/metrics.md`)", ""]
    if any(e["path_following"] for e in summary.values()):
        lines += [
            "| controller | scale | runs acquired | runs that lost the path | cross-track steady max (m) |"
            " acquisition (s) | lag steady max abs (m) | lag final (m) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for (c, s), e in summary.items():
            pf = e["path_following"]
            cells = [f"{_fmt(pf[n]['p50'])} / {_fmt(pf[n]['p95'])}" if n in pf else "–"
                     for n in PATH_FOLLOWING_FIGURES]
            lines.append(f"| {c} | {s:g} | {pf.get('runs_acquired', '–')} / {e['ok'] + e['diverged']} |"
                         f" {pf.get('runs_lost_path', '–')} | " + " | ".join(cells) + " |")
    else:
        lines.append("No path-following figures in this table (runs from before they were computed).")
    lines += ["", "## Percentiles (rows with status ok or diverged)", ""]
    lines += ["| controller | scale | figure | p50 | p90 | p99 | max |", "|---|---|---|---|---|---|---|"]
    for (c, s), e in summary.items():
        for name, p in e["percentiles"].items():
            lines.append(
                f"| {c} | {s:g} | {name} | {_fmt(p['p50'])} | {_fmt(p['p90'])} | {_fmt(p['p99'])} | {_fmt(p['max'])} |"
            )
    failed = table[table["status"] != "ok"]
    if len(failed):
        lines += [
            "",
            "## Runs not ok (first 20)",
            "",
            "| run_id | controller | scale | status | error |",
            "|---|---|---|---|---|",
        ]
        for _, r in failed.head(20).iterrows():
            error = str(r.get("error", "")).replace("|", "\\|").replace("\n", " ")[:160]
            lines.append(f"| {r['run_id']} | {r['controller']} | {r['scale']:g} | {r['status']} | {error} |")
    lines += ["", "![distributions](summary.png)", ""]
    return "\n".join(lines)


def _plot(table: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("max_position_deviation_m", "max position deviation (m)")]
    panels += [(n, n.removeprefix("tube_containment_") + " containment") for n in _CONTAINMENT if n in table]
    violations = [n for n in _VIOLATIONS if n in table]
    if violations:
        panels.append(("__violations__", "constraint violations (state+input+rate)"))
    ran = table[table["status"].isin(["ok", "diverged"])]
    groups = [(f"{c}\n×{s:g}", g) for (c, s), g in _groups(ran)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    for ax, (name, title) in zip(axes[0], panels):
        data, labels = [], []
        for label, g in groups:
            if name == "__violations__":
                values = g[violations].apply(pd.to_numeric, errors="coerce").fillna(0).sum(axis=1).to_numpy(float)
            elif name in g:
                values = pd.to_numeric(g[name], errors="coerce").to_numpy(float)
            else:
                continue
            values = values[np.isfinite(values)]
            if len(values):
                data.append(values)
                labels.append(label)
        if data:
            ax.boxplot(data, showfliers=True)
            ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
        else:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def write_summary(table: pd.DataFrame, out: Path) -> Path:
    """Write ``out/summary.md`` and ``out/summary.png``; returns the Markdown path."""
    from auv_drake.campaign.store import atomic_write_bytes

    out = Path(out)
    summary = summarise(table)
    text = _markdown(table, summary)
    atomic_write_bytes(out / "summary.md", lambda tmp: Path(tmp).write_text(text))
    if not table.empty:
        atomic_write_bytes(out / "summary.png", lambda tmp: _plot(table, Path(tmp)))
    return out / "summary.md"
