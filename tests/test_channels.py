"""The decoupled channel models (eqs. 19–23, corrected) against the full 5-DOF plant (eqs. 17–18)."""

from __future__ import annotations

import numpy as np
import pytest

from auv_drake.model.channels import CHANNEL_ROWS, CHANNELS, channel_known_term, channel_model
from auv_drake.model.discretization import DiscretizationGrid, discretize
from auv_drake.model.dynamics import velocity_derivative
from auv_drake.model.vehicle import load_vehicle

VEHICLE = load_vehicle()
INPUT_INDEX = {"surge": 0, "heading": 1, "depth": 2}


def _random_channel_point(rng: np.random.Generator, name: str) -> tuple[np.ndarray, float, float]:
    scale = {"surge": [1.2], "heading": [0.06, 0.11], "depth": [0.02, 0.07]}[name]
    x = rng.uniform(-1.0, 1.0, len(scale)) * np.array(scale)
    if name == "surge":
        x = np.abs(x)
    u_in = rng.uniform(-1.0, 1.0) * (15.0 if name == "surge" else 0.35)
    speed = x[0] if name == "surge" else rng.uniform(0.5, 1.5)
    return x, u_in, speed


@pytest.mark.parametrize("name", CHANNELS)
def test_channel_equals_plant_restricted(name: str) -> None:
    """Channel rows of the plant's force vector ``M ν̇`` equal ``M_c ẋ`` of the model (1e-9).

    Other states zero (except the surge speed ``u = ū``), δ_CD = 0, τ_d = 0, level attitude.
    Rows are compared at force level because the plant's ``M`` couples surge and pitch (``m z_g``);
    for heading, whose block is decoupled, the accelerations are compared directly as well.
    """
    rng = np.random.default_rng(1)
    mass = VEHICLE.mass_matrix()
    rows = list(CHANNEL_ROWS[name])
    for _ in range(200):
        x, u_in, speed = _random_channel_point(rng, name)
        nu = np.zeros(5)
        nu[0] = speed
        nu[rows] = x
        tau = np.zeros(3)
        tau[INPUT_INDEX[name]] = u_in
        nudot = velocity_derivative(VEHICLE, np.zeros(5), nu, tau, np.zeros(5), 0.0)
        force = mass @ nudot
        model = channel_model(VEHICLE, name, speed)
        model_force = model.mass @ model.f(x, u_in)
        np.testing.assert_allclose(model_force, force[rows], rtol=0, atol=1e-9)
        if name == "heading":
            np.testing.assert_allclose(model.f(x, u_in), nudot[rows], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["heading", "depth"])
def test_known_terms_complete_the_channel(name: str) -> None:
    """With every state nonzero, model + known terms reproduce the plant's channel accelerations.

    Heading exactly; depth up to the inertial coupling ``M_z⁻¹ (0, m z_g (a_x − u̇))``, which equals
    ``(m z_g)² q̇ / (m − X_u̇)`` at δ_CD = 0, τ_d = 0 (checked to 1e-9).
    """
    rng = np.random.default_rng(2)
    p = VEHICLE
    for _ in range(100):
        nu = np.array([rng.uniform(0.5, 1.3), *rng.uniform(-1, 1, 4) * [0.06, 0.02, 0.07, 0.11]])
        pose = np.array([0.0, 0.0, 0.0, rng.uniform(-0.3, 0.3), rng.uniform(-3, 3)])
        tau = np.array([rng.uniform(-15, 15), *rng.uniform(-0.35, 0.35, 2)])
        nudot = velocity_derivative(p, pose, nu, tau, np.zeros(5), 0.0)
        rows = list(CHANNEL_ROWS[name])
        model = channel_model(p, name, nu[0])
        known = channel_known_term(p, name, pose, nu, tau[0])
        pred = model.f(nu[rows], tau[INPUT_INDEX[name]], known=known)
        if name == "heading":
            np.testing.assert_allclose(pred, nudot[rows], rtol=0, atol=1e-9)
        else:
            m_x = p.mass - p.X_udot
            coupling = np.linalg.solve(model.mass, [0.0, (p.mass * p.z_g) ** 2 * nudot[3] / m_x])
            np.testing.assert_allclose(nudot[rows] - pred, coupling, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", CHANNELS)
def test_jacobian_matches_finite_difference(name: str) -> None:
    rng = np.random.default_rng(3)
    model = channel_model(VEHICLE, name, 1.05)
    for _ in range(20):
        x, u_in, _ = _random_channel_point(rng, name)
        x = x + 1e-3 * np.sign(x)  # stay off the |x| kink
        jac = model.jacobian(x, 0.2)
        num = np.zeros_like(jac)
        for j in range(model.n):
            e = np.zeros(model.n)
            e[j] = 1e-7
            num[:, j] = (model.f(x + e, u_in, 0.2) - model.f(x - e, u_in, 0.2)) / 2e-7
        np.testing.assert_allclose(jac, num, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("name", CHANNELS)
def test_discretize_matches_integration(name: str) -> None:
    """``(A_d, B_d, c_d)`` reproduces one period of the linearised affine model, and is O(T²)-close
    to the nonlinear step from the linearisation point."""
    model = channel_model(VEHICLE, name, 1.1)
    x0 = np.array([1.0]) if name == "surge" else np.array([0.02, -0.04])
    u0 = 3.0 if name == "surge" else 0.05
    A_d, B_d, c_d = discretize(model, x0, u0, 0.05)
    x = x0.copy()
    h = 0.05 / 200
    for _ in range(200):
        k1 = model.f(x, u0)
        k2 = model.f(x + h / 2 * k1, u0)
        k3 = model.f(x + h / 2 * k2, u0)
        k4 = model.f(x + h * k3, u0)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = A_d @ x0 + B_d[:, 0] * u0 + c_d
    np.testing.assert_allclose(step, x, atol=1e-5)
    grid = DiscretizationGrid.build(VEHICLE, name, 0.05, 0.8, 1.3)
    a_lin, b_lin = grid.linear(1.1)
    aref, bref, _ = discretize(model, np.zeros(model.n), 0.0, 0.05)
    np.testing.assert_allclose(a_lin, aref, atol=1e-6)
    np.testing.assert_allclose(b_lin, bref, atol=1e-6)


@pytest.mark.parametrize("name", CHANNELS)
def test_polynomial_form_equals_quadratic_terms_and_schedule(name: str) -> None:
    """``quadratic_coefficients`` and ``schedule_terms`` (the batched linearisation's inputs) give
    the same ``q``, ``∂q/∂x``, ``A(ū)`` and ``B(ū)`` as ``quadratic_terms`` and ``scheduled``."""
    model = channel_model(VEHICLE, name, 1.0)
    drag, coriolis = model.quadratic_coefficients
    A0, A1, B0, B2 = model.schedule_terms
    rng = np.random.default_rng(11)
    x = rng.normal(0.0, 0.5, (7, model.n))
    speeds = rng.uniform(0.5, 1.5, 7)
    q, dq = model.quadratic_terms(x)
    q_poly = (x * np.abs(x)) @ drag.T + np.einsum("ijl,kj,kl->ki", coriolis, x, x)
    dq_poly = drag * (2.0 * np.abs(x))[:, None, :] + np.einsum("ijl,kl->kij", coriolis + coriolis.transpose(0, 2, 1), x)
    assert np.allclose(q_poly, q, rtol=1e-14, atol=1e-14)
    assert np.allclose(dq_poly, dq, rtol=1e-14, atol=1e-14)
    A, B = model.scheduled(speeds)
    assert np.allclose(A0 + speeds[:, None, None] * A1, A, rtol=1e-14, atol=1e-14)
    assert np.allclose(B0 + (speeds * speeds)[:, None] * B2, B, rtol=1e-14, atol=1e-14)
