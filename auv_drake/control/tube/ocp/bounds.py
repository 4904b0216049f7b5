"""Per-stage bounds of the channel OCP, one provider per mode (paper eqs. 3, 14, 38 and 39).

Every provider returns a :class:`StageBounds`: state boxes ``x_lo,k ≤ x̄_k ≤ x_hi,k`` for
``k = 0 … N``, input and rate bounds ``|ū_k| ≤ u_max,k``, ``|Δū_k| ≤ Δu_max,k`` for ``k < N``,
and the tube levels ``s_k`` they were tightened with (rigid-tube units: ``s = 1`` is Ω).

- ``startup`` (:class:`StartupBounds`): the original constraint sets of eq. (3) — the start-up mode
  and the ``mpc`` baseline, which run the nominal MPC from the measured state;
- ``rigid`` (:class:`RigidBounds`): the offline tightening ``X ⊖ Ω``, ``U ⊖ KΩ`` of eq. (14)
  (:class:`~auv_drake.synthesis.results.Tightening`);
- ``flexible`` (:class:`FlexibleBounds`): eq. (38) as the fast QP — row ``j`` at stage ``k``
  tightened by ``c_j s_k`` with ``s_{k+1} = ρ s_k + w̃(s_k)`` the smallest tube of eq. (39)
  (:func:`flexible_levels`; the synthesis' ``TubeTable.row_tightening`` when ``s_0 = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_drake.control.tube.ocp import kernels
from auv_drake.control.tube.ocp.kernel_records import FlexibleTubeConstants
from auv_drake.synthesis.results import Tightening, TubeTable

__all__ = ["StageBounds", "StartupBounds", "startup_guard", "RigidBounds", "FlexibleBounds", "NominalBox",
           "flexible_levels", "tube_recursion", "rate_floor"]


def tube_recursion(rho: float, const: float, coeffs: tuple[float, ...], s0: float, steps: int) -> list[float]:
    """``s_0 … s_steps`` of eq. (39), ``s_{k+1} = ρ s_k + const + Σ_i a_i s_k^{i+1}``, as plain floats
    (:func:`~auv_drake.control.tube.ocp.kernels.tube_levels`, the recursion the compiled bounds use)."""
    s = np.empty(steps + 1)
    kernels.tube_levels(float(s0), float(rho), float(const), np.asarray(coeffs, float).reshape(-1), s)
    return s.tolist()


def _recursion_constants(table: TubeTable) -> tuple[float, float, tuple[float, ...]]:
    """``(ρ, sqrt(c_δu) c_w, a)`` of eq. (39) as floats."""
    return (float(table.rho), float(np.sqrt(table.c_delta_u) * table.c_w),
            tuple(float(v) for v in np.asarray(table.a, float)))


def flexible_levels(table: TubeTable, s0: float, steps: int) -> np.ndarray:
    """Smallest flexible tube ``s_0 … s_steps`` of eqs. (38)–(39): ``s_{k+1} = ρ s_k + w̃(s_k)``.

    ``w̃(s) = sqrt(c_δu) c_w + Σ_i a_i s^{i+1}`` (``a`` as stored in the table, ``a_i ≥ 0``).
    """
    return np.array(tube_recursion(*_recursion_constants(table), float(s0), steps))


@dataclass(frozen=True)
class StageBounds:
    """Bounds of one OCP (read-only arrays), and whether they describe a non-empty set."""

    x_lo: np.ndarray  # (N+1, n)
    x_hi: np.ndarray  # (N+1, n)
    u_max: np.ndarray  # (N,)
    du_max: np.ndarray  # (N,)
    s: np.ndarray  # (N+1,)
    feasible: bool

    @classmethod
    def constant(cls, x_lo: np.ndarray, x_hi: np.ndarray, u_max: float, du_max: float, s: float,
                 horizon: int) -> StageBounds:
        """The same box at every stage (``s`` the tube level it stands for)."""
        arrays = (np.tile(x_lo, (horizon + 1, 1)), np.tile(x_hi, (horizon + 1, 1)), np.full(horizon, u_max),
                  np.full(horizon, du_max), np.full(horizon + 1, float(s)))
        for a in arrays:
            a.setflags(write=False)
        feasible = bool(np.all(x_lo <= x_hi) and u_max >= 0 and du_max >= 0)
        return cls(*arrays, feasible)

    def as_tuple(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(x_lo, x_hi, u_max, du_max, s)``."""
        return self.x_lo, self.x_hi, self.u_max, self.du_max, self.s


def startup_guard(tightening: Tightening, table: TubeTable, n: int, horizon: int,
                  first_stage_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The state rows of the tube controllers' start-up OCP, ``(lower, upper)`` per stage ``(N+1, n)``.

    ``first_stage_only`` (heading): ``X`` at every stage but the first, which is
    ``X ⊖ s_1 Ω``, ``s_1`` the level one step of the flexible tube of eqs. (38)–(39) reaches from
    ``s_0 = 0`` (the synthesis' ``TubeTable``), never tighter than the rigid ``X ⊖ Ω`` (the rigid
    box where the table is not certified). Otherwise (surge, depth) the rigid ``X ⊖ Ω`` at every stage
    (:class:`StartupBounds` says why each).
    """
    lo = np.asarray(tightening.state_lower, float).reshape(n)
    hi = np.asarray(tightening.state_upper, float).reshape(n)
    rigid_hi = hi - np.asarray(tightening.state_upper_tightened, float).reshape(n)
    rigid_lo = np.asarray(tightening.state_lower_tightened, float).reshape(n) - lo
    if not first_stage_only:
        return np.tile(lo + rigid_lo, (horizon + 1, 1)), np.tile(hi - rigid_hi, (horizon + 1, 1))
    rows = np.asarray(table.row_tightening, float)
    if table.certified and rows.ndim == 2 and rows.shape[0] >= 2 and rows.shape[1] >= n:
        rigid_hi, rigid_lo = np.minimum(rows[1, :n], rigid_hi), np.minimum(rows[1, :n], rigid_lo)
    lower, upper = np.tile(lo, (horizon + 1, 1)), np.tile(hi, (horizon + 1, 1))
    stage1 = min(1, horizon)
    lower[stage1] += rigid_lo
    upper[stage1] -= rigid_hi
    return lower, upper


class StartupBounds:
    """The original sets of eq. (3) at every stage — relaxed when the measured state is outside.

    The nominal MPC of the start-up mode and of the ``mpc`` baseline runs from the *measured*
    state, which disturbances and model error can push outside the state box (e.g. surge above
    1.2 m/s with 30 % less drag than modelled). Hard box rows are then infeasible at the first
    stages, and the shifted-plan fallback would hold the input (on REMUS the vehicle then kept
    accelerating: a Monte Carlo campaign finding). Instead, each violated bound is relaxed to the
    measured value plus 5 % of the box width on every stage: the problem stays feasible, the
    tracking cost pulls the state back, and the bound returns to the box with the measurement.

    ``guard`` (``(lower, upper)``, each ``(n,)`` or per stage ``(N+1, n)``; the start-up of the tube
    controllers): the state rows of stage ``k`` are the guard's instead of ``X``'s; inputs and rates
    keep the original bounds (the applied input is ``ū_0`` itself). The tube controllers pass
    :func:`startup_guard`. Because ``x̄_0 = x`` every step, a start-up step is a tube step from
    ``z_0 = 0`` (held feedback ``K z_0 = 0``), so ``z_1 ∈ s_1 Ω`` (one step of eq. 39) and a nominal
    with ``x̄_1 ∈ X ⊖ s_1 Ω`` gives ``x_1 = x̄_1 + z_1 ∈ X``: the actual state stays in ``X`` whenever
    it starts there and the one-step error stays within the bound.

    - Heading: ``X ⊖ s_1 Ω`` at stage 1 and ``X`` beyond. Its start-up is the approach turn to
      the path; a tail bound ``X ⊖ Ω`` held the turn to the tube's nominal yaw rate (a 0.45 s
      horizon cannot bring the yaw rate down to a tighter tail bound in time).
    - Surge and depth: ``X ⊖ Ω`` at every stage. Their start-up drives the state towards a command
      near the edge of the box (the surge cap, the heave of a climb), where the plan rides the tail
      bound; with ``X`` there the measured state crossed the stage-1 guard, the relaxation below
      lifted the row above ``X``, and the state overshot the box (surge 1.206 m/s against 1.2 on
      ``paper-certified``, heave 0.0229 m/s against 0.02 in a climb from 1 m below the path).

    A measured state outside the stage-1 guard relaxes the violated bound to ``X``'s on every stage
    (or the measurement plus 5 % of the box width, if higher); outside ``X`` to the measurement plus
    the 5 % margin, as without a guard.
    """

    def __init__(self, tightening: Tightening, n: int, horizon: int,
                 guard: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.x_lo = np.asarray(tightening.state_lower, float).reshape(n)
        self.x_hi = np.asarray(tightening.state_upper, float).reshape(n)
        self.horizon = horizon
        self._margin = 0.05 * (self.x_hi - self.x_lo)
        stages = (horizon + 1, n)
        if guard is None:
            g_lo, g_hi = np.broadcast_to(self.x_lo, stages), np.broadcast_to(self.x_hi, stages)
        else:
            g_lo = np.maximum(np.broadcast_to(np.asarray(guard[0], float), stages), self.x_lo)
            g_hi = np.minimum(np.broadcast_to(np.asarray(guard[1], float), stages), self.x_hi)
        self.g_lo, self.g_hi = np.array(g_lo), np.array(g_hi)
        for a in (self.g_lo, self.g_hi):
            a.setflags(write=False)
        box = StageBounds.constant(self.x_lo, self.x_hi, float(tightening.input_max),
                                   float(tightening.rate_max), 0.0, horizon)
        self._box = StageBounds(self.g_lo, self.g_hi, box.u_max, box.du_max, box.s,
                                bool(np.all(self.g_lo <= self.g_hi)) and box.feasible)
        stage1 = min(1, horizon)
        self._g_lo_list, self._g_hi_list = self.g_lo[stage1].tolist(), self.g_hi[stage1].tolist()

    def __call__(self, s0: float = 0.0, x0: np.ndarray | None = None) -> StageBounds:
        """The (guard) box, or the box relaxed around a measured state ``x0`` outside it."""
        if x0 is not None:
            values = x0.tolist()
            if any(v > h for v, h in zip(values, self._g_hi_list)) or any(
                    v < lo for v, lo in zip(values, self._g_lo_list)):
                return self._relaxed(np.asarray(x0, float))
        return self._box

    def _relaxed(self, x0: np.ndarray) -> StageBounds:
        box = self._box
        stage1 = min(1, self.horizon)
        above, below = x0 > self.g_hi[stage1], x0 < self.g_lo[stage1]
        x_hi = np.where(above, np.maximum(self.x_hi, x0 + self._margin), self.g_hi)
        x_lo = np.where(below, np.minimum(self.x_lo, x0 - self._margin), self.g_lo)
        return StageBounds(x_lo, x_hi, box.u_max, box.du_max, box.s, box.feasible)


class RigidBounds:
    """The offline tightening of eq. (14) at every stage (``s_k = 1``: the rigid tube Ω).

    ``box`` (optional ``(lower, upper)``) is intersected with the tightened state box: the box the
    additive mismatch bound covers, and for surge the scheduled speed window (:class:`NominalBox`).
    """

    def __init__(self, tightening: Tightening, n: int, horizon: int, box: NominalBox | None = None) -> None:
        lo = np.asarray(tightening.state_lower_tightened, float).reshape(n)
        hi = np.asarray(tightening.state_upper_tightened, float).reshape(n)
        u_max = float(tightening.input_max_tightened)
        if box is not None:
            lo, hi, u_max = np.maximum(lo, box.lower), np.minimum(hi, box.upper), min(u_max, box.input_max)
        self._box = StageBounds.constant(lo, hi, u_max, float(tightening.rate_max_tightened), 1.0, horizon)

    def __call__(self, s0: float = 0.0, x0: np.ndarray | None = None) -> StageBounds:
        """The tightened box (``s0`` and ``x0`` do not matter)."""
        return self._box


@dataclass(frozen=True)
class NominalBox:
    """Where the nominal must stay in every tube mode: ``lower ≤ x̄ ≤ upper``, ``|ū| ≤ input_max``.

    The additive mismatch bound (``δ_CD h(x̄)`` and the speed-hold part) is computed over such a box
    (eq. 11 tightening); for surge it may also be the scheduled speed window of heading and depth
    (``speed_range`` shrunk by the surge tube), so that the measured speed stays in that range.
    """

    lower: np.ndarray
    upper: np.ndarray
    input_max: float

    @classmethod
    def of(cls, tube: object, n: int) -> NominalBox:
        """The box of a channel's offline data: the synthesis' ``nominal_box_lower/upper`` (and
        ``nominal_input_max``) when it publishes them, else the rigid tightened box of eq. (11)."""
        tt = tube.tightening
        lo = getattr(tube, "nominal_box_lower", None)
        hi = getattr(tube, "nominal_box_upper", None)
        u = getattr(tube, "nominal_input_max", None)
        published = lo is not None and hi is not None and np.size(lo) == n and np.size(hi) == n
        lo = lo if published else tt.state_lower_tightened
        hi = hi if published else tt.state_upper_tightened
        u = u if published and u is not None and float(u) > 0.0 else tt.input_max_tightened
        return cls(np.asarray(lo, float).reshape(n).copy(), np.asarray(hi, float).reshape(n).copy(), float(u))

    @classmethod
    def unbounded(cls, n: int) -> NominalBox:
        """No box (eq. 38 as the paper writes it)."""
        return cls(np.full(n, -np.inf), np.full(n, np.inf), np.inf)

    def intersect(self, lower: np.ndarray, upper: np.ndarray) -> NominalBox:
        """This box intersected with ``[lower, upper]`` (state rows only)."""
        return NominalBox(np.maximum(self.lower, lower), np.minimum(self.upper, upper), self.input_max)


class FlexibleBounds:
    """Eq. (38): row ``j`` at stage ``k`` tightened by ``c_j s_k``, ``s`` the smallest tube of eq. (39).

    ``c`` are the table's ``row_coefficients`` (``n`` state rows, then the input and the rate).
    From ``s_0 = 0`` the synthesis' precomputed ``row_tightening`` is used; from ``s_0 > 0`` the
    scalar recursion :func:`tube_recursion`.

    Two corrections make the rows certified (``docs/design.md`` §11):

    - ``box`` (:class:`NominalBox`): the state rows are intersected with the box the additive
      mismatch bound covers and the input row with its nominal input bound, so the nominal never
      enters the strip ``X ⊖ s_k Ω`` minus that box, where the bound was not computed;
    - ``rate_floor`` ``ē₀``: the per-period change of the feedback, ``|K Δz| ≤ ē₀ + (ē − ē₀) s`` for
      ``z ∈ sΩ`` (``ē = sample_error``, ``ē₀`` the disturbance part that does not shrink with
      ``s``), so the rate row is tightened by ``max(c_Δ s_k, ē₀ + (ē − ē₀) s_k)`` — the table's
      ``c_Δ s_k`` alone under-bounds it at small ``s``.

    The set is non-empty iff every stage's state rows, input and rate bounds are.

    From ``s_0 > 0`` the bounds are computed by :func:`~auv_drake.control.tube.ocp.kernels.flexible_bounds`
    (``compiled``, the default) or by the numpy reference :meth:`_from_levels` of :meth:`levels`;
    both give the same values.
    """

    def __init__(self, tightening: Tightening, table: TubeTable, n: int, horizon: int,
                 box: NominalBox | None = None, rate_floor: float = 0.0, sample_error: float = 0.0,
                 compiled: bool = True) -> None:
        N = horizon
        self.n, self.horizon = n, N
        self.compiled = bool(compiled)
        self.x_lo = np.asarray(tightening.state_lower, float).reshape(n)
        self.x_hi = np.asarray(tightening.state_upper, float).reshape(n)
        self.u_max, self.du_max = float(tightening.input_max), float(tightening.rate_max)
        self.row_coefficients = np.asarray(table.row_coefficients, float)
        self._constants = _recursion_constants(table)
        self.box = box
        self.rate_floor = float(max(rate_floor, 0.0))
        self.rate_slope = float(max(sample_error - self.rate_floor, 0.0))
        rows = np.asarray(table.row_tightening, float)
        self._from_zero = (self._build(np.asarray(table.s, float)[:N + 1], rows[:N + 1])
                           if rows.shape[0] >= N + 1 else None)
        # the columns of :meth:`_from_levels`: x_lo + c_x s, x_hi − c_x s, u_max − c_u s, c_Δ s,
        # ē₀ + (ē − ē₀) s, each as base + coefficient · s (the same values as :meth:`_build`)
        c = self.row_coefficients
        self._coefficients = np.concatenate([c[:n], -c[:n], [-c[n], c[n + 1], self.rate_slope]])
        self._base = np.concatenate([self.x_lo, self.x_hi, [self.u_max, 0.0, self.rate_floor]])
        self._floored = not (self.rate_floor == 0.0 and self.rate_slope == 0.0)
        self._upper_clamp = None if box is None else np.append(box.upper, box.input_max)
        rho, const, powers = self._constants
        self.kernel_constants = tuple(FlexibleTubeConstants(
            contraction=rho, recursion_constant=const, power_coefficients=np.array(powers, float),
            column_coefficients=self._coefficients, column_base=self._base, rate_max=self.du_max,
            rate_floored=self._floored, box_clamped=box is not None,
            box_lower=np.full(n, -np.inf) if box is None else np.ascontiguousarray(box.lower, float),
            box_upper=np.full(n + 1, np.inf) if box is None else self._upper_clamp))
        """The :class:`~auv_drake.control.tube.ocp.kernel_records.FlexibleTubeConstants` of the compiled
        flexible bounds, as the plain tuple the kernels take."""

    def rate_tightening(self, s: np.ndarray) -> np.ndarray:
        """``max(c_Δ s, ē₀ + (ē − ē₀) s)`` per stage: the bound of ``|K Δz|`` for ``z ∈ sΩ``."""
        c_d = self.row_coefficients[self.n + 1]
        base = c_d * s
        if self.rate_floor == 0.0 and self.rate_slope == 0.0:
            return base
        return np.maximum(base, self.rate_floor + self.rate_slope * s)

    def _build(self, s: np.ndarray, tight: np.ndarray) -> StageBounds:
        n, N = self.n, self.horizon
        x_lo = self.x_lo + tight[:, :n]
        x_hi = self.x_hi - tight[:, :n]
        u_max = self.u_max - tight[:N, n]
        du_max = self.du_max - np.maximum(tight[:N, n + 1], self.rate_tightening(s[:N]))
        box = self.box
        if box is not None:
            np.maximum(x_lo, box.lower, out=x_lo)
            np.minimum(x_hi, box.upper, out=x_hi)
            np.minimum(u_max, box.input_max, out=u_max)
        feasible = bool(np.all(x_lo <= x_hi) and np.all(u_max >= 0.0) and np.all(du_max >= 0.0))
        return StageBounds(x_lo, x_hi, u_max, du_max, s, feasible)

    def levels(self, s0: float) -> np.ndarray:
        """``s_0 … s_N`` of eq. (39) from ``s0`` (:func:`flexible_levels` of this channel's table)."""
        return np.array(tube_recursion(*self._constants, float(s0), self.horizon))

    def _from_levels(self, s: np.ndarray) -> StageBounds:
        """:meth:`_build` of the tightening ``c s_k`` (the same values, in one outer product)."""
        n, N = self.n, self.horizon
        columns = np.multiply.outer(s, self._coefficients)
        columns += self._base
        x_lo, x_hi, u_max = columns[:, :n], columns[:, n:2 * n], columns[:N, 2 * n]
        rate = columns[:N, 2 * n + 1]
        if self._floored:  # max(c_Δ s, ē₀ + (ē − ē₀) s): rate_tightening
            rate = np.maximum(rate, columns[:N, 2 * n + 2])
        du_max = self.du_max - rate
        if self.box is not None:
            np.maximum(x_lo, self.box.lower, out=x_lo)
            np.minimum(columns[:, n:2 * n + 1], self._upper_clamp, out=columns[:, n:2 * n + 1])  # x_hi, u_max
        feasible = bool((x_lo <= x_hi).all() and u_max.min() >= 0.0 and du_max.min() >= 0.0)
        return StageBounds(x_lo, x_hi, u_max, du_max, s, feasible)

    def computes(self, s0: float) -> bool:
        """Whether the bounds from ``s0`` are computed (else the synthesis' table from ``s_0 = 0``)."""
        return not (s0 == 0.0 and self._from_zero is not None)

    def empty(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """New arrays ``(s (N+1), x_lo (N+1, n), x_hi, u_max (N), du_max (N))`` for the kernels to fill."""
        n, N = self.n, self.horizon
        return np.empty(N + 1), np.empty((N + 1, n)), np.empty((N + 1, n)), np.empty(N), np.empty(N)

    def __call__(self, s0: float = 0.0, x0: np.ndarray | None = None) -> StageBounds:
        """The flexible bounds from the initial level ``s0`` (``x0`` does not matter)."""
        if not self.computes(s0):
            return self._from_zero
        if not self.compiled:
            return self._from_levels(self.levels(s0))
        s, x_lo, x_hi, u_max, du_max = self.empty()
        feasible = kernels.flexible_bounds(float(s0), self.kernel_constants, s, (x_lo, x_hi, u_max, du_max))
        return StageBounds(x_lo, x_hi, u_max, du_max, s, feasible)


def rate_floor(tube: object, model: object, period: float) -> float:
    """``ē₀``: the part of the per-period feedback change ``|K Δz|`` that does not shrink with ``s``.

    The synthesis bounds ``|K Δz| ≤ ē = T a / (1 − T b)`` with ``a = max_j ‖K A_cl,j‖_{γP⁻¹} + ‖K B_ω‖₁``
    and ``b = max_j |K B_j|`` (:func:`auv_drake.synthesis.lmi.sample_error_bound`). For ``z ∈ sΩ`` the
    first term of ``a`` scales with ``s`` and the disturbance term ``‖K B_ω‖₁`` (``B_ω = M⁻¹
    diag(disturbance_bound)``) does not, so ``|K Δz| ≤ ē₀ + (ē − ē₀) s`` with
    ``ē₀ = T ‖K B_ω‖₁ / (1 − T b)``. ``B_ω = M⁻¹ F`` with ``F`` the certified disturbance columns
    (``ChannelTube.disturbance_matrix``, else ``diag(disturbance_bound)``); ``b`` is taken over the
    input matrix at the speeds of the LDI's speed range (``ldi_speed_range``, else ``speed_range``).
    A synthesis that publishes ``sample_error_floor`` is used as is.

    Parameters
    ----------
    tube
        The channel's :class:`~auv_drake.synthesis.results.ChannelTube`.
    model
        The channel's :class:`~auv_drake.model.channels.ChannelModel` (``mass_inverse``, ``scheduled``).
    period
        ``T`` (s).
    """
    explicit = getattr(tube, "sample_error_floor", None)
    if explicit is not None:
        return float(explicit)
    ebar = float(getattr(tube, "sample_error", 0.0))
    K = np.asarray(tube.K, float).reshape(-1)
    if hasattr(tube, "disturbance_matrix"):
        F = np.asarray(tube.disturbance_matrix(), float)
    else:
        F = np.diag(np.asarray(getattr(tube, "disturbance_bound", np.zeros(0)), float).reshape(-1))
    if ebar <= 0.0 or F.ndim != 2 or F.shape[0] != K.size or not np.all(np.isfinite(F)):
        return 0.0
    kw = float(np.sum(np.abs(K @ (np.asarray(model.mass_inverse, float) @ F))))
    ldi = tuple(float(v) for v in getattr(tube, "ldi_speed_range", (0.0, 0.0)))
    lo, hi = ldi if ldi[1] > ldi[0] else (float(v) for v in tube.speed_range)
    _, B = model.scheduled(np.linspace(lo, hi, 5))
    b = float(np.max(np.abs(np.asarray(B, float).reshape(5, -1) @ K)))
    if period * b >= 1.0:
        return ebar
    return float(min(ebar, period * kw / (1.0 - period * b)))
