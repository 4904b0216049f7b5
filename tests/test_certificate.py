"""The certificate's preconditions, checked from stored results, each with a negative control
(docs/design.md §11): nominal box coverage in every mode, speed range, disturbance structure,
current-estimate bound, terminal level off centre, and the surge Lipschitz correction re-derived.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from auv_drake.model.channels import CHANNELS, channel_model
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import design_current_speed, load_scenario, scheduled_speed_range
from auv_drake.synthesis.certificate import designed_scenario, verify_channel, verify_synthesis
from auv_drake.synthesis.channel_setup import channel_setup
from auv_drake.synthesis.lmi import verify_rpi
from auv_drake.synthesis.mismatch import ldi_vertices, tau_d_direction
from auv_drake.synthesis.results import SynthesisError
from auv_drake.synthesis.synthesize import synthesize, synthesize_channel
from auv_drake.synthesis.terminal import nearest_steady_state, terminal_level

VEHICLE = load_vehicle()


def _quiet(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return synthesize(scenario, use_cache=False)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def result(scenario):
    return _quiet(scenario)


def test_paper_certificate_holds_in_every_mode(result, scenario):
    """Full paper disturbance certified in every channel; no precondition violated (flexible rows clipped)."""
    assert result.certified_fraction == 1.0
    assert verify_synthesis(result, scenario) == []
    for name in ("heading", "depth"):  # the raw rigid box is inside by construction
        tube = result.channel(name)
        t = tube.tightening
        assert np.all(tube.nominal_box_lower <= t.state_lower_tightened + 1e-12)
        assert np.all(t.state_upper_tightened <= tube.nominal_box_upper + 1e-12)
    for name in CHANNELS:
        tube = result.channel(name)
        lo, hi = tube.flexible_state_bounds(float(tube.tube_table.s[1]))
        assert np.all(lo >= tube.nominal_box_lower) and np.all(hi <= tube.nominal_box_upper)


def test_unclipped_flexible_box_is_reported(result, scenario):
    """Negative control: the raw flexible box X ⊖ s_k Ω is wider than the covered box (rigid mode)."""
    problems = verify_channel(result.heading, scenario, clipped=False)
    assert any("flexible box at s_1" in p for p in problems), problems


def test_enlarged_nominal_box_is_reported(result, scenario):
    """Negative control: a nominal box wider than the one the bound covers fails check 2."""
    tube = result.heading
    bad = dataclasses.replace(tube, nominal_box_lower=tube.tightening.state_lower * 0.95,
                              nominal_box_upper=tube.tightening.state_upper * 0.95)
    problems = verify_channel(bad, scenario)
    assert any("additive bound over the nominal box" in p for p in problems), problems
    shrunk = dataclasses.replace(tube, nominal_box_lower=0.5 * tube.nominal_box_lower,
                                 nominal_box_upper=0.5 * tube.nominal_box_upper)
    assert any("rigid tightened box" in p for p in verify_channel(shrunk, scenario, clipped=False))
    # surge: the raw rigid box leaves the speed window (the online side clips it)
    assert any("surge: rigid" in p for p in verify_channel(result.surge, scenario, clipped=False))


@pytest.mark.slow
def test_flexible_nominal_box_option(scenario):
    """``nominal_box: flexible`` covers every raw flexible box (no clipping) at a measured cost."""
    flex = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, nominal_box="flexible"))
    res = _quiet(flex)
    assert verify_synthesis(res, flex) == []
    for name in ("heading", "depth"):  # surge keeps its speed window
        assert verify_channel(res.channel(name), designed_scenario(res, flex), clipped=False) == []
    assert res.heading.nominal_box_mode == "flexible"
    assert res.heading.certified_fraction < 1.0  # the price of the larger box (docs/decisions-synthesis.md)


def test_speed_range_too_narrow_is_a_named_error(scenario):
    """Negative controls: the surge nominal box must leave room for the path speed and the surge tube."""
    strict = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, speed_schedule_m_s=(1.0, 1.18),
                                                            mode="strict"))
    with pytest.raises(SynthesisError, match=r"^surge: speed range \[1, 1.18\].*too narrow"):
        _quiet(strict)
    empty = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, speed_schedule_m_s=(1.05, 1.06)))
    with pytest.raises(SynthesisError, match=r"^surge: speed range \[1.05, 1.06\].*empty"):
        _quiet(empty)


def test_speed_range_violation_is_reported(result, scenario):
    narrow = dataclasses.replace(result, heading=dataclasses.replace(result.heading, speed_range=(1.0, 1.16)))
    assert any("heading: speed range" in p for p in verify_synthesis(narrow, scenario))


def test_tau_d_direction_needs_a_common_waveform(result, scenario):
    """The segment model of τ_d is used only when the channel's rows share ω and φ; a box
    disturbance (independent phases) is not covered by the segment certificate (negative control)."""
    assert tau_d_direction(scenario, [1, 4]) is not None
    shifted = scenario.replace(disturbance=dataclasses.replace(scenario.disturbance, phase_rad=(0, 0, 0, 0, 1.0)))
    assert tau_d_direction(shifted, [1, 4]) is None
    tube = result.heading
    setup = channel_setup(VEHICLE, scenario, "heading")
    A, B = ldi_vertices(setup, setup.state_lower, setup.state_upper)
    box = setup.model.mass_inverse @ np.diag(tube.disturbance_bound)
    mu_box = np.full(2, tube.mu / 2)
    ok, _ = verify_rpi(A, B, box, tube.P, tube.K, tube.decay, mu_box, inflation=0.0)
    assert not ok


@pytest.mark.parametrize("name", ["line-cross-current", "helix-current"])
@pytest.mark.slow
def test_current_estimate_bound(name):
    """With the estimator only the estimation error enters: with the water track (the shipped current
    scenarios) ``current_estimate_error_m_s`` in every body component; without it the cross-body
    components only, and along the body the whole current (not observable on a straight line);
    without the estimator, the whole current on ground-relative velocities. A still-water design
    with the estimator covers no current error: the estimate it hands the controllers is held at
    zero (``design_current_speed`` 0)."""
    sc = load_scenario(name)
    assert sc.estimator.water_track
    covered = sc.synthesis.current_estimate_error_m_s
    est = _quiet(sc)
    assert est.heading.current_model == "estimate"
    lo, hi = est.heading.speed_range
    assert est.heading.ldi_speed_range == pytest.approx((lo - covered, hi + covered))
    assert est.heading.current_error_bound == pytest.approx((covered, covered))
    assert verify_synthesis(est, sc) == []
    no_track = sc.replace(estimator=dataclasses.replace(sc.estimator, water_track=False))
    setup_t = channel_setup(VEHICLE, no_track, "heading")
    assert (setup_t.along_current, setup_t.lateral_current) == pytest.approx((0.1, covered))
    assert setup_t.speed_range == pytest.approx((lo - 0.1, hi + 0.1))
    ground = sc.replace(estimator=dataclasses.replace(sc.estimator, enabled=False))
    setup_g = channel_setup(VEHICLE, ground, "heading")
    setup_e = channel_setup(VEHICLE, sc, "heading")
    assert setup_g.current_model == "ground" and setup_e.lateral_current == pytest.approx(covered)
    from auv_drake.synthesis.mismatch import current_bound

    assert np.all(current_bound(VEHICLE, sc, setup_e) < current_bound(VEHICLE, ground, setup_g))
    # a larger estimation error gives a larger bound (monotone)
    worse = sc.replace(synthesis=dataclasses.replace(sc.synthesis, current_estimate_error_m_s=0.06))
    assert np.all(current_bound(VEHICLE, worse, channel_setup(VEHICLE, worse, "heading"))
                  > current_bound(VEHICLE, sc, setup_e))
    still = sc.replace(disturbance=dataclasses.replace(sc.disturbance, current_velocity_m_s=(0.0, 0.0, 0.0)))
    assert design_current_speed(still) == 0.0 and channel_setup(VEHICLE, still, "heading").current_model == "none"
    # ... unless the estimator is declared to cover a current: then the design covers its error
    declared = still.replace(estimator=dataclasses.replace(still.estimator, current_speed_max_m_s=0.1))
    assert design_current_speed(declared) == pytest.approx(0.1)
    assert channel_setup(VEHICLE, declared, "heading").current_model == "estimate"


@pytest.mark.slow
def test_the_speed_schedule_widens_with_the_design_current(scenario):
    """``speed_min``/``speed_max`` (the older form of the schedule) describe the path in still water:
    with a design current ``c̄`` the certificate covers ``[speed_min − c̄, speed_max + c̄]`` through
    the water, and the surge window follows, so that a path speed plus a following or head current
    stays inside it."""
    scenario = scenario.replace(synthesis=dataclasses.replace(  # one certificate at the largest boxes: no search
        scenario.synthesis, speed_schedule_m_s=(), speed_min=0.9, speed_max=1.18, speed_cells=1,
        heading_state_max=(0.08, 0.18), depth_state_max=(0.02, 0.07)))
    assert scheduled_speed_range(scenario) == (scenario.synthesis.speed_min, scenario.synthesis.speed_max)
    current = scenario.replace(disturbance=dataclasses.replace(scenario.disturbance,
                                                               current_velocity_m_s=(0.0, -0.05, 0.0)))
    lo, hi = scenario.synthesis.speed_min - 0.05, scenario.synthesis.speed_max + 0.05
    assert scheduled_speed_range(current) == pytest.approx((lo, hi))
    result = _quiet(current)
    assert result.heading.speed_range == pytest.approx((lo, hi))
    still_water_top = scenario.synthesis.speed_max - result.surge.tightening.state_tube[0]
    assert result.surge.rigid_state_bounds()[1][0] > still_water_top + 0.01


@pytest.mark.parametrize("name", CHANNELS)
@pytest.mark.slow
def test_terminal_level_off_centre(result, scenario, name):
    """``terminal_level`` for an off-centre steady state: the shrunk set lies in the tightened box and
    the input bound, and the nominal model under the sampled terminal law stays in it."""
    tube = result.channel(name)
    setup = channel_setup(VEHICLE, scenario, name)
    t, term = tube.tightening, tube.terminal
    target = t.state_lower_tightened + 0.7 * (t.state_upper_tightened - t.state_lower_tightened)
    speed = 1.0 if name == "surge" else float(np.mean(tube.speed_range))
    model = channel_model(VEHICLE, name, speed)
    x_s, u_s = nearest_steady_state(model, target, np.diag(setup.Q))
    level = terminal_level(tube, x_s, u_s)
    assert 0.0 < level <= term.level
    shape = level * np.linalg.inv(term.P_T)
    support = np.sqrt(np.diag(shape))
    assert np.all(x_s - support >= t.state_lower_tightened - 1e-12)
    assert np.all(x_s + support <= t.state_upper_tightened + 1e-12)
    assert abs(u_s) + float(np.sqrt(term.K_f @ shape @ term.K_f.T)[0, 0]) <= t.input_max_tightened + 1e-12
    # outside the box: level 0 (negative control)
    assert terminal_level(tube, t.state_upper_tightened + 1e-3, u_s) == 0.0
    # sampled terminal law from the boundary of the shrunk set
    rng = np.random.default_rng(5)
    L = np.linalg.cholesky(shape)
    T, sub = tube.period, 4
    for _ in range(16):
        d = rng.normal(size=setup.n)
        e = L @ (d / np.linalg.norm(d))
        worst = 1.0
        for _ in range(int(10.0 / T)):
            u = u_s + float(term.K_f[0] @ e)
            for _ in range(sub):
                def rhs(ee, u=u):
                    return model.f(x_s + ee, u, 0.0) - model.f(x_s, u_s, 0.0)
                k1 = rhs(e)
                k2 = rhs(e + 0.5 * T / sub * k1)
                k3 = rhs(e + 0.5 * T / sub * k2)
                k4 = rhs(e + T / sub * k3)
                e = e + T / sub / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                worst = max(worst, float(e @ term.P_T @ e) / level)
        assert worst <= 1.0 + 1e-6, f"{name}: V/level = {worst:.8f}"


def test_surge_lipschitz_correction_rederived(scenario):
    """λ₀ = λ − 2L‖P‖/α_min(P) with L computed independently from ``X_uu u|u|`` over the surge box.

    The surge need 0.9–1.12 m/s (the older hand-set need, wider than the paper path's own speeds) is
    where the Lipschitz form is the better of the two; with the derived need the vertex form wins."""
    wide_need = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, surge_need_speed=(0.9, 1.12)))
    tube, _ = synthesize_channel(VEHICLE, wide_need, "surge")
    assert tube.form == "lipschitz"
    p = VEHICLE
    m_x = p.mass - p.X_udot
    d = abs(scenario.vehicle.delta_cd)
    lo, hi = scenario.synthesis.surge_state_min, scenario.synthesis.surge_state_max
    # Jacobian of (1 + δ) X_uu u|u|/m_x is (1 + δ) 2 X_uu |u|/m_x; the LMI centre is the mean of the
    # LDI's four vertices (|u| ∈ {lo, hi}, δ = ±δ̄), i.e. 2 X_uu (lo + hi)/2 / m_x
    centre = 2 * p.X_uu * 0.5 * (lo + hi) / m_x
    u = np.linspace(lo, hi, 2001)
    jac = np.concatenate([(1 + s) * 2 * p.X_uu * np.abs(u) / m_x for s in (-d, d)])
    lip = float(np.max(np.abs(jac - centre)))   # B constant: B K cancels
    # one state: ‖P‖/α_min(P) = 1
    lam0 = tube.lambda_ * (1 - 1e-5) - 2 * lip
    assert tube.decay == pytest.approx(lam0, rel=1e-9)
    assert tube.gamma == pytest.approx(tube.mu / lam0, rel=1e-9)
    assert 0 < lam0 < tube.lambda_
