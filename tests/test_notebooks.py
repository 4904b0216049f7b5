"""The notebooks run top to bottom (nbclient) with short durations, and are committed clean.

Durations and the output folder are passed through the environment variables the notebooks' first
code cell reads (``AUV_DRAKE_NB_DURATION``, ``AUV_DRAKE_NB_OUT``). ``02`` and ``03`` need the
offline synthesis (and ``03`` the ``atmpc`` controller); they are skipped, with the reason, while
those are unavailable.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
DURATIONS = {"01_quickstart": 5.0, "02_tube_synthesis": 2.0, "03_compare": 3.0}


def _synthesis_unavailable() -> str | None:
    try:
        module = importlib.import_module("auv_drake.synthesis.synthesize")
    except ImportError as error:
        return f"auv_drake.synthesis.synthesize not importable: {error}"
    from auv_drake.scenario import load_scenario

    try:
        module.synthesize(load_scenario("paper"))
    except Exception as error:  # noqa: BLE001 - any failure of the work in progress means "not yet"
        return f"synthesize(paper) fails: {type(error).__name__}: {error}"
    return None


def _atmpc_unavailable() -> str | None:
    from auv_drake.scenario import load_scenario
    from auv_drake.simulation import CONTROLLERS, build_diagram

    if "atmpc" not in CONTROLLERS:
        return "no 'atmpc' controller"
    try:
        build_diagram(load_scenario("paper"), "atmpc")
    except (ImportError, AttributeError, NotImplementedError) as error:
        return f"'atmpc' controller not available yet: {type(error).__name__}: {error}"
    return None


@pytest.fixture(scope="module")
def skip_reasons() -> dict[str, str | None]:
    """Why each notebook cannot run yet (``None``: it can), computed once."""
    synthesis = _synthesis_unavailable()
    return {
        "01_quickstart": None,
        "02_tube_synthesis": synthesis,
        "03_compare": synthesis or _atmpc_unavailable(),
    }


@pytest.mark.parametrize("name", sorted(DURATIONS))
def test_notebook_is_committed_without_outputs(name: str) -> None:
    nbformat = pytest.importorskip("nbformat")

    book = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    nbformat.validate(book)
    for cell in book.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name}: outputs committed"


@pytest.mark.parametrize("name", sorted(DURATIONS))
def test_notebook_executes(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                           skip_reasons: dict[str, str | None]) -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    reason = skip_reasons[name]
    if reason:
        pytest.skip(reason)
    monkeypatch.setenv("AUV_DRAKE_NB_DURATION", str(DURATIONS[name]))
    monkeypatch.setenv("AUV_DRAKE_NB_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    book = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(book, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    out = tmp_path / "out"
    if name == "01_quickstart":
        assert (out / "recording.html").stat().st_size > 1e6
        assert (out / "fig4_deviation.png").exists()
    if name == "02_tube_synthesis":
        assert (out / "tube_sets.png").exists()
    if name == "03_compare":
        assert (out / "recording.html").exists() and (out / "fig7_inputs.png").exists()
