"""Fault injection between the plant and the controller (faults are survived and counted)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from auv_drake.model.dynamics import STATE_SIZE

__all__ = ["MeasurementFaults"]


class MeasurementFaults(LeafSystem):
    """Passes the plant state through, except that it reads NaN on the given time windows.

    .. pydrake_system::

        name: MeasurementFaults
        input_ports:
        - state
        output_ports:
        - measured_state

    Parameters
    ----------
    windows
        ``(start, end)`` pairs in seconds; the measurement is NaN for ``start ≤ t < end``.
    """

    def __init__(self, windows: list[tuple[float, float]]) -> None:
        super().__init__()
        self._windows = [(float(a), float(b)) for a, b in windows]
        self._input = self.DeclareVectorInputPort("state", STATE_SIZE)
        self.DeclareVectorOutputPort("measured_state", STATE_SIZE, self._calc)

    def faulty(self, t: float) -> bool:
        return any(start <= t < end for start, end in self._windows)

    def _calc(self, context: Context, output: BasicVector) -> None:
        if self.faulty(context.get_time()):
            output.SetFromVector(np.full(STATE_SIZE, np.nan))
        else:
            output.SetFromVector(self._input.Eval(context))
