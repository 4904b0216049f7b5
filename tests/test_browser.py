"""A real browser plays ``recording.html``: no JavaScript errors, and the canvas is not blank.

Headless Chromium (Debian package ``chromium``) loads a copy of the recording whose ``<head>``
gets a small probe script: it records uncaught errors, unhandled rejections and
``console.error`` calls into a ``<pre id="js-errors">`` element, which ``--dump-dom`` prints after
a few seconds of (virtual) playback; the same run takes a screenshot then, and the test checks
that the WebGL canvas drew a scene (many colours, the controllers' colours present).
Skipped when no Chromium is installed.
"""

from __future__ import annotations

import html
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from auv_drake.scenario import Scenario
from auv_drake.simulation import simulate
from auv_drake.viz.browser import find_browser, run_headless, screenshot
from auv_drake.viz.common import controller_color
from auv_drake.viz.recording import record_runs
from auv_drake.viz.samples import fake_closed_loop

BROWSER = find_browser()
pytestmark = pytest.mark.skipif(BROWSER is None, reason="no Chromium browser installed")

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
    logs = [log, fake_closed_loop(log, "rtmpc", 0.5), fake_closed_loop(log, "atmpc", 1.0)]
    # camera close to the start, so that the vehicles (not only 1-px trails) fill part of the view
    camera = (np.array([0.4, 3.5, 2.0]), np.array([2.4, -1.0, 0.0]))  # the first ~3 m, from the side
    return record_runs(logs, paper_scenario, tmp_path_factory.mktemp("browser") / "recording.html",
                       camera=camera)


@pytest.fixture(scope="module")
def browser_run(recording: Path) -> tuple[subprocess.CompletedProcess[str], Path]:
    """One Chromium run on the probed recording: its DOM dump, console log and screenshot."""
    probed = recording.with_name("probed.html")
    text = recording.read_text()
    head = text.index("<head>") + len("<head>")
    probed.write_text(text[:head] + _PROBE + text[head:])
    shot = recording.with_name("shot.png")
    result = run_headless(probed.as_uri(), "--dump-dom", f"--screenshot={shot}", window=(1024, 640),
                          playback_s=4.0, browser=BROWSER)
    return result, shot


def test_recording_loads_without_javascript_errors(browser_run: tuple[subprocess.CompletedProcess[str], Path]) -> None:
    result, _ = browser_run
    assert "JS-ERRORS-BEGIN" in result.stdout, f"page did not finish loading:\n{result.stderr[-2000:]}"
    payload = html.unescape(result.stdout.rsplit("JS-ERRORS-BEGIN", 1)[1].split("JS-ERRORS-END", 1)[0])
    errors = [e for e in json.loads(payload) if not any(k in e for k in _IGNORED)]
    assert errors == [], errors
    uncaught = [line for line in result.stderr.splitlines() if "CONSOLE" in line and "Uncaught" in line]
    assert uncaught == []


def test_screenshot_after_playback_is_not_blank(browser_run: tuple[subprocess.CompletedProcess[str], Path]) -> None:
    result, shot = browser_run
    assert shot.exists(), result.stderr[-2000:]
    image = imread(shot)[..., :3]
    colours = np.unique((image.reshape(-1, 3) * 255).round().astype(np.uint8), axis=0)
    assert len(colours) > 50, f"only {len(colours)} colours: blank canvas?"
    # the vehicles are drawn in the controllers' colours: count saturated pixels of the same hue
    # (shading changes the brightness, not the hue)
    chroma = image.max(axis=-1) - image.min(axis=-1)
    centred = image - image.mean(axis=-1, keepdims=True)
    for name in ("open-loop", "rtmpc", "atmpc"):
        target = np.array(controller_color(name))
        direction = (target - target.mean()) / np.linalg.norm(target - target.mean())
        cosine = (centred @ direction) / np.maximum(np.linalg.norm(centred, axis=-1), 1e-9)
        matching = (chroma > 0.25) & (cosine > 0.97)
        assert matching.sum() > 200, f"no {name} vehicle in the screenshot ({matching.sum()} pixels)"


def test_screenshot_helper(recording: Path, tmp_path: Path) -> None:
    png = screenshot(recording, tmp_path / "docs" / "recording.png", playback_s=1.0, window=(640, 400),
                     browser=BROWSER)
    assert imread(png).shape[:2] == (400, 640)
