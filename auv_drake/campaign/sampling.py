"""Per-run random parameters of a Monte Carlo campaign, drawn reproducibly from the campaign seed.

Every run ``run_id`` owns the random stream ``SeedSequence(seed, spawn_key=(run_id,))`` — the
``run_id``-th child that ``SeedSequence(seed).spawn`` would give — so a run's parameters depend
on ``(seed, run_id)`` only: not on the worker that runs it, the order in which runs finish, the
number of runs, or whether the campaign was resumed. All controllers of a run see the same
parameters (common random numbers), and the same ``(seed, run_id)`` at another ``--scale`` is the
same draw with the disturbance magnitudes multiplied by the scale.

What is sampled (:class:`SamplingBounds` holds the ranges)
----------------------------------------------------------
Generalised-force disturbance ``τ_d,i(t) = a_i sin(ω_i t + φ_i) + b_i`` per component
``i ∈ (X, Y, Z, M, N)``, inside a per-component budget ``B_i``:

- ``B_i = f_c(i) · A_i · s_scn · scale`` where ``A_i`` is the scenario's ``disturbance.amplitude``,
  ``s_scn`` its ``disturbance.scale``, ``scale`` the campaign's ``--scale``, and ``f_c(i)`` the
  certified fraction of the channel that component ``i`` acts on (X → surge, Y and N → heading,
  Z and M → depth) when :func:`auv_drake.synthesis.synthesize.synthesize` is importable, else 1
  (``--bound auto``, the default; ``--bound certified`` requires the synthesis, ``--bound
  scenario`` never uses it);
- bias ``b_i ~ U[−β B_i, β B_i]`` with ``β = bias_fraction`` (the "current bias" as a constant
  generalised force), amplitude ``a_i ~ U[0, (1 − β) B_i]``, so ``|τ_d,i(t)| ≤ B_i`` always:
  at ``--scale 1`` every sampled disturbance lies inside the certified bound;
- ``ω_i ~ U[frequency_rad_s]`` and ``φ_i ~ U[0, 2π)``.

The certified fractions come from the synthesis of the *design scenario*
(:func:`design_scenario`: the nominal scenario with ``δ_CD`` at the largest magnitude sampled),
which is also the synthesis handed to the tube controllers, so every run of a campaign uses the
same tube design while the true plant's ``δ_CD`` varies. Caveat: the certified fraction is a
fraction of the whole mismatch bound (disturbance plus model mismatch); scaling only the
disturbance amplitudes by it is an approximation of "inside the certified bound" that is exact
when the fraction is 1 (surge and depth on REMUS) and slightly optimistic below 1.

The scenario's own current is turned about the vertical by ``~ U[±current_rotation_deg]``
(default ±180°: from any direction, at the scenario's speed, which is the speed the design covers,
:func:`auv_drake.scenario.design_current_speed`). Optionally an earth-frame current offset (each
horizontal component ``~ U[±current_m_s · scale]``, vertical zero) is added to it. It acts through
the relative velocity and lies outside the certificate; off by default (``current_m_s = 0``).

Not scaled by ``--scale`` (model and initial-condition uncertainty, not disturbance):
``δ_CD ~ U[delta_cd]`` (default ``[−0.3, 0.3]``) and initial pose offsets added to the scenario's
initial pose: position ``~ U[±position_offset_m]`` per axis, pitch ``~ U[±pitch_offset_deg]``,
yaw ``~ U[±yaw_offset_deg]``.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from auv_drake.config import ConfigError
from auv_drake.scenario import Scenario

__all__ = [
    "COMPONENT_CHANNELS",
    "SamplingBounds",
    "RunParameters",
    "disturbance_budget",
    "certified_fractions",
    "design_scenario",
    "design_synthesis",
    "sample_run",
]

#: The channel (``docs/design.md`` §4) each generalised-force component (X, Y, Z, M, N) acts on.
COMPONENT_CHANNELS: tuple[str, ...] = ("surge", "heading", "depth", "depth", "heading")

# Layout of the unit-uniform draws of one run; fixed, so adding fields at the end keeps old draws.
_N_UNIFORM = 5 * 4 + 3 + 1 + 5 + 1


@dataclass(frozen=True)
class SamplingBounds:
    """Ranges of the per-run random parameters (see the module docstring).

    Parameters
    ----------
    frequency_rad_s
        ``(low, high)`` of the disturbance angular frequency per component.
    bias_fraction
        ``β``: the share of each component's budget given to a constant bias (the rest to the
        sinusoid), in ``[0, 1]``.
    current_m_s
        Half-width of each horizontal earth-frame current component at ``--scale 1`` (0 = none).
    current_rotation_deg
        Half-width of the turn of the scenario's own current about the vertical (degrees).
    delta_cd
        ``(low, high)`` of the true plant's hydrodynamic uncertainty ``δ_CD``.
    position_offset_m, pitch_offset_deg, yaw_offset_deg
        Half-widths of the initial pose offsets.
    """

    frequency_rad_s: tuple[float, float] = (0.5, 1.5)
    bias_fraction: float = 0.2
    current_m_s: float = 0.0
    delta_cd: tuple[float, float] = (-0.3, 0.3)
    position_offset_m: float = 0.3
    pitch_offset_deg: float = 1.0
    yaw_offset_deg: float = 3.0
    current_rotation_deg: float = 180.0

    def __post_init__(self) -> None:
        for name in ("frequency_rad_s", "delta_cd"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ConfigError(f"sampling.{name}: need finite low <= high, got ({low}, {high})")
        if self.frequency_rad_s[0] < 0:
            raise ConfigError(f"sampling.frequency_rad_s: must be non-negative, got {self.frequency_rad_s}")
        if not -0.9 < self.delta_cd[0] <= self.delta_cd[1] < 10.0:
            raise ConfigError(f"sampling.delta_cd: must lie in (-0.9, 10), got {self.delta_cd}")
        if not 0.0 <= self.bias_fraction <= 1.0:
            raise ConfigError(f"sampling.bias_fraction: must lie in [0, 1], got {self.bias_fraction}")
        for name in ("current_m_s", "position_offset_m", "pitch_offset_deg", "yaw_offset_deg",
                     "current_rotation_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"sampling.{name}: must be finite and non-negative, got {value}")

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-ready)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class RunParameters:
    """The sampled parameters of one run (SI units except the degrees named so)."""

    run_id: int
    amplitude: tuple[float, ...]
    angular_frequency_rad_s: tuple[float, ...]
    phase_rad: tuple[float, ...]
    bias: tuple[float, ...]
    current_velocity_m_s: tuple[float, ...]
    delta_cd: float
    position_offset_m: tuple[float, ...]
    pitch_offset_deg: float
    yaw_offset_deg: float
    current_rotation_deg: float = 0.0

    def columns(self) -> dict[str, float]:
        """Flat table columns (``disturbance_amplitude_0`` … ``initial_offset_yaw_deg``)."""
        out: dict[str, float] = {}
        for name, values in (
            ("disturbance_amplitude", self.amplitude),
            ("disturbance_frequency_rad_s", self.angular_frequency_rad_s),
            ("disturbance_phase_rad", self.phase_rad),
            ("disturbance_bias", self.bias),
            ("current_velocity_m_s", self.current_velocity_m_s),
        ):
            out.update({f"{name}_{i}": float(v) for i, v in enumerate(values)})
        out["delta_cd"] = float(self.delta_cd)
        out.update({f"initial_offset_{a}_m": float(v) for a, v in zip("xyz", self.position_offset_m)})
        out["initial_offset_pitch_deg"] = float(self.pitch_offset_deg)
        out["initial_offset_yaw_deg"] = float(self.yaw_offset_deg)
        out["current_rotation_deg"] = float(self.current_rotation_deg)
        return out

    def scenario_overrides(self, scenario: Scenario) -> dict[str, Any]:
        """Top-level section overrides (plain data) that apply this run to ``scenario``."""
        initial = scenario.initial
        turn = np.deg2rad(self.current_rotation_deg)
        north, east, down = (float(c) for c in scenario.disturbance.current_velocity_m_s)  # NED
        own = (math.cos(turn) * north - math.sin(turn) * east, math.sin(turn) * north + math.cos(turn) * east, down)
        return {
            "vehicle": {"delta_cd": float(self.delta_cd)},
            "disturbance": {
                "amplitude": list(self.amplitude),
                "angular_frequency_rad_s": list(self.angular_frequency_rad_s),
                "phase_rad": list(self.phase_rad),
                "bias": list(self.bias),
                "scale": 1.0,  # the budget already carries the scenario's scale and --scale
                "current_velocity_m_s": [c + d for c, d in zip(own, self.current_velocity_m_s)],
            },
            "initial": {
                "position_m": [p + d for p, d in zip(initial.position_m, self.position_offset_m)],
                "pitch_deg": initial.pitch_deg + self.pitch_offset_deg,
                "yaw_deg": initial.yaw_deg + self.yaw_offset_deg,
            },
        }


def design_scenario(scenario: Scenario, bounds: SamplingBounds) -> Scenario:
    """The scenario the tube controllers are designed for: the nominal one with ``δ_CD`` set to the
    largest magnitude the campaign samples (the synthesis uses ``|δ_CD|`` as the uncertainty bound)."""
    worst = max(abs(bounds.delta_cd[0]), abs(bounds.delta_cd[1]), abs(scenario.vehicle.delta_cd))
    return scenario.replace(vehicle=dataclasses.replace(scenario.vehicle, delta_cd=worst))


def design_synthesis(scenario: Scenario, bounds: SamplingBounds, bound: str = "auto") -> Any | None:
    """The offline synthesis of :func:`design_scenario`, or ``None`` for the plain budget.

    Parameters
    ----------
    scenario
        The nominal scenario.
    bounds
        The sampling ranges (their ``δ_CD`` range sets the design uncertainty).
    bound
        ``"auto"``: synthesise when :mod:`auv_drake.synthesis.synthesize` can be imported, else
        ``None``; ``"certified"``: the synthesis is required; ``"scenario"``: ``None``.

    Raises
    ------
    ConfigError
        ``bound="certified"`` without the synthesis module. Errors of the synthesis itself
        propagate (the CLI maps ``SynthesisError`` to exit code 2).
    """
    if bound == "scenario":
        return None
    try:
        from auv_drake.synthesis.synthesize import synthesize
    except ImportError:
        if bound == "certified":
            raise ConfigError("--bound certified: auv_drake.synthesis.synthesize is not available") from None
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the certified-fraction warnings; the fractions are recorded
        return synthesize(design_scenario(scenario, bounds))


def certified_fractions(tubes: Any | None) -> dict[str, float] | None:
    """Per-channel ``certified_fraction`` of a ``TubeSynthesis`` (``None`` stays ``None``)."""
    if tubes is None:
        return None
    return tubes.certified_fractions()


def disturbance_budget(scenario: Scenario, scale: float, fractions: dict[str, float] | None = None) -> np.ndarray:
    """``B_i = f_c(i) · A_i · s_scn · scale`` per component (module docstring)."""
    amplitude = np.abs(np.asarray(scenario.disturbance.amplitude, float)) * scenario.disturbance.scale
    factor = np.ones(5) if fractions is None else np.array([fractions[c] for c in COMPONENT_CHANNELS])
    return factor * amplitude * float(scale)


def sample_run(seed: int, run_id: int, budget: np.ndarray, bounds: SamplingBounds, scale: float) -> RunParameters:
    """Draw the parameters of run ``run_id`` (deterministic in ``(seed, run_id)``).

    Parameters
    ----------
    seed
        The campaign seed.
    run_id
        Index of the run, ``0 … runs−1``.
    budget
        :func:`disturbance_budget` (already multiplied by ``scale``).
    bounds
        The ranges.
    scale
        ``--scale``; scales the optional earth-frame current (the budget carries it already).
    """
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(run_id),)))
    u = rng.random(_N_UNIFORM)
    amp_u, freq_u, phase_u, bias_u = (u[5 * k : 5 * k + 5] for k in range(4))
    current_u, delta_u, pose_u = u[20:23], u[23], u[24:29]
    budget = np.asarray(budget, float)
    beta = bounds.bias_fraction
    f_lo, f_hi = bounds.frequency_rad_s
    d_lo, d_hi = bounds.delta_cd

    def sym(x: np.ndarray | float, half: float) -> np.ndarray:
        return (2.0 * np.asarray(x) - 1.0) * half

    current = sym(current_u, bounds.current_m_s * scale)
    current[2] = 0.0
    return RunParameters(
        run_id=int(run_id),
        amplitude=tuple(float(v) for v in amp_u * (1.0 - beta) * budget),
        angular_frequency_rad_s=tuple(float(v) for v in f_lo + freq_u * (f_hi - f_lo)),
        phase_rad=tuple(float(v) for v in phase_u * 2.0 * np.pi),
        bias=tuple(float(v) for v in sym(bias_u, 1.0) * beta * budget),
        current_velocity_m_s=tuple(float(v) for v in current),
        delta_cd=float(d_lo + delta_u * (d_hi - d_lo)),
        position_offset_m=tuple(float(v) for v in sym(pose_u[:3], bounds.position_offset_m)),
        pitch_offset_deg=float(sym(pose_u[3], bounds.pitch_offset_deg)),
        yaw_offset_deg=float(sym(pose_u[4], bounds.yaw_offset_deg)),
        current_rotation_deg=float(sym(u[29], bounds.current_rotation_deg)),
    )
