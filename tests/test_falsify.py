"""The falsifier (``docs/falsify.md``): the search space, the margins, the CLI, and a negative control.

Default tier: the pure parts (vector → scenario, the margins of a constructed log, the cross-track
distance, the YAML round trip, bad flags). Slow tier: a small CMA-ES search on a deliberately
broken tube controller (``γ`` scaled by 0.05, its tightening scaled to match: the tube is far
smaller than the RPI set) finds a violation, and the same budget on the sound controller finds
none in the certified channels.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from auv_drake.cli import main
from auv_drake.falsification.objective import VIOLATION_TOLERANCE, cross_track_errors, margin_text, run_margins
from auv_drake.falsification.outputs import write_scenario_yaml
from auv_drake.falsification.search import search_worst
from auv_drake.falsification.space import SearchBounds, search_space
from auv_drake.scenario import load_scenario, make_path_shape
from auv_drake.simulation import SimulationLog
from auv_drake.synthesis.mismatch import tau_d_direction
from auv_drake.synthesis.synthesize import synthesize


def _synthesis(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return synthesize(scenario)


@pytest.fixture(scope="module")
def paper_design(paper_scenario):
    return _synthesis(paper_scenario)


def _vectors(dimension: int, count: int = 40, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    corners = np.array([np.zeros(dimension), np.ones(dimension), np.full(dimension, 0.5)])
    return np.vstack([corners, rng.random((count, dimension))])


def test_vector_to_scenario_respects_the_admissible_set(paper_scenario, paper_design):
    bounds = SearchBounds(frequency_rad_s=(0.2, 1.7), position_offset_m=0.4, pitch_offset_deg=2.0, yaw_offset_deg=5.0)
    # a design current for the mapping (the estimator's covered speed): the current coordinates appear
    scenario = paper_scenario.replace(
        estimator=dataclasses.replace(paper_scenario.estimator, current_speed_max_m_s=0.07),
        disturbance=dataclasses.replace(paper_scenario.disturbance, bias=(0.1, 0.0, 0.0, 0.0, 0.02), scale=0.8))
    space = search_space(scenario, paper_design, bounds)
    names = space.names
    assert "current.speed_m_s" in names and "delta_cd" in names and "bias.X" in names and "bias.N" in names
    assert "bias.Y" not in names  # zero width: fixed
    fractions = paper_design.certified_fractions()
    channel_of = ("surge", "heading", "depth", "depth", "heading")
    a = np.abs(np.asarray(scenario.disturbance.amplitude))
    b = np.abs(np.asarray(scenario.disturbance.bias))
    s = scenario.disturbance.scale
    for x in _vectors(space.dimension):
        r = space.scenario_for(x)
        d = r.disturbance
        beta = np.array([fractions[c] for c in channel_of])
        assert np.all(np.abs(np.asarray(d.amplitude)) * d.scale <= beta * s * a + 1e-12)
        assert np.all(np.abs(np.asarray(d.bias)) <= beta * b + 1e-12)
        assert np.all((np.asarray(d.angular_frequency_rad_s) >= 0.2 - 1e-12)
                      & (np.asarray(d.angular_frequency_rad_s) <= 1.7 + 1e-12))
        assert np.all((np.asarray(d.phase_rad) >= 0.0) & (np.asarray(d.phase_rad) <= 2 * math.pi + 1e-12))
        assert np.linalg.norm(d.current_velocity_m_s) <= 0.07 + 1e-12 and d.current_velocity_m_s[2] == 0.0
        assert abs(r.vehicle.delta_cd) <= abs(scenario.vehicle.delta_cd) + 1e-12
        offsets = np.asarray(r.initial.position_m) - np.asarray(scenario.initial.position_m)
        assert np.all(np.abs(offsets) <= 0.4 + 1e-12)
        assert abs(r.initial.yaw_deg - scenario.initial.yaw_deg) <= 5.0 + 1e-12
        assert abs(r.initial.pitch_deg - scenario.initial.pitch_deg) <= 2.0 + 1e-12
        assert r.estimator.current_speed_max_m_s == pytest.approx(0.07)  # the design current stays
        # only what the search covers changes
        assert r.reference == scenario.reference and r.synthesis == scenario.synthesis
        assert r.actuators == scenario.actuators and r.controllers == scenario.controllers
    # the corners reach the bounds: x = 1 is the full certified amplitude, the largest δ_CD
    top = space.scenario_for(np.ones(space.dimension))
    assert np.allclose(np.abs(top.disturbance.amplitude) * top.disturbance.scale, s * a)
    assert top.vehicle.delta_cd == pytest.approx(abs(scenario.vehicle.delta_cd))
    assert space.scenario_for(np.zeros(space.dimension)).vehicle.delta_cd == pytest.approx(
        -abs(scenario.vehicle.delta_cd))
    with pytest.raises(ValueError, match="search vector"):
        space.scenario_for(np.zeros(space.dimension + 1))


def test_direction_structure_shares_one_waveform(paper_scenario, paper_design):
    space = search_space(paper_scenario, paper_design)
    structures = {g.label: g.structure for g in space.groups}
    assert structures == {"surge.X": "box", "heading": "direction", "depth": "direction"}
    names = space.names
    assert "heading.phase_rad" in names and "heading.Y.phase_rad" not in names
    a = np.asarray(paper_scenario.disturbance.amplitude)
    for x in _vectors(space.dimension, 20):
        d = space.scenario_for(x).disturbance
        for rows in ((1, 4), (2, 3)):
            assert d.angular_frequency_rad_s[rows[0]] == d.angular_frequency_rad_s[rows[1]]
            assert d.phase_rad[rows[0]] == d.phase_rad[rows[1]]
            ratio = np.asarray(d.amplitude)[list(rows)] / a[list(rows)]
            assert ratio[0] == pytest.approx(ratio[1])  # on the segment along a_c
        # the evaluated scenario has the structure the synthesis recognises as one direction
        assert tau_d_direction(space.scenario_for(x), [1, 4]) is not None
        assert tau_d_direction(space.scenario_for(x), [2, 3]) is not None


@pytest.mark.slow
def test_box_structure_searches_each_row(paper_scenario):
    scenario = paper_scenario.replace(
        synthesis=dataclasses.replace(paper_scenario.synthesis, disturbance_structure="box"))
    design = _synthesis(scenario)
    assert design.channel("heading").disturbance_column_names[0] != "tau_d"
    space = search_space(scenario, design)
    assert {g.label for g in space.groups} == {"surge.X", "heading.Y", "heading.N", "depth.Z", "depth.M"}
    x = np.full(space.dimension, 0.5)
    x[space.names.index("heading.Y.phase_rad")] = 0.1
    x[space.names.index("heading.N.phase_rad")] = 0.9
    d = space.scenario_for(x).disturbance
    assert d.phase_rad[1] != d.phase_rad[4]  # independent phases: covered by the box certificate
    beta = design.certified_fractions()["heading"]
    top = space.scenario_for(np.ones(space.dimension)).disturbance
    assert top.amplitude[1] == pytest.approx(beta * scenario.disturbance.amplitude[1])


def test_worst_yaml_reloads_equal(tmp_path, paper_scenario, paper_design):
    space = search_space(paper_scenario, paper_design)
    for k, x in enumerate(_vectors(space.dimension, 5)):
        scenario = space.scenario_for(x, name="paper-worst-test")
        path = tmp_path / f"worst{k}.yaml"
        write_scenario_yaml(scenario, path, "header line\n\nsecond")
        assert load_scenario(path) == scenario
    assert path.read_text().startswith("# header line\n#\n# second\n")


def _log(scenario, velocity, actuation, controller="mpc", signals=None, positions=None):
    steps = len(velocity)
    time = np.arange(steps) * scenario.simulation.control_period_s
    shape = make_path_shape(scenario.reference)
    pose, ref_velocity = shape.evaluate_many(time)
    state = np.zeros((steps, 10))
    state[:, :5] = pose if positions is None else positions
    state[:, 5:] = velocity
    return SimulationLog(controller, scenario.name, time, state, np.asarray(actuation, float), pose, ref_velocity,
                         np.zeros((steps, 5)), signals or {})


def test_margins_of_a_constructed_run(paper_scenario, paper_design):
    scenario = paper_scenario
    steps = 400  # 20 s; counted for mpc from 7.5 s, when the speed enters the certified range
    velocity = np.tile([1.0, 0.0, 0.0, 0.0, 0.0], (steps, 1))
    velocity[:150, 0] = 0.5
    actuation = np.tile([5.0, 0.0, 0.0], (steps, 1))
    sway = float(paper_design.channel("heading").tightening.state_upper[0])
    velocity[300, 1] = 0.5 * sway  # inside: margin 0.5
    record = run_margins(_log(scenario, velocity, actuation), scenario, paper_design)
    assert record["channels"]["heading"]["rows"]["v"] == pytest.approx(0.5)
    assert record["margin"] > 0 and record["violation"] == 0.0
    velocity[310, 1] = 1.25 * sway  # outside by a quarter of the half-width: margin −0.25
    record = run_margins(_log(scenario, velocity, actuation), scenario, paper_design)
    assert record["margin"] == pytest.approx(-0.25)
    assert record["worst"] == {"channel": "heading", "row": "v", "time_s": pytest.approx(310 * 0.05)}
    assert record["violation"] == pytest.approx(0.25)
    velocity[100, 1] = 3.0 * sway  # before the speed enters the certified range: not counted for mpc
    assert run_margins(_log(scenario, velocity, actuation), scenario, paper_design)["margin"] == pytest.approx(-0.25)
    # a rate step of 1.5 x the rudder's per-step limit: margin −0.5
    rate = scenario.actuators.rate_per_step()[1]
    actuation[350:, 1] = 1.5 * rate
    record = run_margins(_log(scenario, velocity * 0 + [1.0, 0, 0, 0, 0], actuation), scenario, paper_design)
    assert record["channels"]["heading"]["rows"]["rate delta_r"] == pytest.approx(-0.5)
    assert record["counted_from_s"] == 0.0
    # a channel with certified fraction 0 is reported, not counted
    record = run_margins(_log(scenario, velocity * 0 + [1.0, 0, 0, 0, 0], actuation), scenario, paper_design,
                         {"surge": 1.0, "heading": 0.0, "depth": 1.0})
    assert record["margin"] > 0 and record["channels"]["heading"]["counted"] is False


def test_margin_text_reads_a_limit_reached_exactly_as_zero():
    assert margin_text(-0.5 * VIOLATION_TOLERANCE) == "0.0000"
    assert margin_text(-1e-9 - 1e-12) == "-0.0000"  # beyond the tolerance: a violation, signed
    assert margin_text(-0.25) == "-0.2500" and margin_text(0.3) == "0.3000" and margin_text(None) == "n/a"


def test_tube_margin_counts_tube_steps_only(paper_scenario, paper_design):
    steps = 200
    velocity = np.tile([1.0, 0.0, 0.0, 0.0, 0.0], (steps, 1))
    actuation = np.tile([5.0, 0.0, 0.0], (steps, 1))
    mode = np.zeros((steps, 1))
    mode[50:] = 1.0
    level = np.full((steps, 3), 0.5)
    level[10, 2] = 3.0  # start-up: not counted
    signals = {"mode": mode, "tube_level": level}
    record = run_margins(_log(paper_scenario, velocity, actuation, "rtmpc", signals), paper_scenario, paper_design)
    assert record["channels"]["depth"]["rows"]["tube"] == pytest.approx(0.75)
    assert record["counted_steps"] == 150 and record["counted_from_s"] == pytest.approx(2.5)
    level[120, 2] = 1.2  # outside the tube in tube mode
    record = run_margins(_log(paper_scenario, velocity, actuation, "rtmpc", signals), paper_scenario, paper_design)
    assert record["margin"] == pytest.approx(1.0 - 1.44)
    assert record["worst"]["row"] == "tube" and record["worst"]["channel"] == "depth"
    # the objective restricted to some kinds: a state violation is reported, not counted
    velocity[130, 4] = 2.0  # yaw rate far outside its box
    log = _log(paper_scenario, velocity, actuation, "rtmpc", signals)
    assert run_margins(log, paper_scenario, paper_design)["worst"]["row"] == "r"
    record = run_margins(log, paper_scenario, paper_design, kinds=("tube",))
    assert record["margin"] == pytest.approx(1.0 - 1.44) and record["channels"]["heading"]["rows"]["r"] < -5


def test_cross_track_distance(paper_scenario):
    steps = 300
    shape = make_path_shape(paper_scenario.reference)
    time = np.arange(steps) * 0.05
    pose, _ = shape.evaluate_many(time + 3.0)  # on the path, ahead of the timed reference
    on = _log(paper_scenario, np.zeros((steps, 5)), np.zeros((steps, 3)), positions=pose)
    assert np.max(cross_track_errors(on, paper_scenario)) < 1e-3
    shifted = pose.copy()
    shifted[:, 2] += 0.4  # 0.4 m below the path (the path climbs at most a few degrees)
    off = _log(paper_scenario, np.zeros((steps, 5)), np.zeros((steps, 3)), positions=shifted)
    assert np.allclose(cross_track_errors(off, paper_scenario), 0.4, rtol=0.02)


@pytest.mark.parametrize("argv, flag", [
    (["--budget", "many"], "--budget"),
    (["--budget", "0"], "--budget"),
    (["--controller", "open-loop"], "--controller"),
    (["--frequency-range", "2,1"], "--frequency-range"),
    (["--frequency-range", "1"], "--frequency-range"),
    (["--yaw-offset", "-1"], "--yaw-offset"),
    (["--duration", "0"], "--duration"),
    (["--objective", "tube,speed"], "--objective"),
    (["--objective", "tube", "--controller", "mpc"], "--objective"),
    (["--scenario", "no-such-scenario"], "no-such-scenario"),
])
def test_cli_bad_input_is_one_line_exit_2(argv, flag, capsys, tmp_path):
    code = main(["falsify", "--out", str(tmp_path), "--no-progress", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and flag in err and len(err.splitlines()) == 1


def _shrunk(tube, factor: float):
    """The tube with ``γ`` scaled by ``factor`` and its tightening scaled to match (``√factor``)."""
    t = tube.tightening
    r = math.sqrt(factor)
    state_tube = np.asarray(t.state_tube, float) * r
    grow = np.asarray(t.state_tube, float) - state_tube
    tightening = dataclasses.replace(
        t, state_tube=state_tube, input_tube=t.input_tube * r,
        state_lower_tightened=np.asarray(t.state_lower_tightened) - grow,
        state_upper_tightened=np.asarray(t.state_upper_tightened) + grow,
        input_max_tightened=t.input_max_tightened + t.input_tube * (1 - r))
    return dataclasses.replace(tube, gamma=tube.gamma * factor, tightening=tightening,
                               nominal_box_lower=np.asarray(tube.nominal_box_lower) - grow,
                               nominal_box_upper=np.asarray(tube.nominal_box_upper) + grow,
                               nominal_input_max=tube.nominal_input_max + t.input_tube * (1 - r))


@pytest.mark.slow
def test_negative_control_broken_tube_is_falsified(paper_scenario, paper_design):
    """16 evaluations of 15 s: the broken rigid tube leaves its (too small) tube; the sound one does not."""
    broken = dataclasses.replace(paper_design, **{c: _shrunk(paper_design.channel(c), 0.05)
                                                  for c in ("surge", "heading", "depth")})
    space = search_space(paper_scenario, paper_design)
    found = {}
    for label, design in (("broken", broken), ("sound", paper_design)):
        evaluations, _ = search_worst(space, "rtmpc", design, budget=16, seed=1, duration_s=15.0, popsize=8)
        assert len(evaluations) == 16
        margins = [e["margin"] for e in evaluations if e["margin"] is not None]
        assert margins, f"{label}: no evaluation reached tube mode"
        found[label] = min(evaluations, key=lambda e: e["margin"] if e["margin"] is not None else np.inf)
    assert found["broken"]["margin"] < 0, found["broken"]["worst"]
    assert found["broken"]["worst"]["row"] == "tube"
    # a rate row exactly at its limit gives a margin of −1e-16: not a violation (VIOLATION_TOLERANCE)
    assert found["sound"]["margin"] >= -VIOLATION_TOLERANCE, found["sound"]["worst"]
    assert found["sound"]["tube_containment"] == {"surge": 1.0, "heading": 1.0, "depth": 1.0}


@pytest.mark.slow
def test_cli_end_to_end_is_reproducible(tmp_path, paper_scenario, paper_design):
    """``auv-drake falsify`` writes its outputs; the worst case replays exactly, and the search gives the
    same evaluations with one worker as with two."""
    import json

    out = tmp_path / "run"
    code = main(["falsify", "--scenario", "paper", "--controller", "mpc", "--budget", "4", "--popsize", "4",
                 "--seed", "5", "--duration", "12", "--workers", "2", "--out", str(out), "--no-progress"])
    assert code == 0
    for name in ("falsify.md", "evaluations.json", "worst.yaml", "convergence.png"):
        assert (out / name).exists(), name
    data = json.loads((out / "evaluations.json").read_text())
    assert len(data["evaluations"]) == 4
    worst = data["evaluations"][data["worst_index"]]
    assert data["checks"]["yaml_reloads_equal"] is True
    assert data["checks"]["replay_margin"] == pytest.approx(worst["margin"], abs=1e-12)
    # worst.yaml pins the design: compare's rerun (its own synthesis) is the nominal design, the same run
    assert data["checks"]["rerun_design_is_nominal"] is True
    assert data["checks"]["rerun_margin"] == pytest.approx(worst["margin"], abs=1e-12)
    space = search_space(paper_scenario, paper_design)
    again, _ = search_worst(space, "mpc", paper_design, budget=4, seed=5, duration_s=12.0, popsize=4)
    assert [e["x"] for e in again] == [e["x"] for e in data["evaluations"]]
    assert [e["margin"] for e in again] == pytest.approx([e["margin"] for e in data["evaluations"]], abs=1e-12)


@pytest.mark.parametrize("name", ["paper", pytest.param("line-cross-current", marks=pytest.mark.slow)])
def test_worst_yaml_pins_the_nominal_design(tmp_path, name):
    """``worst.yaml`` (:meth:`SearchSpace.pinned_scenario_for`) keeps every section the synthesis reads
    (its cache key is the nominal design's) and puts the found plant in the ``plant`` section: the
    YAML as ``compare`` runs it (its own synthesis) reproduces the evaluation on the nominal design."""
    from auv_drake.metrics_signals import water_relative_velocity
    from auv_drake.model.plant_model import plant_spec
    from auv_drake.simulation import build_diagram, simulate
    from auv_drake.synthesis.cache import cache_key

    nominal = load_scenario(name)
    design = _synthesis(nominal)
    space = search_space(nominal, design)
    for k, x in enumerate(_vectors(space.dimension, 3)):
        evaluated, pinned = space.scenario_for(x), space.pinned_scenario_for(x)
        assert cache_key(pinned) == cache_key(nominal) == design.key
        assert pinned.disturbance == nominal.disturbance and pinned.estimator == nominal.estimator
        assert plant_spec(pinned).delta_cd == plant_spec(evaluated).delta_cd
        assert not plant_spec(pinned).beyond_design
        source_e = build_diagram(evaluated, "open-loop").disturbance
        source_p = build_diagram(pinned, "open-loop").disturbance
        for t in (0.0, 1.3, 7.7):
            np.testing.assert_array_equal(source_p.force(t), source_e.force(t))
        path = tmp_path / f"worst{k}.yaml"
        write_scenario_yaml(pinned, path)
        assert load_scenario(path) == pinned
    evaluated, reloaded = space.scenario_for(x), load_scenario(path)  # the last vector's
    rerun_design = _synthesis(reloaded)
    assert rerun_design.key == design.key
    searched = simulate(evaluated, "mpc", 3.0, synthesis=design)
    rerun = simulate(reloaded, "mpc", 3.0, synthesis=rerun_design)
    np.testing.assert_array_equal(rerun.state, searched.state)
    np.testing.assert_array_equal(water_relative_velocity(rerun, reloaded),
                                  water_relative_velocity(searched, evaluated))
