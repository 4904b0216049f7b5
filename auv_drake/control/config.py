"""Parameters of the online controllers (paper Tables 1–4, with the changes of ``docs/design.md`` §10).

These dataclasses (the guidance, the channel OCPs and their solvers: the path of paper Fig. 2) are
the single source of their defaults; a scenario YAML overrides any field. The reasons for every value
that differs from the paper are in ``docs/decisions-control.md``. The estimator's parameters are
:class:`auv_drake.control.estimation.estimator_config.EstimatorConfig`, the ``ilos-pid`` baseline's
:class:`auv_drake.control.baselines.ilos_pid_config.IlosPidConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from auv_drake.config import ConfigError

__all__ = [
    "GuidanceConfig",
    "UnderactuatedGuidanceConfig",
    "ChannelMpcConfig",
    "SurgeMpcConfig",
    "HeadingMpcConfig",
    "DepthMpcConfig",
    "ControllersConfig",
    "SolverConfig",
]


@dataclass(frozen=True)
class UnderactuatedGuidanceConfig:
    """The path-following LMPC for an underactuated vehicle (:mod:`auv_drake.control.guidance.path_guidance`).

    ``prediction_period_s`` is the guidance grid ``h`` and ``move_blocks`` the number of grid steps
    each of the piecewise-constant commands lasts: the defaults span 6 s (a REMUS turn at
    ≈ 0.26 rad/s² of yaw acceleration takes seconds) with 5 moves, 15 decision variables.
    ``Q_position`` weighs the path-frame errors (along-track, cross-track, vertical; m⁻²),
    ``Q_attitude`` the flight-path and course errors (rad⁻²), ``terminal_weight`` multiplies both at
    the last stage, ``R_command`` the distance of the commands ``(u, q, r)`` from the path's own speed
    and rates, ``R_move`` the change between consecutive moves. ``integral_gain`` κ (1/s),
    ``integral_limit_m`` (bound on ``κσ``) and ``integral_error_limit_m`` (integrate only while every
    position error is below it) set the integral action that makes the law offset-free; the vertical
    error integrates only while the pitch is ``integral_pitch_margin_deg`` clear of the bound of
    ``pitch_max_deg`` (a descent held at that bound would otherwise wind up the integral through a
    60 s depth approach and overshoot by its whole limit).
    The prediction linearises the horizontal velocity about the measured course error, limited to
    the largest crab the current estimate demands plus ``crab_linearisation_margin_deg``
    (:func:`~auv_drake.control.guidance.path_prediction.crab_linearisation_angle`).
    ``response_time_s`` are the time constants of the first-order lags through which the realised
    ``(u, q, r)`` follow the commands in the prediction: the closed loops of the channel controllers
    (surge follows a speed step within about 0.5 s).
    ``pitch_max_deg`` bounds the predicted pitch angle on every stage of the horizon (the path's own
    pitch plus half the bound is always allowed): a REMUS holding a pitch angle against its restoring moment needs a
    stern-plane trim whose heave is ≈ 0.23 m/s per rad at 1 m/s (0.024 m/s at 6°), so a climb or dive
    steeper than ≈ 4° from a depth offset leaves the depth channel's heave bound (0.02 m/s) before
    any tube engages (``docs/design.md``, "Guidance for an underactuated vehicle").
    ``surge_command_max`` caps the surge command through the water (m/s), below the surge state bound;
    the ``ilos-pid`` baseline caps its speed at the same value.
    ``turn_rudder_fraction`` ``f_δ`` and ``turn_box_fraction`` ``f_box`` set the yaw-rate limits from
    the vehicle's capability (:mod:`~auv_drake.control.guidance.command_limits`, "Capability"):
    ``|r| ≤ c_r f_δ δ̄ u`` (the steady turn the rudder holds at ``f_δ`` of its limit ``δ̄`` and speed
    ``u``) and ``|r| ≤ f_box r̄`` (``r̄`` the heading state box). ``along_track_error_max_m``: beyond this
    lag behind the timed point the guidance tracks the path from the vehicle's own projection onto it
    (m; :mod:`~auv_drake.control.guidance.catch_up`), until the lag is below ``catch_up_release_m``
    (the hand-over back to the timed reference then steps the along-track error by at most that much),
    from the past reference samples of the last
    ``catch_up_history_s`` seconds (a vehicle further behind tracks from the oldest sample, a point
    ahead of it: 40 s covers the lag of a release 5 m and 90° off a 15 m helix; 10 s did not, and the
    vehicle flew straight outside the circle).
    ``acquired_error_max_m`` and ``acquired_course_error_max_deg``: the path counts as acquired (and
    latched so) once the cross-track and vertical errors and the course error are all within these
    ("Acquisition"); until then the yaw-rate command may use the approach bound.
    """

    prediction_period_s: float = field(default=0.5, metadata={"positive": True})
    move_blocks: tuple[int, ...] = field(default=(1, 1, 2, 3, 5), metadata={"positive": True})
    Q_position: tuple[float, ...] = field(default=(10.0, 30.0, 30.0), metadata={"length": 3, "nonnegative": True})
    Q_attitude: tuple[float, ...] = field(default=(10.0, 10.0), metadata={"length": 2, "nonnegative": True})
    terminal_weight: float = field(default=5.0, metadata={"nonnegative": True})
    R_command: tuple[float, ...] = field(default=(0.5, 10.0, 10.0), metadata={"length": 3, "nonnegative": True})
    R_move: tuple[float, ...] = field(default=(0.5, 5.0, 5.0), metadata={"length": 3, "positive": True})
    integral_gain: float = field(default=0.1, metadata={"nonnegative": True})
    integral_limit_m: float = field(default=0.5, metadata={"positive": True})
    integral_error_limit_m: float = field(default=0.25, metadata={"positive": True})
    response_time_s: tuple[float, ...] = field(default=(0.5, 1.0, 1.0), metadata={"length": 3, "positive": True})
    integral_tracking_tolerance: tuple[float, ...] = field(
        default=(0.05, 0.02, 0.02), metadata={"length": 3, "positive": True}
    )
    integral_pitch_margin_deg: float = field(default=0.25, metadata={"nonnegative": True})
    crab_linearisation_margin_deg: float = field(default=5.0, metadata={"nonnegative": True})
    surge_command_max: float = field(default=1.15, metadata={"positive": True})
    pitch_max_deg: float = field(default=4.0, metadata={"positive": True})
    turn_rudder_fraction: float = field(default=0.75, metadata={"positive": True})
    turn_box_fraction: float = field(default=0.8, metadata={"positive": True})
    along_track_error_max_m: float = field(default=1.5, metadata={"positive": True})
    catch_up_release_m: float = field(default=0.05, metadata={"positive": True})
    approach_error_max_m: float = field(default=3.0, metadata={"positive": True})
    catch_up_history_s: float = field(default=40.0, metadata={"nonnegative": True})
    acquired_error_max_m: float = field(default=0.25, metadata={"positive": True})
    acquired_course_error_max_deg: float = field(default=5.0, metadata={"positive": True})

    def __post_init__(self) -> None:
        if self.catch_up_release_m > self.along_track_error_max_m:
            raise ConfigError(f"guidance.underactuated.catch_up_release_m: the catch-up releases below the lag it "
                              f"engages at (along_track_error_max_m = {self.along_track_error_max_m:g} m), got "
                              f"{self.catch_up_release_m!r}")


@dataclass(frozen=True)
class GuidanceConfig:
    """Kinematic LMPC (paper eqs. 24–30, Table 1).

    ``jacobian``: where ``J(η)`` of eq. (24) is evaluated — ``current_pose`` (the default: the
    same ``J(η_k)`` on every stage), ``previous_plan`` (``J`` along the previous predicted pose
    sequence, shifted by one step) or ``linearised`` (the full first-order expansion of eq. (24)
    in pose and speed along the shifted previous plan). ``pose_feedback``: ``measured`` (default, the LMPC
    starts from the measured pose) or ``nominal`` (the paper's literal reading: the pose is
    integrated open loop from the nominal speeds). ``solver``: ``clarabel`` (default: measured
    median 0.38 ms, max 8.6 ms per step) or ``osqp`` (0.42 ms median, 76 ms max); the other is the
    fallback (both guidance laws, after the active-set warm start: :mod:`auv_drake.control.solvers`).

    Defaults are Table 1 except two REMUS changes (measured in closed loop on the ``paper``
    scenario, ``docs/decisions-control.md``):

    - ``R_v[r] = 5`` (paper 0.1): with the paper's value the 4-step (0.2 s) kinematic horizon acts
      as a high-gain yaw controller; it commands ``r_d`` from bound to bound (±0.08 rad/s) every few
      steps, far faster than REMUS can yaw (≈ 0.26 rad/s² at full rudder), and the rudder
      chatters ±20° (yaw deviation 1.2–1.6° instead of 0.05°).
    - ``Q_us = P_us = 5`` (paper 25.5): with 25.5 on the surge-speed error against 4.4 on the
      along-track error the LMPC holds the speed at ``u_sr`` and removes the start-up lag slowly
      (0.8 m at 10 s → tracking-phase maximum 0.82 m); with 5 it is 0.39 m.
    - ``Q_η[x] = P_η[x] = 10`` (paper 4.4): 100 s nominal MPC, disturbance × 0.8, position maximum
      over t ≥ 10 s 0.40 → 0.34 m, over t ≥ 30 s 0.37 → 0.31 m (rtmpc/atmpc 0.42 → 0.28 m), attitude
      unchanged (yaw 0.04 → 0.06°). The remaining ≈ 0.2 m lateral error is structural: the frozen-J
      QP cannot turn to correct it inside its 0.2 s horizon, and the sway it commands is not
      realisable (a turning REMUS side-slips); ``jacobian = "linearised"`` removes part of it
      (0.24 m) at the cost of 0.5° of yaw deviation.
    """

    ORDERED_PAIRS = (("speed_min", "speed_max"),)

    horizon: int = field(default=4, metadata={"positive": True})
    Q_eta: tuple[float, ...] = field(
        default=(10.0, 19.2, 5.2, 20.5, 25.5), metadata={"length": 5, "nonnegative": True}
    )
    P_eta: tuple[float, ...] = field(
        default=(10.0, 19.2, 5.2, 20.5, 25.5), metadata={"length": 5, "nonnegative": True}
    )
    Q_us: float = field(default=5.0, metadata={"nonnegative": True})
    P_us: float = field(default=5.0, metadata={"nonnegative": True})
    R_v: tuple[float, ...] = field(
        default=(2.0, 0.3, 5.0, 2.0, 5.0), metadata={"length": 5, "positive": True}
    )
    increment_max: tuple[float, ...] = field(
        default=(0.2, 0.01, 0.01, 0.03, 0.05), metadata={"length": 5, "positive": True}
    )
    speed_min: tuple[float, ...] = field(default=(0.0, -0.06, -0.01, -0.03, -0.08), metadata={"length": 5})
    speed_max: tuple[float, ...] = field(default=(1.2, 0.06, 0.01, 0.03, 0.08), metadata={"length": 5})
    jacobian: str = field(
        default="current_pose", metadata={"choices": ("current_pose", "previous_plan", "linearised")}
    )
    pose_feedback: str = field(default="measured", metadata={"choices": ("measured", "nominal")})
    solver: str = field(default="clarabel", metadata={"choices": ("osqp", "clarabel")})
    active_set: bool = True
    model: str = field(default="underactuated", metadata={"choices": ("underactuated", "paper")})
    underactuated: UnderactuatedGuidanceConfig = UnderactuatedGuidanceConfig()

    def preview_grid(self, control_period: float) -> tuple[int, float]:
        """``(steps, period)`` of the reference preview this guidance reads."""
        if self.model == "paper":
            return self.horizon, float(control_period)
        return sum(self.underactuated.move_blocks), float(self.underactuated.prediction_period_s)


@dataclass(frozen=True)
class SolverConfig:
    """QP solver settings of the channel OCPs.

    The primary solver is tried first, the fallback on failure (or on a returned point that
    violates a hard row); if both fail the caller applies the shifted previous plan (counted as a
    fallback). OSQP always runs with a modest iteration cap. Default: Clarabel first, OSQP second —
    measured on the channel QPs (``docs/decisions-control.md``): with the exact-penalty slack OSQP
    needs 300–3600 ADMM iterations (median ≈ 400, so it hits any modest cap) while Clarabel
    converges in ≈ 13 interior-point iterations at a similar or lower wall time.

    ``active_set`` (default on): before the primary solver, try the previous step's
    active set with Drake's equality-constrained QP solver and accept the point only if it passes
    the KKT test of the full QP (:mod:`auv_drake.control.active_set`) — exact, and ≈ 10× cheaper;
    it hits on 96–99 % of the closed-loop steps (``docs/performance.md``).
    """

    primary: str = field(default="clarabel", metadata={"choices": ("osqp", "clarabel")})
    fallback: str = field(default="osqp", metadata={"choices": ("clarabel", "osqp", "none")})
    active_set: bool = True
    osqp_max_iter: int = field(default=400, metadata={"positive": True})
    osqp_eps: float = field(default=1.0e-6, metadata={"positive": True})
    osqp_polishing: bool = True


@dataclass(frozen=True)
class ChannelMpcConfig:
    """One channel's nominal/tube OCP (paper eqs. 14, 38; Tables 2–4).

    Cost ``Σ_{k=1}^{N−1} ‖x̄_k − x_d‖²_Q + Σ_{k=0}^{N−1} R_increment Δū_k² + ‖x̄_N − x_s‖²_{P_T}``
    plus ``terminal_penalty · σ`` for the exact-penalty slack ``σ ≥ 0`` of the soft terminal
    constraint (``x̄_N − x_s`` in a polytopic inner approximation of ``X_f`` with
    ``terminal_facets`` facets, enlarged by ``σ``). ``terminal_weight_scale`` multiplies the
    ``P_T`` of the synthesis in the cost (1 = as synthesised).

    Weights (defaults in :class:`ControllersConfig`) are in SI units: ``Q`` on (m/s)² or
    (rad/s)², ``R_increment`` on N² or rad² per step. The paper's surge ``R_T = 50.5`` on ``ΔF_x``
    against ``Q_T = 20.5`` on the speed error ramps thrust at ≈ 0.4 N/s on REMUS (31.4 kg): the
    baseline lags metres behind a 1.1 m/s reference after 20 s. The REMUS defaults make a full
    ``ΔF_x = 2 N`` step cheaper than a 0.1 m/s speed error held over the horizon, i.e. the rate
    limit, not the weight, sets the ramp at start-up; heading and depth keep the paper's ratio
    of state to fin-increment weight but are rescaled for REMUS' fin authority (see
    ``docs/decisions-control.md``).

    ``sqp_iterations``: number of re-linearisations per step (1 = real-time iteration).
    ``flexible_initial_level``: the flexible tube's ``s_0`` — ``measured`` (default:
    ``s_0 = sqrt(z'Pz/γ)``, the measured error level in rigid-tube units, ``docs/design.md`` §9;
    the certified recursion bounds the error only when started from the actual level)
    or ``zero`` (eq. 38 literally, ``s_{0|t} = 0`` at every step, which under-tightens the first
    stages whenever ``z ≠ 0``; closed-loop figures are the same to 1 cm / 0.01°).
    ``relax_input_rows``: when a tube-mode QP is infeasible with its stage-0 input and rate rows on
    the actual input ``ū_0 + K z`` (measurement noise in ``z`` can move ``K z`` by more than the rate
    limit in one step), solve it again with the nominal's own stage-0 rows and clip the actual input
    to the magnitude and rate limits, instead of the shifted-plan fallback (``docs/design.md`` §7.2).
    """

    horizon: int = field(default=9, metadata={"positive": True})
    Q: tuple[float, ...] = field(default=(1.0,), metadata={"nonnegative": True})
    R_increment: float = field(default=1.0, metadata={"positive": True})
    terminal_penalty: float = field(default=1.0e3, metadata={"nonnegative": True})
    terminal_weight_scale: float = field(default=1.0, metadata={"nonnegative": True})
    terminal_facets: int = field(default=8, metadata={"positive": True})
    sqp_iterations: int = field(default=1, metadata={"positive": True})
    flexible_initial_level: str = field(default="measured", metadata={"choices": ("zero", "measured")})
    relax_input_rows: bool = True
    solver: SolverConfig = SolverConfig()


@dataclass(frozen=True)
class SurgeMpcConfig(ChannelMpcConfig):
    """Surge channel (state ``u``, input ``F_x``): its own defaults, so that a scenario YAML that
    overrides one field keeps the others (the loader builds a nested section from its class)."""

    horizon: int = field(default=5, metadata={"positive": True})
    Q: tuple[float, ...] = field(default=(200.0,), metadata={"nonnegative": True, "length": 1})
    R_increment: float = field(default=0.5, metadata={"positive": True})


@dataclass(frozen=True)
class HeadingMpcConfig(ChannelMpcConfig):
    """Heading channel (state ``(v, r)``, input ``δ_r``)."""

    horizon: int = field(default=9, metadata={"positive": True})
    Q: tuple[float, ...] = field(default=(190.5, 1800.0), metadata={"nonnegative": True, "length": 2})
    R_increment: float = field(default=5.0, metadata={"positive": True})


@dataclass(frozen=True)
class DepthMpcConfig(ChannelMpcConfig):
    """Depth channel (state ``(w, q)``, input ``δ_s``)."""

    horizon: int = field(default=9, metadata={"positive": True})
    Q: tuple[float, ...] = field(default=(250.0, 550.0), metadata={"nonnegative": True, "length": 2})
    R_increment: float = field(default=5.0, metadata={"positive": True})


@dataclass(frozen=True)
class ControllersConfig:
    """The three channels' OCP weights and the event trigger threshold (Algorithm 2).

    Paper values (Tables 2–4): surge ``Q = 20.5, R = 50.5`` (N = 5); heading
    ``Q = diag(190.5, 180.5), R = 50`` (N = 9); depth ``Q = diag(2.5, 5.5), R = 5`` (N = 9).
    REMUS defaults (reasons in :class:`ChannelMpcConfig` and ``docs/decisions-control.md``):
    surge ``Q = 200, R = 0.5``; heading ``Q = diag(190.5, 1800), R = 5``; depth
    ``Q = diag(250, 550), R = 5``. Measured with the nominal MPC on the ``paper`` scenario (40 s,
    tuned LMPC): the paper's weights give tracking-phase maxima of 0.67 m / 0.51° pitch / 1.26° yaw
    with the rudder chattering (std 10.8°) and 0.13 m along-track error left at 20 s; these give
    0.39 m / 0.014° / 0.047° (rudder std 2.2°) and 0.06 m. The surge ``R = 50.5`` alone doubles the
    along-track error at 20 s; the heading ``Q_r = 180.5, R = 50`` alone makes the rudder chatter
    (the yaw-rate error is priced too low against the fin increments to damp the Munk-unstable
    yaw); the depth ``Q = diag(2.5, 5.5)`` alone gives 0.5° pitch.

    ``rate_saturation``: also clip the applied input's per-step change to the actuator rate limit
    (default off: only the magnitude is saturated, so rate violations of the tube law stay visible
    in the metrics).

    ``trigger_surge_step``: the event trigger's ``Δū_s`` (paper: 0.05 m/s per step, suited to
    commands that jump; the underactuated guidance ramps its command, so 0.05 never fires).
    Unset (default): derived from the mission (``docs/design.md`` §14,
    :func:`auv_drake.synthesis.mission.derived_trigger_threshold`): ``trigger_acceleration_share``
    (0.4) of the surge acceleration the thrust leaves at the top of the speed schedule, per period
    (0.0081 m/s on the paper path), or twice the path's own smooth per-step speed change if larger.

    ``hold_speed_range``: in the tube modes, keep the surge nominal inside the heading and depth
    channels' certified ``speed_range`` shrunk by the surge tube's speed support, so the measured
    speed stays in the range the heading and depth certificates hold for (``docs/design.md`` §9).

    ``hand_back_after_breach_s``: once engaged, the tube controllers hand the run back to their
    start-up OCP (full input and rate bounds, from the measured state) for the rest of the run when
    the measured error has stayed outside the active tube in some channel for this long (s): the
    certificate's premises (the plant in the model set, the disturbance in the certified set) are
    then contradicted by the measurements, and the tube's feedback, designed for the model set, is
    no longer kept. ``None``: never (the tube stays engaged whatever the error). The default, 2 s,
    is over three times the longest run outside the tube that measurement noise alone gives with
    the sensors of ``benchmarks/sensors.py`` (0.6 s); a run in the model set never leaves the
    tube (``docs/design.md`` §9, "Hand-back"). The synthesis does not read it.
    """

    surge: SurgeMpcConfig = SurgeMpcConfig()
    heading: HeadingMpcConfig = HeadingMpcConfig()
    depth: DepthMpcConfig = DepthMpcConfig()
    trigger_surge_step: float | None = field(default=None, metadata={"positive": True})
    trigger_acceleration_share: float = field(default=0.4, metadata={"positive": True})
    rate_saturation: bool = False
    hold_speed_range: bool = True
    hand_back_after_breach_s: float | None = field(default=2.0, metadata={"positive": True})
