"""The one JSON writer (:mod:`auv_drake.analysis.json_io`): strict JSON, non-finite floats as
``null``, NumPy values and records converted, key order kept."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from auv_drake.analysis.json_io import json_ready, json_text, write_json
from auv_drake.analysis.records import TriggerCounts


@dataclasses.dataclass(frozen=True)
class _Point:
    x: float
    y: np.ndarray


def test_non_finite_numpy_and_records_become_plain_json(tmp_path) -> None:
    data = {"b": float("nan"), "a": np.float64(np.inf), "n": np.int64(3), "ok": np.bool_(True),
            "array": np.array([1.0, np.nan]), "point": _Point(1.5, np.arange(2)),
            "trigger": TriggerCounts(adaptive_steps=4), 7: (1, 2)}
    path = write_json(tmp_path / "sub" / "out.json", data)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text and text.endswith("}\n")
    loaded = json.loads(text)
    assert list(loaded) == ["b", "a", "n", "ok", "array", "point", "trigger", "7"]  # order kept
    assert loaded["b"] is None and loaded["a"] is None and loaded["n"] == 3 and loaded["ok"] is True
    assert loaded["array"] == [1.0, None] and loaded["point"] == {"x": 1.5, "y": [0, 1]}
    assert loaded["trigger"]["adaptive_steps"] == loaded["trigger"]["flexible_steps"] == 4
    assert loaded["7"] == [1, 2]


def test_indent_sort_and_fallback() -> None:
    assert json_text({"b": 1, "a": 2}, indent=None, sort_keys=True) == '{"a": 2, "b": 1}'
    assert json_text([1], indent=1) == "[\n 1\n]\n"
    assert json_ready({"when": object}, fallback=lambda v: "x") == {"when": "x"}
    with pytest.raises(TypeError):
        json_text({"when": object()})
