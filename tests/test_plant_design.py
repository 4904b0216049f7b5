"""The plant and the design apart (``docs/design.md`` §2.5) and the independent MSS plant (§2.1)."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from auv_drake.analysis.records import RunMetrics
from auv_drake.analysis.report_tube_notes import certificate_note
from auv_drake.config import ConfigError
from auv_drake.metrics import compute_metrics
from auv_drake.model.dynamics import (
    STATE_SIZE,
    extended_hydrodynamic_forces,
    hydrodynamic_forces,
    state_derivative,
    velocity_derivative,
)
from auv_drake.model.plant_model import plant_spec
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import design_uncertainty, load_scenario
from auv_drake.simulation import simulate
from auv_drake.synthesis.cache import cache_key
from auv_drake.synthesis.channel_setup import channel_setup
from auv_drake.systems.plant import make_plant

BEYOND = {"vehicle": {"design_uncertainty": 0.2}, "plant": {"delta_cd": 0.3}}


# --- the split --------------------------------------------------------------------------------


def test_without_a_plant_section_the_plant_is_the_design_model_scaled(paper_scenario) -> None:
    spec = plant_spec(paper_scenario)
    assert (spec.data, spec.delta_cd, spec.beyond_design) == ("remus100", paper_scenario.vehicle.delta_cd, False)
    assert design_uncertainty(paper_scenario) == abs(paper_scenario.vehicle.delta_cd)
    plant = make_plant(paper_scenario)
    assert plant.vehicle == load_vehicle("remus100") and plant.delta_cd == paper_scenario.vehicle.delta_cd
    negative = load_scenario("paper", {"vehicle": {"delta_cd": -0.3}})
    assert design_uncertainty(negative) == 0.3 and not plant_spec(negative).beyond_design


@pytest.mark.parametrize(
    "overrides",
    [BEYOND, {"vehicle": {"delta_cd": 0.3, "design_uncertainty": 0.2}}],
    ids=["plant-section", "vehicle-delta_cd"],
)
def test_a_plant_beyond_the_design_keeps_the_design(overrides) -> None:
    beyond = load_scenario("paper", overrides)
    inside = load_scenario("paper", {"vehicle": {"delta_cd": 0.2}})
    assert plant_spec(beyond).delta_cd == 0.3 and design_uncertainty(beyond) == 0.2
    assert plant_spec(beyond).beyond_design and "delta_cd 0.3" in plant_spec(beyond).reasons[0]
    assert cache_key(beyond) == cache_key(inside)
    wider = load_scenario("paper", {"vehicle": {"design_uncertainty": 0.3}})  # negative control: δ̄ changes the key
    assert cache_key(wider) != cache_key(inside)
    vehicle = load_vehicle("remus100")
    for name in ("surge", "heading", "depth"):
        assert channel_setup(vehicle, beyond, name).delta_range == channel_setup(vehicle, inside, name).delta_range
    assert channel_setup(vehicle, wider, "heading").delta_range != channel_setup(vehicle, inside, "heading").delta_range


def test_another_plant_data_file_is_beyond_the_design_and_leaves_the_key(paper_scenario) -> None:
    mss = load_scenario("paper", {"plant": {"data": "remus100_mss", "delta_cd": 0.0}})
    spec = plant_spec(mss)
    assert spec.beyond_design and spec.data == "remus100_mss" and "remus100_mss" in spec.reasons[0]
    assert cache_key(mss) == cache_key(paper_scenario)
    assert make_plant(mss).vehicle == load_vehicle("remus100_mss")


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"plant": {"data": "no-such-vehicle"}}, "plant.data"),
        ({"plant": {"delta_cd": -2.0}}, "plant.delta_cd"),
        ({"plant": {"bogus": 1}}, "plant.bogus"),
        ({"vehicle": {"design_uncertainty": -0.1}}, "vehicle.design_uncertainty"),
        ({"vehicle": {"design_uncertainty": float("nan")}}, "vehicle.design_uncertainty"),
        ({"vehicle": {"data": "remus100_mss"}}, "vehicle.data"),
    ],
)
def test_bad_plant_or_design_input_names_the_field(overrides, field) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_scenario("paper", overrides)


def test_metrics_flag_a_plant_beyond_the_design() -> None:
    short = {"simulation": {"duration_s": 1.0}}
    beyond = load_scenario("paper", {**BEYOND, **short})
    inside = load_scenario("paper", short)
    flagged = compute_metrics(simulate(beyond, "open-loop"), beyond)["plant"]
    assert flagged["beyond_design"] and flagged["delta_cd"] == 0.3 and flagged["design_uncertainty"] == 0.2
    assert flagged["reasons"] and not compute_metrics(simulate(inside, "open-loop"), inside)["plant"]["beyond_design"]


#: sha256 (16 hex) of the 10 s open-loop ``paper`` state log, recorded with the code before the
#: plant/design split: the split must not move a bit of a run without a ``plant:`` section. (A
#: closed-loop log's bits also depend on the installed numpy/scipy builds, so the ``ilos-pid`` run is
#: checked against its explicit-default twin in the same environment instead, below.)
PAPER_10S_OPEN_LOOP = "4662e9f39b02ecc3"


def test_runs_without_a_plant_section_are_bit_identical_to_before() -> None:
    scenario = load_scenario("paper", {"simulation": {"duration_s": 10.0}})
    state = np.ascontiguousarray(np.asarray(simulate(scenario, "open-loop").state))
    assert hashlib.sha256(state.tobytes()).hexdigest()[:16] == PAPER_10S_OPEN_LOOP


def test_a_closed_loop_without_a_plant_section_is_its_explicit_default_twin() -> None:
    """``ilos-pid`` on ``paper`` for 10 s: no ``plant:`` section and a ``plant:`` section equal to the
    defaults give bit-identical runs; negative control: a plant at δ_CD = 0.3 does not."""
    scenario = load_scenario("paper", {"simulation": {"duration_s": 10.0}})
    state = np.asarray(simulate(scenario, "ilos-pid").state)
    explicit = scenario.replace(plant=dataclasses.replace(scenario.plant, data="remus100", delta_cd=0.2))
    np.testing.assert_array_equal(np.asarray(simulate(explicit, "ilos-pid").state), state)
    other = scenario.replace(plant=dataclasses.replace(scenario.plant, delta_cd=0.3))
    assert not np.array_equal(np.asarray(simulate(other, "ilos-pid").state), state)


def test_an_explicit_plant_section_equal_to_the_default_changes_nothing() -> None:
    scenario = load_scenario("paper", {"simulation": {"duration_s": 10.0}})
    state = np.asarray(simulate(scenario, "open-loop").state)
    explicit = scenario.replace(plant=dataclasses.replace(scenario.plant, data="remus100", delta_cd=0.2))
    np.testing.assert_array_equal(np.asarray(simulate(explicit, "open-loop").state), state)
    other = scenario.replace(plant=dataclasses.replace(scenario.plant, delta_cd=0.3))  # negative control
    assert not np.array_equal(np.asarray(simulate(other, "open-loop").state), state)


@pytest.mark.slow
def test_a_plant_beyond_the_design_gets_the_same_synthesis_and_a_failed_model_precondition() -> None:
    from auv_drake.synthesis.synthesize import synthesize

    short = {"simulation": {"duration_s": 20.0}}
    beyond = load_scenario("paper", {**BEYOND, **short})
    inside = load_scenario("paper", {"vehicle": {"delta_cd": 0.2}, **short})
    first, second = synthesize(beyond, use_cache=False), synthesize(inside, use_cache=False)
    for name in ("surge", "heading", "depth"):
        np.testing.assert_array_equal(first.channel(name).K, second.channel(name).K)
        np.testing.assert_array_equal(first.channel(name).P, second.channel(name).P)
    pre = {}
    for label, scenario in (("beyond", beyond), ("inside", inside)):
        metrics = compute_metrics(simulate(scenario, "atmpc", synthesis=first), scenario, first)
        pre[label] = metrics["certificate"]["preconditions"]
    assert pre["beyond"]["model"] is False and "outside the design uncertainty" in pre["beyond"]["model_note"]
    assert pre["inside"]["model"] is True


@pytest.mark.parametrize("controller", ["rtmpc", "atmpc"])
def test_on_a_plant_outside_the_model_set_the_tube_is_handed_back_and_the_lag_closes(controller) -> None:
    """Designed on Prestero's model and run on MSS's REMUS 100 (3.7–10× outside the design's model set,
    ``docs/results.md`` §13.2) on ``line-cross-current`` for 60 s: the measured error stays outside the
    tube, the tube is handed back to the start-up OCP within its first seconds (``tube_hand_back``:
    time and channel), and the along-track lag the tube's feedback left (2.6 m at 100 s, the design's
    drag 3.8× too small) closes to centimetres. Negative control: with ``hand_back_after_breach_s:
    None`` the tube stays engaged and the vehicle falls metres behind. Same design both times
    (the option is online-only: not in the synthesis key)."""
    from auv_drake.synthesis.synthesize import synthesize

    runs = {}
    for label, controllers in (("default", {}), ("never", {"hand_back_after_breach_s": None})):
        scenario = load_scenario("line-cross-current", {"plant": {"data": "remus100_mss", "delta_cd": 0.0},
                                                        "controllers": controllers,
                                                        "simulation": {"duration_s": 60.0}})
        synthesis = synthesize(scenario)
        runs[label] = (compute_metrics(simulate(scenario, controller, synthesis=synthesis), scenario, synthesis),
                       cache_key(scenario), synthesis)
    (handed, key, synthesis), (kept, never_key, _) = runs["default"], runs["never"]
    assert key == never_key
    event = handed["tube_hand_back"]
    assert event is not None and event["channel"] in ("surge", "heading", "depth")
    assert 0.0 < event["time_s"] < 20.0 and event["after_breach_s"] == 2.0
    assert handed["trigger"]["startup_steps"] > 0.6 * handed["controlled_steps"]
    assert kept["tube_hand_back"] is None
    lag, kept_lag = (m["path_following"]["along_track_lag_final_m"] for m in (handed, kept))
    assert abs(lag) < 0.1 < 1.0 < kept_lag
    assert not handed["path_following"]["lost_path"] and not handed["diverged"]
    note = certificate_note({controller: RunMetrics.from_json_dict(handed)}, synthesis)  # summary.md says so
    assert f"`{controller}` at {event['time_s']:.1f} s ({event['channel']})" in note
    assert "Handed back" not in certificate_note({controller: RunMetrics.from_json_dict(kept)}, synthesis)


# --- the MSS file -----------------------------------------------------------------------------


def test_the_mss_file_loads_and_differs() -> None:
    ours, mss = load_vehicle("remus100"), load_vehicle("remus100_mss")
    assert not ours.extended_hydrodynamics and not ours.fin_drag
    assert mss.extended_hydrodynamics and mss.fin_drag
    assert mss.length == 1.6 and ours.length == 1.33
    assert mss.N_uv == 0.0 and ours.N_uv != 0.0  # MSS removes the yaw Munk moment
    assert abs(mss.N_uudr) < abs(ours.N_uudr) and mss.N_r < 0.0 and mss.crossflow_coefficient > 0.0
    np.testing.assert_array_equal(extended_hydrodynamic_forces(ours, np.array([1.0, 0.1, 0.1, 0.1, 0.1])), 0.0)


def test_the_optional_terms_have_their_closed_forms() -> None:
    mss = load_vehicle("remus100_mss")
    v = 0.3
    sway = extended_hydrodynamic_forces(mss.replace(X_u=0.0, Y_v=0.0, Z_w=0.0, M_q=0.0, N_r=0.0, liftdrag_area=0.0),
                                        np.array([0.0, v, 0.0, 0.0, 0.0]))
    span = len(mss.crossflow_stations) * mss.crossflow_strip_width  # stations weighted as MSS sums them
    np.testing.assert_allclose(sway[1], -mss.crossflow_coefficient * span * v * abs(v))
    assert abs(sway[4]) < 1e-12  # symmetric stations: no yaw moment from pure sway
    axial = extended_hydrodynamic_forces(mss.replace(X_u=0.0, crossflow_coefficient=0.0),
                                         np.array([1.0, 0.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(axial[0], -0.5 * mss.liftdrag_rho * mss.liftdrag_area * mss.liftdrag_cd0)
    fast, slow = (extended_hydrodynamic_forces(mss.replace(liftdrag_area=0.0, crossflow_coefficient=0.0),
                                               np.array([s, 0.0, 0.0, 0.0, 0.1])) for s in (2.0, 0.5))
    np.testing.assert_allclose(fast[4] / slow[4], np.exp(-3.0 * 1.5))  # the yaw damping fades as exp(-3 U)


def _turning_radius(name: str, rudder_deg: float) -> float:
    """Open-loop steady turning radius ``U / |r|`` (m) at a constant rudder, the surge speed held at 1 m/s."""
    vehicle = load_vehicle(name)
    surge_mass = vehicle.mass_matrix()[0, 0]

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return state_derivative(vehicle, x, np.array([20.0 * surge_mass * (1.0 - x[5]), np.deg2rad(rudder_deg), 0.0]))

    x0 = np.zeros(STATE_SIZE)
    x0[5] = 1.0
    x = solve_ivp(rhs, (0.0, 120.0), x0, max_step=2.0, rtol=1e-6, atol=1e-8).y[:, -1]
    return float(np.hypot(x[5], x[6]) / abs(x[9]))


@pytest.mark.parametrize("rudder_deg", [15.0, 20.0])
@pytest.mark.slow
def test_the_mss_plant_turns_four_to_seven_times_wider(rudder_deg) -> None:
    ratio = _turning_radius("remus100_mss", rudder_deg) / _turning_radius("remus100", rudder_deg)
    assert 4.0 <= ratio <= 7.0


def _velocity_jacobian(name: str) -> np.ndarray:
    vehicle = load_vehicle(name)
    thrust = -hydrodynamic_forces(vehicle, np.array([1.0, 0.0, 0.0, 0.0, 0.0]))[0]

    def f(nu: np.ndarray, theta: float = 0.0) -> np.ndarray:
        return velocity_derivative(vehicle, np.array([0.0, 0.0, 0.0, theta, 0.0]), nu, np.array([thrust, 0.0, 0.0]),
                                   np.zeros(5))

    nu0, h = np.array([1.0, 0.0, 0.0, 0.0, 0.0]), 1e-6
    jac = np.zeros((5, 6))
    for i in range(5):
        step = np.zeros(5)
        step[i] = h
        jac[:, i] = (f(nu0 + step) - f(nu0 - step)) / (2 * h)
    jac[:, 5] = (f(nu0, h) - f(nu0, -h)) / (2 * h)
    assert np.allclose(f(nu0), 0.0, atol=1e-9)  # a trim
    return jac


def test_the_mss_yaw_and_pitch_planes_are_open_loop_stable_and_ours_are_not() -> None:
    for name, stable in (("remus100_mss", True), ("remus100", False)):
        jac = _velocity_jacobian(name)
        heading = np.linalg.eigvals(jac[np.ix_([1, 4], [1, 4])])  # (v, r) at u = 1 m/s
        pitch = np.zeros((3, 3))  # (w, q, θ)
        pitch[:2, :2] = jac[np.ix_([2, 3], [2, 3])]
        pitch[:2, 2] = jac[[2, 3], 5]
        pitch[2, 1] = 1.0
        for plane in (heading, np.linalg.eigvals(pitch)):
            assert (np.max(plane.real) < 0.0) == stable, (name, plane)
