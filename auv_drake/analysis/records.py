"""The run metrics as typed, frozen records: :class:`RunMetrics` and its sections.

``metrics.json`` (:func:`auv_drake.metrics.compute_metrics`) is a public contract; these records are
how the package reads it back (``compare``, ``suite``, ``falsify``): attributes instead of string
paths. Every record parses a ``metrics.json``-shaped mapping (:meth:`Record.from_json_dict`, missing
keys read ``None``, so a partial or older file parses) and writes it back with
:meth:`Record.to_json_dict` in the same key order; keys a record does not type are kept as they are
(``extra``). The one addition to the file is the ``flexible_*`` aliases of the paper's
``adaptive_*`` trigger counts (:class:`TriggerCounts`, ``docs/metrics.md``).

Typed: the deviation figures (whole run, ``tracking_phase``, ``steady_phase``), ``path_following``,
``reference``, ``step_time_ms``, ``certified_fraction``, the three ``constraint_violations*`` counts,
``tube_containment``, ``trigger`` and ``certificate`` (``preconditions``, ``speed_cells``). Kept as
plain data: ``integral_deviation``, ``plant``, ``breakdown_ms``, ``faults``, the per-channel
failure counts, the controller's ``speed_cells``, ``certificate.measurement_error`` and
``nominal_max_abs``, ``certificate_binding`` and ``design``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

__all__ = [
    "Record",
    "AxisDeviation",
    "PhaseFigures",
    "PathFollowing",
    "ReferenceFigures",
    "TimingSummary",
    "ChannelFigures",
    "ViolationCounts",
    "TriggerCounts",
    "SpeedCellFigures",
    "Preconditions",
    "CertificateFigures",
    "RunMetrics",
    "as_run_metrics",
]

R = TypeVar("R", bound="Record")
_BOOKKEEPING = ("layout", "extra")


@dataclass(frozen=True, kw_only=True)
class Record:
    """Base of the metric records.

    ``layout`` is the key order of the mapping the record was read from (empty: the fields' order),
    ``extra`` the keys it does not type. ``SECTIONS`` names the fields holding a nested record,
    ``DERIVED`` the keys :meth:`to_json_dict` adds and :meth:`from_json_dict` skips.
    """

    layout: tuple[str, ...] = field(default=(), repr=False, compare=False)
    extra: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    SECTIONS: ClassVar[Mapping[str, type[Record]]] = {}
    DERIVED: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The typed keys, in the order ``metrics.json`` writes them."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.name not in _BOOKKEEPING)

    @classmethod
    def from_json_dict(cls: type[R], data: Mapping[str, Any] | R | None) -> R | None:
        """The record of a ``metrics.json``-shaped mapping (``None`` for ``None``; a record as it is)."""
        if data is None or isinstance(data, cls):
            return data
        typed = set(cls.names())
        values: dict[str, Any] = {}
        extra: dict[str, Any] = {}
        for key, value in data.items():
            if key in cls.DERIVED:
                continue
            if key not in typed:
                extra[key] = value
                continue
            section = cls.SECTIONS.get(key)
            values[key] = section.from_json_dict(value) if section and isinstance(value, Mapping) else value
        layout = tuple(k for k in data if k not in cls.DERIVED)
        return cls(**values, layout=layout, extra=extra)

    def to_json_dict(self) -> dict[str, Any]:
        """The mapping this record was read from (same keys, same order), with the derived keys."""
        out: dict[str, Any] = {}
        for key in self.layout or self.names():
            value = self.extra[key] if key in self.extra else getattr(self, key)
            out[key] = value.to_json_dict() if isinstance(value, Record) else value
        out.update(self.derived())
        return out

    def derived(self) -> dict[str, Any]:
        """The keys computed from the others (:attr:`DERIVED`)."""
        return {}

    def with_values(self: R, **values: Any) -> R:
        """A copy with ``values`` set; a key the record did not hold is appended to its layout."""
        layout = self.layout or self.names()
        added = tuple(k for k in values if k not in layout)
        return dataclasses.replace(self, **values, layout=layout + added)


@dataclass(frozen=True, kw_only=True)
class AxisDeviation(Record):
    """Largest ``|e|`` per position axis (m)."""

    x: float | None = None
    y: float | None = None
    z: float | None = None


@dataclass(frozen=True, kw_only=True)
class PhaseFigures(Record):
    """``tracking_phase`` / ``steady_phase``: the Table 5 figures over ``t ≥ start_s`` (the figures
    ``None`` when the run ends before the phase)."""

    start_s: float | None = None
    max_position_deviation_m: float | None = None
    max_position_deviation_time_s: float | None = None
    max_axis_deviation_m: AxisDeviation | None = None
    max_pitch_deviation_deg: float | None = None
    max_yaw_deviation_deg: float | None = None
    max_course_deviation_deg: float | None = None

    SECTIONS: ClassVar[Mapping[str, type[Record]]] = {"max_axis_deviation_m": AxisDeviation}


@dataclass(frozen=True, kw_only=True)
class PathFollowing(Record):
    """``path_following`` (definitions in ``docs/metrics.md``)."""

    acquisition_threshold_m: float | None = None
    acquisition_time_s: float | None = None
    steady_start_s: float | None = None
    cross_track_max_after_acquisition_m: float | None = None
    cross_track_steady_max_m: float | None = None
    cross_track_steady_rms_m: float | None = None
    along_track_lag_steady_max_m: float | None = None
    along_track_lag_final_m: float | None = None
    along_track_lag_at_tracking_start_m: float | None = None
    lost_path: bool | None = None


@dataclass(frozen=True, kw_only=True)
class ReferenceFigures(Record):
    """``reference``: what the reference asks of the vehicle."""

    max_yaw_rate_rad_s: float | None = None
    max_pitch_rate_rad_s: float | None = None
    min_surge_speed_m_s: float | None = None
    max_surge_speed_m_s: float | None = None


@dataclass(frozen=True, kw_only=True)
class TimingSummary(Record):
    """``step_time_ms``: controller time per control step (ms)."""

    mean: float | None = None
    median: float | None = None
    p99: float | None = None
    max: float | None = None


@dataclass(frozen=True, kw_only=True)
class ChannelFigures(Record):
    """One figure per channel: ``tube_containment``, ``certified_fraction``, ``nominal_box``, …"""

    surge: Any = None
    heading: Any = None
    depth: Any = None

    def of(self, channel: str) -> Any:
        """The figure of ``channel`` (``surge``, ``heading`` or ``depth``)."""
        return getattr(self, channel)

    def values(self) -> tuple[Any, ...]:
        return (self.surge, self.heading, self.depth)


@dataclass(frozen=True, kw_only=True)
class ViolationCounts(Record):
    """``constraint_violations*``: steps violating the state box, the input and the rate limits."""

    state: int | None = None
    input: int | None = None
    rate: int | None = None

    def any_structural(self) -> bool:
        """Whether input or rate violations were counted."""
        return bool(self.input or self.rate)


@dataclass(frozen=True, kw_only=True)
class TriggerCounts(Record):
    """``trigger``: steps per applied mode and the switches between rigid and adaptive.

    The paper's name for mode 2 is *adaptive*; the code calls that tube *flexible*
    (:mod:`auv_drake.bench.flexible_nlp`). The file keeps ``adaptive_steps`` and
    ``switches_to_adaptive`` and adds ``flexible_steps`` and ``switches_to_flexible`` with the
    same values (``docs/metrics.md``).
    """

    startup_steps: int | None = None
    rigid_steps: int | None = None
    adaptive_steps: int | None = None
    switches: int | None = None
    switches_to_rigid: int | None = None
    switches_to_adaptive: int | None = None

    DERIVED: ClassVar[tuple[str, ...]] = ("flexible_steps", "switches_to_flexible")

    @property
    def flexible_steps(self) -> int | None:
        return self.adaptive_steps

    @property
    def switches_to_flexible(self) -> int | None:
        return self.switches_to_adaptive

    @property
    def tube_steps(self) -> int:
        """Rigid plus adaptive steps (missing counts as 0)."""
        return (self.rigid_steps or 0) + (self.adaptive_steps or 0)

    def derived(self) -> dict[str, Any]:
        return {"flexible_steps": self.flexible_steps, "switches_to_flexible": self.switches_to_flexible}


@dataclass(frozen=True, kw_only=True)
class SpeedCellFigures(Record):
    """``certificate.speed_cells``: the cells' ranges, tube steps per cell, switches between them."""

    speed_ranges_m_s: list[list[float]] | None = None
    tube_steps: list[int] | None = None
    switches: int | None = None


@dataclass(frozen=True, kw_only=True)
class Preconditions(Record):
    """``certificate.preconditions``: fraction of tube-mode steps on which each held."""

    speed_range: float | None = None
    nominal_box: ChannelFigures | None = None
    nominal_input: ChannelFigures | None = None
    current_error: float | None = None
    model: bool | None = None
    model_note: str | None = None
    hold_error: float | None = None
    measurement_error: float | None = None
    note: str | None = None

    SECTIONS: ClassVar[Mapping[str, type[Record]]] = {"nominal_box": ChannelFigures, "nominal_input": ChannelFigures}


@dataclass(frozen=True, kw_only=True)
class CertificateFigures(Record):
    """``certificate``: how often the preconditions of the tube certificate held."""

    tube_steps: int | None = None
    speed_range_m_s: list[float] | None = None
    speed_cells: SpeedCellFigures | None = None
    current_error_bound_m_s: list[float] | None = None
    current_error_max_m_s: list[float] | None = None
    preconditions: Preconditions | None = None
    measurement_error: Mapping[str, Any] | None = None
    nominal_max_abs: Mapping[str, Any] | None = None

    SECTIONS: ClassVar[Mapping[str, type[Record]]] = {"speed_cells": SpeedCellFigures,
                                                       "preconditions": Preconditions}

    def nominal_peak(self, channel: str, item: str) -> Any:
        """``nominal_max_abs[channel][item]`` (``None`` where missing)."""
        entry = (self.nominal_max_abs or {}).get(channel)
        return None if entry is None else entry.get(item)


@dataclass(frozen=True, kw_only=True)
class RunMetrics(Record):
    """One run's ``metrics.json``.

    The whole-run deviation figures sit at the top level of the file, as today; the controller's
    entries (``step_time_ms``, ``qp_failures``, ``fallbacks``, ``rigid_retries``, ``input_rows_relaxed``,
    ``certified_fraction``) and the constraint entries are present only for the controllers that
    provide them (``None`` here).
    """

    controller: str | None = None
    scenario: str | None = None
    duration_s: float | None = None
    disturbance_scale: float | None = None
    delta_cd: float | None = None
    max_position_deviation_m: float | None = None
    max_position_deviation_time_s: float | None = None
    max_axis_deviation_m: AxisDeviation | None = None
    max_pitch_deviation_deg: float | None = None
    max_yaw_deviation_deg: float | None = None
    max_course_deviation_deg: float | None = None
    position_deviation_growth: float | None = None
    integral_deviation: Mapping[str, float] | None = None
    wall_time_s: float | None = None
    realtime_factor: float | None = None
    tracking_phase: PhaseFigures | None = None
    steady_phase: PhaseFigures | None = None
    path_following: PathFollowing | None = None
    reference: ReferenceFigures | None = None
    final_state: list[float] | None = None
    diverged: bool | None = None
    plant: Mapping[str, Any] | None = None
    step_time_ms: TimingSummary | None = None
    qp_failures: int | None = None
    fallbacks: int | None = None
    rigid_retries: int | None = None
    input_rows_relaxed: int | None = None
    certified_fraction: ChannelFigures | None = None
    constraint_violations: ViolationCounts | None = None
    constraint_violations_all_steps: ViolationCounts | None = None
    initial_state_in_box: bool | None = None
    box_entry_time_s: float | None = None
    constraint_violations_after_box_entry: ViolationCounts | None = None
    controlled_steps: int | None = None
    tube_containment: ChannelFigures | None = None
    trigger: TriggerCounts | None = None
    certificate: CertificateFigures | None = None
    certificate_binding: Mapping[str, Any] | None = None
    design: Mapping[str, Any] | None = None
    warnings: list[str] | None = None

    SECTIONS: ClassVar[Mapping[str, type[Record]]] = {
        "max_axis_deviation_m": AxisDeviation,
        "tracking_phase": PhaseFigures,
        "steady_phase": PhaseFigures,
        "path_following": PathFollowing,
        "reference": ReferenceFigures,
        "step_time_ms": TimingSummary,
        "certified_fraction": ChannelFigures,
        "constraint_violations": ViolationCounts,
        "constraint_violations_all_steps": ViolationCounts,
        "constraint_violations_after_box_entry": ViolationCounts,
        "tube_containment": ChannelFigures,
        "trigger": TriggerCounts,
        "certificate": CertificateFigures,
    }

    def phase(self, name: str) -> PhaseFigures:
        """``tracking_phase`` or ``steady_phase`` (an empty record where missing)."""
        return getattr(self, name) or PhaseFigures()

    def figure(self, key: str, phase: str | None = None) -> Any:
        """The deviation figure ``key`` of ``phase`` (``tracking_phase``, ``steady_phase``), or of the
        whole run for ``None``."""
        return getattr(self if phase is None else self.phase(phase), key)


def as_run_metrics(metrics: Mapping[str, Mapping[str, Any] | RunMetrics]) -> dict[str, RunMetrics]:
    """``metrics.json`` per controller (mappings or records) as records, in the same order."""
    return {name: RunMetrics.from_json_dict(m) or RunMetrics() for name, m in metrics.items()}
