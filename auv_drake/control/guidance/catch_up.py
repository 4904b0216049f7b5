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
it does not have, and the integral action, which needs every error component small, would stay off).

The re-sampled preview moves along the path at the catch-up speed ``U_c``, the surge over ground the
vehicle flies while behind (the top of the command box in catch-up:
:meth:`~auv_drake.control.guidance.command_limits.CommandLimits.catch_up_speed`): its stage ``k`` is
the path's point ``U_c k h`` beyond the vehicle's projection (measured along the path, so that a
speed step of the timetable inside the horizon does not move the stages beyond it faster: on a
lawn-mower whose legs step 0.88 ↔ 1.17 m/s, re-sampled in time, the yaw-rate command fell from 0.039
to 0.012 rad/s within 0.1 s as the projection crossed a step inside a turn, and the vehicle left the
turn by 0.06 m; ``docs/decisions-control.md``, "Catch-up in distance"). The along-track error then
measures the lag behind a point that moves as fast as the vehicle can, so the QP flies at ``U_c``
(its feed-forward speed) with no along-track error to win. On the timetable's pace instead (with the
along-track term shifted to keep the surge at its cap) the along-track error grows over the horizon
whatever the vehicle does, and the curvature term ``r_r e_y`` of ``ė_x``
(:mod:`~auv_drake.control.guidance.path_prediction`) lets the QP buy along-track progress with
cross-track error: the vehicle flew ≈ 0.1 m inside every bend of a sine and never came within the
acquisition threshold (``docs/decisions-control.md``, "Catch-up at the vehicle's pace"). The pace is
at least ``U_p / 4``, and no stage passes the timed preview's own stage ``k`` (the stage is at
``min(s_0 + U_c k h, s_r(t + kh))`` along the path, ``s_0`` at the projection): the reference
catches up at ``U_c`` until it meets the timetable, then follows it, so that as the lag closes it
becomes the timed preview and the hand-over finds the vehicle at the timetable's speed (capped at
the preview's end alone, a catch-up at 0.97 m/s handed over to a timetable at 0.82 m/s, and the
surge command fell to its floor). Within ``along_track_error_max_m`` (every shipped scenario after
its start-up) the timed reference is used unchanged.

Hand-over: once engaged, the catch-up stays engaged until the lag is below ``catch_up_release_m``
(5 cm), a latch kept in the guidance's memory (:attr:`CatchUpReference.engaged`). The timed reference
then takes over with an along-track error of at most that much. Released at ``along_track_error_max_m``
instead, the QP met a 1.5 m along-track error in one step and the surge cap of the timed reference:
the surge jumped to its cap and the cross-track error kicked by up to 0.1 m on a straight line
(``docs/decisions-control.md``, "The catch-up's hand-over").

Out of reach: where the timetable needs more than the surge cap through the water (a fast leg in
a head current: :meth:`~auv_drake.control.guidance.command_limits.CommandLimits.observe_timetable`),
the vehicle falls behind whatever it does; on the timed reference the QP then buys along-track
progress with cross-track error in the turns (0.07 m inside a lawn-mower's turn, 1 m behind its
timed point). There the catch-up engages from ``catch_up_release_m`` of lag instead of
``along_track_error_max_m``: the vehicle flies the path's geometry at its own pace and hands over
to the timetable once it has caught up (``docs/decisions-control.md``, "Out of reach").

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
        self.release = float(law.catch_up_release_m)
        self.engaged = False
        """Whether the catch-up is engaged (latched until the lag is below ``catch_up_release_m``)."""
        self.timetable_out_of_reach = False
        """Set by the guidance each step: the timetable needs more than the surge cap through the water
        somewhere in the preview (module docstring, "Out of reach")."""

    @property
    def threshold(self) -> float:
        """The along-track lag (m) beyond which the step catches up: ``along_track_error_max_m``, or
        ``catch_up_release_m`` while engaged or while the timetable is out of reach (module
        docstring, "Hand-over", "Out of reach")."""
        return self.release if self.engaged or self.timetable_out_of_reach else self.along_max

    def start_step(self) -> None:
        """Count the step's sample (recorded in :attr:`history`) and reset the lag."""
        self.count = min(self.count + 1, self.length)
        self.lag_s = 0.0

    def preview(self, state: np.ndarray, preview: np.ndarray, pace_speed: float) -> np.ndarray:
        """Record ``preview[0]`` in the reference history and return the preview the QP uses: the
        timed preview, or, when the vehicle is more than :attr:`threshold` behind its timed point,
        the path from the vehicle's projection onto it at the pace of ``pace_speed``, the catch-up
        speed over ground (module docstring)."""
        self.history[1:] = self.history[:-1]
        self.history[0] = preview[0]
        self.start_step()
        return self.from_history(state, preview, pace_speed)

    def from_history(self, state: np.ndarray, preview: np.ndarray, pace_speed: float) -> np.ndarray:
        """:meth:`preview` once ``preview[0]`` is recorded in the history."""
        count = self.count
        past = self.history[:count]
        ct = np.cos(past[:, 3])
        tangent = np.stack([ct * np.cos(past[:, 4]), ct * np.sin(past[:, 4]), -np.sin(past[:, 3])], axis=1)
        along = np.einsum("ki,ki->k", tangent, state[:3] - past[:, :3])  # e_x to each past point
        if along[0] >= -self.threshold:
            self.engaged = False
            return preview
        self.engaged = True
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
        stages = self.step_length * np.arange(self.horizon + 1)
        # the path's own speed at the vehicle's projection, then its samples at the vehicle's pace,
        # spaced evenly in distance along the path (a speed step of the timetable inside the horizon
        # must not move the stages beyond it faster) and never past the timed preview's own stages
        start = np.stack([np.interp(-lag + stages[:2], times, values[:, column]) for column in range(3)], axis=1)
        path_speed = float(np.linalg.norm(start[1] - start[0])) / self.step_length
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(values[:, :3], axis=0), axis=1))])
        arc_start = float(np.interp(-lag, times, arc))
        timed = np.interp(stages, times, arc)  # the timed preview's stages, never passed
        speed = max(pace_speed, 0.25 * path_speed)
        wanted = np.interp(np.minimum(arc_start + speed * stages, timed), arc, times)
        out = np.empty_like(preview)
        for column in range(6):
            out[:, column] = np.interp(wanted, times, values[:, column])
        out[:, 4] = wrap_angle(out[:, 4])
        return out
