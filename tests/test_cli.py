"""Tests of ``auv_drake.cli`` and scenario validation: bad input exits 2 naming the field."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv_drake.cli import main
from auv_drake.config import ConfigError
from auv_drake.scenario import load_scenario

BAD_SCENARIOS = {
    "unknown key": ("disturbance:\n  amplitud: [1, 1, 1, 1, 1]\n", "disturbance.amplitud"),
    "unknown section": ("controler: {}\n", "controler"),
    "wrong type": ("simulation:\n  duration_s: long\n", "simulation.duration_s"),
    "wrong type in list": ("disturbance:\n  amplitude: [1, 2, x, 4, 5]\n", "disturbance.amplitude[2]"),
    "wrong length": ("disturbance:\n  bias: [0, 0]\n", "disturbance.bias"),
    "nan": ("vehicle:\n  delta_cd: .nan\n", "vehicle.delta_cd"),
    "infinity in list": ("disturbance:\n  amplitude: [1, 2, 3, .inf, 5]\n", "disturbance.amplitude[3]"),
    "min above max": ("guidance:\n  speed_min: [1.5, -0.06, -0.01, -0.03, -0.08]\n", "guidance.speed_min[0]"),
    "speed range inverted": ("synthesis:\n  speed_min: 1.2\n  speed_max: 1.0\n", "synthesis.speed_min"),
    "zero period": ("simulation:\n  control_period_s: 0\n", "simulation.control_period_s"),
    "negative period": ("simulation:\n  control_period_s: -0.05\n", "simulation.control_period_s"),
    "zero horizon": ("guidance:\n  horizon: 0\n", "guidance.horizon"),
    "negative channel horizon": (
        "controllers:\n  heading:\n    horizon: -3\n",
        "controllers.heading.horizon",
    ),
    "fractional horizon": ("guidance:\n  horizon: 2.5\n", "guidance.horizon"),
    "bad choice": ("reference:\n  shape: spiral\n", "reference.shape"),
    "bad shape parameter": (
        "reference:\n  parameters: {amplitude_m: yes}\n",
        "reference.parameters.amplitude_m",
    ),
    "section not a mapping": ("simulation: 5\n", "simulation"),
    "unknown vehicle": ("vehicle:\n  data: remus600\n", "vehicle.data"),
    "not yaml": ("simulation: {duration_s: [1, 2\n", "not valid YAML"),
}


@pytest.mark.parametrize("case", list(BAD_SCENARIOS), ids=list(BAD_SCENARIOS))
def test_bad_scenario_exits_2_naming_the_field(case: str, tmp_path: Path, capsys) -> None:
    text, field = BAD_SCENARIOS[case]
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    code = main(["simulate", "--scenario", str(path), "--duration", "0.1", "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert code == 2
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, captured.err
    assert field in lines[0]
    assert "Traceback" not in captured.err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--scenario", "/nonexistent/dir/s.yaml"], "/nonexistent/dir/s.yaml"),
        (["simulate", "--scenario", "no-such-scenario"], "no-such-scenario"),
        (["simulate", "--duration", "0"], "--duration"),
        (["simulate", "--duration", "nan"], "--duration"),
        (["simulate", "--controller", "pid"], "--controller"),
        (["frobnicate"], "frobnicate"),
    ],
)
def test_bad_arguments_exit_2(argv: list[str], needle: str, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_unreadable_scenario_file_exits_2(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "a_folder.yaml"
    folder.mkdir()
    assert main(["simulate", "--scenario", str(folder)]) == 2
    assert "a_folder.yaml" in capsys.readouterr().err


def test_scenario_overrides_merge_and_are_checked() -> None:
    scenario = load_scenario("paper", {"disturbance": {"scale": 0.5}})
    assert scenario.disturbance.scale == 0.5
    assert scenario.disturbance.amplitude[0] == 1.25  # the rest of the section is kept
    with pytest.raises(ConfigError, match=r"disturbance\.scale"):
        load_scenario("paper", {"disturbance": {"scale": -1.0}})


def test_open_loop_simulate_writes_logs_and_metrics(tmp_path: Path) -> None:
    """The console script end to end: constant thrust, neutral fins; the log's last state is the
    state the metrics report, and the surge speed rose from 0.1 m/s under 10 N."""
    out = tmp_path / "run"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "auv_drake.cli",
            "simulate",
            "--controller",
            "open-loop",
            "--duration",
            "5",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    log = np.load(out / "log.npz")
    assert metrics["controller"] == "open-loop" and metrics["scenario"] == "paper"
    assert metrics["duration_s"] == pytest.approx(5.0)
    assert len(log["time"]) == 101
    np.testing.assert_allclose(metrics["final_state"], log["state"][-1])
    assert log["state"][-1, 5] > 0.5
    np.testing.assert_allclose(log["actuation"], np.tile([10.0, 0.0, 0.0], (101, 1)))
    csv = (out / "log.csv").read_text().splitlines()
    assert csv[0].startswith("t,x,y,z") and len(csv) == 102
