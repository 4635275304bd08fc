"""Reading and writing the binary payload of MetaImage and NRRD files, raw or compressed.

Every size is checked against what the file can hold before the payload is allocated: a
header that declares more pixels than its data can possibly expand to is refused at once.
"""

from __future__ import annotations

import bz2
import os
import zlib
from pathlib import Path

from .errors import FormatError

# deflate cannot expand by more than about 1032:1; bzip2 by a little more
_MAX_RATIO = {"zlib": 1100, "gzip": 1100, "bzip2": 50_000}
_CHUNK = 1 << 22


def detached_path(header_path: Path, name: str, field: str) -> Path:
    """The data file ``name`` named in the header at ``header_path``; refused when it points
    outside the header's folder."""
    base = header_path.parent.resolve()
    candidate = (base / name).resolve()
    try:
        candidate.relative_to(base)
    except ValueError:
        raise FormatError(header_path, field, f"data file {name!r} points outside the header's folder") from None
    if not candidate.is_file():
        raise FormatError(header_path, field, f"data file {name!r} does not exist")
    return candidate


def read_payload(path: Path, field: str, source: Path, offset: int, expected: int, codec: str | None,
                 compressed_size: int | None = None) -> bytes:
    """``expected`` bytes of pixel data from ``source`` starting at ``offset``, decompressed
    with ``codec`` (None, "zlib", "gzip" or "bzip2")."""
    available = os.path.getsize(source) - offset
    if available < 0:
        raise FormatError(path, field, "data starts beyond the end of the file")
    if codec is None:
        if available < expected:
            raise FormatError(path, field, f"header declares {expected} bytes of pixel data, the file holds only {available}")
        with open(source, "rb") as fh:
            fh.seek(offset)
            return fh.read(expected)
    if compressed_size is not None:
        if compressed_size > available:
            raise FormatError(path, "CompressedDataSize", f"declares {compressed_size} bytes, the file holds only {available}")
        available = compressed_size
    if expected > _MAX_RATIO[codec] * available + 1024:
        raise FormatError(path, field, f"header declares {expected} bytes of pixel data, more than {available} compressed bytes can hold")
    dec = bz2.BZ2Decompressor() if codec == "bzip2" else zlib.decompressobj(zlib.MAX_WBITS | (16 if codec == "gzip" else 0))
    out = bytearray()
    remaining = available
    tail = b""
    try:
        with open(source, "rb") as fh:
            fh.seek(offset)
            while not dec.eof and len(out) <= expected and (remaining > 0 or tail):
                chunk = fh.read(min(_CHUNK, remaining)) if remaining > 0 else b""
                remaining -= len(chunk)
                if codec == "bzip2":
                    out += dec.decompress(chunk, max_length=expected + 1 - len(out))
                else:
                    out += dec.decompress(tail + chunk, expected + 1 - len(out))
                    tail = dec.unconsumed_tail
    except (zlib.error, OSError, EOFError, ValueError) as exc:
        raise FormatError(path, field, f"corrupt {codec} stream: {exc}") from None
    if len(out) < expected:
        raise FormatError(path, field, f"header declares {expected} bytes of pixel data, the {codec} stream holds only {len(out)}")
    if len(out) > expected:
        raise FormatError(path, field, f"the {codec} stream holds more than the {expected} bytes the header declares")
    return bytes(out)


def compress(data, codec: str, level: int = 6, progress=None) -> bytes:
    """``data`` (bytes or a C-contiguous array) compressed with ``codec`` ("zlib" or "gzip"), a
    piece of 4 MiB at a time (zlib releases the GIL; an interrupt ends it between pieces);
    ``progress(done_bytes, total_bytes)`` after each piece."""
    if codec not in ("zlib", "gzip"):
        raise ValueError(f"unknown codec {codec!r}")
    view = memoryview(data).cast("B")
    c = zlib.compressobj(level, zlib.DEFLATED, zlib.MAX_WBITS | (16 if codec == "gzip" else 0))
    parts = []
    for start in range(0, len(view), _CHUNK):
        parts.append(c.compress(view[start:start + _CHUNK]))
        if progress is not None:
            progress(min(start + _CHUNK, len(view)), len(view))
    parts.append(c.flush())
    return b"".join(parts)
