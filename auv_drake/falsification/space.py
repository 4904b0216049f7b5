"""The falsifier's search space: exactly the realisations the offline design certifies (pure).

A search vector ``x ∈ [0, 1]^d`` maps to one scenario (:meth:`SearchSpace.scenario_for`). The
coordinates are read from the nominal scenario and its offline synthesis
(:class:`~auv_drake.synthesis.results.TubeSynthesis`, ``docs/design.md`` §8 and §11):

- **Disturbance** ``τ_d,i(t) = s a'_i sin(ω_i t + φ_i) + b'_i`` per row ``i ∈ (X, Y, Z, M, N)``,
  row ``i`` belonging to channel ``c(i)`` (X → surge; Y, N → heading; Z, M → depth). The certified
  amplitude of row ``i`` is ``β_c s |a_i|`` (``a`` the scenario's ``disturbance.amplitude``, ``s``
  its ``disturbance.scale``, ``β_c`` the certified fraction of the channel, the smallest over the
  speed cells, times ``min(1, synthesis.bound_scale)``). The certificate's disturbance set is
  ``{F ω : ω ∈ [−1, 1]^m}`` with ``F = ChannelTube.disturbance_columns``:

  - a channel certified with the ``direction`` structure (a ``tau_d`` column in
    ``disturbance_column_names``: heading and depth by default) covers its rows' periodic part
    only on the segment ``a_c ω₀``, ``|ω₀| ≤ 1``: one common waveform. The search therefore has
    ONE amplitude fraction ``ρ ∈ [0, 1]``, ONE frequency and ONE phase for the channel's rows,
    ``a'_rows = ρ β_c a_rows``. Independent phases, frequencies or amplitude ratios per row would
    leave that segment (they need the ``box`` structure, ``docs/design.md`` §11 item 4);
  - a ``box`` channel (and surge, one row) has, per row, its own fraction, frequency and phase.

  The bias ``b'_i ∈ [−β_c |b_i|, β_c |b_i|]``: the part of the ``tau_d`` bound the design gives the
  bias (``|a_i| s + |b_i|``, ``auv_drake.synthesis.mismatch.additive_bound``); zero width (left
  out) when the scenario has no bias, as ``paper``. Frequencies range over
  :attr:`SearchBounds.frequency_rad_s` (the certificate holds for any waveform within the set; the
  range is the falsifier's choice), phases over ``[0, 2π)``.
- **Current**: speed ``|V_c| ∈ [0, c̄]`` and horizontal direction (azimuth from north) with
  ``c̄`` the design current (:func:`auv_drake.scenario.design_current_speed`); the evaluated
  scenario keeps ``estimator.current_speed_max_m_s ≥ c̄`` so the estimate is held inside the same
  ball as in the design. Left out when ``c̄ = 0``.
- **Uncertainty** ``δ_CD ∈ [−δ̄, δ̄]``, ``δ̄ = |vehicle.delta_cd|`` of the scenario: the
  ``δ_CD ∈ {−δ̄, +δ̄}`` the LDI vertices and the ``δ h`` part of the bound use
  (``auv_drake.synthesis.mismatch``).
- **Release** (not certified: start-up runs before the tube engages): the scenario's initial
  position ± :attr:`SearchBounds.position_offset_m` per axis, pitch ±
  :attr:`SearchBounds.pitch_offset_deg`, yaw ± :attr:`SearchBounds.yaw_offset_deg`; defaults
  from the campaign's :class:`~auv_drake.campaign.sampling.SamplingBounds`.

Coordinates of zero width are fixed and listed in :meth:`SearchSpace.describe`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from auv_drake.campaign.sampling import COMPONENT_CHANNELS, SamplingBounds
from auv_drake.config import ConfigError
from auv_drake.scenario import Scenario, design_current_speed, design_uncertainty

__all__ = ["SearchBounds", "Coordinate", "WaveformGroup", "SearchSpace", "search_space", "ROW_NAMES"]

#: Generalised-force rows of ``τ_d``.
ROW_NAMES: tuple[str, ...] = ("X", "Y", "Z", "M", "N")
_CHANNEL_ROWS = {"surge": (0,), "heading": (1, 4), "depth": (2, 3)}

_SAMPLING = SamplingBounds()


@dataclass(frozen=True)
class SearchBounds:
    """The ranges the design does not fix: disturbance frequencies and the release box.

    Parameters
    ----------
    frequency_rad_s
        ``(low, high)`` angular frequency of every disturbance waveform (rad/s).
    position_offset_m, pitch_offset_deg, yaw_offset_deg
        Half-widths of the release box around the scenario's initial pose (defaults: the campaign's
        :class:`~auv_drake.campaign.sampling.SamplingBounds`).
    """

    frequency_rad_s: tuple[float, float] = (0.1, 2.0)
    position_offset_m: float = _SAMPLING.position_offset_m
    pitch_offset_deg: float = _SAMPLING.pitch_offset_deg
    yaw_offset_deg: float = _SAMPLING.yaw_offset_deg

    def __post_init__(self) -> None:
        low, high = self.frequency_rad_s
        if not (math.isfinite(low) and math.isfinite(high) and 0.0 <= low <= high):
            raise ConfigError(f"--frequency-range: need finite 0 <= low <= high, got ({low}, {high})")
        for flag, value in (("--position-offset", self.position_offset_m), ("--pitch-offset", self.pitch_offset_deg),
                            ("--yaw-offset", self.yaw_offset_deg)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"{flag}: must be finite and non-negative, got {value}")


@dataclass(frozen=True)
class Coordinate:
    """One searched coordinate: ``value = low + x (high − low)``, ``x ∈ [0, 1]``."""

    name: str
    low: float
    high: float
    unit: str
    note: str

    def value(self, x: float) -> float:
        return float(self.low + float(np.clip(x, 0.0, 1.0)) * (self.high - self.low))


@dataclass(frozen=True)
class WaveformGroup:
    """Rows of ``τ_d`` that share one searched waveform (one row, or a ``direction`` channel's rows)."""

    label: str
    channel: str
    rows: tuple[int, ...]
    structure: str  # "direction" or "box"
    certified_amplitude: tuple[float, ...]  # β s |a_i| per row (force units)


@dataclass(frozen=True)
class SearchSpace:
    """The admissible set of one design as a box ``[0, 1]^d`` (module docstring).

    Build it with :func:`search_space`; :meth:`scenario_for` maps a vector to the evaluated scenario.
    """

    scenario: Scenario
    coordinates: tuple[Coordinate, ...]
    groups: tuple[WaveformGroup, ...]
    certified_fractions: dict[str, float]
    bias_limit: tuple[float, ...]
    design_current_m_s: float
    delta_bar: float
    bounds: SearchBounds
    fixed: tuple[str, ...] = field(default=())

    @property
    def dimension(self) -> int:
        return len(self.coordinates)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.coordinates)

    def parameters(self, x: np.ndarray) -> dict[str, float]:
        """The physical value of every coordinate for the search vector ``x``."""
        x = np.asarray(x, dtype=float).ravel()
        if x.size != self.dimension:
            raise ValueError(f"search vector: expected {self.dimension} values, got {x.size}")
        return {c.name: c.value(v) for c, v in zip(self.coordinates, x)}

    def scenario_for(self, x: np.ndarray, name: str | None = None) -> Scenario:
        """The scenario evaluated at ``x`` (only the disturbance, ``δ_CD``, the current and the
        initial pose differ from the nominal one)."""
        p = self.parameters(x)
        base = self.scenario
        d = base.disturbance
        nominal_amplitude = np.asarray(d.amplitude, float)
        amplitude = np.zeros(5)
        frequency = np.asarray(d.angular_frequency_rad_s, float).copy()
        phase = np.asarray(d.phase_rad, float).copy()
        for group in self.groups:
            fraction = p.get(f"{group.label}.amplitude", 0.0)
            for i in group.rows:
                beta = self.certified_fractions[group.channel]
                amplitude[i] = fraction * beta * nominal_amplitude[i]
                frequency[i] = p.get(f"{group.label}.frequency_rad_s", float(self.bounds.frequency_rad_s[0]))
                phase[i] = p.get(f"{group.label}.phase_rad", phase[i])
        bias = np.array([p.get(f"bias.{ROW_NAMES[i]}", 0.0) for i in range(5)])
        current = np.zeros(3)
        if self.design_current_m_s > 0.0:
            speed = p.get("current.speed_m_s", 0.0)
            azimuth = np.deg2rad(p.get("current.azimuth_deg", 0.0))
            current = np.array([speed * np.cos(azimuth), speed * np.sin(azimuth), 0.0])
        disturbance = dataclasses.replace(
            d, amplitude=_floats(amplitude), angular_frequency_rad_s=_floats(frequency), phase_rad=_floats(phase),
            bias=_floats(bias), current_velocity_m_s=_floats(current), scale_to_certified=False)
        estimator = base.estimator
        if self.design_current_m_s > estimator.current_speed_max_m_s:
            estimator = dataclasses.replace(estimator, current_speed_max_m_s=float(self.design_current_m_s))
        vehicle = dataclasses.replace(base.vehicle, delta_cd=float(p.get("delta_cd", base.vehicle.delta_cd)))
        init = base.initial
        initial = dataclasses.replace(
            init,
            position_m=_floats(np.asarray(init.position_m, float)
                               + [p.get(f"initial.{a}_offset_m", 0.0) for a in "xyz"]),
            pitch_deg=float(init.pitch_deg + p.get("initial.pitch_offset_deg", 0.0)),
            yaw_deg=float(init.yaw_deg + p.get("initial.yaw_offset_deg", 0.0)),
        )
        return base.replace(name=name or f"{base.name}-falsified", vehicle=vehicle, disturbance=disturbance,
                            estimator=estimator, initial=initial)

    def describe(self) -> dict[str, Any]:
        """Plain-data description of the search space (written to ``evaluations.json``)."""
        return {
            "dimension": self.dimension,
            "coordinates": [dataclasses.asdict(c) for c in self.coordinates],
            "waveform_groups": [dataclasses.asdict(g) for g in self.groups],
            "certified_fractions": dict(self.certified_fractions),
            "bias_limit": list(self.bias_limit),
            "design_current_m_s": self.design_current_m_s,
            "delta_bar": self.delta_bar,
            "bounds": dataclasses.asdict(self.bounds),
            "fixed": list(self.fixed),
        }


def _floats(values: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values, float).ravel())


def _channel_structure(synthesis: Any, channel: str) -> str:
    """``direction`` when any tube the controller runs for ``channel`` certifies a ``tau_d`` column."""
    tubes = [synthesis.channel(channel)]
    tubes += [cell.channel(channel) for cell in getattr(synthesis, "speed_cells", ()) if channel != "surge"]
    names = [tuple(getattr(t, "disturbance_column_names", ())) for t in tubes]
    return "direction" if any(n and n[0] == "tau_d" for n in names) else "box"


def search_space(scenario: Scenario, synthesis: Any, bounds: SearchBounds | None = None) -> SearchSpace:
    """The admissible set of the design ``synthesis`` of ``scenario`` (module docstring).

    Parameters
    ----------
    scenario
        The nominal scenario (with ``disturbance.scale`` already resolved when it asks for
        ``scale_to_certified``: :func:`auv_drake.synthesis.certified_scenario.resolve_synthesis`).
    synthesis
        Its offline synthesis (``TubeSynthesis``).
    bounds
        Frequency range and release box.
    """
    bounds = bounds or SearchBounds()
    d = scenario.disturbance
    scale_cap = min(1.0, float(scenario.synthesis.bound_scale))
    fractions = {c: float(f) * scale_cap for c, f in synthesis.certified_fractions().items()}
    amplitude = np.abs(np.asarray(d.amplitude, float)) * float(d.scale)
    f_lo, f_hi = (float(v) for v in bounds.frequency_rad_s)
    coords: list[Coordinate] = []
    groups: list[WaveformGroup] = []
    fixed: list[str] = []
    for channel, rows in _CHANNEL_ROWS.items():
        structure = _channel_structure(synthesis, channel) if len(rows) > 1 else "box"
        beta = fractions[channel]
        row_sets = [rows] if structure == "direction" else [(r,) for r in rows]
        for rs in row_sets:
            label = channel if structure == "direction" else f"{channel}.{ROW_NAMES[rs[0]]}"
            certified = tuple(float(beta * amplitude[i]) for i in rs)
            if max(certified) <= 0.0:
                fixed.append(f"{label}: no disturbance (certified amplitude 0)")
                continue
            groups.append(WaveformGroup(label, channel, tuple(rs), structure, certified))
            rows_text = ", ".join(ROW_NAMES[i] for i in rs)
            amp_text = ", ".join(f"{a:.4g}" for a in certified)
            coords.append(Coordinate(f"{label}.amplitude", 0.0, 1.0, "fraction",
                                     f"rows {rows_text}: amplitude = fraction x certified ({amp_text}); "
                                     f"{structure} structure"))
            if f_hi > f_lo:
                coords.append(Coordinate(f"{label}.frequency_rad_s", f_lo, f_hi, "rad/s",
                                         f"rows {rows_text}: one angular frequency"))
            else:
                fixed.append(f"{label}.frequency_rad_s = {f_lo:g}")
            coords.append(Coordinate(f"{label}.phase_rad", 0.0, 2.0 * math.pi, "rad",
                                     f"rows {rows_text}: one phase"))
    bias = np.abs(np.asarray(d.bias, float))
    bias_limit = tuple(float(fractions[COMPONENT_CHANNELS[i]] * bias[i]) for i in range(5))
    for i, limit in enumerate(bias_limit):
        if limit > 0.0:
            coords.append(Coordinate(f"bias.{ROW_NAMES[i]}", -limit, limit, "N or N m",
                                     "constant bias within the bias part of the certified tau_d bound"))
    if not any(v > 0 for v in bias_limit):
        fixed.append("bias = 0 (the design gives the bias no part of the bound)")
    current = float(design_current_speed(scenario))
    if current > 0.0:
        coords.append(Coordinate("current.speed_m_s", 0.0, current, "m/s", "inside the design current"))
        coords.append(Coordinate("current.azimuth_deg", 0.0, 360.0, "deg", "horizontal direction, from north"))
    else:
        fixed.append("current = 0 (the design covers no current)")
    delta_bar = float(design_uncertainty(scenario))
    if delta_bar > 0.0:
        coords.append(Coordinate("delta_cd", -delta_bar, delta_bar, "-", "inside the design uncertainty"))
    else:
        fixed.append("delta_cd = 0 (the design covers no uncertainty)")
    for axis in "xyz":
        if bounds.position_offset_m > 0:
            coords.append(Coordinate(f"initial.{axis}_offset_m", -bounds.position_offset_m, bounds.position_offset_m,
                                     "m", "release box (start-up, not certified)"))
    for key, half in (("pitch", bounds.pitch_offset_deg), ("yaw", bounds.yaw_offset_deg)):
        if half > 0:
            coords.append(Coordinate(f"initial.{key}_offset_deg", -half, half, "deg",
                                     "release box (start-up, not certified)"))
    return SearchSpace(scenario, tuple(coords), tuple(groups), fractions, bias_limit, current, delta_bar, bounds,
                       tuple(fixed))
