"""A channel's static synthesis data (``docs/design.md`` §4 boxes, §8.2 rooms, Tables 2–4 limits).

:class:`ChannelSetup` holds one channel's state box, the region its nominal needs (the configured
needs or the path's own trim, :func:`scenario_path_needs`), the input and rate limits, the
uncertainty and speed ranges its LDI covers and the current model of its mismatch bound;
:func:`channel_setup` collects them from the scenario.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_drake.model.channels import ChannelModel, channel_model
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.scenario import (
    Scenario,
    design_current_speed,
    design_uncertainty,
    make_path_shape,
    scheduled_speed_range,
)
from auv_drake.synthesis.config import SynthesisConfig
from auv_drake.synthesis.path_needs import PathNeeds, path_needs

__all__ = ["ChannelSetup", "channel_setup", "scenario_path_needs"]


@dataclass(frozen=True)
class ChannelSetup:
    """Static data of one channel for the synthesis (boxes, needs, limits, uncertainty ranges).

    ``state_lower/state_upper`` is the state box ``X``; ``need_lower/need_upper`` the region the
    nominal needs; ``room`` the per-row room after the need (state rows, then input, then rate),
    which normalises every tightening (``docs/design.md`` §8.2).

    ``speed_range`` is the (water-relative) surge speed the LDI and the ``δ_CD h`` part cover;
    ``schedule_range`` the measured speed the online schedule uses (equal unless the along-body
    current error ``along_current`` separates them). ``current_model``: ``none``, ``ground`` (the
    whole current ``lateral_current = along_current = |V_c|`` on ground-relative velocities) or
    ``estimate`` (velocities relative to the estimated water: cross-body error ``lateral_current``,
    along-body error ``along_current = |V_c|``).
    """

    name: str
    model: ChannelModel
    state_lower: np.ndarray
    state_upper: np.ndarray
    need_lower: np.ndarray
    need_upper: np.ndarray
    input_max: float
    rate_max: float
    input_need: float
    rate_need: float
    delta_range: tuple[float, float]
    speed_range: tuple[float, float]
    period: float
    Q: np.ndarray
    R: float
    schedule_range: tuple[float, float] = (0.0, 0.0)
    current_model: str = "none"
    along_current: float = 0.0
    lateral_current: float = 0.0

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def state_scale(self) -> np.ndarray:
        """Per-state scaling used by every SDP (the box half-width magnitude)."""
        return np.maximum(np.abs(self.state_lower), np.abs(self.state_upper))

    @property
    def state_room(self) -> np.ndarray:
        """Room for a symmetric tube in each state row: ``min(need_lo − lo, hi − need_hi)``."""
        return np.minimum(self.need_lower - self.state_lower, self.state_upper - self.need_upper)

    @property
    def room(self) -> np.ndarray:
        """``(state rooms..., input room, rate room)``."""
        return np.concatenate([self.state_room, [self.input_max - self.input_need,
                                                 self.rate_max - self.rate_need]])


def channel_setup(vehicle: VehicleParameters, scenario: Scenario, name: str,
                  schedule: tuple[float, float] | None = None) -> ChannelSetup:
    """Collect the channel's boxes and limits from the scenario (``docs/design.md`` §4 boxes, Tables 2–4 limits).

    ``schedule``: the measured surge-speed range heading and depth are certified over (one speed
    cell, ``docs/design.md`` §11.1); default the whole :func:`~auv_drake.scenario.scheduled_speed_range`.
    """
    cfg: SynthesisConfig = scenario.synthesis
    limits = scenario.actuators.magnitude()
    rates = scenario.actuators.rate_per_step()
    delta = design_uncertainty(scenario)
    ctrl = getattr(scenario.controllers, name)
    speeds = scheduled_speed_range(scenario) if schedule is None else (float(schedule[0]), float(schedule[1]))
    if name == "surge":
        lo, hi = np.array([cfg.surge_state_min]), np.array([cfg.surge_state_max])
        nlo, nhi = np.array([cfg.surge_need_speed[0]]), np.array([cfg.surge_need_speed[1]])
        u_need, r_need = cfg.surge_need_force_n, cfg.surge_need_rate_n
        speeds = (cfg.surge_state_min, cfg.surge_state_max)
        model = channel_model(vehicle, name, 1.0)
        idx = 0
    else:
        box = np.array(cfg.state_box(name))
        need = np.array(cfg.heading_need_state if name == "heading" else cfg.depth_need_state)
        deg = cfg.heading_need_rudder_deg if name == "heading" else cfg.depth_need_stern_deg
        rdeg = cfg.heading_need_rate_deg if name == "heading" else cfg.depth_need_rate_deg
        u_need, r_need = np.deg2rad(deg), np.deg2rad(rdeg)
        # the path's own trim (steady turn, steady climb) with a margin, where it needs more
        path = scenario_path_needs(vehicle, scenario, speeds)
        margin = cfg.path_need_margin
        trim_state = path.heading_state if name == "heading" else path.depth_state
        trim_fin = path.rudder if name == "heading" else path.stern
        need = np.maximum(need, margin * np.asarray(trim_state))
        u_need = max(u_need, margin * trim_fin)
        lo, hi, nlo, nhi = -box, box, -need, need
        idx = 1 if name == "heading" else 2
    schedule = (float(speeds[0]), float(speeds[1]))
    vc = design_current_speed(scenario)
    if vc == 0.0:
        current_model, along, lateral = "none", 0.0, 0.0
    elif scenario.estimator.enabled:
        lateral = min(cfg.current_estimate_error_m_s, vc)
        # without a water track the along-body current is not observable on a straight line
        along = lateral if scenario.estimator.water_track else vc
        current_model = "estimate"
        if name != "surge":  # the true water-relative speed is the scheduled one ± the along-body error
            speeds = (max(speeds[0] - along, 1e-3), speeds[1] + along)
    else:
        current_model, along, lateral = "ground", vc, vc
    if name != "surge":
        model = channel_model(vehicle, name, 0.5 * (speeds[0] + speeds[1]))
    q = np.array(ctrl.Q, dtype=float)
    if q.size == 1:
        q = np.full(model.n, q[0])
    if q.size != model.n:
        raise ValueError(f"controllers.{name}.Q: needs {model.n} weights, got {q.size}")
    return ChannelSetup(name, model, lo, hi, nlo, nhi, float(limits[idx]), float(rates[idx]),
                        float(u_need), float(r_need), (-delta, delta), (float(speeds[0]), float(speeds[1])),
                        scenario.simulation.control_period_s, np.diag(np.maximum(q, 1e-9)),
                        float(ctrl.R_increment), schedule, current_model, along, lateral)


def scenario_path_needs(vehicle: VehicleParameters, scenario: Scenario,
                        speeds: tuple[float, float] | None = None) -> PathNeeds:
    """The reference's steady-state needs over the run, at the ends of ``speeds`` (default the scheduled
    speed range), the design uncertainty ``δ̄`` (:func:`auv_drake.scenario.design_uncertainty`) and the
    mission's current (``disturbance.current_velocity_m_s``)
    (:func:`auv_drake.synthesis.path_needs.path_needs`)."""
    return path_needs(vehicle, make_path_shape(scenario.reference), scenario.simulation.duration_s,
                      scheduled_speed_range(scenario) if speeds is None else speeds, design_uncertainty(scenario),
                      np.asarray(scenario.disturbance.current_velocity_m_s, dtype=float))
