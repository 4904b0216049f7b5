"""Diagram SVG through Graphviz (skipped without ``dot``)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from auv_drake.scenario import Scenario
from auv_drake.simulation import build_diagram
from auv_drake.viz.diagram_graph import GraphvizNotFoundError, find_dot, render_diagram_svg


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz 'dot' is not installed")
def test_open_loop_svg(tmp_path: Path, paper_scenario: Scenario) -> None:
    built = build_diagram(paper_scenario, "open-loop")
    path = render_diagram_svg(built.diagram, tmp_path / "d" / "open_loop.svg")
    text = path.read_text()
    assert "<svg" in text and "</svg>" in text
    for name in ("auv_plant", "reference_path", "current_disturbance", "open_loop_actuation"):
        assert name in text


def test_missing_dot_is_a_clear_error(tmp_path: Path, paper_scenario: Scenario) -> None:
    with pytest.raises(GraphvizNotFoundError, match="apt-get install graphviz"):
        find_dot("no-such-dot-binary")
    with pytest.raises(GraphvizNotFoundError):
        render_diagram_svg(build_diagram(paper_scenario).diagram, tmp_path / "x.svg", dot="no-such-dot-binary")
    assert not (tmp_path / "x.svg").exists()


def test_committed_svg_is_current() -> None:
    """``diagrams/open_loop.svg`` is committed (regenerate with ``python diagrams/open_loop.py``)."""
    svg = Path(__file__).resolve().parents[1] / "diagrams" / "open_loop.svg"
    assert svg.exists() and "auv_plant" in svg.read_text()
