"""Mismatch model (``docs/design.md`` §8.1): what the decoupled nominal channel models ignore, computed.

Error dynamics of channel ``c`` (state ``x = x̄ + z``, input ``u = ū + K z``, scheduled on the
measured surge speed)::

    ż = (1 + δ_CD) [(A x + g(x)) − (A x̄ + g(x̄))] + B K z              (a) LDI vertices
        + δ_CD h_c(x̄)/M_c + M_c⁻¹ (τ_d + coupling + current + …)        (c) additive, bounded

(a) *Known* terms (:func:`auv_drake.model.channels.channel_known_term`: restoring forces,
cross-plane Coriolis, the surge–pitch inertial coupling predicted from the thrust) are evaluated
from measurements in the nominal model too, so they cancel from ``ż`` except for the share
``δ_CD`` multiplies, which is bounded in (c).
(b) The *multiplicative* part ``(1 + δ_CD)(f(x̄ + z) − f(x̄))`` is covered by the vertices of the
Jacobian polytope of the channel over its state box, times ``δ_CD ∈ {−δ̄, +δ̄}``, times the
scheduled speed range (:func:`ldi_vertices`).
(c) The *additive* remainder, bounded per force row (:func:`additive_bound`) by analytic
triangle-inequality bounds (coupling) or by a dense grid with its corners times
``sampled_bound_margin`` (``δ_CD h_c(x̄)`` over the tightened nominal box, current).

Everything is in force units per channel row; ``B_ω = M_c⁻¹ diag(F̄)`` with ``ω ∈ [−1, 1]^n``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from auv_drake.model.channels import CHANNEL_ROWS
from auv_drake.model.dynamics import hydrodynamic_forces
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.scenario import Scenario, design_uncertainty
from auv_drake.synthesis.channel_setup import ChannelSetup

__all__ = ["ldi_vertices", "additive_bound", "AdditiveBound", "full_state_box", "acceleration_bounds",
           "current_bound", "tau_d_direction"]


def ldi_vertices(setup: ChannelSetup, lower: np.ndarray, upper: np.ndarray,
                 delta_range: tuple[float, float] | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Vertices ``(A_j, B_j)`` of a polytope containing ``{∂f/∂x(ξ; δ, ū), B(ū)}`` (LDI, eqs. 33–34).

    ``∂f/∂x = (1 + δ)(ū A₁ + M_c⁻¹ ∂q/∂x(ξ))`` is affine in the pairs ``(|ξ_i|, ξ_i)`` and in
    ``(ū, s = ū²)`` for fixed ``δ``, and affine in ``δ`` for fixed others (``B = s B₂``). Each pair is
    replaced by the convex hull of its range — ``(|ξ|, ξ)`` for ``ξ`` in ``[lo, hi]`` is a triangle
    (or a segment), ``(ū, ū²)`` is inside the triangle of the chord ends and the tangents'
    intersection — and an LMI affine in ``(A, B)`` that holds at every combination of these vertices
    (times ``δ`` at its extremes) holds on the whole set (multi-affine argument).
    """
    model = setup.model
    deltas = setup.delta_range if delta_range is None else delta_range
    deltas = tuple(sorted(set(deltas)))

    def abs_pairs(lo: float, hi: float) -> list[tuple[float, float]]:
        """Vertices of the hull of ``{(|x|, x) : lo ≤ x ≤ hi}``."""
        pts = [lo, hi] + ([0.0] if lo < 0.0 < hi else [])
        return sorted({(abs(x), x) for x in pts})

    if setup.name == "surge":
        # (|u|) over the box; no speed scheduling
        params = [(1.0, 1.0, model.quadratic_force_jacobian(np.array([au])))
                  for au, _ in abs_pairs(float(lower[0]), float(upper[0]))]
    else:
        u1, u2 = setup.speed_range
        # hull of {(ū, ū²)}: the chord ends and the tangents' intersection
        speed_pts = [(u1, u1 * u1), (u2, u2 * u2)] + ([(0.5 * (u1 + u2), u1 * u2)] if u2 > u1 else [])
        jacs = []
        if setup.name == "heading":
            mags = [sorted({a for a, _ in abs_pairs(lower[i], upper[i])}) for i in range(2)]
            for av, ar in itertools.product(*mags):
                jacs.append(model.quadratic_force_jacobian(np.array([av, ar])))
        else:
            drag, coriolis = model.quadratic_coefficients
            (z_ww, z_qq), (m_ww, m_qq) = drag
            mzg = coriolis[0, 1, 1]
            for (aw, w), (aq, q) in itertools.product(abs_pairs(lower[0], upper[0]), abs_pairs(lower[1], upper[1])):
                jacs.append(np.array([[2 * z_ww * aw, 2 * z_qq * aq + 2 * mzg * q],
                                      [2 * m_ww * aw - mzg * q, 2 * m_qq * aq - mzg * w]]))
        params = [(sp, s2, jq) for (sp, s2), jq in itertools.product(speed_pts, jacs)]
    a_list, b_list = [], []
    for d, (sp, s2, jq) in itertools.product(deltas, params):
        lin = sp * model.linear_per_speed if setup.name != "surge" else np.zeros((1, 1))
        a_list.append((1.0 + d) * (lin + model.mass_inverse @ jq))
        b_list.append(model.B if setup.name == "surge" else s2 * model.B_per_speed2)
    return a_list, b_list


def full_state_box(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Lower/upper bounds of ``ν = (u, v, w, q, r)`` from the channel boxes."""
    cfg = scenario.synthesis
    hb, db = cfg.state_box("heading"), cfg.state_box("depth")
    lo = np.array([cfg.surge_state_min, -hb[0], -db[0], -db[1], -hb[1]])
    hi = np.array([cfg.surge_state_max, hb[0], db[0], db[1], hb[1]])
    return lo, hi


def tau_d_direction(scenario: Scenario, rows: list[int]) -> np.ndarray | None:
    """Signed ``τ_d`` amplitude of the channel's rows when they share one waveform, else ``None``.

    ``τ_d = s a ⊙ sin(ω t + φ) + b``: if ``ω_i`` and ``φ_i`` are equal over the channel's rows, the
    periodic part is ``s a_c sin(·)``, a segment along ``a_c`` (``synthesis.disturbance_structure:
    direction``); the bias stays a per-row box.
    """
    d = scenario.disturbance
    if scenario.synthesis.disturbance_structure != "direction" or len(rows) < 2:
        return None
    omega = np.asarray(d.angular_frequency_rad_s, float)[rows]
    phase = np.asarray(d.phase_rad, float)[rows]
    if np.ptp(omega) > 0 or np.ptp(np.mod(phase, 2 * np.pi)) > 0:
        return None
    return np.asarray(d.amplitude, float)[rows] * d.scale


def _tau_d_bound(scenario: Scenario) -> np.ndarray:
    d = scenario.disturbance
    return np.abs(np.array(d.amplitude)) * d.scale + np.abs(np.array(d.bias))


def _hydro_term_bounds(vehicle: VehicleParameters, nu_max: np.ndarray) -> np.ndarray:
    """Triangle-inequality bound of ``|h_i(ν)|`` for ``|ν_j| ≤ nu_max_j`` (per row, the terms of eq. 18)."""
    p, m, zg = vehicle, vehicle.mass, vehicle.z_g
    u, v, w, q, r = nu_max
    a = np.abs
    return np.array([
        a(p.X_uu) * u * u + a(p.X_wq - m) * w * q + a(p.X_qq) * q * q + a(p.X_vr + m) * v * r + a(p.X_rr) * r * r,
        a(p.Y_vv) * v * v + a(p.Y_rr) * r * r + a(p.Y_uv) * u * v + a(p.Y_ur - m) * u * r + m * zg * q * r,
        a(p.Z_ww) * w * w + a(p.Z_qq) * q * q + a(p.Z_uw) * u * w + a(p.Z_uq + m) * u * q + m * zg * q * q,
        a(p.M_ww) * w * w + a(p.M_qq) * q * q + a(p.M_uw) * u * w + a(p.M_uq) * u * q + m * zg * (v * r + w * q),
        a(p.N_vv) * v * v + a(p.N_rr) * r * r + a(p.N_uv) * u * v + a(p.N_ur) * u * r,
    ])


def acceleration_bounds(vehicle: VehicleParameters, scenario: Scenario) -> np.ndarray:
    """``|ν̇_i|`` bound of the true plant over the state box, the actuator box, ``τ_d``, ``|δ| ≤ δ̄``
    and ``|θ| ≤ pitch_max`` (triangle inequality through the full ``M⁻¹``)."""
    lo, hi = full_state_box(scenario)
    nu_max = np.maximum(np.abs(lo), np.abs(hi))
    p = vehicle
    delta = design_uncertainty(scenario)
    lim = scenario.actuators.magnitude()
    uu = nu_max[0] ** 2
    st = np.sin(np.deg2rad(scenario.synthesis.pitch_max_deg))
    wb = abs(p.weight - p.buoyancy)
    force = ((1 + delta) * _hydro_term_bounds(vehicle, nu_max) + _tau_d_bound(scenario)
             + np.array([lim[0] + wb * st, abs(p.Y_uudr) * uu * lim[1], abs(p.Z_uuds) * uu * lim[2] + wb,
                         abs(p.M_uuds) * uu * lim[2] + p.z_g * p.weight * st, abs(p.N_uudr) * uu * lim[1]]))
    return np.abs(np.linalg.inv(p.mass_matrix())) @ force


@dataclass(frozen=True)
class AdditiveBound:
    """Per-row force bounds of the additive mismatch (``docs/design.md`` §8.1 c), by part, and their sum ``total``."""

    parts: dict[str, np.ndarray]
    total: np.ndarray
    tau_d_direction: np.ndarray | None = None

    def scaled(self, factor: float) -> AdditiveBound:
        direction = None if self.tau_d_direction is None else factor * self.tau_d_direction
        return AdditiveBound({k: factor * v for k, v in self.parts.items()}, factor * self.total, direction)

    def columns(self, state_names: tuple[str, ...]) -> tuple[np.ndarray, tuple[str, ...]]:
        """Force columns ``F`` of the disturbance set ``{F ω : ω ∈ [−1, 1]^m}`` of eq. (31).

        With a ``τ_d`` direction (rows sharing one waveform ``sin(ωt + φ)``): the signed amplitude
        column, then a per-row box for the rest (``total − |direction|``); else the per-row box
        ``diag(total)``. The per-row support ``Σ_j |F_ij|`` is ``total`` either way.
        """
        names = tuple(f"row {x}" for x in state_names)
        if self.tau_d_direction is None or not np.any(self.tau_d_direction):
            return np.diag(self.total), names
        rest = np.maximum(self.total - np.abs(self.tau_d_direction), 0.0)
        return np.column_stack([self.tau_d_direction, np.diag(rest)]), ("tau_d", *names)


def _grid(lower: np.ndarray, upper: np.ndarray, points: int) -> np.ndarray:
    axes = [np.unique(np.concatenate([np.linspace(a, b, points), [a, b, 0.0 if a <= 0 <= b else a]]))
            for a, b in zip(lower, upper)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in mesh], axis=-1)


def additive_bound(vehicle: VehicleParameters, scenario: Scenario, setup: ChannelSetup,
                   nominal_lower: np.ndarray, nominal_upper: np.ndarray, nominal_input_max: float,
                   surge_speed_change: float, current_part: np.ndarray | None = None) -> AdditiveBound:
    """Per-row force bound of the additive remainder (``docs/design.md`` §8.1 c) for one channel.

    Parts (force units, per channel row):

    - ``tau_d``: ``|a_i| · scale + |bias_i|``;
    - ``delta_h_nominal``: ``δ̄ max |h_c(x̄; ū)|`` over the nominal box and the speed range (dense
      grid with the corners, times ``sampled_bound_margin``);
    - ``delta_known``: ``δ̄`` times the fed-forward cross-plane Coriolis terms over the state boxes;
    - ``coupling``: the surge–pitch inertial coupling not fed forward — surge ``m z_g |q̇|``;
      depth pitch ``m z_g |u̇ − a_x|`` with ``u̇ − a_x = (δ h_X + τ_dX − m z_g q̇)/(m − X_u̇)``;
    - ``speed_hold``: ``|∂(M_c f)/∂ū| · Δu`` at the nominal box and input, ``Δu = surge_speed_change``
      (the surge-speed change within a period the online schedule does not follow);
    - ``known_hold``: the change over one period of the known terms, which the online controller
      evaluates at the sample and holds (``T`` times the bound of their time derivative);
    - ``current``: change of the channel forces through the relative velocity, sampled.

    Parameters
    ----------
    nominal_lower, nominal_upper, nominal_input_max
        The tightened nominal box and input bound over which ``x̄, ū`` range.
    surge_speed_change
        ``Δu`` for ``speed_hold`` (m/s); 0 for the surge channel.
    current_part
        The ``current`` part if already computed (it does not depend on the nominal box).
    """
    cfg = scenario.synthesis
    rows = list(CHANNEL_ROWS[setup.name])
    delta = design_uncertainty(scenario)
    margin = cfg.sampled_bound_margin
    lo, hi = full_state_box(scenario)
    nu_max = np.maximum(np.abs(lo), np.abs(hi))
    tau_d = _tau_d_bound(scenario)
    parts: dict[str, np.ndarray] = {"tau_d": tau_d[rows]}
    parts["delta_h_nominal"] = _delta_h_nominal_part(setup, nominal_lower, nominal_upper, delta, margin)
    parts["delta_known"] = delta * _known_coriolis_bound(vehicle, setup.name, nu_max)
    acc = acceleration_bounds(vehicle, scenario)
    parts["coupling"] = _coupling_part(vehicle, setup.name, nu_max, acc, delta, tau_d)
    parts["speed_hold"] = _speed_hold_part(setup, nominal_lower, nominal_upper, nominal_input_max,
                                           surge_speed_change)
    parts["known_hold"] = _known_hold_part(vehicle, setup, nu_max, acc)
    parts["current"] = (current_bound(vehicle, scenario, setup) if current_part is None
                        else np.asarray(current_part, dtype=float))
    if setup.current_model == "estimate" and setup.name != "surge":
        parts["current"] = parts["current"] + _schedule_error_part(setup, nominal_lower, nominal_upper,
                                                                   nominal_input_max)
    total = sum(parts.values())
    scale = cfg.bound_scale
    parts = {k: scale * v for k, v in parts.items()}
    direction = tau_d_direction(scenario, rows)
    direction = None if direction is None else scale * direction
    return AdditiveBound(parts, scale * np.asarray(total, dtype=float), direction)


def _delta_h_nominal_part(setup: ChannelSetup, nominal_lower: np.ndarray, nominal_upper: np.ndarray,
                          delta: float, margin: float) -> np.ndarray:
    """``δ̄ max |h_c(x̄; ū)|`` over the nominal box and the speed range (dense grid with the corners),
    times ``margin`` (part ``delta_h_nominal`` of :func:`additive_bound`)."""
    model = setup.model
    grid = _grid(nominal_lower, nominal_upper, 21)
    if setup.name == "surge":
        h = model.quadratic_force(grid)
        hmax = np.max(np.abs(h), axis=0)
    else:
        hmax = np.zeros(setup.n)
        for sp in np.linspace(setup.speed_range[0], setup.speed_range[1], 3):
            lin = model.mass @ (sp * model.linear_per_speed)
            h = grid @ lin.T + model.quadratic_force(grid)
            hmax = np.maximum(hmax, np.max(np.abs(h), axis=0))
    return delta * hmax * margin


def _known_coriolis_bound(vehicle: VehicleParameters, name: str, nu_max: np.ndarray) -> np.ndarray:
    """Bound of the fed-forward cross-plane Coriolis terms over the state boxes (``δ̄`` times it is part
    ``delta_known`` of :func:`additive_bound`)."""
    p, m = vehicle, vehicle.mass
    u_, v_, w_, q_, r_ = nu_max
    mzg = m * p.z_g
    if name == "surge":
        return np.array([abs(p.X_wq - m) * w_ * q_ + abs(p.X_qq) * q_ * q_ + abs(p.X_vr + m) * v_ * r_
                         + abs(p.X_rr) * r_ * r_])
    if name == "heading":
        return np.array([mzg * q_ * r_, 0.0])
    return np.array([0.0, mzg * v_ * r_])


def _coupling_part(vehicle: VehicleParameters, name: str, nu_max: np.ndarray, acc: np.ndarray, delta: float,
                   tau_d: np.ndarray) -> np.ndarray:
    """The surge–pitch inertial coupling not fed forward (part ``coupling`` of :func:`additive_bound`)."""
    p, m = vehicle, vehicle.mass
    mzg = m * p.z_g
    if name == "surge":
        return np.array([mzg * acc[3]])
    if name == "heading":
        return np.zeros(2)
    h_x = _hydro_term_bounds(vehicle, nu_max)[0]
    m_x = m - p.X_udot
    return np.array([0.0, mzg * (delta * h_x + tau_d[0] + mzg * acc[3]) / m_x])


def _speed_hold_part(setup: ChannelSetup, nominal_lower: np.ndarray, nominal_upper: np.ndarray,
                     nominal_input_max: float, surge_speed_change: float) -> np.ndarray:
    """The speed-schedule residual within a period (part ``speed_hold`` of :func:`additive_bound`)."""
    if setup.name == "surge" or surge_speed_change <= 0.0:
        return np.zeros(setup.n)
    model = setup.model
    lin1 = np.abs(model.mass @ model.linear_per_speed)
    nmax = np.maximum(np.abs(nominal_lower), np.abs(nominal_upper))
    b2 = np.abs(model.mass @ model.B_per_speed2[:, 0])
    return (lin1 @ nmax + 2.0 * setup.speed_range[1] * b2 * nominal_input_max) * surge_speed_change


def _known_hold_part(vehicle: VehicleParameters, setup: ChannelSetup, nu_max: np.ndarray,
                     acc: np.ndarray) -> np.ndarray:
    """The change over one period of the known terms, which are evaluated at the sample and held
    (part ``known_hold`` of :func:`additive_bound`)."""
    p, m = vehicle, vehicle.mass
    u_, v_, w_, q_, r_ = nu_max
    mzg = m * p.z_g
    T = setup.period
    a_ = acc
    wb = abs(p.weight - p.buoyancy)
    if setup.name == "surge":
        rate = (abs(p.X_wq - m) * (a_[2] * q_ + w_ * a_[3]) + abs(p.X_qq) * 2 * q_ * a_[3]
                + abs(p.X_vr + m) * (a_[1] * r_ + v_ * a_[4]) + abs(p.X_rr) * 2 * r_ * a_[4] + wb * q_)
        return np.array([T * rate])
    if setup.name == "heading":
        return np.array([T * mzg * (a_[3] * r_ + q_ * a_[4]), 0.0])
    return np.array([T * wb * q_, T * (p.z_g * p.weight * q_ + mzg * (a_[1] * r_ + v_ * a_[4]))])


def _schedule_error_part(setup: ChannelSetup, nominal_lower: np.ndarray, nominal_upper: np.ndarray,
                         nominal_input_max: float) -> np.ndarray:
    """The along-body current error shifts the schedule: ``f₀(x̄, ū; u_r) − f₀(x̄, ū; x_u)``,
    ``|u_r − x_u| ≤ a`` (added to part ``current`` of :func:`additive_bound` for heading and depth
    with ``current_model = estimate``)."""
    model = setup.model
    a = setup.along_current
    lin1 = np.abs(model.mass @ model.linear_per_speed)
    nmax = np.maximum(np.abs(nominal_lower), np.abs(nominal_upper))
    b2 = np.abs(model.mass @ model.B_per_speed2[:, 0])
    return (lin1 @ nmax + (2.0 * setup.schedule_range[1] + a) * b2 * nominal_input_max) * a


def current_bound(vehicle: VehicleParameters, scenario: Scenario, setup: ChannelSetup) -> np.ndarray:
    """Sampled bound of the channel-row force change due to the current (``docs/design.md`` §8.1 c).

    ``current_model`` of the setup:

    - ``ground``: the channel states are ground-relative, the plant sees ``ν − ν_c``; body-frame
      current components in ``{−|V_c|, 0, |V_c|}`` per axis, corners and midpoints of the state
      box, fin angles at their limits, plus the transport ``M (ω × ν_c)``;
    - ``estimate``: the states are relative to the *estimated* water, ``ν − ν̂_c``; the error
      ``ε = ν_c − ν̂_c`` has cross-body components within ``lateral_current`` and an along-body one
      within ``along_current = |V_c|`` (not observable on a straight line). For heading and depth the along-body part
      is a schedule error — in the LDI through the widened speed range, and at the nominal in
      :func:`additive_bound` — so here only the cross-body components are sampled (fins then do
      not change), plus the transport ``M (ω × ε)``. For surge every component is sampled.

    Times ``sampled_bound_margin``; zero without a current.
    """
    margin = scenario.synthesis.sampled_bound_margin
    rows = list(CHANNEL_ROWS[setup.name])
    if setup.current_model == "none":
        return np.zeros(setup.n)
    along, lateral = setup.along_current, setup.lateral_current
    delta = design_uncertainty(scenario)
    lo, hi = full_state_box(scenario)
    lim = scenario.actuators.magnitude()
    best = np.zeros(5)
    axes = [np.array([a, 0.5 * (a + b), b]) for a, b in zip(lo, hi)]
    sampled_along = 0.0 if (setup.current_model == "estimate" and setup.name != "surge") else along
    currents = [np.array(c) for c in itertools.product((-sampled_along, 0.0, sampled_along),
                                                       (-lateral, 0.0, lateral), (-lateral, 0.0, lateral))]
    for nu in itertools.product(*axes):
        nu = np.array(nu)
        h0 = hydrodynamic_forces(vehicle, nu)
        for c in currents:
            rel = nu - np.array([c[0], c[1], c[2], 0.0, 0.0])
            dh = (1 + delta) * (hydrodynamic_forces(vehicle, rel) - h0)
            du2 = abs(rel[0] ** 2 - nu[0] ** 2)
            fins = du2 * np.array([0.0, abs(vehicle.Y_uudr) * lim[1], abs(vehicle.Z_uuds) * lim[2],
                                   abs(vehicle.M_uuds) * lim[2], abs(vehicle.N_uudr) * lim[1]])
            best = np.maximum(best, np.abs(dh) + fins)
    # transport: ω × ε with ω = (0, q, r): (q ε_z − r ε_y, r ε_x, −q ε_x)
    q_max, r_max = hi[3], hi[4]
    accel = np.array([(q_max + r_max) * lateral, r_max * along, q_max * along])
    transport = np.abs(vehicle.mass_matrix()[np.ix_(rows, [0, 1, 2])]) @ accel
    return margin * (best[rows] + transport)
