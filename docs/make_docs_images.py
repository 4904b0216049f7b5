"""Regenerate the README images: ``docs/recording.png`` (the recording mid-run, close to the
vehicles) and ``docs/fig4.png`` (the Fig. 4 analogue), from the paper comparison.

Run: ``python docs/make_docs_images.py`` (≈ 1 min; needs Chromium for the screenshot).
"""

from __future__ import annotations

import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np

from auv_drake.compare import resolve_synthesis
from auv_drake.scenario import load_scenario
from auv_drake.simulation import simulate
from auv_drake.viz.browser import screenshot
from auv_drake.viz.figures import make_figures
from auv_drake.viz.recording import display_pose, record_runs

SNAPSHOT_S = 50.0


def main(docs: Path | None = None) -> None:
    docs = docs or Path(__file__).resolve().parent
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenario, synthesis = resolve_synthesis(load_scenario("paper"))
    logs = [simulate(scenario, name, 100.0, synthesis=synthesis) for name in ("mpc", "rtmpc", "atmpc")]
    k = int(round(SNAPSHOT_S / scenario.simulation.control_period_s))
    target = display_pose(logs[-1].pose[k]).translation()
    heading = np.array([np.cos(logs[-1].pose[k, 4]), -np.sin(logs[-1].pose[k, 4]), 0.0])
    camera = target - 4.0 * heading + np.array([0.0, 3.0, 1.5])
    with tempfile.TemporaryDirectory() as folder:
        html = record_runs(logs, scenario, Path(folder) / "recording.html", camera=(camera, target))
        screenshot(html, docs / "recording.png", playback_s=SNAPSHOT_S)
        figures = make_figures(logs, scenario, Path(folder), synthesis=synthesis)
        fig4 = next(p for p in figures if p.name.startswith("fig4"))
        shutil.copyfile(fig4, docs / "fig4.png")
    print(f"wrote {docs / 'recording.png'} and {docs / 'fig4.png'}")


if __name__ == "__main__":
    main()
