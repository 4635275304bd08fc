"""MetaImage (.mha with the data inline, .mhd with a detached .raw / .zraw): header parsing,
pixel payload and writing. Used for PLUS sequences and for volumes."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._payload import compress, detached_path, read_payload
from .atomic import atomic_path
from .errors import FormatError
from .._repr import summarised

# sizes as in MetaIO's metaTypes.h (MET_LONG is 4 bytes there)
MET_TO_DTYPE = {
    "MET_UCHAR": "u1",
    "MET_CHAR": "i1",
    "MET_USHORT": "u2",
    "MET_SHORT": "i2",
    "MET_UINT": "u4",
    "MET_INT": "i4",
    "MET_ULONG": "u4",
    "MET_LONG": "i4",
    "MET_ULONG_LONG": "u8",
    "MET_LONG_LONG": "i8",
    "MET_FLOAT": "f4",
    "MET_DOUBLE": "f8",
}
DTYPE_TO_MET = {
    "u1": "MET_UCHAR",
    "i1": "MET_CHAR",
    "u2": "MET_USHORT",
    "i2": "MET_SHORT",
    "u4": "MET_UINT",
    "i4": "MET_INT",
    "u8": "MET_ULONG_LONG",
    "i8": "MET_LONG_LONG",
    "f4": "MET_FLOAT",
    "f8": "MET_DOUBLE",
}
_MAX_LINE = 1 << 20


@summarised
@dataclass
class MetaHeader:
    path: Path
    fields: dict[str, str]
    data_offset: int

    def get(self, key: str, default: str | None = None) -> str | None:
        return self.fields.get(key, default)

    def ints(self, key: str, count: int | None = None) -> list[int]:
        return [int(v) for v in self.numbers(key, count, int)]

    def numbers(self, key: str, count: int | None = None, kind=float) -> list:
        raw = self.fields.get(key)
        if raw is None:
            raise FormatError(self.path, key, "required field is missing")
        return parse_numbers(self.path, key, raw, count, kind)

    def flag(self, key: str, default: bool = False) -> bool:
        raw = self.fields.get(key)
        if raw is None:
            return default
        v = raw.strip().lower()
        if v in ("true", "1", "yes"):
            return True
        if v in ("false", "0", "no"):
            return False
        raise FormatError(self.path, key, f"expected True or False, got {raw!r}")


#: the largest whole number a header field may hold (sizes, counts, frame numbers): 2^62
MAX_INT = 1 << 62


def parse_numbers(path, key: str, raw: str, count: int | None = None, kind=float) -> list:
    """The numbers of a header field; FormatError naming ``path`` and ``key`` for anything but
    ``count`` numbers (whole and at most :data:`MAX_INT` in magnitude when ``kind`` is int)."""
    parts = raw.split()
    try:
        floats = [float(p) for p in parts]
    except ValueError:
        raise FormatError(path, key, f"expected numbers, got {raw.strip()[:80]!r}") from None
    if kind is int:
        if any(not (abs(f) <= MAX_INT) for f in floats):
            raise FormatError(path, key, f"expected whole numbers of at most 2^62, got {raw.strip()[:80]!r}")
        if any(f != int(f) for f in floats):
            raise FormatError(path, key, f"expected whole numbers, got {raw.strip()[:80]!r}")
        values = [int(p) if p.lstrip("+-").isdigit() else int(f) for p, f in zip(parts, floats)]
        if any(abs(v) > MAX_INT for v in values):
            raise FormatError(path, key, f"expected whole numbers of at most 2^62, got {raw.strip()[:80]!r}")
    else:
        values = floats
    if count is not None and len(values) != count:
        raise FormatError(path, key, f"expected {count} numbers, got {len(values)}")
    return values


def read_header(path) -> MetaHeader:
    """Parses the text header up to and including ``ElementDataFile`` (which must be last).
    Fields may come in any order; a repeated field keeps its last value."""
    path = Path(path)
    fields: dict[str, str] = {}
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise FormatError(path, None, f"cannot open: {exc.strerror}") from None
    if os.fstat(fh.fileno()).st_size == 0:
        fh.close()
        raise FormatError(path, None, "empty file (0 bytes): nothing was written to it, or it was cut off")
    with fh:
        lineno = 0
        while True:
            line = fh.readline(_MAX_LINE)
            lineno += 1
            if not line:
                raise FormatError(path, "ElementDataFile", "header ends without an ElementDataFile field")
            if len(line) >= _MAX_LINE and not line.endswith(b"\n"):
                raise FormatError(path, f"line {lineno}", "header line is too long (not a MetaImage file?)")
            text = line.decode("latin-1").strip()
            if not text:
                continue
            if "=" not in text:
                raise FormatError(path, f"line {lineno}", f"expected 'Key = Value', got {text[:80]!r}")
            key, value = text.split("=", 1)
            key, value = key.strip(), value.strip()
            if not key:
                raise FormatError(path, f"line {lineno}", "empty field name")
            fields.pop(key, None)  # a repeated field moves to its last position
            fields[key] = value
            if key == "ElementDataFile":
                return MetaHeader(path, fields, fh.tell())


def element_dtype(header: MetaHeader, allow_other: bool = False) -> np.dtype:
    et = header.get("ElementType")
    if et is None:
        raise FormatError(header.path, "ElementType", "required field is missing")
    if et == "MET_OTHER" and allow_other:
        return np.dtype("u1")
    if et not in MET_TO_DTYPE:
        raise FormatError(header.path, "ElementType", f"unknown element type {et!r} (known: {', '.join(MET_TO_DTYPE)})")
    order = ">" if header.flag("BinaryDataByteOrderMSB", header.flag("ElementByteOrderMSB")) else "<"
    return np.dtype(MET_TO_DTYPE[et]).newbyteorder(order)


def read_pixels(header: MetaHeader, count: int, dtype: np.dtype) -> np.ndarray:
    """``count`` elements of ``dtype`` (native byte order on return) from the header's data."""
    if count == 0:
        return np.zeros(0, dtype=dtype.newbyteorder("="))
    name = header.get("ElementDataFile")
    if name.upper() == "LOCAL":
        source, offset = header.path, header.data_offset
    elif name.upper().startswith("LIST") or "%" in name:
        raise FormatError(header.path, "ElementDataFile", f"multi-file data ({name!r}) is not supported")
    else:
        source, offset = detached_path(header.path, name, "ElementDataFile"), 0
    compressed = header.flag("CompressedData")
    csize = None
    if compressed and header.get("CompressedDataSize") is not None:
        csize = header.ints("CompressedDataSize", 1)[0]
    raw = read_payload(
        header.path, "ElementDataFile", source, offset, count * dtype.itemsize, "zlib" if compressed else None, csize
    )
    return np.frombuffer(raw, dtype=dtype).astype(dtype.newbyteorder("="), copy=False)


def write(path, fields: list[tuple[str, str]], data: np.ndarray, compressed: bool, stream=None, progress=None) -> None:
    """Writes ``fields`` (without the data-layout ones, which this adds) and ``data`` (written
    in C order, little endian). ``.mhd`` writes a detached ``.raw`` / ``.zraw`` beside it.
    ``stream``: an object with ``size`` and ``copy_to(file)`` giving the finished zlib stream of
    ``data`` (compressed elsewhere, e.g. frame by frame while recording); ``data`` then serves
    only for its type and may be a broadcast view."""
    path = Path(path)
    key = np.dtype(data.dtype).newbyteorder("<").str[1:]
    if key not in DTYPE_TO_MET:
        raise TypeError(f"pixel type {data.dtype} cannot be written to MetaImage")
    if stream is not None:
        if not compressed:
            raise ValueError("a prepared stream is compressed data")
        payload = stream
    else:
        arr = np.ascontiguousarray(data)
        payload = np.ascontiguousarray(arr.astype(arr.dtype.newbyteorder("<"), copy=False)).reshape(-1).view(np.uint8)
        if compressed and payload.size:
            payload = compress(payload, "zlib", progress=progress)
        else:
            payload = payload.tobytes()
    layout = [
        ("BinaryData", "True"),
        ("BinaryDataByteOrderMSB", "False"),
        ("CompressedData", "True" if compressed else "False"),
    ]
    if compressed:
        layout.append(("CompressedDataSize", str(payload.size if stream is not None else len(payload))))
    head = [("ObjectType", "Image")] + [kv for kv in fields if kv[0] == "NDims"]
    rest = [kv for kv in fields if kv[0] != "NDims"]
    detached = path.suffix.lower() == ".mhd"
    data_name = path.with_suffix(".zraw" if compressed else ".raw").name if detached else "LOCAL"
    text = "".join(
        f"{k} = {v}\n"
        for k, v in head + layout + rest + [("ElementType", DTYPE_TO_MET[key]), ("ElementDataFile", data_name)]
    )
    put = (lambda fh: payload.copy_to(fh)) if stream is not None else (lambda fh: fh.write(payload))
    if detached:  # the data first: a header never names data that is not there
        with atomic_path(path.with_name(data_name)) as data_tmp, open(data_tmp, "wb") as fh:
            put(fh)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(text.encode("latin-1"))
        if not detached:
            put(fh)
