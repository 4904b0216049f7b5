"""Path-following figures (``docs/metrics.md``): cross-track distance to the reference curve,
along-track lag and acquisition, on analytic cases with known answers, against brute force on every
registered shape, and on one short closed-loop run."""

from __future__ import annotations

import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad

from auv_drake.analysis.path_following import (
    acquisition_index,
    course_aligned,
    path_following_figures,
)
from auv_drake.analysis.path_projection import project_onto_path
from auv_drake.cli import main
from auv_drake.metrics import compute_metrics, tracking_errors
from auv_drake.model.reference import PATH_SHAPES, HelixPath, LawnmowerPath, StraightLinePath
from auv_drake.scenario import load_scenario, make_path_shape
from auv_drake.scenario_sections import ReferenceConfig, SimulationConfig
from auv_drake.simulation import simulate

PERIOD = 0.05
EXACT = 1e-6  # m: the refinement's error is far below this (well below a millimetre)
CONTRACT = ("acquisition_threshold_m", "acquisition_time_s", "steady_start_s", "cross_track_max_after_acquisition_m",
            "cross_track_steady_max_m", "cross_track_steady_rms_m", "along_track_lag_steady_max_m",
            "along_track_lag_final_m", "along_track_lag_at_tracking_start_m", "lost_path")


def _figures(time_s: np.ndarray, cross: np.ndarray, lag: np.ndarray):
    sim = SimulationConfig()
    return path_following_figures(
        time_s, cross, lag, acquisition_threshold_m=sim.acquisition_threshold_m,
        steady_after_acquisition_s=sim.steady_after_acquisition_s,
        lost_path_cross_track_m=sim.lost_path_cross_track_m, tracking_phase_start_s=sim.tracking_phase_start_s)


def _line() -> tuple[StraightLinePath, np.ndarray, np.ndarray]:
    """A line in a general direction at 1.2 m/s, its unit tangent and a unit normal."""
    shape = StraightLinePath(StraightLinePath.Parameters(start_m=(1.0, -2.0, 3.0), direction=(1.0, 2.0, 0.5),
                                                         speed_m_s=1.2))
    tangent = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    normal = np.cross(tangent, [0.0, 0.0, 1.0])
    return shape, tangent, normal / np.linalg.norm(normal)


def test_straight_line_side_offset_and_lag_are_exact() -> None:
    shape, tangent, normal = _line()
    times = np.array([0.0, 20.0, 20.0, 40.0])
    timed = shape.position(times).T
    positions = timed + np.array([0.0 * normal, 2.0 * normal - 3.0 * tangent, 2.0 * normal + 1.5 * tangent,
                                  -0.5 * normal])
    result = project_onto_path(shape, times, positions)
    assert result.cross_track_m == pytest.approx([0.0, 2.0, 2.0, 0.5], abs=EXACT)
    assert result.along_track_lag_m == pytest.approx([0.0, 3.0, -1.5, 0.0], abs=EXACT)  # behind: positive
    assert result.nearest_parameter[1] == pytest.approx(20.0 - 3.0 / 1.2, abs=EXACT)
    # the timed deviation mixes the two: sqrt(2² + 3²)
    assert np.linalg.norm(positions[1] - timed[1]) == pytest.approx(np.hypot(2.0, 3.0))


def test_helix_radial_offset_and_the_nearest_turn() -> None:
    shape = HelixPath(HelixPath.Parameters())
    p = shape.parameters
    speed = np.hypot(p.radius_m * p.angular_rate_rad_s, p.descent_rate_m_s)
    turn = 2.0 * np.pi / p.angular_rate_rad_s

    def radial(tau: float, radius: float, z_tau: float | None = None) -> np.ndarray:
        angle = p.initial_angle_rad + p.angular_rate_rad_s * tau
        z = p.descent_rate_m_s * (tau if z_tau is None else z_tau)
        return np.array([p.center_m[0] + radius * np.cos(angle), p.center_m[1] + radius * np.sin(angle), z])

    times = np.array([47.0, 47.0, 37.0, 200.0])
    positions = np.array([radial(37.0, p.radius_m + 0.5), radial(37.0, p.radius_m - 0.5),
                          radial(37.0 + turn, p.radius_m + 0.5),  # same angle, one turn deeper
                          shape.position(np.array([200.0]))[:, 0]])
    result = project_onto_path(shape, times, positions)
    assert result.cross_track_m[:3] == pytest.approx([0.5, 0.5, 0.5], abs=EXACT)
    assert result.along_track_lag_m[:2] == pytest.approx([10.0 * speed, 10.0 * speed], abs=EXACT)
    # on the next turn: the vehicle is a whole turn ahead of its timed point
    assert result.nearest_parameter[2] == pytest.approx(37.0 + turn, abs=EXACT)
    assert result.along_track_lag_m[2] == pytest.approx(-turn * speed, abs=EXACT)
    timed = shape.position(times).T
    assert np.linalg.norm(positions[2] - timed[2]) > 2.0  # the timed deviation sees a turn's pitch


def test_lawnmower_nearest_point_on_the_right_leg_or_turn() -> None:
    """Legs along +x at y = 0 and −x at y = 2R = 50, the left turn about (60, 25); timed arc length
    s(10) = 11, s(50) = 49, s(150) = 142.5 (speeds 1.1/0.8 alternating every 15 s)."""
    shape = LawnmowerPath(LawnmowerPath.Parameters())
    L, R = 60.0, 25.0
    turn_start = np.arctan2(2.0, 22.0)
    cases = [  # time, vehicle position, nearest point, arc length of the nearest point
        (10.0, (55.0, 48.5), (55.0, 50.0), L + np.pi * R + 5.0),  # beside the return leg, not the timed one
        (150.0, (40.0, 1.5), (40.0, 0.0), 40.0),  # timed on the return leg, beside the first
        (50.0, (59.0, 3.0), (59.0, 0.0), 59.0),  # just before the turn: the leg (3.0) beats the turn's start (3.16)
        (50.0, (62.0, 3.0), (L + R * np.sin(turn_start), R - R * np.cos(turn_start)), L + R * turn_start),
    ]
    timed_arc = {10.0: 11.0, 50.0: 49.0, 150.0: 142.5}
    times = np.array([c[0] for c in cases] + [200.0])
    positions = np.array([[*c[1], 0.0] for c in cases] + [shape.position(np.array([200.0]))[:, 0]])
    result = project_onto_path(shape, times, positions)
    for k, (t, position, nearest, arc) in enumerate(cases):
        assert result.nearest_point[k] == pytest.approx([*nearest, 0.0], abs=EXACT), k
        assert result.cross_track_m[k] == pytest.approx(np.linalg.norm(np.subtract(position, nearest)), abs=EXACT)
        assert result.along_track_lag_m[k] == pytest.approx(timed_arc[t] - arc, abs=EXACT), k
    assert result.cross_track_m[3] == pytest.approx(R - np.sqrt(2.0**2 + 22.0**2), abs=EXACT)
    assert shape.extends_before_start is False and result.window_s[0] == 0.0


@pytest.mark.parametrize("name", sorted(PATH_SHAPES))
def test_every_shape_matches_brute_force_and_never_exceeds_the_timed_deviation(name: str) -> None:
    shape = make_path_shape(ReferenceConfig(shape=name))
    rng = np.random.default_rng(7)
    times = PERIOD * np.arange(2001)
    timed = shape.position(times).T
    positions = timed + rng.normal(scale=0.5, size=timed.shape)
    result = project_onto_path(shape, times, positions)
    timed_distance = np.linalg.norm(positions - timed, axis=1)
    assert np.all(result.cross_track_m <= timed_distance + 1e-9)
    low, high = result.window_s
    grid_times = np.arange(low, high, 1e-3)
    grid = shape.position(grid_times).T
    for k in rng.choice(times.size, 40, replace=False):
        brute = np.linalg.norm(grid - positions[k], axis=1).min()
        assert result.cross_track_m[k] <= brute + 1e-9  # never worse than a 1 ms sampling of the curve
        assert result.cross_track_m[k] >= brute - 1e-5  # and that sampling's own error is below 10 µm here
    for k in rng.choice(times.size, 5, replace=False):
        a, b = sorted((result.nearest_parameter[k], times[k]))
        arc, _ = quad(lambda t: np.linalg.norm(shape.velocity(np.array([t]))), a, b, limit=500)
        sign = 1.0 if times[k] >= result.nearest_parameter[k] else -1.0
        assert result.along_track_lag_m[k] == pytest.approx(sign * arc, abs=EXACT)


def test_a_300_s_log_projects_in_well_under_a_second() -> None:
    shape = LawnmowerPath(LawnmowerPath.Parameters())
    times = PERIOD * np.arange(6001)
    positions = shape.position(times).T + np.random.default_rng(1).normal(scale=0.3, size=(times.size, 3))
    project_onto_path(shape, times[:10], positions[:10])
    start = time.process_time()
    result = project_onto_path(shape, times, positions)
    assert time.process_time() - start < 1.0
    assert np.all(np.isfinite(result.cross_track_m))


def test_non_finite_positions_give_nan_and_count_as_off_the_path() -> None:
    shape, _, normal = _line()
    times = PERIOD * np.arange(400)
    positions = shape.position(times).T + 0.01 * normal
    positions[-1] = np.nan
    result = project_onto_path(shape, times, positions)
    assert np.isnan(result.cross_track_m[-1]) and np.all(np.isfinite(result.cross_track_m[:-1]))
    figures = _figures(times, result.cross_track_m, result.along_track_lag_m)
    assert figures.acquisition_time_s is None and figures.lost_path is True
    diverged = project_onto_path(shape, times[:3], np.full((3, 3), np.nan))
    assert np.all(np.isnan(diverged.cross_track_m)) and np.all(np.isnan(diverged.along_track_lag_m))


def _converging(excursion_m: float = 0.0) -> tuple[np.ndarray, object]:
    """A vehicle on a line converging laterally as 2 e^(−t/3) m and from 1.5 e^(−t/5) m behind,
    with an optional lateral excursion over 40–41 s; projected and reduced to the figures."""
    shape, tangent, normal = _line()
    times = PERIOD * np.arange(1201)  # 60 s
    cross = 2.0 * np.exp(-times / 3.0) + excursion_m * ((times >= 40.0) & (times <= 41.0))
    behind = 1.5 * np.exp(-times / 5.0)
    positions = shape.position(times).T + cross[:, None] * normal - behind[:, None] * tangent
    result = project_onto_path(shape, times, positions)
    assert result.cross_track_m == pytest.approx(cross, abs=EXACT)
    assert result.along_track_lag_m == pytest.approx(behind, abs=EXACT)
    return times, _figures(times, result.cross_track_m, result.along_track_lag_m)


def test_acquisition_steady_phase_and_lag_on_a_converging_run() -> None:
    times, figures = _converging()
    threshold = SimulationConfig().acquisition_threshold_m
    first = times[np.argmax(2.0 * np.exp(-times / 3.0) <= threshold)]  # 2 e^(−t/3) ≤ 0.1 from t = 3 ln 20
    assert first == pytest.approx(9.0) and figures.acquisition_time_s == pytest.approx(first)
    steady_start = first + SimulationConfig().steady_after_acquisition_s
    assert figures.steady_start_s == pytest.approx(steady_start)
    assert figures.cross_track_steady_max_m == pytest.approx(2.0 * np.exp(-steady_start / 3.0), abs=EXACT)
    steady = times >= steady_start
    assert figures.cross_track_steady_rms_m == pytest.approx(
        np.sqrt(np.mean((2.0 * np.exp(-times[steady] / 3.0)) ** 2)), abs=EXACT)
    assert figures.along_track_lag_steady_max_m == pytest.approx(1.5 * np.exp(-steady_start / 5.0), abs=EXACT)
    assert figures.along_track_lag_final_m == pytest.approx(1.5 * np.exp(-60.0 / 5.0), abs=EXACT)
    assert figures.along_track_lag_at_tracking_start_m == pytest.approx(1.5 * np.exp(-2.0), abs=EXACT)
    assert figures.cross_track_max_after_acquisition_m == pytest.approx(2.0 * np.exp(-3.0), abs=EXACT)
    assert figures.lost_path is False
    assert [f.name for f in fields(figures)] == list(CONTRACT)


def test_a_late_excursion_moves_the_acquisition_and_above_1_m_loses_the_path() -> None:
    _, small = _converging(0.15)
    assert small.acquisition_time_s == pytest.approx(41.05)  # the first sample after the excursion
    assert small.steady_start_s == pytest.approx(51.05)
    assert small.lost_path is False  # 0.15 m is off the path, not lost
    assert small.cross_track_max_after_acquisition_m == pytest.approx(0.15, abs=1e-3)
    _, large = _converging(1.5)
    assert large.acquisition_time_s == pytest.approx(41.05)
    assert large.lost_path is True
    assert large.cross_track_max_after_acquisition_m == pytest.approx(1.5, abs=1e-3)


def test_crossing_the_path_in_a_turn_is_not_reaching_it() -> None:
    """Released 2 m off a line and crossing it square-on (at 1 m/s across it), the vehicle overshoots
    3 m before it turns back and converges along the path: the square-on crossing is within the
    threshold but not along the path, so the path is reached only on the final approach and not
    lost. Negative control: without the course check the same run counts as lost."""
    shape, tangent, normal = _line()
    times = PERIOD * np.arange(1201)  # 60 s
    across = np.where(times < 5.0, 2.0 - times, -3.0 + 3.0 * np.clip((times - 5.0) / 30.0, 0.0, 1.0) ** 0.5)
    across = np.where(times >= 35.0, 0.0, across)
    positions = shape.position(times).T + across[:, None] * normal
    projection = project_onto_path(shape, times, positions)
    aligned = course_aligned(shape, projection, positions, SimulationConfig().reached_course_error_max_deg)
    crossing = np.argmin(np.abs(across[times < 5.0]))
    assert not aligned[crossing] and aligned[-1]
    sim = SimulationConfig()
    kwargs = dict(acquisition_threshold_m=sim.acquisition_threshold_m,
                  steady_after_acquisition_s=sim.steady_after_acquisition_s,
                  lost_path_cross_track_m=sim.lost_path_cross_track_m,
                  tracking_phase_start_s=sim.tracking_phase_start_s)
    checked = path_following_figures(times, projection.cross_track_m, projection.along_track_lag_m,
                                     aligned=aligned, **kwargs)
    unchecked = path_following_figures(times, projection.cross_track_m, projection.along_track_lag_m, **kwargs)
    assert checked.lost_path is False and checked.cross_track_max_after_acquisition_m < 0.2
    assert unchecked.lost_path is True


def test_never_or_late_acquired_runs_have_no_steady_phase() -> None:
    times = PERIOD * np.arange(400)  # 20 s
    never = _figures(times, np.full(times.size, 0.2), np.zeros(times.size))
    assert never.acquisition_time_s is None and never.steady_start_s is None
    assert never.cross_track_steady_max_m is None and never.cross_track_max_after_acquisition_m is None
    assert never.lost_path is False  # a path never reached is not lost
    late = np.where(times < 15.0, 0.5, 0.01)
    figures = _figures(times, late, np.zeros(times.size))
    assert figures.acquisition_time_s == pytest.approx(15.0)
    assert figures.steady_start_s is None and figures.along_track_lag_steady_max_m is None  # 25 s > 19.95 s
    assert acquisition_index(np.array([0.05, 0.2]), 0.1) is None
    assert acquisition_index(np.array([0.05, 0.05]), 0.1) == 0


@pytest.mark.parametrize("text, field", [
    ("simulation:\n  acquisition_threshold_m: 0\n", "simulation.acquisition_threshold_m"),
    ("simulation:\n  steady_after_acquisition_s: -1\n", "simulation.steady_after_acquisition_s"),
    ("simulation:\n  acquisition_threshold_m: 2.0\n", "simulation.acquisition_threshold_m"),  # above lost_path 1 m
])
def test_bad_thresholds_exit_2_naming_the_field(text: str, field: str, tmp_path: Path, capsys) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    code = main(["simulate", "--scenario", str(path), "--duration", "0.1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and field in err and "Traceback" not in err


def test_closed_loop_cross_track_never_exceeds_the_timed_deviation() -> None:
    scenario = load_scenario("paper")
    log = simulate(scenario, "mpc", 10.0)
    shape = make_path_shape(scenario.reference)
    assert np.array_equal(shape.position(log.time).T, log.reference_pose[:, :3])  # the lag's timed point
    timed = np.linalg.norm(tracking_errors(log)[:, :3], axis=1)
    result = project_onto_path(shape, log.time, log.pose[:, :3])
    assert np.all(result.cross_track_m <= timed + 1e-9)
    start_up = log.time <= 3.0
    assert np.all(result.along_track_lag_m[start_up][1:] > 0.0)  # released at 0.1 m/s: behind the timetable
    # negative control: a curve cut to the last second is farther than the timed point early on
    cut = project_onto_path(shape, log.time, log.pose[:, :3], window_s=(log.time[-1] - 1.0, log.time[-1]))
    assert np.any(cut.cross_track_m > timed + 1e-3)
    block = compute_metrics(log, scenario)["path_following"]
    assert list(block) == list(CONTRACT)
    assert block["cross_track_max_after_acquisition_m"] <= np.max(timed)


def _block(cross: float | None, acquisition: float | None, lag: float | None, final: float,
           lost: bool = False) -> dict:
    return {"acquisition_threshold_m": 0.1, "acquisition_time_s": acquisition,
            "steady_start_s": None if acquisition is None else acquisition + 10.0,
            "cross_track_max_after_acquisition_m": cross, "cross_track_steady_max_m": cross,
            "cross_track_steady_rms_m": cross, "along_track_lag_steady_max_m": lag, "along_track_lag_final_m": final,
            "along_track_lag_at_tracking_start_m": 0.5, "lost_path": lost}


def test_campaign_summary_reports_median_and_p95_of_the_path_following_figures(tmp_path: Path) -> None:
    import pandas as pd

    from auv_drake.campaign.report import summarise, write_summary
    from auv_drake.campaign.tasks import flatten_metrics

    rows = []
    for run_id in range(20):
        acquired = run_id != 0  # run 0 never acquires the path; run 1 loses it
        block = _block(0.01 * run_id if acquired else None, float(run_id) if acquired else None,
                       0.1 * run_id if acquired else None, -0.2 * run_id, lost=run_id == 1)
        rows.append({"run_id": run_id, "controller": "atmpc", "scale": 1.0, "status": "ok", "error": "",
                     **flatten_metrics({"path_following": block})})
    table = pd.DataFrame(rows)
    assert "path_following_cross_track_steady_max_m" in table
    entry = summarise(table)[("atmpc", 1.0)]["path_following"]
    acquired = np.arange(1, 20)
    assert entry["runs_acquired"] == 19 and entry["runs_lost_path"] == 1
    assert entry["path_following_cross_track_steady_max_m"]["p50"] == pytest.approx(np.median(0.01 * acquired))
    assert entry["path_following_acquisition_time_s"]["p95"] == pytest.approx(np.percentile(acquired, 95))
    assert entry["path_following_along_track_lag_steady_max_m"]["n"] == 19
    assert entry["path_following_along_track_lag_final_m"]["p50"] == pytest.approx(np.median(-0.2 * np.arange(20)))
    text = write_summary(table, tmp_path).read_text()
    assert "| atmpc | 1 | 19 / 20 | 1 | 0.1 / 0.181 | 10 / 18.1 | 1 / 1.81 | -1.9 / -0.19 |" in text
    old = write_summary(table[["run_id", "controller", "scale", "status", "error"]], tmp_path / "old").read_text()
    assert "No path-following figures" in old  # a table from before the figures existed


def test_summary_and_suite_tables_show_the_measured_path_following_figures() -> None:
    from auv_drake.compare import analysis_notes, summary_markdown
    from auv_drake.suite import _row, suite_markdown

    scenario = load_scenario("paper")
    metrics = {"mpc": {"path_following": _block(0.012, 0.0, 0.034, -0.021)},
               "atmpc": {"path_following": _block(0.056, 3.45, 0.011, 0.007, lost=True)}}
    text = summary_markdown(scenario, metrics)
    assert "| mpc | 0.00 | 0.012 | 0.012 | 0.034 | -0.021 | 0.500 | 0.012 | no |" in text
    assert "| atmpc | 3.45 | 0.056 | 0.056 | 0.011 | 0.007 | 0.500 | 0.056 | yes |" in text
    note = next(n for n in analysis_notes(scenario, metrics, None) if n.startswith("- Path following"))
    assert "mpc (0.012) < atmpc (0.056)" in note
    assert "For `mpc` the steady lag exceeds" in note  # 0.034 > 0.012; not atmpc's 0.011 < 0.056
    assert "Lost the path after reaching it: `atmpc`" in note
    result = {"suite": "s", "duration_s": 40.0, "controllers": ["mpc", "atmpc"],
              "table": {"paper": {n: _row(m) for n, m in metrics.items()}}}
    table = suite_markdown(result)
    assert "| 0.012 | 0.034 / -0.021 | 0.00 |" in table
    assert "| 0.056 | 0.011 / 0.007 | 3.45 (lost) |" in table
