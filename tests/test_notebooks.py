"""The notebooks run top to bottom (nbclient) with short durations, and are committed clean.

Durations and the output folder are passed through the environment variables the notebooks' first
code cell reads (``AUV_DRAKE_NB_DURATION``, ``AUV_DRAKE_NB_OUT``). Every notebook must run: a failing
synthesis or controller is a test failure, not a skip. The only optional piece is the Graphviz
``dot`` binary (``01`` prints a message instead of the diagram without it), so the diagram's SVG is
checked only where ``dot`` is installed.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import nbclient
import nbformat
import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
DURATIONS = {"01_quickstart": 5.0, "02_tube_synthesis": 2.0, "03_compare": 3.0}


@pytest.mark.parametrize("name", sorted(DURATIONS))
def test_notebook_is_committed_without_outputs(name: str) -> None:
    book = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    nbformat.validate(book)
    for cell in book.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name}: outputs committed"


@pytest.mark.parametrize("name", sorted(DURATIONS))
@pytest.mark.slow
def test_notebook_executes(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AUV_DRAKE_NB_DURATION", str(DURATIONS[name]))
    monkeypatch.setenv("AUV_DRAKE_NB_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    book = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(book, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError on any exception in a cell
    out = tmp_path / "out"
    if name == "01_quickstart":
        assert (out / "recording.html").stat().st_size > 1e6
        assert (out / "fig4_deviation.png").exists()
        if shutil.which("dot") is not None:
            assert (out / "open-loop.svg").stat().st_size > 0
    if name == "02_tube_synthesis":
        assert (out / "tube_sets.png").exists()
    if name == "03_compare":
        assert (out / "recording.html").exists() and (out / "fig7_inputs.png").exists()
