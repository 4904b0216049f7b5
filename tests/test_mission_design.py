"""The design follows from the mission (:mod:`auv_drake.synthesis.mission`, ``docs/design.md`` §14).

- each derived knob equals the value a hand derivation from a measurement gave (within the stated
  tolerance) on the scenarios it was tuned for, and a knob set in the scenario is kept as an override;
- the water track is on exactly when the mission has a current; the covered estimate error follows
  the sensor noise;
- the feasibility check finds the legs a head current makes too fast for the vehicle;
- a mission whose disturbance rows have their own frequencies and phases certifies heading ≥ 0.7
  and depth ≥ 0.9 with the defaults only, and a line in a 0.3 m/s cross current is certified instead
  of refused;
- where one certificate carries the whole bound only in a small box, the search takes more speed cells
  and a larger box (the nominal keeps the room the path's turns need);
- a mission no tube fits is refused with a message that names the binding limit and the mission.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from auv_drake.metrics import compute_metrics
from auv_drake.scenario import load_scenario, scheduled_speed_range
from auv_drake.simulation import simulate
from auv_drake.synthesis.mission import (
    derived_trigger_threshold,
    design_choices,
    mission_feasibility,
    resolve_design,
    through_water_speeds,
    water_track_estimate_error,
)
from auv_drake.synthesis.results import SynthesisError
from auv_drake.synthesis.synthesize import synthesize

LINE = {"shape": "straight_line",
        "parameters": {"start_m": [0.0, 0.0, 0.0], "direction": [1.0, 0.0, 0.0], "speed_m_s": 1.0}}


def _mission(tmp_path: Path, name: str, **sections) -> Path:
    """A mission as a new user writes it: vehicle, start, path, disturbance, duration; nothing else."""
    data = {"name": name, "vehicle": {"delta_cd": 0.2}, "initial": {"yaw_deg": 0.0},
            "simulation": {"duration_s": 60.0}, **sections}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _mpc_path_following(path: Path) -> dict:
    """The ``path_following`` block of ``metrics.json`` of an ``mpc`` run of the mission at ``path``
    with its derived design."""
    scenario = load_scenario(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesis = synthesize(scenario)
        log = simulate(scenario, "mpc", synthesis=synthesis)
    return compute_metrics(log, scenario, synthesis)["path_following"]


def test_shipped_scenarios_carry_no_design_knobs():
    from auv_drake.scenario import scenario_directory

    for path in scenario_directory().glob("*.yaml"):
        data = yaml.safe_load(path.read_text())
        assert not {"synthesis", "estimator", "controllers"} & set(data), path.name


def test_derived_knobs_match_the_hand_derived_values():
    paper = load_scenario("paper")
    low, high = scheduled_speed_range(paper)
    assert low == pytest.approx(0.90, abs=0.01)  # hand-derived 0.90-1.18 m/s
    assert 1.18 <= high <= 1.2
    assert paper.controllers.trigger_surge_step == pytest.approx(0.008, rel=0.1)  # hand-derived on the lawn-mower
    assert paper.estimator.water_track is False
    current = load_scenario("helix-current")
    assert current.estimator.water_track is True
    assert current.synthesis.current_estimate_error_m_s == pytest.approx(0.001, rel=0.1)  # hand: 1 mm/s
    speeds = through_water_speeds(current)  # 1 m/s over ground in a 0.1 m/s current, all round the helix
    assert speeds.min() == pytest.approx(0.9, abs=2e-3) and speeds.max() == pytest.approx(1.1, abs=2e-3)
    assert current.synthesis.surge_need_speed == pytest.approx((speeds.min(), speeds.max()))


def test_resolution_is_idempotent_and_overrides_are_kept():
    paper = load_scenario("paper")
    assert resolve_design(paper) == paper
    chosen = dataclasses.replace(paper.synthesis, speed_schedule_m_s=(0.95, 1.15), current_estimate_error_m_s=0.004)
    override = resolve_design(paper.replace(synthesis=chosen))
    assert scheduled_speed_range(override) == (0.95, 1.15)
    choices = {c.field: c for c in design_choices(override)}
    assert not choices["synthesis.speed_schedule_m_s"].derived
    assert not choices["synthesis.current_estimate_error_m_s"].derived
    assert choices["controllers.trigger_surge_step"].derived


def test_covered_error_follows_the_sensor_noise():
    small = water_track_estimate_error(0.002, 1e-4, 0.05, 5.0)
    large = water_track_estimate_error(0.008, 1e-4, 0.05, 5.0)
    # steady state of a random walk measured in white noise: the error goes with sqrt(sigma)
    assert large / small == pytest.approx(2.0, rel=0.02)
    assert small == pytest.approx(1.06e-3, rel=0.02)


def test_trigger_threshold_follows_the_thrust_reserve():
    paper = load_scenario("paper")
    slow, fast = derived_trigger_threshold(paper, 0.8), derived_trigger_threshold(paper, 1.2)
    assert slow > fast > 0.0  # more drag at the top leaves less thrust for a speed change
    weak = paper.replace(actuators=dataclasses.replace(paper.actuators, surge_force_n=7.5))
    assert derived_trigger_threshold(weak, 1.2) < fast


def test_feasibility_names_the_legs_a_head_current_makes_too_fast(tmp_path):
    lawnmower = yaml.safe_load((Path(__file__).parents[1] / "auv_drake/scenarios/lawnmower.yaml").read_text())
    head = {**lawnmower, "disturbance": {"current_velocity_m_s": [-0.13, 0.0, 0.0]}}
    path = tmp_path / "head.yaml"
    path.write_text(yaml.safe_dump(head))
    issues = mission_feasibility(load_scenario(path))
    assert issues and all(i.quantity == "through-water speed" for i in issues)
    assert max(i.needed for i in issues) == pytest.approx(1.23, abs=0.01)
    assert mission_feasibility(load_scenario("lawnmower")) == []  # the still-water survey is flyable


@pytest.fixture(scope="module")
def independent_rows(tmp_path_factory):
    path = _mission(tmp_path_factory.mktemp("m"), "helix-independent-rows",
                    reference={"shape": "helix", "parameters": {"center_m": [0.0, 30.0, 0.0], "radius_m": 30.0,
                                                                 "angular_rate_rad_s": 0.0333333,
                                                                 "descent_rate_m_s": 0.02}},
                    disturbance={"angular_frequency_rad_s": [0.4, 0.9, 1.3, 0.7, 1.1],
                                 "phase_rad": [0.0, 1.0, 2.0, 3.0, 4.0]})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scenario(path), synthesize(load_scenario(path))


def test_independent_rows_certify_with_the_defaults(independent_rows):
    scenario, result = independent_rows
    fractions = result.certified_fractions()
    assert fractions["surge"] == 1.0
    assert fractions["heading"] >= 0.7 and fractions["depth"] >= 0.9, fractions
    # the rows have their own waveforms: the certificate is the per-row box, not a shared direction
    assert all(name.startswith("row") for name in result.heading.disturbance_column_names)
    choices = {c["field"]: c for c in result.design["choices"]}
    assert choices["synthesis.speed_cells"]["derived"] and choices["synthesis.heading_state_max"]["derived"]


def test_independent_rows_need_the_searched_design(independent_rows):
    """Negative control: the largest heading box and one certificate, the design before the search."""
    scenario, _ = independent_rows
    fixed = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, speed_cells=1,
                                                           heading_state_max=(0.08, 0.18)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert synthesize(fixed).certified_fractions()["heading"] < 0.7


SINE = {"shape": "paper_sine", "parameters": {"forward_speed_m_s": 1.0, "amplitude_m": 5.0,
                                              "angular_frequency_rad_s": 0.1, "descent_rate_m_s": 0.01}}


@pytest.fixture(scope="module")
def sway_heavy_sine(tmp_path_factory):
    """The paper's sine with independent rows, the sway row at 91 % of the paper's (a campaign draw)."""
    path = _mission(tmp_path_factory.mktemp("m"), "sine-sway-heavy", vehicle={"delta_cd": -0.145},
                    initial={"position_m": [0.16, -0.68, 0.83], "yaw_deg": 17.47}, reference=SINE,
                    disturbance={"amplitude": [0.1476, 0.7163, 0.00952, 0.0015, 0.1997],
                                 "angular_frequency_rad_s": [0.806, 0.992, 0.574, 0.875, 0.388],
                                 "phase_rad": [5.067, 5.564, 4.927, 5.617, 2.342]})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scenario(path), synthesize(load_scenario(path))


def test_the_search_prefers_a_larger_box_in_more_cells_to_a_smaller_box_in_one(sway_heavy_sine):
    """One certificate carries the whole bound only at 0.7 x the largest box, which leaves the nominal
    |v| <= 0.030 m/s against the 0.026 m/s the sine's steady turns need; two cells carry it at 0.85 x."""
    scenario, result = sway_heavy_sine
    assert len(result.speed_cells) >= 2
    box = result.speed_cells[0].heading.tightening.state_upper
    largest = np.asarray(scenario.synthesis.heading_state_box)
    assert box[0] >= 0.85 * largest[0] - 1e-9, box
    for cell in result.speed_cells:
        assert cell.heading.certified_fraction == 1.0 and cell.depth.certified_fraction == 1.0
        assert cell.heading.nominal_box_upper[0] > 0.035, cell.heading.nominal_box_upper


@pytest.mark.slow
def test_the_larger_box_holds_the_sines_turns(sway_heavy_sine):
    scenario, synthesis = sway_heavy_sine
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        metrics = compute_metrics(simulate(scenario, "atmpc", 100.0, synthesis=synthesis), scenario)
    assert metrics["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
    # measured: 0.033 m; with the one-cell design at 0.7 x the box the nominal sat on its sway row
    # at the sine's peaks and the steady cross-track reached 0.082 m
    assert metrics["path_following"]["cross_track_steady_max_m"] < 0.05


@pytest.mark.slow
def test_a_sine_flown_in_its_fast_speed_cell_turns_with_that_cells_bound(tmp_path):
    """The paper's sine in a 0.18 m/s cross current (a campaign draw): several speed cells, the
    vehicle flies mostly in the fastest. The guidance bounds its yaw-rate command by the active
    cell's nominal bound, above the slowest cell's, and the steady cross-track stays below 0.05 m
    (measured 0.037 m; with the slowest cell's bound in every cell the command sat on it through the
    sine's turns, and the cross-track reached 0.073 m)."""
    from auv_drake.systems.guidance import guidance_limits

    path = _mission(tmp_path, "sine-cross-current", vehicle={"delta_cd": 0.188},
                    initial={"position_m": [0.51, 3.05, 0.99], "yaw_deg": 22.67}, reference=SINE,
                    simulation={"duration_s": 100.0},
                    disturbance={"amplitude": [1.126, 0.4361, 0.3726, 0.02187, 0.3023],
                                 "angular_frequency_rad_s": [1.043, 1.065, 0.776, 0.677, 0.451],
                                 "phase_rad": [1.951, 3.5, 5.833, 4.807, 2.837],
                                 "current_velocity_m_s": [0.0077, 0.1848, 0.0]})
    scenario = load_scenario(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesis = synthesize(scenario)
        log = simulate(scenario, "atmpc", synthesis=synthesis)
    limits = guidance_limits(scenario, "atmpc", synthesis)
    assert limits.cell_yaw_rate_max is not None and max(limits.cell_yaw_rate_max) > limits.yaw_rate_max + 0.005
    tube = log.signals["mode"][:, 0] > 0
    fast = tube & (log.signals["speed_cell"][:, 0] == len(limits.cell_yaw_rate_max) - 1)
    assert fast.mean() > 0.5  # flown mostly in the fast cell
    assert np.abs(log.signals["speed_command"][fast, 4]).max() > limits.yaw_rate_max + 1e-3  # measured +1.8e-3
    metrics = compute_metrics(log, scenario, synthesis)
    assert metrics["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
    assert min(metrics["tube_containment"].values()) == 1.0
    assert metrics["path_following"]["cross_track_steady_max_m"] < 0.05


@pytest.mark.slow
def test_a_descending_helix_released_above_it_is_acquired_without_a_depth_overshoot(tmp_path):
    """A helix descending 3.9 cm/s at 0.81 m/s in a 0.1 m/s current, released 0.77 m above its
    start (a campaign draw). The depth approach runs at the guidance's pitch bound for about a
    minute; the vertical integral does not wind up meanwhile, so the vehicle settles on the path
    instead of crossing it at the approach's rate: acquired (measured at 61 s) and within 0.05 m
    after (measured 0.031 m). With the integral running through the pitch bound it crossed the path
    at 80 s and was 0.2 m below it at 100 s, never acquired."""
    path = _mission(tmp_path, "descending-helix", vehicle={"delta_cd": 0.17},
                    initial={"position_m": [-0.85, 1.14, -0.77], "yaw_deg": -139.44},
                    reference={"shape": "helix", "parameters": {
                        "angular_rate_rad_s": 0.031801, "center_m": [12.7244, -21.983, 0.0],
                        "descent_rate_m_s": 0.039, "initial_angle_rad": 2.095503, "radius_m": 25.4}},
                    simulation={"duration_s": 100.0},
                    disturbance={"amplitude": [1.203, 0.6001, 0.2836, 0.004112, 0.1628],
                                 "angular_frequency_rad_s": [0.754, 0.517, 0.93, 1.065, 1.427],
                                 "phase_rad": [1.89, 5.716, 0.54, 1.854, 3.115],
                                 "current_velocity_m_s": [0.0759, -0.0665, 0.0]})
    following = _mpc_path_following(path)
    assert following["acquisition_time_s"] is not None and following["acquisition_time_s"] < 80.0
    assert following["cross_track_steady_max_m"] < 0.05


LAWNMOWERS_IN_CROSS_CURRENTS = {
    # a speed step at the catch-up's hand-over in a 0.21 m/s cross current (crab 9 → 12°)
    "speed-step-in-a-cross-current": dict(
        vehicle={"delta_cd": -0.126}, initial={"position_m": [-0.71, 0.08, -0.64], "yaw_deg": -76.3},
        reference={"shape": "lawnmower", "parameters": {"start_m": [0.0, 0.0, 0.0], "leg_length_m": 64.1,
                                                        "turn_radius_m": 30.6, "speeds_m_s": [1.02, 0.808]}},
        disturbance={"amplitude": [0.9292, 0.112, 0.08135, 0.01592, 0.04007],
                     "angular_frequency_rad_s": [0.889, 0.651, 0.508, 1.464, 0.427],
                     "phase_rad": [3.486, 4.521, 0.356, 0.479, 0.496], "current_velocity_m_s": [0.0721, -0.1982, 0.0]}),
    # 20 m behind a timetable out of reach; the projection crosses a 0.88 → 1.17 m/s step inside a turn
    "speed-step-in-a-turn-far-behind": dict(
        vehicle={"delta_cd": 0.13}, initial={"position_m": [-2.01, 0.61, 0.64], "yaw_deg": 59.8},
        reference={"shape": "lawnmower", "parameters": {"start_m": [0.0, 0.0, 0.0], "leg_length_m": 58.5,
                                                        "turn_radius_m": 28.1, "speeds_m_s": [0.88, 1.174]}},
        disturbance={"amplitude": [0.6295, 0.2507, 0.3608, 0.02732, 0.007548],
                     "angular_frequency_rad_s": [1.112, 0.509, 0.754, 0.88, 1.222],
                     "phase_rad": [1.342, 4.757, 3.963, 5.75, 3.079], "current_velocity_m_s": [-0.1716, 0.126, 0.0]}),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(LAWNMOWERS_IN_CROSS_CURRENTS))
def test_a_lawnmower_in_a_cross_current_is_held_within_5_cm_through_its_speed_steps(tmp_path, name):
    """Two campaign draws (lawn-mowers in 0.21 m/s currents, speed steps, released off the path):
    within 0.05 m of the path after acquisition (measured 0.020 and 0.020 m). Before the guidance
    linearised its kinematics about the measured course error, the integral held the crab's
    second-order drift and re-learnt it at every speed step (0.086 m on the first); before the
    catch-up spaced its stages in distance, the second left a turn by 0.06 m where its projection
    crossed a speed step."""
    path = _mission(tmp_path, name, simulation={"duration_s": 100.0}, **LAWNMOWERS_IN_CROSS_CURRENTS[name])
    following = _mpc_path_following(path)
    assert following["acquisition_time_s"] is not None
    assert following["cross_track_steady_max_m"] < 0.05
    assert not following["lost_path"]


@pytest.mark.slow
def test_released_across_a_helix_in_a_current_the_approach_keeps_its_speed(tmp_path):
    """A campaign draw: a 40 m helix in a 0.2 m/s current, released 3.7 m off and 81° off its
    heading. The prediction's linearisation angle is the measured course error limited to the largest crab the
    current can demand plus 5° (≈ 17° here): `mpc` acquires the path (measured at 48 s) and holds it
    within 0.05 m. Linearised about the 81° of the moment, the QP read that the surge hardly
    advances along the path, slowed the turn to its floor (0.54–0.7 m/s) while the current carried
    it 9.6 m off, crossed the path twice at a shallow angle and was never acquired."""
    path = _mission(tmp_path, "released-across-a-helix", vehicle={"delta_cd": -0.237},
                    initial={"position_m": [-3.28, -1.77, 0.17], "yaw_deg": -92.08},
                    reference={"shape": "helix", "parameters": {
                        "center_m": [5.1241, -39.8721, 0.0], "radius_m": 40.2, "angular_rate_rad_s": 0.024561,
                        "descent_rate_m_s": -0.024, "initial_angle_rad": 1.698608}},
                    simulation={"duration_s": 100.0},
                    disturbance={"amplitude": [0.8869, 0.3691, 0.04751, 0.03171, 0.05664],
                                 "angular_frequency_rad_s": [1.062, 0.97, 0.41, 1.194, 0.898],
                                 "phase_rad": [0.278, 3.455, 1.602, 1.906, 0.724],
                                 "current_velocity_m_s": [0.1989, -0.0006, 0.0]})
    following = _mpc_path_following(path)
    assert following["acquisition_time_s"] is not None and following["acquisition_time_s"] < 60.0
    assert following["cross_track_steady_max_m"] < 0.05
    assert not following["lost_path"]


def test_a_strong_cross_current_is_certified_not_refused(tmp_path):
    path = _mission(tmp_path, "line-0.3-cross", reference=LINE, disturbance={"current_velocity_m_s": [0.0, 0.3, 0.0]})
    scenario = load_scenario(path)
    assert scenario.estimator.water_track  # derived: the mission has a current
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fractions = synthesize(scenario).certified_fractions()
    assert min(fractions.values()) >= 0.9, fractions


def test_a_mission_no_tube_fits_is_refused_naming_the_limit_and_the_mission(tmp_path):
    path = _mission(tmp_path, "no-rudder-rate", reference=LINE, actuators={"rudder_rate_deg": 0.3})
    with pytest.raises(SynthesisError) as error:
        synthesize(load_scenario(path), use_cache=False)
    text = str(error.value)
    assert text.startswith("heading:")
    assert "rudder rate limit" in text and "0.3 deg/step" in text  # the limit that binds, in the user's units
    assert "through the water" in text and "'no-rudder-rate'" in text  # the mission in the user's terms


def test_the_binding_row_is_reported_for_a_partly_certified_channel():
    paper = load_scenario("paper")
    scaled = paper.replace(synthesis=dataclasses.replace(paper.synthesis, bound_scale=3.0, speed_cells=1,
                                                         heading_state_max=(0.08, 0.18), depth_state_max=(0.02, 0.07)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = synthesize(scaled)
    heading = result.heading
    assert heading.certified_fraction < 1.0
    binding = heading.binding
    assert binding["row"] in ("v", "r", "δ_r", "Δδ_r") and binding["share_at_full_bound"] > 1.0
    assert binding["limit_for_full_bound"] > binding["limit"]
    assert np.isfinite(binding["limit_for_full_bound"]) and binding["message"]


@pytest.mark.slow
def test_a_strong_cross_current_mission_runs_inside_its_certificate(tmp_path):
    path = _mission(tmp_path, "line-0.3-cross-run", reference=LINE,
                    disturbance={"current_velocity_m_s": [0.0, 0.3, 0.0]})
    scenario = load_scenario(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesis = synthesize(scenario)
        metrics = compute_metrics(simulate(scenario, "atmpc", 40.0, synthesis=synthesis), scenario)
    assert not metrics["diverged"]
    assert metrics["controlled_steps"] > 200  # the tube engaged (tube-mode steps) for more than 10 s
    assert metrics["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
    assert all(v == 1.0 for v in metrics["tube_containment"].values())
    for name, held in metrics["certificate"]["preconditions"].items():
        if isinstance(held, (int, float)):
            assert held == 1.0, name
    # released at 0.1 m/s the current blows the vehicle 3 m off before it crabs into it (measured); it then
    # acquires the path (24 s) and holds it (0.026 m), still catching up 0.26 m of start-up lag at 40 s
    following = metrics["path_following"]
    assert following["acquisition_time_s"] is not None and following["acquisition_time_s"] < 30.0
    assert following["cross_track_steady_max_m"] < 0.05


@pytest.mark.slow
def test_the_trigger_fires_on_the_speed_steps_at_the_derived_threshold():
    scenario = load_scenario("lawnmower")  # path speed steps 1.1 -> 0.8 m/s at t = 15 s and back at 30 s
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesis = synthesize(scenario)
        log = simulate(scenario, "atmpc", 40.0, synthesis=synthesis)
        # negative control: the paper's 0.05 m/s per step never fires on the guidance's ramped command
        paper_threshold = scenario.replace(controllers=dataclasses.replace(scenario.controllers,
                                                                           trigger_surge_step=0.05))
        never = compute_metrics(simulate(paper_threshold, "atmpc", 40.0, synthesis=synthesis), paper_threshold)
    mode = log.signals["mode"][:, 0].round()
    rigid_times = log.time[mode == 1]
    assert rigid_times.size > 0
    # rigid steps cluster at the speed steps, not spread over the cruise legs
    near_step = np.minimum(np.abs(rigid_times - 15.0), np.abs(rigid_times - 30.0)) < 6.0
    assert near_step.mean() > 0.8, rigid_times
    assert never["trigger"]["rigid_steps"] == 0


@pytest.mark.slow
def test_the_nominal_mpc_keeps_time_on_a_helix_in_a_following_current(tmp_path):
    """A 42 m helix at 0.97 m/s in a 0.29 m/s current (a campaign draw): where the current follows,
    the timetable needs 0.68 m/s through the water, below the 0.74 m/s turn speed of the nominal
    MPC's yaw-rate bound. Measured with the turn speed as the floor throughout: 2 m ahead of the
    timetable after 100 s, drifting 0.26 m off the path, never acquired."""
    path = _mission(tmp_path, "helix-following-current", vehicle={"delta_cd": 0.065},
                    initial={"position_m": [2.82, 1.31, -0.82], "yaw_deg": -106.99},
                    reference={"shape": "helix", "parameters": {
                        "center_m": [-41.3668, -7.8228, 0.0], "radius_m": 42.1, "angular_rate_rad_s": -0.022995,
                        "descent_rate_m_s": 0.017, "initial_angle_rad": 6.470086}},
                    disturbance={"amplitude": [1.081, 0.1266, 0.3602, 0.016, 0.01022],
                                 "angular_frequency_rad_s": [0.804, 0.694, 0.77, 0.31, 0.333],
                                 "phase_rad": [1.702, 2.126, 3.453, 5.596, 4.77],
                                 "current_velocity_m_s": [-0.2929, 0.0344, 0.0]})
    scenario = load_scenario(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        metrics = compute_metrics(simulate(scenario, "mpc", 100.0), scenario)
    following = metrics["path_following"]
    assert following["acquisition_time_s"] is not None and following["acquisition_time_s"] < 40.0
    assert following["cross_track_steady_max_m"] < 0.05
    assert abs(following["along_track_lag_final_m"]) < 0.3  # measured 0.008 m; before, 1.9 m ahead
