"""Speed-scheduled heading and depth certificates (``synthesis.speed_cells``, ``docs/design.md`` §11.1).

- the cells cover the schedule and neighbours overlap by twice the surge tube plus the margin, so
  the surge windows overlap; a schedule narrower than the overlap is a named error;
- each cell certifies more of the bound than one certificate over the whole schedule;
- the cells survive the JSON round trip of the cache;
- closed loop on a helix in a current: the controller switches cells, and on every tube step every
  precondition holds against the cell the step ran in, the error stays in the active tube and no
  QP falls back; checked against one cell only, the speed precondition fails (negative control);
- a switch is refused while the surge nominal is outside the neighbour's window.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from auv_drake.compare import resolve_synthesis
from auv_drake.control.tube.trigger import TubeMode
from auv_drake.control.tube.tube_controller import TubeController
from auv_drake.metrics import compute_metrics
from auv_drake.metrics_certificate import certificate_figures
from auv_drake.model.dynamics import STATE_SIZE
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import load_scenario, scheduled_speed_range
from auv_drake.simulation import simulate
from auv_drake.synthesis.report import synthesis_from_json, synthesis_to_json
from auv_drake.synthesis.results import SynthesisError
from auv_drake.synthesis.synthesize import speed_cell_ranges

CELLS = 5


def _scenario(cells: int = CELLS):
    scenario = load_scenario("helix-current")
    return scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, speed_cells=cells))


@pytest.fixture(scope="module")
def celled():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return resolve_synthesis(_scenario())


def test_cells_cover_the_schedule_and_their_surge_windows_overlap(celled):
    scenario, synthesis = celled
    t_u = float(synthesis.surge.tightening.state_tube[0])
    margin = scenario.synthesis.speed_cell_margin_m_s
    ranges = speed_cell_ranges(scenario, t_u)
    assert len(ranges) == CELLS
    lo, hi = scheduled_speed_range(scenario)
    assert ranges[0][0] == pytest.approx(lo) and ranges[-1][1] == pytest.approx(hi)
    for (_, a_hi), (b_lo, _) in zip(ranges[:-1], ranges[1:]):
        assert a_hi - b_lo == pytest.approx(2 * t_u + margin)
        # the surge windows [lo + t_u, hi - t_u] of neighbours overlap by the margin
        assert (a_hi - t_u) - (b_lo + t_u) == pytest.approx(margin)
    np.testing.assert_allclose([c.speed_range for c in synthesis.speed_cells], ranges)


def test_a_schedule_narrower_than_the_overlap_is_a_named_error(celled):
    scenario, synthesis = celled
    crowded = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, speed_cell_margin_m_s=0.5))
    with pytest.raises(SynthesisError, match="synthesis.speed_cells"):
        speed_cell_ranges(crowded, float(synthesis.surge.tightening.state_tube[0]))


def test_every_cell_certifies_more_than_one_certificate_over_the_schedule(celled):
    _, synthesis = celled
    for name in ("heading", "depth"):
        whole = synthesis.channel(name).certified_fraction
        cells = [cell.channel(name).certified_fraction for cell in synthesis.speed_cells]
        assert min(cells) > whole, (name, whole, cells)
        assert synthesis.certified_fractions()[name] == pytest.approx(min(cells))


def test_cells_survive_the_json_round_trip(celled):
    _, synthesis = celled
    back = synthesis_from_json(synthesis_to_json(synthesis))
    assert len(back.speed_cells) == CELLS
    for a, b in zip(synthesis.speed_cells, back.speed_cells):
        assert a.speed_range == pytest.approx(b.speed_range)
        np.testing.assert_allclose(a.heading.P, b.heading.P)
        np.testing.assert_allclose(a.depth.nominal_box_upper, b.depth.nominal_box_upper)


@pytest.fixture(scope="module")
def celled_run(celled):
    scenario, synthesis = celled
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = simulate(scenario, "rtmpc", 60.0, synthesis=synthesis)
    return scenario, synthesis, log, compute_metrics(log, scenario, synthesis)


@pytest.mark.slow
def test_closed_loop_switches_cells_and_keeps_every_precondition(celled_run):
    """60 s of ``helix-current`` with ``rtmpc``: the speed through the water swings with the heading
    against the current, the controller changes cell, and every precondition holds on every tube
    step against the cell the step ran in."""
    _, _, log, metrics = celled_run
    cells = metrics["certificate"]["speed_cells"]
    assert cells["switches"] >= 2, cells
    assert sum(1 for n in cells["tube_steps"] if n > 0) >= 2, cells
    pre = metrics["certificate"]["preconditions"]
    assert pre["speed_range"] == 1.0
    assert all(v == 1.0 for v in pre["nominal_box"].values()), pre["nominal_box"]
    assert all(v == 1.0 for v in pre["nominal_input"].values()), pre["nominal_input"]
    assert all(v == 1.0 for v in metrics["tube_containment"].values()), metrics["tube_containment"]
    assert metrics["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
    assert metrics["fallbacks"] == 0


def test_checked_against_one_cell_the_speed_precondition_fails(celled_run):
    """Negative control: the same run checked as if every step had used the cell it spent longest
    in: the measured speed leaves that cell's range on some tube steps."""
    scenario, synthesis, log, metrics = celled_run
    busiest = int(np.argmax(metrics["certificate"]["speed_cells"]["tube_steps"]))
    signals = dict(log.signals)
    signals["speed_cell"] = np.full_like(log.signals["speed_cell"], busiest)
    forced = dataclasses.replace(log, signals=signals)
    figures = certificate_figures(forced, scenario, synthesis)
    assert figures["preconditions"]["speed_range"] < 1.0


def test_a_switch_waits_for_the_surge_nominal_to_enter_the_neighbour_window(celled):
    """The command points above the active cell, but the surge nominal is still below the next
    cell's window: no switch. Once the nominal is inside it, the cell changes and heading and depth
    re-engage from the measurement (``x̄ = x``)."""
    scenario, synthesis = celled
    vehicle = load_vehicle(scenario.vehicle.data)
    ctl = TubeController(vehicle, synthesis, scenario.controllers, scenario.simulation.control_period_s,
                         scenario.actuators.magnitude(), scenario.actuators.rate_per_step())
    windows = ctl.cell_windows
    speed = 0.5 * (windows[1][0] + windows[1][1])  # inside cell 1's window only
    assert not windows[2][0] <= speed <= windows[2][1]
    state = np.zeros(STATE_SIZE)
    state[5] = speed
    v_d = np.array([speed, 0.0, 0.0, 0.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(5):
            _, info = ctl.step(0.0, state, v_d, TubeMode.RIGID)
    assert info.mode == int(TubeMode.RIGID) and ctl.speed_cell == 1
    v_d[0] = windows[2][1]  # a command inside the next cell
    _, info = ctl.step(0.0, state, v_d, TubeMode.RIGID)
    assert not info.cell_switched and ctl.speed_cell == 1
    # put the surge nominal into the overlap of the two windows
    overlap = 0.5 * (windows[2][0] + windows[1][1])
    memory = ctl.get_memory()
    ctl.memory_layout.set(memory, "surge.x_bar", overlap)
    ctl.set_memory(memory)
    state[5] = overlap
    state[6], state[9] = 0.01, 0.005  # sway and yaw rate the re-engaged heading nominal must start from
    _, info = ctl.step(0.0, state, v_d, TubeMode.RIGID)
    assert info.cell_switched and ctl.speed_cell == 2 and info.speed_cell == 2
    np.testing.assert_allclose(info.z["heading"], 0.0, atol=1e-12)
    np.testing.assert_allclose(info.nominal_velocity[[1, 4]], [0.01, 0.005])


@pytest.mark.slow
def test_every_cell_passes_the_independent_check_and_a_gap_between_windows_is_caught(celled):
    """:func:`verify_synthesis` re-derives each cell's certificate over the cell's own range; cells
    moved apart (their surge windows no longer overlap) are reported (negative control)."""
    from auv_drake.synthesis.certificate import verify_synthesis

    scenario, synthesis = celled
    assert verify_synthesis(synthesis, scenario) == []
    cells = list(synthesis.speed_cells)
    lo, hi = cells[1].speed_range
    cells[1] = dataclasses.replace(cells[1], speed_range=(lo + 0.05, hi + 0.05))
    problems = verify_synthesis(dataclasses.replace(synthesis, speed_cells=tuple(cells)), scenario)
    assert any("cannot switch cells" in p for p in problems), problems


@pytest.mark.slow
def test_a_following_current_takes_the_vehicle_down_through_the_cells():
    """``line-cross-current`` with the current turned to follow the path (0.087 m/s along it, 0.05
    across): the vehicle overshoots in the fast cell while it catches up after start-up, the
    guidance then asks it to stop, and it must move down the cells to the 0.91 m/s through the
    water the path needs. (A switch that required surge's terminal constraint to be met, as the
    first engagement does, was refused under that stop command, and the vehicle ran 20 m ahead.)"""
    # five cells over a schedule wide enough for the current from any direction (0.78-1.26 m/s; the
    # derived design of this mission is one cell over its own through-water speeds)
    scenario = load_scenario("line-cross-current", overrides={"synthesis": {
        "speed_min": 0.88, "speed_max": 1.16, "speed_cells": 5}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, synthesis = resolve_synthesis(scenario)  # this schedule covers the current's every direction
        following = scenario.replace(disturbance=dataclasses.replace(
            scenario.disturbance, current_velocity_m_s=(0.0868, -0.0496, 0.0)))
        log = simulate(following, "rtmpc", 40.0, synthesis=synthesis)
        metrics = compute_metrics(log, following, synthesis)
    cells = log.signals["speed_cell"][:, 0]
    tube = log.signals["mode"][:, 0] > 0
    assert cells[tube][-1] < cells[tube].max(), metrics["certificate"]["speed_cells"]
    error = np.linalg.norm(log.state[:, :3] - log.reference_pose[:, :3], axis=1)
    assert error[log.time >= 35.0].max() < 0.05, error[log.time >= 35.0].max()
    assert metrics["certificate"]["preconditions"]["speed_range"] == 1.0
