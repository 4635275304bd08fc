"""read_sequence / write_sequence: tracked sequences in every file layout of the field."""

from __future__ import annotations

import os
from pathlib import Path

from . import sequence_mha, sequence_nrrd
from .errors import FormatError
from .orientation import check_orientation
from .tracked_sequence import TrackedSequence

__all__ = ["read_sequence", "write_sequence"]


def _kind(path: Path) -> str:
    name = path.name.lower()
    if name.endswith((".mha", ".mhd")):
        return "mha"
    if name.endswith(".nrrd") or name.endswith(".nhdr"):
        return "nrrd"
    raise ValueError(f"{path}: unknown sequence file type (expected .mha, .mhd, .nrrd or .seq.nrrd)")


def read_sequence(path) -> TrackedSequence:
    """Reads a PLUS/IGSIO or 3D Slicer sequence file (.mha, .mhd + .raw/.zraw, .nrrd, .seq.nrrd).

    Images come back in MF orientation whatever the file's orientation. Raises FormatError
    naming the file and the field for anything malformed, before large allocations.
    """
    path = Path(os.fspath(path))
    kind = _kind(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    reader = sequence_mha.read if kind == "mha" else sequence_nrrd.read
    try:
        return reader(path)
    except FormatError:
        raise
    except (ValueError, TypeError) as exc:  # a TrackedSequence check failing on file content
        raise FormatError(path, None, str(exc)) from None


def write_sequence(path, seq: TrackedSequence, orientation: str | None = None, compress: bool = True,
                   layout: str | None = None) -> None:
    """Writes ``seq`` as .mha (data inline), .mhd (+ .raw, or .zraw when compressed), .nrrd or
    .seq.nrrd (gzip when compressed). Images are stored in ``orientation`` (default: the
    sequence's own ``orientation``). ``layout`` (NRRD only): "plus" (the default for .nrrd) or
    "slicer", the 3D Slicer volume-sequence layout (the default for .seq.nrrd). The file is written to a
    temporary name and renamed, so a failed write never leaves a half file behind."""
    if not isinstance(seq, TrackedSequence):
        raise TypeError(f"seq must be a TrackedSequence, got {type(seq).__name__}")
    path = Path(os.fspath(path))
    seq.validate()
    orientation = check_orientation(seq.orientation if orientation is None else orientation)
    if _kind(path) == "mha":
        if layout is not None:
            raise ValueError("layout applies to NRRD files only")
        sequence_mha.write(path, seq, orientation, compress)
    else:
        if layout is None:
            layout = "slicer" if path.name.lower().endswith(".seq.nrrd") else "plus"
        sequence_nrrd.write(path, seq, orientation, compress, layout)
