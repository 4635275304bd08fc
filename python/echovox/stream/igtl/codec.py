"""OpenIGTLink messages to and from bytes: the 58-byte header (header version 1, or 2 with the
extended header and metadata of protocol 3), the CRC-64 of the body (ECMA-182, in the engine),
and the bodies of TRANSFORM, IMAGE, STRING and STATUS. Other types are kept as raw bodies.

echovox writes this codec itself rather than use pyigtl's messages: pyigtl does not check the
CRC of what it receives, reads a numpy image's axes its own way (a (616, 820) array arrives at
the C++ library as 1 x 820 x 616) and computes CRCs in Python. pyigtl is the independent
implementation the tests and benchmarks talk to.

Image axes follow OpenIGTLink and 3D Slicer: a frame W pixels wide and H high, a numpy (H, W)
array, is sent as (i, j, k) = (W, H, 1); a volume's ``Volume.data`` (z, y, x) as (x, y, z); the
numpy array's C order is the message's pixel order (i fastest). The message's matrix holds the
i, j, k directions scaled by the spacing and the position of the image's centre (the library's
and Slicer's reading); echovox speaks in IJK-to-RAS terms: the 4x4 matrix taking voxel indices
(i, j, k) to millimetres, voxel (0, 0, 0) at its translation.
"""

from __future__ import annotations

import struct
import sys
from dataclasses import dataclass, field

import numpy as np

from ... import _core

__all__ = [
    "IgtlMessage",
    "IgtlFormatError",
    "HEADER_SIZE",
    "pack_transform",
    "pack_image",
    "pack_string",
    "pack_status",
    "pack_message",
    "parse_header",
    "unpack_body",
    "ijk_to_ras_of",
    "STATUS_OK",
]

HEADER = struct.Struct(">H12s20sIIQQ")
HEADER_SIZE = HEADER.size  # 58
IMAGE_HEADER = struct.Struct(">HBBBB3H12f3H3H")  # 72 bytes
EXTENDED_HEADER = struct.Struct(">HHII")  # 12 bytes
_TWELVE_FLOATS = struct.Struct(">12f")  # a TRANSFORM body
STATUS_OK = 1

#: OpenIGTLink scalar type codes
SCALAR_TYPES = {
    2: np.int8,
    3: np.uint8,
    4: np.int16,
    5: np.uint16,
    6: np.int32,
    7: np.uint32,
    10: np.float32,
    11: np.float64,
}
SCALAR_CODES = {np.dtype(t): c for c, t in SCALAR_TYPES.items()}
ENDIAN_BIG, ENDIAN_LITTLE = 1, 2
ASCII, UTF8 = 3, 106


class IgtlFormatError(ValueError):
    """A message that breaks the OpenIGTLink format (its reason says how)."""


@dataclass(frozen=True, eq=False)
class IgtlMessage:
    """One OpenIGTLink message received: ``type`` ("TRANSFORM", "IMAGE", "STRING", "STATUS" or
    another type, kept as ``body``), ``name`` (the device name) and ``timestamp`` (seconds since
    1970, 0.0 when the sender left it unset). TRANSFORM: ``matrix`` 4x4 float64. IMAGE:
    ``image`` (H, W) for a single-slice frame, else (z, y, x), a last axis for components;
    ``spacing`` (i, j, k) mm and ``matrix`` the IJK-to-RAS 4x4 (voxel (0, 0, 0) at its
    translation). STRING: ``text``. STATUS: ``code``, ``subcode``, ``error_name`` and ``text``.
    ``metadata``: the key/value pairs of a version-2 header."""

    type: str
    name: str
    timestamp: float
    matrix: np.ndarray | None = None
    image: np.ndarray | None = None
    spacing: tuple | None = None
    text: str | None = None
    code: int | None = None
    subcode: int | None = None
    error_name: str | None = None
    metadata: dict = field(default_factory=dict)
    body: bytes | None = field(default=None, repr=False)

    def __repr__(self) -> str:
        def short(text):
            return repr(text if text is None or len(text) <= 80 else text[:77] + "...")

        what = {
            "TRANSFORM": lambda: "matrix",
            "IMAGE": lambda: f"image {self.image.shape} {self.image.dtype}",
            "STRING": lambda: short(self.text),
            "STATUS": lambda: f"code {self.code} {self.error_name!r} {short(self.text)}",
        }.get(self.type, lambda: f"{len(self.body or b'')} bytes")()
        return f"IgtlMessage({self.type} {self.name[:40]!r} at {self.timestamp:.6f}: {what})"


def _name(text: str, size: int, what: str) -> bytes:
    if not isinstance(text, str):
        raise TypeError(f"{what} must be a str, got {type(text).__name__}")
    if not text.isascii():
        raise ValueError(f"{what} must be ASCII, got {text!r}")
    b = text.encode("ascii")
    if len(b) > size:
        raise ValueError(f"{what} must be at most {size} characters, got {len(b)} ({text!r})")
    return b


def _timestamp(t) -> tuple[int, int]:
    if t is None:
        import time

        t = time.time()
    t = float(t)
    if not (np.isfinite(t) and 0.0 <= t < 2.0**32):
        raise ValueError(f"timestamp must be seconds since 1970 in [0, 2**32), got {t}")
    seconds = int(t)
    frac = min(int(round((t - seconds) * 2.0**32)), 2**32 - 1)
    return seconds, frac


def pack_message(type_: str, name: str, content: bytes, timestamp: float | None = None) -> bytes:
    """A version-1 message of ``content`` with its header (CRC-64 of the body)."""
    t = _name(type_, 12, "the message type")
    n = _name(name, 20, "the device name")
    seconds, frac = _timestamp(timestamp)
    return HEADER.pack(1, t, n, seconds, frac, len(content), _core.crc64(content)) + content


def _matrix(m, what: str) -> np.ndarray:
    a = np.asarray(m, dtype=np.float64)
    if a.shape != (4, 4):
        raise ValueError(f"{what} must be a 4x4 matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite")
    if not np.allclose(a[3], [0, 0, 0, 1], atol=1e-9):
        raise ValueError(f"{what} must have a last row of 0, 0, 0, 1 (OpenIGTLink carries the upper 3x4), got {a[3]}")
    return a


def pack_transform(name: str, matrix, timestamp: float | None = None) -> bytes:
    """A TRANSFORM message: the 3x4 upper part of ``matrix`` as twelve big-endian float32,
    column by column (R11 R21 R31 R12 ... TX TY TZ)."""
    m = _matrix(matrix, "matrix")
    values = np.concatenate([m[:3, :3].T.ravel(), m[:3, 3]]).astype(">f4")
    return pack_message("TRANSFORM", name, values.tobytes(), timestamp)


def _image_axes(image) -> tuple[np.ndarray, tuple[int, int, int], int]:
    a = np.asarray(image)
    if a.dtype not in SCALAR_CODES:
        raise TypeError(f"image must be of dtype {', '.join(sorted(str(d) for d in SCALAR_CODES))}, got {a.dtype}")
    if a.ndim == 2:
        (h, w), comps = a.shape, 1
        size = (w, h, 1)
    elif a.ndim == 3:
        (z, y, x), comps = a.shape, 1
        size = (x, y, z)
    elif a.ndim == 4:
        z, y, x, comps = a.shape
        size = (x, y, z)
    else:
        raise ValueError(f"image must be (H, W), (z, y, x) or (z, y, x, components), got shape {a.shape}")
    if not (0 < comps < 256) or any(not 0 < s < 65536 for s in size):
        raise ValueError(f"image dimensions must be 1..65535 (components 1..255), got {a.shape}")
    return np.ascontiguousarray(a), size, comps


def pack_image(
    name: str, image, spacing=(1.0, 1.0, 1.0), image_to_reference=None, timestamp: float | None = None
) -> bytes:
    """An IMAGE message of ``image`` ((H, W) frame, (z, y, x) volume or (z, y, x, c) with
    components; uint8, int8, uint16, int16, uint32, int32, float32 or float64, sent in this
    machine's byte order), its IJK-to-RAS matrix ``image_to_reference @ diag(spacing, 1)``
    (``image_to_reference`` 4x4, identity by default: the image's own axes; PLUS's
    ImageToReference maps pixels to mm, so it goes with the default spacing)."""
    a, size, comps = _image_axes(image)
    s = np.asarray(spacing, dtype=np.float64)
    if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"spacing must be three positive finite numbers (i, j, k mm), got {spacing!r}")
    m = np.eye(4) if image_to_reference is None else _matrix(image_to_reference, "image_to_reference")
    ijk = m @ np.diag([s[0], s[1], s[2], 1.0])
    if abs(np.linalg.det(ijk[:3, :3])) <= 0:
        raise ValueError("image_to_reference with spacing must be invertible")
    # the centre of the image: voxel (size - 1) / 2
    centre = ijk @ np.array([(size[0] - 1) / 2, (size[1] - 1) / 2, (size[2] - 1) / 2, 1.0])
    directions = [ijk[:3, k] for k in range(3)]
    endian = ENDIAN_LITTLE if sys.byteorder == "little" else ENDIAN_BIG
    head = IMAGE_HEADER.pack(
        1,
        comps,
        SCALAR_CODES[a.dtype],
        endian,
        1,
        *size,
        *directions[0],
        *directions[1],
        *directions[2],
        *centre[:3],
        0,
        0,
        0,
        *size,
    )
    return pack_message("IMAGE", name, head + a.tobytes(), timestamp)


def pack_string(name: str, text: str, timestamp: float | None = None) -> bytes:
    """A STRING message (US-ASCII when the text is, else UTF-8; at most 65,535 bytes)."""
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    b = text.encode("utf-8")
    if len(b) > 65535:
        raise ValueError(f"a STRING message holds at most 65,535 bytes, got {len(b)}")
    return pack_message("STRING", name, struct.pack(">HH", ASCII if text.isascii() else UTF8, len(b)) + b, timestamp)


def pack_status(
    name: str,
    code: int = STATUS_OK,
    text: str = "",
    subcode: int = 0,
    error_name: str = "",
    timestamp: float | None = None,
) -> bytes:
    """A STATUS message: ``code`` (1 OK, 0 invalid, 2 unknown error, ...), ``subcode``, an
    ``error_name`` of at most 20 characters and the status ``text``."""
    if not 0 <= int(code) < 65536:
        raise ValueError(f"code must be 0..65535, got {code}")
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    body = (
        struct.pack(">Hq20s", int(code), int(subcode), _name(error_name, 20, "error_name"))
        + text.encode("utf-8")
        + b"\0"
    )
    return pack_message("STATUS", name, body, timestamp)


def _text(b: bytes, where: str) -> str:
    try:
        return b.split(b"\0", 1)[0].decode("ascii")
    except UnicodeDecodeError:
        raise IgtlFormatError(f"{where} is not ASCII") from None


def parse_header(header: bytes) -> tuple[int, str, str, float, int, int]:
    """(header version, type, device name, timestamp, body size, CRC) of a 58-byte header."""
    if len(header) != HEADER_SIZE:
        raise IgtlFormatError(f"a header is {HEADER_SIZE} bytes, got {len(header)}")
    version, t, n, seconds, frac, size, crc = HEADER.unpack(header)
    if version not in (1, 2):
        raise IgtlFormatError(f"header version {version} (1 or 2 expected)")
    type_ = _text(t, "the message type")
    if not type_ or not type_.isprintable():
        raise IgtlFormatError(f"message type {t!r} is empty or not printable")
    return version, type_, _text(n, "the device name"), seconds + frac / 2.0**32, size, crc


def _metadata(raw: bytes, count_and_entries: bytes) -> dict:
    if len(count_and_entries) < 2:
        return {}
    (count,) = struct.unpack_from(">H", count_and_entries)
    out, at = {}, 0
    if len(count_and_entries) < 2 + 8 * count:
        raise IgtlFormatError("the metadata header is shorter than its entry count")
    for i in range(count):
        ksize, encoding, vsize = struct.unpack_from(">HHI", count_and_entries, 2 + 8 * i)
        key, value = raw[at : at + ksize], raw[at + ksize : at + ksize + vsize]
        if at + ksize + vsize > len(raw):
            raise IgtlFormatError("metadata runs past the end of the message")
        at += ksize + vsize
        out[key.decode("utf-8", "replace")] = value.decode("utf-8" if encoding == UTF8 else "ascii", "replace")
    return out


def ijk_to_ras_of(directions, centre, size) -> tuple[np.ndarray, tuple]:
    """The IJK-to-RAS 4x4 and the spacing of an IMAGE header's scaled directions (3 x 3,
    one per column), centre and size."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(directions, dtype=np.float64).T
    spacing = tuple(float(v) for v in np.linalg.norm(m[:3, :3], axis=0))
    m[:3, 3] = np.asarray(centre, dtype=np.float64) - m[:3, :3] @ ((np.asarray(size, dtype=np.float64) - 1) / 2)
    return m, spacing


def _image(content, where: str, max_image_bytes: int) -> dict:
    if len(content) < IMAGE_HEADER.size:
        raise IgtlFormatError(f"{where}: an IMAGE body has a {IMAGE_HEADER.size}-byte header, got {len(content)} bytes")
    v = IMAGE_HEADER.unpack_from(content)
    _, comps, scalar, endian, _coord = v[:5]
    size, f, offset, sub = v[5:8], v[8:20], v[20:23], v[23:26]
    if scalar not in SCALAR_TYPES:
        raise IgtlFormatError(f"{where}: scalar type {scalar} is not one of {sorted(SCALAR_TYPES)}")
    if endian not in (ENDIAN_BIG, ENDIAN_LITTLE):
        raise IgtlFormatError(f"{where}: endian {endian} (1 big, 2 little expected)")
    if comps < 1 or any(s < 1 for s in size) or any(o + s > n for o, s, n in zip(offset, sub, size)):
        raise IgtlFormatError(f"{where}: size {size}, components {comps}, sub-volume {sub} at {offset} do not fit")
    dtype = np.dtype(SCALAR_TYPES[scalar]).newbyteorder(">" if endian == ENDIAN_BIG else "<")
    n = sub[0] * sub[1] * sub[2] * comps
    if len(content) - IMAGE_HEADER.size != n * dtype.itemsize:
        raise IgtlFormatError(
            f"{where}: {sub[0]} x {sub[1]} x {sub[2]} x {comps} {dtype.name} pixels need {n * dtype.itemsize} bytes, "
            f"the body holds {len(content) - IMAGE_HEADER.size}"
        )
    full_bytes = size[0] * size[1] * size[2] * comps * dtype.itemsize
    if full_bytes > max_image_bytes:
        raise IgtlFormatError(
            f"{where}: a {size[0]} x {size[1]} x {size[2]} x {comps} {dtype.name} image of {full_bytes} bytes "
            f"is over the limit of {max_image_bytes}"
        )
    pixels = np.frombuffer(content, dtype=dtype, count=n, offset=IMAGE_HEADER.size)
    if not (
        pixels.flags.writeable and pixels.flags.aligned and pixels.dtype.isnative
    ):  # else the received buffer is the image
        pixels = pixels.astype(dtype.newbyteorder("="), copy=True)
    shape = (sub[2], sub[1], sub[0]) + ((comps,) if comps > 1 else ())
    image = pixels.reshape(shape)
    if tuple(sub) != tuple(size):
        full = np.zeros((size[2], size[1], size[0]) + ((comps,) if comps > 1 else ()), dtype=image.dtype)
        full[offset[2] : offset[2] + sub[2], offset[1] : offset[1] + sub[1], offset[0] : offset[0] + sub[0]] = image
        image = full
    if size[2] == 1:
        image = image[0]
    with np.errstate(invalid="ignore", over="ignore"):  # non-finite directions give a non-finite matrix, as sent
        matrix, spacing = ijk_to_ras_of([f[0:3], f[3:6], f[6:9]], f[9:12], size)
    return {"image": image, "matrix": matrix, "spacing": spacing}


def unpack_body(
    version: int, type_: str, name: str, timestamp: float, body, max_image_bytes: int = 1 << 30
) -> IgtlMessage:
    """The message of a body (bytes, or a uint8 array that an IMAGE's pixels may then share)
    whose header (and CRC) were checked. An IMAGE whose whole image (a sub-volume is filled out
    to it) would be over ``max_image_bytes`` is refused before anything is allocated."""
    where = f"{type_} message {name!r}"
    metadata = {}
    if type_ != "IMAGE" and not isinstance(body, bytes):
        body = bytes(body)
    content = body
    if version == 2:
        if len(body) < EXTENDED_HEADER.size:
            raise IgtlFormatError(
                f"{where}: a version-2 body starts with a 12-byte extended header, got {len(body)} bytes"
            )
        ext_size, meta_header, meta_size, _ = EXTENDED_HEADER.unpack_from(body)
        end = len(body) - meta_header - meta_size
        if ext_size < EXTENDED_HEADER.size or end < ext_size:
            raise IgtlFormatError(
                f"{where}: extended header of {ext_size} bytes and metadata of {meta_header} + {meta_size} do not fit "
                f"a {len(body)}-byte body"
            )
        content = body[ext_size:end]
        metadata = _metadata(bytes(body[end + meta_header :]), bytes(body[end : end + meta_header]))
    fields: dict = {}
    if type_ == "TRANSFORM":
        if len(content) < 48:
            raise IgtlFormatError(f"{where}: a TRANSFORM body is 48 bytes, got {len(content)}")
        v = np.array(
            _TWELVE_FLOATS.unpack_from(content)
        )  # through Python floats: a NaN sent is a NaN received, without a warning
        m = np.eye(4)
        m[:3, :3] = v[:9].reshape(3, 3).T
        m[:3, 3] = v[9:]
        fields["matrix"] = m
    elif type_ == "IMAGE":
        fields = _image(content, where, max_image_bytes)
    elif type_ == "STRING":
        if len(content) < 4:
            raise IgtlFormatError(
                f"{where}: a STRING body starts with 4 bytes of encoding and length, got {len(content)}"
            )
        encoding, length = struct.unpack_from(">HH", content)
        if len(content) < 4 + length:
            raise IgtlFormatError(f"{where}: says {length} bytes of text, holds {len(content) - 4}")
        fields["text"] = content[4 : 4 + length].decode("utf-8" if encoding == UTF8 else "ascii", "replace")
    elif type_ == "STATUS":
        if len(content) < 30:
            raise IgtlFormatError(f"{where}: a STATUS body is at least 30 bytes, got {len(content)}")
        code, subcode, error = struct.unpack_from(">Hq20s", content)
        fields.update(
            code=code,
            subcode=subcode,
            error_name=error.split(b"\0", 1)[0].decode("ascii", "replace"),
            text=content[30:].split(b"\0", 1)[0].decode("utf-8", "replace"),
        )
    else:
        fields["body"] = bytes(content)
    return IgtlMessage(type=type_, name=name, timestamp=timestamp, metadata=metadata, **fields)
