"""Online ocean-current estimation: a discrete extended Kalman filter on the kinetic model (pure numpy).

What is estimated
-----------------
The plant (:mod:`auv_drake.model.dynamics`) is driven by the relative velocity ``ν_r = ν − ν_c`` with
``ν_c = (R(η)ᵀ V_c, 0, 0)`` for a constant, irrotational earth-frame current ``V_c`` (Fossen 2021,
ch. 10, ocean currents)::

    M ν̇ = (1 + δ_CD) h(ν_r) + f_hs(θ) + G(u_r) τ + τ_d + M ν̇_c,    ν̇_c = (−ω × R(η)ᵀ V_c, 0, 0).

``δ_CD`` is one scalar on every hydrodynamic (Coriolis, damping, lift) term ``h``; the fin and thrust
forces ``G(u_r) τ`` and the restoring forces ``f_hs`` are not scaled. The over-ground velocity ``ν``
and the pose ``η`` are measured, ``τ`` is known (it is saturated here as the plant does), ``δ_CD``
and ``τ_d`` are not. The filter state is

    x = (ν (5), V_c (3, NED, m/s), b (5, body-frame generalised force biases: N, N, N, N m, N m),
         s (1, hydrodynamic scale error))

with the kinetic model above, ``(1 + s) h(ν_r)`` in place of ``(1 + δ_CD) h(ν_r)`` and ``b`` in
place of ``τ_d``, random walks for ``V_c``, ``b`` and ``s``, and the measurement ``y = ν``. ``ŝ`` is
the filter's estimate of ``δ_CD`` (:attr:`CurrentEstimator.hydrodynamic_scale_estimate`; prior 0,
standard deviation ``initial_hydrodynamic_scale_std``, either sign). It is the discrete-time EKF of
Fossen (2021, ch. 13) with the Euler discretisation at the control period ``T``:

- predictor: ``x̂⁻_{k} = x̂_{k−1} + T f(x̂_{k−1}, η_{k−1}, τ_{k−1})``,
  ``Φ = I + T ∂f/∂x``, ``P⁻_k = Φ P_{k−1} Φᵀ + Q_d``; the mean is propagated with the explicit
  midpoint rule instead of Euler (the measured pose, an exogenous signal here, is interpolated to
  mid-interval), which removes the ``T ν̈ / 2`` bias Euler leaves in turns (≈ 2 mm/s at 5° rudder);
- corrector: ``K = P⁻ Hᵀ (H P⁻ Hᵀ + R)⁻¹``, ``x̂_k = x̂⁻_k + K (y_k − H x̂⁻_k)``,
  ``P_k = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ`` (Joseph form), ``H = [I_5 0 0 0]``;

with ``Q_d = blkdiag(T² M⁻¹ diag(σ_f²) M⁻ᵀ, T diag(σ_c²), T diag(σ_b²), T σ_s²)`` (``σ_f``:
unmodelled force per control period, ``σ_c``/``σ_b``/``σ_s``: random-walk intensities) and
``R = diag(σ_ν²)``. The Jacobian ``∂f/∂x`` is analytic: the ``ν_r`` derivatives of the ``h`` part
(:func:`~.filter_model.hydrodynamic_jacobian`) are scaled by ``1 + ŝ``, those of the fin terms (``Y_uuδr u_r² δ_r``
…) are not, and ``∂ν̇/∂s = M⁻¹ h(ν_r)``. A component whose random walk and initial standard
deviation are both zero is pinned at its initial value (its covariance row stays 0): with
``initial_hydrodynamic_scale_std = hydrodynamic_scale_random_walk = 0`` the filter is the one
without ``s`` (it believes ``δ_CD = 0``).

Which equations carry the current, and what is observable
---------------------------------------------------------
Without the water track (below) the current is seen only through the hydrodynamics. On REMUS 100
(``W = B``) the sway, yaw, heave and pitch equilibria of straight, steady flight are at zero
relative velocity (``v_r = w_r = 0``, fins centred: the 2×2 sway–yaw and heave–pitch lift matrices
are non-singular), whatever ``δ_CD``: there the measured ``v``, ``w`` *are* the body-frame lateral
current. The surge equilibrium is thrust against ``−(1 + s) X_uu u_r²``: the along-body current and
the scale error enter it as one combination, so on a straight line at constant speed the along-body
component is not observable (only the lateral one is). What the filter learns of it there comes from
transients and from the small sensitivities of the lateral equations to ``u_r`` (``∂(Y, N, Z,
M)/∂u_r`` and the transport ``−ω × ν_c``). In turns the body axes sweep through the constant
earth-frame current while ``s`` stays the same, and ``s`` also scales the side-slip damping and lift
of the lateral equations: both are observable. A filter that believes ``δ_CD = 0`` (``s`` pinned)
instead reads ``u_r`` as ``√(1 + δ_CD) u_r`` on a straight line (the along-body current off by
``(√(1 + δ_CD) − 1) u_r``, ≈ 0.1 m/s at 1 m/s for ``δ_CD = 0.2``) and, in turns, keeps an error that
follows ``δ_CD`` (``helix-current`` without ``τ_d``, ``δ_CD = ±0.2``, largest error after 30 s:
0.012–0.013 m/s with the default force noise, 0.006 m/s with the former one, mostly along the body;
with ``s`` estimated 0.0003 m/s).

What the disturbance does
-------------------------
The paper's ``τ_d`` (``a sin t``) is coloured, the filter's force noise is white: the lateral
equations' regressors of the along-body current above respond to ``τ_d`` (``r``, ``q``, ``v_r``,
``w_r`` oscillate with it), so their product with the ``τ_d``-driven residuals has a non-zero mean
and biases the along-body estimate. The default ``force_noise_std`` therefore trusts the sway,
heave, pitch and yaw equations less than the surge one: ``(1, 2, 1.2, 0.1, 0.8)``, 2.5–3 times the
``τ_d`` amplitudes ``(1.25, 0.785, 0.485, 0.0325, 0.325)`` in those rows, 0.8 times in surge. With
``(1, 1, 0.6, 0.05, 0.4)`` the along-body bias on ``helix-current`` is ≈ 0.008 m/s (largest error
after 30 s 0.011 m/s, any ``δ_CD``); with 3.7–4.6 times the ``τ_d`` amplitude in the lateral rows
it is smaller still, but the estimate takes 20–23 s to come within 0.01 m/s. The force biases are
off by default: a constant sway/yaw or heave/pitch force is indistinguishable from a body-frame
current on a straight line.

Measured (closed loop, the paper's ``τ_d``, 60 s, largest estimation error over ``t ≥ 30`` s)
-------------------------------------------------------------------------------------------------
- ``helix-current`` (0.1 m/s current): ``mpc`` 0.0037 / 0.0040 / 0.0044 m/s for
  ``δ_CD = 0.2 / 0 / −0.2`` (within 0.01 m/s from 16–17 s on), ``atmpc`` 0.0031 / 0.0034 /
  0.0039; 120 s runs 0.0052–0.0057; a (0.07, 0.07) m/s current (90 s) 0.0045–0.0050. ``ŝ`` at 60 s:
  0.16 (``δ_CD = 0.2``), −0.23 (−0.2), standard deviation 0.014–0.016. The filter without ``s``
  and with the former force noise: 0.012 / 0.013 / 0.017 m/s.
- the paper's sine with a (0.05, 0.1, 0) m/s current, ``mpc``: 0.0064 / 0.0072 / 0.0079 m/s.
- ``line-cross-current`` (straight, 0.1 m/s across), ``mpc``: lateral component 0.0020 m/s; the
  along-body one is the unobservable direction and drifts: whole error 0.021–0.022 m/s at 60 s
  (on the straight line of the tests 0.010 at 45 s, 0.04 at 120 s, 0.06 at 240 s, 0.085 at 600 s
  for ``δ_CD = −0.2``), while its filter standard deviation stays ≈ 0.008–0.010 m/s (lateral
  0.002). Without ``τ_d`` the start-up transient alone gives it: a 0.1 m/s head current within
  0.0007 m/s after 30 s (``δ_CD = ±0.2``).
- open loop, exact model (no ``τ_d``), 5° rudder turn, ``δ_CD = ±0.2``: ``|ŝ − δ_CD| ≤ 0.0015``
  and the current within 0.5 mm/s from 6 s on.

The other option, ``update_along_body = False`` (a Schmidt, "consider", update: the Kalman gain of
``V_c`` is projected so that the current along the body x axis at ``t_k`` is never corrected; the
Joseph form keeps ``P`` right for that gain) with a free surge bias ``b_u``, is better on the
straight line (0.0053 m/s) but errs by 0.1 m/s in turns (``helix-current`` 0.107–0.110 m/s, the
paper's sine 0.095 m/s), which doubles the path error of the channel controllers — fed
water-relative velocities — there (``helix-current``, ``mpc``, 100 s: largest position error after
30 s 0.047 m against 0.023 m).

DVL water track (``water_track``)
--------------------------------
A Doppler velocity log in water-track mode measures the body-frame linear velocity through the
water, ``ν_r,lin = (u, v, w) − R(η)ᵀ V_c`` (:class:`auv_drake.systems.water_track.WaterTrackSensor`).
With ``config.water_track`` the measurement is ``y = (ν (5), ν_r,lin (3))`` and::

    H = [ I_5                 0          0  0 ]
        [ [I_3 0_{3x2}]   −R(η_k)ᵀ       0  0 ],   R = diag(σ_ν², σ_w² I_3),

``R(η_k) = R_z(ψ_k) R_y(θ_k)`` from the measured pose at ``t_k`` (no roll, as in
:func:`auv_drake.model.dynamics.rotation_earth_from_body`), ``σ_w`` = ``water_track_noise_std_m_s``
(floored at 1e-6 m/s), the same Joseph-form corrector. ``ν`` and ``ν_r,lin`` together give the
body-frame current directly, so everything is observable, on straight lines too: the along-body
current no longer trades off against ``s``, which the surge equation then yields as well. The
current's random walk is ``water_track_current_random_walk_m_s`` (1e-4 m/s/√s) in place of
``current_random_walk_m_s``. What limits the estimate is the sensor noise: the filter averages it
(its error follows the running mean of the noise samples; with a noiseless sensor 0.02 mm/s after
1 s). Measured (closed loop, the paper's τ_d, 100 s, ``mpc`` and ``atmpc``, δ_CD = ±0.2, the
projected estimate the controllers used), largest body-frame error after 1 s, along / across, with
the default 2 mm/s per 0.05 s sample: ``line-cross-current`` 0.79 / 0.65 mm/s (after 5 s 0.64 /
0.47), ``helix-current`` 0.37 / 0.62 (0.37 / 0.43; its true current lies on the projection ball,
which clips one sign of the along-body error); over five noise seeds 0.54–0.79 mm/s, 0.84–1.15 for
3 mm/s samples, 0.29–0.42 for 1 mm/s. A missing (``None``) or non-finite water-track sample skips
the water-track rows for that step (the update runs on ``ν`` alone; the filter is not held) and is
counted (:attr:`CurrentEstimator.water_track_faults`).

The estimate ``V̂_c`` is the NED current (m/s) given the measurements up to and including ``t_k``.
A non-finite measurement or actuation leaves the memory as it was (the estimate is held) and is
counted; the next finite measurement re-seeds the velocity states (no prediction across the gap).
A median :meth:`CurrentEstimator.step` takes ≈ 0.06 ms (≈ 0.11 ms with the water track).
"""

from __future__ import annotations

import math

import numpy as np

from auv_drake.control.estimation.estimator_config import EstimatorConfig
from auv_drake.control.estimation.filter_corrector import WATER_TRACK_SIZE, FilterCorrector
from auv_drake.control.estimation.filter_model import (
    CURRENT_STATES,
    FILTER_STATE_SIZE,
    FORCE_BIAS_STATES,
    SCALE_INDEX,
    VELOCITY_STATES,
    FilterProcessModel,
)
from auv_drake.control.memory import MemoryLayout
from auv_drake.model.dynamics import ACTUATION_SIZE, POSE_SIZE, STATE_SIZE
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["CurrentEstimator"]

_N = FILTER_STATE_SIZE  # 14: ν, V_c, b, s
MEMORY = MemoryLayout([
    ("x", _N),  # x̂ = (ν, V_c, b, s)
    ("P", (_N, _N)),  # covariance, row-major
    ("previous_pose", POSE_SIZE),
    ("water_track_faults", ()),  # steps whose water-track rows were skipped
    ("has_previous", ()),  # 0: the next finite measurement seeds the filter
    ("faults", ()),
    ("steps", ()),
])
"""Layout of the estimator memory (one vector, the Drake system's discrete state)."""
MEMORY_SIZE = MEMORY.size
# the counters' indices, for the in-place increments of the hot path
_I_WT_FAULTS, _I_FLAG, _I_FAULTS, _I_STEPS = (
    MEMORY.slice(name).start for name in ("water_track_faults", "has_previous", "faults", "steps"))


class CurrentEstimator:
    """Discrete EKF for the earth-frame ocean current (see the module docstring for the model).

    All memory is one flat vector (:meth:`get_memory` / :meth:`set_memory`), so that a Drake system
    can keep it as discrete state; :meth:`step` is the whole per-period update. Layout
    (:attr:`memory_size` = 219 numbers): ``x̂ = (ν, V_c, b, s)`` (14), ``P`` (14 x 14, row-major),
    the previous pose (5), the count of skipped water-track samples, a has-previous flag, the fault
    count and the step count (:attr:`memory_layout` names them);
    :meth:`memory_current_slice` locates ``V̂_c``.

    Parameters
    ----------
    vehicle
        Nominal coefficients (the model scales their hydrodynamic terms by ``1 + ŝ``, the estimated
        ``δ_CD``).
    config
        Noise, tuning and initial values.
    period
        Update period ``T`` (s): the control period.
    actuator_limits
        ``|F_x|, |δ_r|, |δ_s|`` limits; the actuation is saturated as the plant does (``None``: no limit).
    """

    memory_size = MEMORY_SIZE
    memory_layout = MEMORY
    """The fields of :meth:`get_memory` (:data:`MEMORY`)."""

    def __init__(
        self,
        vehicle: VehicleParameters,
        config: EstimatorConfig | None = None,
        period: float = 0.05,
        actuator_limits: np.ndarray | None = None,
    ) -> None:
        if not period > 0.0:
            raise ValueError(f"period: must be positive, got {period!r}")
        self._config = EstimatorConfig() if config is None else config
        self._period = float(period)
        self._limits = (
            np.full(ACTUATION_SIZE, np.inf) if actuator_limits is None else np.asarray(actuator_limits, dtype=float)
        )
        self._model = FilterProcessModel(vehicle, self._config, self._period)
        self._corrector = FilterCorrector(self._config)
        self._water_track = bool(self._config.water_track)
        self._memory = MEMORY.zeros()
        self._x = MEMORY.view(self._memory, "x")
        self._p = MEMORY.view(self._memory, "P")
        self._pose = MEMORY.view(self._memory, "previous_pose")
        self.reset()

    # -- memory ---------------------------------------------------------------------------------

    def reset(self) -> None:
        """Return to the initial estimate and covariance (no previous measurement)."""
        cfg = self._config
        self._memory[:] = 0.0
        self._x[CURRENT_STATES] = cfg.initial_current_m_s
        p0 = np.zeros(_N)
        p0[VELOCITY_STATES] = np.asarray(cfg.velocity_noise_std, dtype=float) ** 2
        p0[CURRENT_STATES] = np.asarray(cfg.initial_current_std_m_s, dtype=float) ** 2
        p0[FORCE_BIAS_STATES] = np.asarray(cfg.initial_force_bias_std, dtype=float) ** 2
        p0[SCALE_INDEX] = float(cfg.initial_hydrodynamic_scale_std) ** 2
        self._p[...] = np.diag(p0)

    def get_memory(self) -> np.ndarray:
        """A copy of the whole memory as a flat vector of :attr:`memory_size` numbers."""
        return self._memory.copy()

    def set_memory(self, memory: np.ndarray) -> None:
        """Overwrite the memory with a vector from :meth:`get_memory`."""
        np.copyto(self._memory, MEMORY.check(memory))

    # -- read-outs ------------------------------------------------------------------------------

    @property
    def config(self) -> EstimatorConfig:
        return self._config

    @property
    def period(self) -> float:
        return self._period

    @property
    def current_estimate(self) -> np.ndarray:
        """``V̂_c`` (3, NED, m/s)."""
        return self._x[CURRENT_STATES].copy()

    @property
    def current_std(self) -> np.ndarray:
        """Standard deviations of the current estimate (3, m/s), from the filter covariance."""
        return np.sqrt(np.maximum(np.diag(self._p)[CURRENT_STATES], 0.0))

    @property
    def force_bias_estimate(self) -> np.ndarray:
        """``b̂`` (5 body-frame generalised forces: N, N, N, N m, N m)."""
        return self._x[FORCE_BIAS_STATES].copy()

    @property
    def hydrodynamic_scale_estimate(self) -> float:
        """``ŝ``, the estimated scale error of every hydrodynamic term (the model uses ``(1 + ŝ) h(ν_r)``;
        an estimate of the plant's ``δ_CD``)."""
        return float(self._x[SCALE_INDEX])

    @property
    def hydrodynamic_scale_std(self) -> float:
        """Standard deviation of :attr:`hydrodynamic_scale_estimate`, from the filter covariance."""
        return math.sqrt(max(float(self._p[SCALE_INDEX, SCALE_INDEX]), 0.0))

    @property
    def velocity_estimate(self) -> np.ndarray:
        return self._x[VELOCITY_STATES].copy()

    @property
    def covariance(self) -> np.ndarray:
        return self._p.copy()

    @property
    def faults(self) -> int:
        """Steps held because the measurement or the actuation was not finite (or the update failed)."""
        return int(self._memory[_I_FAULTS])

    @property
    def steps(self) -> int:
        """Accepted measurements."""
        return int(self._memory[_I_STEPS])

    @property
    def water_track_faults(self) -> int:
        """Steps whose water-track sample was missing or not finite (its rows skipped, ``ν`` used)."""
        return int(self._memory[_I_WT_FAULTS])

    @property
    def water_track(self) -> bool:
        """Whether the filter expects a water-track measurement (``config.water_track``)."""
        return self._water_track

    @staticmethod
    def memory_counters(memory: np.ndarray) -> dict[str, int]:
        """``faults``, ``steps`` and ``water_track_faults`` read from a memory vector (as the
        properties of the same names)."""
        return {name: int(MEMORY.get(memory, name)) for name in ("faults", "steps", "water_track_faults")}

    @staticmethod
    def memory_current_slice() -> slice:
        """Where ``V̂_c`` lives in the flat memory (for systems that output it from their state)."""
        start = MEMORY.slice("x").start
        return slice(start + CURRENT_STATES.start, start + CURRENT_STATES.stop)

    @property
    def process_model(self) -> FilterProcessModel:
        """The filter's model ``ẋ = f(x, η, τ)``, its Jacobian and the predictor."""
        return self._model

    # -- the filter -----------------------------------------------------------------------------

    def step(
        self, measured_state: np.ndarray, actuation: np.ndarray, water_relative_velocity: np.ndarray | None = None
    ) -> np.ndarray:
        """One period: predict with the actuation applied since the last call, correct with ``ν_k``
        (and the water-track sample when ``config.water_track``).

        Parameters
        ----------
        measured_state
            ``(η_k, ν_k)`` (10) measured at ``t_k``.
        actuation
            ``τ_{k−1}``, the actuation applied on ``[t_{k−1}, t_k)`` (3; saturated here).
        water_relative_velocity
            The water-track sample ``ν_r,lin`` (3, body frame, m/s) at ``t_k``; read only when
            ``config.water_track``. ``None`` or a non-finite sample skips the water-track rows for this
            step (the update uses ``ν`` alone) and is counted in :attr:`water_track_faults`.

        Returns
        -------
        numpy.ndarray
            ``V̂_c`` given the measurements up to ``t_k`` (3, NED, m/s; a copy).
        """
        measured_state = np.asarray(measured_state, dtype=float)
        actuation = np.asarray(actuation, dtype=float)
        if measured_state.shape != (STATE_SIZE,) or actuation.shape != (ACTUATION_SIZE,):
            raise ValueError(
                f"step: expected a state of {STATE_SIZE} and an actuation of {ACTUATION_SIZE}, got shapes "
                f"{measured_state.shape} and {actuation.shape}"
            )
        water = None
        if self._water_track and water_relative_velocity is not None:
            water = np.asarray(water_relative_velocity, dtype=float)
            if water.shape != (WATER_TRACK_SIZE,):
                raise ValueError(f"step: expected a water-track sample of {WATER_TRACK_SIZE}, got shape {water.shape}")
        mem = self._memory
        if not math.isfinite(float(measured_state.sum()) + float(actuation.sum())):
            mem[_I_FAULTS] += 1.0
            mem[_I_FLAG] = 0.0  # no prediction across the gap
            return self._x[CURRENT_STATES].copy()
        if mem[_I_FLAG] == 0.0:
            self._seed(measured_state)
            return self._x[CURRENT_STATES].copy()
        x, p = self._x, self._p
        x_old = x.copy()
        p_old = p.copy()
        tau = np.minimum(np.maximum(actuation, -self._limits), self._limits)
        pose, pose_k = self._pose, measured_state[:POSE_SIZE]
        p_pred = self._model.predict(x, p, pose, pose_k, tau)
        use_water = water is not None and math.isfinite(float(water.sum()))
        if self._water_track and not use_water:
            mem[_I_WT_FAULTS] += 1.0  # the water-track rows are skipped for this step
        self._corrector.correct(x, p, p_pred, pose_k, measured_state[POSE_SIZE:], water if use_water else None)
        if not (math.isfinite(float(x.sum())) and math.isfinite(float(p.sum()))):
            x[:] = x_old
            p[...] = p_old
            mem[_I_FAULTS] += 1.0
            return self._x[CURRENT_STATES].copy()
        pose[:] = pose_k
        mem[_I_STEPS] += 1.0
        return self._x[CURRENT_STATES].copy()

    def _seed(self, measured_state: np.ndarray) -> None:
        """First measurement (or first after a gap): take ``ν`` and ``η`` as measured, keep ``V̂_c, b̂``."""
        self._x[VELOCITY_STATES] = measured_state[POSE_SIZE:]
        self._p[VELOCITY_STATES, :] = 0.0
        self._p[:, VELOCITY_STATES] = 0.0
        self._p[VELOCITY_STATES, VELOCITY_STATES] = self._corrector.velocity_noise
        self._pose[:] = measured_state[:POSE_SIZE]
        self._memory[_I_FLAG] = 1.0
        self._memory[_I_STEPS] += 1.0
