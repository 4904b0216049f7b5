"""Tests of the Monte Carlo campaign (docs/campaign.md): complete unique rows, seeded sampling, resumption,
worker death, failing runs as rows, divergence, and bad CLI input (exit 2 naming the flag/file).

Open-loop runs of 2–5 s keep these fast; closed-loop campaigns run the same code.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import distributed
import numpy as np
import pandas as pd
import pytest

from auv_drake.campaign import CampaignConfig, SamplingBounds, add_campaign_parser, run_campaign
from auv_drake.campaign.config import SanityBounds
from auv_drake.campaign.sampling import COMPONENT_CHANNELS, disturbance_budget, sample_run
from auv_drake.campaign.tasks import flatten_metrics, make_tasks, run_task
from auv_drake.config import ConfigError
from auv_drake.scenario import load_scenario

KEY = ["run_id", "controller", "scale"]


def _config(out: Path, **changes) -> CampaignConfig:
    values = dict(
        runs=6, controllers=("open-loop",), out=str(out), duration_s=2.0, workers=2, progress=False, bound="scenario"
    )
    values.update(changes)
    return CampaignConfig(**values)


def _assert_complete(table: pd.DataFrame, runs: int, controllers: tuple[str, ...]) -> None:
    assert not table.duplicated(KEY).any(), table[table.duplicated(KEY, keep=False)][KEY]
    expected = {(r, c) for r in range(runs) for c in controllers}
    assert set(zip(table["run_id"], table["controller"])) == expected
    assert len(table) == len(expected)


@pytest.fixture(scope="module")
def client():
    """One 2-process LocalCluster shared by the tests that do not kill workers."""
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40
        ) as cluster,
        distributed.Client(cluster) as shared,
    ):
        yield shared


# --- sampling --------------------------------------------------------------------------------------


def test_sampling_is_deterministic_and_inside_the_bounds(paper_scenario) -> None:
    bounds = SamplingBounds(current_m_s=0.05)
    base = disturbance_budget(paper_scenario, 1.0)
    for scale in (1.0, 2.5):
        budget = disturbance_budget(paper_scenario, scale)
        np.testing.assert_allclose(budget, scale * np.array(paper_scenario.disturbance.amplitude))
        draws = [sample_run(7, i, budget, bounds, scale) for i in range(200)]
        assert draws[3] == sample_run(7, 3, budget, bounds, scale)  # same seed, same run: same draw
        assert draws[3] != sample_run(8, 3, budget, bounds, scale)
        assert len({d.delta_cd for d in draws}) == len(draws)
        amplitude = np.array([d.amplitude for d in draws])
        bias = np.array([d.bias for d in draws])
        assert np.all(amplitude >= 0) and np.all(np.abs(bias) <= bounds.bias_fraction * budget + 1e-12)
        assert np.all(amplitude + np.abs(bias) <= budget + 1e-12)  # |τ_d(t)| inside the budget
        assert amplitude.max(axis=0).min() > 0.5 * (1 - bounds.bias_fraction) * budget.min()  # spread out
        frequency = np.array([d.angular_frequency_rad_s for d in draws])
        assert frequency.min() >= 0.5 and frequency.max() <= 1.5
        phase = np.array([d.phase_rad for d in draws])
        assert phase.min() >= 0 and phase.max() < 2 * np.pi
        delta = np.array([d.delta_cd for d in draws])
        assert delta.min() >= -0.3 and delta.max() <= 0.3 and delta.min() < -0.2 and delta.max() > 0.2
        current = np.array([d.current_velocity_m_s for d in draws])
        assert np.all(np.abs(current) <= 0.05 * scale) and np.all(current[:, 2] == 0)
        offsets = np.array([d.position_offset_m for d in draws])
        assert np.all(np.abs(offsets) <= bounds.position_offset_m)
        assert all(abs(d.yaw_offset_deg) <= bounds.yaw_offset_deg for d in draws)
        assert all(abs(d.pitch_offset_deg) <= bounds.pitch_offset_deg for d in draws)
        turns = np.array([d.current_rotation_deg for d in draws])
        assert np.all(np.abs(turns) <= 180.0) and turns.min() < -150.0 and turns.max() > 150.0
        # the same (seed, run) at another scale is the same draw, disturbance magnitudes scaled
        ref = sample_run(7, 3, base, bounds, 1.0)
        np.testing.assert_allclose(draws[3].amplitude, scale * np.array(ref.amplitude))
        assert draws[3].delta_cd == ref.delta_cd and draws[3].phase_rad == ref.phase_rad
    # row content is the run_id-th spawned child of the campaign seed
    child = np.random.SeedSequence(7).spawn(5)[3]
    assert (
        np.random.default_rng(child).random()
        == np.random.default_rng(np.random.SeedSequence(7, spawn_key=(3,))).random()
    )


def test_scenario_current_is_turned_at_its_speed() -> None:
    """The scenario's own current comes from a sampled direction at the speed the design covers;
    the optional offset adds to it."""
    scenario = load_scenario("line-cross-current")  # 0.1 m/s towards +y (east)
    budget = disturbance_budget(scenario, 1.0)
    turned = [load_scenario("line-cross-current", sample_run(3, i, budget, SamplingBounds(), 1.0)
                            .scenario_overrides(scenario)) for i in range(20)]
    currents = np.array([s.disturbance.current_velocity_m_s for s in turned])
    np.testing.assert_allclose(np.linalg.norm(currents, axis=1), 0.1)
    assert np.all(currents[:, 2] == 0.0) and np.ptp(np.arctan2(currents[:, 1], currents[:, 0])) > 3.0
    draw = sample_run(3, 0, budget, SamplingBounds(), 1.0)
    angle = np.deg2rad(draw.current_rotation_deg)
    np.testing.assert_allclose(currents[0], [-0.1 * np.sin(angle), 0.1 * np.cos(angle), 0.0], atol=1e-15)
    fixed = sample_run(3, 0, budget, SamplingBounds(current_rotation_deg=0.0), 1.0)
    assert fixed.current_rotation_deg == 0.0
    assert load_scenario("line-cross-current", fixed.scenario_overrides(scenario)).disturbance.current_velocity_m_s \
        == pytest.approx((0.0, 0.1, 0.0))


def test_sampled_runs_apply_to_the_scenario(paper_scenario) -> None:
    draw = sample_run(1, 0, disturbance_budget(paper_scenario, 1.0), SamplingBounds(), 1.0)
    scenario = load_scenario("paper", draw.scenario_overrides(paper_scenario))
    assert scenario.vehicle.delta_cd == draw.delta_cd
    assert scenario.disturbance.amplitude == draw.amplitude and scenario.disturbance.scale == 1.0
    assert scenario.initial.yaw_deg == pytest.approx(27.0 + draw.yaw_offset_deg)


def test_budget_uses_the_certified_fraction_when_synthesis_exists(tmp_path: Path, paper_scenario) -> None:
    tasks, manifest, tubes = make_tasks(_config(tmp_path, runs=30, scale=2.0, bound="auto"))
    amplitude = np.array([[t.parameters[f"disturbance_amplitude_{i}"] for i in range(5)] for t in tasks])
    fraction = np.array([tasks[0].parameters[f"bound_fraction_{c}"] for c in COMPONENT_CHANNELS])
    nominal = 2.0 * np.array(paper_scenario.disturbance.amplitude)
    try:
        import auv_drake.synthesis.synthesize  # noqa: F401
    except ImportError:
        assert tubes is None and manifest["bound"] == "scenario" and np.all(np.isnan(fraction))
        fraction = np.ones(5)
    else:
        assert manifest["bound"] == "certified" and np.all((fraction > 0) & (fraction <= 1))
        assert tubes.certified_fractions()["heading"] == tasks[0].parameters["bound_fraction_heading"]
    assert np.all(amplitude <= fraction * nominal + 1e-12)
    assert np.all(amplitude.max(axis=0) > 0.5 * (1 - SamplingBounds().bias_fraction) * fraction * nominal)


def test_flatten_metrics_names_and_skips_lists() -> None:
    flat = flatten_metrics(
        {
            "controller": "x",
            "max_axis_deviation_m": {"x": 1.0},
            "final_state": [1, 2],
            "constraint_violations": {"state": 0, "input": 2},
            "tracking_phase": {"max_position_deviation_m": 3.0},
            "realtime_factor": None,
            "diverged": False,
        }
    )
    assert flat["max_axis_deviation_m_x"] == 1.0 and flat["constraint_violations_input"] == 2
    assert flat["tracking_phase_max_position_deviation_m"] == 3.0 and np.isnan(flat["realtime_factor"])
    assert "final_state" not in flat and "controller" not in flat and flat["diverged"] is False


def test_summary_reports_containment_and_violations_per_controller_and_scale(tmp_path: Path) -> None:
    from auv_drake.campaign.report import summarise, write_summary

    rows = []
    for scale in (1.0, 2.0):
        for run_id in range(10):
            for controller in ("rtmpc", "atmpc"):
                bad = scale == 2.0 and controller == "atmpc" and run_id < 3
                rows.append(
                    {
                        "run_id": run_id,
                        "controller": controller,
                        "scale": scale,
                        "status": "ok",
                        "error": "",
                        "max_position_deviation_m": 0.1 * (run_id + 1) * scale,
                        "tube_containment_surge": 1.0,
                        "tube_containment_heading": 0.9 if bad else 1.0,
                        "tube_containment_depth": 1.0,
                        "constraint_violations_state": 2 if bad else 0,
                        "constraint_violations_input": 0,
                        "constraint_violations_rate": 0,
                        "fallbacks": 1 if bad else 0,
                        "tube_hand_back": float("nan"),  # flattened null: not handed back
                        "tube_hand_back_time_s": 12.5 if bad and run_id < 2 else float("nan"),
                    }
                )
    rows.append({"run_id": 10, "controller": "atmpc", "scale": 2.0, "status": "failed", "error": "boom | x"})
    table = pd.DataFrame(rows)
    summary = summarise(table)
    entry = summary[("atmpc", 2.0)]
    assert entry["failed"] == 1 and entry["ok"] == 10
    assert entry["violations"]["constraint_violations_state"] == {"total": 6.0, "runs_with_any": 3}
    assert entry["containment"]["heading"] == pytest.approx(0.97)
    assert entry["containment"]["runs_fully_contained"] == pytest.approx(0.7)
    assert entry["percentiles"]["max_position_deviation_m"]["max"] == pytest.approx(2.0)
    assert entry["percentiles"]["max_position_deviation_m"]["p50"] == pytest.approx(1.1)
    assert summary[("rtmpc", 1.0)]["violations"]["constraint_violations_state"]["runs_with_any"] == 0
    assert entry["violations"]["tube_hand_backs"] == {"total": 2.0, "runs_with_any": 2}
    assert summary[("rtmpc", 2.0)]["violations"]["tube_hand_backs"] == {"total": 0.0, "runs_with_any": 0}
    text = write_summary(table, tmp_path).read_text()
    assert "| atmpc | 2 | 1 | 0.97 | 1 | 0.7 | 0.9 |" in text and "| atmpc | 2 | 6 / 3 |" in text
    assert "tube_hand_backs |" in text and "| 2 / 2 |" in text
    assert "boom \\| x" in text and (tmp_path / "summary.png").stat().st_size > 1000


def test_config_rejects_bad_values(tmp_path: Path) -> None:
    for changes, flag in (
        ({"runs": 0}, "--runs"),
        ({"scale": -1.0}, "--scale"),
        ({"workers": 0}, "--workers"),
        ({"duration_s": float("nan")}, "--duration"),
        ({"retry": "x"}, "--retry"),
    ):
        with pytest.raises(ConfigError, match=flag):
            _config(tmp_path, **changes)
    with pytest.raises(ConfigError, match="delta_cd"):
        SamplingBounds(delta_cd=(0.3, -0.3))


# --- runs in-process: failure and divergence are rows ------------------------------------------------


def test_divergence_and_sanity_bound_give_status_diverged(tmp_path: Path) -> None:
    tasks, _, _ = make_tasks(_config(tmp_path, runs=1, scale=1e4, duration_s=3.0))
    row = run_task(tasks[0])  # integrator blow-up under a huge disturbance
    assert row["status"] == "diverged" and "minimum allowed" in row["error"]
    tasks, _, _ = make_tasks(_config(tmp_path, runs=1, sanity=SanityBounds(position_error_m=0.01)))
    row = run_task(tasks[0])
    assert row["status"] == "diverged" and "sanity bound" in row["error"]
    assert np.isfinite(row["max_position_deviation_m"])


def test_design_synthesis_is_passed_to_model_based_controllers(tmp_path: Path, monkeypatch) -> None:
    import auv_drake.simulation

    seen: dict[str, dict] = {}

    def fake_simulate(scenario, controller, duration_s=None, **options):
        seen[controller] = options
        raise RuntimeError("stop here")

    monkeypatch.setattr(auv_drake.simulation, "simulate", fake_simulate)
    design = object()
    for controller in ("open-loop", "mpc", "atmpc"):
        (task,), _, _ = make_tasks(_config(tmp_path, runs=1, controllers=(controller,)))
        row = run_task(task, design)
        assert row["status"] == "failed" and row["error"] == "RuntimeError: stop here"
    assert seen["open-loop"] == {} and seen["mpc"]["synthesis"] is design and seen["atmpc"]["synthesis"] is design


# --- campaigns on Dask -------------------------------------------------------------------------------


def test_campaign_rows_complete_unique_and_failures_recorded(tmp_path: Path, client) -> None:
    controllers = ("open-loop", "no-such-controller")  # the second fails inside the worker
    result = run_campaign(_config(tmp_path, controllers=controllers), client=client)
    table = result.table
    _assert_complete(table, 6, controllers)
    assert result.complete and result.ran == 12 and result.skipped == 0
    on_disk = pd.read_parquet(tmp_path / "runs.parquet")
    pd.testing.assert_frame_equal(on_disk, table)
    assert len(list((tmp_path / "parts").glob("*.parquet"))) == 12
    ok = table[table["controller"] == "open-loop"]
    bad = table[table["controller"] == "no-such-controller"]
    assert (ok["status"] == "ok").all() and (bad["status"] == "failed").all()
    assert bad["error"].str.contains("unknown 'no-such-controller'").all()
    assert (bad["failure_kind"] == "exception").all() and bad["traceback"].str.contains("Traceback").all()
    for column in (
        "seed",
        "scale",
        "delta_cd",
        "disturbance_amplitude_4",
        "initial_offset_yaw_deg",
        "max_position_deviation_m",
        "max_axis_deviation_m_x",
        "integral_deviation_psi",
        "diverged",
    ):
        assert column in table, column
    assert np.all(np.isfinite(ok["max_position_deviation_m"]))
    # both controllers of a run see the same sampled parameters
    merged = ok.merge(bad, on="run_id", suffixes=("", "_b"))
    np.testing.assert_array_equal(merged["delta_cd"], merged["delta_cd_b"])
    summary = (tmp_path / "summary.md").read_text()
    assert "| open-loop | 1 | 6 | 6 | 0 | 0 |" in summary and "| no-such-controller | 1 | 6 | 0 | 0 | 6 |" in summary
    assert "max_position_deviation_m" in summary and (tmp_path / "summary.png").stat().st_size > 1000
    # rerunning resumes: nothing to do (exception failures are not retried by default)
    again = run_campaign(_config(tmp_path, controllers=controllers), client=client)
    assert again.ran == 0 and again.skipped == 12
    pd.testing.assert_frame_equal(again.table, table)
    # another seed in the same folder is refused
    with pytest.raises(ConfigError, match="seed"):
        run_campaign(_config(tmp_path, controllers=controllers, seed=1), client=client)


def test_interrupted_campaign_resumes_without_duplicates_or_gaps(tmp_path: Path, client) -> None:
    first = run_campaign(_config(tmp_path / "a", runs=8), client=client, stop_after=3)
    assert not first.complete and 3 <= len(first.table) < 8
    second = run_campaign(_config(tmp_path / "a", runs=8), client=client)
    assert second.complete and second.ran == 8 - len(first.table)
    _assert_complete(second.table, 8, ("open-loop",))
    # content does not depend on the interruption: compare with an uninterrupted campaign
    whole = run_campaign(_config(tmp_path / "b", runs=8), client=client).table
    for column in ("delta_cd", "disturbance_phase_rad_2", "max_position_deviation_m"):
        np.testing.assert_array_equal(second.table[column].to_numpy(), whole[column].to_numpy())
    # growing the campaign runs only the new runs
    third = run_campaign(_config(tmp_path / "a", runs=10), client=client)
    assert third.ran == 2
    _assert_complete(third.table, 10, ("open-loop",))


_CHILD = textwrap.dedent(
    """
    import sys
    from auv_drake.campaign import CampaignConfig, run_campaign

    if __name__ == "__main__":
        run_campaign(CampaignConfig(runs=int(sys.argv[2]), controllers=("open-loop",), out=sys.argv[1],
                                    duration_s=2.0, workers=2, progress=False, consolidate_every=1000,
                                    bound="scenario"))
    """
)


@pytest.mark.slow
def test_campaign_killed_with_sigkill_resumes(tmp_path: Path, client) -> None:
    script = tmp_path / "child.py"
    script.write_text(_CHILD)
    out = tmp_path / "camp"
    runs = 40
    child = subprocess.Popen([sys.executable, str(script), str(out), str(runs)], start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and len(list((out / "parts").glob("*.parquet"))) < 3:
            time.sleep(0.02)
    finally:
        os.killpg(child.pid, signal.SIGKILL)  # the client and its worker processes, mid-campaign
        child.wait()
    done = len(list((out / "parts").glob("*.parquet")))
    assert 3 <= done < runs
    result = run_campaign(_config(out, runs=runs), client=client)
    assert result.skipped == done and result.ran == runs - done
    _assert_complete(result.table, runs, ("open-loop",))
    assert (result.table["status"] == "ok").all()


def _worker_pids(client) -> dict[str, int]:
    return client.run(os.getpid)


@pytest.mark.slow
def test_worker_killed_mid_campaign_every_row_once(tmp_path: Path) -> None:
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=50
        ) as cluster,
        distributed.Client(cluster) as own,
    ):
        pids = _worker_pids(own)
        killed: list[int] = []

        def kill_one(count: int, row) -> None:
            if count == 2 and not killed:
                pid = next(iter(pids.values()))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        result = run_campaign(_config(tmp_path, runs=16, duration_s=5.0), client=own, on_row=kill_one)
        assert killed
        _assert_complete(result.table, 16, ("open-loop",))
        # the scheduler rescheduled the dead worker's tasks (a task would only fail after 3 deaths)
        assert (result.table["status"] == "ok").all(), result.table[["run_id", "status", "error"]]


@pytest.mark.slow
def test_killed_worker_error_is_a_failed_row_and_retried_on_resume(tmp_path: Path) -> None:
    import dask

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):  # first death -> KilledWorker
        with (
            distributed.LocalCluster(
                n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=50
            ) as cluster,
            distributed.Client(cluster) as own,
        ):
            pids = _worker_pids(own)
            killed: list[str] = []

            def kill_busy(count: int, row) -> None:
                if killed:
                    return
                for address, keys in own.processing().items():
                    if keys and address in pids:
                        os.kill(pids[address], signal.SIGKILL)
                        killed.append(address)
                        return

            config = _config(tmp_path, runs=6, duration_s=150.0)
            result = run_campaign(config, client=own, on_row=kill_busy)
            assert killed
            table = result.table
            _assert_complete(table, 6, ("open-loop",))
            crashed = table[table["status"] == "failed"]
            assert len(crashed) >= 1 and (crashed["failure_kind"] == "worker").all()
            assert crashed["error"].str.contains("KilledWorker").all()
            # resuming reruns exactly the rows lost to the crash
            resumed = run_campaign(config, client=own)
            assert resumed.ran == len(crashed)
            _assert_complete(resumed.table, 6, ("open-loop",))
            assert (resumed.table["status"] == "ok").all()


# --- CLI ---------------------------------------------------------------------------------------------


def _main(argv: list[str]) -> int:
    """``auv-drake`` with the campaign command: the real CLI once it is wired, else the same mapping."""
    from auv_drake import cli

    try:
        wired = "campaign" in cli.build_parser()._subparsers._group_actions[0].choices
    except (AttributeError, IndexError):
        wired = False
    if wired:
        return cli.main(argv)
    parser = cli._Parser(prog="auv-drake")
    add_campaign_parser(parser.add_subparsers(dest="command", required=True, parser_class=cli._Parser))
    try:
        args = parser.parse_args(argv)
        return int(args.handler(args))
    except (cli.UsageError, ConfigError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


BAD_CLI = {
    "zero runs": (["--runs", "0"], "--runs"),
    "runs not a number": (["--runs", "many"], "--runs"),
    "negative scale": (["--runs", "2", "--scale", "-1"], "--scale"),
    "nan scale": (["--runs", "2", "--scale", "nan"], "--scale"),
    "zero workers": (["--runs", "2", "--workers", "0"], "--workers"),
    "zero duration": (["--runs", "2", "--duration", "0"], "--duration"),
    "negative position offset": (["--runs", "2", "--position-offset", "-1"], "--position-offset"),
    "yaw offset not a number": (["--runs", "2", "--yaw-offset", "wide"], "--yaw-offset"),
    "workers and scheduler": (
        ["--runs", "2", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
        "--workers and --scheduler",
    ),
    "bad scheduler address": (["--runs", "2", "--scheduler", "localhost"], "--scheduler"),
    "unknown controller": (["--runs", "2", "--controllers", "open-loop,pid"], "--controllers"),
    "missing scenario file": (["--runs", "2", "--scenario", "{tmp}/nope.yaml"], "nope.yaml"),
    "unknown scenario name": (["--runs", "2", "--scenario", "nonesuch"], "nonesuch"),
    "unreadable yaml": (["--runs", "2", "--scenario", "{tmp}/broken.yaml"], "broken.yaml"),
    "bad bound": (["--runs", "2", "--bound", "tight"], "--bound"),
    "bad retry": (["--runs", "2", "--retry", "always"], "--retry"),
    "out is a file": (["--runs", "2", "--bound", "scenario", "--out", "{tmp}/broken.yaml/sub"], "--out"),
    "missing --runs": ([], "--runs"),
}


@pytest.mark.parametrize("case", list(BAD_CLI), ids=list(BAD_CLI))
def test_bad_campaign_input_exits_2_naming_the_flag(case: str, tmp_path: Path, capsys) -> None:
    (tmp_path / "broken.yaml").write_text("simulation: {duration_s: [1, 2\n")
    flags, named = BAD_CLI[case]
    flags = [f.replace("{tmp}", str(tmp_path)) for f in flags]
    if "--controllers" not in flags:
        flags += ["--controllers", "open-loop"]
    out = tmp_path / "out"
    if "--out" not in flags:
        flags += ["--out", str(out)]
    code = _main(["campaign", *flags, "--no-progress"])
    captured = capsys.readouterr()
    assert code == 2, captured
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, captured.err
    assert named in lines[0] and "Traceback" not in captured.err
    assert not out.exists()


def test_campaign_command_runs_on_an_existing_scheduler(tmp_path: Path, capsys, client) -> None:
    out = tmp_path / "cli"
    code = _main(
        [
            "campaign",
            "--runs",
            "3",
            "--controllers",
            "open-loop",
            "--scheduler",
            client.scheduler.address,
            "--duration",
            "2",
            "--seed",
            "5",
            "--scale",
            "2",
            "--bound",
            "scenario",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    assert "3 rows run" in capsys.readouterr().out
    table = pd.read_parquet(out / "runs.parquet")
    _assert_complete(table, 3, ("open-loop",))
    assert (table["scale"] == 2.0).all() and (table["seed"] == 5).all()


def test_offset_flags_set_the_sampling_bounds() -> None:
    """``--position-offset`` and ``--yaw-offset`` widen the initial-pose sampling; the other bounds
    keep their defaults."""
    from auv_drake.campaign import config_from_args

    parser = argparse.ArgumentParser()
    add_campaign_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["campaign", "--runs", "4", "--position-offset", "1.0", "--yaw-offset", "20"])
    bounds = config_from_args(args).bounds
    assert bounds.position_offset_m == 1.0 and bounds.yaw_offset_deg == 20.0
    assert bounds.delta_cd == SamplingBounds().delta_cd
    default = config_from_args(parser.parse_args(["campaign", "--runs", "4"])).bounds
    assert default == SamplingBounds()


def test_add_campaign_parser_registers_handler() -> None:
    parser = argparse.ArgumentParser()
    add_campaign_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["campaign", "--runs", "4"])
    assert args.handler.__name__ == "run_campaign_command" and args.runs == "4"


# --- closed loop (runs once the tube controllers are registered) --------------------------------------


@pytest.mark.slow
def test_tube_controllers_campaign_at_scale_1_then_2_and_3(tmp_path: Path, client) -> None:
    """At --scale 1, rtmpc and atmpc over 20 runs: no constraint violation and tube
    containment >= 99.9 % of tube-mode steps; at scales 2 and 3 the campaign completes without a
    crashed run and reports its degradation."""
    controllers = ("rtmpc", "atmpc")
    config = _config(tmp_path, runs=20, controllers=controllers, duration_s=40.0, bound="auto")
    table = run_campaign(config, client=client).table
    _assert_complete(table, 20, controllers)
    assert (table["status"] == "ok").all(), table.loc[table["status"] != "ok", ["run_id", "controller", "error"]]
    violations = [f"constraint_violations_{kind}" for kind in ("state", "input", "rate")]  # tube-mode steps
    assert violations and (table[violations].fillna(0).to_numpy() == 0).all()
    containment = [c for c in table if c.startswith("tube_containment_")]
    assert containment and (table.groupby("controller")[containment].mean() >= 0.999).all().all()
    for scale in (2.0, 3.0):
        rows = run_campaign(
            _config(tmp_path, runs=4, controllers=controllers, duration_s=40.0, bound="auto", scale=scale),
            client=client,
        ).table
        rows = rows[rows["scale"] == scale]
        assert len(rows) == 8 and not (rows["status"] == "failed").any(), rows[["run_id", "controller", "error"]]
    summary = (tmp_path / "summary.md").read_text()
    assert "| rtmpc | 3 |" in summary and "constraint_violations_state" in summary
