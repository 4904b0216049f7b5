"""The path guidance's prediction model: path-frame errors stepped over the horizon (numpy path).

The condensed prediction of :class:`~auv_drake.control.guidance.path_guidance.UnderactuatedGuidance`
(its ``reference=True`` update; :mod:`auv_drake.control.guidance.kernels` computes the same in one
compiled call) for an underactuated vehicle:

* **Sway and heave are predicted, not decided**: from the measurement, the steady sideslip of the
  heading channel in a turn and the rotation of the (estimated) current with the heading::

      v_k = v_m + k_v (r_k − r_m) − u_c (ψ_k − ψ_m),      w_k = w_m + k_w (q_k − q_m)

  where ``k_v = v/r`` (``k_w = w/q``) is the steady state of the heading (depth) channel model of
  eqs. (19)–(23), a speed-independent ratio (:func:`steady_sideslip_ratios`), and ``u_c`` the
  body-frame surge component of the current estimate.
* **Errors in the path frame of the timed reference** ``η_r(t + kh)`` (rotation
  ``R_r = R(θ_r, ψ_r)``), ``e = (R_rᵀ(p − p_r), θ − θ_r, ψ − ψ_r)``. The horizontal velocity in the
  path frame, ``(u cos e_ψ − v sin e_ψ, u sin e_ψ + v cos e_ψ)``, is linearised about the measured
  course error ``ē = e_ψ,0`` (not about the path's tangent: a vehicle crabbing ``ē`` = 10–20° into a
  0.2–0.3 m/s cross current would read, to first order about zero, a drift of ``v̄ ē²/2`` ≈ 3–14
  mm/s it does not have, which the integral states would have to hold and re-learn at every change
  of speed or of heading to the current; ``ē`` is limited to the largest crab the current estimate
  can demand, plus ``crab_linearisation_margin_deg``: :func:`crab_linearisation_angle`); the pitch
  plane stays first order about the reference
  (``R_rᵀ R(θ, ψ) ≈ R_z(e_ψ) R_y(e_θ)``). With ``c = cos ē, s = sin ē``::

      ė_x = c u − s v − (ū s + v̄ c)(e_ψ − ē) + w̄ e_θ − U_r + r_r e_y − q_r e_z
      ė_y = s u + c v + (ū c − v̄ s)(e_ψ − ē) − r_r e_x
      ė_z = w − ū e_θ + q_r e_x
      ė_θ = q − q_r,      ė_ψ = r / cos θ_r − ψ̇_r

  (at ``ē = 0``: ``ė_x = u − U_r − v̄ e_ψ + …``, ``ė_y = v + ū e_ψ − …``), with ``U_r, q_r, r_r``
  the reference path's speed and rates, ``ū, v̄, w̄`` the linearisation speeds (the previous plan's
  surge, the measured sway and heave) and a step ``h`` that takes the
  vehicle's direction at mid-step: in ``ė_y`` and ``ė_z`` the angle errors are
  ``e_ψ + (h/2) r / cos θ_r`` and ``e_θ + (h/2) q`` (the vehicle turns within the step as the
  reference frame does; the exact frame stepping below carries the frame's turn, an explicit Euler
  step on the heading would leave a drift of ``U r h²/2`` per step to the outside of a turn).

:class:`PathPrediction` holds the constant entries of the per-stage maps; :meth:`PathPrediction.predict`
returns the cost outputs ``y = y_0 + Y z`` in the moves ``z``.
"""

from __future__ import annotations

import math

import numpy as np

from auv_drake.control.config import UnderactuatedGuidanceConfig
from auv_drake.model.channels import channel_model
from auv_drake.model.dynamics import POSE_SIZE, STATE_SIZE, rotation_earth_from_body, wrap_angle
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["MIN_LINEARISATION_SPEED", "PathPrediction", "crab_linearisation_angle", "reference_frame_errors",
           "steady_sideslip_ratios"]

MIN_LINEARISATION_SPEED = 0.3  # m/s: floor of ū in v/ū, w/ū and ū e_ψ (start-up from rest)


def _rotations(theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """``R(θ, ψ) = R_z(ψ) R_y(θ)`` for each sample (K, 3, 3)."""
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    rotations = np.empty((theta.size, 3, 3))
    rotations[:, 0, 0], rotations[:, 0, 1], rotations[:, 0, 2] = cp * ct, -sp, cp * st
    rotations[:, 1, 0], rotations[:, 1, 1], rotations[:, 1, 2] = sp * ct, cp, sp * st
    rotations[:, 2, 0], rotations[:, 2, 1], rotations[:, 2, 2] = -st, 0.0, ct
    return rotations


def steady_sideslip_ratios(vehicle: VehicleParameters, speed: float = 1.0) -> tuple[float, float]:
    """``(k_v, k_w)``: steady sway per yaw rate and heave per pitch rate of the channel models.

    For the heading channel ``A (v, r) + B δ_r = 0`` (eqs. 19–23 at ``ū``) eliminates ``δ_r`` to
    ``v = k_v r``; likewise ``w = k_w q`` for depth (restoring moment left out). ``A`` scales with
    ``ū`` and ``B`` with ``ū²``, so the ratios do not depend on the speed.
    """
    ratios = []
    for name in ("heading", "depth"):
        model = channel_model(vehicle, name, speed)
        a, b = model.A, model.B[:, 0]
        c = b[0] / b[1]
        ratios.append(float(-(a[0, 1] - c * a[1, 1]) / (a[0, 0] - c * a[1, 0])))
    return ratios[0], ratios[1]


def reference_frame_errors(state: np.ndarray, reference_pose: np.ndarray) -> np.ndarray:
    """``e = (R_rᵀ(p − p_r), θ − θ_r, ψ − ψ_r)`` with the angle errors wrapped to (−π, π]."""
    th, ps = reference_pose[3], reference_pose[4]
    e = np.empty(5)
    e[:3] = rotation_earth_from_body(th, ps).T @ (state[:3] - reference_pose[:3])
    e[3] = math.remainder(state[3] - th, 2.0 * math.pi)
    e[4] = math.remainder(state[4] - ps, 2.0 * math.pi)
    return e


def crab_linearisation_angle(course_error: float, current: np.ndarray, surge: float, margin: float) -> float:
    """``ē``: the measured course error ``e_ψ,0`` about which the horizontal velocity is linearised,
    limited to ``asin(‖V_c,xy‖ / ū_0) + margin``, the largest crab the current estimate can demand at
    the planned surge ``ū_0`` (module docstring). Near the path the vehicle flies at its crab and the
    linearisation is exact there; released across the path (60–90° off) the model stays linear about
    that crab, so the QP does not read, from the heading of the moment, that the surge hardly
    advances along the path and slow the approach to the floor."""
    current_speed = math.sqrt(float(current[0]) ** 2 + float(current[1]) ** 2)
    limit = math.asin(min(current_speed / max(surge, MIN_LINEARISATION_SPEED), 1.0)) + margin
    return min(max(course_error, -limit), limit)


def _cost_outputs(gains: np.ndarray, states: np.ndarray, u_lin: np.ndarray, v_lin: float, u_c: float,
                  v_aff: np.ndarray, w_aff: float, k_v: float, k_w: float) -> tuple[np.ndarray, np.ndarray]:
    """The stacked cost outputs ``(Y, y0)`` (5N × n_z, 5N) from the stage states ``x_{k+1}``: their
    gains ``∂x_{k+1}/∂z`` (N, 8, n_z) and affine parts (N, 8); the position errors, then the
    flight-path and course errors at the realised rates.

    The course error over ground ``e_ψ + atan2(v, u)`` is linearised about ``(v̄, ū)``:
    ``e_ψ + atan2(v̄, ū) + (ū (v − v̄) − v̄ (u − ū)) / (ū² + v̄²)`` (``e_ψ + v/ū`` at ``v̄ = 0``)."""
    n, _, nz = gains.shape
    inv_u = (1.0 / u_lin)[:, None]
    Y = np.empty((n, 5, nz))
    y0 = np.empty((n, 5))
    Y[:, :3] = gains[:, :3]
    y0[:, :3] = states[:, :3]
    # flight-path error e_θ − w/ū with w = w_aff + k_w q (realised q)
    Y[:, 3] = gains[:, 3] - (k_w * inv_u) * gains[:, 6]
    y0[:, 3] = states[:, 3] - inv_u[:, 0] * (w_aff + k_w * states[:, 6])
    # course error with v = v_aff + k_v r − u_c e_ψ (realised r and u)
    norm = u_lin * u_lin + v_lin * v_lin
    du = (u_lin / norm)[:, None]
    dv = (v_lin / norm)[:, None]
    Y[:, 4] = gains[:, 4] * (1.0 - du * u_c) + (k_v * du) * gains[:, 7] - dv * gains[:, 5]
    y0[:, 4] = (states[:, 4] * (1.0 - du[:, 0] * u_c) + du[:, 0] * (v_aff + k_v * states[:, 7])
                - dv[:, 0] * states[:, 5] + np.arctan2(v_lin, u_lin))
    return Y.reshape(5 * n, nz), y0.reshape(-1)


class PathPrediction:
    """The condensed prediction of the path-frame errors over the horizon (module docstring).

    Parameters
    ----------
    law
        The guidance law's section (the grid ``prediction_period_s``, ``move_blocks`` and the
        channels' ``response_time_s``).
    k_v, k_w
        The steady sideslip ratios (:func:`steady_sideslip_ratios`).
    """

    def __init__(self, law: UnderactuatedGuidanceConfig, k_v: float, k_w: float) -> None:
        self.step_length = h = float(law.prediction_period_s)
        blocks = tuple(int(b) for b in law.move_blocks)
        self.horizon = n = sum(blocks)  # N stages of h
        m = len(blocks)
        self.n_z = nz = 3 * m
        self.k_v, self.k_w = k_v, k_w
        self.crab_margin = math.radians(float(law.crab_linearisation_margin_deg))
        """The margin of :func:`crab_linearisation_angle` (rad)."""
        self.lag = 1.0 - np.exp(-self.step_length / np.asarray(law.response_time_s, float))
        """The realised rates' first-order lags ``α`` per stage of ``h`` (u, q, r)."""
        # a_k = (Bl z)_k: stage k uses move j(k)
        self.stage_move = np.repeat(np.arange(m), blocks)
        self.blocking = np.zeros((3 * n, nz))
        for k, j in enumerate(self.stage_move):
            self.blocking[3 * k:3 * k + 3, 3 * j:3 * j + 3] = np.eye(3)
        # constant entries of the per-stage maps of :meth:`predict` (copied, then filled)
        self._velocity_map0 = np.zeros((n, 3, 8))
        self._velocity_map0[:, 0, 0] = self._velocity_map0[:, 1, 1] = self._velocity_map0[:, 2, 2] = 1.0
        self._velocity_map0[:, 0, 5] = h
        self._phi0 = np.zeros((n, 8, 8))
        self._phi0[:, 3, 3], self._phi0[:, 3, 6] = 1.0, h
        self._phi0[:, 4, 4] = 1.0
        self._phi0[:, 5:, 5:] = np.diag(1.0 - self.lag)
        self._forced0 = np.zeros((n, 8, nz + 1))
        self._forced0[:, 5:, :nz] = self.lag[:, None] * self.blocking.reshape(n, 3, nz)

    def predict(self, state: np.ndarray, preview: np.ndarray, current: np.ndarray, plan_u: np.ndarray,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """Condensed prediction of the cost outputs ``y_k`` (k = 1 … N) in the moves ``z``.

        Returns ``(Y, y0, a_ref, e0, (G, g0))``: stacked outputs ``y = y0 + Y z`` (5N; per stage the
        position errors and the flight-path and course errors, without the integral term), the
        feed-forward commands ``a_r`` (3N), the measured error ``e_0`` and the pitch-angle error of
        every stage, ``e_θ = g0 + G z`` (N). ``plan_u``: the previous plan's surge per stage (the
        linearisation speeds ``ū``).
        """
        n, h = self.horizon, self.step_length
        ref = preview[:, :5]
        speed_ref = preview[:, 5]
        e = reference_frame_errors(state, ref[0])
        # reference rates and path speed on the guidance grid (forward differences)
        dpos = ref[1:, :3] - ref[:-1, :3]
        path_speed = np.sqrt(np.einsum("ki,ki->k", dpos, dpos)) / h
        path_speed = np.where(path_speed > 1e-6, path_speed, speed_ref[:n])
        d_theta = ref[1:, 3] - ref[:-1, 3]
        d_psi = wrap_angle(ref[1:, 4] - ref[:-1, 4])
        pitch_rate = d_theta / h
        yaw_rate = d_psi / h
        cos_theta = np.cos(ref[:n, 3])
        u_m, v_m, w_m, q_m, r_m = (float(x) for x in state[POSE_SIZE:STATE_SIZE])
        psi_m = float(state[4])
        cp, sp = math.cos(psi_m), math.sin(psi_m)
        u_c = cp * current[0] + sp * current[1]  # body-frame surge component of the current
        a_ref = np.empty((n, 3))
        a_ref[:, 0], a_ref[:, 1] = path_speed, pitch_rate
        np.multiply(yaw_rate, cos_theta, out=a_ref[:, 2])
        a_ref = a_ref.reshape(-1)
        k_v, k_w = self.k_v, self.k_w
        # x = (e (5), realised (u, q, r) (3)); one step x_{k+1} = Φ_k x_k + Γ_k a_k + c_k with
        #   position errors stepped exactly between the reference frames of consecutive stages,
        #   e_{k+1} = Q_k (e_k + h d_k − Δp_k), Q_k = R_{k+1}ᵀ R_k, Δp_k = R_kᵀ (p_r,k+1 − p_r,k), and
        #   d_k the vehicle's velocity in frame k, linearised about the measured course error ē:
        #   d = (c u − s v − (ū s + v̄ c)(e_ψ − ē) + w_m e_θ, s u + c v + (ū c − v̄ s)(e_ψ − ē), w − ū e_θ),
        #   v = v_aff + k_v r − u_c e_ψ, w = w_aff + k_w q, v̄ = v_m;
        #   angle errors stepped by h (q, r / cos θ_r) less the reference's own change;
        #   realised rates through first-order lags ρ_{k+1} = ρ_k + α (a_k − ρ_k).
        rotations = _rotations(ref[:, 3], ref[:, 4])
        transposed = rotations[:-1].transpose(0, 2, 1)
        frame_step = rotations[1:].transpose(0, 2, 1) @ rotations[:-1]  # Q_k
        dp = (transposed @ dpos[:, :, None])[:, :, 0]
        u_lin = np.maximum(plan_u, MIN_LINEARISATION_SPEED)
        v_aff = v_m - k_v * r_m - u_c * wrap_angle(ref[:n, 4] - psi_m)
        w_aff = w_m - k_w * q_m
        e_bar = crab_linearisation_angle(float(e[4]), current, float(u_lin[0]), self.crab_margin)
        c, s = math.cos(e_bar), math.sin(e_bar)
        lateral_slope = u_lin * c - v_m * s  # ∂(u sin e_ψ + v cos e_ψ)/∂e_ψ at ē
        along_slope = -(u_lin * s + v_m * c)  # ∂(u cos e_ψ − v sin e_ψ)/∂e_ψ at ē
        velocity_map = self._velocity_map0.copy()  # E + h D_k: e_p + h d_k = (E + h D_k) x + h d_aff
        velocity_map[:, 0, 5] = h * c
        velocity_map[:, 0, 3], velocity_map[:, 0, 4] = h * w_m, h * (along_slope + s * u_c)
        velocity_map[:, 0, 7] = -h * s * k_v
        velocity_map[:, 1, 4] = h * (lateral_slope - c * u_c)
        velocity_map[:, 1, 5] = h * s
        velocity_map[:, 1, 7] = h * c * k_v + 0.5 * h * h * (lateral_slope - c * u_c) / cos_theta
        velocity_map[:, 2, 3] = -h * u_lin
        velocity_map[:, 2, 6] = h * k_w - 0.5 * h * h * u_lin
        phi = self._phi0.copy()
        phi[:, :3] = frame_step @ velocity_map
        phi[:, 4, 7] = h / cos_theta
        d_aff = np.zeros((n, 3))
        d_aff[:, 0] = -h * (s * v_aff + along_slope * e_bar)
        d_aff[:, 1] = h * (c * v_aff - lateral_slope * e_bar)
        d_aff[:, 2] = h * w_aff
        offset = np.zeros((n, 8))
        offset[:, :3] = (frame_step @ (d_aff - dp)[:, :, None])[:, :, 0]
        offset[:, 3], offset[:, 4] = -d_theta, -d_psi
        nz = self.n_z
        # one product per stage on [∂x/∂z | x]: the last column carries the affine part
        forced = self._forced0.copy()
        forced[:, :, nz] = offset
        trajectory = np.empty((n, 8, nz + 1))
        current_x = np.zeros((8, nz + 1))
        current_x[:5, nz] = e
        current_x[5:, nz] = (u_m, q_m, r_m)
        for k in range(n):
            current_x = np.matmul(phi[k], current_x, out=trajectory[k])
            current_x += forced[k]
        gains = trajectory[:, :, :nz]  # ∂x_{k+1}/∂z
        states = trajectory[:, :, nz]  # affine part of x_{k+1}
        Y, y0 = _cost_outputs(gains, states, u_lin, v_m, u_c, v_aff, w_aff, k_v, k_w)
        return Y, y0, a_ref, e, (gains[:, 3], states[:, 3])
