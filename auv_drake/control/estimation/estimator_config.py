"""Parameters of the online ocean-current estimator (:mod:`.current_estimator`): noise, tuning, initial values.

The dataclass is the single source of its defaults; a scenario YAML (section ``estimator``)
overrides any field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["EstimatorConfig"]


@dataclass(frozen=True)
class EstimatorConfig:
    """The online ocean-current estimator (:mod:`auv_drake.control.estimation.current_estimator`).

    A discrete EKF at the control period on the kinetic model with state ``(ν, V_c, b, s)``: body
    velocity, NED current, body-frame generalised force biases and the hydrodynamic scale error
    ``s`` (the model's Coriolis, damping and lift terms are ``(1 + s) h(ν_r)``: ``s`` estimates
    ``δ_CD``). Defaults: the full EKF update, ``s`` free (prior 0 ± 0.3), the force biases off.
    Measured in closed loop (``mpc``, 60 s, the paper's τ_d), largest estimation error after 30 s:
    ``helix-current`` 0.0037 / 0.0040 / 0.0044 m/s for δ_CD = 0.2 / 0 / −0.2 (``atmpc`` 0.0031–0.0039),
    the paper's sine with a (0.05, 0.1) m/s current 0.0064–0.0079 m/s, ``line-cross-current``
    0.021–0.022 m/s, of which the lateral component is 0.002 m/s. On a straight line at constant
    speed the along-body current and ``s`` enter the surge equation as one combination, so the
    along-body component is not observable there (its error drifts: 0.04 m/s after 120 s); heading
    changes make it observable. The other option, a free surge bias with the along-body update
    switched off, is better on a straight line (0.005 m/s) but errs by 0.1 m/s in turns, which
    doubles the path error of the channel controllers (fed water-relative velocities) there.
    A component with zero random walk and zero initial standard deviation is pinned at its
    initial value; ``initial_hydrodynamic_scale_std = hydrodynamic_scale_random_walk = 0`` pins
    ``s`` at 0, the filter that believes ``δ_CD = 0`` (``helix-current``: 0.012–0.017 m/s with the
    former force noise ``(1, 1, 0.6, 0.05, 0.4)``).

    Parameters
    ----------
    enabled
        Add the estimator to closed-loop diagrams (not to ``open-loop``).
    initial_current_m_s
        Initial estimate ``V̂_c(0)`` (NED, m/s).
    initial_current_std_m_s
        Its standard deviation (m/s).
    current_random_walk_m_s
        Random-walk intensity of ``V_c`` (m/s per √s): sets the convergence speed against the
        ripple left by unmodelled forces.
    force_noise_std
        Standard deviation of the unmodelled generalised force over one control period
        (N, N, N, N m, N m): the filter's picture of ``τ_d``. The lateral channels (sway, heave,
        pitch, yaw) are at 2.5–3 times the paper's τ_d amplitude, surge at 0.8 times: their small
        sensitivity to the along-body current is correlated with τ_d, and a white-noise model
        would otherwise take that correlation for current (≈ 0.008 m/s along the body on
        ``helix-current`` with ``(1, 1, 0.6, 0.05, 0.4)``).
    force_bias_random_walk
        Random-walk intensity of the force biases (per √s); 0 disables a bias.
    initial_force_bias_std
        Initial standard deviation of the force biases (initial value 0).
    velocity_noise_std
        Measurement noise of ``ν`` (m/s, m/s, m/s, rad/s, rad/s).
    update_along_body
        Correct the current along the body x axis too (the full EKF update, the default). Off: a
        Schmidt update that leaves it to heading changes.
    initial_hydrodynamic_scale_std
        Initial standard deviation of the hydrodynamic scale error ``s`` (initial value 0; either
        sign). 0 together with a zero random walk pins ``s`` at 0.
    hydrodynamic_scale_random_walk
        Random-walk intensity of ``s`` (per √s).
    current_speed_max_m_s
        The current speed the design covers beyond the scenario's own current: the design bound is
        ``c̄ = max(|V_c|, current_speed_max_m_s)`` (:func:`auv_drake.scenario.design_current_speed`).
        The estimate handed to the controllers is the filter's estimate projected onto
        ``|V̂_c| ≤ c̄`` (``docs/design.md`` §7), so a design for still water (``c̄ = 0``) runs on
        ground-relative velocities exactly as its certificate assumes, whatever the filter
        makes of a drag mismatch; the synthesis covers an estimation error only when ``c̄ > 0``.
    water_track
        Unset (default): on wherever the mission has a current (``docs/design.md`` §14). Fuse a
        DVL water-track measurement, the body-frame linear velocity through the water
        ``(u, v, w) − R(η)ᵀ V_c`` (:class:`auv_drake.systems.water_track.WaterTrackSensor`), with
        ``ν``: the whole current, along the body too, is then observable on straight lines.
        Measured with the defaults (closed loop, the paper's τ_d, 100 s, ``mpc``/``atmpc``,
        δ_CD = ±0.2), largest body-frame error of the estimate the controllers used after 1 s:
        ``line-cross-current`` 0.79 mm/s along, 0.65 across; ``helix-current`` 0.37 / 0.62
        (without it, on ``line-cross-current`` over 25 s: along-body up to 38 mm/s, median 11 after
        10 s).
    water_track_noise_std_m_s
        White-noise standard deviation of one water-track sample (m/s, per body axis ``u_r, v_r,
        w_r``, one sample per control period): the sensor's noise and the filter's measurement noise
        of those rows (floored at 1e-6 m/s in the filter). The estimation error scales with it
        (the filter averages the samples): largest error after 1 s over five noise seeds 0.54–0.79
        mm/s at 0.002, 0.84–1.15 at 0.003, 0.29–0.42 at 0.001.
    water_track_current_random_walk_m_s
        Random-walk intensity of ``V_c`` (m/s per √s) used instead of ``current_random_walk_m_s``
        when ``water_track``: the direct measurement needs no fast random walk against the ripple
        of unmodelled forces, and a slow one averages the sensor noise over more samples.
    water_track_seed
        Seed of the sensor's noise sequence (the runs are reproducible).
    """

    enabled: bool = True
    initial_current_m_s: tuple[float, ...] = field(default=(0.0, 0.0, 0.0), metadata={"length": 3})
    initial_current_std_m_s: tuple[float, ...] = field(
        default=(0.3, 0.3, 0.1), metadata={"length": 3, "nonnegative": True}
    )
    current_random_walk_m_s: tuple[float, ...] = field(
        default=(0.0007, 0.0007, 0.0005), metadata={"length": 3, "nonnegative": True}
    )
    force_noise_std: tuple[float, ...] = field(
        default=(1.0, 2.0, 1.2, 0.1, 0.8), metadata={"length": 5, "nonnegative": True}
    )
    force_bias_random_walk: tuple[float, ...] = field(
        default=(0.0, 0.0, 0.0, 0.0, 0.0), metadata={"length": 5, "nonnegative": True}
    )
    initial_force_bias_std: tuple[float, ...] = field(
        default=(0.0, 0.0, 0.0, 0.0, 0.0), metadata={"length": 5, "nonnegative": True}
    )
    velocity_noise_std: tuple[float, ...] = field(
        default=(1.0e-3, 1.0e-3, 1.0e-3, 1.0e-4, 1.0e-4), metadata={"length": 5, "positive": True}
    )
    update_along_body: bool = True
    initial_hydrodynamic_scale_std: float = field(default=0.3, metadata={"nonnegative": True})
    hydrodynamic_scale_random_walk: float = field(default=0.001, metadata={"nonnegative": True})
    current_speed_max_m_s: float = field(default=0.0, metadata={"nonnegative": True})
    water_track: bool | None = None
    water_track_noise_std_m_s: float = field(default=0.002, metadata={"nonnegative": True})
    water_track_current_random_walk_m_s: tuple[float, ...] = field(
        default=(0.0001, 0.0001, 0.0001), metadata={"length": 3, "nonnegative": True}
    )
    water_track_seed: int = 0
