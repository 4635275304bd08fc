"""Plain numeric tables: pixel points and poses one per line, as calibration tools and trackers
export them (numbers separated by spaces, tabs, commas or semicolons; ``#`` starts a comment)."""

from __future__ import annotations

import re

import numpy as np

from .._checks import PathLike
from .errors import FormatError
from .text import read_text_lines

__all__ = ["read_table", "read_poses"]

_SPLIT = re.compile(r"[\s,;]+")


def read_table(path: PathLike, widths: tuple[int, ...]) -> np.ndarray:
    """The rows of a numeric text file, each with one of ``widths`` numbers (all rows the same);
    blank and comment lines are skipped. (N, width) float64. FormatError naming the file and
    line for text that is not a number, a row of another width or a non-finite value."""
    rows, width = [], None
    for k, line in enumerate(read_text_lines(path), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = [p for p in _SPLIT.split(text) if p]
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise FormatError(path, f"line {k}", f"expected numbers, got {text[:60]!r}") from None
        if width is None:
            if len(values) not in widths:
                raise FormatError(
                    path, f"line {k}", f"expected {' or '.join(map(str, widths))} numbers a line, got {len(values)}"
                )
            width = len(values)
        elif len(values) != width:
            raise FormatError(path, f"line {k}", f"expected {width} numbers like the lines before, got {len(values)}")
        if not all(np.isfinite(values)):
            raise FormatError(path, f"line {k}", "holds a non-finite number")
        rows.append(values)
    if not rows:
        raise FormatError(path, None, "holds no numbers")
    return np.array(rows, dtype=np.float64)


def read_poses(path: PathLike) -> np.ndarray:
    """(N, 4, 4) poses from a text file with one pose a line: 16 numbers (a 4x4 row by row) or
    12 (its top three rows)."""
    t = read_table(path, (16, 12))
    if t.shape[1] == 12:
        t = np.hstack([t, np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))])
    return t.reshape(-1, 4, 4)
