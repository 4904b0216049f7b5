"""The QP of one channel, built once: its parts, its assembler and the bounds of every mode.

:class:`ChannelQp` holds what a channel OCP (:class:`~auv_drake.control.tube.channel_ocp.ChannelOcp`)
solves each step and that does not change from step to step: the prediction model and its
condensing (:class:`~auv_drake.control.tube.ocp.condenser.Condenser`, eqs. 12, 15), the tracking
cost (:class:`~auv_drake.control.tube.ocp.cost.TrackingCost`, eqs. 13/37), the stacked rows and
the terminal polytope (:class:`~auv_drake.control.tube.ocp.layout.RowLayout`), the injected
assembler (:mod:`auv_drake.control.tube.ocp.assembly`: the compiled kernel or the numpy reference)
and one bounds provider per mode of :data:`MODES` around the nominal box
(:mod:`auv_drake.control.tube.ocp.bounds`: eqs. 3, 14, 38–39).
"""

from __future__ import annotations

import numpy as np

from auv_drake.control.config import ChannelMpcConfig
from auv_drake.control.tube.ocp.assembly import (
    AssemblerFactory,
    BoundsProvider,
    CompiledAssembler,
    QpAssembler,
)
from auv_drake.control.tube.ocp.bounds import (
    FlexibleBounds,
    NominalBox,
    RigidBounds,
    StageBounds,
    StartupBounds,
    startup_guard,
)
from auv_drake.control.tube.ocp.bounds import rate_floor as _rate_floor
from auv_drake.control.tube.ocp.condenser import Condenser, LinearisedModel
from auv_drake.control.tube.ocp.cost import TrackingCost
from auv_drake.control.tube.ocp.layout import RowLayout, terminal_facets
from auv_drake.model.channels import CHANNEL_STATES, channel_model
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.synthesis.results import ChannelTube

__all__ = ["ChannelQp", "MODES"]

MODES = ("startup", "guarded", "rigid", "flexible")
"""OCP modes: :class:`~auv_drake.control.tube.trigger.TubeMode` labels plus ``guarded`` (start-up of a tube)."""


class ChannelQp:
    """The parts, the assembler and the mode bounds of one channel's QP (module docstring).

    Parameters
    ----------
    name
        ``"surge"``, ``"heading"`` or ``"depth"``.
    vehicle
        Coefficients (the controller model uses ``δ_CD = 0``).
    tube
        Offline data of the channel (bounds, tightening, terminal set, tube table). For the
        ``startup`` mode only the original bounds and the terminal set are used.
    config
        Weights, horizon, penalty and solver settings.
    period
        Control period ``T`` (s).
    nominal_box
        Where the nominal must stay in the tube modes (:class:`NominalBox`); default
        :meth:`NominalBox.of` the tube (the box the mismatch bound covers). ``NominalBox.unbounded``
        gives eq. (38) as the paper writes it (with ``rate_floor = 0``).
    rate_floor
        ``ē₀`` of the flexible rate rows; default :func:`rate_floor` of the tube.
    assembler
        Builds the assembler on the parts (:data:`~auv_drake.control.tube.ocp.assembly.AssemblerFactory`):
        :class:`~auv_drake.control.tube.ocp.assembly.CompiledAssembler` (``None``, the default) or
        :class:`~auv_drake.control.tube.ocp.assembly.NumpyAssembler`, the parts' numpy methods (the
        same QP to rounding).
    """

    def __init__(self, name: str, vehicle: VehicleParameters, tube: ChannelTube,
                 config: ChannelMpcConfig, period: float, nominal_box: NominalBox | None = None,
                 rate_floor: float | None = None, assembler: AssemblerFactory | None = None) -> None:
        if name not in CHANNEL_STATES:
            raise ValueError(f"unknown channel {name!r}")
        self.name, self.tube, self.config = name, tube, config
        self.period = float(period)
        self.model = channel_model(vehicle, name, 1.0)
        n, N = self.model.n, config.horizon
        self.n, self.horizon = n, N
        q = np.asarray(config.Q, float)
        if q.size != n:
            raise ValueError(f"controllers.{name}.Q: expected {n} values, got {q.size}")
        P_T = np.asarray(tube.terminal.P_T, float).reshape(n, n)
        tt = tube.tightening
        self.base_bounds = (np.asarray(tt.state_lower, float).reshape(n), np.asarray(tt.state_upper, float).reshape(n),
                            float(tt.input_max), float(tt.rate_max))
        x_lo, x_hi, u_max, du_max = self.base_bounds
        self.condenser = Condenser(self.model, N, self.period)
        self.cost = TrackingCost(q, config.R_increment, P_T * config.terminal_weight_scale, N, config.terminal_penalty)
        F, f = terminal_facets(P_T, float(tube.terminal.level), config.terminal_facets)
        self.layout = RowLayout(n, N, F, f, np.maximum(np.abs(x_hi), np.abs(x_lo)), u_max, du_max)
        self.rate_floor = _rate_floor(tube, self.model, self.period) if rate_floor is None else float(rate_floor)
        self.assembler: QpAssembler = (assembler or CompiledAssembler)(
            self.condenser, self.cost, self.layout, self.base_bounds)
        self.set_nominal_box(NominalBox.of(tube, n) if nominal_box is None else nominal_box)

    @property
    def reference(self) -> bool:
        """Whether each QP is assembled by the parts' numpy methods (the assembler's ``reference``)."""
        return bool(self.assembler.reference)

    def set_assembler(self, assembler: AssemblerFactory) -> None:
        """Inject another assembler (:data:`~auv_drake.control.tube.ocp.assembly.AssemblerFactory`)
        and rebuild the mode bounds (:meth:`set_nominal_box`): the flexible provider has a compiled
        and a numpy path as well."""
        self.assembler = assembler(self.condenser, self.cost, self.layout, self.base_bounds)
        self.set_nominal_box(self.nominal_box)

    def set_nominal_box(self, box: NominalBox) -> None:
        """Rebuild the mode bounds with ``box`` as the nominal box of the tube modes."""
        tube, n, N = self.tube, self.n, self.horizon
        tt = tube.tightening
        self.nominal_box = box
        guard = startup_guard(tt, tube.tube_table, n, N, first_stage_only=self.name == "heading")
        self.mode_bounds: dict[str, BoundsProvider] = {
            "startup": StartupBounds(tt, n, N),
            "guarded": StartupBounds(tt, n, N, guard),
            "rigid": RigidBounds(tt, n, N, box),
            "flexible": FlexibleBounds(tt, tube.tube_table, n, N, box, self.rate_floor,
                                       float(getattr(tube, "sample_error", 0.0)),
                                       compiled=not self.assembler.reference),
        }

    def nominal_box_state(self) -> tuple[NominalBox, dict]:
        """The nominal box with its built mode bounds, for :meth:`restore_nominal_box` (switching
        between prebuilt boxes, e.g. the surge windows of speed cells, without rebuilding)."""
        return self.nominal_box, self.mode_bounds

    def restore_nominal_box(self, state: tuple[NominalBox, dict]) -> None:
        """Make a box saved by :meth:`nominal_box_state` the nominal box again."""
        self.nominal_box, self.mode_bounds = state

    # ------------------------------------------------------------------ parts
    def linearise(self, x_hat: np.ndarray, u_hat: np.ndarray, speeds: np.ndarray,
                  known: np.ndarray) -> LinearisedModel:
        """:meth:`Condenser.linearise <auv_drake.control.tube.ocp.condenser.Condenser.linearise>`."""
        return self.condenser.linearise(x_hat, u_hat, speeds, known)

    def steady_state(self, x_d: np.ndarray, model: LinearisedModel, u_lim: float) -> np.ndarray:
        """:meth:`TrackingCost.steady_state <auv_drake.control.tube.ocp.cost.TrackingCost.steady_state>`."""
        return self.cost.steady_state(x_d, model, u_lim)

    def bounds(self, mode: str, s0: float = 0.0, x0: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-stage ``(x_lo (N+1, n), x_hi, u_max (N), du_max (N), s (N+1))`` of ``mode``.

        ``x0``: the initial state; in ``startup``/``guarded`` mode a state outside the box relaxes the
        violated bounds (:class:`~auv_drake.control.tube.ocp.bounds.StartupBounds`).
        """
        return self._stage_bounds(mode, s0, x0).as_tuple()

    def _provider(self, mode: str) -> BoundsProvider:
        try:
            return self.mode_bounds[mode]
        except KeyError:
            raise ValueError(f"unknown mode {mode!r} (modes: {', '.join(MODES)})") from None

    def _stage_bounds(self, mode: str, s0: float, x0: np.ndarray | None) -> StageBounds:
        return self._provider(mode)(s0, None if x0 is None else np.asarray(x0, float).reshape(self.n))
