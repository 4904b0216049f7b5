"""Compiled assembly of the channel QP: one numba kernel per step (paper eqs. 12, 13/37, 15, 38–39).

:func:`assemble` does in one call what the numpy parts of :mod:`auv_drake.control.tube.ocp` do in about
forty (:meth:`Condenser.linearise_along <auv_drake.control.tube.ocp.condenser.Condenser.linearise_along>`,
:meth:`Condenser.condense <auv_drake.control.tube.ocp.condenser.Condenser.condense>`,
:meth:`TrackingCost.steady_state <auv_drake.control.tube.ocp.cost.TrackingCost.steady_state>`,
:meth:`TrackingCost.assemble <auv_drake.control.tube.ocp.cost.TrackingCost.assemble>`,
:meth:`RowLayout.write <auv_drake.control.tube.ocp.layout.RowLayout.write>`); those stay the reference
the kernel is tested against (``tests/test_ocp_kernels.py``). :func:`flexible_bounds` is the
arithmetic of :class:`~auv_drake.control.tube.ocp.bounds.FlexibleBounds` from ``s_0 > 0``;
:func:`assemble_flexible` is both in one call (the flexible mode from a measured ``s_0``).

The arithmetic is the same, stage by stage, in loops over ``n ≤ 2`` states and ``N`` stages
(< 5 000 flops per channel): the stage features ``φ_k`` times the coefficients ``C_f`` of
``Y = [X | B T | c T]`` (:attr:`Condenser.coefficients
<auv_drake.control.tube.ocp.condenser.Condenser.coefficients>`, the array the numpy path's product is
built from), Horner on ``Y`` for the fifth-order ZOH, forward substitution of the unit lower
block-bidiagonal system of eq. (15) in place of ``dtrsm``, the Gram blocks of eq. (13) with the
block-diagonal weight, the rows. Results equal the numpy path to rounding (different
associations of the same sums, ≈ 1e-16 relative).

The kernels take a few records of :mod:`~auv_drake.control.tube.ocp.kernel_records`, each as the
plain tuple of its fields, and write into buffers the caller allocated once (``QpBuffers``: those
the solver chain reads, ``RowLayout.A``/``lo``/``hi`` and ``TrackingCost.H``/``b``, and ``E``).
Each public kernel has one explicit signature, compiled when this module is imported: a call's
inputs of any layout and write flag, the constants and buffers of a channel OCP in C order. Every
call runs the same machine code and no call compiles. The machine code is cached beside this
module (:func:`~auv_drake.control.tube.ocp.kernel_records.jit`), rebuilt when the records changed.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.core.dispatcher import Dispatcher

from auv_drake.control.tube.ocp import kernel_records as records
from auv_drake.control.tube.ocp.kernel_records import jit as _jit

__all__ = ["assemble", "assemble_flexible", "flexible_bounds", "HORNER"]

_bool, _f64, _in1, _out1 = records.BOOL, records.F64, records.IN1, records.OUT1

HORNER = (1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 1.0 / 2.0, 1.0)
"""``1/(i+1)!`` for ``i = 4 … 0``: the Horner coefficients of ``Γ Y`` (the first one starts ``V``)."""


@_jit()
def _linearise(coefficients: np.ndarray, features: np.ndarray, scheduled: bool, x0: np.ndarray,
               plan_x: np.ndarray, shift: bool, speeds: np.ndarray, known: np.ndarray,
               out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out[k] = [A_d | B_d | c_d]`` of stage ``k`` about ``x̂_k`` (eq. 12; module docstring).

    ``x̂_0 = x0``, ``x̂_k = plan_x[k + 1]`` (``shift``) or ``plan_x[k]``; ``features`` the offsets
    of ``φ = (1, ū, ū², |x̂|, x̂ ⊙ |x̂|, d, [x̂, x̂ ⊗ x̂])`` in ``coefficients`` (−1: absent).
    """
    N, n, m = out.shape[0], out.shape[1], out.shape[2]
    n_f = coefficients.shape[0]
    one, speed, speed2, absolute, xabs, known_at, x_at, xx_at = (features[0], features[1], features[2],
                                                                 features[3], features[4], features[5],
                                                                 features[6], features[7])
    phi = np.zeros(n_f)
    phi[one] = 1.0
    Y = np.empty((n, m))
    V = np.empty((n, m))
    W = np.empty((n, m))
    for j in range(n):
        phi[known_at + j] = known[j]
    for k in range(N):
        xk = x0 if k == 0 else (plan_x[k + 1] if shift else plan_x[k])
        for j in range(n):
            v = xk[j]
            a = abs(v)
            phi[absolute + j] = a
            phi[xabs + j] = v * a
            if x_at >= 0:
                phi[x_at + j] = v
        if xx_at >= 0:
            for j in range(n):
                for i in range(n):
                    phi[xx_at + j * n + i] = xk[j] * xk[i]
        if scheduled:
            phi[speed] = speeds[k]
            phi[speed2] = speeds[k] * speeds[k]
        for i in range(n):  # Y = Σ_f φ_f C_f
            for c in range(m):
                acc = 0.0
                for f in range(n_f):
                    acc += phi[f] * coefficients[f, i, c]
                Y[i, c] = acc
        for i in range(n):
            for c in range(m):
                V[i, c] = HORNER[0] * Y[i, c]
        for step in range(1, len(HORNER)):  # V ← X V + Y/i!, X = Y[:, :n]
            h = HORNER[step]
            for i in range(n):
                for c in range(m):
                    acc = 0.0
                    for j in range(n):
                        acc += Y[i, j] * V[j, c]
                    W[i, c] = acc + h * Y[i, c]
            V, W = W, V
        for i in range(n):  # A_d = I + ΓX, [B_d, c_d] = Γ [B, c] T
            for c in range(m):
                out[k, i, c] = V[i, c]
            out[k, i, i] += 1.0


@_jit()
def _condense(lin: np.ndarray, x0: np.ndarray, u_prev: float, E: np.ndarray) -> None:  # pragma: no cover
    """``E = [x_free,k | G_k]`` (``k = 1 … N``) by forward substitution of eq. (15).

    ``x̄_{k+1} = A_k x̄_k + B_k ū_k + c_k`` with ``ū_k = ū_{−1} + Σ_{j≤k} Δ_j``: the free response
    from ``x̄_0 = x0`` and, per increment ``j``, ``G_{k+1,j} = A_k G_{k,j} + B_k [j ≤ k]``.
    """
    N, n = lin.shape[0], lin.shape[1]
    for k in range(N):
        r = k * n
        for i in range(n):
            acc = lin[k, i, n] * u_prev + lin[k, i, n + 1]
            for j in range(n):
                acc += lin[k, i, j] * (x0[j] if k == 0 else E[r - n + j, 0])
            E[r + i, 0] = acc
            for col in range(N):
                if col > k:
                    E[r + i, 1 + col] = 0.0
                    continue
                acc = lin[k, i, n]
                if k > 0:
                    for j in range(n):
                        acc += lin[k, i, j] * E[r - n + j, 1 + col]
                E[r + i, 1 + col] = acc


@_jit()
def _steady_state(lin: np.ndarray, x_d: np.ndarray, Q: np.ndarray, u_lim: float,
                  x_s: np.ndarray) -> None:  # pragma: no cover - compiled
    """``x_s``: the steady state of the terminal-stage model nearest ``x_d`` (Q metric), ``|u| ≤ u_lim``.

    ``x = d u + e`` with ``d = (I − A)⁻¹B``, ``e = (I − A)⁻¹c``; ``u = d'Q(x_d − e) / d'Qd``, clipped
    (:meth:`TrackingCost.steady_state <auv_drake.control.tube.ocp.cost.TrackingCost.steady_state>`).
    """
    N, n = lin.shape[0], lin.shape[1]
    last = N - 1
    if n == 1:
        a = 1.0 - lin[last, 0, 0]
        if abs(a) < 1e-12:
            x_s[0] = x_d[0]
            return
        d0, e0 = lin[last, 0, 1] / a, lin[last, 0, 2] / a
        denom = d0 * Q[0] * d0
        if not np.isfinite(denom) or denom < 1e-14:
            x_s[0] = x_d[0]
            return
        u = min(max(d0 * Q[0] * (x_d[0] - e0) / denom, -u_lim), u_lim)
        x_s[0] = d0 * u + e0
        return
    i00, i01 = 1.0 - lin[last, 0, 0], -lin[last, 0, 1]
    i10, i11 = -lin[last, 1, 0], 1.0 - lin[last, 1, 1]
    b0, b1 = lin[last, 0, 2], lin[last, 1, 2]
    c0, c1 = lin[last, 0, 3], lin[last, 1, 3]
    det = i00 * i11 - i01 * i10
    if abs(det) < 1e-12:
        x_s[0], x_s[1] = x_d[0], x_d[1]
        return
    d0, d1 = (i11 * b0 - i01 * b1) / det, (-i10 * b0 + i00 * b1) / det
    e0, e1 = (i11 * c0 - i01 * c1) / det, (-i10 * c0 + i00 * c1) / det
    denom = d0 * Q[0] * d0 + d1 * Q[1] * d1
    if not np.isfinite(denom) or denom < 1e-14:
        x_s[0], x_s[1] = x_d[0], x_d[1]
        return
    u = (d0 * Q[0] * (x_d[0] - e0) + d1 * Q[1] * (x_d[1] - e1)) / denom
    u = min(max(u, -u_lim), u_lim)
    x_s[0], x_s[1] = d0 * u + e0, d1 * u + e1


@_jit()
def _cost(E: np.ndarray, x_d: np.ndarray, x_s: np.ndarray, weights: np.ndarray, two_r: float, H: np.ndarray,
          b: np.ndarray) -> None:  # pragma: no cover - compiled
    """``H[:N, :N] = 2 (G'WG + R I)``, ``b[:N] = 2 G'W(e − t)`` (eqs. 13/37, the Gram blocks of ``D'WD``).

    ``D = [e − t | G]`` (``t``: ``x_d`` at stages ``1 … N−1``, ``x_s`` at ``N``) and the
    block-diagonal ``W``: ``weights[k]`` is the block ``2 W_k`` of stage ``k + 1`` (``2 Q``, …,
    ``2 P_T``). Summed stage by stage; row block ``k`` (``x̄_{k+1}``) has no column after ``k``
    (``Δ_j`` enters ``x̄_{k+1}`` for ``j ≤ k`` only), so those products are skipped.
    """
    N, n = weights.shape[0], weights.shape[1]
    weighted = np.empty(n)  # 2 W_k D_k of one column
    for i in range(N):
        b[i] = 0.0
        for j in range(N):
            H[i, j] = 0.0
    for k in range(N):
        r = k * n
        for c in range(k + 2):  # column 0: the residual e − t; column 1 + j: G_{·, j}
            for a in range(n):
                acc = 0.0
                for m in range(n):
                    d = E[r + m, c]
                    if c == 0:
                        d -= x_s[m] if k == N - 1 else x_d[m]
                    acc += weights[k, a, m] * d
                weighted[a] = acc
            for i in range(k + 1):
                acc = 0.0
                for a in range(n):
                    acc += E[r + a, 1 + i] * weighted[a]
                if c == 0:
                    b[i] += acc
                else:
                    H[i, c - 1] += acc
    for i in range(N):
        H[i, i] += two_r


@_jit()
def _write_rows(E: np.ndarray, x_s: np.ndarray, u_prev: float, x_lo: np.ndarray, x_hi: np.ndarray,
                u_max: np.ndarray, du_max: np.ndarray, F: np.ndarray, f: np.ndarray, offsets: np.ndarray,
                has_stage0: bool, u0_lo: float, u0_hi: float, du0_lo: float, du0_hi: float,
                A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:  # pragma: no cover - compiled
    """The rows of :class:`~auv_drake.control.tube.ocp.layout.RowLayout` (its :meth:`write
    <auv_drake.control.tube.ocp.layout.RowLayout.write>`); ``False`` if a stage-0 row is empty.

    ``offsets``: the first row of the states, facets, inputs and rates; ``(u0_lo, u0_hi, du0_lo,
    du0_hi)`` the stage-0 bounds on ``ū_0`` and ``Δū_0`` when ``has_stage0``.
    """
    N, n = x_lo.shape[0] - 1, x_lo.shape[1]
    states, facets, inputs, rates = offsets[0], offsets[1], offsets[2], offsets[3]
    last = (N - 1) * n
    for r in range(N * n):  # x_lo,k ≤ x_free,k + G_k Δ ≤ x_hi,k
        for j in range(N):
            A[states + r, j] = E[r, 1 + j]
        k, i = r // n + 1, r % n
        lo[states + r] = x_lo[k, i] - E[r, 0]
        hi[states + r] = x_hi[k, i] - E[r, 0]
    for p in range(F.shape[0]):  # F G_N Δ − σ ≤ f − F (x_free,N − x_s)
        for j in range(N):
            acc = 0.0
            for a in range(n):
                acc += F[p, a] * E[last + a, 1 + j]
            A[facets + p, j] = acc
        acc = 0.0
        for a in range(n):
            acc += F[p, a] * (E[last + a, 0] - x_s[a])
        hi[facets + p] = f[p] - acc
    for k in range(N):  # inputs and rates
        lo[inputs + k] = -u_prev - u_max[k]
        hi[inputs + k] = u_max[k] - u_prev
        lo[rates + k] = -du_max[k]
        hi[rates + k] = du_max[k]
    if not has_stage0:
        return True
    lo[inputs], hi[inputs] = u0_lo - u_prev, u0_hi - u_prev
    lo[rates], hi[rates] = du0_lo, du0_hi
    return u0_lo - u_prev <= u0_hi - u_prev and du0_lo <= du0_hi


def _assemble_step(model: tuple, step: tuple, bounds: tuple, x_s: np.ndarray,
                   buffers: tuple) -> bool:  # pragma: no cover - compiled
    """One step's QP: linearisation, condensing, steady state, cost and rows; ``False`` if a stage-0
    row is empty.

    ``model``, ``step``, ``bounds`` and ``buffers`` are a ``ChannelQpModel``, ``ChannelStepInputs``,
    ``StageBoundArrays`` and ``QpBuffers`` (:mod:`~auv_drake.control.tube.ocp.kernel_records`, their
    fields); ``x_s`` is the steady state (output). The exact stage-0 rows on the actual input
    ``τ_0 = ū_0 + feedback`` (:meth:`ChannelOcp.solve <auv_drake.control.tube.channel_ocp.ChannelOcp.solve>`):
    ``|τ_0| ≤ input_bound``, ``|τ_0 − previous_applied_input| ≤ rate_bound`` and ``|ū_0| ≤ u_max[0]``.
    """
    model, step = records.ChannelQpModel(*model), records.ChannelStepInputs(*step)  # the fields by name
    bounds, buffers = records.StageBoundArrays(*bounds), records.QpBuffers(*buffers)
    x0, plan_x, u_prev, u_max = step.initial_state, step.previous_plan_states, step.previous_input, bounds.input_max
    E = buffers.condensed_prediction
    N, n = plan_x.shape[0] - 1, x0.shape[0]
    lin = np.empty((N, n, n + 2))
    _linearise(model.coefficients, model.feature_offsets, model.scheduled, x0, plan_x, step.shift_plan,
               step.stage_speeds, step.known_acceleration, lin)
    _condense(lin, x0, u_prev, E)
    _steady_state(lin, step.target_state, model.state_weights, u_max[N - 1], x_s)
    _cost(E, step.target_state, x_s, model.stage_weights, model.twice_increment_weight, buffers.hessian,
          buffers.gradient)
    u0_lo = u0_hi = du0_lo = du0_hi = 0.0
    has_stage0 = step.has_stage0_rows
    if has_stage0:
        u_abs, du_abs, feedback, applied_prev = (model.input_bound, model.rate_bound, step.feedback,
                                                 step.previous_applied_input)
        u_nominal = u_max[0]
        u0_lo = max(-u_abs - feedback, -u_nominal)
        u0_hi = min(u_abs - feedback, u_nominal)
        du0_lo = applied_prev - du_abs - feedback - u_prev
        du0_hi = applied_prev + du_abs - feedback - u_prev
    return _write_rows(E, x_s, u_prev, bounds.state_lower, bounds.state_upper, u_max, bounds.rate_max,
                       model.facet_normals, model.facet_offsets, model.row_offsets, has_stage0, u0_lo, u0_hi,
                       du0_lo, du0_hi, buffers.constraint_matrix, buffers.lower, buffers.upper)


_assemble = _jit()(_assemble_step)  # untyped: inlined into assemble_flexible


def _tube_levels(s0: float, rho: float, const: float, powers: np.ndarray,
                 s: np.ndarray) -> None:  # pragma: no cover - compiled
    """Eq. (39) from ``s_0``: ``s_{k+1} = ρ s_k + const + Σ_i a_i s_k^{i+1}`` into ``s`` (``powers`` the ``a_i``)."""
    level = s0
    for k in range(s.shape[0]):
        s[k] = level
        alpha = 0.0
        power = level
        for a in powers:
            alpha += a * power
            power *= level
        level = rho * level + const + alpha


_levels = _jit()(_tube_levels)  # untyped: inlined into the flexible bounds


@_jit()
def _flexible_bounds(s0: float, constants: tuple, s: np.ndarray, bounds: tuple) -> bool:  # pragma: no cover
    """:func:`flexible_bounds` (its docstring)."""
    tube, bounds = records.FlexibleTubeConstants(*constants), records.StageBoundArrays(*bounds)  # the fields by name
    coefficients, base, lower, upper = tube.column_coefficients, tube.column_base, tube.box_lower, tube.box_upper
    floored, clamped, du_max = tube.rate_floored, tube.box_clamped, tube.rate_max
    x_lo, x_hi, u_out, du_out = bounds.state_lower, bounds.state_upper, bounds.input_max, bounds.rate_max
    N1, n = x_lo.shape[0], x_lo.shape[1]
    _levels(s0, tube.contraction, tube.recursion_constant, tube.power_coefficients, s)
    feasible = True
    for k in range(N1):
        sk = s[k]
        for i in range(n):
            lo_ki = sk * coefficients[i] + base[i]
            hi_ki = sk * coefficients[n + i] + base[n + i]
            if clamped:
                lo_ki = max(lo_ki, lower[i])
                hi_ki = min(hi_ki, upper[i])
            x_lo[k, i], x_hi[k, i] = lo_ki, hi_ki
            if not lo_ki <= hi_ki:
                feasible = False
        if k == N1 - 1:
            break
        u_k = sk * coefficients[2 * n] + base[2 * n]
        if clamped:
            u_k = min(u_k, upper[n])
        rate = sk * coefficients[2 * n + 1] + base[2 * n + 1]
        if floored:
            rate = max(rate, sk * coefficients[2 * n + 2] + base[2 * n + 2])
        du_k = du_max - rate
        u_out[k], du_out[k] = u_k, du_k
        if not (u_k >= 0.0 and du_k >= 0.0):
            feasible = False
    return feasible


assemble = _jit(_bool(records.MODEL, records.STEP, records.BOUNDS, _out1, records.BUFFERS))(_assemble_step)
"""One step's QP, ``assemble(model, step, bounds, x_s, buffers)`` (:func:`_assemble_step`, typed: at import)."""


tube_levels = _jit(types.none(_f64, _f64, _f64, _in1, _out1))(_tube_levels)
"""Eq. (39) from ``s_0`` (:func:`_tube_levels`, typed: compiled at import); the one recursion of the
flexible tube, also behind :func:`~auv_drake.control.tube.ocp.bounds.tube_recursion`."""


@_jit(_bool(_f64, records.TUBE, _out1, records.BOUNDS_OUT))
def flexible_bounds(s0: float, constants: tuple, s: np.ndarray, bounds: tuple) -> bool:  # pragma: no cover
    """Eqs. (38)–(39) from ``s_0``: the levels ``s`` and the stage ``bounds`` (a ``StageBoundArrays``,
    outputs); ``True`` iff non-empty.

    ``s_{k+1} = ρ s_k + const + Σ_i a_i s_k^{i+1}`` (:func:`~auv_drake.control.tube.ocp.bounds.tube_recursion`);
    every column is ``base + coefficient · s_k``: ``x_lo + c_x s``, ``x_hi − c_x s``, ``u_max − c_u s``,
    the rate tightening ``c_Δ s`` and its floor ``ē₀ + (ē − ē₀) s`` (taken when ``rate_floored``);
    with ``box_clamped`` the state rows are intersected with ``[box_lower, box_upper[:n]]`` and the
    input bound with ``box_upper[n]``. ``constants`` is a ``FlexibleTubeConstants``
    (:attr:`FlexibleBounds.kernel_constants <auv_drake.control.tube.ocp.bounds.FlexibleBounds.kernel_constants>`).
    """
    return _flexible_bounds(s0, constants, s, bounds)


@_jit(types.UniTuple(_bool, 2)(records.TUBE, records.MODEL, _f64, records.STEP, _out1, records.BOUNDS_OUT, _out1,
                               records.BUFFERS))
def assemble_flexible(constants: tuple, model: tuple, s0: float, step: tuple, s: np.ndarray, bounds: tuple,
                      x_s: np.ndarray, buffers: tuple) -> tuple[bool, bool]:  # pragma: no cover - compiled
    """:func:`flexible_bounds` from ``s0`` into ``s`` and ``bounds``, then :func:`assemble` on those
    bounds, in one call: ``(bounds non-empty, stage-0 rows non-empty)``.

    The flexible mode from a measured ``s_0 > 0`` (eqs. 38–39) computes its bounds every step; this
    is then the step's only compiled call.
    """
    feasible = _flexible_bounds(s0, constants, s, bounds)
    rows_ok = _assemble(model, step, bounds, x_s, buffers)
    return feasible, rows_ok


@_jit(types.int64())
def _compiled_layout() -> int:  # pragma: no cover - compiled
    """The record layout this machine code was compiled against (``kernel_records.LAYOUT_FINGERPRINT``)."""
    return records.LAYOUT_FINGERPRINT


if _compiled_layout() != records.LAYOUT_FINGERPRINT:  # a cache of other records (numba watches this file only)
    for _kernel in [value for value in globals().values() if isinstance(value, Dispatcher)]:
        _kernel.recompile()  # in definition order: the helpers' caches are flushed before the kernels compile
