"""The path guidance's compiled per-step update: the kernels' constants, buffers and calls.

:class:`CompiledPathUpdate` packs, once, what the kernels of :mod:`auv_drake.control.guidance.kernels`
read of :class:`~auv_drake.control.guidance.path_guidance.UnderactuatedGuidance` (the constants of
:func:`~auv_drake.control.guidance.kernels.path_qp_constants`, the stage-to-move index, the
constants of the step's tail) and allocates the buffers they write; :meth:`CompiledPathUpdate.assemble`
is the step's update in one compiled call (a second one on the re-sampled preview in catch-up),
:meth:`CompiledPathUpdate.finish` the step's tail after the solve (both update paths).
"""

from __future__ import annotations

import numpy as np

from auv_drake.control.guidance.catch_up import CatchUpReference
from auv_drake.control.guidance.command_limits import CommandLimits
from auv_drake.control.guidance.kernels import CONSTANTS, assemble_path_qp, finish_path_step, path_qp_constants
from auv_drake.control.guidance.path_prediction import PathPrediction
from auv_drake.control.guidance.path_qp import PathQp

__all__ = ["CompiledPathUpdate"]


class CompiledPathUpdate:
    """The compiled update's constants and buffers (allocated once) and its kernel calls.

    Parameters
    ----------
    period
        Control period ``T`` (s).
    model, limits, qp, catch_up
        The guidance's prediction model, command limits, QP and catch-up reference (read for the
        constants; the step's calls write the limits' box, the QP's rows and the history in place).
    """

    def __init__(self, period: float, model: PathPrediction, limits: CommandLimits, qp: PathQp,
                 catch_up: CatchUpReference) -> None:
        self.n_z = nz = qp.n_z
        self.constants = path_qp_constants(
            {"step_length": model.step_length, "period": period, "k_v": model.k_v, "k_w": model.k_w,
             "integral_gain": qp.kappa, "integral_limit": qp.sigma_limit,
             "integral_error_limit": qp.sigma_error_limit, "approach_error_max": qp.approach_max,
             "pitch_max": qp.pitch_max, "surge_speed_min": limits.surge_speed_min,
             "surge_speed_max": limits.surge_speed_max,
             "along_track_error_max": catch_up.along_max, "pitch_integral_margin": qp.pitch_integral_margin,
             "crab_margin": model.crab_margin},
            model.lag, qp.tracking_tolerance, qp.W, qp.pitch_rate_trials)
        self.H = np.empty((nz, nz))
        self.out = np.empty(nz + 11)  # b, e_0, ν_c, σ
        self.b = self.out[:nz]
        self.e0 = self.out[nz:nz + 5]
        self.nu_c = self.out[nz + 5:nz + 8]
        self.stage_move = np.ascontiguousarray(model.stage_move, dtype=np.int64)
        self.finish_constants = np.array([*limits.a_step, float(limits.capability), limits.turn_per_speed,
                                          model.k_v, model.k_w])
        self._limits, self._qp, self._catch_up = limits, qp, catch_up
        self._threshold_index = CONSTANTS.index("along_track_error_max")

    def assemble(self, state: np.ndarray, preview: np.ndarray, current: np.ndarray, plan_u: np.ndarray,
                 a_prev: np.ndarray, sigma: np.ndarray, acquired: bool,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The step's update (:func:`~auv_drake.control.guidance.kernels.assemble_path_qp`; the
        reference history recorded and the surge limits through the water included): ``(H, b, e_0,
        ν_c, σ)`` in the buffers (``σ`` a view; the memory takes copies), the rows written, and the
        preview the QP uses (re-sampled in catch-up)."""
        H, out, catch_up, limits, qp = self.H, self.out, self._catch_up, self._limits, self._qp
        catch_up.start_step()
        self.constants[self._threshold_index] = catch_up.threshold  # the kernel's catch-up test
        record = True
        while not assemble_path_qp(state, preview, current, plan_u, a_prev, sigma, catch_up.history, record,
                                   limits.step_surge_floor(acquired, catch_up.lag_s > 0.0),
                                   limits.surge_cap(acquired, catch_up.lag_s > 0.0),
                                   limits.turn_speed_cap(preview, current, acquired, catch_up.lag_s > 0.0),
                                   self.constants,
                                   self.stage_move, qp.cost_maps, limits.lo, limits.hi, qp.rows, qp.row_lo,
                                   qp.row_hi, H, out):
            # catch-up: the history is recorded; the QP on the re-sampled preview
            preview = catch_up.from_history(state, preview, limits.catch_up_speed(state, preview, current, acquired))
            record = False
        if record:  # the kernel found the vehicle within the threshold: the timed reference
            catch_up.engaged = False
        return H, self.b, self.e0, self.nu_c, out[self.n_z + 8:], preview

    def finish(self, z: np.ndarray, a_prev: np.ndarray, nu_c: np.ndarray, plan_u: np.ndarray) -> np.ndarray:
        """The step's tail (:func:`~auv_drake.control.guidance.kernels.finish_path_step`): ``a_prev``
        and ``plan_u`` updated in place to the ramped command and the plan's surge; returns ``v_d``."""
        v_d = np.empty(5)
        finish_path_step(z, a_prev, self.finish_constants, self.stage_move, nu_c, a_prev, plan_u, v_d)
        return v_d
