"""The runnable examples in ``diagrams/``: each runs, records, renders, and wires what the library wires.

Every example is run as a user runs it (``python diagrams/NAME.py``) for 2 simulated seconds. Its
logged closed loop must equal :func:`auv_drake.simulation.simulate` for the same scenario and
controller, sample for sample, which shows that the hand-wired diagram is the library's.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from pydrake.systems.framework import Diagram

from auv_drake.scenario import Scenario
from auv_drake.simulation import simulate

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
EXAMPLES = {"open_loop": "open-loop", "mpc": "mpc", "rtmpc": "rtmpc", "atmpc": "atmpc", "ilos_pid": "ilos-pid"}
DURATION_S = 2.0


def _import(name: str) -> ModuleType:
    """Import ``diagrams/NAME.py`` (its folder on ``sys.path``, as when it runs as a script)."""
    if str(DIAGRAMS) not in sys.path:
        sys.path.insert(0, str(DIAGRAMS))
    spec = importlib.util.spec_from_file_location(f"diagrams_example_{name}", DIAGRAMS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_tested() -> None:
    scripts = {p.stem for p in DIAGRAMS.glob("*.py") if not p.stem.startswith("_")}
    assert scripts == set(EXAMPLES)
    for name in EXAMPLES:
        assert (DIAGRAMS / f"{name}.svg").exists(), f"diagrams/{name}.svg is not committed"


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_example_runs_and_matches_the_library(name: str, tmp_path: Path, paper_scenario: Scenario) -> None:
    out, svg = tmp_path / "out", tmp_path / f"{name}.svg"
    command = [sys.executable, str(DIAGRAMS / f"{name}.py"), "--duration", str(DURATION_S), "--out", str(out),
               "--svg", str(svg)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=180, check=False)
    assert result.returncode == 0, result.stderr
    assert "max position deviation" in result.stdout

    html = out / "recording.html"
    assert html.exists() and html.stat().st_size > 100_000
    if shutil.which("dot") is not None:
        assert svg.exists() and "auv_plant" in svg.read_text()
    else:
        assert "skipped the diagram SVG" in result.stdout

    example = np.load(out / "log.npz")
    library = simulate(paper_scenario, EXAMPLES[name], duration_s=DURATION_S)
    np.testing.assert_array_equal(example["time"], library.time)
    np.testing.assert_allclose(example["state"][-1], library.state[-1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(example["state"], library.state, rtol=0, atol=1e-9)
    np.testing.assert_allclose(example["actuation"], library.actuation, rtol=0, atol=1e-9)
    for key, values in library.signals.items():  # the signals both log
        if f"signal_{key}" in example:
            np.testing.assert_allclose(example[f"signal_{key}"], values, rtol=0, atol=1e-9, err_msg=key)


@pytest.mark.parametrize("name", ["open_loop", "ilos_pid", "atmpc"])
def test_example_wires_leaf_systems_by_hand(name: str, paper_scenario: Scenario) -> None:
    """No subdiagram (no ``PathTrackingController``): every part is a leaf of the example's builder."""
    module = _import(name)
    if name == "atmpc":
        from auv_drake.synthesis.synthesize import synthesize

        diagram, loggers = module.build(paper_scenario, synthesize(paper_scenario))
    else:
        diagram, loggers = module.build(paper_scenario)
    names = {system.get_name() for system in diagram.GetSystems()}
    assert not any(isinstance(system, Diagram) for system in diagram.GetSystems())
    assert {"auv_plant", "reference_path", "current_disturbance", "current_estimator"} <= names
    assert {"state", "actuation", "reference_pose"} <= set(loggers)
    if name == "atmpc":
        assert {"lmpc_guidance", "water_relative_velocity", "event_trigger", "tube_mpc"} <= names


@pytest.mark.parametrize("name", [pytest.param("atmpc", marks=pytest.mark.slow), "ilos_pid"])
def test_example_with_the_water_track_matches_the_library(name: str) -> None:
    """On ``helix-current`` (the estimator fuses the DVL water track) the hand-wired example adds the
    sensor as the library does: same state and current estimate."""
    from pydrake.systems.analysis import Simulator

    from auv_drake.scenario import load_scenario
    from auv_drake.synthesis.synthesize import synthesize

    scenario = load_scenario("helix-current")
    module = _import(name)
    simulation_log = sys.modules["_common"].simulation_log
    if name == "atmpc":
        synthesis = synthesize(scenario)
        diagram, loggers = module.build(scenario, synthesis)
        library = simulate(scenario, EXAMPLES[name], duration_s=DURATION_S, synthesis=synthesis)
    else:
        diagram, loggers = module.build(scenario)
        library = simulate(scenario, EXAMPLES[name], duration_s=DURATION_S)
    assert diagram.HasSubsystemNamed("water_track_sensor")
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(scenario.simulation.integrator_accuracy)
    simulator.AdvanceTo(DURATION_S)
    log = simulation_log(EXAMPLES[name], scenario, simulator.get_context(), loggers)
    np.testing.assert_allclose(log.state, library.state, rtol=0, atol=1e-9)
    np.testing.assert_allclose(log.signals["current_estimate"], library.signals["current_estimate"], rtol=0, atol=1e-9)
