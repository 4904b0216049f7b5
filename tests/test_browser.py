"""A real browser plays ``recording.html``: no JavaScript errors, vehicles visible at load and later.

Headless Chromium (Debian package ``chromium``) loads the recording twice, as ``auv-drake compare``
writes it (follow camera on), with four controllers (``mpc``, ``rtmpc``, ``atmpc`` and a fourth
name without a fixed colour):

- at load (:data:`~auv_drake.viz.browser.LOAD_PLAYBACK_S` of playback), a plain screenshot;
- after 5 s of (virtual) playback, a copy whose ``<head>`` gets a small probe script: it records
  uncaught errors, unhandled rejections and ``console.error`` calls into a ``<pre id="js-errors">``
  element, which ``--dump-dom`` prints; the same run takes the screenshot.

In both screenshots every controller's colour must cover at least :data:`MIN_COVERAGE` of the
frame outside the legend panel (:func:`~auv_drake.viz.browser.colour_coverage`): the vehicles are
on screen, large enough to see, and the follow camera has kept them in frame. The recording
written before this check (an overview camera, true-size vehicles, 1-px lines) scores 0.00 % for
every colour and fails it. Skipped only when no Chromium is installed.
"""

from __future__ import annotations

import html
import json
import subprocess
from pathlib import Path

import pytest
from matplotlib.image import imread

from auv_drake.scenario import Scenario
from auv_drake.simulation import simulate
from auv_drake.viz.browser import LOAD_PLAYBACK_S, colour_coverage, find_browser, run_headless, screenshot
from auv_drake.viz.common import controller_color
from auv_drake.viz.recording import record_runs
from auv_drake.viz.recording_page import LEGEND_ID, legend_box
from auv_drake.viz.samples import fake_closed_loop

BROWSER = find_browser()
# the whole module is the slow tier: each Chromium run takes 30–130 s on a loaded 2-core machine
pytestmark = [pytest.mark.skipif(BROWSER is None, reason="no Chromium browser installed"), pytest.mark.slow]

CONTROLLERS = ("mpc", "rtmpc", "atmpc", "ilos-pid")
#: Smallest share of the frame each controller's colour must cover (0.05 %: ≈ 290 pixels here).
MIN_COVERAGE = 5e-4
WINDOW = (1024, 576)
PLAYBACK_S = 5.0

_PROBE = """<script>
(function () {
  var errors = [];
  function note(text) { errors.push(String(text)); }
  window.addEventListener('error', function (e) { note('error: ' + e.message); });
  window.addEventListener('unhandledrejection', function (e) { note('rejection: ' + e.reason); });
  var original = console.error;
  console.error = function () { note('console.error: ' + Array.from(arguments).join(' '));
                                 original.apply(console, arguments); };
  window.addEventListener('load', function () {
    setTimeout(function () {
      var pre = document.createElement('pre'); pre.id = 'js-errors';
      pre.textContent = 'JS-ERRORS' + '-BEGIN' + JSON.stringify(errors) + 'JS-ERRORS' + '-END';
      document.body.appendChild(pre);
    }, 2500);
  });
})();
</script>"""

_IGNORED = ("GL Driver Message", "software WebGL", "WebGL-")  # swiftshader/performance notices


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory, paper_scenario: Scenario) -> Path:
    log = simulate(paper_scenario, "open-loop", 20.0)
    logs = [fake_closed_loop(log, name, 0.1 * i) for i, name in enumerate(CONTROLLERS)]
    return record_runs(logs, paper_scenario, tmp_path_factory.mktemp("browser") / "recording.html",
                       follow_camera=True)


@pytest.fixture(scope="module")
def load_shot(recording: Path) -> Path:
    """The page at load (this also exercises :func:`screenshot`)."""
    return screenshot(recording, recording.with_name("load.png"), playback_s=LOAD_PLAYBACK_S, window=WINDOW,
                      browser=BROWSER)


@pytest.fixture(scope="module")
def browser_run(recording: Path) -> tuple[subprocess.CompletedProcess[str], Path]:
    """One Chromium run on the probed recording: its DOM dump, console log and 5-s screenshot."""
    probed = recording.with_name("probed.html")
    text = recording.read_text()
    head = text.index("<head>") + len("<head>")
    probed.write_text(text[:head] + _PROBE + text[head:])
    shot = recording.with_name("after-5s.png")
    result = run_headless(probed.as_uri(), "--dump-dom", f"--screenshot={shot}", window=WINDOW,
                          playback_s=PLAYBACK_S, browser=BROWSER)
    return result, shot


def _coverage(png: Path) -> dict[str, float]:
    colours = {name: controller_color(name, i) for i, name in enumerate(CONTROLLERS)}
    return colour_coverage(png, colours, exclude=[legend_box(len(CONTROLLERS))])


def test_recording_loads_without_javascript_errors(browser_run: tuple[subprocess.CompletedProcess[str], Path]) -> None:
    result, _ = browser_run
    assert "JS-ERRORS-BEGIN" in result.stdout, f"page did not finish loading:\n{result.stderr[-2000:]}"
    payload = html.unescape(result.stdout.rsplit("JS-ERRORS-BEGIN", 1)[1].split("JS-ERRORS-END", 1)[0])
    errors = [e for e in json.loads(payload) if not any(k in e for k in _IGNORED)]
    assert errors == [], errors
    uncaught = [line for line in result.stderr.splitlines() if "CONSOLE" in line and "Uncaught" in line]
    assert uncaught == []


def test_every_vehicle_is_visible_at_load(load_shot: Path) -> None:
    assert imread(load_shot).shape[:2] == (WINDOW[1], WINDOW[0])
    coverage = _coverage(load_shot)
    small = {n: f"{100 * f:.3f} %" for n, f in coverage.items() if f < MIN_COVERAGE}
    assert not small, f"vehicles too small or off screen at load: {small}"


def test_every_vehicle_is_visible_after_5s_of_playback(
    browser_run: tuple[subprocess.CompletedProcess[str], Path], load_shot: Path
) -> None:
    result, shot = browser_run
    assert shot.exists(), result.stderr[-2000:]
    coverage = _coverage(shot)
    small = {n: f"{100 * f:.3f} %" for n, f in coverage.items() if f < MIN_COVERAGE}
    assert not small, f"vehicles too small or out of frame after {PLAYBACK_S:g} s: {small}"
    # the page did play: the picture changed (trails grew behind the vehicles)
    assert (imread(shot)[..., :3] != imread(load_shot)[..., :3]).any(axis=-1).mean() > 0.01


def test_legend_names_every_controller_in_its_colour(
    browser_run: tuple[subprocess.CompletedProcess[str], Path], load_shot: Path
) -> None:
    result, _ = browser_run
    assert f'id="{LEGEND_ID}"' in result.stdout
    legend = result.stdout.split(f'id="{LEGEND_ID}"', 1)[1].split("reference path", 1)[0]
    for name in CONTROLLERS:
        assert f">{name}</div>" in legend, name
    # in the screenshot, the panel shows a swatch of every controller's colour
    image = imread(load_shot)[..., :3]
    x0, y0, x1, y1 = legend_box(len(CONTROLLERS))
    colours = {name: controller_color(name, i) for i, name in enumerate(CONTROLLERS)}
    inside = colour_coverage(image[y0:y1, x0:x1], colours)
    assert all(f * (y1 - y0) * (x1 - x0) > 100 for f in inside.values()), inside
