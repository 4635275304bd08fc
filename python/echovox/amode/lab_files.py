"""The Twente lab's own files (dennisaprilla/amodeUSprocess_toolbox): its detections
(``*_depth.mat``) and the depth windows its window tool saves (a MATLAB ``table`` in a .mat
file), read without MATLAB.

A MATLAB table is a class object, which scipy reads only as an opaque reference: its values are
in the file's "subsystem" (``__function_workspace__``), a MAT-file stream of its own. Here that
stream is walked element by element and the table's columns are taken from its cells: the
table's data (one numeric array per column) and its variable names (one string per column)."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from .._checks import PathLike
from ..io.errors import FormatError

__all__ = ["read_window_table", "read_lab_detections"]

# MAT-file v5 data types (element tags) and array classes
_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 9: "f8", 12: "i8", 13: "u8"}
_MATRIX, _COMPRESSED, _UTF8, _UTF16, _UTF32 = 14, 15, 16, 17, 18
_CELL, _STRUCT, _OBJECT, _CHAR, _SPARSE, _OPAQUE = 1, 2, 3, 4, 5, 17
_NUMERIC = set(range(6, 16))
#: the deepest nesting read (a table sits about six levels down)
_DEPTH = 32


class _Stream:
    def __init__(self, data: bytes, path):
        self.data, self.path = data, path

    def fail(self, why: str):
        raise FormatError(self.path, "__function_workspace__", f"not a MATLAB object stream: {why}")

    def elements(self, pos: int, end: int):
        """(type, start, stop) of each element in data[pos:end]."""
        while pos + 8 <= end:
            t, n = struct.unpack_from("<II", self.data, pos)
            if t >> 16:  # a small element: size and type in one word, data in the next
                t, n, start = t & 0xFFFF, t >> 16, pos + 4
                pos += 8
            else:
                start = pos + 8
                pos = start + n + (-n) % 8
            if start + n > min(end, len(self.data)):
                self.fail("an element runs past the end")
            yield t, start, start + n

    def value(self, t: int, start: int, stop: int, depth: int = 0):
        if depth > _DEPTH:
            self.fail("nested too deeply")
        if t == _COMPRESSED:
            try:
                inner = zlib.decompress(self.data[start:stop])
            except zlib.error:
                self.fail("a compressed element does not decompress")
            sub = _Stream(inner, self.path)
            return [sub.value(*e, depth + 1) for e in sub.elements(0, len(inner))]
        if t == _MATRIX:
            return self.matrix(start, stop, depth + 1)
        if t in _TYPES:
            return np.frombuffer(self.data, _TYPES[t], (stop - start) // np.dtype(_TYPES[t]).itemsize, start)
        if t == _UTF8:
            return self.data[start:stop].decode("utf-8", "replace")
        if t in (_UTF16, _UTF32):
            return self.data[start:stop].decode("utf-16-le" if t == _UTF16 else "utf-32-le", "replace")
        return None

    def matrix(self, start: int, stop: int, depth: int):
        """A miMATRIX: ("num", array) / ("char", str) / ("cell", [items]) / ("struct", [items]) / None."""
        parts = list(self.elements(start, stop))
        if not parts:
            return None  # an empty matrix
        flags = self.value(*parts[0], depth)
        cls = int(flags[0]) & 0xFF if isinstance(flags, np.ndarray) and len(flags) else -1
        if cls == _OPAQUE:
            # name, type system, class name, then the object's data
            return ("cell", [self.value(*p, depth) for p in parts[4:]])
        if len(parts) < 3:
            return None
        dims = self.value(*parts[1], depth)
        if cls in _NUMERIC and len(parts) >= 4:
            a = self.value(*parts[3], depth)
            if isinstance(a, np.ndarray):
                shape = tuple(int(d) for d in dims) if isinstance(dims, np.ndarray) else (a.size,)
                if int(np.prod(shape)) == a.size:
                    return ("num", a.astype(np.float64).reshape(shape, order="F"))
            return None
        if cls == _CHAR and len(parts) >= 4:
            v = self.value(*parts[3], depth)
            if isinstance(v, np.ndarray):
                v = "".join(map(chr, v.astype(np.int64)))
            return ("char", v) if isinstance(v, str) else None
        if cls == _CELL:
            return ("cell", [self.value(*p, depth) for p in parts[3:]])
        if cls in (_STRUCT, _OBJECT):
            skip = 5 if cls == _STRUCT else 6  # flags, dims, name, (class name,) name length, names
            return ("struct", [self.value(*p, depth) for p in parts[skip:]])
        return None


def _cells(node, out: list) -> list:
    """Every cell's items, depth first."""
    if isinstance(node, list):
        for n in node:
            _cells(n, out)
    elif isinstance(node, tuple) and node[0] in ("cell", "struct"):
        if node[0] == "cell":
            out.append(node[1])
        for n in node[1]:
            _cells(n, out)
    return out


def _table(path: Path) -> dict[str, np.ndarray]:
    import scipy.io

    try:
        m = scipy.io.loadmat(path)
    except Exception as exc:  # scipy raises many kinds on a damaged file
        raise FormatError(path, None, f"not a readable MATLAB file: {exc}") from None
    ws = m.get("__function_workspace__")
    if not isinstance(ws, np.ndarray) or ws.dtype != np.uint8 or ws.size < 16:
        raise FormatError(path, None, "holds no MATLAB object (no table saved in it)")
    data = ws.tobytes()
    if data[2:4] != b"IM":
        raise FormatError(path, "__function_workspace__", "not a little-endian MATLAB object stream")
    s = _Stream(data, path)
    tree = [s.value(*e) for e in s.elements(8, len(data))]
    cells = _cells(tree, [])
    names = next(
        (
            c
            for c in cells
            if len(c) >= 2
            and all(isinstance(i, tuple) and i[0] == "char" for i in c)
            and len({i[1] for i in c}) == len(c)
            and all(i[1].startswith("Window") for i in c)
        ),
        None,
    )
    if names is None:
        raise FormatError(
            path,
            None,
            "holds no table with Window... columns (the lab's window tool saves WindowLowerBound/WindowUpperBound"
            " or WindowPosition/WindowWidth)",
        )
    k = len(names)
    columns = next(
        (
            c
            for c in cells
            if len(c) == k
            and all(isinstance(i, tuple) and i[0] == "num" for i in c)
            and len({i[1].size for i in c}) == 1
        ),
        None,
    )
    if columns is None:
        raise FormatError(path, None, f"the table's {k} columns {[n[1] for n in names]} hold no numbers of one length")
    return {n[1]: c[1].ravel() for n, c in zip(names, columns)}


def read_window_table(path: PathLike) -> np.ndarray:
    """The depth windows ((n_transducers, 2) mm: lower, upper) of a window table saved by the
    lab's window tool (``*_windowUS.mat``): columns ``WindowLowerBound`` and
    ``WindowUpperBound``, or, in its older tool, ``WindowPosition`` and ``WindowWidth`` (the
    window's centre and full width: ``position -+ width / 2``).

    These are the windows the lab's detections were made with; they may differ from the rig's
    INI (the tool's sliders move them)."""
    path = Path(path)
    cols = _table(path)
    if {"WindowLowerBound", "WindowUpperBound"} <= cols.keys():
        w = np.stack([cols["WindowLowerBound"], cols["WindowUpperBound"]], 1)
    elif {"WindowPosition", "WindowWidth"} <= cols.keys():
        c, h = cols["WindowPosition"], cols["WindowWidth"] / 2.0
        w = np.stack([c - h, c + h], 1)
    else:
        raise FormatError(path, None, f"the table's columns {sorted(cols)} are not the lab's window columns")
    if not np.isfinite(w).all() or (w[:, 1] <= w[:, 0]).any():
        bad = int(np.flatnonzero(~np.isfinite(w).all(1) | (w[:, 1] <= w[:, 0]))[0])
        raise FormatError(path, f"row {bad + 1}", f"window {w[bad].tolist()} mm is not a depth range")
    return w


def read_lab_detections(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """The lab's detections of a recording (``*_depth.mat``, ``allpeaks``): ``(depth,
    sharpness)``, each (n_frames, n_transducers), depth in mm. Where the lab found no peak it
    stored 0 for both; the depth is NaN there."""
    import scipy.io

    path = Path(path)
    try:
        m = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except Exception as exc:
        raise FormatError(path, None, f"not a readable MATLAB file: {exc}") from None
    peaks = m.get("allpeaks")
    if peaks is None or not hasattr(peaks, "locations") or not hasattr(peaks, "sharpness"):
        raise FormatError(path, None, "holds no allpeaks struct with locations and sharpness (the lab's detections)")
    try:
        loc = np.atleast_2d(np.asarray(peaks.locations, np.float64))
        sharp = np.atleast_2d(np.asarray(peaks.sharpness, np.float64))
    except (TypeError, ValueError):
        raise FormatError(path, "allpeaks", "locations and sharpness must be numeric arrays") from None
    if loc.shape != sharp.shape or loc.ndim != 2:
        raise FormatError(path, "allpeaks", f"locations {loc.shape} and sharpness {sharp.shape} differ in shape")
    depth = np.where((loc == 0) & (sharp == 0), np.nan, loc)
    return depth.T.copy(), sharp.T.copy()
