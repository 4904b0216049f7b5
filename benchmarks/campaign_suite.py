"""Monte Carlo campaigns over the scenario suite and their combined table (``docs/campaign-suite.md``).

Runs ``auv-drake campaign`` once per suite scenario (each run samples τ_d, δ_CD ∈ [−0.3, 0.3] and
initial pose offsets, ``docs/campaign.md``) and writes one Markdown table over every campaign::

    python benchmarks/campaign_suite.py --runs 10 --controllers mpc,rtmpc,atmpc,ilos-pid --out results/campaign-suite
    python benchmarks/campaign_suite.py --runs 40 --controllers rtmpc,atmpc --out results/campaign-tube

``--table-only`` rebuilds the table from campaigns already on disk. Columns: runs that finished;
steady-phase (t ≥ 30 s) maximum position deviation, median and maximum over the runs; runs above
1 m; tube-mode violations (state / input / rate); state-box violations over all steps and from the
first in-box step on (``constraint_violations_after_box_entry``: start-up can only keep a box it
starts in); the lowest tube containment; the lowest fraction of tube steps on which each
certificate precondition held (speed range, nominal box, nominal input, current error); fallbacks.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from auv_drake.suite import load_suite

_PRECONDITIONS = ("certificate_preconditions_speed_range", "certificate_preconditions_current_error",
                  *(f"certificate_preconditions_nominal_box_{c}" for c in ("surge", "heading", "depth")),
                  *(f"certificate_preconditions_nominal_input_{c}" for c in ("surge", "heading", "depth")))
_CONTAINMENT = tuple(f"tube_containment_{c}" for c in ("surge", "heading", "depth"))


def _sum(group: pd.DataFrame, column: str) -> str:
    if column not in group:
        return "–"
    values = pd.to_numeric(group[column], errors="coerce").dropna()
    return "–" if values.empty else str(int(values.sum()))


def _lowest(group: pd.DataFrame, columns: tuple[str, ...]) -> str:
    present = [c for c in columns if c in group]
    if not present:
        return "–"
    values = group[present].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    values = values[np.isfinite(values)]
    return "–" if values.size == 0 else f"{values.min():.3f}"


def table_markdown(campaigns: dict[str, Path]) -> str:
    """One row per (scenario, controller) over the campaign folders ``campaigns`` (scenario → folder)."""
    lines = [
        "| scenario | controller | runs ok | steady-phase max position (m): median / max | runs above 1 m |"
        " tube-mode violations state / input / rate | all-steps state violations (after box entry) |"
        " containment (lowest) | preconditions (lowest) | fallbacks |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario, folder in campaigns.items():
        table = pd.read_parquet(folder / "runs.parquet")
        for controller, group in table.groupby("controller", sort=True):
            ran = group[group["status"] == "ok"]
            steady = pd.to_numeric(ran["steady_phase_max_position_deviation_m"], errors="coerce").to_numpy(float)
            tube = "tube_containment_surge" in ran and bool(ran["tube_containment_surge"].notna().any())
            violations = (" / ".join(_sum(ran, f"constraint_violations_{k}") for k in ("state", "input", "rate"))
                          if tube else "–")
            all_steps = (f"{_sum(ran, 'constraint_violations_all_steps_state')}"
                         f" ({_sum(ran, 'constraint_violations_after_box_entry_state')})"
                         if "constraint_violations_all_steps_state" in ran else "–")
            lines.append(
                f"| {scenario} | {controller} | {len(ran)}/{len(group)} |"
                f" {np.median(steady):.3f} / {steady.max():.3f} | {int(np.sum(steady > 1.0))} | {violations} |"
                f" {all_steps} | {_lowest(ran, _CONTAINMENT) if tube else '–'} |"
                f" {_lowest(ran, _PRECONDITIONS) if tube else '–'} | {_sum(ran, 'fallbacks')} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="sampled runs per scenario")
    parser.add_argument("--controllers", default="mpc,rtmpc,atmpc,ilos-pid")
    parser.add_argument("--suite", default="default", help="suite name or YAML path")
    parser.add_argument("--duration", type=float, default=100.0, help="simulated seconds per run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/campaign-suite"))
    parser.add_argument("--table-only", action="store_true", help="rebuild the table from campaigns on disk")
    args = parser.parse_args(argv)
    suite = load_suite(args.suite)
    campaigns = {name: args.out / name for name in suite.scenarios}
    if not args.table_only:
        for name, folder in campaigns.items():
            command = [sys.executable, "-m", "auv_drake.cli", "campaign", "--runs", str(args.runs),
                       "--controllers", args.controllers, "--workers", str(args.workers), "--scenario", name,
                       "--duration", str(args.duration), "--out", str(folder)]
            print(" ".join(command[2:]), flush=True)
            if subprocess.run(command).returncode != 0:  # the campaign printed its one-line reason
                print(f"campaign {name}: failed, left out of the table", flush=True)
    campaigns = {name: folder for name, folder in campaigns.items() if (folder / "runs.parquet").exists()}
    text = table_markdown(campaigns)
    (args.out / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
