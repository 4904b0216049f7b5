"""Event trigger of the tube MPC (paper section 4.2, Algorithm 2 line 3) with the start-up mode.

One vocabulary for the controller modes, used by the trigger, the tube controller, the channel
OCPs and the logs (:class:`TubeMode`; the OCP mode is :attr:`TubeMode.label`):

- ``startup`` (0) until the measured surge speed first enters the certified range
  ``ChannelTube.speed_range`` (``[lo, hi]``, from the heading/depth synthesis) with the path
  acquired (the guidance's latched flag, :mod:`~auv_drake.control.guidance.path_guidance` "Acquisition";
  always true for a guidance without it): the tube is not certified below the range, and the
  approach to a path released off it needs the turn the tube's nominal box does not give; the
  controller runs the start-up OCP from the measured state. The mode is latched: once the tube has
  engaged it stays engaged (leaving the range later is reported by the tube's containment metrics,
  not by switching back — switching would re-initialise the nominal state and hide tube
  violations). The tube controller itself hands the run back to the start-up OCP after a sustained
  breach of the tube (``controllers.hand_back_after_breach_s``, ``docs/design.md`` §9, "Hand-back"),
  reported as such; the trigger's request is then ignored.
- ``rigid`` (1) when ``Δu_s = |u_sd,k − u_sd,k−1| > Δū_s`` (paper: 0.05): offline tightening (14);
- ``flexible`` (2) when ``Δu_s ≤ Δū_s``: the flexible tube (38)–(39).

The controllers: ``mpc`` = policy ``startup`` (never engages, the nominal MPC throughout),
``rtmpc`` = policy ``rigid`` (always rigid once engaged), ``atmpc`` = policy ``event`` (rigid or
flexible by the rule above); policy ``flexible`` (always flexible once engaged) is a variant.
``metrics.json`` counts the applied modes as ``trigger.startup_steps``, ``rigid_steps`` and
``adaptive_steps`` (= flexible; the paper's "adaptive" tube MPC).

The step at which the mode first leaves ``startup`` is flagged (``engaged_now``); the tube
controller then sets its nominal state to the measured one.

Memory: ``[u_sd_prev, has_prev, engaged]`` (:meth:`EventTrigger.get_memory`).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from auv_drake.control.memory import MemoryLayout

__all__ = ["TubeMode", "EventTrigger", "POLICIES"]

POLICIES = ("event", "rigid", "flexible", "startup")


class TubeMode(IntEnum):
    """The controller mode (the trigger's output port value, logged)."""

    STARTUP = 0
    RIGID = 1
    FLEXIBLE = 2

    @property
    def label(self) -> str:
        """``"startup"``, ``"rigid"`` or ``"flexible"`` (the channel OCP's mode)."""
        return _LABELS[self]


_LABELS = {TubeMode.STARTUP: "startup", TubeMode.RIGID: "rigid", TubeMode.FLEXIBLE: "flexible"}


class EventTrigger:
    """The event trigger plus the start-up mode (module docstring).

    Parameters
    ----------
    threshold
        ``Δū_s`` (m/s per step; paper 0.05).
    speed_range
        Certified surge-speed range ``(lo, hi)``; the tube engages when ``lo ≤ u ≤ hi``.
    policy
        ``event``, ``rigid``, ``flexible`` or ``startup`` (see the module docstring).
    """

    def __init__(self, threshold: float = 0.05, speed_range: tuple[float, float] = (0.9, 1.15),
                 policy: str = "event") -> None:
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {', '.join(POLICIES)}; got {policy!r}")
        if threshold <= 0:
            raise ValueError("threshold must be positive")
        self.threshold = float(threshold)
        self.speed_range = (float(speed_range[0]), float(speed_range[1]))
        self.policy = policy
        self._u_prev = 0.0
        self._has_prev = False
        self._engaged = False
        self.engaged_now = False
        self.last_step_change = 0.0
        self.counts = {m: 0 for m in TubeMode}

    @classmethod
    def from_tubes(cls, tubes, threshold: float = 0.05, policy: str = "event") -> EventTrigger:
        """Trigger whose certified range is the intersection of the channels' ``speed_range``.

        ``tubes``: a mapping ``{"surge": ChannelTube, ...}`` or a ``TubeSynthesis``.
        """
        get = tubes.channel if hasattr(tubes, "channel") else (lambda name: tubes[name])
        ranges = [get(name).speed_range for name in ("surge", "heading", "depth")]
        lo, hi = max(r[0] for r in ranges), min(r[1] for r in ranges)
        if lo > hi:
            raise ValueError(f"the channels' certified speed ranges do not overlap: {ranges}")
        return cls(threshold, (lo, hi), policy)

    MEMORY = MemoryLayout([("u_sd_prev", ()), ("has_prev", ()), ("engaged", ())])
    """Layout of the memory (:meth:`get_memory`)."""
    MEMORY_FIELDS = MEMORY.names
    """Names of the memory entries (:meth:`get_memory`)."""

    @property
    def memory_size(self) -> int:
        return self.MEMORY.size

    def get_memory(self) -> np.ndarray:
        return self.MEMORY.pack(u_sd_prev=self._u_prev, has_prev=float(self._has_prev), engaged=float(self._engaged))

    def set_memory(self, memory: np.ndarray) -> None:
        get = self.MEMORY.get
        self._u_prev = get(memory, "u_sd_prev")
        self._has_prev = get(memory, "has_prev") > 0.5
        self._engaged = get(memory, "engaged") > 0.5

    def step(self, surge_command: float, measured_surge: float, path_acquired: bool = True) -> TubeMode:
        """Mode at this step from ``u_sd,k``, the measured surge speed ``u_k`` and whether the
        guidance has acquired the path."""
        u_sd = float(surge_command)
        change = abs(u_sd - self._u_prev) if self._has_prev else 0.0
        self.last_step_change = change
        self._u_prev = u_sd
        self._has_prev = True
        self.engaged_now = False
        if self.policy != "startup" and not self._engaged:
            lo, hi = self.speed_range
            if path_acquired and lo <= measured_surge <= hi:
                self._engaged = True
                self.engaged_now = True
        if not self._engaged:
            mode = TubeMode.STARTUP
        elif self.policy == "rigid":
            mode = TubeMode.RIGID
        elif self.policy == "flexible":
            mode = TubeMode.FLEXIBLE
        else:
            mode = TubeMode.FLEXIBLE if change <= self.threshold + 1e-12 else TubeMode.RIGID
        self.counts[mode] += 1
        return mode
