"""Channel OCPs (paper eqs. 14 and 38): the fast flexible-tube QP against eq. (38), modes, fallback, solvers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.solvers import OsqpSolver

from auv_drake.bench.flexible_nlp import FlexibleTubeNlp
from auv_drake.bench.stand_in import CHANNEL_BOXES, stand_in_tube
from auv_drake.control.config import ControllersConfig, SolverConfig
from auv_drake.control.tube.channel_ocp import ChannelOcp, flexible_levels
from auv_drake.control.tube.ocp.bounds import NominalBox
from auv_drake.model.vehicle import load_vehicle

T = 0.05
LIMITS = {"surge": (15.0, 2.0), "heading": (np.deg2rad(20), np.deg2rad(5)),
          "depth": (np.deg2rad(14), np.deg2rad(5))}
VEHICLE = load_vehicle()


FRACTION = {"surge": 0.3, "heading": 0.1, "depth": 0.2}  # made-up tubes that leave room to control


def _tube(name, fraction=None, **kw):
    cfg = getattr(ControllersConfig(), name)
    fraction = FRACTION[name] if fraction is None else fraction
    table = dict(rho=0.9, c_w=0.1, c_delta_u=1.0, a=(0.1, 0.05, 0.02))
    table.update(kw)
    return stand_in_tube(VEHICLE, name, T, *LIMITS[name], fraction=fraction, Q=cfg.Q,
                         R=cfg.R_increment, **table)


def _ocp(name, tube=None, primary="clarabel", fallback="osqp", paper_rows=False):
    """The channel OCP; ``paper_rows``: eq. (38) as the paper writes it (no nominal box, no ``ē₀``),
    the form :class:`FlexibleTubeNlp` states."""
    cfg = getattr(ControllersConfig(), name)
    cfg = dataclasses.replace(cfg, solver=SolverConfig(primary=primary, fallback=fallback))
    extra = {"nominal_box": NominalBox.unbounded(len(CHANNEL_BOXES[name][0])), "rate_floor": 0.0} if paper_rows else {}
    return ChannelOcp(name, VEHICLE, tube or _tube(name), cfg, T, **extra)


def _random_problem(rng, name, ocp, s0):
    lo, hi = (np.array(b) for b in CHANNEL_BOXES[name])
    c = np.asarray(ocp.tube.tube_table.row_coefficients)
    n = lo.size
    margin = c[:n] * s0
    if name == "surge":
        x0 = rng.uniform(0.85, 1.1, size=1)
        x_d = rng.uniform(0.8, 1.15, size=1)
        u_prev = rng.uniform(-2.0, 5.0)
    else:
        x0 = rng.uniform(lo + margin, hi - margin) * 0.8
        x_d = rng.uniform(lo, hi) * 0.9
        u_prev = rng.uniform(-1.0, 1.0) * 0.5 * (LIMITS[name][0] - c[n] * s0)
    speed = rng.uniform(0.9, 1.15)
    known = rng.normal(0.0, 0.002, size=n)
    return x0, u_prev, x_d, speed, known


def _assert_flexible_equivalence(name, ocp, nlp, rng, count, max_tries, alternate_zero):
    """Fast flexible QP vs eq. (38) as written on ``count`` feasible random states: same first input
    (1e-5 of the input range) and same tube (1e-5)."""
    feasible = tried = 0
    while feasible < count:
        tried += 1
        if max_tries is not None:
            assert tried < max_tries
        s0 = 0.0 if alternate_zero and tried % 2 else float(rng.uniform(0.0, 1.0))
        x0, u_prev, x_d, speed, known = _random_problem(rng, name, ocp, s0)
        ocp.reset(x0, u_prev)
        qp = ocp.solve(x0, u_prev, x_d, speed, known, mode="flexible", s0=s0)
        if not qp.success:
            continue
        feasible += 1
        ref = nlp.solve(s0)
        assert ref["success"]
        assert abs(ref["u0"] - qp.u0) <= 1e-5 * max(1.0, LIMITS[name][0])
        assert np.allclose(ref["s"], qp.s, atol=1e-5)


@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
def test_fast_flexible_qp_equals_eq38(name):
    """The flexible tube as a QP: same first input (1e-5) and tube on ≥ 100 feasible states."""
    rng = np.random.default_rng({"surge": 1, "heading": 2, "depth": 3}[name])
    ocp = _ocp(name, paper_rows=True)
    nlp = FlexibleTubeNlp(ocp)
    table = ocp.tube.tube_table
    feasible = tried = active = 0
    worst_u = worst_s = 0.0
    while feasible < 100:
        tried += 1
        assert tried < 400, "too few feasible random problems"
        s0 = 0.0 if tried % 2 else float(rng.uniform(0.0, 1.0))
        x0, u_prev, x_d, speed, known = _random_problem(rng, name, ocp, s0)
        ocp.reset(x0, u_prev)
        qp = ocp.solve(x0, u_prev, x_d, speed, known, mode="flexible", s0=s0)
        if not qp.success:
            continue
        feasible += 1
        ref = nlp.solve(s0)
        assert ref["success"]
        worst_u = max(worst_u, abs(ref["u0"] - qp.u0))
        assert abs(ref["u0"] - qp.u0) <= 1e-5 * max(1.0, LIMITS[name][0]), (ref["u0"], qp.u0)
        # the tube of (38) is the smallest one, which is what the fast QP tightens with
        expected = flexible_levels(table, s0, ocp.horizon)
        worst_s = max(worst_s, float(np.max(np.abs(ref["s"] - expected))))
        assert np.allclose(ref["s"], expected, atol=1e-5), (ref["s"], expected)
        assert np.allclose(qp.s, expected, atol=1e-12)
        # count problems where a tightened row is active (the test is not vacuous)
        x_lo, x_hi, u_max, du_max, _ = ocp.bounds("flexible", s0)
        u = qp.plan_u
        active += bool(np.any(np.abs(u) >= u_max - 1e-6) or np.any(np.abs(np.diff(np.r_[u_prev, u]))
                                                                    >= du_max - 1e-6)
                       or np.any(qp.plan_x[1:] >= x_hi[1:] - 1e-6) or np.any(qp.plan_x[1:] <= x_lo[1:] + 1e-6))
    assert active >= 20, f"only {active} problems with an active tightened row"
    print(f"{name}: {feasible}/{tried} feasible, {active} with active tightened rows, "
          f"max |u0 diff| {worst_u:.2e}, max |s diff| {worst_s:.2e}")


@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
def test_modes_respect_their_bounds_and_solvers_agree(name):
    rng = np.random.default_rng(7)
    ocp_c = _ocp(name, primary="clarabel", fallback="none")
    ocp_o = _ocp(name, primary="osqp", fallback="none")
    ocp_o.solvers.osqp_options.SetOption(OsqpSolver().solver_id(), "max_iter", 20000)
    for mode in ("startup", "rigid", "flexible"):
        for _ in range(5):
            x0, u_prev, x_d, speed, known = _random_problem(rng, name, ocp_c, 1.0)
            ocp_c.reset(x0, u_prev)
            ocp_o.reset(x0, u_prev)
            a = ocp_c.solve(x0, u_prev, x_d, speed, known, mode)
            b = ocp_o.solve(x0, u_prev, x_d, speed, known, mode)
            if not a.success:
                continue
            x_lo, x_hi, u_max, du_max, _ = ocp_c.bounds(mode)
            tol = 1e-6
            assert np.all(a.plan_x[1:] <= x_hi[1:] + tol) and np.all(a.plan_x[1:] >= x_lo[1:] - tol)
            assert np.all(np.abs(a.plan_u) <= u_max + tol * max(1.0, u_max[0]))
            assert np.all(np.abs(np.diff(np.r_[u_prev, a.plan_u])) <= du_max + tol * max(1.0, du_max[0]))
            if b.success:
                assert abs(a.u0 - b.u0) <= 1e-3 * LIMITS[name][1], (mode, a.u0, b.u0)


def test_rigid_is_tighter_than_nominal_and_flexible_between():
    ocp = _ocp("heading")
    nom, rig, flex = (ocp.bounds(m) for m in ("startup", "rigid", "flexible"))
    assert np.all(rig[1] <= nom[1]) and np.all(rig[2] < nom[2])
    assert np.all(flex[1] <= nom[1] + 1e-15) and np.all(flex[2] <= nom[2])
    # the nominal box the mismatch bound covers (here the rigid box) bounds the flexible rows too
    assert np.all(flex[1][1:] <= rig[1][1:] + 1e-15) and np.all(flex[0][1:] >= rig[0][1:] - 1e-15)
    assert np.all(flex[2] <= rig[2] + 1e-15)
    paper = _ocp("heading", paper_rows=True)
    p_flex = paper.bounds("flexible")
    assert np.all(p_flex[1][0] == nom[1][0])  # eq. (38) as written, s_0 = 0: stage 0 not tightened
    assert np.any(p_flex[1][1:] > rig[1][1:])  # … and its state rows leave the covered box


def test_soft_terminal_keeps_surge_feasible_from_startup():
    """From 0.1 m/s towards 1.1 m/s the terminal set is out of reach: the slack takes it."""
    ocp = _ocp("surge", tube=_tube("surge", fraction=0.0))
    x, u = np.array([0.1]), 0.0
    sol = ocp.solve(x, u, np.array([1.1]), 1.0, None, "startup")
    assert sol.success and sol.slack > 0.0
    assert sol.u0 == pytest.approx(2.0, abs=1e-6)  # full rate: the weights do not hold thrust back


def test_nominal_ocp_from_a_measured_state_above_the_box_stays_feasible_and_decelerates():
    """Campaign finding (seed 7, runs 31/43/59, δ_CD ≈ −0.3): the measured surge speed overshoots
    the 1.2 m/s box during start-up. With hard box rows the nominal OCP was infeasible, the shifted
    plan held 2.4 N and the vehicle kept accelerating to 1.4 m/s. The relaxed bounds keep it
    feasible and the plan brings the speed back down."""
    ocp = _ocp("surge", tube=_tube("surge", fraction=0.0))
    sol = ocp.solve(np.array([1.3]), 2.4, np.array([1.1]), 1.0, None, "startup")
    assert sol.success and ocp.fallbacks == 0
    assert sol.u0 < 2.4  # thrust reduced
    assert sol.plan_x[-1, 0] < 1.3 and np.all(np.diff(sol.plan_x[:, 0]) <= 1e-12)
    x_lo, x_hi, *_ = ocp.bounds("startup", 0.0, np.array([1.3]))
    assert x_hi.max() > 1.3 and np.all(ocp.bounds("startup", 0.0, np.array([1.0]))[1] == 1.2)  # box back


def test_infeasible_problem_falls_back_to_shifted_plan():
    ocp = _ocp("heading")
    x0 = np.zeros(2)
    ok = ocp.solve(x0, 0.0, np.array([-0.02, 0.05]), 1.0, None, "rigid")
    assert ok.success
    plan = ok.plan_u.copy()
    bad = ocp.solve(np.array([0.3, 0.5]), ok.u0, np.zeros(2), 1.0, None, "rigid")  # far outside the box
    assert not bad.success
    assert ocp.fallbacks == 1 and ocp.qp_failures == 1
    assert bad.u0 == pytest.approx(plan[1])
    assert np.allclose(bad.plan_u[:-1], plan[1:])


def test_memory_roundtrip_gives_identical_step():
    a = _ocp("depth")
    x0 = np.array([0.005, 0.01])
    a.solve(x0, 0.01, np.array([0.0, 0.02]), 1.0, None, "flexible")
    b = _ocp("depth")
    b.set_memory(a.get_memory())
    sa = a.solve(x0, 0.01, np.array([0.0, 0.03]), 1.05, None, "flexible")
    sb = b.solve(x0, 0.01, np.array([0.0, 0.03]), 1.05, None, "flexible")
    assert sa.u0 == sb.u0
    assert a.memory_size == a.get_memory().size


def test_prediction_model_matches_nonlinear_channel_over_one_step():
    """The batched third-order ZOH of the linearised model against an RK4 of the nonlinear model."""
    from auv_drake.model.channels import channel_model
    from auv_drake.model.discretization import discretize

    ocp = _ocp("heading")
    rng = np.random.default_rng(3)
    x = rng.uniform(-0.04, 0.04, size=(ocp.horizon, 2))
    u = rng.uniform(-0.2, 0.2, size=ocp.horizon)
    speeds = rng.uniform(0.9, 1.15, size=ocp.horizon)
    known = np.array([0.001, -0.002])
    lin = ocp.linearise(x, u, speeds, known)
    for k in range(ocp.horizon):
        model = channel_model(VEHICLE, "heading", speeds[k])

        def f(y, k=k, model=model):
            return model.f(y, u[k], 0.0, known)

        y, h = x[k].copy(), T / 20
        for _ in range(20):
            k1 = f(y)
            k2 = f(y + h / 2 * k1)
            k3 = f(y + h / 2 * k2)
            k4 = f(y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        pred = lin.A[k] @ x[k] + lin.B[k] * u[k] + lin.c[k]
        # against the exact ZOH (one expm) of the same affine model: the Taylor series error
        A_d, B_d, c_d = discretize(model, x[k], u[k], T, known)
        assert np.allclose(lin.A[k], A_d, atol=1e-7) and np.allclose(lin.B[k], B_d[:, 0], atol=1e-8)
        assert np.allclose(pred, A_d @ x[k] + B_d[:, 0] * u[k] + c_d, atol=1e-9)
        # against the nonlinear model: exact up to the curvature of g over one step,
        # ≈ T²/2 ‖∂²g‖ |ẋ| |Δx| with |ẋ| ≲ 0.3, |Δx| ≲ T|ẋ|, ‖∂²g‖ ≲ 2|Y_vv|/m_y ≈ 4
        assert np.allclose(pred, y, atol=T**2 / 2 * 4 * 0.3 * T * 0.3, rtol=0), (pred - y)


@pytest.fixture(scope="module")
def synthesised():
    import warnings

    from auv_drake.scenario import load_scenario
    from auv_drake.synthesis.synthesize import synthesize

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return synthesize(load_scenario("paper"), use_cache=False)  # fresh: no stale cache entry


@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
def test_fast_flexible_qp_equals_eq38_on_synthesised_tubes(name, synthesised):
    """The same equivalence on the tubes of the synthesis of the paper scenario (certified table)."""
    tube = synthesised.channel(name)
    assert np.allclose(flexible_levels(tube.tube_table, 0.0, len(tube.tube_table.s) - 1), tube.tube_table.s)
    ocp = _ocp(name, tube=tube, paper_rows=True)
    nlp = FlexibleTubeNlp(ocp)
    _assert_flexible_equivalence(name, ocp, nlp, np.random.default_rng(17), count=40, max_tries=300,
                                 alternate_zero=True)


@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
def test_eq38_polynomial_form_with_ipopt_agrees(name):
    """Eq. (39) as the literal polynomial inequality (IPOPT) on 20 states per channel."""
    ocp = _ocp(name, paper_rows=True)
    nlp = FlexibleTubeNlp(ocp, method="ipopt")
    _assert_flexible_equivalence(name, ocp, nlp, np.random.default_rng(5), count=20, max_tries=None,
                                 alternate_zero=False)


@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
def test_condensed_prediction_equals_the_stage_recursion(name):
    """``E = [x_free | G]`` of the triangular solve against ``x̄_{k+1} = A_k x̄_k + B_k ū_k + c_k``
    stepped stage by stage for random increments (eq. 15)."""
    ocp = _ocp(name)
    n, N = ocp.n, ocp.horizon
    rng = np.random.default_rng(5)
    x = rng.uniform(-0.05, 0.05, (N, n)) + (1.0 if name == "surge" else 0.0)
    speeds = rng.uniform(0.9, 1.2, N)
    known = rng.normal(0.0, 0.01, n)
    lin = ocp.linearise(x, np.zeros(N), speeds, known)
    x0, u_prev = x[0], float(rng.uniform(-0.1, 0.1))
    E = ocp.condenser.condense(ocp.condenser.linearise_along(x0, x[1:], speeds, known), x0, u_prev)
    for _ in range(3):
        dv = rng.uniform(-0.05, 0.05, N)
        u = u_prev + np.cumsum(dv)
        state, expected = x0, []
        for k in range(N):
            state = lin.A[k] @ state + lin.B[k] * u[k] + lin.c[k]
            expected.append(state)
        predicted = (E[:, 0] + E[:, 1:] @ dv).reshape(N, n)
        assert np.allclose(predicted, np.array(expected), rtol=1e-12, atol=1e-13)


def test_flexible_bounds_from_levels_equal_the_reference_build():
    """The one-product flexible bounds equal ``_build`` of the tightening ``c s_k`` exactly."""
    for name, paper_rows in ((n, p) for n in ("surge", "heading", "depth") for p in (False, True)):
        flexible = _ocp(name, paper_rows=paper_rows).mode_bounds["flexible"]
        for s0 in (0.05, 0.4, 1.3):
            s = flexible.levels(s0)
            fast = flexible(s0)
            ref = flexible._build(s, s[:, None] * flexible.row_coefficients[None, :])
            for a, b in zip(fast.as_tuple(), ref.as_tuple()):
                assert np.array_equal(a, b)
            assert fast.feasible == ref.feasible


@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
def test_rigid_retry_answers_a_flexible_qp_with_empty_bounds(name):
    """From an ``s_0`` past the last level with a non-empty flexible set (eqs. 38–39) the flexible QP
    fails; with ``rigid_retry`` the same call is answered by the rigid OCP (eq. 14): the same plan
    as a rigid solve from the same memory, counted as a retry and not as a fallback."""
    ocp, rigid = _ocp(name), _ocp(name)
    s0 = next(s for s in np.linspace(0.0, 50.0, 1001) if not ocp.mode_bounds["flexible"](s).feasible)
    x0 = np.array([1.0]) if name == "surge" else np.zeros(2)
    u_prev = 0.0
    for o in (ocp, rigid):
        o.reset(x0, u_prev)
    plain = ocp.solve(x0, u_prev, x0, 1.0, mode="flexible", s0=s0)
    assert not plain.success and plain.mode == "flexible" and ocp.fallbacks == 1 and ocp.rigid_retries == 0
    ocp.reset(x0, u_prev)
    retried = ocp.solve(x0, u_prev, x0, 1.0, mode="flexible", s0=s0, rigid_retry=True)
    expected = rigid.solve(x0, u_prev, x0, 1.0, mode="rigid")
    assert retried.success and retried.mode == "rigid" and ocp.rigid_retries == 1 and ocp.fallbacks == 1
    assert retried.u0 == expected.u0 and np.array_equal(retried.plan_x, expected.plan_x)
    assert np.array_equal(retried.s, expected.s)


@pytest.mark.parametrize("name", ["heading", "depth"])
def test_relaxed_input_rows_answer_a_feedback_jump_beyond_the_rate_limit(name):
    """A feedback ``K z`` that jumps by ten rate limits in one step (measurement noise in ``z``)
    makes the stage-0 rows on the actual input infeasible (``|ū_0 + K z − τ_{k−1}| ≤ Δu_max`` needs
    ``ū_0`` outside its bound); the QP is then solved with the nominal's own stage-0 rows: the plan
    of a solve without ``applied_prev``, counted in ``input_rows_relaxed`` and not as a fallback.
    With ``relax_input_rows`` off the same call is a fallback (the negative control)."""
    ocp, plain = _ocp(name), _ocp(name)
    cfg = dataclasses.replace(getattr(ControllersConfig(), name), relax_input_rows=False)
    strict = ChannelOcp(name, VEHICLE, _tube(name), cfg, T)
    x0, u_prev = np.zeros(2), 0.0
    jump = 10.0 * LIMITS[name][1]
    for o in (ocp, plain, strict):
        o.reset(x0, u_prev)
    refused = strict.solve(x0, u_prev, x0, 1.0, mode="rigid", feedback=jump, applied_prev=0.0)
    assert not refused.success and strict.fallbacks == 1 and strict.input_rows_relaxed == 0
    relaxed = ocp.solve(x0, u_prev, x0, 1.0, mode="rigid", feedback=jump, applied_prev=0.0)
    expected = plain.solve(x0, u_prev, x0, 1.0, mode="rigid")
    assert relaxed.success and relaxed.input_rows_relaxed and ocp.input_rows_relaxed == 1 and ocp.fallbacks == 0
    assert relaxed.u0 == expected.u0 and np.array_equal(relaxed.plan_x, expected.plan_x)
    assert not expected.input_rows_relaxed and plain.input_rows_relaxed == 0
