"""The typed metrics record (:mod:`auv_drake.analysis.records`): ``to_json_dict`` gives back the
``metrics.json`` layout it was read from (same keys, same order) plus the ``flexible_*`` aliases."""

from __future__ import annotations

from auv_drake.analysis.records import RunMetrics, TriggerCounts, as_run_metrics

TRIGGER = {"startup_steps": 5, "rigid_steps": 10, "adaptive_steps": 7, "switches": 3, "switches_to_rigid": 1,
           "switches_to_adaptive": 2}
METRICS = {
    "controller": "atmpc", "duration_s": 10.0, "max_position_deviation_m": 0.3,
    "max_axis_deviation_m": {"x": 0.1, "y": 0.2, "z": 0.0},
    "tracking_phase": {"start_s": 10.0},  # a run that ends before the phase: only the start
    "breakdown_ms": {"lmpc": {"mean": 1.0}},  # an untyped controller entry
    "fallbacks": 0,
    "trigger": TRIGGER,
    "certificate": {"tube_steps": 17, "preconditions": {"speed_range": 0.5, "nominal_box": {"surge": 1.0},
                                                        "hold_error": None, "note": "n"}},
    "warnings": [],
}


def test_round_trip_keeps_the_layout_and_adds_the_flexible_aliases() -> None:
    record = RunMetrics.from_json_dict(METRICS)
    out = record.to_json_dict()
    assert list(out) == list(METRICS)
    expected = {**METRICS, "trigger": {**TRIGGER, "flexible_steps": 7, "switches_to_flexible": 2}}
    assert out == expected
    assert RunMetrics.from_json_dict(out).to_json_dict() == expected  # the aliases are not doubled


def test_attributes_read_the_sections() -> None:
    record = RunMetrics.from_json_dict(METRICS)
    assert isinstance(record.trigger, TriggerCounts)
    assert record.trigger.tube_steps == 17 and record.trigger.flexible_steps == 7
    assert record.max_axis_deviation_m.y == 0.2
    assert record.phase("tracking_phase").start_s == 10.0
    assert record.phase("tracking_phase").max_position_deviation_m is None
    assert record.phase("steady_phase").start_s is None  # missing section: an empty record
    assert record.certificate.preconditions.nominal_box.of("surge") == 1.0
    assert record.certificate.preconditions.nominal_box.of("depth") is None
    assert record.figure("max_position_deviation_m") == 0.3
    assert record.step_time_ms is None and record.extra["breakdown_ms"] == {"lmpc": {"mean": 1.0}}


def test_with_values_appends_a_new_key_and_as_run_metrics_keeps_order() -> None:
    record = RunMetrics.from_json_dict({"controller": "mpc"}).with_values(warnings=["w"])
    assert record.to_json_dict() == {"controller": "mpc", "warnings": ["w"]}
    runs = as_run_metrics({"b": {"controller": "b"}, "a": record})
    assert list(runs) == ["b", "a"] and runs["a"] is record
