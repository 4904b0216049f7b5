"""Regenerate the README images from the paper comparison: ``docs/recording.png`` (the recording
mid-run, follow camera), ``docs/fig4.png`` (the Fig. 4 analogue), and the recording at load and
after 5 s of playback, ``docs/recording-load.png`` and ``docs/recording-5s.png``, with the share of
the frame each controller's colour covers.

Run: ``python docs/make_docs_images.py`` (≈ 1 min; needs Chromium for the screenshots), or
``python docs/make_docs_images.py --recording results/paper/recording.html`` to make only the
load / 5-s pair from the recording an ``auv-drake compare`` run wrote (e.g.
``auv-drake compare --duration 20 --out /tmp/rec``, then ``--recording /tmp/rec/recording.html``).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import tempfile
import warnings
from html import unescape
from pathlib import Path

from auv_drake.compare import resolve_synthesis
from auv_drake.scenario import load_scenario
from auv_drake.simulation import simulate
from auv_drake.viz.browser import screenshot, write_recording_images
from auv_drake.viz.common import controller_color
from auv_drake.viz.figures import make_figures
from auv_drake.viz.recording import record_runs
from auv_drake.viz.recording_page import LEGEND_ID, legend_box

SNAPSHOT_S = 50.0
PAIR_PLAYBACK_S = 5.0


def recorded_controllers(html: Path) -> list[str]:
    """The controllers of a recording in drawing order (their colour order), from its legend."""
    text = Path(html).read_text()
    match = re.search(rf'id="{LEGEND_ID}" data-controllers="([^"]*)"', text)
    if match is None:
        raise ValueError(f"{html}: no legend panel listing the controllers")
    return list(json.loads(unescape(match.group(1))))


def recording_pair(html: Path, docs: Path) -> dict[str, dict[str, float]]:
    """Write ``recording-load.png`` and ``recording-5s.png`` of ``html``; print and return coverage."""
    names = recorded_controllers(html)
    colours = {name: controller_color(name, index) for index, name in enumerate(names)}
    coverage = write_recording_images(html, docs, colours, playback_s=PAIR_PLAYBACK_S,
                                      exclude=[legend_box(len(names))])
    for image, shares in coverage.items():
        print(f"{docs / image}: " + ", ".join(f"{n} {100 * f:.2f} %" for n, f in shares.items()))
    return coverage


def main(docs: Path | None = None) -> None:
    docs = docs or Path(__file__).resolve().parent
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenario, synthesis = resolve_synthesis(load_scenario("paper"))
    logs = [simulate(scenario, name, 100.0, synthesis=synthesis) for name in ("mpc", "rtmpc", "atmpc")]
    with tempfile.TemporaryDirectory() as folder:
        html = record_runs(logs, scenario, Path(folder) / "recording.html", follow_camera=True)
        screenshot(html, docs / "recording.png", playback_s=SNAPSHOT_S)
        recording_pair(html, docs)
        figures = make_figures(logs, scenario, Path(folder), synthesis=synthesis)
        fig4 = next(p for p in figures if p.name.startswith("fig4"))
        shutil.copyfile(fig4, docs / "fig4.png")
    print(f"wrote {docs / 'recording.png'} and {docs / 'fig4.png'}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recording", type=Path, help="only the load / 5-s pair, from this recording.html")
    parser.add_argument("--docs", type=Path, default=Path(__file__).resolve().parent)
    args = parser.parse_args()
    if args.recording:
        recording_pair(args.recording, args.docs)
    else:
        main(args.docs)
