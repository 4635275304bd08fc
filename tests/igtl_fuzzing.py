"""A seeded, structure-aware mutation fuzzer of echovox's OpenIGTLink decoder: valid messages of
every type (TRANSFORM, IMAGE frames, volumes, components and sub-volumes of every scalar type,
STRING, STATUS, a raw type) in header versions 1 and 2 (extended header and metadata) are
damaged: header and body fields set to extremes, declared sizes inconsistent with the bodies,
truncations and extensions, bad CRCs, flipped and random bytes. Each input goes through what a
connection does (header, size limit, CRC, body) and must decode or raise IgtlFormatError,
nothing else. The suite runs short campaigns (tests/test_igtl_hostile.py), also through a live
socket; a long one runs as

    python tests/igtl_fuzzing.py --inputs 1000000 [--seed 1]

and prints the inputs tried, how many decoded, the time and every finding."""

from __future__ import annotations

import argparse
import struct
import sys
import time

import numpy as np

from echovox import _core
from echovox.stream.igtl import codec

LIMIT = 1 << 26  # the fuzzer's max_message_bytes (and the decoder's whole-image limit)
U16 = [0, 1, 2, 255, 256, 0x7FFF, 0x8000, 0xFFFE, 0xFFFF]
U32 = [0, 1, 12, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF]
U64 = [0, 1, 57, 58, 1 << 30, (1 << 63) - 1, 1 << 63, (1 << 64) - 1]
F32 = [0.0, -0.0, float("nan"), float("inf"), -float("inf"), 3.4e38, 1e-45, -1.0]
#: the IMAGE header (codec.IMAGE_HEADER, 72 bytes): (format, offset, extremes) of its fields
IMAGE_FIELDS = (
    [
        (">H", 0, U16),
        (">B", 2, [0, 1, 3, 255]),
        (">B", 3, [0, 1, 3, 9, 11, 12, 255]),
        (">B", 4, [0, 1, 2, 3]),
        (">B", 5, [0, 1, 2, 255]),
    ]
    + [(">H", o, U16) for o in (6, 8, 10)]
    + [(">f", 12 + 4 * k, F32) for k in range(12)]
    + [(">H", o, U16) for o in (60, 62, 64, 66, 68, 70)]
)


def _v2(packed: bytes, metadata: dict) -> bytes:
    """``packed`` (version 1) as version 2: extended header, content, metadata."""
    version, t, n, sec, frac, size, crc = codec.HEADER.unpack_from(packed)
    content = packed[codec.HEADER_SIZE :]
    entries, values = b"", b""
    for k, v in metadata.items():
        kb, vb = k.encode(), v.encode()
        entries += struct.pack(">HHI", len(kb), 3, len(vb))
        values += kb + vb
    meta_header = struct.pack(">H", len(metadata)) + entries
    body = codec.EXTENDED_HEADER.pack(12, len(meta_header), len(values), 1) + content + meta_header + values
    return codec.HEADER.pack(2, t, n, sec, frac, len(body), _core.crc64(body)) + body


def _sub_volume(name: str) -> bytes:
    """An IMAGE updating a 2 x 3 x 2 part of a 6 x 5 x 4 volume (offset 1, 1, 1)."""
    pixels = np.arange(12, dtype=np.uint16).reshape(2, 3, 2)
    head = codec.IMAGE_HEADER.pack(1, 1, 5, 2, 1, 6, 5, 4, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 2, 3, 2)
    return codec.pack_message("IMAGE", name, head + pixels.astype("<u2").tobytes(), 1.5)


def seeds() -> list[bytes]:
    """Valid messages of every type and both header versions."""
    rng = np.random.default_rng(0)
    m = np.eye(4)
    m[:3, 3] = [1.5, -2.0, 300.0]
    out = [
        codec.pack_transform("ProbeToTracker", m, 1_700_000_000.5),
        codec.pack_string("Note", "tracked", 2.0),
        codec.pack_string("U", "naïve", 2.0),
        codec.pack_status("Status", 1, "ok", 3, "none", 3.0),
        codec.pack_message("POSITION", "Tip", b"\0" * 28, 4.0),
        codec.pack_message("GET_STATUS", "Q", b"", 5.0),
        _sub_volume("Part"),
    ]
    for dtype in codec.SCALAR_CODES:
        out.append(codec.pack_image("Frame", (rng.random((6, 5)) * 100).astype(dtype), (0.2, 0.3, 1.0), None, 6.0))
    out.append(codec.pack_image("Volume", rng.random((3, 4, 5)).astype(np.float32), (1.0, 2.0, 3.0), m, 7.0))
    out.append(
        codec.pack_image("RGB", (rng.random((4, 5, 3)) * 255).astype(np.uint8)[None], (1.0, 1.0, 1.0), None, 8.0)
    )
    out += [_v2(p, {"Units": "mm", "Status": "OK"}) for p in out[:8]]
    out.append(_v2(out[0], {}))
    return out


def decode(data: bytes):
    """What a connection does with ``data`` (a header and its body): the message, or an
    IgtlFormatError; None when the body is shorter than the header declares (the connection
    would wait for the rest)."""
    version, type_, name, timestamp, size, crc = codec.parse_header(data[: codec.HEADER_SIZE])
    if size > LIMIT:
        raise codec.IgtlFormatError("over the limit")
    body = data[codec.HEADER_SIZE : codec.HEADER_SIZE + size]
    if len(body) < size:
        return None
    if _core.crc64(body) != crc:
        raise codec.IgtlFormatError("CRC mismatch")
    return codec.unpack_body(
        version,
        type_,
        name,
        timestamp,
        np.frombuffer(body, np.uint8).copy() if type_ == "IMAGE" else body,
        max_image_bytes=LIMIT,
    )


def _fix(head: bytearray, body: bytearray, rng, size_p: float = 0.8, crc_p: float = 0.85) -> bytes:
    """Header and body joined, the header's size and CRC made to match the body most of the time."""
    fields = list(codec.HEADER.unpack_from(bytes(head)))
    if rng.random() < size_p:
        fields[5] = len(body)
    if rng.random() < crc_p:
        fields[6] = _core.crc64(bytes(body))
    return codec.HEADER.pack(*fields) + bytes(body)


def pick(rng, values):
    return values[int(rng.integers(0, len(values)))]


def _set(buf: bytearray, fmt: str, offset: int, value) -> None:
    if 0 <= offset and offset + struct.calcsize(fmt) <= len(buf):
        struct.pack_into(fmt, buf, offset, value)


def mutate(seed: bytes, rng) -> bytes:
    """One damaged message made from ``seed``."""
    head, body = bytearray(seed[: codec.HEADER_SIZE]), bytearray(seed[codec.HEADER_SIZE :])
    version = struct.unpack_from(">H", head)[0]
    type_ = bytes(head[2:14]).split(b"\0")[0]
    start = 12 if version == 2 else 0  # the content after a version-2 extended header
    for _ in range(int(rng.integers(1, 4))):
        kind = int(rng.integers(0, 11))
        if kind == 0:  # a header field to an extreme
            field = int(rng.integers(0, 4))
            if field == 0:
                _set(head, ">H", 0, pick(rng, U16))
            elif field == 1:
                _set(head, ">Q", 42, pick(rng, U64))
            elif field == 2:
                _set(head, ">Q", 50, pick(rng, U64))
            else:
                head[2:14] = pick(
                    rng, [b"IMAGE", b"TRANSFORM", b"STRING", b"STATUS", b"\xff\xfe", b"", b"\x01IMAGE"]
                ).ljust(12, b"\0")[:12]
        elif (
            kind in (1, 2) and type_ == b"IMAGE"
        ):  # an IMAGE header field: sizes, sub-volume, offsets, type, endian, components
            fmt, offset, values = IMAGE_FIELDS[int(rng.integers(0, len(IMAGE_FIELDS)))]
            _set(body, fmt, start + offset, pick(rng, values) if fmt == ">f" else pick(rng, values))
        elif (
            kind == 3 and version == 2
        ):  # the extended header: its size, the metadata header's and the metadata's sizes
            fmt, offset, values = [(">H", 0, U16), (">H", 2, U16), (">I", 4, U32)][int(rng.integers(0, 3))]
            _set(body, fmt, offset, pick(rng, values))
        elif kind == 4 and type_ in (b"STRING", b"STATUS"):  # a STRING's length or encoding, a STATUS code
            _set(body, ">H", start + int(rng.integers(0, 2)) * 2, pick(rng, U16))
        elif kind == 5:  # truncate
            del body[int(rng.integers(0, len(body) + 1)) :]
        elif kind == 6:  # extend
            body += bytes(rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8))
        elif kind == 7 and body:  # flip bytes
            for _ in range(int(rng.integers(1, 6))):
                body[int(rng.integers(0, len(body)))] ^= 1 << int(rng.integers(0, 8))
        elif kind == 8 and body:  # a random run of bytes
            at = int(rng.integers(0, len(body)))
            n = int(rng.integers(1, 16))
            body[at : at + n] = bytes(rng.integers(0, 256, n, dtype=np.uint8))
        elif kind == 9:  # header bytes flipped (the size and CRC kept as they are)
            head[int(rng.integers(0, codec.HEADER_SIZE))] ^= 1 << int(rng.integers(0, 8))
            return bytes(head) + bytes(body)
        elif kind == 10:  # all random
            return bytes(rng.integers(0, 256, int(rng.integers(58, 200)), dtype=np.uint8))
    return _fix(head, body, rng)


def campaign(inputs: int | None = None, seconds: float | None = None, seed: int = 1) -> dict:
    """Runs until ``inputs`` inputs or ``seconds`` pass; {"inputs", "decoded", "refused",
    "incomplete", "seconds", "findings": [(exception type, message, input hex)]} (distinct by
    type and message start)."""
    rng = np.random.default_rng(seed)
    pool = seeds()
    for s in pool:  # the seeds themselves decode
        decode(s)
    t0 = time.monotonic()
    counts = {"decoded": 0, "refused": 0, "incomplete": 0}
    findings: dict = {}
    n = 0
    while (inputs is None or n < inputs) and (seconds is None or time.monotonic() - t0 < seconds):
        data = mutate(pool[int(rng.integers(0, len(pool)))], rng)
        n += 1
        try:
            counts["incomplete" if decode(data) is None else "decoded"] += 1
        except codec.IgtlFormatError:
            counts["refused"] += 1
        except Exception as exc:  # a finding: anything else escaped the decoder
            key = (type(exc).__name__, str(exc)[:60])
            findings.setdefault(key, (type(exc).__name__, str(exc), data.hex()))
    return {"inputs": n, **counts, "seconds": time.monotonic() - t0, "findings": list(findings.values())}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--inputs", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    r = campaign(inputs=a.inputs, seed=a.seed)
    print(
        f"{r['inputs']} inputs in {r['seconds']:.1f} s (seed {a.seed}): {r['decoded']} decoded, {r['refused']} refused "
        f"with IgtlFormatError, "
        f"{r['incomplete']} shorter than declared; {len(r['findings'])} findings"
    )
    for name, message, data in r["findings"]:
        print(f"  {name}: {message[:200]}\n    input {data[:400]}")
    return 1 if r["findings"] else 0


if __name__ == "__main__":
    sys.exit(main())
