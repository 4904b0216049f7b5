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

from auv_drake.model.channels import CHANNEL_ROWS, ChannelModel, channel_model
from auv_drake.model.dynamics import hydrodynamic_forces
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.scenario import (
    Scenario,
    design_current_speed,
    design_uncertainty,
    make_path_shape,
    scheduled_speed_range,
)
from auv_drake.synthesis.config import SynthesisConfig
from auv_drake.synthesis.path_needs import PathNeeds, path_needs

__all__ = ["ChannelSetup", "channel_setup", "ldi_vertices", "additive_bound", "AdditiveBound",
           "full_state_box", "acceleration_bounds", "current_bound", "tau_d_direction"]


@dataclass(frozen=True)
class ChannelSetup:
    """Static data of one channel for the synthesis (boxes, needs, limits, uncertainty ranges).

    ``state_lower/state_upper`` is the state box ``X``; ``need_lower/need_upper`` the region the
    nominal needs; ``room`` the per-row room after the need (state rows, then input, then rate),
    which normalises every tightening (``docs/design.md`` §8.2).

    ``speed_range`` is the (water-relative) surge speed the LDI and the ``δ_CD h`` part cover;
    ``schedule_range`` the measured speed the online schedule uses (equal unless the along-body
    current error ``along_current`` separates them). ``current_model``: ``none``, ``ground`` (the
    whole current ``lateral_current = along_current = |V_c|`` on ground-relative velocities) or
    ``estimate`` (velocities relative to the estimated water: cross-body error ``lateral_current``,
    along-body error ``along_current = |V_c|``).
    """

    name: str
    model: ChannelModel
    state_lower: np.ndarray
    state_upper: np.ndarray
    need_lower: np.ndarray
    need_upper: np.ndarray
    input_max: float
    rate_max: float
    input_need: float
    rate_need: float
    delta_range: tuple[float, float]
    speed_range: tuple[float, float]
    period: float
    Q: np.ndarray
    R: float
    schedule_range: tuple[float, float] = (0.0, 0.0)
    current_model: str = "none"
    along_current: float = 0.0
    lateral_current: float = 0.0

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def state_scale(self) -> np.ndarray:
        """Per-state scaling used by every SDP (the box half-width magnitude)."""
        return np.maximum(np.abs(self.state_lower), np.abs(self.state_upper))

    @property
    def state_room(self) -> np.ndarray:
        """Room for a symmetric tube in each state row: ``min(need_lo − lo, hi − need_hi)``."""
        return np.minimum(self.need_lower - self.state_lower, self.state_upper - self.need_upper)

    @property
    def room(self) -> np.ndarray:
        """``(state rooms..., input room, rate room)``."""
        return np.concatenate([self.state_room, [self.input_max - self.input_need,
                                                 self.rate_max - self.rate_need]])


def channel_setup(vehicle: VehicleParameters, scenario: Scenario, name: str,
                  schedule: tuple[float, float] | None = None) -> ChannelSetup:
    """Collect the channel's boxes and limits from the scenario (``docs/design.md`` §4 boxes, Tables 2–4 limits).

    ``schedule``: the measured surge-speed range heading and depth are certified over (one speed
    cell, ``docs/design.md`` §11.1); default the whole :func:`~auv_drake.scenario.scheduled_speed_range`.
    """
    cfg: SynthesisConfig = scenario.synthesis
    limits = scenario.actuators.magnitude()
    rates = scenario.actuators.rate_per_step()
    delta = design_uncertainty(scenario)
    ctrl = getattr(scenario.controllers, name)
    speeds = scheduled_speed_range(scenario) if schedule is None else (float(schedule[0]), float(schedule[1]))
    if name == "surge":
        lo, hi = np.array([cfg.surge_state_min]), np.array([cfg.surge_state_max])
        nlo, nhi = np.array([cfg.surge_need_speed[0]]), np.array([cfg.surge_need_speed[1]])
        u_need, r_need = cfg.surge_need_force_n, cfg.surge_need_rate_n
        speeds = (cfg.surge_state_min, cfg.surge_state_max)
        model = channel_model(vehicle, name, 1.0)
        idx = 0
    else:
        box = np.array(cfg.state_box(name))
        need = np.array(cfg.heading_need_state if name == "heading" else cfg.depth_need_state)
        deg = cfg.heading_need_rudder_deg if name == "heading" else cfg.depth_need_stern_deg
        rdeg = cfg.heading_need_rate_deg if name == "heading" else cfg.depth_need_rate_deg
        u_need, r_need = np.deg2rad(deg), np.deg2rad(rdeg)
        # the path's own trim (steady turn, steady climb) with a margin, where it needs more
        path = scenario_path_needs(vehicle, scenario, speeds)
        margin = cfg.path_need_margin
        trim_state = path.heading_state if name == "heading" else path.depth_state
        trim_fin = path.rudder if name == "heading" else path.stern
        need = np.maximum(need, margin * np.asarray(trim_state))
        u_need = max(u_need, margin * trim_fin)
        lo, hi, nlo, nhi = -box, box, -need, need
        idx = 1 if name == "heading" else 2
    schedule = (float(speeds[0]), float(speeds[1]))
    vc = design_current_speed(scenario)
    if vc == 0.0:
        current_model, along, lateral = "none", 0.0, 0.0
    elif scenario.estimator.enabled:
        lateral = min(cfg.current_estimate_error_m_s, vc)
        # without a water track the along-body current is not observable on a straight line
        along = lateral if scenario.estimator.water_track else vc
        current_model = "estimate"
        if name != "surge":  # the true water-relative speed is the scheduled one ± the along-body error
            speeds = (max(speeds[0] - along, 1e-3), speeds[1] + along)
    else:
        current_model, along, lateral = "ground", vc, vc
    if name != "surge":
        model = channel_model(vehicle, name, 0.5 * (speeds[0] + speeds[1]))
    q = np.array(ctrl.Q, dtype=float)
    if q.size == 1:
        q = np.full(model.n, q[0])
    if q.size != model.n:
        raise ValueError(f"controllers.{name}.Q: needs {model.n} weights, got {q.size}")
    return ChannelSetup(name, model, lo, hi, nlo, nhi, float(limits[idx]), float(rates[idx]),
                        float(u_need), float(r_need), (-delta, delta), (float(speeds[0]), float(speeds[1])),
                        scenario.simulation.control_period_s, np.diag(np.maximum(q, 1e-9)),
                        float(ctrl.R_increment), schedule, current_model, along, lateral)


def scenario_path_needs(vehicle: VehicleParameters, scenario: Scenario,
                        speeds: tuple[float, float] | None = None) -> PathNeeds:
    """The reference's steady-state needs over the run, at the ends of ``speeds`` (default the scheduled
    speed range) and the design uncertainty ``δ̄`` (:func:`auv_drake.scenario.design_uncertainty`)
    (:func:`auv_drake.synthesis.path_needs.path_needs`)."""
    return path_needs(vehicle, make_path_shape(scenario.reference), scenario.simulation.duration_s,
                      scheduled_speed_range(scenario) if speeds is None else speeds, design_uncertainty(scenario))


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
            z_ww, z_qq, m_ww, m_qq, mzg = model._quad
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
    p, m = vehicle, vehicle.mass
    rows = list(CHANNEL_ROWS[setup.name])
    delta = design_uncertainty(scenario)
    margin = cfg.sampled_bound_margin
    lo, hi = full_state_box(scenario)
    nu_max = np.maximum(np.abs(lo), np.abs(hi))
    tau_d = _tau_d_bound(scenario)
    parts: dict[str, np.ndarray] = {"tau_d": tau_d[rows]}
    model = setup.model
    # δ h_c(x̄) over the nominal box and speeds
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
    parts["delta_h_nominal"] = delta * hmax * margin
    # δ × known cross-plane Coriolis
    u_, v_, w_, q_, r_ = nu_max
    mzg = m * p.z_g
    if setup.name == "surge":
        known = np.array([abs(p.X_wq - m) * w_ * q_ + abs(p.X_qq) * q_ * q_ + abs(p.X_vr + m) * v_ * r_
                          + abs(p.X_rr) * r_ * r_])
    elif setup.name == "heading":
        known = np.array([mzg * q_ * r_, 0.0])
    else:
        known = np.array([0.0, mzg * v_ * r_])
    parts["delta_known"] = delta * known
    # inertial coupling
    acc = acceleration_bounds(vehicle, scenario)
    if setup.name == "surge":
        parts["coupling"] = np.array([mzg * acc[3]])
    elif setup.name == "heading":
        parts["coupling"] = np.zeros(2)
    else:
        h_x = _hydro_term_bounds(vehicle, nu_max)[0]
        m_x = m - p.X_udot
        parts["coupling"] = np.array([0.0, mzg * (delta * h_x + tau_d[0] + mzg * acc[3]) / m_x])
    # speed schedule residual within a period
    if setup.name == "surge" or surge_speed_change <= 0.0:
        parts["speed_hold"] = np.zeros(setup.n)
    else:
        lin1 = np.abs(model.mass @ model.linear_per_speed)
        nmax = np.maximum(np.abs(nominal_lower), np.abs(nominal_upper))
        b2 = np.abs(model.mass @ model.B_per_speed2[:, 0])
        parts["speed_hold"] = (lin1 @ nmax + 2.0 * setup.speed_range[1] * b2 * nominal_input_max) * surge_speed_change
    # known terms are evaluated at the sample and held over the period: their change within it
    T = setup.period
    a_ = acc
    wb = abs(p.weight - p.buoyancy)
    if setup.name == "surge":
        rate = (abs(p.X_wq - m) * (a_[2] * q_ + w_ * a_[3]) + abs(p.X_qq) * 2 * q_ * a_[3]
                + abs(p.X_vr + m) * (a_[1] * r_ + v_ * a_[4]) + abs(p.X_rr) * 2 * r_ * a_[4] + wb * q_)
        parts["known_hold"] = np.array([T * rate])
    elif setup.name == "heading":
        parts["known_hold"] = np.array([T * mzg * (a_[3] * r_ + q_ * a_[4]), 0.0])
    else:
        parts["known_hold"] = np.array([T * wb * q_, T * (p.z_g * p.weight * q_ + mzg * (a_[1] * r_ + v_ * a_[4]))])
    parts["current"] = (current_bound(vehicle, scenario, setup) if current_part is None
                        else np.asarray(current_part, dtype=float))
    if setup.current_model == "estimate" and setup.name != "surge":
        # the along-body error shifts the schedule: f₀(x̄, ū; u_r) − f₀(x̄, ū; x_u), |u_r − x_u| ≤ a
        a = setup.along_current
        lin1 = np.abs(model.mass @ model.linear_per_speed)
        nmax = np.maximum(np.abs(nominal_lower), np.abs(nominal_upper))
        b2 = np.abs(model.mass @ model.B_per_speed2[:, 0])
        parts["current"] = parts["current"] + (lin1 @ nmax + (2.0 * setup.schedule_range[1] + a) * b2
                                               * nominal_input_max) * a
    total = sum(parts.values())
    scale = cfg.bound_scale
    parts = {k: scale * v for k, v in parts.items()}
    direction = tau_d_direction(scenario, rows)
    direction = None if direction is None else scale * direction
    return AdditiveBound(parts, scale * np.asarray(total, dtype=float), direction)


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
