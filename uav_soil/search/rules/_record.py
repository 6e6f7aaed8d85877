"""Named records: the state and constants of a decision rule, declared once.

A rule's step function reads and writes its records by field name (``st.wp += 1``). The
compiled campaign loop hands it numba records (an element of a one-record numpy structured
array, updated in place); the plain path hands it plain Python objects with the same fields
(``__slots__``: a typo is an error, and a field read is a Python attribute read, not a numpy
scalar's). Both are made here from one field list, with the same values: a float field is
a Python float in one and a float64 in the other, the same IEEE number.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["Record"]

Field = tuple[str, Any] | tuple[str, Any, int]
"""(name, numpy scalar type) or (name, numpy scalar type, length) for a fixed-size table."""


class Record:
    """A record type: its numpy dtype (compiled) and its plain class (interpreted)."""

    __slots__ = ("_cls", "_kinds", "dtype", "name")

    def __init__(self, name: str, fields: Sequence[Field]) -> None:
        self.name = name
        spec: list[tuple[Any, ...]] = []
        kinds: dict[str, tuple[type, int]] = {}
        for f in fields:
            fname, ftype = f[0], np.dtype(f[1])
            length = f[2] if len(f) == 3 else 0
            spec.append((fname, ftype, (length,)) if length else (fname, ftype))
            py = bool if ftype == np.bool_ else int if ftype.kind in "iu" else float
            kinds[fname] = (py, length)
        self.dtype = np.dtype(spec, align=True)  # aligned fields: plain loads in compiled code
        self._kinds = kinds
        self._cls = type(name, (), {"__slots__": tuple(kinds), "__repr__": _repr})

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(self._kinds)

    def array(self, **values: Any) -> np.ndarray:
        """One record as a numpy structured array of length 1 (compiled code takes ``[0]``);
        fields not given are zero."""
        a = np.zeros(1, self.dtype)
        for k, v in values.items():
            if k not in self._kinds:
                raise KeyError(f"{self.name} has no field {k!r}")
            a[0][k] = v
        return a

    def plain(self, **values: Any) -> Any:
        """The same record as a plain Python object; fields not given are zero."""
        obj = self._cls()
        for k, (py, length) in self._kinds.items():
            v = values.pop(k, None)
            if length:
                seq = (0,) * length if v is None else tuple(v)
                if len(seq) != length:
                    raise ValueError(f"{self.name}.{k} needs {length} values, got {len(seq)}")
                setattr(obj, k, tuple(py(x) for x in seq))
            else:
                setattr(obj, k, py(0 if v is None else v))
        if values:
            raise KeyError(f"{self.name} has no field(s) {', '.join(values)}")
        return obj


def _repr(self: Any) -> str:
    body = ", ".join(f"{k}={getattr(self, k)!r}" for k in type(self).__slots__)
    return f"{type(self).__name__}({body})"
