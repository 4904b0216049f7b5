"""The tube controller's memory: what one step hands the next (the Drake system's discrete state).

Layout (flat, :class:`~auv_drake.control.memory.MemoryLayout`)::

    [last_mode (1),
     surge:   x̄ (1), ū_prev (1), OCP memory (ChannelOcp.memory_size),
     heading: x̄ (2), ū_prev (1), OCP memory,
     depth:   x̄ (2), ū_prev (1), OCP memory,
     tau_prev (3),
     active tube level per channel (3: s_1 of the last flexible QP, 1 after a rigid step),
     active speed cell (1),
     breach steps (1: consecutive tube-mode steps with the error outside the active tube),
     hand-back time (1: when the tube was handed back to the start-up OCP; −1 never),
     hand-back channel (1: index of the channel outside its tube then; −1 never)]

The OCP memory slots hold the active speed cell's OCPs (:class:`~auv_drake.control.tube.speed_cells.SpeedCells`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from auv_drake.control.memory import MemoryLayout
from auv_drake.control.tube.speed_cells import SpeedCells
from auv_drake.control.tube.trigger import TubeMode
from auv_drake.model.channels import CHANNEL_ROWS, CHANNELS

__all__ = ["TubeMemory"]


class TubeMemory:
    """The controller's state between steps and its flat memory vector (module docstring).

    Parameters
    ----------
    ocp_sizes
        The channel OCPs' memory sizes (the same in every speed cell).
    initial_input
        ``τ`` assumed applied before the first step (3).
    """

    __slots__ = ("layout", "x_bar", "u_prev", "tau_prev", "active", "last_mode", "started", "breach_steps",
                 "hand_back_time", "hand_back_channel", "_keys")

    def __init__(self, ocp_sizes: Mapping[str, int], initial_input: np.ndarray) -> None:
        self._keys = {c: (f"{c}.x_bar", f"{c}.u_prev", f"{c}.ocp") for c in CHANNELS}
        self.layout = MemoryLayout(
            [("last_mode", ()),
             *(field for c, keys in self._keys.items()
               for field in zip(keys, (len(CHANNEL_ROWS[c]), (), ocp_sizes[c]), strict=True)),
             ("tau_prev", 3), ("active_level", len(CHANNELS)), ("speed_cell", ()),
             ("breach_steps", ()), ("hand_back_time", ()), ("hand_back_channel", ())])
        """The fields: ``last_mode`` (−1 before the first step), per channel ``"<channel>.x_bar"``,
        ``"<channel>.u_prev"`` and ``"<channel>.ocp"`` (the active cell's ``ChannelOcp.get_memory``),
        ``tau_prev``, ``active_level`` (per channel), ``speed_cell``, ``breach_steps``,
        ``hand_back_time`` and ``hand_back_channel``."""
        tau0 = np.asarray(initial_input, float).reshape(3)
        self.x_bar = {name: np.zeros(len(CHANNEL_ROWS[name])) for name in CHANNELS}
        """Nominal channel states ``x̄`` the next step starts from."""
        self.u_prev = {name: float(tau0[i]) for i, name in enumerate(CHANNELS)}
        """Previous nominal inputs ``ū_{k−1}``."""
        self.tau_prev = tau0.copy()
        """The input applied at the previous step ``τ_{k−1}``."""
        self.active = {c: 1.0 for c in CHANNELS}
        """Per channel the level of the active tube (``s_1`` of the last flexible QP, 1 after a rigid step)."""
        self.last_mode = TubeMode.STARTUP
        self.started = False
        self.breach_steps = 0
        """Consecutive tube-mode steps that started with the error outside the active tube."""
        self.hand_back_time: float | None = None
        """When the tube was handed back to the start-up OCP (s); ``None`` while it has not been."""
        self.hand_back_channel: int | None = None
        """Index (in ``CHANNELS``) of the channel outside its tube at the hand-back."""

    @property
    def in_startup(self) -> bool:
        """Before the first step, or the last step ran in start-up mode."""
        return not self.started or self.last_mode == TubeMode.STARTUP

    def pack(self, cells: SpeedCells) -> np.ndarray:
        """The flat memory vector, with the active cell's OCP memories."""
        ocps = cells.active_ocps
        record = {"last_mode": float(self.last_mode) if self.started else -1.0,
                  "tau_prev": self.tau_prev, "active_level": [self.active[c] for c in CHANNELS],
                  "speed_cell": float(cells.index), "breach_steps": float(self.breach_steps),
                  "hand_back_time": -1.0 if self.hand_back_time is None else self.hand_back_time,
                  "hand_back_channel": -1.0 if self.hand_back_channel is None else float(self.hand_back_channel)}
        for c, (x_bar, u_prev, ocp) in self._keys.items():
            record[x_bar], record[u_prev], record[ocp] = self.x_bar[c], self.u_prev[c], ocps[c].get_memory()
        return self.layout.pack(record)

    def unpack(self, memory: np.ndarray, cells: SpeedCells) -> None:
        """Restore from :meth:`pack`: the active cell, the state, the cell's OCP memories."""
        m, layout = np.asarray(memory, float), self.layout
        cell = int(round(layout.get(m, "speed_cell")))
        if cell != cells.index:
            cells.activate(cell)
        last_mode = layout.get(m, "last_mode")
        self.started = last_mode >= 0.0
        self.last_mode = TubeMode(int(last_mode)) if self.started else TubeMode.STARTUP
        ocps = cells.active_ocps
        for c, (x_bar, u_prev, ocp) in self._keys.items():
            self.x_bar[c] = layout.get(m, x_bar)
            self.u_prev[c] = layout.get(m, u_prev)
            ocps[c].set_memory(layout.view(m, ocp))
        self.tau_prev = layout.get(m, "tau_prev")
        for c, level in zip(CHANNELS, layout.get(m, "active_level"), strict=True):
            self.active[c] = float(level)
        self.breach_steps = int(round(layout.get(m, "breach_steps")))
        hand_back_time, hand_back_channel = layout.get(m, "hand_back_time"), layout.get(m, "hand_back_channel")
        self.hand_back_time = None if hand_back_time < 0.0 else float(hand_back_time)
        self.hand_back_channel = None if hand_back_channel < 0.0 else int(round(hand_back_channel))

    def nominal_velocity(self, measured_velocity: np.ndarray, measured: bool = False) -> np.ndarray:
        """``ν̄`` (5, ν layout): the nominal channel states, or the measured velocity in start-up (and
        with ``measured``)."""
        nu = np.asarray(measured_velocity, float).copy()
        if measured or self.in_startup:
            return nu
        for c in CHANNELS:
            nu[list(CHANNEL_ROWS[c])] = self.x_bar[c]
        return nu
