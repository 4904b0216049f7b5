"""Durable, atomic storage of campaign rows: one Parquet part file per finished row, consolidated.

Layout of a campaign folder ``DIR``::

    DIR/campaign.json          what the rows were sampled from (seed, scenario, duration, bounds ...)
    DIR/parts/<run_id>-<controller>-s<scale>.parquet   one finished row each (the source of truth)
    DIR/runs.parquet           all rows, one per (run_id, controller, scale), sorted
    DIR/summary.md, DIR/summary.png

Every file is written to a temporary name in the same folder and moved into place with
:func:`os.replace`, so a reader (or a resumed campaign) sees either the old or the new complete
file, never a torn one. Part files are written by the client process as results arrive; an
interrupted campaign loses at most the runs in flight. ``runs.parquet`` is rewritten from the
in-memory rows every few rows and at the end; on start it is rebuilt from the part files, so a
stale or missing ``runs.parquet`` after a crash is harmless.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from auv_drake.analysis.json_io import json_text
from auv_drake.config import ConfigError

__all__ = [
    "KEY_COLUMNS",
    "RowStore",
    "atomic_write_bytes",
    "part_name",
    "row_key",
]

#: A row is identified by these columns; the table holds each key exactly once.
KEY_COLUMNS = ("run_id", "controller", "scale")

# Leading columns of runs.parquet, in this order; the rest follow sorted.
_LEADING = (
    "run_id",
    "seed",
    "controller",
    "scale",
    "status",
    "failure_kind",
    "error",
    "scenario",
)


def row_key(row: Mapping[str, Any]) -> tuple[int, str, float]:
    """``(run_id, controller, scale)`` of a row."""
    return int(row["run_id"]), str(row["controller"]), float(row["scale"])


def part_name(key: tuple[int, str, float]) -> str:
    """File name of a row's part file (``12-rtmpc-s2.parquet``)."""
    run_id, controller, scale = key
    return f"{run_id}-{controller}-s{scale:.12g}.parquet"


def atomic_write_bytes(path: Path, write: Any) -> None:
    """Call ``write(tmp_path)`` then move the result onto ``path`` atomically.

    Parameters
    ----------
    path
        Destination.
    write
        Callable taking the temporary path to write.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(handle)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _normalise(frame: pd.DataFrame) -> pd.DataFrame:
    """Give object columns one Parquet type: booleans (nullable), strings, or numbers."""
    for name in frame.columns:
        column = frame[name]
        if column.dtype != object:
            continue
        values = column.dropna()
        if len(values) and all(isinstance(v, bool) for v in values):
            frame[name] = column.astype("boolean")
        elif all(isinstance(v, str) for v in values):
            frame[name] = column.astype("string")
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            frame[name] = pd.to_numeric(column, errors="coerce")
        else:
            frame[name] = column.map(lambda v: None if pd.isna(v) else str(v)).astype("string")
    return frame


def _frame(rows: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    frame = pd.DataFrame(list(rows))
    if frame.empty:
        return pd.DataFrame({c: pd.Series(dtype="object") for c in _LEADING})
    frame = _normalise(frame)
    leading = [c for c in _LEADING if c in frame.columns]
    rest = sorted(c for c in frame.columns if c not in leading)
    frame = frame[leading + rest]
    return frame.sort_values(list(KEY_COLUMNS), kind="stable").reset_index(drop=True)


class RowStore:
    """The rows of one campaign folder, kept in memory and on disk.

    Parameters
    ----------
    out
        The campaign folder (created).
    """

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.parts = self.out / "parts"
        try:
            self.parts.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ConfigError(f"--out {self.out}: cannot create the campaign folder ({error.strerror})") from None
        for stale in self.parts.glob(".*.tmp"):  # from a write interrupted before os.replace
            stale.unlink(missing_ok=True)
        self.rows: dict[tuple[int, str, float], dict[str, Any]] = {}
        for part in sorted(self.parts.glob("*.parquet")):
            for row in pd.read_parquet(part).to_dict("records"):
                self.rows[row_key(row)] = row

    @property
    def table_path(self) -> Path:
        return self.out / "runs.parquet"

    def check_manifest(self, manifest: Mapping[str, Any]) -> None:
        """Write ``campaign.json``, or check that an existing one describes the same campaign.

        Raises
        ------
        ConfigError
            When ``--out`` already holds rows sampled from another seed, scenario, duration or
            bounds (resuming would mix incomparable rows).
        """
        path = self.out / "campaign.json"
        if path.exists():
            try:
                previous = json.loads(path.read_text())
            except (OSError, ValueError):
                previous = None
            if previous is not None:
                for name, value in manifest.items():
                    if json.dumps(previous.get(name), sort_keys=True) != json.dumps(value, sort_keys=True):
                        raise ConfigError(
                            f"--out {self.out}: holds a campaign with a different {name} "
                            f"({previous.get(name)!r} vs {value!r}); choose another --out"
                        )
                return
        text = json_text(dict(manifest), indent=2, sort_keys=True)
        atomic_write_bytes(path, lambda tmp: Path(tmp).write_text(text))

    def add(self, row: Mapping[str, Any]) -> None:
        """Record a finished row: its part file first (durable), then memory."""
        key = row_key(row)
        frame = _frame([row])
        atomic_write_bytes(self.parts / part_name(key), lambda tmp: frame.to_parquet(tmp, index=False))
        self.rows[key] = dict(row)

    def consolidate(self) -> pd.DataFrame:
        """Write ``runs.parquet`` (all rows, sorted by key) atomically and return it."""
        frame = _frame(self.rows.values())
        atomic_write_bytes(self.table_path, lambda tmp: frame.to_parquet(tmp, index=False))
        return frame
