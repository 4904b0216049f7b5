"""Offline tube synthesis (Algorithm 1, docs/design.md §8): certificates re-checked, invariance by simulation,
errors, cache.

The invariance simulations integrate the *true* nonlinear channel error dynamics (δ_CD at its
extremes, the scheduled speed anywhere in its range, the nominal anywhere in the tightened box) with
the sampled-data feedback ``K z(t_k)`` held over each period, RK4 with a substep ``T/4``, under
bounded disturbances: adversarial (``ω = sign(B_ωᵀ P z)``, the worst case for ``V̇``), bang-bang at
the bound with random switching, uniform random, and constant corners.
"""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

from auv_drake.model.channels import CHANNEL_ROWS, CHANNELS, channel_known_term, channel_model
from auv_drake.model.dynamics import pose_derivative, velocity_derivative
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import load_scenario
from auv_drake.synthesis.channel_setup import channel_setup
from auv_drake.synthesis.lmi import verify_rpi
from auv_drake.synthesis.mismatch import ldi_vertices
from auv_drake.synthesis.report import format_synthesis_table, synthesis_from_json, synthesis_to_json
from auv_drake.synthesis.results import ChannelTube, SynthesisError
from auv_drake.synthesis.synthesize import CertifiedFractionWarning, synthesize
from auv_drake.synthesis.terminal import nearest_steady_state, verify_terminal

VEHICLE = load_vehicle()
INPUT_INDEX = {"surge": 0, "heading": 1, "depth": 2}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def result(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return synthesize(scenario, use_cache=False)


# --------------------------------------------------------------------------------------------
# certificates re-checked from the numbers
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", CHANNELS)
@pytest.mark.slow
def test_rpi_certificate_rechecked(result, scenario, name):
    """Eq. (31) at every LDI vertex over the state box, from the returned K, P, μ, decay alone."""
    tube: ChannelTube = result.channel(name)
    setup = channel_setup(VEHICLE, scenario, name)
    A, B = ldi_vertices(setup, setup.state_lower, setup.state_upper)
    b_w = setup.model.mass_inverse @ tube.disturbance_matrix()
    np.testing.assert_allclose(np.sum(np.abs(tube.disturbance_matrix()), axis=1), tube.disturbance_bound, rtol=1e-9)
    if tube.form == "vertex":
        ok, worst = verify_rpi(A, B, b_w, tube.P, tube.K, tube.decay, tube.mu_components, inflation=0.0)
        assert ok, f"{name}: vertex LMI fails a posteriori (largest normalised eigenvalue {worst:.2e})"
    else:  # Lipschitz form: LMI at the centre, then the corrected level with λ₀ (docs/design.md §8.2)
        a0, b0 = np.mean(A, axis=0), np.mean(B, axis=0)
        ok, _ = verify_rpi([a0], [b0], b_w, tube.P, tube.K, tube.lambda_, tube.mu_components, inflation=0.0)
        assert ok
        assert 0 < tube.decay < tube.lambda_
    assert np.isclose(tube.gamma, tube.mu / tube.decay, rtol=1e-9)
    # tightenings are the support of Ω (eq. 11)
    shape = tube.gamma * np.linalg.inv(tube.P)
    t = tube.tightening
    np.testing.assert_allclose(t.state_tube, np.sqrt(np.diag(shape)), rtol=1e-9)
    assert np.isclose(t.input_tube, float(np.sqrt((tube.K @ shape @ tube.K.T).item())), rtol=1e-9)
    assert np.all(t.state_upper_tightened <= t.state_upper - t.state_tube + 1e-12)
    assert np.all(t.state_lower_tightened >= t.state_lower + t.state_tube - 1e-12)
    assert t.input_max_tightened <= t.input_max - t.input_tube + 1e-12
    assert np.isclose(t.rate_max_tightened, t.rate_max - t.rate_tube)
    # certified: every row leaves the nominal's need
    assert np.all(t.state_upper_tightened >= setup.need_upper - 1e-12)
    assert np.all(t.state_lower_tightened <= setup.need_lower + 1e-12)
    assert t.input_max_tightened >= setup.input_need - 1e-12
    assert t.rate_max_tightened >= setup.rate_need - 1e-12
    assert 0.0 < tube.certified_fraction <= 1.0


@pytest.mark.parametrize("name", CHANNELS)
def test_terminal_certificate_rechecked(result, scenario, name):
    tube = result.channel(name)
    setup = channel_setup(VEHICLE, scenario, name)
    t = tube.tightening
    A, B = ldi_vertices(setup, t.state_lower_tightened, t.state_upper_tightened, delta_range=(0.0, 0.0))
    term = tube.terminal
    ok, worst = verify_terminal(A, B, setup.Q, setup.R, term.P_T, term.K_f, term.level, term.half_width,
                                term.input_bound)
    assert ok, f"{name}: terminal decrease fails (largest normalised eigenvalue {worst:.2e})"
    assert np.all(np.linalg.eigvalsh(term.P_T) > 0)


def test_forms_recorded(result):
    """Which LMI form certifies each channel is recorded; on REMUS the Lipschitz form certifies
    neither heading nor depth (docs/design.md §8.2)."""
    for name in ("heading", "depth"):
        tube = result.channel(name)
        assert tube.form == "vertex"
        assert not np.isfinite(tube.forms_tried["lipschitz"])
    assert set(result.surge.forms_tried) == {"vertex", "lipschitz"}


def test_flexible_tables(result):
    for name in CHANNELS:
        tube = result.channel(name)
        tab, paper = tube.tube_table, tube.paper_tube_table
        assert tab.certified and not paper.certified
        assert tab.s[0] == 0 and np.all(np.diff(tab.s) > 0) and tab.s[-1] < 1
        c_w = np.sqrt(1 - np.exp(-tube.decay * tube.period))
        assert np.isclose(tab.c_w, c_w) and np.isclose(tab.rho, 1 - c_w)
        # the table is an upper bound of the certified level map s ↦ sqrt(e^{−λT} s² + c_w²)
        exact = np.zeros_like(tab.s)
        for k in range(len(exact) - 1):
            exact[k + 1] = np.sqrt(np.exp(-tube.decay * tube.period) * exact[k] ** 2 + c_w ** 2)
        assert np.all(tab.s >= exact - 1e-12)
        np.testing.assert_allclose(tab.row_tightening[-1], tab.s[-1] * tab.row_coefficients)
        assert paper.rho == 0.5 and np.allclose(paper.a, [0.2, 0.1, 0.05])


# --------------------------------------------------------------------------------------------
# invariance by simulation
# --------------------------------------------------------------------------------------------
def _channel_arrays(name, speeds):
    base = channel_model(VEHICLE, name, 1.0)
    if name == "surge":
        A = np.zeros((len(speeds), 1, 1))
        B = np.repeat(base.B[None, :, 0], len(speeds), axis=0)
    else:
        A = speeds[:, None, None] * base.linear_per_speed[None]
        B = (speeds ** 2)[:, None] * base.B_per_speed2[None, :, 0]
    return base, A, B


def _f(base, A, B, x, u, delta):
    """Vectorised channel dynamics: x (N, n), u (N,), delta (N,), per-trial A (N, n, n), B (N, n)."""
    lin = np.einsum("tij,tj->ti", A, x)
    return (1.0 + delta)[:, None] * (lin + base.g(x)) + u[:, None] * B


def _disturbance(kind, rng, n_trials, n, z, PBw, period_index, state):
    """ω ∈ [−1, 1]^n per trial according to its strategy."""
    omega = np.empty((n_trials, n))
    adv = kind == 0
    omega[adv] = np.where(np.einsum("tj,jk->tk", z[adv], PBw) >= 0, 1.0, -1.0)
    bang = kind == 1
    switch = rng.random(n_trials) < 0.2
    state["bang"][switch & bang] = rng.choice([-1.0, 1.0], size=(int(np.sum(switch & bang)), n))
    omega[bang] = state["bang"][bang]
    uni = kind == 2
    if period_index != state["last"]:
        state["uniform"] = rng.uniform(-1, 1, (n_trials, n))
        state["last"] = period_index
    omega[uni] = state["uniform"][uni]
    const = kind == 3
    omega[const] = state["corner"][const]
    return omega


def _simulate_error(tube: ChannelTube, setup, rng, n_trials=256, duration=20.0, substeps=4):
    name = tube.channel
    n = setup.n
    T = tube.period
    t = tube.tightening
    lo_t, hi_t = t.state_lower_tightened, t.state_upper_tightened
    speeds = rng.uniform(*tube.speed_range, n_trials) if name != "surge" else np.ones(n_trials)
    base, A, B = _channel_arrays(name, speeds)
    delta = np.where(rng.random(n_trials) < 0.5, setup.delta_range[0], setup.delta_range[1])
    shape = tube.gamma * np.linalg.inv(tube.P)
    L = np.linalg.cholesky(shape)
    d = rng.normal(size=(n_trials, n))
    z = (d / np.linalg.norm(d, axis=1, keepdims=True)) @ L.T  # on ∂Ω
    # the certified set {F ω}; δ_CD h(x̄) is produced by the true dynamics, so it leaves the row boxes
    dh_full = tube.bound_parts["delta_h_nominal"] / tube.certified_fraction
    F = tube.disturbance_matrix().copy()
    for j, col in enumerate(tube.disturbance_column_names or [f"row {i}" for i in range(n)]):
        if col.startswith("row "):
            i = int(np.flatnonzero(F[:, j])[0]) if np.any(F[:, j]) else 0
            F[i, j] -= dh_full[i]
            assert F[i, j] > 0
    Bw = setup.model.mass_inverse @ F
    n_w = Bw.shape[1]
    PBw = tube.P @ Bw
    kind = np.arange(n_trials) % 4
    state = {"bang": rng.choice([-1.0, 1.0], (n_trials, n_w)), "uniform": None, "last": -1,
             "corner": rng.choice([-1.0, 1.0], (n_trials, n_w))}
    K = tube.K[0]
    worst = np.max(np.einsum("ti,ij,tj->t", z, tube.P, z)) / tube.gamma
    steps = int(round(duration / T))
    h = T / substeps
    xbar = rng.uniform(lo_t, hi_t, (n_trials, n))
    previous = None
    rate = 0.0
    for k in range(steps):
        if k % 40 == 0:  # nominal redrawn every 2 s, half the trials at box corners
            xbar = rng.uniform(lo_t, hi_t, (n_trials, n))
            corners = rng.random(n_trials) < 0.5
            xbar[corners] = np.where(rng.random((int(corners.sum()), n)) < 0.5, lo_t, hi_t)
        ubar = np.zeros(n_trials)
        feedback = z @ K  # held over the period
        if previous is not None:
            rate = max(rate, float(np.max(np.abs(feedback - previous))))
        previous = feedback
        f_nom = _f(base, A, B, xbar, ubar, np.zeros(n_trials))

        def rhs(zz, k=k, xbar=xbar, u_in=ubar + feedback, f_nom=f_nom):
            omega = _disturbance(kind, rng, n_trials, n_w, zz, PBw, k, state)
            return _f(base, A, B, xbar + zz, u_in, delta) - f_nom + omega @ Bw.T

        for _ in range(substeps):
            k1 = rhs(z)
            k2 = rhs(z + 0.5 * h * k1)
            k3 = rhs(z + 0.5 * h * k2)
            k4 = rhs(z + h * k3)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            worst = max(worst, float(np.max(np.einsum("ti,ij,tj->t", z, tube.P, z)) / tube.gamma))
    return worst, rate


@pytest.mark.parametrize("name", CHANNELS)
def test_rpi_invariance_by_simulation(result, scenario, name):
    """≥ 200 trials from ∂Ω stay in Ω for 20 s (sampled-data feedback, true nonlinear error dynamics),
    and ``|K(z_{k+1} − z_k)|`` stays within the rate-row tightening."""
    tube = result.channel(name)
    setup = channel_setup(VEHICLE, scenario, name)
    worst, rate = _simulate_error(tube, setup, np.random.default_rng(7))
    assert worst <= 1.0 + 1e-6, f"{name}: max zᵀPz/γ = {worst:.8f}"
    # the per-period change of the feedback stays within the rate tightening (eq. 11 rate rows)
    assert rate <= tube.tightening.rate_tube, f"{name}: |K Δz| = {rate:.4g} > {tube.tightening.rate_tube:.4g}"


@pytest.mark.parametrize("name", CHANNELS)
def test_terminal_invariance_by_simulation(result, scenario, name):
    """From ∂X_f, the nominal model (δ_CD = 0) under the sampled terminal law stays in X_f for 20 s."""
    tube = result.channel(name)
    setup = channel_setup(VEHICLE, scenario, name)
    rng = np.random.default_rng(11)
    n, n_trials, T, substeps = setup.n, 256, tube.period, 4
    term = tube.terminal
    t = tube.tightening
    centre = 0.5 * (t.state_lower_tightened + t.state_upper_tightened)
    speeds = rng.uniform(*tube.speed_range, n_trials) if name != "surge" else np.ones(n_trials)
    base, A, B = _channel_arrays(name, speeds)
    # steady input at the centre (zero for heading and depth)
    u_s = -(base.quadratic_force(centre) @ base.mass_inverse.T)[0] / base.B[0, 0] if name == "surge" else 0.0
    L = np.linalg.cholesky(term.level * np.linalg.inv(term.P_T))
    d = rng.normal(size=(n_trials, n))
    e = (d / np.linalg.norm(d, axis=1, keepdims=True)) @ L.T
    zero = np.zeros(n_trials)
    worst = 1.0
    h = T / substeps
    for _ in range(int(20.0 / T)):
        u = u_s + e @ term.K_f[0]

        def rhs(ee, u=u):
            return _f(base, A, B, centre + ee, u, zero) - _f(base, A, B, np.tile(centre, (n_trials, 1)),
                                                             np.full(n_trials, u_s), zero)

        for _ in range(substeps):
            k1 = rhs(e)
            k2 = rhs(e + 0.5 * h * k1)
            k3 = rhs(e + 0.5 * h * k2)
            k4 = rhs(e + h * k3)
            e = e + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            worst = max(worst, float(np.max(np.einsum("ti,ij,tj->t", e, term.P_T, e)) / term.level))
    assert worst <= 1.0 + 1e-6, f"{name}: terminal max V/level = {worst:.8f}"


def _full_plant_run(result, scenario, delta, rng, duration=20.0, substeps=4):
    """All five DOF of the true plant, every channel under its tube feedback around a nominal that
    follows its own channel model (known terms from measurements); the rows of ``τ_d`` scaled by
    their channel's certified fraction (surge and depth 1: the paper's whole disturbance).
    Returns the worst ``zᵀPz/γ`` per channel and the surge-speed range seen."""
    T = scenario.simulation.control_period_s
    amp = np.array(scenario.disturbance.amplitude, dtype=float)
    for n in CHANNELS:  # each channel's rows of τ_d at that channel's certified fraction
        amp[list(CHANNEL_ROWS[n])] *= result.channel(n).certified_fraction
    # one phase per channel: the rows of a channel share the waveform the synthesis assumes
    # (synthesis.disturbance_structure: direction); channels are independent of each other
    phase = np.zeros(5)
    for n in CHANNELS:
        phase[list(CHANNEL_ROWS[n])] = rng.uniform(0, 2 * np.pi)
    m_inv = np.linalg.inv(VEHICLE.mass_matrix())
    limits = scenario.actuators.magnitude()
    tubes = {n: result.channel(n) for n in CHANNELS}
    targets = {"surge": np.array([1.05]), "heading": np.array([rng.uniform(-0.01, 0.01), rng.uniform(-0.03, 0.03)]),
               "depth": np.zeros(2)}
    # initial nominal inside the tightened box, initial error inside Ω
    pose = np.array([0.0, 0.0, 0.0, 0.0, 0.3])
    nu = np.zeros(5)
    xbar = {}
    for n in CHANNELS:
        tube = tubes[n]
        L = np.linalg.cholesky(tube.gamma * np.linalg.inv(tube.P))
        d = rng.normal(size=len(L))
        z0 = 0.9 * L @ (d / np.linalg.norm(d))
        xb = targets[n] + 0.3 * (tube.tightening.state_upper_tightened - targets[n]) * rng.uniform(-1, 1, len(L))
        xbar[n] = xb
        nu[list(CHANNEL_ROWS[n])] = xb + z0
    worst = {n: 0.0 for n in CHANNELS}
    speeds = [nu[0], nu[0]]
    t_now = 0.0
    h = T / substeps
    for _ in range(int(duration / T)):
        models = {n: channel_model(VEHICLE, n, nu[0]) for n in CHANNELS}
        tau = np.zeros(3)
        ubar = {}
        for n in CHANNELS:
            tube, model = tubes[n], models[n]
            thrust_guess = tau[0]
            known = channel_known_term(VEHICLE, n, pose, nu, thrust_guess)
            x_s, u_s = nearest_steady_state(model, targets[n], np.diag(channel_setup(VEHICLE, scenario, n).Q), known)
            u_nom = u_s + float(tube.terminal.K_f[0] @ (xbar[n] - x_s))
            ubar[n] = float(np.clip(u_nom, -tube.tightening.input_max_tightened, tube.tightening.input_max_tightened))
            z = nu[list(CHANNEL_ROWS[n])] - xbar[n]
            tau[INPUT_INDEX[n]] = ubar[n] + float(tube.K[0] @ z)
        tau = np.clip(tau, -limits, limits)
        knowns = {n: channel_known_term(VEHICLE, n, pose, nu, tau[0]) for n in CHANNELS}
        for _ in range(substeps):
            def plant(p, v, tt, tau=tau):
                tau_d = amp * np.sin(tt + phase)
                return pose_derivative(p, v), velocity_derivative(VEHICLE, p, v, tau, tau_d, delta,
                                                                  mass_matrix_inverse=m_inv)

            def nominal(xb, models=models, ubar=ubar, knowns=knowns):
                return {n: models[n].f(xb[n], ubar[n], 0.0, knowns[n]) for n in CHANNELS}

            k1p, k1v = plant(pose, nu, t_now)
            n1 = nominal(xbar)
            k2p, k2v = plant(pose + 0.5 * h * k1p, nu + 0.5 * h * k1v, t_now + 0.5 * h)
            n2 = nominal({n: xbar[n] + 0.5 * h * n1[n] for n in CHANNELS})
            k3p, k3v = plant(pose + 0.5 * h * k2p, nu + 0.5 * h * k2v, t_now + 0.5 * h)
            n3 = nominal({n: xbar[n] + 0.5 * h * n2[n] for n in CHANNELS})
            k4p, k4v = plant(pose + h * k3p, nu + h * k3v, t_now + h)
            n4 = nominal({n: xbar[n] + h * n3[n] for n in CHANNELS})
            pose = pose + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
            nu = nu + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            xbar = {n: xbar[n] + h / 6 * (n1[n] + 2 * n2[n] + 2 * n3[n] + n4[n]) for n in CHANNELS}
            t_now += h
            for n in CHANNELS:
                z = nu[list(CHANNEL_ROWS[n])] - xbar[n]
                worst[n] = max(worst[n], float(z @ tubes[n].P @ z) / tubes[n].gamma)
            speeds = [min(speeds[0], nu[0]), max(speeds[1], nu[0])]
    return worst, speeds


@pytest.mark.parametrize("delta_sign", [1.0, -1.0])
@pytest.mark.slow
def test_full_plant_invariance(result, scenario, delta_sign):
    """The full 5-DOF plant (δ_CD at both extremes, τ_d at the certified fraction) keeps each
    channel's error inside its Ω, from states inside the tightened nominal box."""
    rng = np.random.default_rng(3 if delta_sign > 0 else 4)
    for _ in range(2):
        worst, speeds = _full_plant_run(result, scenario, delta_sign * abs(scenario.vehicle.delta_cd), rng)
        for name, value in worst.items():
            assert value <= 1.0 + 1e-6, f"{name}: max zᵀPz/γ = {value:.6f} in the full plant"
        lo, hi = result.heading.speed_range
        assert lo <= speeds[0] and speeds[1] <= hi


# --------------------------------------------------------------------------------------------
# certified fraction, errors, cache, report
# --------------------------------------------------------------------------------------------
def test_bound_scale_10_strict_raises(scenario):
    bad = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, mode="strict", bound_scale=10.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(SynthesisError, match=r"^surge: mode strict, bound scale 10.*room"):
            synthesize(bad, use_cache=False)


@pytest.mark.slow
def test_bound_scale_10_auto_warns_and_returns_fraction(scenario):
    # one certificate at the largest boxes: the design the search starts from (no cells, no box search)
    scaled = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, mode="auto", bound_scale=10.0,
                                                            speed_cells=1, heading_state_max=(0.08, 0.18),
                                                            depth_state_max=(0.02, 0.07)))
    with pytest.warns(CertifiedFractionWarning, match="heading: only"):
        res = synthesize(scaled, use_cache=False)
    for name in CHANNELS:
        assert 0.0 < res.channel(name).certified_fraction < 1.0
    # ten times the bound that heading certifies whole: it carries ≈ 1/10 of it (0.11 measured,
    # a little more than the 1.0 at scale 1 because the room left after the nominal's need grows)
    assert res.heading.certified_fraction < 0.15


def test_paper_mode_auto_fraction(result):
    """The headline figure: every channel certifies the whole computed bound (docs/design.md §8.3)."""
    for name in CHANNELS:
        assert result.channel(name).certified_fraction == 1.0, name
    assert result.heading.disturbance_column_names[0] == "tau_d"


def test_cache_and_json_round_trip(scenario, tmp_path, monkeypatch):
    monkeypatch.setenv("AUV_DRAKE_CACHE_DIR", str(tmp_path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cold = synthesize(scenario)
        warm = synthesize(scenario)
    assert not cold.from_cache and warm.from_cache
    assert list(tmp_path.glob("synthesis-*.json"))
    for name in CHANNELS:
        np.testing.assert_array_equal(cold.channel(name).K, warm.channel(name).K)
        np.testing.assert_array_equal(cold.channel(name).tube_table.row_tightening,
                                      warm.channel(name).tube_table.row_tightening)
    data = json.loads(json.dumps(synthesis_to_json(cold)))
    for name in CHANNELS:
        ch = data[name]
        for key in ("form", "lambda", "mu", "K", "P", "gamma", "disturbance_bound", "tightened", "terminal",
                    "tube_table", "certified_fraction", "speed_range"):
            assert key in ch
        assert set(ch["terminal"]) >= {"P_T", "level", "K_f"}
        assert set(ch["tube_table"]) >= {"s", "row_tightening"}
    back = synthesis_from_json(data)
    np.testing.assert_allclose(back.heading.P, cold.heading.P)
    text = format_synthesis_table(cold)
    for name in CHANNELS:
        assert name in text


def test_other_scenario_changes_key(scenario):
    from auv_drake.synthesis.cache import cache_key

    other = scenario.replace(disturbance=dataclasses.replace(scenario.disturbance, scale=0.5))
    assert cache_key(other) != cache_key(scenario)


def test_no_certificate_names_channel(scenario):
    """The Lipschitz form alone certifies no heading tube on REMUS (docs/design.md §8.2): a clear error."""
    only_lip = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, forms=("lipschitz",)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(SynthesisError, match=r"^heading: no RPI certificate at any λ"):
            synthesize(only_lip, use_cache=False)
