"""Certified fractions on missions drawn at random, with the defaults only (``docs/design.md`` §14).

Draws ``--missions`` missions with :func:`auv_drake.campaign.missions.draw_mission` (lines, helices,
lawn-mowers, paper sines; currents up to 0.3 m/s from any direction; disturbance rows with their own
amplitude, frequency and phase; δ_CD in ±0.3), runs the offline synthesis of each (no closed loop)
and prints, per mission, the certified fraction per channel, the speed cells and state boxes the
design chose, what binds, the synthesis wall time and any refusal, then the medians::

    python benchmarks/mission_certificates.py --missions 100 --workers 2 --json results/mission-certificates.json

The closed-loop figures of the same missions come from ``auv-drake campaign --missions N``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tqdm import tqdm


def certify_mission(seed: int, index: int) -> dict[str, Any]:
    """Synthesise mission ``index`` of ``seed``; a refusal is a row with its message."""
    from auv_drake.campaign.missions import draw_mission
    from auv_drake.config import ConfigError
    from auv_drake.metrics_certificate import binding_figures
    from auv_drake.scenario import load_scenario
    from auv_drake.synthesis.results import SynthesisError
    from auv_drake.synthesis.synthesize import synthesize

    mission = draw_mission(seed, index)
    row: dict[str, Any] = {"index": index, "name": mission["name"], "description": mission["description"]}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "mission.yaml"
        path.write_text(yaml.safe_dump(mission))
        start = time.perf_counter()
        try:
            scenario = load_scenario(path)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = synthesize(scenario, use_cache=False)
        except (SynthesisError, ConfigError) as error:
            return {**row, "refused": str(error), "wall_time_s": time.perf_counter() - start}
    choices = {c["field"]: c["value"] for c in result.design.get("choices", ())}
    binding = binding_figures(result)
    return {
        **row, "refused": None, "wall_time_s": time.perf_counter() - start,
        "certified_fraction": result.certified_fractions(),
        "speed_cells": choices.get("synthesis.speed_cells"),
        "heading_state_max": choices.get("synthesis.heading_state_max"),
        "depth_state_max": choices.get("synthesis.depth_state_max"),
        "water_track": choices.get("estimator.water_track"),
        "schedule_m_s": choices.get("synthesis.speed_schedule_m_s"),
        "binding": {name: entry.get("row") for name, entry in binding.items()},
        "feasibility": [issue["message"] for issue in result.design.get("feasibility", ())],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = [pool.submit(certify_mission, args.seed, i) for i in range(args.missions)]
        for future in tqdm(futures, desc="missions", unit="mission"):
            rows.append(future.result())
            if args.json:  # the rows so far, so that an interrupted run keeps them
                args.json.parent.mkdir(parents=True, exist_ok=True)
                args.json.write_text(json.dumps({"rows": rows}, indent=2))
    print("| mission | surge / heading / depth | cells | heading box | binds (heading, depth) | time (s) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        if r["refused"]:
            print(f"| {r['name']} | refused: {r['refused']} | | | | {r['wall_time_s']:.1f} |")
            continue
        f = r["certified_fraction"]
        box = ", ".join(f"{v:.3g}" for v in r["heading_state_max"] or ())
        print(f"| {r['name']} | {f['surge']:.3f} / {f['heading']:.3f} / {f['depth']:.3f} | {r['speed_cells']} | "
              f"{box} | {r['binding']['heading']}, {r['binding']['depth']} | {r['wall_time_s']:.1f} |")
    done = [r for r in rows if not r["refused"]]
    summary: dict[str, Any] = {"missions": len(rows), "refused": len(rows) - len(done)}
    for name in ("surge", "heading", "depth"):
        values = np.array([r["certified_fraction"][name] for r in done])
        summary[name] = {"median": float(np.median(values)) if values.size else None,
                         "p10": float(np.percentile(values, 10)) if values.size else None,
                         "min": float(values.min()) if values.size else None,
                         "share_at_1": float(np.mean(values >= 1.0)) if values.size else None}
    times = np.array([r["wall_time_s"] for r in rows])
    summary["wall_time_s"] = {"median": float(np.median(times)), "p90": float(np.percentile(times, 90)),
                              "max": float(times.max())}
    print(json.dumps(summary, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"summary": summary, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
