"""The error every file reader raises on malformed input."""

from __future__ import annotations

import os
from .._checks import PathLike


class FormatError(ValueError):
    """A file does not hold what its format requires. ``path`` names the file and ``field``
    the header field (or part of the file) at fault."""

    def __init__(self, path: PathLike, field: str | None, message: str):
        self.path = os.fspath(path) if path is not None else None
        self.field = field
        where = f"{self.path}" + (f": {field}" if field else "")
        super().__init__(f"{where}: {message}")
