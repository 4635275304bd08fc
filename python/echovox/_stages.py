"""Where a run is, for whoever watches it from outside: with ``ECHOVOX_STAGE_LOG`` set to a file
name, the command line appends one line per stage it enters ("start", "progress <step>",
"writing <file>", "recording <file>") and flushes it, so a supervisor (or the interrupt tests)
can send a signal at a known moment. Without the variable nothing is written."""

from __future__ import annotations

import os

__all__ = ["mark"]

_LOG = os.environ.get("ECHOVOX_STAGE_LOG")
_SEEN: set = set()


def mark(stage: str, once: bool = True) -> None:
    """Records that the run entered ``stage`` (once per name unless ``once`` is False)."""
    if not _LOG or (once and stage in _SEEN):
        return
    _SEEN.add(stage)
    try:
        with open(_LOG, "a") as fh:
            fh.write(stage + "\n")
    except OSError:
        pass
