"""Headless Chromium helpers: screenshots of recordings (for ``docs/``) and browser checks.

A recording is a static HTML page that animates with ``requestAnimationFrame``; Chromium's
``--virtual-time-budget`` advances the page clock by that many milliseconds before the
screenshot, so ``screenshot(html, png, playback_s=50)`` shows the run 50 s in (give or take the
load time). :func:`colour_coverage` measures how much of a screenshot each controller's colour
covers (the check that the vehicles are visible), and :func:`write_recording_images` writes the
``docs/recording-load.png`` and ``docs/recording-5s.png`` pair with those figures.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "BrowserNotFoundError",
    "LOAD_PLAYBACK_S",
    "colour_coverage",
    "find_browser",
    "hue_deg",
    "run_headless",
    "screenshot",
    "write_docs_images",
    "write_recording_images",
]

#: Playback time of an "at load" screenshot: long enough for the page to load and draw once.
LOAD_PLAYBACK_S = 0.3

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
    timeout_s: float = 600.0,
) -> subprocess.CompletedProcess[str]:
    """Load ``url`` in headless Chromium for ``playback_s`` of virtual time, with ``extra`` flags.

    Console messages are on the returned ``stderr`` (``--enable-logging=stderr``); use
    ``--dump-dom`` (stdout) or ``--screenshot=FILE`` in ``extra`` to read the page. On a loaded
    machine Chromium can take minutes for a recording, hence the generous ``timeout_s``; the
    throw-away profile is removed even when Chromium's helper processes still write into it as the
    run ends (which failed the browser tests on a machine running four jobs on two cores).

    Raises
    ------
    BrowserNotFoundError
        When no browser is installed.
    """
    executable = browser or find_browser()
    if executable is None:
        raise BrowserNotFoundError("no Chromium browser found (Debian: apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="auv-drake-chromium-", ignore_cleanup_errors=True) as profile:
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


def hue_deg(rgb: np.ndarray) -> np.ndarray:
    """Hue angle (degrees in [0, 360)) of RGB values (``…×3``), the HSV hue up to a smooth warp."""
    rgb = np.asarray(rgb, dtype=float)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return np.degrees(np.arctan2(np.sqrt(3.0) * (g - b), 2.0 * r - g - b)) % 360.0


def colour_coverage(
    png: Path | np.ndarray,
    colours: Mapping[str, tuple[float, float, float]],
    exclude: Sequence[tuple[int, int, int, int]] = (),
    hue_tolerance_deg: float = 12.0,
    min_chroma: float = 0.15,
    min_saturation: float = 0.4,
) -> dict[str, float]:
    """The fraction of a screenshot's pixels drawn in each of ``colours``.

    A pixel counts for the colour of nearest hue when it is saturated (chroma ``max − min`` and
    saturation ``chroma / max`` above the minimums) and within ``hue_tolerance_deg`` of that hue:
    shading changes the brightness of a lit surface, not its hue, while the grey background, the
    grid, black lines and white highlights are not saturated and count for nothing.

    Parameters
    ----------
    png
        The screenshot file, or its image as an array (``H×W×3`` or ``H×W×4``, floats in [0, 1]).
    colours
        RGB in [0, 1] per name (e.g. :func:`auv_drake.viz.common.controller_color`).
    exclude
        Boxes ``(x0, y0, x1, y1)`` in pixels left out (e.g. the legend panel, whose swatches are in
        the same colours); the fractions stay fractions of the whole frame.
    hue_tolerance_deg, min_chroma, min_saturation
        The classification thresholds.

    Returns
    -------
    dict[str, float]
        Covered fraction of the frame per name.
    """
    if isinstance(png, np.ndarray):
        image = np.asarray(png, dtype=float)
    else:
        from matplotlib.image import imread

        image = np.asarray(imread(Path(png)), dtype=float)
    if image.max() > 1.0:
        image = image / 255.0
    image = image[..., :3]
    high, low = image.max(axis=-1), image.min(axis=-1)
    chroma = high - low
    keep = (chroma >= min_chroma) & (chroma >= min_saturation * np.maximum(high, 1e-9))
    for x0, y0, x1, y1 in exclude:
        keep[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)] = False
    names = list(colours)
    targets = hue_deg(np.array([colours[n] for n in names], dtype=float))
    distance = np.abs(hue_deg(image)[..., None] - targets)
    distance = np.minimum(distance, 360.0 - distance)
    nearest = np.argmin(distance, axis=-1)
    close = np.take_along_axis(distance, nearest[..., None], axis=-1)[..., 0] <= hue_tolerance_deg
    counted = keep & close
    total = float(image.shape[0] * image.shape[1])
    return {n: float(np.count_nonzero(counted & (nearest == i))) / total for i, n in enumerate(names)}


def write_recording_images(
    html: Path,
    docs_dir: Path,
    colours: Mapping[str, tuple[float, float, float]],
    playback_s: float = 5.0,
    window: tuple[int, int] = (1280, 720),
    exclude: Sequence[tuple[int, int, int, int]] = (),
    browser: str | None = None,
) -> dict[str, dict[str, float]]:
    """Screenshot a recording at load and after ``playback_s``; measure each colour's coverage.

    Parameters
    ----------
    html
        The recording (e.g. ``results/paper/recording.html``).
    docs_dir
        Where ``recording-load.png`` and ``recording-5s.png`` go (the second name gives the
        playback time in whole seconds).
    colours
        The controllers' colours, by name.
    playback_s
        Playback time of the second screenshot.
    window
        Browser window size (pixels).
    exclude
        Boxes left out of the coverage count (the legend panel).
    browser
        The browser executable (default :func:`find_browser`).

    Returns
    -------
    dict[str, dict[str, float]]
        Per image file name, the covered fraction of the frame per controller.
    """
    docs_dir = Path(docs_dir)
    coverage = {}
    for name, seconds in (("recording-load.png", LOAD_PLAYBACK_S), (f"recording-{playback_s:.0f}s.png", playback_s)):
        png = screenshot(Path(html), docs_dir / name, playback_s=seconds, window=window, browser=browser)
        coverage[name] = colour_coverage(png, colours, exclude)
    return coverage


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
