"""Compiled update of the path guidance QP: one numba call per step (:mod:`.path_guidance`).

:func:`assemble_path_qp` does in one call what the numpy path of
:class:`~auv_drake.control.guidance.path_guidance.UnderactuatedGuidance` does in about a hundred
small array operations (:meth:`~auv_drake.control.guidance.path_prediction.PathPrediction.predict`,
the conditional integration of ``σ``, the cost and the pitch rows of :mod:`.path_qp`): the
path-frame errors ``e_0``, the exact stepping of the position errors between the reference frames of
consecutive stages, the condensed outputs ``y = y_0 + Y z``, the cost ``½ z'Hz + b'z`` and the relaxed
pitch rows.
:func:`finish_path_step` is the step's tail after the solve: the ramped command, the plan's surge
and ``v_d``. The numpy path stays the reference the kernels are tested against
(``tests/test_path_guidance.py``, ``UnderactuatedGuidance(..., reference=True)``).

The arithmetic is the same, stage by stage, in loops (the products of the numpy path become sums in
a fixed order, and the sparse rows of the stage map ``Φ_k`` are not multiplied out): results equal
the numpy path to rounding (≈ 1e-16 relative). The kernels write into buffers the caller allocated
once. The machine code is cached beside this module (``cache=True``; numba's user-wide cache
directory when the package directory is read-only); with nowhere to write it the kernels are
compiled in every process (:func:`_jit`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np
from numba import njit

__all__ = ["CONSTANTS", "assemble_path_qp", "finish_path_step", "path_qp_constants"]

_MIN_LINEARISATION_SPEED = 0.3  # m/s, as in path_prediction
_TWO_PI = 2.0 * math.pi


def _jit(func: Callable) -> Callable:
    """``njit(cache=True)`` with IEEE division, or without the on-disk cache where numba has none."""
    try:
        return njit(cache=True, error_model="numpy")(func)
    except RuntimeError as error:  # "cannot cache function …: no locator available"
        if "cache" not in str(error):
            raise
        warnings.warn("numba cannot cache the path-guidance kernels (no writable cache directory): they are "
                      "compiled in every process", RuntimeWarning, stacklevel=2)
        return njit(error_model="numpy")(func)


@_jit
def _wrap(angle: float) -> float:
    """``wrap_angle``: to (−π, π]."""
    wrapped = (angle + math.pi) % _TWO_PI - math.pi
    return math.pi if wrapped == -math.pi else wrapped


@_jit
def _rotation(theta: float, psi: float, out: np.ndarray) -> None:
    """``R(θ, ψ) = R_z(ψ) R_y(θ)`` into ``out`` (3, 3)."""
    ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    out[0, 0], out[0, 1], out[0, 2] = cp * ct, -sp, cp * st
    out[1, 0], out[1, 1], out[1, 2] = sp * ct, cp, sp * st
    out[2, 0], out[2, 1], out[2, 2] = -st, 0.0, ct


CONSTANTS = ("step_length", "period", "k_v", "k_w", "integral_gain", "integral_limit", "integral_error_limit",
             "approach_error_max", "pitch_max", "surge_speed_min", "surge_speed_max", "along_track_error_max",
             "pitch_integral_margin", "crab_margin")
"""The scalars at the start of :func:`assemble_path_qp`'s ``constants``; then the lags ``α`` (3), the
integral tracking tolerances (3), the output weights ``W`` (5N) and the pitch-rate trials."""


def path_qp_constants(scalars: dict[str, float], lag: np.ndarray, tracking_tolerance: np.ndarray,
                      weights: np.ndarray, pitch_rate_trials: np.ndarray) -> np.ndarray:
    """The ``constants`` vector of :func:`assemble_path_qp` (:data:`CONSTANTS`, then the arrays)."""
    return np.concatenate([[float(scalars[name]) for name in CONSTANTS], lag, tracking_tolerance, weights,
                           pitch_rate_trials]).astype(float)


def _jit_reassociating(func: Callable) -> Callable:
    """``njit`` allowing the reassociation of sums (vectorised dot products), cached as :func:`_jit`."""
    try:
        return njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})(func)
    except RuntimeError as error:
        if "cache" not in str(error):
            raise
        return njit(error_model="numpy", fastmath={"reassoc", "contract"})(func)


@_jit_reassociating
def _weighted_gram(Yt, weights, target, gram, linear):
    """``gram = Yᵀ W Y`` (both triangles) and ``linear = Yᵀ W target`` from ``Yt = Yᵀ`` (n_z × 5N):
    the products of the numpy path (``Y.T * W @ Y``) as dot products over the outputs, whose order
    of summation the compiler may change (rounding only, as BLAS does)."""
    nz, m = Yt.shape
    YWt = np.empty((nz, m))
    for i in range(nz):
        for r in range(m):
            YWt[i, r] = Yt[i, r] * weights[r]
    for i in range(nz):
        for j in range(i, nz):
            acc = 0.0
            for r in range(m):
                acc += YWt[i, r] * Yt[j, r]
            gram[i, j] = acc
            gram[j, i] = acc
        acc = 0.0
        for r in range(m):
            acc += YWt[i, r] * target[r]
        linear[i] = acc


@_jit
def assemble_path_qp(state, preview, current, plan_u, a_prev, sigma_in, history, record_history,
                     surge_floor, surge_cap, ground_speed_cap, constants, stage_move, cost_maps, box_lo,
                     box_hi, rows, row_lo, row_hi, H, out):
    """One step's QP of the path guidance into ``H``, ``out`` and the rows (module docstring).

    Parameters
    ----------
    state, preview, current
        The step's measurement (10), the preview the QP uses (N+1, 6) and the current estimate (3).
    plan_u, a_prev, sigma_in, history
        The guidance memory: the previous plan's surge (N), command (3) and integral states (3), and
        the reference history (newest first).
    record_history
        With ``record_history``: shift ``history`` by one sample, record ``preview[0]`` as the newest
        and, when the vehicle is more than ``along_track_error_max`` behind it, return ``False`` at
        once (nothing else written: the caller re-samples the preview for the catch-up and calls
        again without ``record_history``).
    surge_floor, surge_cap, ground_speed_cap, box_lo, box_hi
        The surge floor and cap through the water, the cap over ground at which the yaw-rate bound holds
        the preview's tightest turn, and the command box (``n_z`` each, over ground); its surge entries
        are written: ``box_lo[0::3] = max(surge_speed_min, floor + u_c)`` and
        ``box_hi[0::3] = max(min(surge_speed_max, cap + u_c, ground_speed_cap), box_lo[0])``, with
        ``u_c`` the body-frame surge component of the current (the limits through the water,
        :meth:`~auv_drake.control.guidance.command_limits.CommandLimits.limit_surge_through_the_water`).
    constants, stage_move, cost_maps
        The guidance's constants (:func:`path_qp_constants`), the move of each stage (N) and
        ``[H_moves | B_lᵀR_a | (DᵀR_Δ)[:, :3]]`` (``n_z × (n_z + 3N + 3)``: the move part of ``H``,
        the feed-forward and the previous command's maps into ``b``).
    rows, row_lo, row_hi, H, out
        Written: the QP's rows (the command box, then ``G z ∈ [lo, hi]`` per stage; the box part of
        ``rows`` is the constant identity and left alone), the Hessian and ``out = (b (n_z), e_0 (5),
        ν_c (3, linear part), σ (3))``.

    Returns
    -------
    bool
        Whether the QP was assembled (``False``: catch-up, see ``record_history``).
    """
    n = plan_u.shape[0]
    nz = H.shape[0]
    (step_length, period, k_v, k_w, kappa, sigma_limit, sigma_error_limit, approach_max, pitch_max,
     surge_speed_min, surge_speed_max, along_max, pitch_margin, crab_margin) = (
        constants[0], constants[1], constants[2], constants[3], constants[4], constants[5], constants[6],
        constants[7], constants[8], constants[9], constants[10], constants[11], constants[12], constants[13])
    lag = constants[14:17]
    tracking_tolerance = constants[17:20]
    weights = constants[20:20 + 5 * n]
    pitch_rate_trials = constants[20 + 5 * n:]
    H_moves = cost_maps[:, :nz]
    blocking_Ra = cost_maps[:, nz:nz + 3 * n]
    D_Rd_prev = cost_maps[:, nz + 3 * n:]
    b = out[:nz]
    e0 = out[nz:nz + 5]
    nu_c = out[nz + 5:nz + 8]
    sigma_out = out[nz + 8:nz + 11]
    h = step_length
    if record_history:
        for r in range(history.shape[0] - 1, 0, -1):
            for i in range(6):
                history[r, i] = history[r - 1, i]
        for i in range(6):
            history[0, i] = preview[0, i]
        ct = math.cos(preview[0, 3])
        along = (ct * math.cos(preview[0, 4]) * (state[0] - preview[0, 0])
                 + ct * math.sin(preview[0, 4]) * (state[1] - preview[0, 1])
                 - math.sin(preview[0, 3]) * (state[2] - preview[0, 2]))
        if along < -along_max:
            return False
    # e_0 = (R_rᵀ(p − p_r), θ − θ_r, ψ − ψ_r) at the first reference sample
    rot = np.empty((n + 1, 3, 3))
    for k in range(n + 1):
        _rotation(preview[k, 3], preview[k, 4], rot[k])
    for i in range(3):
        e0[i] = (rot[0, 0, i] * (state[0] - preview[0, 0]) + rot[0, 1, i] * (state[1] - preview[0, 1])
                 + rot[0, 2, i] * (state[2] - preview[0, 2]))
    x = state[3] - preview[0, 3]
    e0[3] = x - _TWO_PI * np.rint(x / _TWO_PI)
    x = state[4] - preview[0, 4]
    e0[4] = x - _TWO_PI * np.rint(x / _TWO_PI)
    # ν_c = R(η)ᵀ V_c (linear part)
    body = np.empty((3, 3))
    _rotation(state[3], state[4], body)
    for i in range(3):
        nu_c[i] = body[0, i] * current[0] + body[1, i] * current[1] + body[2, i] * current[2]
    low = max(surge_speed_min, surge_floor + nu_c[0])
    high = max(min(surge_speed_max, surge_cap + nu_c[0], ground_speed_cap), low)
    for j in range(0, nz, 3):
        box_lo[j] = low
        box_hi[j] = high
    for j in range(nz):
        row_lo[j], row_hi[j] = box_lo[j], box_hi[j]
    u_m, v_m, w_m, q_m, r_m = state[5], state[6], state[7], state[8], state[9]
    psi_m = state[4]
    u_c = math.cos(psi_m) * current[0] + math.sin(psi_m) * current[1]
    w_aff = w_m - k_w * q_m
    # the horizontal velocity in the path frame linearised about the measured course error ē, limited
    # to the crab the current estimate can demand (path_prediction.crab_linearisation_angle)
    crab_max = math.asin(min(math.sqrt(current[0] * current[0] + current[1] * current[1])
                             / max(plan_u[0], _MIN_LINEARISATION_SPEED), 1.0)) + crab_margin
    e_bar = min(max(e0[4], -crab_max), crab_max)
    c_bar, s_bar = math.cos(e_bar), math.sin(e_bar)
    # x = (e (5), realised (u, q, r) (3)) with its affine column nz: x_{k+1} = Φ_k x_k + Γ_k z + c_k
    traj = np.empty((n, 8, nz + 1))
    start = np.zeros((8, nz + 1))
    for i in range(5):
        start[i, nz] = e0[i]
    start[5, nz], start[6, nz], start[7, nz] = u_m, q_m, r_m
    a_ref = np.empty(3 * n)
    inv_u = np.empty(n)
    course_u = np.empty(n)
    course_v = np.empty(n)
    course_0 = np.empty(n)
    v_aff = np.empty(n)
    vmap = np.zeros((3, 8))
    phi = np.empty((3, 8))
    frame = np.empty((3, 3))
    dpos = np.empty(3)
    dp = np.empty(3)
    affine = np.empty(3)
    for k in range(n):
        for i in range(3):
            dpos[i] = preview[k + 1, i] - preview[k, i]
        speed = math.sqrt(dpos[0] * dpos[0] + dpos[1] * dpos[1] + dpos[2] * dpos[2]) / h
        if not speed > 1e-6:
            speed = preview[k, 5]
        d_theta = preview[k + 1, 3] - preview[k, 3]
        d_psi = _wrap(preview[k + 1, 4] - preview[k, 4])
        cos_theta = rot[k, 2, 2]  # cos θ_r,k
        a_ref[3 * k], a_ref[3 * k + 1], a_ref[3 * k + 2] = speed, d_theta / h, (d_psi / h) * cos_theta
        u_lin = max(plan_u[k], _MIN_LINEARISATION_SPEED)
        inv_u[k] = 1.0 / u_lin
        norm = u_lin * u_lin + v_m * v_m
        course_u[k], course_v[k], course_0[k] = u_lin / norm, v_m / norm, math.atan2(v_m, u_lin)
        v_aff[k] = v_m - k_v * r_m - u_c * _wrap(preview[k, 4] - psi_m)
        lateral_slope = u_lin * c_bar - v_m * s_bar
        along_slope = -(u_lin * s_bar + v_m * c_bar)
        # Q_k = R_{k+1}ᵀ R_k, Δp_k = R_kᵀ (p_r,k+1 − p_r,k)
        for i in range(3):
            for j in range(3):
                frame[i, j] = rot[k + 1, 0, i] * rot[k, 0, j] + rot[k + 1, 1, i] * rot[k, 1, j] \
                    + rot[k + 1, 2, i] * rot[k, 2, j]
            dp[i] = rot[k, 0, i] * dpos[0] + rot[k, 1, i] * dpos[1] + rot[k, 2, i] * dpos[2]
        # E + h D_k (the velocity map) and Φ_k rows 0–2 = Q_k (E + h D_k)
        vmap[0, 0] = vmap[1, 1] = vmap[2, 2] = 1.0
        vmap[0, 5] = h * c_bar
        vmap[0, 3], vmap[0, 4] = h * w_m, h * (along_slope + s_bar * u_c)
        vmap[0, 7] = -h * s_bar * k_v
        vmap[1, 4] = h * (lateral_slope - c_bar * u_c)
        vmap[1, 5] = h * s_bar
        vmap[1, 7] = h * c_bar * k_v + 0.5 * h * h * (lateral_slope - c_bar * u_c) / cos_theta
        vmap[2, 3] = -h * u_lin
        vmap[2, 6] = h * k_w - 0.5 * h * h * u_lin
        for i in range(3):
            for j in range(8):
                phi[i, j] = frame[i, 0] * vmap[0, j] + frame[i, 1] * vmap[1, j] + frame[i, 2] * vmap[2, j]
        affine[0] = -h * (s_bar * v_aff[k] + along_slope * e_bar) - dp[0]
        affine[1] = h * (c_bar * v_aff[k] - lateral_slope * e_bar) - dp[1]
        affine[2] = h * w_aff - dp[2]
        cur = start if k == 0 else traj[k - 1]
        nxt = traj[k]
        for i in range(3):
            for c in range(nz + 1):
                nxt[i, c] = 0.0
            for s in range(8):
                factor = phi[i, s]
                for c in range(nz + 1):
                    nxt[i, c] += factor * cur[s, c]
        pitch_step = h / cos_theta
        for c in range(nz + 1):
            nxt[3, c] = cur[3, c] + h * cur[6, c]
            nxt[4, c] = cur[4, c] + pitch_step * cur[7, c]
        for i in range(3):
            decay = 1.0 - lag[i]
            for c in range(nz + 1):
                nxt[5 + i, c] = decay * cur[5 + i, c]
        for i in range(3):
            nxt[i, nz] += frame[i, 0] * affine[0] + frame[i, 1] * affine[1] + frame[i, 2] * affine[2]
        nxt[3, nz] += -d_theta
        nxt[4, nz] += -d_psi
        move = 3 * stage_move[k]
        for i in range(3):
            nxt[5 + i, move + i] += lag[i]
    # outputs y = y0 + Y z per stage: positions, flight-path error e_θ − w/ū, course error over ground
    # e_ψ + atan2(v̄, ū) + (ū (v − v̄) − v̄ (u − ū)) / (ū² + v̄²)
    Yt = np.empty((nz, 5 * n))  # Yᵀ
    y0 = np.empty(5 * n)
    for k in range(n):
        r = 5 * k
        iu = inv_u[k]
        cu, cv = course_u[k], course_v[k]
        course = 1.0 - cu * u_c
        kw_u, kv_u = k_w * iu, k_v * cu
        for c in range(nz):
            Yt[c, r], Yt[c, r + 1], Yt[c, r + 2] = traj[k, 0, c], traj[k, 1, c], traj[k, 2, c]
            Yt[c, r + 3] = traj[k, 3, c] - kw_u * traj[k, 6, c]
            Yt[c, r + 4] = traj[k, 4, c] * course + kv_u * traj[k, 7, c] - cv * traj[k, 5, c]
        y0[r], y0[r + 1], y0[r + 2] = traj[k, 0, nz], traj[k, 1, nz], traj[k, 2, nz]
        y0[r + 3] = traj[k, 3, nz] - iu * (w_aff + k_w * traj[k, 6, nz])
        y0[r + 4] = (traj[k, 4, nz] * course + cu * (v_aff[k] + k_v * traj[k, 7, nz]) - cv * traj[k, 5, nz]
                     + course_0[k])
    # integral states: σ̇ = e_p (conditional integration, clipped)
    for i in range(3):
        sigma_out[i] = sigma_in[i]
    if (abs(e0[0]) < sigma_error_limit and abs(e0[1]) < sigma_error_limit and abs(e0[2]) < sigma_error_limit
            and kappa > 0.0):
        surge_ok = abs(a_prev[0] - state[5]) <= tracking_tolerance[0]
        pitch_ok = (abs(a_prev[1] - state[8]) <= tracking_tolerance[1]
                    and abs(state[3]) <= max(pitch_max, abs(preview[0, 3]) + 0.5 * pitch_max) - pitch_margin)
        yaw_ok = abs(a_prev[2] - state[9]) <= tracking_tolerance[2]
        limit = sigma_limit / kappa
        for i, realised in ((0, surge_ok), (1, yaw_ok), (2, pitch_ok)):
            value = sigma_in[i] + period * e0[i] * (1.0 if realised else 0.0)
            sigma_out[i] = min(max(value, -limit), limit)
    offset = np.zeros(5)
    for i in range(3):
        offset[i] = kappa * sigma_out[i]
    for i in (1, 2):
        excess = e0[i] - min(max(e0[i], -approach_max), approach_max)
        offset[i] -= excess
    # H = 2 YᵀWY + H_moves, b = 2 (YᵀW (y0 + offset) − B_lᵀR_a a_r − DᵀR_Δ[:, :3] a_prev)
    target = np.empty(5 * n)
    for r in range(5 * n):
        target[r] = y0[r] + offset[r % 5]
    gram = np.empty((nz, nz))
    linear = np.empty(nz)
    _weighted_gram(Yt, weights, target, gram, linear)
    # the feed-forward term B_lᵀ R_a a_r: stage k's command rows go to its move's entries
    feed = np.zeros(nz)
    for k in range(n):
        move = 3 * stage_move[k]
        for i in range(3):
            c = 3 * k + i
            feed[move + i] += blocking_Ra[move + i, c] * a_ref[c]
    for i in range(nz):
        for j in range(nz):
            H[i, j] = 2.0 * gram[i, j] + H_moves[i, j]
        prev = D_Rd_prev[i, 0] * a_prev[0] + D_Rd_prev[i, 1] * a_prev[1] + D_Rd_prev[i, 2] * a_prev[2]
        b[i] = 2.0 * (linear[i] - feed[i] - prev)
    # pitch rows θ_k = θ_r,k + g0_k + G_k z within ±max(θ_max, |θ_r,k| + θ_max/2), relaxed to admit
    # the constant pitch-rate command whose largest violation is least
    best_violation = np.inf
    best = 0
    reach = np.empty(n)
    for k in range(n):
        reach[k] = 0.0
        for c in range(nz):
            rows[nz + k, c] = traj[k, 3, c]
        for c in range(1, nz, 3):
            reach[k] += traj[k, 3, c]
        theta_r = preview[k + 1, 3]
        bound = max(pitch_max, abs(theta_r) + 0.5 * pitch_max)
        row_lo[nz + k] = -bound - theta_r - traj[k, 3, nz]
        row_hi[nz + k] = bound - theta_r - traj[k, 3, nz]
    for t in range(pitch_rate_trials.shape[0]):
        worst = -np.inf
        for k in range(n):
            value = pitch_rate_trials[t] * reach[k]
            worst = max(worst, max(value - row_hi[nz + k], row_lo[nz + k] - value))
        if worst < best_violation:
            best_violation, best = worst, t
    for k in range(n):
        value = pitch_rate_trials[best] * reach[k]
        row_lo[nz + k] = min(row_lo[nz + k], value)
        row_hi[nz + k] = max(row_hi[nz + k], value)
    return True


@_jit
def finish_path_step(z, a_prev, constants, stage_move, nu_c, a_out, plan_u_out, v_d_out):
    """The step's tail: the command ramped to the first move under the increment limit (the turn
    held to what the reached speed allows), the plan's surge per stage and ``v_d`` (written;
    ``a_out`` may be ``a_prev``: each entry is read before it is written).

    ``constants = (increment limits (3), 1 with the capability limits else 0, turn per speed, k_v, k_w)``.
    """
    a_step = constants[:3]
    capability = constants[3] > 0.5
    turn_per_speed, k_v, k_w = constants[4], constants[5], constants[6]
    for i in range(3):
        a_out[i] = a_prev[i] + min(max(z[i] - a_prev[i], -a_step[i]), a_step[i])
    if capability:  # the turn the reached speed through the water holds
        turn = turn_per_speed * max(a_out[0] - nu_c[0], 0.0)
        a_out[2] = min(max(a_out[2], -turn), turn)
    for k in range(stage_move.shape[0]):
        plan_u_out[k] = max(z[3 * stage_move[k]], _MIN_LINEARISATION_SPEED)
    v_d_out[0] = a_out[0]
    v_d_out[1] = k_v * a_out[2] + nu_c[1]
    v_d_out[2] = k_w * a_out[1] + nu_c[2]
    v_d_out[3] = a_out[1]
    v_d_out[4] = a_out[2]
