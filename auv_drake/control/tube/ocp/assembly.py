"""Assembly of one channel QP, from the linearisation to the rows (paper eqs. 12, 13/37 and 15).

Two interchangeable assemblers build the same QP (to rounding, ``tests/test_ocp_kernels.py``) into
the buffers of the parts (:class:`~auv_drake.control.tube.ocp.cost.TrackingCost` ``H``, ``b`` and
the :class:`~auv_drake.control.tube.ocp.layout.RowLayout` rows the solver chain reads):

- :class:`CompiledAssembler`: one compiled call, :func:`~auv_drake.control.tube.ocp.kernels.assemble`
  (in the flexible mode from ``s_0 > 0`` the bounds first, in the same call:
  :func:`~auv_drake.control.tube.ocp.kernels.assemble_flexible`);
- :class:`NumpyAssembler`: the parts' own numpy methods, the reference of the kernel.

:class:`~auv_drake.control.tube.channel_ocp.ChannelOcp` is given an :data:`AssemblerFactory` (a
class of this module or any callable with the same signature) and builds its assembler on its
parts; it holds no compiled/numpy switch of its own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from auv_drake.control.tube.ocp import kernels
from auv_drake.control.tube.ocp.bounds import FlexibleBounds, RigidBounds, StageBounds, StartupBounds
from auv_drake.control.tube.ocp.condenser import Condenser
from auv_drake.control.tube.ocp.cost import TrackingCost
from auv_drake.control.tube.ocp.kernel_records import ChannelQpModel, QpBuffers, StageBoundArrays
from auv_drake.control.tube.ocp.layout import RowLayout

__all__ = ["AssembledQp", "QpAssembler", "AssemblerFactory", "CompiledAssembler", "NumpyAssembler",
           "BaseBounds", "BoundsProvider", "stage0_rows"]

BaseBounds = tuple[np.ndarray, np.ndarray, float, float]
"""The channel's original bounds ``(x_lo (n), x_hi (n), u_max, Δu_max)``."""

BoundsProvider = StartupBounds | RigidBounds | FlexibleBounds
"""The per-mode bounds of :mod:`~auv_drake.control.tube.ocp.bounds`."""


@dataclass(frozen=True, slots=True)
class AssembledQp:
    """One assembled QP: ``x̄_k = x_free,k + G_k Δ`` as ``E = [x_free | G]`` (eq. 15), the steady
    state ``x_s`` and the cost ``½ Δ'HΔ + b'Δ`` (eqs. 13/37), the tube levels ``s`` of the bounds,
    whether the bounds are non-empty (``feasible``) and whether the stage-0 rows are (``rows_ok``).
    The rows themselves are in the channel's :class:`RowLayout`."""

    E: np.ndarray
    x_s: np.ndarray
    H: np.ndarray
    b: np.ndarray
    levels: np.ndarray
    feasible: bool
    rows_ok: bool


class QpAssembler(Protocol):
    """Builds one step's QP of a channel (:meth:`assemble`)."""

    reference: bool
    """Whether this is the numpy reference (its flexible bounds are then computed by numpy too)."""

    def assemble(self, provider: BoundsProvider, s0: float, measured: np.ndarray | None, x0: np.ndarray,
                 plan_x: np.ndarray, u_prev: float, x_d: np.ndarray, speeds: np.ndarray | None,
                 known: np.ndarray, shift: bool, feedback: float, applied_prev: float | None) -> AssembledQp:
        """The QP of ``provider``'s bounds from ``s0`` (``measured``: the state that may relax the
        ``startup``/``guarded`` box), linearised along the (shifted, if ``shift``) ``plan_x``."""
        ...


AssemblerFactory = Callable[[Condenser, TrackingCost, RowLayout, BaseBounds], QpAssembler]
"""Builds a channel's assembler on its parts: :class:`CompiledAssembler` or :class:`NumpyAssembler`."""


def stage0_rows(base_bounds: BaseBounds, bounds: StageBounds, u_prev: float, feedback: float,
                applied_prev: float | None) -> tuple[float, float, float, float] | None:
    """``(ū_0 lo, ū_0 hi, Δū_0 lo, Δū_0 hi)`` of the exact stage-0 rows, or ``None`` without
    ``applied_prev``.

    The actual input ``τ_0 = ū_0 + feedback`` meets the original input and rate bounds, and the
    nominal input stays inside its own bound (the box of the mismatch bound); see
    :meth:`~auv_drake.control.tube.channel_ocp.ChannelOcp.solve`.
    """
    if applied_prev is None:
        return None
    fb = float(feedback)
    _, _, u_abs, du_abs = base_bounds
    u_nominal = float(bounds.u_max[0])
    return (max(-u_abs - fb, -u_nominal), min(u_abs - fb, u_nominal),
            applied_prev - du_abs - fb - u_prev, applied_prev + du_abs - fb - u_prev)


class CompiledAssembler:
    """The QP by one compiled call on the parts' coefficients and buffers
    (:func:`~auv_drake.control.tube.ocp.kernels.assemble`,
    :func:`~auv_drake.control.tube.ocp.kernels.assemble_flexible`).

    ``E`` is a buffer of this assembler and ``H``, ``b`` those of the cost: overwritten by the next call.
    """

    reference = False

    def __init__(self, condenser: Condenser, cost: TrackingCost, layout: RowLayout, base_bounds: BaseBounds) -> None:
        n, N = condenser.model.n, condenser.horizon
        self._n, self._horizon = n, N
        self._no_speeds = np.zeros(N)
        self._no_speeds.setflags(write=False)
        model = ChannelQpModel(coefficients=condenser.coefficients, feature_offsets=condenser.feature_offsets,
                               scheduled=condenser.scheduled, state_weights=np.asarray(cost.Q, float),
                               stage_weights=cost.weights, twice_increment_weight=2.0 * cost.R,
                               facet_normals=layout.F, facet_offsets=layout.f, row_offsets=layout.offsets,
                               input_bound=base_bounds[2], rate_bound=base_bounds[3])
        self._E = np.empty((n * N, N + 1))
        self._H, self._b = cost.H, cost.b
        buffers = QpBuffers(condensed_prediction=self._E, hessian=cost.H, gradient=cost.b, constraint_matrix=layout.A,
                            lower=layout.lo, upper=layout.hi)
        flexible_scratch = StageBoundArrays(state_lower=np.empty((N + 1, n)), state_upper=np.empty((N + 1, n)),
                                            input_max=np.empty(N), rate_max=np.empty(N))
        # the kernels take each record as the plain tuple of its fields (kernel_records: typed in C, any layout)
        self._model, self._buffers, self._flexible_scratch = tuple(model), tuple(buffers), tuple(flexible_scratch)

    def assemble(self, provider: BoundsProvider, s0: float, measured: np.ndarray | None, x0: np.ndarray,
                 plan_x: np.ndarray, u_prev: float, x_d: np.ndarray, speeds: np.ndarray | None,
                 known: np.ndarray, shift: bool, feedback: float, applied_prev: float | None) -> AssembledQp:
        """:meth:`QpAssembler.assemble`; flexible bounds from ``s_0 > 0`` are computed in the same
        call, into scratch arrays (only the levels ``s`` leave it)."""
        x_s = np.empty(self._n)
        # the fields of a ChannelStepInputs, in order (a record built by keyword would cost ≈ 2 µs more a call)
        step = (x0, plan_x, shift, self._no_speeds if speeds is None else speeds, known, u_prev, x_d,
                applied_prev is not None, float(feedback), 0.0 if applied_prev is None else float(applied_prev))
        if isinstance(provider, FlexibleBounds) and provider.compiled and provider.computes(s0):
            s = np.empty(self._horizon + 1)
            feasible, rows_ok = kernels.assemble_flexible(provider.kernel_constants, self._model, float(s0), step, s,
                                                          self._flexible_scratch, x_s, self._buffers)
            return AssembledQp(self._E, x_s, self._H, self._b, s, feasible, rows_ok)
        bounds = provider(s0, measured)
        stage_bounds = (bounds.x_lo, bounds.x_hi, bounds.u_max, bounds.du_max)  # a StageBoundArrays
        rows_ok = kernels.assemble(self._model, step, stage_bounds, x_s, self._buffers)
        return AssembledQp(self._E, x_s, self._H, self._b, bounds.s, bounds.feasible, rows_ok)


class NumpyAssembler:
    """The QP by the parts' numpy methods (the kernel's reference).

    Linearised along ``x̂ = (x̄_0, shifted plan)`` (eq. 12; affine in the input: ``û`` does not
    enter), condensed (eq. 15), the steady state and the cost (eqs. 13/37), the rows.
    """

    reference = True

    def __init__(self, condenser: Condenser, cost: TrackingCost, layout: RowLayout, base_bounds: BaseBounds) -> None:
        self._condenser, self._cost, self._layout, self._base_bounds = condenser, cost, layout, base_bounds

    def assemble(self, provider: BoundsProvider, s0: float, measured: np.ndarray | None, x0: np.ndarray,
                 plan_x: np.ndarray, u_prev: float, x_d: np.ndarray, speeds: np.ndarray | None,
                 known: np.ndarray, shift: bool, feedback: float, applied_prev: float | None) -> AssembledQp:
        """:meth:`QpAssembler.assemble` (fresh ``E``, ``H``, ``b``)."""
        bounds = provider(s0, measured)
        N = self._condenser.horizon
        lin = self._condenser.linearise_along(x0, plan_x[2:N + 1] if shift else plan_x[1:N], speeds, known)
        E = self._condenser.condense(lin, x0, u_prev)
        x_s = self._cost.steady_state(x_d, lin, float(bounds.u_max[-1]))
        H, b = self._cost.assemble(E, x_d, x_s)
        stage0 = stage0_rows(self._base_bounds, bounds, u_prev, feedback, applied_prev)
        rows_ok = self._layout.write(E, bounds, x_s, u_prev, stage0)
        return AssembledQp(E, x_s, H, b, bounds.s, bounds.feasible, rows_ok)
