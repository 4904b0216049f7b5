"""The one JSON writer of the package: every JSON file a command writes goes through :func:`write_json`.

:func:`json_ready` turns a value into plain JSON data:

- a record with a ``to_json_dict()`` method (:class:`auv_drake.analysis.records.RunMetrics`) → that dict,
- a dataclass instance → a dict of its fields,
- a mapping → a dict with string keys (insertion order kept), a list, tuple or NumPy array → a list,
- NumPy scalars → Python ``bool``/``int``/``float``, pandas' ``NA`` → ``null``,
- a non-finite float (``NaN``, ``±inf``) → ``null``: the files are strict JSON (``allow_nan=False``),
  so ``simulate`` and ``compare`` write the same ``metrics.json``.

Key order is the order of the data (no sorting) unless ``sort_keys`` is asked for.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["json_ready", "json_text", "write_json"]


def json_ready(value: Any, fallback: Callable[[Any], Any] | None = None) -> Any:
    """``value`` as plain JSON data (see the module docstring).

    Parameters
    ----------
    value
        Any nesting of the supported types.
    fallback
        Applied to a value of any other type (e.g. ``str``); without it such a value is left as it
        is, and :func:`json.dumps` raises on it.
    """
    to_json = getattr(value, "to_json_dict", None)
    if callable(to_json) and not isinstance(value, type):
        return json_ready(to_json(), fallback)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: json_ready(getattr(value, f.name), fallback) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): json_ready(v, fallback) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v, fallback) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist(), fallback)
    if value is None or isinstance(value, (str, bool)):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        return number if math.isfinite(number) else None
    if type(value).__name__ == "NAType":  # pandas.NA, without importing pandas
        return None
    return value if fallback is None else fallback(value)


def json_text(data: Any, indent: int | None = 2, sort_keys: bool = False,
              fallback: Callable[[Any], Any] | None = None) -> str:
    """The text :func:`write_json` writes: ``json_ready(data)`` as strict JSON and a final newline
    (none when ``indent`` is ``None``, the compact form)."""
    text = json.dumps(json_ready(data, fallback), indent=indent, sort_keys=sort_keys, allow_nan=False)
    return text if indent is None else text + "\n"


def write_json(path: str | Path, data: Any, indent: int | None = 2, sort_keys: bool = False,
               fallback: Callable[[Any], Any] | None = None) -> Path:
    """Write ``data`` to ``path`` (folders created) as :func:`json_text`; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json_text(data, indent, sort_keys, fallback))
    return path
