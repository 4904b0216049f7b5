"""The argument records of the compiled channel-OCP kernels (:mod:`~auv_drake.control.tube.ocp.kernels`),
their types in the kernels' signatures and how the kernels are compiled (:func:`jit`).

Each record is a ``NamedTuple`` built by its owner (once; the step's :class:`ChannelStepInputs`
every call) and passed to a kernel as the plain tuple of its fields, ``tuple(record)``; the kernel
reads the fields by name (``ChannelQpModel(*model).coefficients``, free in compiled code). numba
types a plain tuple in its C dispatcher and converts its arrays of any layout or write flag to the
one signature; a ``NamedTuple`` argument it types in Python on every call (≈ 0.5 µs per field,
≈ 20 µs per call of ``assemble_flexible``) and converts none of its arrays.

numba's cache watches only the file of a compiled function: the kernels' machine code is
compiled against these records' field order, which :data:`LAYOUT_FINGERPRINT` stands for; the
kernels' module rebuilds its cache when it was compiled against another one.
"""

from __future__ import annotations

import warnings
import zlib
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit, types

__all__ = ["ChannelQpModel", "ChannelStepInputs", "StageBoundArrays", "FlexibleTubeConstants", "QpBuffers",
           "LAYOUT_FINGERPRINT", "jit", "record_type"]


class ChannelQpModel(NamedTuple):
    """The constants of one channel OCP every step reads: model, cost, rows and original bounds (built once)."""

    coefficients: np.ndarray  # C_f of Y = Σ_f φ_f C_f, (n_f, n, n + 2) (Condenser.coefficients)
    feature_offsets: np.ndarray  # the offset of each feature in φ, −1 if absent (Condenser.feature_offsets)
    scheduled: bool  # whether the speed features enter φ
    state_weights: np.ndarray  # the diagonal of Q (n,) (TrackingCost.Q)
    stage_weights: np.ndarray  # the blocks 2W_k of stages 1 … N: 2Q, …, 2P_T (N, n, n) (TrackingCost.weights)
    twice_increment_weight: float  # 2R, R the weight of the increments Δ
    facet_normals: np.ndarray  # F of the terminal facets F (x̄_N − x_s) ≤ f + σ (RowLayout.F)
    facet_offsets: np.ndarray  # f (RowLayout.f)
    row_offsets: np.ndarray  # the first row of the states, facets, inputs and rates (RowLayout.offsets)
    input_bound: float  # the original |τ| bound of the stage-0 rows on the actual input
    rate_bound: float  # the original |Δτ| bound of the stage-0 rows


class ChannelStepInputs(NamedTuple):
    """One step's inputs: the linearisation point (eq. 12), the target and the stage-0 rows (new every call)."""

    initial_state: np.ndarray  # x̄_0 (n,)
    previous_plan_states: np.ndarray  # the previous plan (N + 1, n)
    shift_plan: bool  # read the plan shifted: x̂_k = plan[k + 1] at stage k ≥ 1, else plan[k]
    stage_speeds: np.ndarray  # the stage speeds (N,), read only when the model is scheduled
    known_acceleration: np.ndarray  # the known acceleration (n,)
    previous_input: float  # ū_{−1}
    target_state: np.ndarray  # x_d (n,)
    has_stage0_rows: bool  # whether the exact stage-0 rows on the actual input τ_0 = ū_0 + feedback apply
    feedback: float  # the feedback of τ_0
    previous_applied_input: float  # the input applied at the previous step (of |τ_0 − it| ≤ rate_bound)


class StageBoundArrays(NamedTuple):
    """The stage bounds of one mode (StageBounds without s): inputs of assemble, outputs of the flexible bounds."""

    state_lower: np.ndarray  # x_lo (N + 1, n)
    state_upper: np.ndarray  # x_hi (N + 1, n)
    input_max: np.ndarray  # u_max (N,); the steady state's input bound is u_max[N − 1]
    rate_max: np.ndarray  # du_max (N,)


class FlexibleTubeConstants(NamedTuple):
    """The constants of eqs. (38)–(39) of one channel's flexible bounds (FlexibleBounds.kernel_constants)."""

    contraction: float  # ρ of s_{k+1} = ρ s_k + const + Σ_i a_i s_k^{i+1}
    recursion_constant: float  # const
    power_coefficients: np.ndarray  # the a_i
    column_coefficients: np.ndarray  # the slope of each column x_lo, x_hi, u_max, c_Δ s, ē₀ + (ē − ē₀) s (2n + 3,)
    column_base: np.ndarray  # the intercept of each column (2n + 3,)
    rate_max: float  # the untightened rate bound Δu_max
    rate_floored: bool  # whether the rate tightening is max(c_Δ s, ē₀ + (ē − ē₀) s) (else c_Δ s)
    box_clamped: bool  # whether the state rows meet [box_lower, box_upper[:n]] and the input box_upper[n]
    box_lower: np.ndarray  # the nominal box's lower state bound (n,)
    box_upper: np.ndarray  # its upper state bound and input bound (n + 1,)


class QpBuffers(NamedTuple):
    """The arrays the kernels write the QP into, allocated once by the caller (the solver chain reads them)."""

    condensed_prediction: np.ndarray  # E = [x_free | G] (n N, N + 1), eq. (15)
    hessian: np.ndarray  # H; H[:N, :N] written (TrackingCost.H)
    gradient: np.ndarray  # b; b[:N] written (TrackingCost.b)
    constraint_matrix: np.ndarray  # A; every row but σ ≥ 0 written (RowLayout.A)
    lower: np.ndarray  # lo (RowLayout.lo)
    upper: np.ndarray  # hi (RowLayout.hi)


def array_type(ndim: int, dtype: types.Type = types.float64, readonly: bool = False,
               layout: str = "A") -> types.Array:
    """An array type of the signatures: any layout for a call's inputs (views, copies and read-only
    arrays all convert to it), C order for the constants and buffers a channel OCP allocates once."""
    return types.Array(dtype, ndim, layout, readonly=readonly)


COMPILE_OPTIONS = {"error_model": "numpy"}
"""IEEE division (no ``ZeroDivisionError`` paths: every divisor is checked before it is used)."""


def jit(*signature: types.Type) -> Callable[[Callable], Callable]:
    """``njit(*signature, cache=True)``, or without the on-disk cache where numba has nowhere to write it.

    numba caches beside the kernels' module, else in its user-wide cache directory (or
    ``NUMBA_CACHE_DIR``); with none of them writable (a read-only install for a user without a cache
    directory) it raises at decoration. The kernels are then compiled in every process that imports
    them (a few seconds).
    """

    def decorate(func: Callable) -> Callable:
        try:
            return njit(*signature, cache=True, **COMPILE_OPTIONS)(func)
        except RuntimeError as error:  # numba.core.caching: "cannot cache function …: no locator available"
            if "locator" not in str(error):
                raise
            warnings.warn("numba cannot cache the channel-OCP kernels (no writable cache directory): they are "
                          "compiled in every process; set NUMBA_CACHE_DIR to a writable directory to keep them",
                          RuntimeWarning, stacklevel=1)
            return njit(*signature, **COMPILE_OPTIONS)(func)

    return decorate


def record_type(record: type[tuple], **field_types: types.Type) -> types.Tuple:
    """The plain tuple a kernel takes for ``record``: one type per field, given by name in the field order."""
    if tuple(field_types) != record._fields:
        raise TypeError(f"{record.__name__}: types given for {tuple(field_types)}, fields {record._fields}")
    return types.Tuple(tuple(field_types.values()))


LAYOUT_FINGERPRINT = zlib.crc32(repr([(record.__name__, record._fields) for record in
                                      (ChannelQpModel, ChannelStepInputs, StageBoundArrays, FlexibleTubeConstants,
                                       QpBuffers)] + [sorted(COMPILE_OPTIONS.items())]).encode())
"""A stable hash of every record's field order and of the compile options: what the machine code bakes in."""

IN1, IN2 = (array_type(d, readonly=True) for d in (1, 2))  # a call's inputs
CONST1, CONST2, CONST3 = (array_type(d, readonly=True, layout="C") for d in (1, 2, 3))  # built once
OUT1, OUT2 = (array_type(d, layout="C") for d in (1, 2))  # outputs
INDEX = array_type(1, types.int64, readonly=True, layout="C")
F64, BOOL = types.float64, types.boolean

# the records' types in the kernels' signatures: the constants of one channel OCP (built once), one
# call's inputs (any layout and write flag), the bounds, the buffers
MODEL = record_type(ChannelQpModel, coefficients=CONST3, feature_offsets=INDEX, scheduled=BOOL,
                    state_weights=CONST1, stage_weights=CONST3, twice_increment_weight=F64, facet_normals=CONST2,
                    facet_offsets=CONST1, row_offsets=INDEX, input_bound=F64, rate_bound=F64)
STEP = record_type(ChannelStepInputs, initial_state=IN1, previous_plan_states=IN2, shift_plan=BOOL,
                   stage_speeds=IN1, known_acceleration=IN1, previous_input=F64, target_state=IN1,
                   has_stage0_rows=BOOL, feedback=F64, previous_applied_input=F64)
BOUNDS = record_type(StageBoundArrays, state_lower=IN2, state_upper=IN2, input_max=IN1, rate_max=IN1)
BOUNDS_OUT = record_type(StageBoundArrays, state_lower=OUT2, state_upper=OUT2, input_max=OUT1, rate_max=OUT1)
TUBE = record_type(FlexibleTubeConstants, contraction=F64, recursion_constant=F64, power_coefficients=CONST1,
                   column_coefficients=CONST1, column_base=CONST1, rate_max=F64, rate_floored=BOOL,
                   box_clamped=BOOL, box_lower=CONST1, box_upper=CONST1)
BUFFERS = record_type(QpBuffers, condensed_prediction=OUT2, hessian=OUT2, gradient=OUT1,
                      constraint_matrix=OUT2, lower=OUT1, upper=OUT1)
