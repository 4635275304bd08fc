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


def read_payload(
    path: Path,
    field: str,
    source: Path,
    offset: int,
    expected: int,
    codec: str | None,
    compressed_size: int | None = None,
) -> bytes:
    """``expected`` bytes of pixel data from ``source`` starting at ``offset``, decompressed
    with ``codec`` (None, "zlib", "gzip" or "bzip2")."""
    available = os.path.getsize(source) - offset
    if available < 0:
        raise FormatError(path, field, "data starts beyond the end of the file")
    if codec is None:
        if available < expected:
            raise FormatError(
                path, field, f"header declares {expected} bytes of pixel data, the file holds only {available}"
            )
        with open(source, "rb") as fh:
            fh.seek(offset)
            return fh.read(expected)
    if compressed_size is not None:
        if compressed_size > available:
            raise FormatError(
                path, "CompressedDataSize", f"declares {compressed_size} bytes, the file holds only {available}"
            )
        available = compressed_size
    if expected > _MAX_RATIO[codec] * available + 1024:
        raise FormatError(
            path,
            field,
            f"header declares {expected} bytes of pixel data, more than {available} compressed bytes can hold",
        )
    dec = (
        bz2.BZ2Decompressor()
        if codec == "bzip2"
        else zlib.decompressobj(zlib.MAX_WBITS | (16 if codec == "gzip" else 0))
    )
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
        raise FormatError(
            path, field, f"header declares {expected} bytes of pixel data, the {codec} stream holds only {len(out)}"
        )
    if len(out) > expected:
        raise FormatError(path, field, f"the {codec} stream holds more than the {expected} bytes the header declares")
    return bytes(out)


def _deflate_piece(piece, level: int, last: bool) -> bytes:
    c = zlib.compressobj(level, zlib.DEFLATED, -zlib.MAX_WBITS)  # raw deflate: the pieces join into one stream
    return c.compress(piece) + c.flush(zlib.Z_FINISH if last else zlib.Z_SYNC_FLUSH)


def compress(data, codec: str, level: int = 6, progress=None) -> bytes:
    """``data`` (bytes or a C-contiguous array) compressed with ``codec`` ("zlib" or "gzip"):
    one standard stream made of 4 MiB pieces deflated on every core (each piece on its own,
    ended at a byte boundary, as pigz does; the bytes do not depend on the number of cores).
    zlib releases the GIL; an interrupt ends it between pieces. ``progress(done_bytes,
    total_bytes)`` after each piece, in order."""
    if codec not in ("zlib", "gzip"):
        raise ValueError(f"unknown codec {codec!r}")
    view = memoryview(data).cast("B")
    n = len(view)
    starts = list(range(0, n, _CHUNK)) or [0]
    pieces = [view[a : a + _CHUNK] for a in starts]
    parts: list[bytes] = []
    if len(pieces) == 1 or (os.cpu_count() or 1) == 1:
        for i, piece in enumerate(pieces):
            parts.append(_deflate_piece(piece, level, i == len(pieces) - 1))
            if progress is not None:
                progress(min(starts[i] + _CHUNK, n), n)
        check = zlib.crc32(view) if codec == "gzip" else zlib.adler32(view)
    else:
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(max_workers=os.cpu_count(), thread_name_prefix="echovox deflate")
        try:
            checksum = pool.submit(zlib.crc32 if codec == "gzip" else zlib.adler32, view)
            futures = [
                pool.submit(_deflate_piece, piece, level, i == len(pieces) - 1) for i, piece in enumerate(pieces)
            ]
            for i, f in enumerate(futures):
                parts.append(f.result())
                if progress is not None:
                    progress(min(starts[i] + _CHUNK, n), n)
            check = checksum.result()
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
    if codec == "gzip":  # RFC 1952: header (no name, no time, unknown OS), deflate, CRC-32, size mod 2^32
        head = (
            b"\x1f\x8b\x08\x00\x00\x00\x00\x00"
            + (b"\x02" if level >= 9 else b"\x04" if level <= 1 else b"\x00")
            + b"\xff"
        )
        tail = check.to_bytes(4, "little") + (n & 0xFFFFFFFF).to_bytes(4, "little")
    else:  # RFC 1950: header (32K window, the level's class), deflate, Adler-32
        flevel = 0 if level <= 1 else 1 if level <= 5 else 2 if level == 6 else 3
        cmf, flg = 0x78, flevel << 6
        flg |= 31 - ((cmf << 8 | flg) % 31)
        head = bytes([cmf, flg])
        tail = check.to_bytes(4, "big")
    return head + b"".join(parts) + tail
