"""The preconditions of the tube certificate the online loop keeps by construction (``docs/design.md`` §9, §11).

- flexible recursive feasibility with the rate rows ``max(c_Δ s, ē₀ + (ē − ē₀) s)`` (eqs. 38–39):
  the shifted plan of a feasible flexible QP satisfies the next step's rows under any disturbance
  in the certified bound; the measured ``|K Δz|`` exceeds the table's ``ē s`` (negative control);
- the nominal box (eq. 11) bounds the flexible rows; eq. (38) as written leaves it (negative control);
- the surge speed window; a speed range narrower than the surge tube is refused (negative control);
- closed loop on ``lawnmower`` (300 s): ≥ 10 switches rigid ↔ flexible each way, and across every
  switch no tube-mode state/input/rate violation, containment in the active tube 1.0, the speed
  and nominal-box preconditions on every tube step;
- the current error: across a cross current the estimate the controllers use (with the water track)
  stays within the error the synthesis covers on every tube step; without the water track it does
  not (negative control).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from scipy.linalg import expm

from auv_drake.compare import resolve_synthesis
from auv_drake.control.config import ControllersConfig
from auv_drake.control.tube.channel_ocp import ChannelOcp
from auv_drake.control.tube.ocp.bounds import NominalBox, rate_floor
from auv_drake.control.tube.tube_controller import TubeController
from auv_drake.metrics import compute_metrics
from auv_drake.metrics_signals import water_relative_velocity
from auv_drake.model.channels import channel_model
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import load_scenario
from auv_drake.simulation import simulate

VEHICLE = load_vehicle()
T = 0.05


@pytest.fixture(scope="module")
def certified():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return resolve_synthesis(load_scenario("paper-certified"))


def _error_step(tube, x_bar: np.ndarray, speed: float, z0: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``z(T)`` of the linearised error dynamics at ``x̄`` and ``speed`` with the feedback ``K z_0``
    held over the period and the disturbance ``M⁻¹ F ω`` (ω ∈ [−1, 1]^m) constant."""
    model = channel_model(VEHICLE, tube.channel, speed)
    n = z0.size
    A = model.jacobian(x_bar)
    B = model.B.reshape(n, 1)
    K = np.asarray(tube.K, float).reshape(1, n)
    w = model.mass_inverse @ (tube.disturbance_matrix() @ omega)
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = A
    aug[:n, n] = (B @ K @ z0).ravel() + w
    phi = expm(aug * T)
    return phi[:n, :n] @ z0 + phi[:n, n]


def _shift_check(ocp: ChannelOcp, tube, rng, samples: int) -> tuple[int, int]:
    """``(feasible samples, samples whose shifted plan violates a next-step row)``."""
    n, N = ocp.n, ocp.horizon
    P, gamma = np.asarray(tube.P, float), float(tube.gamma)
    K = np.asarray(tube.K, float).reshape(-1)
    lo, hi = ocp.nominal_box.lower, ocp.nominal_box.upper
    L = np.linalg.cholesky(np.linalg.inv(P / gamma))
    m = tube.disturbance_matrix().shape[1]
    speed_lo, speed_hi = tube.speed_range if tube.channel != "surge" else (0.9, 1.1)
    feasible = bad = 0
    for _ in range(samples):
        x0 = rng.uniform(lo, hi) if tube.channel != "surge" else rng.uniform(0.95, 1.1, 1)
        s0 = float(rng.uniform(0.0, 0.9))
        direction = rng.normal(size=n)
        z0 = L @ (direction / np.linalg.norm(direction)) * s0
        u_lim = float(ocp.nominal_box.input_max)
        u_prev = float(rng.uniform(-0.7, 0.7) * u_lim)
        x_d = rng.uniform(lo, hi) if tube.channel != "surge" else rng.uniform(0.9, 1.12, 1)
        speed = float(rng.uniform(speed_lo, speed_hi))
        tau_prev = u_prev + float(K @ z0) + float(rng.uniform(-0.5, 0.5)) * ocp.base_bounds[3]
        ocp.reset(x0, u_prev)
        sol = None
        for it in range(6):  # converge the linearisation (SQP) so the shifted plan is exact
            sol = ocp.solve(x0, u_prev, x_d, speed, None, "flexible", s0, shift=it == 0,
                            feedback=float(K @ z0), applied_prev=tau_prev)
            if not sol.success:
                break
        if not sol.success or sol.slack > 1e-9:
            continue
        feasible += 1
        omega = rng.choice([-1.0, 1.0], size=m) if rng.uniform() < 0.7 else rng.uniform(-1, 1, m)
        z1 = _error_step(tube, x0, speed, z0, omega)
        s1 = float(np.sqrt(max(z1 @ P @ z1, 0.0) / gamma))
        tau0 = sol.u0 + float(K @ z0)
        # next step, from x̄_1 with the measured level s1: the rows of the new flexible QP
        plan_x, plan_u = sol.plan_x.copy(), sol.plan_u.copy()
        ocp.plan = (plan_x, plan_u)
        ocp.solve(plan_x[1], plan_u[0], x_d, speed, None, "flexible", s1, feedback=float(K @ z1), applied_prev=tau0)
        cand = np.r_[np.diff(plan_u[1:], prepend=plan_u[0]), 0.0]  # Δ of ū_1 … ū_{N−1}, then hold
        lay = ocp.layout
        z = np.r_[cand, 1e3]  # σ free: the terminal constraint is soft
        r = lay.A @ z
        viol = np.maximum(lay.lo - r, r - lay.hi) / lay.scale
        rows = np.r_[np.arange(lay.states.start, lay.states.start + n * (N - 1)),  # states k = 1 … N−1
                     np.arange(lay.inputs.start, lay.inputs.stop - 1),          # inputs k = 0 … N−2
                     np.arange(lay.rates.start, lay.rates.stop - 1)]            # rates k = 0 … N−2
        bad += bool(np.max(viol[rows]) > 1e-6)  # scaled rows; the SQP leaves residuals near 1e-7
    return feasible, bad


@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
@pytest.mark.slow
def test_flexible_ocp_is_recursively_feasible_under_the_certified_disturbance(certified, name):
    """From a feasible flexible QP (terminal constraint met, ``z_0 ∈ s_0 Ω``), after one period of
    the linearised error dynamics under a disturbance in the certified set (vertices and interior),
    the shifted plan meets every next-step row it covers: the stage-0 rows on the actual input
    ``ū_1 + K z_1`` (rate against ``τ_0``), the flexible input and rate rows of stages 1 … N−2 from
    the measured level ``s_1``, the state rows of stages 1 … N−1 (the appended stage is the terminal
    set's, shown by simulation in ``tests/test_synthesis.py``). The negative control of the rate
    rows is :func:`test_rate_floor_bounds_the_feedback_change_measured_on_the_error_dynamics`."""
    _, synthesis = certified
    tube = synthesis.channel(name)
    cfg = getattr(ControllersConfig(), name)
    ocp = ChannelOcp(name, VEHICLE, tube, cfg, T)
    assert 0.0 < ocp.rate_floor < tube.sample_error
    rng = np.random.default_rng({"surge": 11, "heading": 12, "depth": 13}[name])
    feasible, bad = _shift_check(ocp, tube, rng, samples=300)
    assert feasible >= 100, feasible
    # measured: 0 of 295 (surge), 262 (heading), 278 (depth); the largest excess of any sample over
    # a row is 1.1e-7 of the row's scale (the linearisation residual of the SQP-converged plan)
    assert bad == 0, f"{bad} of {feasible} shifted plans infeasible"


@pytest.mark.slow
def test_rate_floor_bounds_the_feedback_change_measured_on_the_error_dynamics(certified):
    """``|K (z_1 − z_0)| ≤ ē₀ + (ē − ē₀) s`` for ``z_0`` on the boundary of ``sΩ`` and disturbance
    vertices (2000 samples per channel); the table's ``ē s`` alone is exceeded at small ``s``."""
    _, synthesis = certified
    rng = np.random.default_rng(3)
    for name in ("surge", "heading", "depth"):
        tube = synthesis.channel(name)
        model = channel_model(VEHICLE, name, 1.0)
        e0, ebar = rate_floor(tube, model, T), float(tube.sample_error)
        box = NominalBox.of(tube, model.n)
        L = np.linalg.cholesky(np.linalg.inv(np.asarray(tube.P, float) / float(tube.gamma)))
        K = np.asarray(tube.K, float).reshape(-1)
        worst_ratio, under = 0.0, 0
        for _ in range(2000):
            s = float(rng.uniform(0.0, 1.0))
            d = rng.normal(size=model.n)
            z0 = L @ (d / np.linalg.norm(d)) * s
            x_bar = rng.uniform(box.lower, box.upper)
            speed = float(rng.uniform(*tube.speed_range)) if name != "surge" else float(x_bar[0])
            omega = rng.choice([-1.0, 1.0], size=tube.disturbance_matrix().shape[1])
            change = abs(float(K @ (_error_step(tube, x_bar, speed, z0, omega) - z0)))
            worst_ratio = max(worst_ratio, change / (e0 + (ebar - e0) * s))
            under += change > ebar * s
        assert worst_ratio <= 1.0, (name, worst_ratio)
        assert under > 0, name  # ē s alone under-bounds it


def test_flexible_rows_stay_inside_the_nominal_box(certified):
    """Flexible state rows lie inside the box the mismatch bound covers at every ``s_0``; eq. (38)
    as written (no box) leaves it — the negative control of the box check."""
    _, synthesis = certified
    for name in ("surge", "heading", "depth"):
        tube = synthesis.channel(name)
        cfg = getattr(ControllersConfig(), name)
        ocp = ChannelOcp(name, VEHICLE, tube, cfg, T)
        paper = ChannelOcp(name, VEHICLE, tube, cfg, T, nominal_box=NominalBox.unbounded(ocp.n), rate_floor=0.0)
        box = NominalBox.of(tube, ocp.n)
        left = False
        for s0 in (0.0, 0.1, 0.5, 0.9):
            x_lo, x_hi, u_max, _, _ = ocp.bounds("flexible", s0)
            assert np.all(x_lo[1:] >= box.lower - 1e-15) and np.all(x_hi[1:] <= box.upper + 1e-15)
            assert np.all(u_max <= box.input_max + 1e-12)
            p_lo, p_hi, _, _, _ = paper.bounds("flexible", s0)
            left |= bool(np.any(p_lo[1:] < box.lower - 1e-12) or np.any(p_hi[1:] > box.upper + 1e-12))
        assert left, name


def test_speed_window_and_a_range_narrower_than_the_surge_tube_is_refused(certified):
    scenario, synthesis = certified
    ctl = TubeController(VEHICLE, synthesis, scenario.controllers, T, scenario.actuators.magnitude(),
                         scenario.actuators.rate_per_step())
    lo, hi = ctl.speed_window
    h = float(np.sqrt(synthesis.surge.gamma * np.linalg.inv(synthesis.surge.P)[0, 0]))
    assert lo == pytest.approx(synthesis.heading.speed_range[0] + h)
    assert hi == pytest.approx(synthesis.heading.speed_range[1] - h)
    x_lo, x_hi, _, _, _ = ctl.ocps["surge"].bounds("rigid")
    assert np.all(x_lo[1:] >= lo - 1e-12) and np.all(x_hi[1:] <= hi + 1e-12)
    narrow = {c: synthesis.channel(c) for c in ("surge", "heading", "depth")}
    for c in ("heading", "depth"):
        narrow[c] = dataclasses.replace(narrow[c], speed_range=(1.0, 1.0 + 1.5 * h))
    with pytest.raises(ValueError, match="surge speed window empty"):
        TubeController(VEHICLE, narrow, scenario.controllers, T, scenario.actuators.magnitude(),
                       scenario.actuators.rate_per_step())


# ---------------------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def lawnmower_run():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenario, synthesis = resolve_synthesis(load_scenario("lawnmower"))
        log = simulate(scenario, "atmpc", 300.0, synthesis=synthesis)
        metrics = compute_metrics(log, scenario, synthesis)
    return scenario, synthesis, log, metrics


@pytest.mark.slow
def test_lawnmower_switches_rigid_and_flexible_and_keeps_the_guarantees(lawnmower_run):
    """300 s of ``lawnmower`` with ``atmpc``: the trigger switches ≥ 10 times each way, and on every
    tube step (so across every switch): no state, input or rate violation, the error inside the
    active tube (containment 1.0), no fallback, the measured speed inside the heading/depth speed
    range, the nominal inside its box."""
    scenario, synthesis, log, metrics = lawnmower_run
    trigger = metrics["trigger"]
    assert trigger["switches_to_rigid"] >= 10 and trigger["switches_to_adaptive"] >= 10, trigger
    assert metrics["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
    assert all(v == 1.0 for v in metrics["tube_containment"].values()), metrics["tube_containment"]
    assert metrics["fallbacks"] == 0
    mode = log.signals["mode"][:, 0].round().astype(int)
    tube = mode > 0
    speed = water_relative_velocity(log, scenario)[tube, 0]
    lo = max(synthesis.channel(c).speed_range[0] for c in ("heading", "depth"))
    hi = min(synthesis.channel(c).speed_range[1] for c in ("heading", "depth"))
    assert np.all((speed >= lo) & (speed <= hi)), (speed.min(), speed.max())
    nominal = log.signals["nominal_velocity"][tube]
    for name, rows in {"surge": [0], "heading": [1, 4], "depth": [2, 3]}.items():
        box = NominalBox.of(synthesis.channel(name), len(rows))
        assert np.all(nominal[:, rows] >= box.lower - 1e-9) and np.all(nominal[:, rows] <= box.upper + 1e-9), name


@pytest.mark.slow
def test_lawnmower_speed_precondition_fails_without_the_speed_hold():
    """Negative control: with the scenario's default speed range (0.96–1.16 m/s, which the 0.8 m/s
    legs leave) and the speed hold off, the measured speed leaves the range in tube mode."""
    scenario = load_scenario("lawnmower")
    scenario = scenario.replace(
        synthesis=dataclasses.replace(scenario.synthesis, speed_min=0.96, speed_max=1.16, surge_need_speed=(0.9, 1.12)),
        controllers=dataclasses.replace(scenario.controllers, hold_speed_range=False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenario, synthesis = resolve_synthesis(scenario)
        # and the synthesis' own surge box (which includes the speed window) withdrawn
        surge = dataclasses.replace(synthesis.surge, nominal_box_lower=np.zeros(0), nominal_box_upper=np.zeros(0))
        synthesis = dataclasses.replace(synthesis, surge=surge)
        log = simulate(scenario, "atmpc", 40.0, synthesis=synthesis)
        metrics = compute_metrics(log, scenario, synthesis)
    assert metrics["certificate"]["preconditions"]["speed_range"] < 0.9


@pytest.mark.parametrize("water_track, holds", [(True, True), (False, False)])
def test_cross_current_estimate_error_stays_in_the_covered_bound(water_track, holds):
    """``line-cross-current`` with ``atmpc`` for 25 s (the tube engages at ≈ 13 s): with the DVL
    water track the estimate the controllers use stays within the covered 1 mm/s in every body
    component on every tube step (largest 0.78 mm/s along the body). Negative control: the same
    certificate run with the estimator deprived of its water track: the along-body current is no
    longer observed on the straight line and the cross-body error (0.017 m/s while the vehicle turns
    to its crab angle) breaks the precondition."""
    scenario = load_scenario("line-cross-current")
    covered = scenario.synthesis.current_estimate_error_m_s
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenario, synthesis = resolve_synthesis(scenario)
        run = scenario.replace(estimator=dataclasses.replace(scenario.estimator, water_track=water_track))
        log = simulate(run, "atmpc", 25.0, synthesis=synthesis)
        metrics = compute_metrics(log, run, synthesis)
    cert = metrics["certificate"]
    assert cert["tube_steps"] > 150  # the tube engages once the speed is in the certified range (≈ 13 s)
    assert cert["current_error_bound_m_s"] == pytest.approx([covered, covered])
    if holds:
        assert cert["preconditions"]["current_error"] == 1.0, cert["current_error_max_m_s"]
        assert metrics["constraint_violations"] == {"state": 0, "input": 0, "rate": 0}
    else:
        assert cert["preconditions"]["current_error"] < 1.0
