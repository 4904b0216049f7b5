"""The 5-DOF AUV model (paper eqs. 17–18, ``docs/design.md`` §2) as pure numpy functions (no Drake).

State ``x = (η, ν)`` with pose ``η = (x, y, z, θ, ψ)`` (NED earth frame, roll neglected) and body
velocity ``ν = (u, v, w, q, r)``; input ``τ = (F_x, δ_r, δ_s)``.

Kinetics (eq. 18; ``docs/design.md`` §2.3)::

    M ν̇ = (1 + δ_CD) h(ν) + f_hs(θ) + G(u) τ + τ_d(t)

An ocean current enters through the relative velocity ``ν_r = ν − ν_c``, with
``ν_c = (R(η)ᵀ V_c, 0, 0)`` the body-frame image of a constant, irrotational earth-frame current
``V_c``: hydrodynamics and fin lift see ``ν_r``, kinematics see ``ν``. For such a current
(Fossen 2011, §10.3) ``M ν̇_r = (1 + δ_CD) h(ν_r) + f_hs + G(u_r) τ + τ_d`` and
``ν̇ = ν̇_r + ν̇_c`` with ``ν̇_c = −ω × ν_c``. With ``V_c = 0`` this is exactly the still-water model.
"""

from __future__ import annotations

import numpy as np

from auv_drake.model.vehicle import VehicleParameters

__all__ = [
    "POSE_SIZE",
    "VELOCITY_SIZE",
    "STATE_SIZE",
    "ACTUATION_SIZE",
    "rotation_earth_from_body",
    "kinematics_matrix",
    "pose_derivative",
    "hydrodynamic_forces",
    "extended_hydrodynamic_forces",
    "restoring_forces",
    "control_forces",
    "body_current_velocity",
    "velocity_derivative",
    "state_derivative",
    "saturate_actuation",
    "wrap_angle",
]

POSE_SIZE = 5
VELOCITY_SIZE = 5
STATE_SIZE = 10
ACTUATION_SIZE = 3


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to (−π, π] (used where angles are compared, never on the state)."""
    wrapped = np.mod(np.asarray(angle) + np.pi, 2.0 * np.pi) - np.pi
    wrapped = np.where(wrapped == -np.pi, np.pi, wrapped)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def rotation_earth_from_body(theta: float, psi: float) -> np.ndarray:
    """Rotation ``R = R_z(ψ) R_y(θ)`` from body to NED axes (roll φ = 0)."""
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array([[cp * ct, -sp, cp * st], [sp * ct, cp, sp * st], [-st, 0.0, ct]])


def kinematics_matrix(pose: np.ndarray) -> np.ndarray:
    """The 5x5 ``J(η)`` (paper eq. 17, corrected: ``docs/design.md`` §2.2): ``η̇ = J(η) ν``."""
    theta, psi = pose[3], pose[4]
    jac = np.zeros((POSE_SIZE, VELOCITY_SIZE))
    jac[:3, :3] = rotation_earth_from_body(theta, psi)
    jac[3, 3] = 1.0
    jac[4, 4] = 1.0 / np.cos(theta)
    return jac


def pose_derivative(pose: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """``η̇ = J(η) ν`` (corrected eq. 17)."""
    theta, psi = pose[3], pose[4]
    u, v, w, q, r = velocity
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array(
        [
            cp * ct * u - sp * v + cp * st * w,
            sp * ct * u + cp * v + sp * st * w,
            -st * u + ct * w,
            q,
            r / ct,
        ]
    )


def hydrodynamic_forces(vehicle: VehicleParameters, velocity: np.ndarray) -> np.ndarray:
    """``h(ν)``: every velocity-dependent Coriolis, damping and lift term (``docs/design.md`` §2.3)."""
    p = vehicle
    m, zg = p.mass, p.z_g
    u, v, w, q, r = velocity
    forces = np.array(
        [
            p.X_uu * u * abs(u)
            + (p.X_wq - m) * w * q
            + p.X_qq * q * q
            + (p.X_vr + m) * v * r
            + p.X_rr * r * r,
            p.Y_vv * v * abs(v)
            + p.Y_rr * r * abs(r)
            + p.Y_uv * u * v
            + (p.Y_ur - m) * u * r
            - m * zg * q * r,
            p.Z_ww * w * abs(w)
            + p.Z_qq * q * abs(q)
            + p.Z_uw * u * w
            + (p.Z_uq + m) * u * q
            + m * zg * q * q,
            p.M_ww * w * abs(w)
            + p.M_qq * q * abs(q)
            + p.M_uw * u * w
            + p.M_uq * u * q
            + m * zg * (v * r - w * q),
            p.N_vv * v * abs(v) + p.N_rr * r * abs(r) + p.N_uv * u * v + p.N_ur * u * r,
        ]
    )
    if p.extended_hydrodynamics:
        forces = forces + extended_hydrodynamic_forces(p, velocity)
    return forces


def extended_hydrodynamic_forces(vehicle: VehicleParameters, velocity: np.ndarray) -> np.ndarray:
    """The optional terms of ``h(ν)`` (``docs/design.md`` §2.1): zero for Prestero's data.

    - linear damping ``X_u e^{−k U} u, Y_v e^{−k U} v, …`` with ``U = |(u, v, w)|`` and a fade rate
      ``k`` per term;
    - strip-theory cross-flow drag on sway and yaw, ``Y = −c Σ_i |v + x_i r|(v + x_i r) Δx`` and
      ``N = −c Σ_i x_i |v + x_i r|(v + x_i r) Δx``;
    - vertical-plane hull lift and drag of a low-aspect-ratio wing (angle of attack
      ``α = atan2(w, u)``, ``C_L = C_Lα α`` with ``C_Lα = π AR / (1 + √(1 + (AR/2)²))``,
      ``C_D = C_D0 + C_L² / (π e AR)``), rotated from flow to body axes.
    """
    p = vehicle
    u, v, w, q, r = velocity
    out = np.zeros(5)
    if p.X_u or p.Y_v or p.Z_w or p.M_q or p.N_r:
        speed = float(np.sqrt(u * u + v * v + w * w))
        for row, (coeff, fade, value) in enumerate(
            ((p.X_u, p.X_u_fade, u), (p.Y_v, p.Y_v_fade, v), (p.Z_w, p.Z_w_fade, w), (p.M_q, p.M_q_fade, q),
             (p.N_r, p.N_r_fade, r))
        ):
            if coeff:
                out[row] += coeff * np.exp(-fade * speed) * value
    if p.crossflow_coefficient:
        x = np.asarray(p.crossflow_stations)
        flow = v + x * r
        drag = np.abs(flow) * flow * p.crossflow_strip_width
        out[1] -= p.crossflow_coefficient * float(drag.sum())
        out[4] -= p.crossflow_coefficient * float((x * drag).sum())
    if p.liftdrag_area:
        alpha = float(np.arctan2(w, u))
        aspect = p.liftdrag_span ** 2 / p.liftdrag_area
        lift_slope = np.pi * aspect / (1.0 + np.sqrt(1.0 + (aspect / 2.0) ** 2))
        c_lift = lift_slope * alpha
        c_drag = p.liftdrag_cd0 + c_lift ** 2 / (np.pi * p.liftdrag_oswald * aspect)
        pressure = 0.5 * p.liftdrag_rho * (u * u + v * v + w * w) * p.liftdrag_area
        drag, lift = pressure * c_drag, pressure * c_lift
        out[0] += -np.cos(alpha) * drag + np.sin(alpha) * lift
        out[2] += -np.sin(alpha) * drag - np.cos(alpha) * lift
    return out


def restoring_forces(vehicle: VehicleParameters, theta: float) -> np.ndarray:
    """``f_hs(θ)``: hydrostatics, roll neglected (``docs/design.md`` §2.3)."""
    w_minus_b = vehicle.weight - vehicle.buoyancy
    return np.array(
        [
            -w_minus_b * np.sin(theta),
            0.0,
            w_minus_b * np.cos(theta),
            -vehicle.z_g * vehicle.weight * np.sin(theta),
            0.0,
        ]
    )


def control_forces(vehicle: VehicleParameters, surge: float, actuation: np.ndarray) -> np.ndarray:
    """``G(u) τ``: thrust and fin lift at surge speed ``u`` (``docs/design.md`` §2.3)."""
    f_x, delta_r, delta_s = actuation
    uu = surge * surge
    forces = np.array(
        [
            f_x,
            vehicle.Y_uudr * uu * delta_r,
            vehicle.Z_uuds * uu * delta_s,
            vehicle.M_uuds * uu * delta_s,
            vehicle.N_uudr * uu * delta_r,
        ]
    )
    if vehicle.fin_drag:  # optional (docs/design.md §2.1): zero for Prestero's data
        forces[0] += uu * (vehicle.X_uudrdr * delta_r * delta_r + vehicle.X_uudsds * delta_s * delta_s)
    return forces


def body_current_velocity(pose: np.ndarray, current_earth: np.ndarray) -> np.ndarray:
    """``ν_c = (R(η)ᵀ V_c, 0, 0)``: the earth-frame current seen in body axes."""
    linear = rotation_earth_from_body(pose[3], pose[4]).T @ np.asarray(current_earth, dtype=float)
    return np.array([linear[0], linear[1], linear[2], 0.0, 0.0])


def velocity_derivative(
    vehicle: VehicleParameters,
    pose: np.ndarray,
    velocity: np.ndarray,
    actuation: np.ndarray,
    disturbance: np.ndarray,
    delta_cd: float = 0.0,
    current_earth: np.ndarray | None = None,
    mass_matrix_inverse: np.ndarray | None = None,
) -> np.ndarray:
    """``ν̇`` from the kinetics (eq. 18), with the current through the relative velocity.

    Parameters
    ----------
    vehicle
        Coefficients.
    pose, velocity
        ``η`` (5) and ``ν`` (5).
    actuation
        ``τ = (F_x, δ_r, δ_s)``, already saturated.
    disturbance
        ``τ_d`` (5 generalised forces: N, N, N, N m, N m).
    delta_cd
        Multiplicative uncertainty on ``h`` (the plant's ``δ_CD``, ``plant.delta_cd`` or
        ``vehicle.delta_cd``; 0 in every model).
    current_earth
        Earth-frame current velocity ``V_c`` (3, m/s), or ``None`` for still water.
    mass_matrix_inverse
        ``M⁻¹`` if the caller has it cached.
    """
    m_inv = np.linalg.inv(vehicle.mass_matrix()) if mass_matrix_inverse is None else mass_matrix_inverse
    if current_earth is None or not np.any(current_earth):
        relative = velocity
        current_rate = np.zeros(VELOCITY_SIZE)
    else:
        nu_c = body_current_velocity(pose, current_earth)
        relative = velocity - nu_c
        omega = np.array([0.0, velocity[3], velocity[4]])
        current_rate = np.zeros(VELOCITY_SIZE)
        current_rate[:3] = -np.cross(omega, nu_c[:3])
    forces = (
        (1.0 + delta_cd) * hydrodynamic_forces(vehicle, relative)
        + restoring_forces(vehicle, pose[3])
        + control_forces(vehicle, relative[0], actuation)
        + disturbance
    )
    return m_inv @ forces + current_rate


def state_derivative(
    vehicle: VehicleParameters,
    state: np.ndarray,
    actuation: np.ndarray,
    disturbance: np.ndarray | None = None,
    delta_cd: float = 0.0,
    current_earth: np.ndarray | None = None,
    mass_matrix_inverse: np.ndarray | None = None,
) -> np.ndarray:
    """``ẋ = (J(η) ν, ν̇)`` for the 10-state model (eqs. 17–18)."""
    pose, velocity = state[:POSE_SIZE], state[POSE_SIZE:]
    tau_d = np.zeros(VELOCITY_SIZE) if disturbance is None else disturbance
    return np.concatenate(
        [
            pose_derivative(pose, velocity),
            velocity_derivative(
                vehicle, pose, velocity, actuation, tau_d, delta_cd, current_earth, mass_matrix_inverse
            ),
        ]
    )


def saturate_actuation(actuation: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Clip ``τ`` component-wise to ``|τ_i| ≤ limits_i``."""
    return np.clip(actuation, -limits, limits)
