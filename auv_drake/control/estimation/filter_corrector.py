"""Corrector of the ocean-current EKF: the measurement models and the Joseph-form update.

Two measurement models on the filter state ``x = (ν, V_c, b, s)`` (:mod:`.filter_model`):

- the velocity alone, ``y = ν``: ``H = [I_5 0 0 0]``, ``R = diag(σ_ν²)``;
- with a DVL water-track sample, ``y = (ν, ν_r,lin)`` with ``ν_r,lin = (u, v, w) − R(η_k)ᵀ V_c``::

      H = [ I_5                 0          0  0 ]
          [ [I_3 0_{3x2}]   −R(η_k)ᵀ       0  0 ],   R = diag(σ_ν², σ_w² I_3),

  ``σ_w`` = ``water_track_noise_std_m_s`` floored at 1e-6 m/s.

Either way ``K = P⁻ Hᵀ (H P⁻ Hᵀ + R)⁻¹``, ``x̂ = x̂⁻ + K (y − H x̂⁻)`` and the Joseph form
``P = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ`` (Fossen 2021, ch. 13), symmetrised. With
``update_along_body = False`` the gain of ``V_c`` is first projected so that the current along the
body x axis at ``t_k`` is never corrected (a Schmidt, "consider", update; the Joseph form keeps
``P`` right for that gain).
"""

from __future__ import annotations

import numpy as np

from auv_drake.control.estimation.estimator_config import EstimatorConfig
from auv_drake.control.estimation.filter_model import CURRENT_STATES, FILTER_STATE_SIZE
from auv_drake.model.dynamics import VELOCITY_SIZE, rotation_earth_from_body

__all__ = ["WATER_TRACK_SIZE", "FilterCorrector"]

_NV = VELOCITY_SIZE
WATER_TRACK_SIZE = 3
"""Water-track rows ``(u_r, v_r, w_r)``."""
_WATER_TRACK_NOISE_FLOOR = 1.0e-6  # m/s: the filter's water-track noise for a noiseless sensor


class FilterCorrector:
    """The measurement update of the current filter (module docstring).

    Parameters
    ----------
    config
        The velocity and water-track noise and ``update_along_body``.
    """

    def __init__(self, config: EstimatorConfig) -> None:
        cfg = config
        n_w = WATER_TRACK_SIZE
        self.velocity_noise = np.diag(np.asarray(cfg.velocity_noise_std, dtype=float) ** 2)
        """``R = diag(σ_ν²)`` of the velocity rows (5 x 5)."""
        sigma_w = max(float(cfg.water_track_noise_std_m_s), _WATER_TRACK_NOISE_FLOOR)
        self._r_full = np.zeros((_NV + n_w, _NV + n_w))
        self._r_full[:_NV, :_NV] = self.velocity_noise
        self._r_full[_NV:, _NV:] = sigma_w**2 * np.eye(n_w)
        self._h_full = np.zeros((_NV + n_w, FILTER_STATE_SIZE))
        self._h_full[:_NV, :_NV] = np.eye(_NV)
        self._h_full[_NV:, :n_w] = np.eye(n_w)
        self._eye = np.eye(FILTER_STATE_SIZE)
        self._schmidt = not cfg.update_along_body

    def correct(self, x: np.ndarray, p: np.ndarray, p_pred: np.ndarray, pose: np.ndarray, velocity: np.ndarray,
                water: np.ndarray | None) -> None:
        """One measurement update: ``x`` (14) and ``p`` (14 x 14) overwritten in place.

        Parameters
        ----------
        x
            ``x̂⁻_k``, overwritten with ``x̂_k``.
        p
            Overwritten with ``P_k`` (symmetrised).
        p_pred
            ``P⁻_k``.
        pose
            The measured pose ``η_k`` (5): ``R(η_k)`` of the water-track rows and the Schmidt projection.
        velocity
            The measured ``ν_k`` (5).
        water
            The finite water-track sample ``ν_r,lin,k`` (3), or ``None`` (the velocity rows alone).
        """
        theta, psi = float(pose[3]), float(pose[4])
        schmidt = self._schmidt
        rotation = rotation_earth_from_body(theta, psi) if (water is not None or schmidt) else None
        if water is not None:
            # corrector, H = [I_5 0 0 0; [I_3 0] −R(η_k)ᵀ 0 0]: y = (ν_k, ν_r,lin,k)
            rt = rotation.T
            h = self._h_full
            h[_NV:, CURRENT_STATES] = -rt
            r_meas = self._r_full
            ph = p_pred @ h.T
            gain = np.linalg.solve(h @ ph + r_meas, ph.T).T  # K = P⁻ Hᵀ S⁻¹ (S symmetric)
            innovation = np.concatenate(
                [velocity - x[:_NV], water - (x[:WATER_TRACK_SIZE] - rt @ x[CURRENT_STATES])]
            )
        else:
            # corrector, H = [I_5 0 0 0]: K = P⁻Hᵀ S⁻¹, x̂ = x̂⁻ + K (y − H x̂⁻)
            p_rows = p_pred[:_NV, :]
            # K = P⁻ Hᵀ S⁻¹ (S symmetric)
            gain = np.linalg.solve(p_rows[:, :_NV] + self.velocity_noise, p_rows).T
            r_meas = self.velocity_noise
            innovation = velocity - x[:_NV]
        if schmidt:
            # Schmidt ("consider") update: the current along the body x axis at t_k is not corrected
            e_x = rotation[:, 0]
            k_c = gain[CURRENT_STATES]
            k_c -= np.outer(e_x, e_x @ k_c)
        x += gain @ innovation
        # Joseph form, valid for the suboptimal (projected) gain: P = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ
        if water is not None:
            i_kh = self._eye - gain @ h
        else:
            i_kh = self._eye.copy()
            i_kh[:, :_NV] -= gain
        p_new = i_kh @ p_pred @ i_kh.T
        p_new += gain @ r_meas @ gain.T
        p[...] = p_new
        p += p_new.T
        p *= 0.5
