"""Missions drawn at random (``auv-drake campaign --missions``, docs/campaign.md *Missions*): reproducible
draws inside the stated ranges, every family, missions that load, the mission table, refusals as rows, bad
flags (exit 2), and real campaigns that write the table and resume without rerunning.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import distributed
import numpy as np
import pandas as pd
import pytest
import yaml

from auv_drake.campaign import CampaignConfig, run_campaign
from auv_drake.campaign.config import SanityBounds
from auv_drake.campaign.designs import MissionDesign, synthesize_mission
from auv_drake.campaign.mission_report import CROSS_TRACK_GOAL_M, PATH_FIGURES, write_mission_table
from auv_drake.campaign.missions import FAMILIES, draw_mission, mission_summary
from auv_drake.campaign.tasks import RunTask, make_tasks, run_task
from auv_drake.config import load_dataclass
from auv_drake.scenario import Scenario, load_scenario, make_path_shape
from auv_drake.scenario_sections import DisturbanceConfig
from auv_drake.synthesis.mission import resolve_design

PAPER_AMPLITUDE = np.abs(np.array(DisturbanceConfig().amplitude))
N_DRAWN = 200


def _violations(mission: dict) -> list[str]:
    """The stated ranges a mission breaks, measured on the loaded scenario and its reference path."""
    scenario = load_dataclass(Scenario, mission)
    shape = make_path_shape(scenario.reference)
    start = shape.evaluate(0.0)
    times = np.linspace(0.0, 300.0, 3001)
    pose, velocity = shape.evaluate_many(times)
    bad = []
    current = np.asarray(scenario.disturbance.current_velocity_m_s)
    if np.linalg.norm(current) > 0.3 or current[2] != 0.0:
        bad.append("current")
    if abs(scenario.vehicle.delta_cd) > 0.3:
        bad.append("delta_cd")
    offset = np.asarray(scenario.initial.position_m) - start.pose[:3]
    if np.linalg.norm(offset) > 5.0 or abs(offset[2]) > 1.0:
        bad.append("release distance")
    yaw = (scenario.initial.yaw_deg - math.degrees(start.pose[4]) + 180.0) % 360.0 - 180.0
    if abs(yaw) > 90.0:
        bad.append("release yaw")
    if scenario.initial.velocity != (0.1, 0.0, 0.0, 0.0, 0.0) or scenario.initial.pitch_deg != 0.0:
        bad.append("release velocity")
    d = scenario.disturbance
    if not all(0.3 <= w <= 1.5 for w in d.angular_frequency_rad_s):
        bad.append("frequency")
    if not (np.all(np.asarray(d.amplitude) >= 0) and np.all(np.asarray(d.amplitude) <= PAPER_AMPLITUDE)):
        bad.append("amplitude")
    if not all(0.0 <= p < 2 * math.pi for p in d.phase_rad) or any(d.bias) or d.scale != 1.0:
        bad.append("phase/bias/scale")
    if set(mission) - {"name", "description", "vehicle", "initial", "reference", "disturbance", "simulation"}:
        bad.append("sections")
    shape_name, p = scenario.reference.shape, scenario.reference.parameters
    speed = velocity[:, 0]
    if shape_name != "paper_sine" and not (0.8 - 1e-3 <= speed.min() and speed.max() <= 1.2 + 1e-3):
        bad.append("path speed")
    if shape_name == "straight_line" and np.abs(np.degrees(pose[:, 3])).max() > 3.0 + 1e-3:
        bad.append("flight-path angle")
    if shape_name == "helix" and not (15.0 <= p["radius_m"] <= 50.0 and abs(p["descent_rate_m_s"]) <= 0.04):
        bad.append("helix")
    if shape_name == "lawnmower" and not (40 <= p["leg_length_m"] <= 80 and 20 <= p["turn_radius_m"] <= 35):
        bad.append("lawnmower")
    if shape_name == "paper_sine" and p != {"forward_speed_m_s": 1.0, "amplitude_m": 5.0,
                                            "angular_frequency_rad_s": 0.1, "descent_rate_m_s": 0.01}:
        bad.append("paper sine")
    return bad


@pytest.fixture(scope="module")
def drawn() -> list[dict]:
    return [draw_mission(3, i) for i in range(N_DRAWN)]


def test_same_seed_same_missions_different_seeds_differ() -> None:
    first = [draw_mission(11, i) for i in range(20)]
    assert first == [draw_mission(11, i) for i in range(20)]
    assert draw_mission(11, 7) == first[7]  # mission i depends on (seed, i) only
    other = [draw_mission(12, i) for i in range(20)]
    assert all(a != b for a, b in zip(first, other))
    assert len({m["description"] for m in first}) == 20  # missions of one seed differ from each other


def test_every_drawn_mission_loads_and_respects_the_ranges(drawn: list[dict], tmp_path: Path) -> None:
    for index, mission in enumerate(drawn):
        assert _violations(mission) == [], (index, mission)
        assert mission["name"].startswith(f"mission-{index:04d}-") and mission["description"]
    for index in range(0, N_DRAWN, 20):  # through a written YAML, as `auv-drake compare --scenario` loads it
        path = tmp_path / f"m{index}.yaml"
        path.write_text(yaml.safe_dump(drawn[index], sort_keys=False, allow_unicode=True), encoding="utf-8")
        assert load_scenario(path) == resolve_design(load_dataclass(Scenario, drawn[index]))


def test_the_range_check_catches_out_of_range_missions(drawn: list[dict]) -> None:
    """Negative control of the check above: each broken range is reported."""
    base = next(m for m in drawn if m["reference"]["shape"] == "helix")
    cases = {
        "current": ("disturbance", "current_velocity_m_s", [0.25, 0.2, 0.0]),
        "delta_cd": ("vehicle", "delta_cd", 0.31),
        "frequency": ("disturbance", "angular_frequency_rad_s", [0.2, 1.0, 1.0, 1.0, 1.0]),
        "amplitude": ("disturbance", "amplitude", [1.3, 0.0, 0.0, 0.0, 0.0]),
    }
    for name, (section, key, value) in cases.items():
        broken = copy.deepcopy(base)
        broken[section][key] = value
        assert name in _violations(broken)
    start = make_path_shape(load_dataclass(Scenario, base).reference).evaluate(0.0)
    far = copy.deepcopy(base)
    far["initial"]["position_m"] = [float(start.pose[0]) + 4.9, float(start.pose[1]) + 1.1, 0.0]
    assert "release distance" in _violations(far)
    turned = copy.deepcopy(base)
    turned["initial"]["yaw_deg"] = math.degrees(start.pose[4]) + 91.0
    assert "release yaw" in _violations(turned)
    steep = next(copy.deepcopy(m) for m in drawn if m["reference"]["shape"] == "straight_line")
    steep["reference"]["parameters"]["direction"] = [1.0, 0.0, -0.06]  # 3.4° climb
    assert "flight-path angle" in _violations(steep)


def test_every_family_and_variant_appears(drawn: list[dict]) -> None:
    shapes = [m["reference"]["shape"] for m in drawn]
    counts = {s: shapes.count(s) for s in FAMILIES.values()}
    assert all(n >= N_DRAWN / 4 * 0.6 for n in counts.values()), counts  # uniform among the four
    helices = [m["reference"]["parameters"] for m in drawn if m["reference"]["shape"] == "helix"]
    assert {np.sign(p["angular_rate_rad_s"]) for p in helices} == {-1.0, 1.0}  # both turn senses
    assert {np.sign(p["descent_rate_m_s"]) for p in helices} >= {-1.0, 1.0}  # climbing and descending
    directions = [m["reference"]["parameters"]["direction"] for m in drawn
                  if m["reference"]["shape"] == "straight_line"]
    lines = [d[2] for d in directions]
    assert min(lines) < -0.02 and max(lines) > 0.02  # climbing (NED z < 0) and descending lines
    headings = [math.degrees(math.atan2(d[1], d[0])) % 360 for d in directions]
    assert max(headings) - min(headings) > 270  # any heading
    mowers = [m["reference"]["parameters"] for m in drawn if m["reference"]["shape"] == "lawnmower"]
    speeds = [s for p in mowers for s in p["speeds_m_s"]]
    assert min(speeds) < 0.85 and max(speeds) > 1.15
    yaw = [mission_summary(m)["release_yaw_offset_deg"] for m in drawn[:60]]
    assert min(yaw) < -60 and max(yaw) > 60
    current = [np.linalg.norm(m["disturbance"]["current_velocity_m_s"]) for m in drawn]
    assert min(current) < 0.03 and max(current) > 0.27


def test_mission_summary_reads_the_mission_back(drawn: list[dict]) -> None:
    mission = next(m for m in drawn if m["reference"]["shape"] == "helix")
    summary = mission_summary(mission)
    north, east, _ = mission["disturbance"]["current_velocity_m_s"]
    assert summary["current_speed_m_s"] == pytest.approx(math.hypot(north, east))
    towards = math.radians(summary["current_from_deg"] + 180.0)  # "from" the opposite of where it flows
    assert summary["current_speed_m_s"] * math.cos(towards) == pytest.approx(north, abs=1e-9)
    assert summary["current_speed_m_s"] * math.sin(towards) == pytest.approx(east, abs=1e-9)
    assert summary["mission_family"] == "helix" and summary["delta_cd"] == mission["vehicle"]["delta_cd"]
    p = mission["reference"]["parameters"]
    speed = math.hypot(p["radius_m"] * p["angular_rate_rad_s"], p["descent_rate_m_s"])
    assert summary["path_speed_min_m_s"] == pytest.approx(speed) == pytest.approx(summary["path_speed_max_m_s"])
    assert f"r={p['radius_m']:.0f} m" in mission["description"]


def test_refused_synthesis_gives_refused_rows_and_the_rest_runs() -> None:
    mission = draw_mission(0, 4)
    design = synthesize_mission({**mission, "synthesis": {"speed_min": "fast"}})  # a real ConfigError
    assert design.synthesis is None and "synthesis.speed_min" in design.refusal
    assert design.columns()["synthesis_status"] == "refused"
    task = RunTask(4, 0, "rtmpc", 1.0, mission, {}, 1.0, mission_summary(mission), SanityBounds(), True)
    row = run_task(task, design)
    assert row["status"] == "refused" and "synthesis.speed_min" in row["error"] and "rtmpc" in row["error"]
    assert row["synthesis_message"] == design.refusal and row["task_wall_time_s"] == 0.0
    failed = run_task(task, MissionDesign(None, failure="RuntimeError: solver crashed"))
    assert failed["status"] == "failed" and "solver crashed" in failed["error"]
    ran = run_task(RunTask(4, 0, "ilos-pid", 1.0, mission, {}, 1.0, {}, SanityBounds(), True), None)
    assert ran["status"] == "ok" and ran["duration_s"] == pytest.approx(1.0, abs=0.06)


def test_mission_tasks_keep_runs_mode_unchanged(tmp_path: Path) -> None:
    tasks, manifest, plan = make_tasks(CampaignConfig(missions=3, controllers=("mpc", "ilos-pid"), seed=5,
                                                      duration_s=12.0, out=str(tmp_path)))
    assert [(t.run_id, t.controller) for t in tasks] == [(i, c) for i in range(3) for c in ("mpc", "ilos-pid")]
    assert tasks[0].scenario_data == {**draw_mission(5, 0), "simulation": {"duration_s": 12.0}}
    assert manifest["mode"] == "missions" and manifest["seed"] == 5 and manifest["duration_s"] == 12.0
    paths = plan.write_files(tmp_path)
    assert [p.name for p in paths] == ["mission-0000.yaml", "mission-0001.yaml", "mission-0002.yaml"]
    loaded = load_scenario(paths[1])
    assert loaded.name == draw_mission(5, 1)["name"] and loaded.simulation.duration_s == 12.0
    # no design section: every design knob is the one the mission itself gives
    assert not {"synthesis", "estimator", "controllers"} & set(yaml.safe_load(paths[1].read_text()))
    assert loaded == resolve_design(load_dataclass(Scenario, yaml.safe_load(paths[1].read_text())))
    runs_tasks, runs_manifest, _ = make_tasks(CampaignConfig(runs=2, controllers=("open-loop",), bound="scenario"))
    assert "mode" not in runs_manifest and len(runs_tasks) == 2 and not runs_tasks[0].keep_strings


def test_mission_table_shows_new_columns_and_na(tmp_path: Path) -> None:
    """The table is generic: a new path_following_* column shows up, absent figures are n/a, the
    goal fraction counts missions at or below the cross-track goal."""
    rows = []
    for mission, (steady, extra) in enumerate([(0.03, 1.5), (0.07, 2.5), (0.02, 0.5)]):
        for controller in ("mpc", "ilos-pid"):
            rows.append({"run_id": mission, "controller": controller, "scale": 1.0, "status": "ok", "error": "",
                         "mission_name": f"mission-{mission:04d}-line", "mission_description": "a line",
                         "path_following_cross_track_steady_max_m": steady,
                         "path_following_brand_new_figure_s": extra,
                         "certificate_preconditions_speed_range": 1.0,
                         "certificate_preconditions_current_error": 0.25,
                         "synthesis_status": "ok" if controller == "mpc" else None,
                         "synthesis_certified_fraction_heading": 0.4 + 0.1 * mission})
    rows.append({"run_id": 3, "controller": "mpc", "scale": 1.0, "status": "refused", "error": "mpc needs it: no λ",
                 "mission_name": "mission-0003-helix", "synthesis_status": "refused", "synthesis_message": "no λ"})
    write_mission_table(pd.DataFrame(rows), tmp_path, {"seed": 1, "duration_s": 10.0})
    text = (tmp_path / "missions.md").read_text()
    assert "brand_new_figure_s" in text and "along_track_lag_steady_max_m" in text
    assert "0.25 (current_error)" in text  # the lowest precondition and which one
    assert "refused: no λ" in text and "mpc needs it: no λ" in text
    data = pd.read_json(tmp_path / "missions.json", typ="series")
    goal = data["aggregate"]["controllers"]
    assert goal["mpc"]["cross_track_goal_fraction"] == pytest.approx(2 / 4)  # the refused mission is a miss
    assert goal["ilos-pid"]["cross_track_goal_fraction"] == pytest.approx(2 / 3)
    assert data["aggregate"]["synthesis"]["median_certified_fraction_heading"] == pytest.approx(0.5)
    table = pd.read_parquet(tmp_path / "missions.parquet")
    assert set(PATH_FIGURES) <= set(table.columns) and table["path_following_lost_path"].isna().all()
    assert CROSS_TRACK_GOAL_M == 0.05


@pytest.fixture(scope="module")
def client():
    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                 silence_logs=40) as cluster,
        distributed.Client(cluster) as shared,
    ):
        yield shared


def _check_campaign(out: Path, missions: int, controllers: tuple[str, ...], duration: float, client) -> None:
    config = CampaignConfig(missions=missions, controllers=controllers, out=str(out), duration_s=duration, workers=2,
                            progress=False)
    first = run_campaign(config, client=client)
    table = first.table
    assert first.ran == missions * len(controllers) and len(table) == missions * len(controllers)
    assert not table.duplicated(["run_id", "controller"]).any() and (table["status"] == "ok").all()
    for i in range(missions):
        assert load_scenario(out / "missions" / f"mission-{i:04d}.yaml").name == draw_mission(0, i)["name"]
    text = (out / "missions.md").read_text()
    assert all(draw_mission(0, i)["name"] in text for i in range(missions)) and "## Aggregate over missions" in text
    assert len(pd.read_parquet(out / "missions.parquet")) == len(table)
    parts = {p.name: p.stat().st_mtime_ns for p in (out / "parts").glob("*.parquet")}
    again = run_campaign(config, client=client)
    assert again.ran == 0 and again.skipped == len(table)  # resumed: nothing rerun
    assert {p.name: p.stat().st_mtime_ns for p in (out / "parts").glob("*.parquet")} == parts
    assert again.table.drop(columns=["traceback"]).equals(table.drop(columns=["traceback"]))


def test_small_mission_campaign_without_synthesis_writes_the_table_and_resumes(tmp_path: Path, client) -> None:
    _check_campaign(tmp_path / "camp", 2, ("ilos-pid",), 2.0, client)


@pytest.mark.slow
def test_mission_campaign_mpc_and_ilos_pid_synthesises_each_mission_and_resumes(tmp_path: Path, client) -> None:
    out = tmp_path / "camp"
    _check_campaign(out, 2, ("mpc", "ilos-pid"), 10.0, client)
    table = pd.read_parquet(out / "runs.parquet")
    mpc = table[table["controller"] == "mpc"]
    assert (mpc["synthesis_status"] == "ok").all() and mpc["certified_fraction_surge"].notna().all()
    assert "certified " in (out / "missions.md").read_text()


BAD_FLAGS = {
    "zero missions": (["--missions", "0"], "--missions"),
    "negative missions": (["--missions", "-3"], "--missions"),
    "missions not a number": (["--missions", "two"], "--missions"),
    "missions with runs": (["--missions", "2", "--runs", "2"], "--runs and --missions"),
    "missions with scenario": (["--missions", "2", "--scenario", "helix"], "--scenario"),
    "missions with scale": (["--missions", "2", "--scale", "2"], "--scale"),
    "missions with offsets": (["--missions", "2", "--yaw-offset", "20"], "--yaw-offset"),
    "neither": ([], "--runs or --missions"),
    "bad duration": (["--missions", "2", "--duration", "0"], "--duration"),
}


@pytest.mark.parametrize("case", list(BAD_FLAGS), ids=list(BAD_FLAGS))
def test_bad_mission_flags_exit_2_naming_the_flag(case: str, tmp_path: Path, capsys) -> None:
    from auv_drake.cli import main

    flags, named = BAD_FLAGS[case]
    out = tmp_path / "out"
    code = main(["campaign", *flags, "--controllers", "ilos-pid", "--out", str(out), "--no-progress"])
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and named in lines[0] and "Traceback" not in captured.err, captured
    assert not out.exists()


def test_missions_flag_builds_the_campaign_config() -> None:
    import argparse

    from auv_drake.campaign import add_campaign_parser, config_from_args

    parser = argparse.ArgumentParser()
    add_campaign_parser(parser.add_subparsers(dest="command"))
    config = config_from_args(parser.parse_args(["campaign", "--missions", "4", "--seed", "2", "--duration", "20",
                                                 "--controllers", "mpc,ilos-pid", "--workers", "1"]))
    assert (config.missions, config.runs, config.seed, config.duration_s) == (4, None, 2, 20.0)
    assert config.out == "results/missions" and config.controllers == ("mpc", "ilos-pid")
    runs = config_from_args(parser.parse_args(["campaign", "--runs", "4"]))
    assert (runs.runs, runs.missions, runs.scenario, runs.scale, runs.bound) == (4, None, "paper", 1.0, "auto")
