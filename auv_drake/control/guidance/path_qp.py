"""The path guidance's QP: its cost, the integral states, the pitch rows and the Drake program.

The QP of :class:`~auv_drake.control.guidance.path_guidance.UnderactuatedGuidance` in the moves ``z``
of the commands ``a = (u, q, r)``, with the outputs ``y = y_0 + Y z`` of
:class:`~auv_drake.control.guidance.path_prediction.PathPrediction`:

* **Offset-free**: integral states ``σ`` of the measured path-frame position error (the integral
  line-of-sight idea of Børhaug, Pavlov & Pettersen 2008, eq. 9) enter the position terms as
  ``e + κσ``; at a closed-loop steady state ``σ`` is constant, so the measured error is zero whatever
  the constant current, bias or inner-loop offset. The integration is conditional (only while the
  error is below ``integral_error_limit_m``, so the start-up lag does not wind it up, and only
  while the command that corrects a component — surge for along-track, yaw rate for cross-track,
  pitch rate for vertical — is realised to ``integral_tracking_tolerance``: a command the channel
  controllers cannot follow, e.g. at the tube's nominal box, must not wind it up; for the vertical
  error, also only while the measured pitch is ``integral_pitch_margin_deg`` clear of the pitch
  row's bound below, since a vehicle held at that bound closes a depth offset no faster whatever
  the integral asks) and ``|κσ|`` is clipped to ``integral_limit_m``.

Cost (``k`` over the stages of the horizon; ``N`` stages of ``h``)::

    Σ_{k=1}^{N} ‖(e_{p,k} + κσ, e_θ,k − w_k/ū_k, e_ψ,k + atan2(v_k, u_k))‖²_{W_k}
      + Σ_{k=0}^{N−1} ‖a_k − a_r,k‖²_{R_a} + Σ_j ‖z_j − z_{j−1}‖²_{R_Δ}

with the course error over ground linearised about the measured sway and the planned surge
(:mod:`~auv_drake.control.guidance.path_prediction`), ``W_N = terminal_weight · W``,
``a_r = (U_r, q_r, ψ̇_r cos θ_r)`` the path's own speed and rates (feed-forward) and ``z_{−1}`` the
previous command; constraints: the command box of ``GuidanceConfig.speed_min``/``speed_max`` (entries u, q, r;
:class:`~auv_drake.control.guidance.command_limits.CommandLimits`) and, on every stage, the predicted
pitch angle ``|θ_k| ≤ max(θ_max, |θ_r,k| + θ_max/2)`` (``pitch_max_deg``: the trim heave of a
steeper climb leaves the depth channel's heave bound; a path steeper than that keeps its own pitch
plus the angle of attack of its trim and room to correct). The pitch rows are relaxed, where
needed, just enough to admit the constant pitch-rate command that violates them least, so the QP is
always feasible (a vehicle released pitched beyond ``θ_max`` is brought back at the least violation
the lags allow).

Approach: cross-track and vertical errors beyond ``approach_error_max_m`` are not priced (a constant
shift of those cost terms over the horizon): released far off the path, the 6 s horizon cannot see
the turn that aligns the vehicle with the path, and an unbounded error makes it approach steeply and
overshoot.

:class:`PathQp` holds the constant weights and maps, the rows and the Drake program (built once); its
methods are the numpy path of the step's update (``reference=True``), which
:func:`~auv_drake.control.guidance.kernels.assemble_path_qp` computes in one compiled call.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.solvers import MathematicalProgram

from auv_drake.control.config import UnderactuatedGuidanceConfig

__all__ = ["PathQp"]


class PathQp:
    """The guidance QP ``min ½ z'Hz + b'z`` s.t. the command box on ``z`` and the pitch rows
    ``G z ∈ [lo, hi]`` (one per stage) (module docstring).

    Parameters
    ----------
    law
        The guidance law's section (weights, integral and approach limits, ``pitch_max_deg``).
    blocking
        The move-blocking map ``B_l`` (3N × n_z): stage ``k`` uses move ``j(k)``.
    lo, hi, box_scale
        The command box (:class:`~auv_drake.control.guidance.command_limits.CommandLimits`: its
        arrays, the Drake box's initial bounds) and its rows' sizes.
    pitch_rate_range
        The pitch-rate entries of the box ``(q_min, q_max)``: the range of the relaxation's trials.
    """

    def __init__(self, law: UnderactuatedGuidanceConfig, blocking: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 box_scale: np.ndarray, pitch_rate_range: tuple[float, float]) -> None:
        n, nz = blocking.shape[0] // 3, blocking.shape[1]
        m = nz // 3
        self.horizon, self.n_z = n, nz
        self.pitch_max = math.radians(float(law.pitch_max_deg))
        self.pitch_integral_margin = math.radians(float(law.integral_pitch_margin_deg))
        w_stage = np.concatenate([np.asarray(law.Q_position, float), np.asarray(law.Q_attitude, float)])
        self.W = np.tile(w_stage, (n, 1))
        self.W[-1] *= law.terminal_weight
        self.W = self.W.reshape(-1)
        """The output weights ``W_k`` (5N)."""
        self.Ra = np.tile(np.asarray(law.R_command, float), n)
        # move differences D z − d0 (d0 carries the previous command into the first difference)
        D = np.eye(nz) - np.eye(nz, k=-3)
        self.D = D
        self.Rd = np.tile(np.asarray(law.R_move, float), m)
        self.blocking_Ra = blocking.T * self.Ra
        self.D_Rd = D.T * self.Rd
        self.H_moves = 2.0 * (self.blocking_Ra @ blocking + self.D_Rd @ D)
        """The move part of ``H``: ``2 (B_lᵀ R_a B_l + Dᵀ R_Δ D)``."""
        self.kappa = float(law.integral_gain)
        self.sigma_limit = float(law.integral_limit_m)
        self.sigma_error_limit = float(law.integral_error_limit_m)
        self.tracking_tolerance = np.asarray(law.integral_tracking_tolerance, float)
        self.approach_max = float(law.approach_error_max_m)
        # --- program, built once: min ½ z'Hz + b'z, box on z, pitch rows G z ∈ [lo, hi] (one per stage)
        prog = MathematicalProgram()
        self.z = prog.NewContinuousVariables(nz, "a")
        self.cost = prog.AddQuadraticCost(np.eye(nz), np.zeros(nz), self.z, is_convex=True)
        self.box = prog.AddBoundingBoxConstraint(lo, hi, self.z)
        self.pitch_rows = prog.AddLinearConstraint(np.zeros((n, nz)), -np.ones(n), np.ones(n), self.z)
        self.prog = prog
        self._cost_eval = self.cost.evaluator()
        self.n_rows = nz + n
        self.rows = np.zeros((self.n_rows, nz))
        """The QP's rows: the command box, then the pitch rows (written each step, as the bounds)."""
        self.rows[:nz] = np.eye(nz)
        self.row_lo = np.empty(self.n_rows)
        self.row_hi = np.empty(self.n_rows)
        # pitch-rate columns of z (the pitch rows depend on these only) and the relaxation's trials
        self.pitch_columns = np.arange(1, nz, 3)
        self.pitch_rate_trials = np.linspace(pitch_rate_range[0], pitch_rate_range[1], 41)
        self.scale = np.concatenate([box_scale, np.full(n, self.pitch_max)])
        """The rows' sizes (the solver chain's tolerances)."""
        self.cost_maps = np.ascontiguousarray(np.hstack([self.H_moves, self.blocking_Ra, self.D_Rd[:, :3]]))
        """``[H_moves | B_lᵀR_a | (DᵀR_Δ)[:, :3]]`` for the compiled update."""

    def integrate(self, sigma: np.ndarray, e0: np.ndarray, a_prev: np.ndarray, state: np.ndarray,
                  period: float, reference_pitch: float) -> np.ndarray:
        """The integral states after the step: ``σ̇ = e_p`` (conditional integration, clipped;
        module docstring, "Offset-free"); ``sigma`` itself when nothing integrates.
        ``reference_pitch`` is the path's pitch ``θ_r`` now, for the pitch row's bound."""
        if np.all(np.abs(e0[:3]) < self.sigma_error_limit) and self.kappa > 0.0:
            # anti-windup: an error component integrates only while the command that corrects it
            # is realised (along-track: surge; cross-track: yaw rate; vertical: pitch rate, and the
            # pitch clear of its row's bound: a vehicle held at the bound cannot correct faster)
            realised = np.abs(a_prev - state[[5, 8, 9]]) <= self.tracking_tolerance
            bound = max(self.pitch_max, abs(reference_pitch) + 0.5 * self.pitch_max)
            realised[1] &= abs(state[3]) <= bound - self.pitch_integral_margin
            sigma = sigma + period * e0[:3] * realised[[0, 2, 1]]
            limit = self.sigma_limit / self.kappa
            np.clip(sigma, -limit, limit, out=sigma)
        return sigma

    def assemble_cost(self, Y: np.ndarray, y0: np.ndarray, a_ref: np.ndarray, e0: np.ndarray, sigma: np.ndarray,
             a_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H, b)`` of the step's cost from the prediction ``y = y0 + Y z``, the feed-forward
        ``a_ref``, the measured error ``e0``, the integral states and the previous command (module
        docstring)."""
        offset = np.zeros(5)
        offset[:3] = self.kappa * sigma
        # approach: the cross-track and vertical errors beyond ``approach_error_max_m`` are not priced
        # (a constant shift over the horizon), so a vehicle far off the path approaches it at an angle
        # it can still turn out of (module docstring, "Approach")
        excess = e0[1:3] - np.clip(e0[1:3], -self.approach_max, self.approach_max)
        offset[1:3] -= excess
        target = y0 + np.tile(offset, self.horizon)
        YW = Y.T * self.W
        H = 2.0 * (YW @ Y) + self.H_moves
        b = 2.0 * (YW @ target - self.blocking_Ra @ a_ref - self.D_Rd[:, :3] @ a_prev)
        return H, b

    def set_pitch_rows(self, box_lo: np.ndarray, box_hi: np.ndarray, pitch_gain: np.ndarray,
                       pitch_free: np.ndarray, reference_pitch: np.ndarray) -> None:
        """Fill the QP's rows (numpy path): the command box ``[box_lo, box_hi]``, then ``θ_k = θ_r,k + g0_k + G_k z``
        within ``±max(θ_max, |θ_r,k| + θ_max/2)`` on every stage, each relaxed to admit the constant
        pitch-rate command (41 trials across the pitch-rate box) whose largest violation is least."""
        nz, n = self.n_z, self.horizon
        self.row_lo[:nz], self.row_hi[:nz] = box_lo, box_hi
        self.rows[nz:nz + n] = pitch_gain
        bound = np.maximum(self.pitch_max, np.abs(reference_pitch) + 0.5 * self.pitch_max)
        lo = -bound - reference_pitch - pitch_free
        hi = bound - reference_pitch - pitch_free
        # the pitch rows depend on the pitch-rate moves only; a constant command c gives G z = c Σ_q G
        reachable = np.outer(self.pitch_rate_trials, pitch_gain[:, self.pitch_columns].sum(axis=1))
        violation = np.maximum(reachable - hi, lo - reachable).max(axis=1)
        best = reachable[int(np.argmin(violation))]
        np.minimum(lo, best, out=self.row_lo[nz:nz + n])
        np.maximum(hi, best, out=self.row_hi[nz:nz + n])

    def write_program(self, H: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """The step's cost, command box ``[lo, hi]`` and pitch rows into the Drake program (only when
        a Drake solver runs)."""
        self._cost_eval.UpdateCoefficients(H, b)
        self.box.evaluator().UpdateLowerBound(lo)
        self.box.evaluator().UpdateUpperBound(hi)
        pitch = slice(self.n_z, self.n_z + self.horizon)
        self.pitch_rows.evaluator().UpdateCoefficients(self.rows[pitch], self.row_lo[pitch], self.row_hi[pitch])
