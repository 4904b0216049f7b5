"""The path guidance's catch-up reference: the past reference samples and the re-sampled preview.

Catch-up: when the timetable is out of reach (the vehicle more than ``along_track_error_max_m``
behind its timed point, e.g. after a release far off the path, or a timetable faster than the surge
cap through the water in the current), the QP of
:class:`~auv_drake.control.guidance.path_guidance.UnderactuatedGuidance` does not chase the timed
point — on a curve that cuts the corner, since the cross-track error in the frame of a point metres
ahead is not the distance to the path — but tracks the path from the vehicle's own projection onto
it: the preview is re-sampled at ``t − λ + kh``, ``λ`` the lag of the past reference sample abeam of
the vehicle (zero along-track error; the guidance keeps the past reference samples ``η_r(t − jT)``,
``catch_up_history_s`` of them, in its memory, and the along-track error to each), interpolated
linearly between samples. The cross-track and course errors are then those to the path itself (in
the frame of a point ``d`` ahead a vehicle on a curve of radius ``R`` reads ``d²/2R`` of cross-track
it does not have, and the integral action, which needs every error component small, would stay off),
and the along-track term is held at ``−along_track_error_max_m`` (a constant shift over the horizon,
as for the approach), so the surge stays at its cap as long as the vehicle is behind and it catches
up along the path. Within ``along_track_error_max_m`` (every shipped scenario after its start-up)
the timed reference is used unchanged.

:class:`CatchUpReference` holds the history (newest first; the compiled update records into the
same array, :func:`~auv_drake.control.guidance.kernels.assemble_path_qp`) and the step's lag.
"""

from __future__ import annotations

import numpy as np

from auv_drake.control.config import UnderactuatedGuidanceConfig
from auv_drake.model.dynamics import wrap_angle

__all__ = ["CatchUpReference"]


class CatchUpReference:
    """The past reference samples ``(η_r, u_sr)`` at the control period, newest first, and the
    catch-up preview from them (module docstring).

    Parameters
    ----------
    law
        The guidance law's section (``along_track_error_max_m``, ``catch_up_history_s``).
    period, step_length, horizon
        The control period ``T`` (the history's spacing), the guidance grid's ``h`` and its ``N``.
    """

    def __init__(self, law: UnderactuatedGuidanceConfig, period: float, step_length: float, horizon: int) -> None:
        self.period, self.step_length, self.horizon = period, step_length, horizon
        self.along_max = float(law.along_track_error_max_m)
        self.length = int(round(float(law.catch_up_history_s) / self.period)) + 1
        """Samples the history holds."""
        self.history = np.zeros((self.length, 6))
        self.count = 0
        """Samples recorded so far (at most :attr:`length`)."""
        self.lag_s = 0.0
        """The step's catch-up lag ``λ`` (s); zero on the timed reference."""

    def start_step(self) -> None:
        """Count the step's sample (recorded in :attr:`history`) and reset the lag."""
        self.count = min(self.count + 1, self.length)
        self.lag_s = 0.0

    def preview(self, state: np.ndarray, preview: np.ndarray) -> tuple[np.ndarray, float]:
        """Record ``preview[0]`` in the reference history and return the preview the QP uses with the
        shift of its along-track term: the timed preview and 0, or, when the vehicle is more than
        ``along_track_error_max_m`` behind its timed point, the path from the vehicle's projection
        onto it and ``−along_track_error_max_m`` (module docstring)."""
        self.history[1:] = self.history[:-1]
        self.history[0] = preview[0]
        self.start_step()
        return self.from_history(state, preview)

    def from_history(self, state: np.ndarray, preview: np.ndarray) -> tuple[np.ndarray, float]:
        """:meth:`preview` once ``preview[0]`` is recorded in the history."""
        count = self.count
        past = self.history[:count]
        ct = np.cos(past[:, 3])
        tangent = np.stack([ct * np.cos(past[:, 4]), ct * np.sin(past[:, 4]), -np.sin(past[:, 3])], axis=1)
        along = np.einsum("ki,ki->k", tangent, state[:3] - past[:, :3])  # e_x to each past point
        if along[0] >= -self.along_max:
            return preview, 0.0
        ahead = np.flatnonzero(along >= 0.0)
        if ahead.size == 0:
            lag_steps = float(count - 1)
        else:
            j = int(ahead[0])
            lag_steps = j - 1 + (0.0 - along[j - 1]) / (along[j] - along[j - 1])
        lag = lag_steps * self.period
        self.lag_s = lag
        # the samples at t − lag + kh from the history (past) and the preview (future), interpolated
        times = np.concatenate([-self.period * np.arange(count - 1, -1, -1),
                                self.step_length * np.arange(1, self.horizon + 1)])
        values = np.vstack([past[::-1], preview[1:]])
        values[:, 4] = np.unwrap(values[:, 4])
        wanted = -lag + self.step_length * np.arange(self.horizon + 1)
        out = np.empty_like(preview)
        for column in range(6):
            out[:, column] = np.interp(wanted, times, values[:, column])
        out[:, 4] = wrap_angle(out[:, 4])
        return out, -self.along_max
