"""What one step of the tube controller reports (:class:`TubeStepInfo`) and its accumulator.

:meth:`~auv_drake.control.tube.tube_controller.TubeController.step` returns ``(τ, info)``; ``info``
is a frozen record, filled channel by channel during the step by a :class:`StepRecorder`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from auv_drake.control.tube.channel_ocp import ChannelSolution
from auv_drake.control.tube.trigger import TubeMode

__all__ = ["IN_TUBE_TOLERANCE", "TubeStepInfo", "StepRecorder"]

IN_TUBE_TOLERANCE = 1e-9
"""A relative tube level at most ``1 + IN_TUBE_TOLERANCE`` is inside the active tube."""


@dataclass(frozen=True, slots=True)
class TubeStepInfo:
    """One tube-controller step (per-channel entries keyed ``"surge"``, ``"heading"``, ``"depth"``).

    Attributes
    ----------
    t
        Time of the step (s).
    mode
        The mode actually applied (a :class:`~auv_drake.control.tube.trigger.TubeMode` value; the
        trigger's request unless the engagement was deferred). Metrics count this one.
    engaged_now
        The tube engaged at this step (``x̄ = x``).
    speed_cell, cell_switched
        The speed cell the step ran in, and whether it changed at this step.
    z
        Error ``x − x̄`` per channel.
    in_tube, tube_level, omega_level
        Inside the active tube; the level relative to the active tube (rigid: ``sqrt(z'Pz/γ)``,
        flexible: ``sqrt(z'Pz/γ) / s_1`` of the previous QP, eq. 38); ``sqrt(z'Pz/γ)``.
    s0
        Initial level of the flexible tube of the channel's QP.
    success, solver, slack
        Whether the channel's QP was solved (else the shifted plan), by which solver, its terminal slack.
    channel_mode
        The OCP mode whose QP answered (``rigid`` after a rigid retry of a failed flexible QP).
    nominal_velocity
        ``ν̄`` (5, ν layout) the step started from: the channel nominal states, measured entries elsewhere.
    nominal_input, tau_unsaturated
        ``ū_0`` (3) and ``ū_0 + K z`` before saturation (3).
    handed_back
        The tube has been handed back to the start-up OCP (at this step or before; ``docs/design.md``
        §9, "Hand-back").
    """

    t: float
    mode: int
    engaged_now: bool
    speed_cell: int
    cell_switched: bool
    z: Mapping[str, np.ndarray]
    in_tube: Mapping[str, bool]
    tube_level: Mapping[str, float]
    omega_level: Mapping[str, float]
    s0: Mapping[str, float]
    success: Mapping[str, bool]
    solver: Mapping[str, str]
    slack: Mapping[str, float]
    channel_mode: Mapping[str, str]
    nominal_velocity: np.ndarray
    nominal_input: np.ndarray
    tau_unsaturated: np.ndarray
    handed_back: bool = False

    @property
    def rigid_retries(self) -> tuple[str, ...]:
        """The channels whose flexible QP failed and were solved with the rigid tube at this step."""
        if self.mode != TubeMode.FLEXIBLE:
            return ()
        return tuple(c for c, m in self.channel_mode.items() if m == "rigid")


class StepRecorder:
    """Collects a step's per-channel entries (:meth:`start`, :meth:`settle`) and the inputs."""

    __slots__ = ("tau", "tau_raw", "u_nom", "nu_bar", "z", "in_tube", "tube_level", "omega_level", "s0", "success",
                 "solver", "slack", "channel_mode")

    def __init__(self, nu: np.ndarray) -> None:
        self.tau = np.zeros(3)
        self.tau_raw = np.zeros(3)
        self.u_nom = np.zeros(3)
        self.nu_bar = nu.copy()
        self.z: dict[str, np.ndarray] = {}
        self.in_tube: dict[str, bool] = {}
        self.tube_level: dict[str, float] = {}
        self.omega_level: dict[str, float] = {}
        self.s0: dict[str, float] = {}
        self.success: dict[str, bool] = {}
        self.solver: dict[str, str] = {}
        self.slack: dict[str, float] = {}
        self.channel_mode: dict[str, str] = {}

    def start(self, channel: str, z: np.ndarray, relative_level: float, level: float, s0: float) -> None:
        """The channel's error, its levels and the flexible tube's ``s_0`` at the start of the step."""
        self.z[channel] = z
        self.in_tube[channel] = relative_level <= 1.0 + IN_TUBE_TOLERANCE
        self.tube_level[channel] = relative_level
        self.omega_level[channel] = level
        self.s0[channel] = s0

    def settle(self, index: int, channel: str, rows: np.ndarray, x_bar: np.ndarray, unsaturated: float,
               applied: float, solution: ChannelSolution) -> None:
        """The channel's nominal state and inputs of the step and its QP's outcome."""
        self.u_nom[index] = solution.u0
        self.tau_raw[index] = unsaturated
        self.tau[index] = applied
        self.nu_bar[rows] = x_bar
        self.success[channel] = solution.success
        self.solver[channel] = solution.solver
        self.slack[channel] = solution.slack
        self.channel_mode[channel] = solution.mode

    def info(self, t: float, mode: int, engaged_now: bool, speed_cell: int, cell_switched: bool,
             handed_back: bool = False) -> TubeStepInfo:
        """The step's record."""
        return TubeStepInfo(t=t, mode=int(mode), engaged_now=engaged_now, speed_cell=speed_cell,
                            cell_switched=cell_switched, z=self.z, in_tube=self.in_tube, tube_level=self.tube_level,
                            omega_level=self.omega_level, s0=self.s0, success=self.success, solver=self.solver,
                            slack=self.slack, channel_mode=self.channel_mode, nominal_velocity=self.nu_bar,
                            nominal_input=self.u_nom, tau_unsaturated=self.tau_raw, handed_back=handed_back)
