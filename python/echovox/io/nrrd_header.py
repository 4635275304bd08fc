"""NRRD header parsing and the pieces of the format shared by sequence and volume files."""

from __future__ import annotations

import os

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._payload import detached_path, read_payload
from .errors import FormatError
from .._repr import summarised

_TYPES = {
    "i1": ("signed char", "int8", "int8_t"),
    "u1": ("uchar", "unsigned char", "uint8", "uint8_t"),
    "i2": ("short", "short int", "signed short", "signed short int", "int16", "int16_t"),
    "u2": ("ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"),
    "i4": ("int", "signed int", "int32", "int32_t"),
    "u4": ("uint", "unsigned int", "uint32", "uint32_t"),
    "i8": ("longlong", "long long", "long long int", "signed long long", "signed long long int", "int64", "int64_t"),
    "u8": ("ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64_t"),
    "f4": ("float",),
    "f8": ("double",),
}
NRRD_TYPE = {alias: code for code, names in _TYPES.items() for alias in names}
DTYPE_NAME = {
    "i1": "int8",
    "u1": "uint8",
    "i2": "int16",
    "u2": "uint16",
    "i4": "int32",
    "u4": "uint32",
    "i8": "int64",
    "u8": "uint64",
    "f4": "float",
    "f8": "double",
}
_CODEC = {"raw": None, "gzip": "gzip", "gz": "gzip", "bzip2": "bzip2", "bz2": "bzip2"}
_MAX_LINE = 1 << 20


@summarised
@dataclass
class NrrdHeader:
    path: Path
    fields: dict[str, str] = field(default_factory=dict)  # "key: value"
    key_values: dict[str, str] = field(default_factory=dict)  # "key:=value"
    data_offset: int = 0

    def require(self, key: str) -> str:
        if key not in self.fields:
            raise FormatError(self.path, key, "required field is missing")
        return self.fields[key]

    def ints(self, key: str) -> list[int]:
        raw = self.require(key)
        try:
            values = [int(v) for v in raw.split()]
        except ValueError:
            raise FormatError(self.path, key, f"expected whole numbers, got {raw[:80]!r}") from None
        if any(abs(v) > 1 << 62 for v in values):
            raise FormatError(self.path, key, f"expected whole numbers of at most 2^62, got {raw[:80]!r}")
        return values

    def dtype(self) -> np.dtype:
        t = self.require("type").strip().lower()
        if t not in NRRD_TYPE:
            raise FormatError(self.path, "type", f"unknown type {t!r}")
        dt = np.dtype(NRRD_TYPE[t])
        if dt.itemsize > 1:
            endian = self.fields.get("endian", "").strip().lower()
            if endian not in ("little", "big"):
                raise FormatError(self.path, "endian", "required for multi-byte types (little or big)")
            dt = dt.newbyteorder("<" if endian == "little" else ">")
        return dt


def read_header(path) -> NrrdHeader:
    path = Path(path)
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise FormatError(path, None, f"cannot open: {exc.strerror}") from None
    if os.fstat(fh.fileno()).st_size == 0:
        fh.close()
        raise FormatError(path, None, "empty file (0 bytes): nothing was written to it, or it was cut off")
    header = NrrdHeader(path)
    with fh:
        magic = fh.readline(64).decode("latin-1").strip()
        if not magic.startswith("NRRD000"):
            raise FormatError(path, "magic", f"not a NRRD file (starts with {magic[:16]!r})")
        lineno = 1
        while True:
            line = fh.readline(_MAX_LINE)
            lineno += 1
            if not line:
                if "data file" in header.fields or "datafile" in header.fields:
                    break
                raise FormatError(path, "header", "file ends before the blank line that ends the header")
            if len(line) >= _MAX_LINE and not line.endswith(b"\n"):
                raise FormatError(path, f"line {lineno}", "header line is too long")
            text = line.decode("latin-1").rstrip("\r\n")
            if not text.strip():
                break
            if text.startswith("#"):
                continue
            kv, fd = text.find(":="), text.find(": ")
            if kv >= 0 and (fd < 0 or kv < fd):
                header.key_values[text[:kv].strip()] = text[kv + 2 :]
            elif fd >= 0:
                header.fields[text[:fd].strip().lower()] = text[fd + 2 :].strip()
            else:
                raise FormatError(path, f"line {lineno}", f"expected 'field: value' or 'key:=value', got {text[:80]!r}")
        header.data_offset = fh.tell()
    return header


def read_data(header: NrrdHeader) -> np.ndarray:
    """The payload as a flat native-order array of ``prod(sizes)`` elements."""
    sizes = header.ints("sizes")
    dims = header.ints("dimension")
    if len(dims) != 1 or not 1 <= dims[0] <= 16:
        raise FormatError(
            header.path, "dimension", f"expected one number from 1 to 16, got {header.fields['dimension']!r}"
        )
    dim = dims[0]
    if len(sizes) != dim or any(s < 0 for s in sizes):
        raise FormatError(header.path, "sizes", f"expected {dim} non-negative sizes, got {sizes}")
    dt = header.dtype()
    count = int(np.prod(sizes, dtype=np.int64))
    encoding = header.require("encoding").strip().lower()
    name = header.fields.get("data file", header.fields.get("datafile"))
    if name is not None and (name.upper().startswith("LIST") or "%" in name or " " in name.strip()):
        raise FormatError(header.path, "data file", f"multi-file data ({name!r}) is not supported")
    source = detached_path(header.path, name.strip(), "data file") if name is not None else header.path
    offset = header.data_offset if name is None else 0
    if encoding in ("text", "txt", "ascii"):
        with open(source, "rb") as fh:
            fh.seek(offset)
            try:
                values = np.array(fh.read().split(), dtype=np.float64)
            except ValueError:
                raise FormatError(header.path, "encoding", "text data holds a non-number") from None
        if len(values) < count:
            raise FormatError(header.path, "sizes", f"declares {count} values, the text data holds {len(values)}")
        return values[:count].astype(dt.newbyteorder("="))
    if encoding not in _CODEC:
        raise FormatError(header.path, "encoding", f"unsupported encoding {encoding!r} (raw, gzip, bzip2, text)")
    skip = int(header.fields.get("byte skip", "0"))
    if skip < 0:
        if _CODEC[encoding] is not None:
            raise FormatError(header.path, "byte skip", "-1 is only valid for raw data")
        import os

        offset = os.path.getsize(source) - count * dt.itemsize
    else:
        offset += skip
    raw = read_payload(header.path, "data", source, offset, count * dt.itemsize, _CODEC[encoding])
    return np.frombuffer(raw, dtype=dt).astype(dt.newbyteorder("="), copy=False)
