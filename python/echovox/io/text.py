"""Reading the text files of rigs and trackers (UTF-8, or the Windows code page LabVIEW and QTM
write)."""

from __future__ import annotations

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
