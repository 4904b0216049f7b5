"""Named layout of a flat memory vector (the Drake discrete state of a controller or estimator).

Every stepped object of :mod:`auv_drake.control` keeps its memory as one flat float vector
(``get_memory`` / ``set_memory`` / ``memory_size``), so that its Drake system holds it as one
discrete-state group. A :class:`MemoryLayout` names the parts of that vector once, in order, with
their shapes; the object packs its record with :meth:`~MemoryLayout.pack`, reads it back with
:meth:`~MemoryLayout.get` (a copy) or :meth:`~MemoryLayout.view` (in place), and tests and systems
address a part by name (:meth:`~MemoryLayout.slice`) instead of by offset::

    layout = MemoryLayout([("v_prev", 5), ("plan", (N + 1, 5)), ("initialised", ())])
    memory = layout.pack(v_prev=v, plan=plan, initialised=1.0)   # flat, layout.size numbers
    plan = layout.get(memory, "plan")                             # (N + 1, 5), a copy
    layout.set(memory, "v_prev", v_new)                           # in place

A shape is ``()`` (one number, read back as a ``float``), an ``int`` ``n`` (a vector) or a tuple
(an array stored row-major). The fields are contiguous in the order given and nothing else is
stored, so the flat vector is exactly the concatenation of the fields (``size`` = the sum of their
sizes).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

__all__ = ["MemoryLayout"]

Shape = int | tuple[int, ...]


class MemoryLayout:
    """The named, contiguous fields of a flat float vector.

    Parameters
    ----------
    fields
        ``(name, shape)`` pairs in storage order; ``shape`` is ``()``, an ``int`` or a tuple of
        ``int``. Names are unique.
    """

    def __init__(self, fields: Iterable[tuple[str, Shape]]) -> None:
        self._shapes: dict[str, tuple[int, ...]] = {}
        self._slices: dict[str, slice] = {}
        offset = 0
        for name, shape in fields:
            if name in self._shapes:
                raise ValueError(f"memory layout: field {name!r} given twice")
            shape = (int(shape),) if isinstance(shape, int | np.integer) else tuple(int(n) for n in shape)
            if any(n < 0 for n in shape):
                raise ValueError(f"memory layout: field {name!r} has a negative size {shape}")
            size = math.prod(shape)
            self._shapes[name] = shape
            self._slices[name] = slice(offset, offset + size)
            offset += size
        self._sizes = [part.stop - part.start for part in self._slices.values()]
        # how pack lays a value out: 0 one number, 1 a vector (as given), 2 an array (flattened)
        self._kinds = [(name, min(len(shape), 2)) for name, shape in self._shapes.items()]
        self.size = offset

    # ------------------------------------------------------------------ description
    @property
    def names(self) -> tuple[str, ...]:
        """The field names in storage order."""
        return tuple(self._shapes)

    def shape(self, name: str) -> tuple[int, ...]:
        """The shape of field ``name`` (``()`` for one number)."""
        return self._shapes[name]

    def slice(self, name: str) -> slice:
        """Where field ``name`` lies in the flat vector."""
        return self._slices[name]

    def zeros(self) -> np.ndarray:
        """A flat vector of zeros of :attr:`size`."""
        return np.zeros(self.size)

    def __contains__(self, name: object) -> bool:
        return name in self._shapes

    def __repr__(self) -> str:
        fields = ", ".join(f"{name}{list(shape)}" for name, shape in self._shapes.items())
        return f"MemoryLayout({fields}; size {self.size})"

    # ------------------------------------------------------------------ packing
    def pack(self, values: Mapping[str, object] | None = None, /, **fields: object) -> np.ndarray:
        """The flat vector of a record: every field, by name (a mapping and/or keywords).

        A one-number field takes a number; a vector field a sequence of its length; an array field
        an array of its shape (or anything of its number of entries, flattened row-major). The
        result is the concatenation of the fields as floats.
        """
        record = fields if values is None else {**values, **fields}
        parts: list = []
        try:
            for name, kind in self._kinds:
                value = record[name]
                parts.append((value,) if kind == 0 else value if kind == 1
                             else value.reshape(-1) if isinstance(value, np.ndarray) else np.ravel(value))
            sizes = list(map(len, parts))
        except (KeyError, TypeError):  # a field missing, or a number given for a vector field
            sizes = None
        if sizes != self._sizes or len(record) != len(self._kinds):
            self._raise_for(record)
        return np.concatenate(parts, dtype=float) if parts else np.zeros(0)

    def _raise_for(self, record: Mapping[str, object]) -> None:
        """The named error of a record that does not fit (:meth:`pack`)."""
        missing = [name for name in self._shapes if name not in record]
        unknown = [name for name in record if name not in self._shapes]
        if missing or unknown:
            raise ValueError(f"memory layout: missing fields {missing}, unknown fields {unknown}")
        for (name, kind), size in zip(self._kinds, self._sizes, strict=True):
            value = record[name]
            if np.size(value) != size:
                raise ValueError(f"memory layout: field {name!r} takes {size} numbers, got {np.size(value)}")
            if np.ndim(value) != kind:
                raise ValueError(f"memory layout: field {name!r} is {'a number' if kind == 0 else 'a vector'}, "
                                 f"got shape {np.shape(value)}")

    def check(self, memory: np.ndarray) -> np.ndarray:
        """``memory`` as a float array, checked to be one flat vector of :attr:`size`."""
        memory = np.asarray(memory, dtype=float)
        if memory.shape != (self.size,):
            raise ValueError(f"memory: expected {self.size} numbers, got shape {memory.shape}")
        return memory

    def view(self, memory: np.ndarray, name: str) -> np.ndarray:
        """Field ``name`` of ``memory`` in place (a view with the field's shape; writes go through)."""
        return memory[self._slices[name]].reshape(self._shapes[name])

    def get(self, memory: np.ndarray, name: str) -> np.ndarray | float:
        """A copy of field ``name``: a ``float`` for a one-number field, else an array of its shape."""
        part = memory[self._slices[name]]
        if not self._shapes[name]:
            return float(part[0])
        return part.reshape(self._shapes[name]).copy()

    def set(self, memory: np.ndarray, name: str, value: object) -> None:
        """Write ``value`` into field ``name`` of ``memory`` (in place): the field's number of
        entries, or one number for all of them."""
        part = self._slices[name]
        value = np.asarray(value, dtype=float).reshape(-1)
        if value.size not in (1, part.stop - part.start):
            raise ValueError(f"memory layout: field {name!r} takes {part.stop - part.start} numbers, got {value.size}")
        memory[part] = value

    def unpack(self, memory: np.ndarray) -> dict[str, np.ndarray | float]:
        """Every field of ``memory`` by name (copies, as :meth:`get`)."""
        memory = self.check(memory)
        return {name: self.get(memory, name) for name in self._shapes}
