"""read_sequence / write_sequence: tracked sequences in every file layout of the field."""

from __future__ import annotations

import os
from pathlib import Path

from . import sequence_mha, sequence_nrrd
from .errors import FormatError
from .orientation import check_orientation
from .tracked_sequence import TrackedSequence
from .._checks import PathLike

__all__ = ["read_sequence", "write_sequence", "is_volume_file"]


def _kind(path: Path) -> str:
    name = path.name.lower()
    if name.endswith((".mha", ".mhd")):
        return "mha"
    if name.endswith(".nrrd") or name.endswith(".nhdr"):
        return "nrrd"
    raise ValueError(f"{path}: unknown sequence file type (expected .mha, .mhd, .nrrd or .seq.nrrd)")


def is_volume_file(path: PathLike) -> bool:
    """Whether ``path`` holds one 3D volume rather than a tracked sequence of 2D frames, from
    its header alone: a MetaImage or NRRD file with three spatial dimensions of more than one
    slice and no per-frame (``Seq_Frame...``) fields or list axis. PLUS's own reconstructed
    volumes carry one ``Seq_Frame0000_ImageStatus`` field and nothing else per frame (no
    timestamp, no transform): they are volumes too. Raises FormatError for a malformed header."""
    from . import metaimage, nrrd_header

    path = Path(os.fspath(path))
    if _kind(path) == "mha":
        fields = metaimage.read_header(path).fields
        if any(k.startswith("Seq_Frame") and not k.endswith("_ImageStatus") for k in fields):
            return False
        dims = fields.get("DimSize", "").split()
        return fields.get("NDims", "").strip() == "3" and len(dims) == 3 and dims[2] not in ("0", "1")
    header = nrrd_header.read_header(path)
    if any(k.startswith("Seq_Frame") and not k.endswith("_ImageStatus") for k in header.key_values):
        return False
    kinds = header.fields.get("kinds", "").lower().split()
    sizes = header.fields.get("sizes", "").split()
    spatial = [s for s, k in zip(sizes, kinds or ["domain"] * len(sizes)) if k in ("domain", "space")]
    return not any(k in ("list", "time") for k in kinds) and len(spatial) == 3 and spatial[2] not in ("0", "1")


def read_sequence(path: PathLike) -> TrackedSequence:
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
    except (
        ValueError,
        TypeError,
        OverflowError,
        MemoryError,
    ) as exc:  # a TrackedSequence check failing on file content
        raise FormatError(path, None, str(exc)) from None


def write_sequence(
    path: PathLike,
    seq: TrackedSequence,
    orientation: str | None = None,
    compress: bool = True,
    layout: str | None = None,
) -> None:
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
