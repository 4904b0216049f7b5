"""Typed loading of nested frozen dataclasses from YAML, with errors that name the field.

Drake's ``yaml_load_typed`` is the ecosystem's way of loading typed schemas; we use our own small
loader (same idea: a dataclass schema, unknown keys rejected) because the CLI contract asks for
one-line messages that name the offending field by its dotted path (``disturbance.amplitude[2]``),
plus checks that a schema can declare:

- ``field(metadata={"positive": True})``: the number (or every element) must be > 0;
- ``field(metadata={"nonnegative": True})``: ≥ 0;
- ``field(metadata={"choices": (...)})``: a string out of a fixed set;
- ``field(metadata={"length": n})``: a sequence of exactly ``n`` numbers;
- a class attribute ``ORDERED_PAIRS = (("low", "high"), ...)``: element-wise ``low ≤ high``.

Every number must be finite. Missing keys take the dataclass defaults.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

__all__ = ["ConfigError", "load_dataclass", "load_yaml_file", "dataclass_to_dict", "integer_flag", "number_flag"]

T = TypeVar("T")


class ConfigError(ValueError):
    """A scenario or configuration value is invalid; the message names the field."""


def load_yaml_file(path: Path) -> Any:
    """Read a YAML file, turning I/O and syntax errors into :class:`ConfigError`."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise ConfigError(f"scenario file not found: {path}") from None
    except OSError as error:
        raise ConfigError(f"cannot read {path}: {error.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ConfigError(f"{path}: not valid YAML{where}") from None


def _join(path: str, name: str | int) -> str:
    if isinstance(name, int):
        return f"{path}[{name}]"
    return f"{path}.{name}" if path else name


def _check_number(value: Any, path: str, want_int: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an integer" if want_int else "a number"
        raise ConfigError(f"{path}: expected {kind}, got {type(value).__name__} {value!r}")
    if want_int and not isinstance(value, int):
        if float(value).is_integer():
            value = int(value)
        else:
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{path}: must be finite, got {value!r}")
    return int(value) if want_int else float(value)


def _convert(value: Any, hint: Any, path: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return load_dataclass(hint, value, path)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, options[0], path)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if hint is int:
        return _check_number(value, path, want_int=True)
    if hint is float:
        return _check_number(value, path, want_int=False)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {type(value).__name__} {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__} {value!r}")
        args = typing.get_args(hint)
        item_hint = args[0]
        return tuple(_convert(v, item_hint, _join(path, i)) for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {type(value).__name__}")
        return {str(k): v for k, v in value.items()}
    raise TypeError(f"unsupported schema type {hint!r} at {path}")  # a bug in a schema, not input


def _check_metadata(value: Any, meta: typing.Mapping[str, Any], path: str) -> None:
    items = value if isinstance(value, tuple) else (value,)
    if "length" in meta and isinstance(value, tuple) and len(value) != meta["length"]:
        raise ConfigError(f"{path}: expected {meta['length']} values, got {len(value)}")
    for index, item in enumerate(items):
        where = _join(path, index) if isinstance(value, tuple) else path
        if meta.get("positive") and not item > 0:
            raise ConfigError(f"{where}: must be positive, got {item!r}")
        if meta.get("nonnegative") and not item >= 0:
            raise ConfigError(f"{where}: must be non-negative, got {item!r}")
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(f"{path}: must be one of {', '.join(meta['choices'])}; got {value!r}")


def load_dataclass(schema: type[T], data: Any, path: str = "") -> T:
    """Build a (nested) dataclass ``schema`` from plain YAML data, checking every field.

    Raises
    ------
    ConfigError
        On an unknown key, a wrong type, a non-finite number, or a failed declared check; the
        message starts with the dotted path of the field.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'scenario'}: expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(schema)}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(f"{_join(path, str(unknown[0]))}: unknown key (known: {', '.join(fields)})")
    hints = typing.get_type_hints(schema)
    values: dict[str, Any] = {}
    for name, spec in fields.items():
        if name not in data:
            continue
        where = _join(path, name)
        converted = _convert(data[name], hints[name], where)
        if converted is not None:
            _check_metadata(converted, spec.metadata, where)
        values[name] = converted
    instance = schema(**values)
    for low, high in getattr(schema, "ORDERED_PAIRS", ()):
        lows, highs = getattr(instance, low), getattr(instance, high)
        lows_t = lows if isinstance(lows, tuple) else (lows,)
        highs_t = highs if isinstance(highs, tuple) else (highs,)
        for index, (lo, hi) in enumerate(zip(lows_t, highs_t, strict=False)):
            if lo is not None and hi is not None and lo > hi:
                suffix = f"[{index}]" if isinstance(lows, tuple) else ""
                raise ConfigError(
                    f"{_join(path, low)}{suffix}: minimum {lo!r} is above its maximum "
                    f"{_join(path, high)}{suffix} = {hi!r}"
                )
    for name, spec in fields.items():  # defaults obey the same declared checks
        if name not in values:
            default = getattr(instance, name)
            if default is not None and not dataclasses.is_dataclass(default):
                _check_metadata(default, spec.metadata, _join(path, name))
    return instance


def dataclass_to_dict(instance: Any) -> Any:
    """Plain-data (JSON/YAML-ready) view of a nested dataclass."""
    if dataclasses.is_dataclass(instance):
        return {f.name: dataclass_to_dict(getattr(instance, f.name)) for f in dataclasses.fields(instance)}
    if isinstance(instance, tuple):
        return [dataclass_to_dict(v) for v in instance]
    return instance


def integer_flag(flag: str, text: object) -> int:
    """A command-line flag's text as an integer, or a :class:`ConfigError` naming the flag."""
    try:
        return int(str(text).strip())
    except ValueError:
        raise ConfigError(f"{flag}: expected an integer, got {text!r}") from None


def number_flag(flag: str, text: object) -> float:
    """A command-line flag's text as a finite number, or a :class:`ConfigError` naming the flag."""
    try:
        value = float(str(text).strip())
    except ValueError:
        raise ConfigError(f"{flag}: expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise ConfigError(f"{flag}: must be finite, got {text!r}")
    return value
