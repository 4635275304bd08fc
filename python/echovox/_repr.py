"""Short reprs for result and container classes: arrays as their shape and dtype (a few values
when small), never their whole contents."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["summary", "summarised"]


def _value(v) -> str:
    if isinstance(v, np.ndarray):
        if v.size <= 4 and v.ndim <= 1:
            return np.array2string(v, precision=4, separator=", ")
        return f"array({' x '.join(map(str, v.shape))}, {v.dtype})"
    if isinstance(v, (list, tuple)) and len(v) > 6:
        return f"{type(v).__name__}(len {len(v)})"
    if isinstance(v, dict) and (len(v) > 6 or any(isinstance(x, np.ndarray) for x in v.values())):
        return (
            "{"
            + ", ".join(f"{k!r}: {_value(x)}" for k, x in list(v.items())[:6])
            + (", ..." if len(v) > 6 else "")
            + "}"
        )
    if isinstance(v, float):
        return f"{v:.6g}"
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


#: the longest repr: fields past it are left out (", ...")
MAX_REPR = 399


def summary(obj, fields) -> str:
    """``Name(field=value, ...)`` with each value summarised, at most :data:`MAX_REPR`
    characters (the fields that do not fit are left out as ``...``)."""
    head = f"{type(obj).__name__}("
    parts = [f"{f}={_value(getattr(obj, f, None))}" for f in fields]
    text = head + ", ".join(parts) + ")"
    while len(text) > MAX_REPR and parts:
        parts.pop()
        text = head + ", ".join(parts + ["..."]) + ")"
    return text if len(text) <= MAX_REPR else text[: MAX_REPR - 4] + "...)"


def summarised(cls):
    """Class decorator: a dataclass (or a named tuple, or a class with ``__slots__``) gets a
    summarising repr."""
    if dataclasses.is_dataclass(cls):
        names = [f.name for f in dataclasses.fields(cls) if f.repr]
    elif hasattr(cls, "_fields"):
        names = list(cls._fields)
    else:
        names = [s for s in getattr(cls, "__slots__", ()) if not s.startswith("_")]

    def __repr__(self) -> str:
        return summary(self, names)

    cls.__repr__ = __repr__
    return cls
