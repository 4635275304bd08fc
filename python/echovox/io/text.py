"""Reading the text files of rigs and trackers (UTF-8, or the Windows code page LabVIEW and QTM
write)."""

from __future__ import annotations

import math
from pathlib import Path

from .errors import FormatError


def read_text_lines(path) -> list[str]:
    """The lines of a text file, decoded as UTF-8 (a BOM allowed) or else Windows-1252;
    FormatError naming the file when it cannot be read or is not text."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise FormatError(path, None, f"cannot read: {exc.strerror}") from None
    for enc in ("utf-8-sig", "cp1252"):
        try:
            return raw.decode(enc).splitlines()
        except UnicodeDecodeError:
            continue
    raise FormatError(path, None, "not text")


MISSING = ("", "nan", "-nan", "null", "-")


def parse_number(text: str, path, where: str, missing_ok: bool = False) -> float:
    """A number of a rig or tracker file: quotes stripped, a decimal comma read as a point
    (when the text holds no point: "6,5" is 6.5); FormatError naming the file and ``where``
    otherwise. An empty cell (or "nan", "null", "-") is NaN with ``missing_ok``, else an
    error, as is a non-finite value."""
    t = text.strip().strip('"').strip()
    if t.lower() in MISSING:
        if missing_ok:
            return math.nan
        raise FormatError(path, where, f"missing number: {text!r}")
    if t.count(",") == 1 and "." not in t:
        t = t.replace(",", ".")
    try:
        v = float(t)
    except ValueError:
        raise FormatError(path, where, f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise FormatError(path, where, f"not finite: {text!r}")
    return v
