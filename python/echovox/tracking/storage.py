"""Reading the top level of OpenCV FileStorage files (YAML, JSON, XML) in Python: numbers,
strings, flat sequences and ``opencv-matrix`` nodes, which is what camera calibrations hold.
OpenCV's own parser can corrupt memory on malformed input (a double free seen by the fuzzer),
so echovox never hands it a user's file to read; writing still goes through OpenCV."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from ..io.errors import FormatError

__all__ = ["read_storage"]

_MAX_BYTES = 1 << 24
_MAX_ELEMENTS = 1 << 20
_KEY = re.compile(r"^([A-Za-z_][\w\-]*)\s*:(.*)$")


def read_storage(path) -> dict:
    """The top-level nodes of an OpenCV FileStorage file: {name: float | str | list | ndarray}
    (an ``opencv-matrix`` as a float64 array of its rows x cols, or rows x cols x channels)."""
    p = Path(path)
    try:
        raw = p.read_bytes()[: _MAX_BYTES + 1]
    except OSError as exc:
        raise FormatError(p, None, f"cannot read: {exc.strerror}") from None
    if len(raw) > _MAX_BYTES:
        raise FormatError(p, None, "larger than a camera file can be (16 MiB)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise FormatError(p, None, "not a text file") from None
    head = text.lstrip()
    if head.startswith("{"):
        return _from_json(p, text)
    if head.startswith("<"):
        return _from_xml(p, text)
    return _from_yaml(p, text)


def _matrix(path, name: str, rows, cols, dt, data) -> np.ndarray:
    try:
        r, c = int(rows), int(cols)
        values = np.asarray([float(v) for v in data], dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise FormatError(
            path, name, "an opencv-matrix needs whole rows and cols and a list of numbers as data"
        ) from None
    channels = int(str(dt).strip()[0]) if str(dt).strip()[:1].isdigit() else 1
    if not (0 < r <= 4096 and 0 < c <= 4096 and 0 < channels <= 4) or r * c * channels > _MAX_ELEMENTS:
        raise FormatError(path, name, f"implausible matrix size {r} x {c} x {channels}")
    if values.size != r * c * channels:
        raise FormatError(path, name, f"a {r} x {c} matrix needs {r * c * channels} numbers, got {values.size}")
    return values.reshape((r, c, channels) if channels > 1 else (r, c))


def _value(path, name: str, v):
    if isinstance(v, dict):
        if v.get("type_id") != "opencv-matrix":
            raise FormatError(path, name, "only opencv-matrix mappings are read")
        return _matrix(path, name, v.get("rows"), v.get("cols"), v.get("dt", "d"), v.get("data") or [])
    if isinstance(v, list):
        if len(v) > _MAX_ELEMENTS or not all(isinstance(x, (int, float, str)) and not isinstance(x, bool) for x in v):
            raise FormatError(path, name, "only flat sequences of numbers or strings are read")
        return v
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    if isinstance(v, str):
        return v
    raise FormatError(path, name, f"unsupported value {type(v).__name__}")


def _from_json(path, text: str) -> dict:
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise FormatError(path, None, f"not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise FormatError(path, None, "a FileStorage JSON file holds one object")
    return {k: _value(path, k, v) for k, v in doc.items()}


def _from_xml(path, text: str) -> dict:
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise FormatError(path, None, f"not XML: {exc}") from None
    out = {}
    for el in root:
        name = el.tag
        if el.get("type_id") == "opencv-matrix":
            parts = {c.tag: (c.text or "") for c in el}
            out[name] = _matrix(
                path,
                name,
                parts.get("rows", "").strip() or None,
                parts.get("cols", "").strip() or None,
                parts.get("dt", "d"),
                parts.get("data", "").split(),
            )
        elif len(el):
            raise FormatError(path, name, "only numbers, strings and opencv-matrix nodes are read")
        else:
            out[name] = _scalar_or_list(el.text or "")
    return out


def _scalar_or_list(text: str):
    t = text.strip()
    if t.startswith("[") and t.endswith("]"):
        return [_scalar(x) for x in t[1:-1].split(",") if x.strip()]
    parts = t.split()
    if len(parts) > 1:
        return [_scalar(x) for x in parts]
    return _scalar(t)


def _scalar(text: str):
    t = text.strip()
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "\"'":
        return t[1:-1]
    try:
        return float(t)
    except ValueError:
        return t


def _bracketed(path, name: str, start: str, lines: list[str], i: int) -> tuple[str, int]:
    """A ``[ ... ]`` sequence beginning with ``start`` and going on over the lines from ``i``:
    its text up to and including the ``]``, and the index of the line after it."""
    text = start
    while "]" not in text and i < len(lines):
        text += " " + lines[i].strip()
        i += 1
    if "]" not in text:
        raise FormatError(path, name, "the sequence never closes its ']'")
    return text[: text.index("]") + 1], i


def _from_yaml(path, text: str) -> dict:
    lines = text.splitlines()
    out: dict = {}
    i = 0
    while i < len(lines):
        line = lines[i].split("#", 1)[0].rstrip() if not lines[i].lstrip().startswith(("%", "---")) else ""
        i += 1
        if not line.strip():
            continue
        if line[0].isspace():
            raise FormatError(path, f"line {i}", f"unexpected indented line {line.strip()[:60]!r}")
        m = _KEY.match(line)
        if not m:
            raise FormatError(path, f"line {i}", f"expected 'name: value', got {line.strip()[:60]!r}")
        name, rest = m.group(1), m.group(2).strip()
        if rest.startswith("!!opencv-matrix"):
            block = {}
            while i < len(lines) and lines[i][:1].isspace():
                sub = lines[i].split("#", 1)[0].strip()
                i += 1
                if not sub:
                    continue
                k = _KEY.match(sub)
                if not k:
                    raise FormatError(path, f"line {i}", f"expected a matrix field, got {sub[:60]!r}")
                key, value = k.group(1), k.group(2).strip()
                if value.startswith("["):
                    value, i = _bracketed(path, name, value, lines, i)
                    block[key] = value[1:-1].replace(",", " ").split()
                else:
                    block[key] = value
            out[name] = _matrix(
                path, name, block.get("rows"), block.get("cols"), block.get("dt", "d"), block.get("data") or []
            )
        elif rest.startswith("["):
            rest, i = _bracketed(path, name, rest, lines, i)
            out[name] = _scalar_or_list(rest)
        elif rest.startswith(("{", "!!")):
            raise FormatError(path, name, "only numbers, strings, sequences and opencv-matrix nodes are read")
        else:
            out[name] = _scalar(rest)
    return out
