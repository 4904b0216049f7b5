"""Tube controller core (paper Algorithm 2) and a short closed loop of LMPC → trigger → tube MPC."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auv_drake.bench.stand_in import stand_in_tube
from auv_drake.control.guidance.lmpc import LmpcGuidance
from auv_drake.control.tube.trigger import EventTrigger, TubeMode
from auv_drake.control.tube.tube_controller import TubeController
from auv_drake.model.disturbance import sinusoidal_disturbance
from auv_drake.model.dynamics import state_derivative, wrap_angle
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import load_scenario, make_path_shape

SCENARIO = load_scenario("paper")
VEHICLE = load_vehicle()
T = SCENARIO.simulation.control_period_s
MAG = SCENARIO.actuators.magnitude()
RATE = SCENARIO.actuators.rate_per_step()
FRACTION = {"surge": 0.1, "heading": 0.05, "depth": 0.1}
# made-up certified speed range: wide enough that the surge window (range minus the surge tube,
# 0.06 m/s here) lets the vehicle catch up the start-up lag on the paper path (speed up to 1.118 m/s)
SPEED_RANGE = (0.9, 1.25)


def _tubes(fraction=None):
    cc = SCENARIO.controllers
    fr = FRACTION if fraction is None else fraction
    return {c: stand_in_tube(VEHICLE, c, T, MAG[i], RATE[i], fraction=fr[c], Q=getattr(cc, c).Q,
                             R=getattr(cc, c).R_increment, rho=0.96, c_w=0.04, c_delta_u=1.0,
                             a=(0.01, 0.005, 0.001), speed_range=SPEED_RANGE)
            for i, c in enumerate(("surge", "heading", "depth"))}


def _controller(variant="tube", tubes=None, relax_input_rows=True):
    controllers = SCENARIO.controllers
    if not relax_input_rows:
        strict = {c: dataclasses.replace(getattr(controllers, c), relax_input_rows=False)
                  for c in ("surge", "heading", "depth")}
        controllers = dataclasses.replace(controllers, **strict)
    return TubeController(VEHICLE, tubes or _tubes(), controllers, T, MAG, RATE, variant)


def _state(u=1.0, v=0.0, w=0.0, q=0.0, r=0.0):
    return np.array([0, 0, 0, 0, 0, u, v, w, q, r], dtype=float)


def test_feedback_law_and_nominal_advance():
    ctl = _controller()
    v_d = np.array([1.0, -0.01, 0.0, 0.0, 0.02])
    ctl.step(0.0, _state(), v_d, TubeMode.STARTUP)
    tau0, info0 = ctl.step(T, _state(), v_d, TubeMode.FLEXIBLE)  # engages: x̄ = x
    assert info0.engaged_now and all(info0.success.values())
    nominal = ctl.nominal_states()
    # next step in tube mode from a perturbed measurement: τ = ū_0 + K (x − x̄), x̄ the QP's prediction
    x = _state(u=1.01, v=0.002, w=-0.001, q=0.001, r=0.003)
    predicted = {c: o.last.plan_x[1].copy() for c, o in ctl.ocps.items()}
    for c in nominal:
        assert np.allclose(nominal[c], predicted[c])
    tau, info = ctl.step(2 * T, x, v_d, TubeMode.FLEXIBLE)
    assert not info.engaged_now
    for i, c in enumerate(("surge", "heading", "depth")):
        rows = {"surge": [5], "heading": [6, 9], "depth": [7, 8]}[c]
        z = x[rows] - nominal[c]
        expected = info.nominal_input[i] + float(np.asarray(ctl.tubes[c].K).reshape(-1) @ z)
        assert info.tau_unsaturated[i] == pytest.approx(expected)
        assert tau[i] == pytest.approx(np.clip(expected, -MAG[i], MAG[i]))
        assert np.allclose(info.z[c], z)


def test_input_depends_on_the_same_step_measurement():
    """Direct feedthrough: a different measurement at step k changes τ_k (no sample delay)."""
    v_d = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    outs = []
    for r in (0.0, 0.02):
        ctl = _controller("mpc")
        tau, _ = ctl.step(0.0, _state(r=r), v_d)
        outs.append(tau)
    assert abs(outs[0][1] - outs[1][1]) > 1e-4


def test_memory_roundtrip_reproduces_the_step():
    v_d = np.array([1.0, -0.01, 0.0, 0.01, 0.02])
    a = _controller()
    a.step(0.0, _state(), v_d, TubeMode.STARTUP)
    a.step(T, _state(u=1.002), v_d, TubeMode.RIGID)
    b = _controller()
    b.set_memory(a.get_memory())
    assert a.memory_size == a.get_memory().size
    x = _state(u=1.004, r=0.001)
    ta, _ = a.step(2 * T, x, v_d, TubeMode.FLEXIBLE)
    tb, _ = b.step(2 * T, x, v_d, TubeMode.FLEXIBLE)
    assert np.array_equal(ta, tb)


def test_engagement_resets_nominal_to_measurement():
    ctl = _controller()
    v_d = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    ctl.step(0.0, _state(u=0.9), v_d, TubeMode.STARTUP)
    x = _state(u=1.0, v=0.01)
    _, info = ctl.step(T, x, v_d, TubeMode.FLEXIBLE)
    assert info.engaged_now
    assert all(np.allclose(z, 0.0) for z in info.z.values())


def test_engagement_deferred_while_the_surge_window_is_out_of_reach():
    """At 0.95 m/s with no thrust the surge nominal cannot reach the speed window (the range
    0.9–1.25 m/s shrunk by the surge tube's 0.06 m/s) at stage 1: the tube does not engage; without
    the speed hold it does."""
    import dataclasses

    v_d = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    ctl = _controller()
    assert ctl.speed_window == pytest.approx((0.96, 1.19))
    ctl.step(0.0, _state(u=0.8), v_d, TubeMode.STARTUP)
    _, info = ctl.step(T, _state(u=0.95, v=0.01), v_d, TubeMode.FLEXIBLE)
    assert not info.engaged_now and info.mode == TubeMode.STARTUP
    free = TubeController(VEHICLE, _tubes(), dataclasses.replace(SCENARIO.controllers, hold_speed_range=False), T,
                          MAG, RATE, "tube")
    free.step(0.0, _state(u=0.8), v_d, TubeMode.STARTUP)
    _, info = free.step(T, _state(u=0.95, v=0.01), v_d, TubeMode.FLEXIBLE)
    assert info.engaged_now


def _simulate(variant, policy, duration, tubes=None, scale=1.0, trigger=None, log_info=None):
    path = make_path_shape(SCENARIO.reference)
    x = SCENARIO.initial.state()
    lmpc = LmpcGuidance(SCENARIO.guidance, T, lambda t: (lambda p: (p.pose, p.velocity))(path.evaluate(t)),
                        initial_speed=x[5:])
    trig = trigger or EventTrigger(SCENARIO.controllers.trigger_surge_step, (0.9, 1.15), policy)
    ctl = _controller(variant, tubes)
    d = SCENARIO.disturbance
    m_inv = np.linalg.inv(VEHICLE.mass_matrix())
    errors, modes, taus = [], [], []
    for k in range(int(round(duration / T))):
        t = k * T
        v_d = lmpc.step(t, x[:5])
        mode = trig.step(v_d[0], x[5])
        tau, info = ctl.step(t, x, v_d, mode)
        if log_info is not None:
            log_info.append((info, x.copy()))
        h = T / 4
        for j in range(4):
            tt = t + j * h

            def f(tq, xq, tau=tau):
                tau_d = scale * sinusoidal_disturbance(tq, d.amplitude, d.angular_frequency_rad_s, d.phase_rad,
                                                       d.bias, d.scale)
                return state_derivative(VEHICLE, xq, tau, tau_d, SCENARIO.vehicle.delta_cd, None, m_inv)

            k1 = f(tt, x)
            k2 = f(tt + h / 2, x + h / 2 * k1)
            k3 = f(tt + h / 2, x + h / 2 * k2)
            k4 = f(tt + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        e = x[:5] - path.evaluate(t + T).pose
        e[3:] = wrap_angle(e[3:])
        errors.append(e)
        modes.append(int(mode))
        taus.append(tau)
    return np.array(errors), np.array(modes), np.array(taus), ctl


@pytest.mark.parametrize("variant, policy", [("mpc", "startup"), ("tube", "event")])
def test_short_closed_loop_tracks_and_never_falls_back(variant, policy):
    errors, modes, taus, ctl = _simulate(variant, policy, 20.0)
    assert ctl.fallbacks == 0
    assert np.all(np.abs(taus) <= MAG + 1e-9)
    # the stage-0 rows hold the *applied* thrust to its rate limit in every mode (tube: ū_0 + K z)
    assert np.all(np.abs(np.diff(taus[:, 0])) <= RATE[0] + 1e-6)
    late = slice(int(15.0 / T), None)
    assert np.max(np.linalg.norm(errors[late, :3], axis=1)) < 0.6
    assert np.max(np.abs(np.rad2deg(errors[late, 3:]))) < 1.0
    if variant == "tube":
        after = modes[np.argmax(modes > 0):]
        assert np.mean(after == TubeMode.FLEXIBLE) > 0.9  # the flexible tube is the usual mode
        assert (modes == TubeMode.STARTUP).sum() > 0


@pytest.mark.slow
def test_tube_on_synthesised_tubes_at_the_certified_fraction():
    """atmpc on the synthesis of the paper scenario, disturbance scaled to the certified fraction, 30 s:
    no fallback, the error stays in Ω in every tube-mode step, no state/input/rate violation of the
    actual system in tube mode, the adaptive tube is the usual mode."""
    import warnings

    from auv_drake.synthesis.synthesize import synthesize

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesis = synthesize(SCENARIO, use_cache=False)
    trigger = EventTrigger.from_tubes(synthesis, SCENARIO.controllers.trigger_surge_step, "event")
    records = []
    errors, modes, taus, ctl = _simulate("tube", "event", 30.0, tubes=synthesis, scale=synthesis.certified_fraction,
                                         trigger=trigger, log_info=records)
    assert ctl.fallbacks == 0
    applied = np.array([r[0].mode for r in records])
    tube = applied > 0
    # engagement waits for the thrust to come inside its nominal bound and the speed into the surge
    # window (docs/design.md §9): ≈ 11 s of start-up on this path
    assert tube.sum() > 0.6 * len(applied)
    assert np.mean(applied[tube] == TubeMode.FLEXIBLE) > 0.9
    for c in ("surge", "heading", "depth"):
        assert all(r[0].in_tube[c] for r, m in zip(records, tube) if m)
    nu = np.array([r[1][5:] for r in records])[tube]
    assert np.all(nu[:, 0] >= 0.0) and np.all(nu[:, 0] <= 1.2)
    assert np.all(np.abs(nu[:, 1:]) <= np.array([0.06, 0.02, 0.07, 0.11]))
    assert np.all(np.abs(taus[tube]) <= MAG + 1e-12)
    both = tube[1:] & tube[:-1]
    assert np.all(np.abs(np.diff(taus, axis=0))[both] <= RATE * (1 + 1e-9))


def test_nominal_velocity_for_the_lmpc():
    ctl = _controller()
    v_d = np.array([1.0, 0.0, 0.0, 0.0, 0.01])
    x = _state(u=1.0, r=0.002)
    assert np.array_equal(ctl.nominal_velocity(x[5:]), x[5:])  # before the first step: measured
    ctl.step(0.0, x, v_d, TubeMode.STARTUP)
    assert np.array_equal(ctl.nominal_velocity(x[5:]), x[5:])  # start-up: measured
    ctl.step(T, x, v_d, TubeMode.FLEXIBLE)
    nominal = ctl.nominal_states()
    nu_bar = ctl.nominal_velocity(x[5:])
    assert nu_bar[0] == nominal["surge"][0] and np.allclose(nu_bar[[1, 4]], nominal["heading"])
    assert np.allclose(nu_bar[[2, 3]], nominal["depth"])


def test_known_terms_match_the_model_library():
    """The controller's precomputed known terms equal ``channel_known_term`` (the fast path)."""
    from auv_drake.control.tube.tube_controller import KnownTerms
    from auv_drake.model.channels import channel_known_term
    from auv_drake.model.vehicle import load_vehicle

    vehicle = load_vehicle()
    known = KnownTerms(vehicle)
    rng = np.random.default_rng(4)
    for _ in range(20):
        pose = rng.normal(0.0, 0.3, size=5)
        nu = rng.normal(0.0, 0.1, size=5) + np.array([1.0, 0, 0, 0, 0])
        thrust = float(rng.uniform(-15, 15))
        for c in ("surge", "heading", "depth"):
            np.testing.assert_allclose(known.term(c, pose, nu, thrust),
                                       channel_known_term(vehicle, c, pose, nu, thrust), rtol=1e-12, atol=1e-15)


def _engaged_in_flexible_mode(relax_input_rows=True):
    """A tube controller engaged in flexible mode at 1 m/s (``x̄ = x``), and its command."""
    ctl = _controller(relax_input_rows=relax_input_rows)
    v_d = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    ctl.step(0.0, _state(), v_d, TubeMode.STARTUP)
    _, info = ctl.step(T, _state(), v_d, TubeMode.FLEXIBLE)
    assert info.engaged_now and info.mode == TubeMode.FLEXIBLE
    return ctl, v_d


def test_failed_flexible_qp_is_retried_with_the_rigid_tube():
    """A surge error of 0.25 m/s puts the measured level ``s_0 = sqrt(z'Pz/γ)`` past the level from
    which the flexible tube's tightened set is empty (eqs. 38–39): the flexible QP fails, the rigid
    OCP of the same channel (eq. 14) from the same nominal answers, no fallback is counted and the
    channel's active tube is the rigid one at the next step."""
    ctl, v_d = _engaged_in_flexible_mode()
    surge = ctl.ocps["surge"]
    x_bar = ctl.nominal_states()["surge"][0]
    z = 0.25
    s0 = float(np.sqrt(np.asarray(ctl.tubes["surge"].P).item() * z * z / ctl.tubes["surge"].gamma))
    assert not surge.mode_bounds["flexible"](s0).feasible and surge.mode_bounds["rigid"]().feasible
    failures = ctl.qp_failures
    tau, info = ctl.step(2 * T, _state(u=x_bar + z), v_d, TubeMode.FLEXIBLE)
    assert info.mode == TubeMode.FLEXIBLE and info.s0["surge"] == pytest.approx(s0)
    assert info.channel_mode == {"surge": "rigid", "heading": "flexible", "depth": "flexible"}
    assert info.rigid_retries == ("surge",) and all(info.success.values())
    assert ctl.rigid_retries == surge.rigid_retries == 1
    assert ctl.qp_failures == failures + 1 and surge.empty_bounds == 1  # the flexible QP, not the retry
    assert ctl.fallbacks == 0
    assert np.all(np.abs(tau) <= MAG + 1e-12)
    # the next step measures the surge error against the rigid tube (active level 1)
    assert ctl.memory_layout.get(ctl.get_memory(), "active_level")[0] == 1.0


def test_fallback_is_counted_when_the_rigid_retry_fails_too():
    """Negative: a surge error of 2 m/s asks a feedback ``K z`` beyond the thrust limit, so the stage-0
    rows of the applied input are empty in every mode: the flexible QP and its rigid retry fail, the
    shifted plan answers and the fallback is counted (once, besides the retry). With the relaxed
    stage-0 rows off (``relax_input_rows``), which would otherwise answer this step."""
    ctl, v_d = _engaged_in_flexible_mode(relax_input_rows=False)
    x_bar = ctl.nominal_states()["surge"][0]
    tau, info = ctl.step(2 * T, _state(u=x_bar + 2.0), v_d, TubeMode.FLEXIBLE)
    assert not info.success["surge"] and info.channel_mode["surge"] == "rigid" and info.solver["surge"] == "none"
    assert ctl.rigid_retries == 1 and ctl.fallbacks == 1 and ctl.ocps["surge"].fallbacks == 1
    assert ctl.qp_failures == 2  # the flexible QP and the rigid retry
    assert np.all(np.abs(tau) <= MAG + 1e-12)


def test_feedback_beyond_the_input_limits_is_answered_with_the_relaxed_stage0_rows():
    """The same 2 m/s surge error with the default ``relax_input_rows``: after the flexible QP and its
    rigid retry, the rigid QP with the nominal's own stage-0 rows answers (no fallback), and the
    actual thrust ``ū_0 + K z`` is clipped to the magnitude and to the rate limit around the
    previous thrust."""
    ctl, v_d = _engaged_in_flexible_mode()
    x_bar = ctl.nominal_states()["surge"][0]
    tau_prev = ctl.memory_layout.get(ctl.get_memory(), "tau_prev")[0]
    tau, info = ctl.step(2 * T, _state(u=x_bar + 2.0), v_d, TubeMode.FLEXIBLE)
    assert info.success["surge"] and info.channel_mode["surge"] == "rigid"
    assert ctl.fallbacks == 0 and ctl.rigid_retries == 1 and ctl.ocps["surge"].input_rows_relaxed == 1
    assert abs(tau[0] - tau_prev) <= RATE[0] + 1e-12 and abs(tau[0]) <= MAG[0] + 1e-12


def test_no_rigid_retry_outside_the_flexible_mode():
    """The retry is for flexible steps only: the same 2 m/s error in rigid mode is one failed QP and
    one fallback, no retry."""
    ctl = _controller(relax_input_rows=False)
    v_d = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    ctl.step(0.0, _state(), v_d, TubeMode.STARTUP)
    ctl.step(T, _state(), v_d, TubeMode.RIGID)
    x_bar = ctl.nominal_states()["surge"][0]
    _, info = ctl.step(2 * T, _state(u=x_bar + 2.0), v_d, TubeMode.RIGID)
    assert info.channel_mode["surge"] == "rigid" and not info.success["surge"] and info.rigid_retries == ()
    assert ctl.rigid_retries == 0 and ctl.fallbacks == 1 and ctl.qp_failures == 1


def _on_the_nominal(ctl):
    """The measured state equal to the controller's nominal states (every error zero)."""
    nominal = ctl.nominal_states()
    return _state(u=nominal["surge"][0], v=nominal["heading"][0], r=nominal["heading"][1],
                  w=nominal["depth"][0], q=nominal["depth"][1])


def _engaged(config=None):
    controllers = SCENARIO.controllers if config is None else config
    ctl = TubeController(VEHICLE, _tubes(), controllers, T, MAG, RATE, "tube")
    v_d = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    ctl.step(0.0, _state(), v_d, TubeMode.STARTUP)
    _, info = ctl.step(T, _state(), v_d, TubeMode.RIGID)
    assert info.engaged_now
    return ctl, v_d


def test_a_sustained_breach_hands_the_tube_back_to_the_startup_ocp():
    """``hand_back_after_breach_s`` (2 s = 40 periods): 39 steps outside the tube keep it engaged, the
    40th hands it back for the rest of the run — the mode the trigger asks for is then ignored, the
    time and the channel are kept in the memory (a fresh controller restored from it stays handed
    back)."""
    ctl, v_d = _engaged()
    steps = ctl.hand_back_steps
    assert steps == round(SCENARIO.controllers.hand_back_after_breach_s / T) == 40
    outside = None
    for k in range(steps):
        outside = _on_the_nominal(ctl)
        outside[9] += 0.05  # yaw rate 0.05 rad/s off the nominal: far outside the heading tube
        _, info = ctl.step((2 + k) * T, outside, v_d, TubeMode.RIGID)
        if k < steps - 1:
            assert info.mode == TubeMode.RIGID and not info.handed_back and info.tube_level["heading"] > 1.0
    assert info.mode == TubeMode.STARTUP and info.handed_back
    assert ctl.hand_back == (pytest.approx((1 + steps) * T), "heading")
    restored = TubeController(VEHICLE, _tubes(), SCENARIO.controllers, T, MAG, RATE, "tube")
    restored.set_memory(ctl.get_memory())
    for controller in (ctl, restored):
        _, info = controller.step((2 + steps) * T, _state(), v_d, TubeMode.FLEXIBLE)  # inside again: stays back
        assert info.mode == TubeMode.STARTUP and info.handed_back and not info.engaged_now
        assert all(np.allclose(z, 0.0) for z in info.z.values())  # the start-up OCP from x̄ = x


def test_a_breach_shorter_than_the_window_keeps_the_tube_and_none_never_hands_back():
    ctl, v_d = _engaged()
    k = 2
    for _ in range(2):  # twice 39 steps outside, one step inside between them
        for _ in range(ctl.hand_back_steps - 1):
            x = _on_the_nominal(ctl)
            x[9] += 0.05
            _, info = ctl.step(k * T, x, v_d, TubeMode.RIGID)
            k += 1
            assert info.mode == TubeMode.RIGID
        _, info = ctl.step(k * T, _on_the_nominal(ctl), v_d, TubeMode.RIGID)
        k += 1
        assert info.mode == TubeMode.RIGID and info.in_tube["heading"]
    assert ctl.hand_back is None
    never, v_d = _engaged(dataclasses.replace(SCENARIO.controllers, hand_back_after_breach_s=None))
    assert never.hand_back_steps is None
    for j in range(100):
        x = _on_the_nominal(never)
        x[9] += 0.05
        _, info = never.step((2 + j) * T, x, v_d, TubeMode.RIGID)
        assert info.mode == TubeMode.RIGID and not info.handed_back
    assert never.hand_back is None


def test_in_the_model_set_the_hand_back_changes_nothing():
    """``atmpc`` on ``paper`` for 30 s (in the model set: the error never stays outside the tube):
    the run with the default hand-back is bit-identical to the run without one."""
    import warnings

    from auv_drake.metrics import compute_metrics
    from auv_drake.simulation import simulate
    from auv_drake.synthesis.synthesize import synthesize

    logs = []
    for controllers in ({}, {"hand_back_after_breach_s": None}):
        scenario = load_scenario("paper", {"controllers": controllers})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            synthesis = synthesize(scenario)
        logs.append((simulate(scenario, "atmpc", 30.0, synthesis=synthesis), scenario, synthesis))
    (default, scenario, synthesis), (never, _, _) = logs
    metrics = compute_metrics(default, scenario, synthesis)
    assert metrics["tube_hand_back"] is None and metrics["trigger"]["adaptive_steps"] > 300
    np.testing.assert_array_equal(default.state, never.state)
    np.testing.assert_array_equal(default.actuation, never.actuation)
