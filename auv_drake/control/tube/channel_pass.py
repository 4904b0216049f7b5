"""One pass over the three channel OCPs of a control step (paper Algorithm 2, lines 4–8).

The channels are solved in order, surge first: heading and depth are scheduled on the surge
channel's nominal plan of the same pass, ``ū_k = u_meas + (x̄_surge,k − x̄_surge,0)`` (propagated
with the predicted surge speed), and the depth known term uses the surge input just settled::

    for each channel c (surge, heading, depth):
        start   = start(c)                          x̄_0, ū_{−1}, s_0, K z, τ_{k−1}
        known   = M_c⁻¹ d_c(pose, ν, τ_surge)       held over the horizon
        sol     = OCP_c.solve(start, v_d,c, schedule, known, mode)
        applied = settle(c, start, sol)             the input applied, or None: stop the pass

:class:`~auv_drake.control.tube.tube_controller.TubeController` runs the pass in its step (settle:
``τ_c = sat(ū_0 + K z)``, the memory update) and in its trial solve before an engagement (settle:
feasibility with the terminal constraint met, the input ``0``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from auv_drake.control.statistics import Statistics
from auv_drake.control.tube.channel_ocp import ChannelOcp, ChannelSolution
from auv_drake.model.channels import CHANNEL_ROWS, CHANNELS
from auv_drake.model.vehicle import VehicleParameters

__all__ = ["ChannelStart", "KnownTerms", "run_channel_pass", "stage_speeds", "inside_nominal_boxes"]

_ROWS = {c: np.array(CHANNEL_ROWS[c], dtype=np.intp) for c in CHANNELS}


@dataclass(frozen=True, slots=True)
class ChannelStart:
    """Where one channel's OCP starts: the nominal ``x̄_0``, the previous nominal input ``ū_{−1}``, the
    flexible tube's initial level ``s_0``, the feedback term ``K z`` of this step and the input applied
    at the previous step ``τ_{k−1}`` (the stage-0 rows, :meth:`ChannelOcp.solve`)."""

    x_bar: np.ndarray
    u_prev: float
    applied_prev: float
    s0: float = 0.0
    feedback: float = 0.0


def stage_speeds(surge_plan: np.ndarray, horizon: int) -> np.ndarray:
    """Scheduled speed per stage: the surge plan, extended by its last value (floored at 0.05)."""
    out = np.empty(horizon)
    m = min(horizon, surge_plan.size)
    out[:m] = surge_plan[:m]
    out[m:] = surge_plan[-1]
    return np.maximum(out, 0.05)


def inside_nominal_boxes(ocps: Mapping[str, ChannelOcp], starts: Mapping[str, np.ndarray],
                         applied_prev: np.ndarray) -> bool:
    """Whether every channel's start is inside its OCP's nominal box (for surge the speed window) and
    the previous applied input inside the box's input bound (the precondition of an engagement)."""
    for i, c in enumerate(CHANNELS):
        box = ocps[c].nominal_box
        if np.any(starts[c] < box.lower) or np.any(starts[c] > box.upper) or abs(applied_prev[i]) > box.input_max:
            return False
    return True


def run_channel_pass(ocps: Mapping[str, ChannelOcp], known_terms: KnownTerms, pose: np.ndarray, nu: np.ndarray,
                     v_d: np.ndarray, mode: str, start: Callable[[int, str, ChannelOcp], ChannelStart],
                     settle: Callable[[int, str, ChannelStart, ChannelSolution], float | None], *,
                     sqp_iterations: bool = False, rigid_retry: bool = False,
                     timing: tuple[Statistics, Mapping[str, str]] | None = None) -> bool:
    """Solve the channel OCPs in ``mode`` in order (module docstring); ``False`` if ``settle`` stopped it.

    Parameters
    ----------
    ocps
        The channel OCPs (of the active speed cell).
    known_terms
        The known terms (:class:`KnownTerms`).
    pose, nu, v_d
        Measured pose (5) and velocity (5), the LMPC command (5, ν layout).
    mode
        The OCP mode of every channel (:data:`~auv_drake.control.tube.channel_ocp.MODES`).
    start, settle
        Per channel ``(index, name, …)``: the start of its OCP, and what the pass does with its
        solution (the applied input, whose surge value is the depth known term's thrust; ``None``
        ends the pass).
    sqp_iterations
        Re-solve each channel ``config.sqp_iterations − 1`` times along its own new plan.
    rigid_retry
        A failed flexible QP is retried with the rigid tube (:meth:`ChannelOcp.solve`).
    timing
        ``(stats, keys)``: record each channel's solve time under ``keys[name]``.
    """
    speeds = None
    schedules: dict[int, np.ndarray] = {}
    thrust = 0.0
    for i, c in enumerate(CHANNELS):
        ocp = ocps[c]
        begin = start(i, c, ocp)
        x_d = v_d[_ROWS[c]]
        known = known_terms.term(c, pose, nu, thrust if c == "depth" else 0.0)
        if speeds is None:
            schedule = 1.0
        else:
            schedule = schedules.get(ocp.horizon)
            if schedule is None:
                schedule = schedules[ocp.horizon] = stage_speeds(speeds, ocp.horizon)
        t0 = timing[0].clock() if timing is not None else 0.0
        sol = ocp.solve(begin.x_bar, begin.u_prev, x_d, schedule, known, mode, begin.s0, feedback=begin.feedback,
                        applied_prev=begin.applied_prev, rigid_retry=rigid_retry)
        for _ in range(1, ocp.config.sqp_iterations if sqp_iterations else 1):
            sol = ocp.solve(begin.x_bar, begin.u_prev, x_d, schedule, known, sol.mode, begin.s0, shift=False,
                            feedback=begin.feedback, applied_prev=begin.applied_prev, rigid_retry=rigid_retry)
        if timing is not None:
            timing[0].record(timing[1][c], t0)
        if c == "surge":  # measured speed, propagated with the nominal plan's predicted change
            speeds = nu[0] + (sol.plan_x[:, 0] - sol.plan_x[0, 0])
        applied = settle(i, c, begin, sol)
        if applied is None:
            return False
        if c == "surge":
            thrust = applied
    return True


class KnownTerms:
    """:func:`~auv_drake.model.channels.channel_known_term` with the constants precomputed.

    The same formulas (tested equal), evaluated with plain floats and a cached ``M_c⁻¹``: the library
    function rebuilds the inertia matrix and solves with it on every call (≈ 30 µs each).
    """

    def __init__(self, vehicle: VehicleParameters) -> None:
        p, m = vehicle, vehicle.mass
        self._c = (p.X_wq - m, p.X_qq, p.X_vr + m, p.X_rr, p.weight - p.buoyancy, m * p.z_g,
                   p.z_g * p.weight, p.X_uu, m - p.X_udot)
        mass = vehicle.mass_matrix()
        self._minv = {c: np.linalg.inv(mass[np.ix_(CHANNEL_ROWS[c], CHANNEL_ROWS[c])]) for c in CHANNELS}

    def term(self, name: str, pose: np.ndarray, velocity: np.ndarray, thrust: float = 0.0) -> np.ndarray:
        """``M_c⁻¹ d`` of channel ``name`` (as ``channel_known_term``)."""
        xwq, xqq, xvr, xrr, wmb, mzg, zgw, xuu, mx = self._c
        u, v, w, q, r = velocity.tolist()
        theta = float(pose[3])
        if name == "heading":
            return self._minv[name][:, 0] * (-mzg * q * r)
        surge_force = xwq * w * q + xqq * q * q + xvr * v * r + xrr * r * r - wmb * math.sin(theta)
        if name == "surge":
            return self._minv[name][:, 0] * surge_force
        a_x = (xuu * u * abs(u) + surge_force + thrust) / mx
        force = np.array([wmb * math.cos(theta), -zgw * math.sin(theta) + mzg * v * r - mzg * a_x])
        return self._minv[name] @ force
