"""Process model of the ocean-current EKF: the filter-state layout, the kinetic model and its predictor.

The filter state is ``x = (ν (5), V_c (3), b (5), s (1))`` (:mod:`.current_estimator`). This module
holds the model ``ẋ = f(x, η, τ)`` (Fossen 2021, ch. 10: the relative-velocity kinetics with
``(1 + s) h(ν_r)``, the force biases ``b`` and the transport ``ν̇_c = −ω × ν_c``; random walks for
``V_c``, ``b`` and ``s``), its analytic Jacobian ``∂f/∂x`` (:func:`hydrodynamic_jacobian` for the
``h`` part), the discrete process noise ``Q_d`` and the predictor of the discrete EKF
(Fossen 2021, ch. 13): ``Φ = I + T ∂f/∂x``, ``P⁻ = Φ P Φᵀ + Q_d``, the mean by the explicit
midpoint rule with the measured pose interpolated to mid-interval.
"""

from __future__ import annotations

import math

import numpy as np

from auv_drake.control.estimation.estimator_config import EstimatorConfig
from auv_drake.model.dynamics import VELOCITY_SIZE, hydrodynamic_forces
from auv_drake.model.vehicle import VehicleParameters

__all__ = [
    "FILTER_STATE_SIZE",
    "VELOCITY_STATES",
    "CURRENT_STATES",
    "FORCE_BIAS_STATES",
    "SCALE_INDEX",
    "hydrodynamic_jacobian",
    "FilterProcessModel",
]

_NV = VELOCITY_SIZE  # 5 velocity states
_NC = 3  # current states
_NB = VELOCITY_SIZE  # force-bias states
FILTER_STATE_SIZE = _NV + _NC + _NB + 1
"""14: ``ν``, ``V_c``, ``b``, ``s``."""
VELOCITY_STATES = slice(0, _NV)
"""Where ``ν`` (5) lies in the filter state."""
CURRENT_STATES = slice(_NV, _NV + _NC)
"""Where ``V_c`` (3, NED, m/s) lies in the filter state."""
FORCE_BIAS_STATES = slice(_NV + _NC, _NV + _NC + _NB)
"""Where ``b`` (5 body-frame generalised force biases) lies in the filter state."""
SCALE_INDEX = FILTER_STATE_SIZE - 1
"""The index of the hydrodynamic scale error ``s`` in the filter state."""


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def hydrodynamic_jacobian(
    vehicle: VehicleParameters, velocity: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """``∂h/∂ν`` (5 x 5) of :func:`auv_drake.model.dynamics.hydrodynamic_forces`, analytically.

    Parameters
    ----------
    vehicle
        Coefficients.
    velocity
        ``ν`` (here the relative velocity ``ν_r``) at which to differentiate.
    out
        Optional preallocated 5 x 5 array, overwritten and returned.

    Returns
    -------
    numpy.ndarray
        Row ``i``, column ``j``: ``∂h_i / ∂ν_j`` (``d(x|x|)/dx = 2|x|``).
    """
    p = vehicle
    m, zg = p.mass, p.z_g
    u, v, w, q, r = (float(a) for a in velocity)
    au, av, aw, aq, ar = abs(u), abs(v), abs(w), abs(q), abs(r)
    jac = np.empty((5, 5)) if out is None else out
    jac[0, 0] = 2.0 * p.X_uu * au
    jac[0, 1] = (p.X_vr + m) * r
    jac[0, 2] = (p.X_wq - m) * q
    jac[0, 3] = (p.X_wq - m) * w + 2.0 * p.X_qq * q
    jac[0, 4] = (p.X_vr + m) * v + 2.0 * p.X_rr * r
    jac[1, 0] = p.Y_uv * v + (p.Y_ur - m) * r
    jac[1, 1] = 2.0 * p.Y_vv * av + p.Y_uv * u
    jac[1, 2] = 0.0
    jac[1, 3] = -m * zg * r
    jac[1, 4] = 2.0 * p.Y_rr * ar + (p.Y_ur - m) * u - m * zg * q
    jac[2, 0] = p.Z_uw * w + (p.Z_uq + m) * q
    jac[2, 1] = 0.0
    jac[2, 2] = 2.0 * p.Z_ww * aw + p.Z_uw * u
    jac[2, 3] = 2.0 * p.Z_qq * aq + (p.Z_uq + m) * u + 2.0 * m * zg * q
    jac[2, 4] = 0.0
    jac[3, 0] = p.M_uw * w + p.M_uq * q
    jac[3, 1] = m * zg * r
    jac[3, 2] = 2.0 * p.M_ww * aw + p.M_uw * u - m * zg * q
    jac[3, 3] = 2.0 * p.M_qq * aq + p.M_uq * u - m * zg * w
    jac[3, 4] = m * zg * v
    jac[4, 0] = p.N_uv * v + p.N_ur * r
    jac[4, 1] = 2.0 * p.N_vv * av + p.N_uv * u
    jac[4, 2] = 0.0
    jac[4, 3] = 0.0
    jac[4, 4] = 2.0 * p.N_rr * ar + p.N_ur * u
    return jac


class FilterProcessModel:
    """``ẋ = f(x, η, τ)``, ``∂f/∂x`` and the EKF predictor of the current filter (module docstring).

    ``Q_d = blkdiag(T² M⁻¹ diag(σ_f²) M⁻ᵀ, T diag(σ_c²), T diag(σ_b²), T σ_s²)`` with the current's
    random walk ``water_track_current_random_walk_m_s`` when ``config.water_track``, else
    ``current_random_walk_m_s``.

    Parameters
    ----------
    vehicle
        Nominal coefficients (the model scales their hydrodynamic terms by ``1 + ŝ``).
    config
        The random-walk intensities and the force noise.
    period
        Update period ``T`` (s).
    """

    def __init__(self, vehicle: VehicleParameters, config: EstimatorConfig, period: float) -> None:
        cfg = config
        p = vehicle
        self._vehicle = vehicle
        self._period = float(period)
        self.m_inv = np.linalg.inv(vehicle.mass_matrix())
        """``M⁻¹`` (5 x 5)."""
        t = self._period
        self.process_noise = np.zeros((FILTER_STATE_SIZE, FILTER_STATE_SIZE))
        """``Q_d`` (14 x 14)."""
        q_d = self.process_noise
        sigma_f = np.asarray(cfg.force_noise_std, dtype=float)
        q_d[VELOCITY_STATES, VELOCITY_STATES] = t * t * self.m_inv @ np.diag(sigma_f**2) @ self.m_inv.T
        walk = cfg.water_track_current_random_walk_m_s if cfg.water_track else cfg.current_random_walk_m_s
        q_d[CURRENT_STATES, CURRENT_STATES] = t * np.diag(np.asarray(walk, dtype=float) ** 2)
        q_d[FORCE_BIAS_STATES, FORCE_BIAS_STATES] = t * np.diag(
            np.asarray(cfg.force_bias_random_walk, dtype=float) ** 2)
        q_d[SCALE_INDEX, SCALE_INDEX] = t * float(cfg.hydrodynamic_scale_random_walk) ** 2
        self._w_minus_b = p.weight - p.buoyancy
        self._zg_w = p.z_g * p.weight
        # Preallocated work arrays of the hot path.
        self._fin_coefficients = tuple(float(getattr(p, name)) for name in ("Y_uudr", "N_uudr", "Z_uuds", "M_uuds"))
        self._jh = np.empty((_NV, _NV))
        self._phi = np.eye(FILTER_STATE_SIZE)  # rows 5.. stay identity (random walks)
        self._eye5 = np.eye(_NV)

    def derivative_and_jacobian(
        self, pose: np.ndarray, x: np.ndarray, actuation: np.ndarray, jacobian: np.ndarray | None = None
    ) -> np.ndarray:
        """Filter model ``ẋ = f(x, η, τ)`` and, if ``jacobian`` (14 x 14) is given, ``∂f/∂x`` into it.

        Parameters
        ----------
        pose
            ``η`` (5) at which ``R(η)`` is evaluated.
        x
            Filter state ``(ν, V_c, b, s)`` (14).
        actuation
            Saturated ``τ`` (3).
        jacobian
            Optional output array for ``∂f/∂x``; only its first five rows are written (the random-walk
            rows of ``V_c``, ``b`` and ``s`` are zero).

        Returns
        -------
        numpy.ndarray
            ``ν̇`` (5; ``V̇_c = ḃ = ṡ = 0``).
        """
        y_d, n_d, z_d, m_d = self._fin_coefficients
        theta, psi = float(pose[3]), float(pose[4])
        ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
        c_n, c_e, c_d = float(x[5]), float(x[6]), float(x[7])
        # body-frame current n = R(η)ᵀ V_c, R = R_z(ψ) R_y(θ) as in dynamics.rotation_earth_from_body
        n0 = cp * ct * c_n + sp * ct * c_e - st * c_d
        n1 = -sp * c_n + cp * c_e
        n2 = cp * st * c_n + sp * st * c_e + ct * c_d
        u, v, w, q, r = float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4])
        ur, vr, wr = u - n0, v - n1, w - n2
        f_x, d_r, d_s = float(actuation[0]), float(actuation[1]), float(actuation[2])
        scale = 1.0 + float(x[SCALE_INDEX])
        uu = ur * ur
        wb = self._w_minus_b
        relative = (ur, vr, wr, q, r)
        hydro = hydrodynamic_forces(self._vehicle, relative)  # h(ν_r): the part δ_CD scales
        # (1 + s) h(ν_r) + f_hs(θ) + G(u_r) τ + b
        forces = scale * hydro
        forces[0] += f_x - wb * st
        forces[1] += y_d * uu * d_r
        forces[2] += wb * ct + z_d * uu * d_s
        forces[3] += m_d * uu * d_s - self._zg_w * st
        forces[4] += n_d * uu * d_r
        forces += x[FORCE_BIAS_STATES]
        deriv = self.m_inv @ forces
        # ν̇_c = −ω × ν_c with ω = (0, q, r), as in the plant (Fossen 2021, ch. 10: ν̇_c = −S(ω) ν_c)
        deriv[0] += r * n1 - q * n2
        deriv[1] -= r * n0
        deriv[2] += q * n0
        if jacobian is not None:
            # ∂((1 + s) h(ν_r) + G(u_r) τ)/∂ν_r, analytic: the fin terms are not scaled
            jh = hydrodynamic_jacobian(self._vehicle, relative, out=self._jh)
            jh *= scale
            jh[1, 0] += 2.0 * y_d * ur * d_r
            jh[2, 0] += 2.0 * z_d * ur * d_s
            jh[3, 0] += 2.0 * m_d * ur * d_s
            jh[4, 0] += 2.0 * n_d * ur * d_r
            a_nu = self.m_inv @ jh
            a_c = -a_nu[:, :3]
            # ∂ν̇/∂V_c = (−M⁻¹ (∂h/∂ν_r)[:, :3] + [∂(−ω × n)/∂n; 0]) Rᵀ
            rt = np.array([[cp * ct, sp * ct, -st], [-sp, cp, 0.0], [cp * st, sp * st, ct]])
            a_c[0, 1] += r
            a_c[0, 2] -= q
            a_c[1, 0] -= r
            a_c[2, 0] += q
            jacobian[:_NV, CURRENT_STATES] = a_c @ rt
            # ∂(−ω × n)/∂(q, r)
            a_nu[0, 3] -= n2
            a_nu[0, 4] += n1
            a_nu[1, 4] -= n0
            a_nu[2, 3] += n0
            jacobian[:_NV, VELOCITY_STATES] = a_nu
            jacobian[:_NV, FORCE_BIAS_STATES] = self.m_inv
            # ∂ν̇/∂s = M⁻¹ h(ν_r)
            jacobian[:_NV, SCALE_INDEX] = self.m_inv @ hydro
        return deriv

    def predict(self, x: np.ndarray, p: np.ndarray, pose: np.ndarray, pose_next: np.ndarray,
                actuation: np.ndarray) -> np.ndarray:
        """The predictor over one period: ``x`` advanced in place, ``P⁻`` returned.

        ``Φ = I + T ∂f/∂x`` at ``(x̂_{k−1}, η_{k−1})`` (Fossen's Euler-discretised EKF) and
        ``P⁻ = Φ P Φᵀ + Q_d``; the mean with the explicit midpoint rule, the (measured, exogenous)
        pose interpolated to mid-interval (the yaw along the shorter arc).

        Parameters
        ----------
        x
            ``x̂_{k−1}`` (14), overwritten with ``x̂⁻_k``.
        p
            ``P_{k−1}`` (14 x 14), read only.
        pose, pose_next
            The measured poses ``η_{k−1}`` and ``η_k`` (5 each).
        actuation
            The saturated ``τ_{k−1}`` (3).

        Returns
        -------
        numpy.ndarray
            ``P⁻_k`` (14 x 14, a new array).
        """
        phi, t = self._phi, self._period
        deriv = self.derivative_and_jacobian(pose, x, actuation, phi)
        phi[:_NV, :] *= t
        phi[:_NV, :_NV] += self._eye5
        pose_mid = 0.5 * (pose + pose_next)
        pose_mid[4] = pose[4] + 0.5 * _wrap(float(pose_next[4] - pose[4]))
        x_mid = x.copy()
        x_mid[:_NV] += (0.5 * t) * deriv
        x[:_NV] += t * self.derivative_and_jacobian(pose_mid, x_mid, actuation)
        p_pred = phi @ p @ phi.T
        p_pred += self.process_noise
        return p_pred
