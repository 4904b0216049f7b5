"""Render a Drake system diagram to SVG through Graphviz ``dot``.

Used by ``auv-drake diagram --controller C --out FILE`` and to produce the committed
``diagrams/<controller>.svg`` files.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from pydrake.systems.framework import Diagram

__all__ = ["GraphvizNotFoundError", "find_dot", "render_diagram_svg"]


class GraphvizNotFoundError(RuntimeError):
    """The Graphviz ``dot`` executable is not installed (or not on ``PATH``)."""


def find_dot(executable: str = "dot") -> str:
    """The path of the Graphviz ``dot`` executable.

    Raises
    ------
    GraphvizNotFoundError
        With installation advice when ``dot`` is not found.
    """
    found = shutil.which(executable)
    if found is None:
        raise GraphvizNotFoundError(
            f"Graphviz '{executable}' not found on PATH: install Graphviz "
            "(Debian/Ubuntu: apt-get install graphviz; macOS: brew install graphviz) to render diagrams"
        )
    return found


def render_diagram_svg(
    diagram: Diagram, path: Path, max_depth: int = 1, dot: str = "dot", timeout_s: float = 60.0
) -> Path:
    """Write ``diagram`` as an SVG graph (``Diagram.GetGraphvizString`` → ``dot -Tsvg``).

    Parameters
    ----------
    diagram
        A built Drake diagram (e.g. ``build_diagram(scenario, controller).diagram``).
    path
        The ``.svg`` file to write (folders are created).
    max_depth
        How many levels of nested diagrams to expand.
    dot
        Name or path of the Graphviz executable.
    timeout_s
        Upper bound on the ``dot`` run time.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    GraphvizNotFoundError
        When ``dot`` is missing.
    RuntimeError
        When ``dot`` fails (its error message is included).
    """
    executable = find_dot(dot)
    source = diagram.GetGraphvizString(max_depth=max_depth)
    result = subprocess.run(
        [executable, "-Tsvg"], input=source.encode(), capture_output=True, timeout=timeout_s, check=False
    )
    if result.returncode != 0 or not result.stdout:
        raise RuntimeError(f"dot failed (exit {result.returncode}): {result.stderr.decode(errors='replace').strip()}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(result.stdout)
    return path
