"""Headless Chromium helpers: screenshots of recordings (for ``docs/``) and browser checks.

A recording is a static HTML page that animates with ``requestAnimationFrame``; Chromium's
``--virtual-time-budget`` advances the page clock by that many milliseconds before the
screenshot, so ``screenshot(html, png, playback_s=50)`` shows the run 50 s in (give or take the
load time).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

__all__ = ["BrowserNotFoundError", "find_browser", "run_headless", "screenshot", "write_docs_images"]

_CANDIDATES = ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
#: Flags for a quiet, sandbox-free headless run (containers, CI).
HEADLESS_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


class BrowserNotFoundError(RuntimeError):
    """No Chromium-family browser is installed."""


def find_browser() -> str | None:
    """The path of a Chromium browser (``$AUV_DRAKE_CHROMIUM`` first), or ``None``."""
    for candidate in (os.environ.get("AUV_DRAKE_CHROMIUM"), *_CANDIDATES):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


def run_headless(
    url: str,
    *extra: str,
    window: tuple[int, int] = (1280, 720),
    playback_s: float = 4.0,
    browser: str | None = None,
    timeout_s: float = 120.0,
) -> subprocess.CompletedProcess[str]:
    """Load ``url`` in headless Chromium for ``playback_s`` of virtual time, with ``extra`` flags.

    Console messages are on the returned ``stderr`` (``--enable-logging=stderr``); use
    ``--dump-dom`` (stdout) or ``--screenshot=FILE`` in ``extra`` to read the page.

    Raises
    ------
    BrowserNotFoundError
        When no browser is installed.
    """
    executable = browser or find_browser()
    if executable is None:
        raise BrowserNotFoundError("no Chromium browser found (Debian: apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="auv-drake-chromium-") as profile:
        command = [
            executable,
            *HEADLESS_FLAGS,
            f"--user-data-dir={profile}",
            "--enable-logging=stderr",
            "--v=0",
            f"--window-size={window[0]},{window[1]}",
            f"--virtual-time-budget={int(round(1000 * playback_s))}",
            *extra,
            url,
        ]
        return subprocess.run(command, capture_output=True, text=True, timeout=timeout_s, check=False)


def screenshot(
    html: Path, png: Path, playback_s: float = 4.0, window: tuple[int, int] = (1280, 720),
    browser: str | None = None,
) -> Path:
    """Save a PNG of ``html`` after ``playback_s`` seconds of playback.

    Raises
    ------
    BrowserNotFoundError
        When no browser is installed.
    RuntimeError
        When the browser wrote no screenshot.
    """
    png = Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    result = run_headless(Path(html).resolve().as_uri(), f"--screenshot={png}", window=window,
                          playback_s=playback_s, browser=browser)
    if not png.exists():
        raise RuntimeError(f"the browser wrote no screenshot (exit {result.returncode}): {result.stderr[-500:]}")
    return png


def write_docs_images(results_dir: Path, docs_dir: Path, playback_s: float = 50.0) -> list[Path]:
    """Refresh ``docs/recording.png`` (mid-run screenshot) and ``docs/fig4.png`` from a compare run.

    Parameters
    ----------
    results_dir
        The output folder of ``auv-drake compare`` (``recording.html``, ``fig4_deviation.png``).
    docs_dir
        Where the two images go.
    playback_s
        Playback time of the screenshot.
    """
    results_dir, docs_dir = Path(results_dir), Path(docs_dir)
    docs_dir.mkdir(parents=True, exist_ok=True)
    shot = screenshot(results_dir / "recording.html", docs_dir / "recording.png", playback_s=playback_s)
    fig4 = docs_dir / "fig4.png"
    shutil.copyfile(results_dir / "fig4_deviation.png", fig4)
    return [shot, fig4]
