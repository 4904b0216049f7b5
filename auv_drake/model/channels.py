"""The three decoupled channel models (paper eqs. 19–23, corrected: ``docs/design.md`` §4).

Every coefficient comes from :class:`~auv_drake.model.vehicle.VehicleParameters`; nothing is copied.
Each channel is written ``M_c ẋ = (1 + δ_CD) h_c(x; ū) + b_c(ū) u + d`` with

- ``h_c(x; ū) = ū L_c x + q_c(x)``: the channel's own hydrodynamic terms, ``ū`` the surge speed
  (the scheduling parameter), ``q_c`` the quadratic (drag and own-channel Coriolis) part;
- ``b_c(ū)``: the control derivative (``ū²`` times the fin coefficients, or 1 for the thrust);
- ``d``: the *known* terms fed forward from measurements (:func:`channel_known_term`).

so that, with ``A = M_c⁻¹ ū L_c``, ``B = M_c⁻¹ b_c``, ``g(x) = M_c⁻¹ q_c(x)``::

    ẋ = (1 + δ_CD) (A x + g(x)) + B u + M_c⁻¹ d            (nominal models: δ_CD = 0)

Channels (state, input):

- ``surge``: ``u`` / ``F_x``; ``A = 0``, ``g = X_uu u|u| / (m − X_u̇)`` (eq. 19 corrected; here ``ū`` plays no role);
- ``heading``: ``(v, r)`` / ``δ_r``; eqs. 20–21 corrected;
- ``depth``: ``(w, q)`` / ``δ_s``; eqs. 22–23 corrected, plus the two own-channel Coriolis terms of
  the full model that eq. 23 omits (``m z_g q²`` in heave and ``−m z_g w q`` in pitch), so that the model equals the
  plant restricted to the channel exactly. The restoring moment ``−z_g W sin θ`` (and ``(W − B) cos θ``
  in heave, zero for a neutral vehicle) is a known term.

Restriction to a channel. The plant's ``M`` couples surge and pitch through ``m z_g``; the channel
model uses the channel's own block ``M_c``, and the coupling ``m z_g q̇`` (surge row) and
``m z_g u̇`` (pitch row) belongs to the mismatch (:mod:`auv_drake.synthesis.mismatch`). The exact
statement is: *the channel rows of the plant's force vector* ``F = M ν̇`` *equal* ``M_c ẋ_c`` *of the
channel model*, with the other states zero, ``δ_CD = 0`` and ``u = ū`` (``tests/test_channels.py``).

Discretisation for the online controllers: :mod:`auv_drake.model.discretization`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from auv_drake.model.vehicle import VehicleParameters

__all__ = [
    "CHANNELS",
    "CHANNEL_STATES",
    "CHANNEL_ROWS",
    "ChannelModel",
    "channel_model",
    "channel_known_term",
    "channel_force",
]

CHANNELS: tuple[str, ...] = ("surge", "heading", "depth")
"""Channel names, in the order of the actuation vector ``τ = (F_x, δ_r, δ_s)``."""

CHANNEL_STATES: dict[str, tuple[str, ...]] = {"surge": ("u",), "heading": ("v", "r"), "depth": ("w", "q")}
"""State names of each channel."""

CHANNEL_ROWS: dict[str, tuple[int, ...]] = {"surge": (0,), "heading": (1, 4), "depth": (2, 3)}
"""Indices of each channel's states in the body velocity ``ν = (u, v, w, q, r)``."""

_INPUT_INDEX = {"surge": 0, "heading": 1, "depth": 2}


def _check_name(name: str) -> None:
    if name not in CHANNEL_STATES:
        raise ValueError(f"unknown channel {name!r} (channels: {', '.join(CHANNELS)})")


def _mass_block(vehicle: VehicleParameters, name: str) -> np.ndarray:
    rows = CHANNEL_ROWS[name]
    return vehicle.mass_matrix()[np.ix_(rows, rows)]


def _linear_force_matrix(vehicle: VehicleParameters, name: str) -> np.ndarray:
    """``L_c`` of ``h_c = ū L_c x + q_c(x)`` (force units per (m/s · state))."""
    p, m = vehicle, vehicle.mass
    if name == "surge":
        return np.zeros((1, 1))
    if name == "heading":
        return np.array([[p.Y_uv, p.Y_ur - m], [p.N_uv, p.N_ur]])
    return np.array([[p.Z_uw, p.Z_uq + m], [p.M_uw, p.M_uq]])


def _control_vector(vehicle: VehicleParameters, name: str) -> np.ndarray:
    """``b_c / ū²`` for the fins; the thrust column (1) for surge."""
    p = vehicle
    if name == "surge":
        return np.array([1.0])
    if name == "heading":
        return np.array([p.Y_uudr, p.N_uudr])
    return np.array([p.Z_uuds, p.M_uuds])


@dataclass(frozen=True)
class ChannelModel:
    """One decoupled channel at scheduled surge speed ``speed`` (eqs. 19–23).

    ``ẋ = (1 + δ_CD)(A x + g(x)) + B u + mass_inverse @ d``; ``x`` may carry leading batch axes
    (``(..., n)``) in :meth:`g`, :meth:`g_jacobian` and :meth:`f`.

    Attributes
    ----------
    name, states
        Channel name and state names.
    speed
        The scheduled surge speed ``ū`` (m/s).
    mass
        ``M_c``, the channel's block of the plant's inertia matrix.
    mass_inverse
        ``M_c⁻¹``.
    A, B
        ``M_c⁻¹ ū L_c`` (n×n) and ``M_c⁻¹ b_c(ū)`` (n×1).
    linear_per_speed, B_per_speed2
        ``∂A/∂ū`` and ``B/ū²`` (fins) — for speed scheduling; surge: zeros and ``B``.
    """

    name: str
    states: tuple[str, ...]
    speed: float
    mass: np.ndarray
    mass_inverse: np.ndarray
    A: np.ndarray
    B: np.ndarray
    linear_per_speed: np.ndarray
    B_per_speed2: np.ndarray
    _quad: tuple[float, ...] = field(repr=False)

    @property
    def n(self) -> int:
        return len(self.states)

    @cached_property
    def _drag(self) -> np.ndarray:
        """``C`` of ``q_c(x) = C (x ⊙ |x|)`` (+ depth's own-channel Coriolis ``m z_g`` terms)."""
        if self.name == "surge":
            return np.array([[self._quad[0]]])
        c = self._quad
        return np.array([[c[0], c[1]], [c[2], c[3]]])

    @cached_property
    def quadratic_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """``(C, K)`` of ``q_c(x) = C (x ⊙ |x|) + Σ_jl K[:, j, l] x_j x_l`` (read-only copies).

        ``C`` (n×n) is the drag matrix, ``K`` (n×n×n) the own-channel Coriolis tensor (non-zero for
        depth only: ``m z_g q²`` in heave, ``−m z_g w q`` in pitch). So ``∂q_c/∂x = C diag(2|x|) +
        Σ_l x_l (K[:, :, l] + K[:, l, :])``: what :meth:`quadratic_terms` evaluates, written as a
        polynomial for callers that batch it (the online OCP's linearisation).
        """
        n = self.n
        coriolis = np.zeros((n, n, n))
        if self.name == "depth":
            mzg = self._quad[4]
            coriolis[0, 1, 1] = mzg
            coriolis[1, 0, 1] = -mzg
        drag = self._drag.copy()
        for a in (drag, coriolis):
            a.setflags(write=False)
        return drag, coriolis

    @cached_property
    def schedule_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A_0, A_1, B_0, B_2)`` with ``A(ū) = A_0 + ū A_1`` and ``B(ū) = B_0 + ū² B_2`` (n×n, n):
        the speed dependence :meth:`scheduled` evaluates (surge: constant, fins: ``A_0 = B_0 = 0``)."""
        n = self.n
        if self.name == "surge":
            terms = (self.A.copy(), np.zeros((n, n)), self.B[:, 0].copy(), np.zeros(n))
        else:
            terms = (np.zeros((n, n)), self.linear_per_speed.copy(), np.zeros(n), self.B_per_speed2[:, 0].copy())
        for a in terms:
            a.setflags(write=False)
        return terms

    def quadratic_terms(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q_c(x), ∂q_c/∂x)`` in force units, batched over leading axes (``(..., n)``, ``(..., n, n)``).

        One evaluation of both (the online OCP linearises every stage with it); :meth:`quadratic_force`
        and :meth:`quadratic_force_jacobian` are its two halves. Object arrays (e.g. Drake
        ``AutoDiffXd``) are evaluated elementwise.
        """
        x = np.asarray(x)
        if x.dtype != object:
            x = x.astype(float, copy=False)
        a = np.abs(x)
        drag = self._drag
        q = (x * a) @ drag.T
        dq = drag * (2.0 * a)[..., None, :]
        if self.name == "depth":  # own-channel Coriolis m z_g (q², −w q)
            mzg = self._quad[4]
            w, qq = x[..., 0], x[..., 1]
            q[..., 0] += mzg * qq * qq
            q[..., 1] -= mzg * w * qq
            dq[..., 0, 1] += 2.0 * mzg * qq
            dq[..., 1, 0] -= mzg * qq
            dq[..., 1, 1] -= mzg * w
        return q, dq

    def quadratic_force(self, x: np.ndarray) -> np.ndarray:
        """``q_c(x)`` in force units (the nonlinear part of ``h_c``)."""
        return self.quadratic_terms(x)[0]

    def quadratic_force_jacobian(self, x: np.ndarray) -> np.ndarray:
        """``∂q_c/∂x`` (``(..., n, n)``)."""
        return self.quadratic_terms(x)[1]

    def scheduled(self, speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A(ū)`` (``(..., n, n)``) and ``B(ū)`` (``(..., n)``) at every speed of ``speeds`` (batched
        :meth:`at_speed`): ``ū ∂A/∂ū`` and ``ū² B/ū²`` for the fins, constant for surge."""
        s = np.asarray(speeds, dtype=float)
        if self.name == "surge":
            return (np.broadcast_to(self.A, s.shape + self.A.shape),
                    np.broadcast_to(self.B[:, 0], s.shape + (self.n,)))
        return s[..., None, None] * self.linear_per_speed, (s * s)[..., None] * self.B_per_speed2[:, 0]

    def g(self, x: np.ndarray) -> np.ndarray:
        """``g(x) = M_c⁻¹ q_c(x)`` (acceleration units)."""
        return self.quadratic_force(x) @ self.mass_inverse.T

    def g_jacobian(self, x: np.ndarray) -> np.ndarray:
        """``∂g/∂x = M_c⁻¹ ∂q_c/∂x``."""
        return self.mass_inverse @ self.quadratic_force_jacobian(x)

    def f(self, x: np.ndarray, u: np.ndarray | float, delta_cd: float | np.ndarray = 0.0,
          known: np.ndarray | None = None) -> np.ndarray:
        """``ẋ = (1 + δ_CD)(A x + g(x)) + B u + M_c⁻¹ d`` (``known`` = ``d`` as an acceleration).

        ``u`` is a scalar or has shape ``(...,)`` matching the batch axes of ``x``; ``known`` is
        already in acceleration units (as returned by :func:`channel_known_term`).
        """
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        delta = np.asarray(delta_cd, dtype=float)[..., None]
        out = (1.0 + delta) * (x @ self.A.T + self.g(x)) + u[..., None] * self.B[:, 0]
        return out if known is None else out + known

    def jacobian(self, x: np.ndarray, delta_cd: float = 0.0) -> np.ndarray:
        """``∂f/∂x = (1 + δ_CD)(A + ∂g/∂x)``."""
        return (1.0 + delta_cd) * (self.A + self.g_jacobian(x))

    def speed_derivative(self, x: np.ndarray, u: np.ndarray | float) -> np.ndarray:
        """``∂f/∂ū`` at ``(x, u)`` (δ_CD = 0): ``M_c⁻¹ (L_c x) + 2 ū B/ū² u``."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if self.name == "surge":
            return np.zeros_like(x)
        return x @ self.linear_per_speed.T + 2.0 * self.speed * u[..., None] * self.B_per_speed2[:, 0]

    def at_speed(self, speed: float) -> ChannelModel:
        """The same channel scheduled at another surge speed."""
        return _build(self, speed)


def _build(template: ChannelModel, speed: float) -> ChannelModel:
    if template.name == "surge":
        A, B = template.A, template.B
    else:
        A = speed * template.linear_per_speed
        B = speed * speed * template.B_per_speed2
    return ChannelModel(template.name, template.states, float(speed), template.mass, template.mass_inverse,
                        A, B, template.linear_per_speed, template.B_per_speed2, template._quad)


def channel_model(vehicle: VehicleParameters, name: str, u_bar: float = 1.0) -> ChannelModel:
    """Build the decoupled channel model (eqs. 19–23) at scheduled surge speed ``u_bar``.

    Parameters
    ----------
    vehicle
        Coefficients (the same object the plant uses).
    name
        ``"surge"``, ``"heading"`` or ``"depth"``.
    u_bar
        Scheduled surge speed ``ū`` (m/s); ignored by ``surge``.

    Returns
    -------
    ChannelModel
        ``A, B, g, ∂g/∂x`` and helpers.
    """
    _check_name(name)
    p = vehicle
    mass = _mass_block(vehicle, name)
    m_inv = np.linalg.inv(mass)
    lin = m_inv @ _linear_force_matrix(vehicle, name)
    b = (m_inv @ _control_vector(vehicle, name))[:, None]
    if name == "surge":
        quad: tuple[float, ...] = (p.X_uu,)
    elif name == "heading":
        quad = (p.Y_vv, p.Y_rr, p.N_vv, p.N_rr)
    else:
        quad = (p.Z_ww, p.Z_qq, p.M_ww, p.M_qq, p.mass * p.z_g)
    template = ChannelModel(name, CHANNEL_STATES[name], 0.0, mass, m_inv, np.zeros_like(lin), b, lin, b, quad)
    return _build(template, u_bar)


def channel_known_term(vehicle: VehicleParameters, name: str, pose: np.ndarray, velocity: np.ndarray,
                       thrust: float = 0.0) -> np.ndarray:
    """Known terms ``M_c⁻¹ d`` (``docs/design.md`` §8.1 a), from measurements, as a channel acceleration.

    - surge: cross-plane Coriolis ``(X_wq − m) w q + X_qq q² + (X_vr + m) v r + X_rr r²`` and
      ``−(W − B) sin θ``;
    - heading: cross-plane Coriolis ``−m z_g q r`` (sway);
    - depth: ``(W − B) cos θ`` (heave); restoring moment ``−z_g W sin θ``, cross-plane Coriolis
      ``m z_g v r`` and the inertial coupling ``−m z_g a_x`` (pitch), with ``a_x`` the surge
      acceleration the nominal surge model predicts from the measured state and the thrust
      (``a_x = (X_uu u|u| + surge known force + F_x)/(m − X_u̇)``).

    Parameters
    ----------
    vehicle
        Coefficients.
    pose, velocity
        Measured ``η`` (5) and ``ν`` (5).
    thrust
        The surge force ``F_x`` applied over the step (depth only).
    """
    _check_name(name)
    p, m = vehicle, vehicle.mass
    u, v, w, q, r = (float(c) for c in velocity)
    theta = float(pose[3])
    w_minus_b = p.weight - p.buoyancy
    surge_force = ((p.X_wq - m) * w * q + p.X_qq * q * q + (p.X_vr + m) * v * r + p.X_rr * r * r
                   - w_minus_b * np.sin(theta))
    if name == "surge":
        force = np.array([surge_force])
    elif name == "heading":
        force = np.array([-m * p.z_g * q * r, 0.0])
    else:
        a_x = (p.X_uu * u * abs(u) + surge_force + thrust) / (m - p.X_udot)
        force = np.array([w_minus_b * np.cos(theta),
                          -p.z_g * p.weight * np.sin(theta) + m * p.z_g * v * r - m * p.z_g * a_x])
    return np.linalg.solve(_mass_block(vehicle, name), force)


def channel_force(vehicle: VehicleParameters, name: str, x: np.ndarray, u: float, u_bar: float) -> np.ndarray:
    """``M_c ẋ`` of the channel model (δ_CD = 0, no known term): ``h_c(x; ū) + b_c(ū) u`` in force units."""
    model = channel_model(vehicle, name, u_bar)
    return model.mass @ model.f(np.asarray(x, dtype=float), u)
