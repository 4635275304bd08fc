"""Minimal PNG reading and writing (8- and 16-bit greyscale, 8-bit RGB / RGBA, non-interlaced),
for importance masks and slice images, without an imaging library."""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np

from .errors import FormatError
from .._checks import ArrayLike, PathLike

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


def read_png(path: PathLike) -> np.ndarray:
    """(H, W) or (H, W, C) array of the image (uint8, or uint16 for 16-bit files)."""
    path = Path(os.fspath(path))
    data = path.read_bytes()
    if not data.startswith(_SIGNATURE):
        raise FormatError(path, "signature", "not a PNG file")
    pos, header, idat = 8, None, []
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos : pos + 8])
        body = data[pos + 8 : pos + 8 + length]
        if len(body) != length:
            raise FormatError(path, kind.decode("latin-1"), "chunk is truncated")
        pos += 12 + length
        if kind == b"IHDR":
            if len(body) != 13:
                raise FormatError(path, "IHDR", f"expected 13 bytes, got {len(body)}")
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if header is None:
        raise FormatError(path, "IHDR", "missing")
    width, height, depth, color, _, _, interlace = header
    if color not in _CHANNELS or depth not in (8, 16) or interlace:
        raise FormatError(path, "IHDR", f"unsupported PNG (colour type {color}, depth {depth}, interlace {interlace})")
    ch = _CHANNELS[color]
    bpp = ch * depth // 8
    stride = width * bpp
    expected = height * (stride + 1)
    if not 0 < width <= 1 << 20 or not 0 < height <= 1 << 20 or expected > 1 << 32:
        raise FormatError(path, "IHDR", f"implausible image size {width} x {height}")
    try:
        raw = zlib.decompressobj().decompress(b"".join(idat), expected + 1)  # never more than the image can hold
    except zlib.error as exc:
        raise FormatError(path, "IDAT", f"corrupt image data: {exc}") from None
    if len(raw) != height * (stride + 1):
        raise FormatError(path, "IDAT", f"expected {height * (stride + 1)} bytes, got {len(raw)}")
    rows = np.frombuffer(raw, np.uint8).reshape(height, stride + 1)
    out = np.zeros((height, stride), np.int32)
    prev = np.zeros(stride, np.int32)
    for y in range(height):
        f, line = rows[y, 0], rows[y, 1:].astype(np.int32)
        if f == 0:
            cur = line
        elif f == 1:
            cur = line.copy()
            for i in range(bpp, stride):
                cur[i] = (cur[i] + cur[i - bpp]) & 255
        elif f == 2:
            cur = (line + prev) & 255
        elif f == 3:
            cur = line.copy()
            for i in range(stride):
                left = cur[i - bpp] if i >= bpp else 0
                cur[i] = (cur[i] + ((left + prev[i]) >> 1)) & 255
        elif f == 4:
            cur = line.copy()
            for i in range(stride):
                a = cur[i - bpp] if i >= bpp else 0
                b = prev[i]
                c = prev[i - bpp] if i >= bpp else 0
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if (pa <= pb and pa <= pc) else (b if pb <= pc else c)
                cur[i] = (cur[i] + pred) & 255
        else:
            raise FormatError(path, "IDAT", f"unknown filter type {f} on row {y}")
        out[y] = cur
        prev = cur
    img = out.astype(np.uint8)
    if depth == 16:
        img = img.reshape(height, width * ch, 2)
        img = (img[..., 0].astype(np.uint16) << 8) | img[..., 1]
    img = img.reshape(height, width, ch)
    return img[..., 0] if ch == 1 else img


def write_png(path: PathLike, image: ArrayLike) -> None:
    """Writes a (H, W) or (H, W, 3 | 4) uint8 array, or an (H, W) uint16 one (16-bit greyscale,
    as depth sensors write them), filter 0, zlib level 6."""
    img = np.ascontiguousarray(image)
    sixteen = img.dtype == np.uint16 and img.ndim == 2
    if not sixteen and (
        img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (3, 4))
    ):
        raise ValueError(
            f"write_png takes (H, W) or (H, W, 3|4) uint8 arrays or (H, W) uint16 ones, got {img.dtype} {img.shape}"
        )
    h, w = img.shape[:2]
    color = 0 if img.ndim == 2 else (2 if img.shape[2] == 3 else 6)
    rows = img.astype(">u2").view(np.uint8).reshape(h, -1) if sixteen else img.reshape(h, -1)
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rows], axis=1).tobytes()

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    blob = _SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16 if sixteen else 8, color, 0, 0, 0))
    blob += chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    from .atomic import write_bytes

    write_bytes(path, blob)
