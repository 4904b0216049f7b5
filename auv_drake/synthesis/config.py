"""Parameters of the offline tube synthesis (paper Algorithm 1); defaults are the documented choices.

Units are SI (m/s, rad/s, N, rad) except the fields whose name ends in ``_deg``. "Need" fields say
what the *nominal* needs to track the paper's path (``docs/design.md`` §8.2): each tightening is normalised by the
room left after that need (``room = bound − need``), and a channel is certified at a fraction of the
computed disturbance bound when every tightened row (state, input, input rate) still leaves the need.
See ``docs/decisions-synthesis.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["SynthesisConfig"]

_POS = {"positive": True}
_NONNEG = {"nonnegative": True}


@dataclass(frozen=True)
class SynthesisConfig:
    """Offline synthesis settings (``docs/design.md`` §8).

    Attributes
    ----------
    mode
        ``auto``: certify the largest fraction of the bound (warn when below 1); ``strict``: raise
        :class:`~auv_drake.synthesis.results.SynthesisError` unless the whole bound is certified.
    bound_scale
        Multiplies the computed additive mismatch bound (1 = the computed bound).
    speed_schedule_m_s
        The surge speeds through the water ``(low, high)`` over which heading and depth are
        certified (the scheduling range on the *measured* surge speed). Unset (default): derived
        from the mission (``docs/design.md`` §14,
        :func:`auv_drake.synthesis.mission.resolve_design`): the path's speeds through the water in
        the mission's current, ``speed_margin_below_m_s`` below (the surge tube, ≈ 0.04 m/s, and the
        steady surge offset a vehicle with less drag than modelled keeps) and
        ``speed_margin_above_m_s`` above (the surge tube and room to catch up the start-up lag),
        clipped to the surge box. On the paper path 0.90–1.20 m/s.
    speed_min, speed_max
        The older form of the schedule: a still-water range that the design widens by the design
        current ``c̄`` to ``[speed_min − c̄, speed_max + c̄]``
        (:func:`auv_drake.scenario.scheduled_speed_range`). Set both or neither; when set, the
        schedule is not derived.
    speed_cells
        Number of overlapping cells the schedule is split into, each with its own heading and depth
        certificate (``docs/design.md`` §11.1). Unset (default): chosen by the synthesis
        (``docs/design.md`` §14) together with the state boxes: the layout, up to
        ``speed_cells_max`` cells, whose slowest cell certifies the whole bound with the largest
        box, fewer cells on a tie; short of the whole bound, the search stops when one more cell
        lifts the slowest cell's fraction by less than ``speed_cell_min_gain``. Cells are split at
        equal speed *ratios* (the fins' force goes with ``u²``: the slow cells, the hardest, are
        narrow) and neighbours overlap by twice the surge tube plus ``speed_cell_margin_m_s``, so
        that the surge nominal's windows ``[lo + t_u, hi − t_u]`` of neighbouring cells overlap and
        the controller can move between cells without leaving either certificate.
    speed_cell_margin_m_s
        How far the surge windows of neighbouring cells overlap (m/s; the band in which a switch is
        possible).
    speed_hold
        How the online controller schedules heading/depth on surge within a period:
        ``predicted`` (propagates with the predicted surge speed; the residual is the surge error
        growth over one period) or ``held`` (held at the sampled speed; residual ``T·surge_accel_max``).
    path_speed
        Surge speeds ``(low, high)`` the nominal needs in the tube modes; empty (default): the
        range of the path's speeds through the water in the mission's current over the run
        (paper path 1.00–1.118 m/s). The surge
        nominal box is ``[speed_min + t_u, speed_max − t_u]`` (``t_u`` the surge tube), so the
        measured surge speed stays in the scheduled range by construction; a range too narrow for
        ``path_speed`` plus the surge tube is a :class:`~auv_drake.synthesis.results.SynthesisError`.
    surge_need_speed
        The surge speed interval the surge nominal needs (the room of the surge tube is measured
        from it); unset (default): the path's speeds through the water, as ``path_speed``.
    path_need_margin
        The ``*_need_*`` fields are floors: where the reference's own steady turn or steady climb
        (:mod:`auv_drake.synthesis.path_needs`, at both ends of the speed range) needs more sway,
        yaw rate, rudder, heave or stern plane, the need is that trim times this margin (default
        1.1), so that a certified nominal box always contains the path's trim. The shipped paths'
        trims lie inside the floors except the helices' heave (``helix`` 0.0058 m/s,
        ``helix-current`` 0.0070 m/s, at the lowest speed and δ_CD = −δ̄).
    disturbance_structure
        ``direction`` (default): when the rows of a channel share the frequency and phase of
        ``τ_d`` (the paper: ``a sin t`` in every row), its periodic part is one disturbance column
        ``a_c ω₀``, ``|ω₀| ≤ 1`` (eq. 31 with a segment instead of a box); ``box``: one column per
        row (``|ω_i| ≤ 1`` independently), which also covers arbitrary phases.
    nominal_box
        The box the ``δ_CD h(x̄)`` and ``speed_hold`` parts of the additive bound cover, which the
        nominal must keep in every tube mode (``ChannelTube.nominal_box_*``): ``rigid`` (default)
        the fixed-point box of the rigid tube, to which the online side clips the flexible nominal;
        ``flexible``: the largest flexible box ``X ⊖ s_1 Ω`` (``s_1 = c_w``, the smallest level a
        flexible stage ≥ 1 can have), which needs no clipping but costs certified fraction.
    heading_state_max, depth_state_max
        The channel state boxes ``|v| ≤ ·, |r| ≤ ·`` and ``|w| ≤ ·, |q| ≤ ·``. Unset (default):
        searched by the synthesis among ``state_box_scales`` times the largest boxes
        ``heading_state_box`` (0.08 m/s, 0.18 rad/s) and ``depth_state_box`` (0.02 m/s, 0.07 rad/s)
        for the largest that certifies the whole bound, else the one that certifies most, with the
        speed cells (``docs/design.md`` §14); the chosen box is in the result's
        ``tightening.state_lower/upper`` and in ``TubeSynthesis.design``.
    water_track_error_sigmas, estimate_error_without_water_track_m_s
        How ``current_estimate_error_m_s`` is derived when unset: with the water track, this many
        standard deviations of the filter's steady-state error
        (:func:`auv_drake.synthesis.mission.water_track_estimate_error`, 1.06 mm/s at the default
        2 mm/s of sensor noise); without it, the hydrodynamics-only filter's measured error.
    current_estimate_error_m_s
        Unset (default): derived as above. With ``estimator.enabled`` the channel controllers run
        on ``ν − ν̂_c`` and only the estimation error is a disturbance: this bounds its cross-body
        components (body y and z);
        the along-body component keeps the full design current speed ``c̄`` (the estimator learns
        it only while the heading or the speed changes; on a straight line it drifts,
        docs/design.md §7). Default 0.02 m/s: the largest cross-body error measured in tube mode
        on the suite's current scenarios is 0.017 m/s without a water track (``line-cross-current``, 1–4 s after the
        tube engages, while the vehicle turns to its crab angle and the along-body error grows to
        0.04 m/s). It is an assumption, not a guarantee: ``metrics.json`` reports the tube steps on
        which it held
        (``certificate.preconditions.current_error``). With ``estimator.water_track`` (a measured
        velocity through the water) the along-body component is observable as well and this
        bounds every body component. Without the estimator the whole current acts on
        ground-relative velocities.
    """

    ORDERED_PAIRS = (("speed_min", "speed_max"), ("surge_state_min", "surge_state_max"),
                     ("lambda_min", "lambda_max"))

    mode: str = field(default="auto", metadata={"choices": ("auto", "strict")})
    bound_scale: float = field(default=1.0, metadata=_POS)
    speed_min: float | None = field(default=None, metadata=_POS)
    speed_max: float | None = field(default=None, metadata=_POS)
    speed_schedule_m_s: tuple[float, ...] = field(default=(), metadata=_POS)
    speed_margin_below_m_s: float = field(default=0.10, metadata=_NONNEG)
    speed_margin_above_m_s: float = field(default=0.10, metadata=_NONNEG)
    # channel state boxes (docs/design.md §4)
    surge_state_min: float = field(default=0.0, metadata=_NONNEG)
    surge_state_max: float = field(default=1.2, metadata=_POS)
    heading_state_max: tuple[float, ...] | None = field(default=None, metadata={"length": 2, "positive": True})
    depth_state_max: tuple[float, ...] | None = field(default=None, metadata={"length": 2, "positive": True})
    heading_state_box: tuple[float, ...] = field(default=(0.08, 0.18), metadata={"length": 2, "positive": True})
    depth_state_box: tuple[float, ...] = field(default=(0.02, 0.07), metadata={"length": 2, "positive": True})
    state_box_scales: tuple[float, ...] = field(default=(1.0, 0.85, 0.7), metadata={"positive": True})
    # what the nominal needs (docs/design.md §8.2): surge speed interval, |state|, |input|, |rate| per step
    surge_need_speed: tuple[float, ...] | None = field(default=None, metadata={"length": 2, "positive": True})
    surge_need_force_n: float = field(default=4.0, metadata=_NONNEG)
    surge_need_rate_n: float = field(default=0.2, metadata=_NONNEG)
    heading_need_state: tuple[float, ...] = field(default=(0.025, 0.055), metadata={"length": 2, **_NONNEG})
    heading_need_rudder_deg: float = field(default=5.0, metadata=_NONNEG)
    heading_need_rate_deg: float = field(default=0.5, metadata=_NONNEG)
    depth_need_state: tuple[float, ...] = field(default=(0.005, 0.01), metadata={"length": 2, **_NONNEG})
    depth_need_stern_deg: float = field(default=3.0, metadata=_NONNEG)
    depth_need_rate_deg: float = field(default=0.5, metadata=_NONNEG)
    path_need_margin: float = field(default=1.1, metadata=_POS)
    # mismatch model (docs/design.md §8.1)
    pitch_max_deg: float = field(default=30.0, metadata=_POS)
    speed_cells: int | None = field(default=None, metadata=_POS)
    speed_cells_max: int = field(default=6, metadata=_POS)
    speed_cell_min_gain: float = field(default=0.02, metadata=_NONNEG)
    speed_cell_margin_m_s: float = field(default=0.01, metadata=_POS)
    speed_hold: str = field(default="predicted", metadata={"choices": ("predicted", "held")})
    surge_accel_max: float = field(default=0.5, metadata=_POS)
    sampled_bound_margin: float = field(default=1.02, metadata=_POS)
    path_speed: tuple[float, ...] = field(default=(), metadata={"positive": True})
    disturbance_structure: str = field(default="direction", metadata={"choices": ("direction", "box")})
    nominal_box: str = field(default="rigid", metadata={"choices": ("rigid", "flexible")})
    current_estimate_error_m_s: float | None = field(default=None, metadata=_NONNEG)
    water_track_error_sigmas: float = field(default=5.0, metadata=_POS)
    estimate_error_without_water_track_m_s: float = field(default=0.02, metadata=_NONNEG)
    # feedback / RPI search (eq. 31; docs/design.md §8.2)
    lambda_min: float = field(default=0.05, metadata=_POS)
    lambda_max: float = field(default=20.0, metadata=_POS)
    lambda_grid: int = field(default=7, metadata=_POS)
    lambda_refine: int = field(default=5, metadata=_NONNEG)
    forms: tuple[str, ...] = field(default=("vertex", "lipschitz"))
    input_weights: tuple[float, ...] = field(default=(0.6, 0.3, 0.15), metadata=_POS)
    fixed_point_iterations: int = field(default=5, metadata=_POS)
    # flexible tube, the paper's constants (eq. 39, Tables 2–4), flagged uncertified
    paper_rho: float = field(default=0.5, metadata=_POS)
    paper_c_delta_u: float = field(default=0.01, metadata=_NONNEG)
    paper_a: tuple[float, ...] = field(default=(0.2, 0.1, 0.05), metadata=_NONNEG)
    # terminal set (eq. 37): volume kept when the terminal cost scale is minimised
    terminal_shrink: float = field(default=0.9, metadata=_POS)

    def state_box(self, channel: str) -> tuple[float, float]:
        """The channel's state box ``|x_i| ≤ b_i`` (heading ``(v, r)``, depth ``(w, q)``): the override
        ``*_state_max`` if set, else the largest box the search starts from (``*_state_box``)."""
        chosen = self.heading_state_max if channel == "heading" else self.depth_state_max
        if chosen is None:
            chosen = self.heading_state_box if channel == "heading" else self.depth_state_box
        return float(chosen[0]), float(chosen[1])
