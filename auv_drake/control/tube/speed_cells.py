"""The speed cells of the tube controller: per-cell tubes and OCPs, the active cell and its switching.

Speed cells (``synthesis.speed_cells > 1``, ``docs/design.md`` §11.1): heading and depth have one
tube and one OCP per cell of the surge-speed schedule, surge one tube (and one OCP) whose nominal
is held in the active cell's window ``[lo + h_u, hi − h_u]`` (:meth:`SpeedCells.surge_speed_window`).
Without cells there is one cell holding the whole synthesis.

:class:`SpeedCells` is the bookkeeping: which cell is active, its tubes, OCPs, feedback gains and
covered nominal boxes, the cell to start from before the tube engages (:meth:`SpeedCells.select_for`)
and the neighbour a tube-mode switch would move to (:meth:`SpeedCells.switch_target`). Whether the
tube can re-engage in the neighbour (a trial solve) is the controller's decision
(:class:`~auv_drake.control.tube.tube_controller.TubeController`).
"""

from __future__ import annotations

import numpy as np

from auv_drake.control.config import ControllersConfig
from auv_drake.control.statistics import Statistics
from auv_drake.control.tube.channel_ocp import ChannelOcp
from auv_drake.control.tube.ocp.assembly import AssemblerFactory
from auv_drake.control.tube.ocp.bounds import NominalBox
from auv_drake.model.channels import CHANNEL_ROWS, CHANNELS
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.synthesis.results import ChannelTube

__all__ = ["SpeedCells", "CellFeedback"]

CellFeedback = tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, float], dict[str, NominalBox]]
"""Per channel of one cell: the feedback ``K`` (flat), the RPI set's ``P`` and ``γ``, the covered nominal box."""


class SpeedCells:
    """The speed cells' tubes and channel OCPs and the active cell (module docstring).

    Parameters
    ----------
    vehicle, config, period, stats
        As :class:`~auv_drake.control.tube.tube_controller.TubeController` (the OCPs' model,
        weights, control period and shared statistics).
    tubes
        Per-channel offline data: a mapping ``{"surge": ChannelTube, ...}`` or an object with a
        ``channel(name)`` method and optionally ``speed_cells``
        (:class:`~auv_drake.synthesis.results.TubeSynthesis`).
    use_cells
        Whether to use the synthesis' speed cells (the tube variant; the nominal MPC has one cell).
    assembler
        The OCPs' QP assembler (:class:`~auv_drake.control.tube.channel_ocp.ChannelOcp`); default compiled.
    """

    def __init__(self, vehicle: VehicleParameters, tubes, config: ControllersConfig, period: float,
                 stats: Statistics, use_cells: bool = True, assembler: AssemblerFactory | None = None) -> None:
        get = tubes.channel if hasattr(tubes, "channel") else (lambda name: tubes[name])
        whole = {name: get(name) for name in CHANNELS}
        cells = tuple(getattr(tubes, "speed_cells", ())) if use_cells else ()
        surge_ocp = ChannelOcp("surge", vehicle, whole["surge"], config.surge, period, stats, assembler=assembler)
        self.tubes: list[dict[str, ChannelTube]] = (
            [{"surge": whole["surge"], "heading": cell.heading, "depth": cell.depth} for cell in cells] or [whole])
        """Per cell, the channel tubes (surge shared)."""
        self.ranges: list[tuple[float, float] | None] = [tuple(cell.speed_range) for cell in cells] or [None]
        """Per cell, the certified speed range (``None`` without cells)."""
        self.ocps: list[dict[str, ChannelOcp]] = [
            {"surge": surge_ocp, **{name: ChannelOcp(name, vehicle, tube_set[name], getattr(config, name), period,
                                                      stats, assembler=assembler) for name in ("heading", "depth")}}
            for tube_set in self.tubes]
        """Per cell, the channel OCPs (the surge OCP shared)."""
        self._feedback: list[CellFeedback] = [
            ({c: np.asarray(t[c].K, float).reshape(-1) for c in CHANNELS},
             {c: np.asarray(t[c].P, float) for c in CHANNELS},
             {c: float(t[c].gamma) for c in CHANNELS},
             {c: NominalBox.of(t[c], len(CHANNEL_ROWS[c])) for c in CHANNELS})
            for t in self.tubes]
        self.windows: list[tuple[float, float]] | None = None
        """Per cell, the surge nominal's window (``None`` unless the speed range is held)."""
        self._surge_boxes: list[tuple] = []
        self._index = 0
        self.activate(0)
        if use_cells and config.hold_speed_range:
            surge_box = NominalBox.of(whole["surge"], 1)
            self.windows = [self.surge_speed_window(j) for j in range(len(self.tubes))]
            for lo, hi in self.windows:
                surge_ocp.set_nominal_box(surge_box.intersect(np.array([lo]), np.array([hi])))
                self._surge_boxes.append(surge_ocp.nominal_box_state())
            self.activate(0)

    # ------------------------------------------------------------------ the active cell
    def __len__(self) -> int:
        return len(self.tubes)

    @property
    def index(self) -> int:
        """The active cell (0 without cells)."""
        return self._index

    @property
    def active_tubes(self) -> dict[str, ChannelTube]:
        return self.tubes[self._index]

    @property
    def active_ocps(self) -> dict[str, ChannelOcp]:
        return self.ocps[self._index]

    @property
    def feedback(self) -> CellFeedback:
        """``(K, P, γ, covered boxes)`` per channel of the active cell."""
        return self._feedback[self._index]

    @property
    def window(self) -> tuple[float, float] | None:
        """The surge nominal's window of the active cell (``None`` unless the speed range is held)."""
        return None if self.windows is None else self.windows[self._index]

    def memory_sizes(self) -> dict[str, int]:
        """The channel OCPs' memory sizes, the same in every cell (the controller memory is one Drake
        discrete state of a fixed size; ``ValueError`` otherwise)."""
        sizes = {tuple(ocps[c].memory_size for c in CHANNELS) for ocps in self.ocps}
        if len(sizes) != 1:
            raise ValueError(f"the speed cells' channel OCPs differ in memory size {sorted(sizes)}: the "
                             "controller memory is one Drake discrete state of a fixed size")
        return dict(zip(CHANNELS, sizes.pop(), strict=True))

    def activate(self, cell: int) -> None:
        """Make ``cell``'s tubes and OCPs the active ones (no memory is moved); the surge OCP gets the
        cell's window as its nominal box."""
        self._index = int(cell)
        if self._surge_boxes:
            self.active_ocps["surge"].restore_nominal_box(self._surge_boxes[self._index])

    def switch_to(self, cell: int) -> None:
        """Activate ``cell`` handing its heading and depth OCPs the current plans and warm starts."""
        previous = self.active_ocps
        self.activate(cell)
        for c in ("heading", "depth"):
            if self.active_ocps[c] is not previous[c]:
                self.active_ocps[c].set_memory(previous[c].get_memory())

    # ------------------------------------------------------------------ switching
    def select_for(self, speed: float) -> None:
        """Before the tube engages: switch to the cell whose surge window (without windows: speed
        range) contains ``speed`` — the active one if it does, else the nearest."""
        if len(self.tubes) < 2:
            return
        windows = self.windows or [tuple(r) for r in self.ranges]

        def distance(j: int) -> float:
            lo, hi = windows[j]
            return max(lo - speed, speed - hi, 0.0)

        if distance(self._index) > 0.0:
            best = min(range(len(windows)), key=distance)
            if best != self._index:
                self.switch_to(best)

    def switch_target(self, command: float, nominal_speed: float) -> int | None:
        """In tube mode: the neighbouring cell the surge command points to, if the surge nominal is
        already inside that cell's window; else ``None`` (also without windows).

        The surge nominal is held in the active cell's window; when the command lies beyond it, the
        nominal presses against the window's edge, which lies inside the neighbour's window (cells
        overlap by twice the surge tube plus a margin).
        """
        if self.windows is None:
            return None
        lo, hi = self.windows[self._index]
        target = self._index + 1 if command > hi else (self._index - 1 if command < lo else self._index)
        if target == self._index or not 0 <= target < len(self.tubes):
            return None
        t_lo, t_hi = self.windows[target]
        if not t_lo - 1e-12 <= nominal_speed <= t_hi + 1e-12:
            return None
        return target

    def surge_speed_window(self, cell: int | None = None) -> tuple[float, float]:
        """``[lo + h_u, hi − h_u]``: the heading/depth ``speed_range`` intersection of speed cell ``cell``
        (default the active one) shrunk by the surge tube's speed support ``h_u = sqrt(γ (P⁻¹)_uu)``
        (the surge nominal's window in tube modes).

        Raises ``ValueError`` when the window is empty (a speed range narrower than the surge tube).
        """
        tubes = self.tubes[self._index if cell is None else cell]
        lo = max(float(tubes[c].speed_range[0]) for c in ("heading", "depth"))
        hi = min(float(tubes[c].speed_range[1]) for c in ("heading", "depth"))
        _, P, gamma, _ = self.feedback
        P_inv = np.linalg.inv(P["surge"])
        h = float(np.sqrt(max(gamma["surge"] * P_inv[0, 0], 0.0)))
        if lo + h > hi - h:
            raise ValueError(f"surge speed window empty: speed range {lo:g}-{hi:g} m/s is narrower than "
                             f"twice the surge tube's speed support {h:g} m/s")
        return lo + h, hi - h
