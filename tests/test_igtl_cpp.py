"""Interoperability with the reference C++ OpenIGTLink library (Debian's libopenigtlink-dev):
echovox receives the example TrackerServer's transforms and ImagerServer's images (from
Debian's openigtlink-examples, built from their sources), the example ReceiveClient receives
what echovox sends, and igtl_dump (tests/igtl_cpp, built on the same library) shows that what
the library decodes is what echovox sent, bit for bit. Skipped where cmake or the library are
not installed (the README's test command installs them)."""

from __future__ import annotations

import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import echovox as ev

HERE = Path(__file__).resolve().parent
EXAMPLES = Path("/usr/share/doc/openigtlink-examples/examples")


@pytest.fixture(scope="module")
def programs(tmp_path_factory) -> Path:
    if (
        shutil.which("cmake") is None
        or not (EXAMPLES / "Tracker" / "TrackerServer.cxx").exists()
        or not list(Path("/usr/lib").glob("**/OpenIGTLinkConfig.cmake"))
    ):
        pytest.skip(
            "the C++ OpenIGTLink library, its examples or cmake are not installed (apt-get install cmake "
            "libopenigtlink-dev openigtlink-examples)"
        )
    build = tmp_path_factory.mktemp("igtl_cpp")
    for cmd in (
        ["cmake", "-S", str(HERE / "igtl_cpp"), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"],
        ["cmake", "--build", str(build), "-j", "2"],
    ):
        r = subprocess.run(cmd, capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr
    return build


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connect_when_listening(port: int, timeout: float = 10.0, **kw) -> ev.stream.IgtlClient:
    deadline = time.time() + timeout
    while True:
        try:
            return ev.stream.IgtlClient(port=port, connect_timeout=1.0, **kw)
        except ConnectionError:
            if time.time() > deadline:
                raise
            time.sleep(0.05)


def printed_matrices(text: str) -> list[np.ndarray]:
    """igtl::PrintMatrix's blocks of four comma-separated rows between rules."""
    blocks = re.findall(r"=============\n((?:.*\n){4})=============", text)
    return [np.array([[float(v) for v in row.split(",")] for row in b.strip().splitlines()]) for b in blocks]


def test_echovox_receives_the_example_tracker_servers_transforms(programs):
    port = free_port()
    proc = subprocess.Popen(
        ["stdbuf", "-o0", str(programs / "TrackerServer"), str(port), "100"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        c = connect_when_listening(port)
        got = [c.receive("Tracker", timeout=5) for _ in range(20)]
        c.close()
    finally:
        proc.kill()
        out = proc.communicate()[0]
    printed = printed_matrices(out)
    assert len(printed) >= 20 and all(m is not None and m.type == "TRANSFORM" for m in got)
    for m, p in zip(got, printed):
        # PrintMatrix shows six significant digits
        np.testing.assert_allclose(m.matrix, p, rtol=1e-5, atol=2e-6)
        np.testing.assert_allclose(m.matrix[:3, :3] @ m.matrix[:3, :3].T, np.eye(3), atol=1e-5)


def test_echovox_receives_the_example_imager_servers_images(programs):
    port = free_port()
    images = EXAMPLES / "Imager" / "img"
    proc = subprocess.Popen(
        [str(programs / "ImagerServer"), str(port), "50", str(images)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        c = connect_when_listening(port)
        got = [c.receive("ImagerClient", timeout=5) for _ in range(6)]
        c.close()
    finally:
        proc.kill()
        proc.wait()
    # the server sends igtlTestImage1..5 in turn, 256 x 256 uint8 at 1 x 1 x 5 mm, its matrix
    # flipping j about the image centre (the centre at the origin)
    want_ijk = np.array([[1.0, 0, 0, -127.5], [0, -1.0, 0, 127.5], [0, 0, 5.0, 0], [0, 0, 0, 1]])
    for i, m in enumerate(got):
        raw = np.fromfile(images / f"igtlTestImage{i % 5 + 1}.raw", dtype=np.uint8).reshape(256, 256)
        assert m.image.dtype == np.uint8 and np.array_equal(m.image, raw)
        assert m.spacing == (1.0, 1.0, 5.0)
        np.testing.assert_array_equal(m.matrix, want_ijk)


def test_the_example_receive_client_reads_what_echovox_sends(programs):
    with ev.stream.IgtlServer(port=0) as server:
        proc = subprocess.Popen(
            [str(programs / "ReceiveClient"), "127.0.0.1", str(server.port)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            assert server.wait_for_clients(1, 10)
            m = np.array([[0.0, -1, 0, 12.5], [1, 0, 0, -3.25], [0, 0, 1, 100.0], [0, 0, 0, 1]])
            server.send_transform("ProbeToTracker", m, timestamp=1_700_000_000.5)
            frame = (np.arange(616 * 820) % 253).astype(np.uint8).reshape(616, 820)
            server.send_image("Image", frame, spacing=(0.2, 0.25, 1.0))
            server.send_status("Status", code=1, text="tracking", error_name="OK")
            server.send_string("Note", "recorded")
            assert server.flush(10)
            time.sleep(0.3)
        finally:
            server.close()
            out = proc.communicate(timeout=10)[0]
    # the example prints each message only when its CRC checks out
    assert "Receiving TRANSFORM data type." in out and "Receiving IMAGE data type." in out
    np.testing.assert_allclose(printed_matrices(out)[0], m, atol=1e-6)
    assert "Time stamp: 1700000000.500000000" in out
    assert (
        "Device Name           : Image" in out
        and "Dimensions            : (820, 616, 1)" in out
        and "Spacing               : (0.2, 0.25, 1)" in out
    )
    assert "Code      : 1" in out and "Error Name: OK" in out and "Status    : tracking" in out
    assert "String: recorded" in out


def float_bits(values) -> str:
    return "".join(f"{v:08x}" for v in np.asarray(values, dtype=np.float32).view(np.uint32))


def test_the_library_decodes_echovox_messages_bit_for_bit(programs, tmp_path):
    rng = np.random.default_rng(11)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = q * np.sign(np.linalg.det(q))
    m[:3, 3] = rng.uniform(-300, 300, 3)
    frame = rng.integers(0, 256, (616, 820), dtype=np.uint8)
    volume = rng.normal(size=(7, 9, 11)).astype(np.float32)
    shorts = rng.integers(0, 65535, (5, 6, 4), dtype=np.uint16)
    ijk = np.eye(4)
    ijk[:3, :3] = m[:3, :3]
    ijk[:3, 3] = [10.0, -20.0, 30.0]
    with ev.stream.IgtlServer(port=0) as server:
        proc = subprocess.Popen(
            [str(programs / "igtl_dump"), "127.0.0.1", str(server.port), "6", str(tmp_path / "px")],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert server.wait_for_clients(1, 10)
        server.send_transform("ProbeToTracker", m, timestamp=1_700_000_123.125)
        server.send_image("Frame", frame, spacing=(0.2, 0.3, 1.0), image_to_reference=ijk)
        server.send_image("Volume", volume, spacing=(0.5, 0.5, 0.8))
        server.send_image("Shorts", shorts)
        server.send_string("Text", "déjà vu")
        server.send_status("Status", code=13, text="not tracking", subcode=-42, error_name="LOST")
        out, err = proc.communicate(timeout=20)
    lines = out.strip().splitlines()
    assert proc.returncode == 0 and len(lines) == 6, out + err
    f = {k: v for k, v in (tok.split("=", 1) for tok in lines[0].split()[1:])}
    assert f["crc"] == "ok" and f["name"] == "ProbeToTracker" and f["ts"] == f"1700000123:{2**29}"
    assert f["m"] == float_bits(np.concatenate([m[:3, :3].T.ravel(), m[:3, 3]]))
    for line, (name, image, spacing, to_ref) in zip(
        lines[1:4],
        [
            ("Frame", frame, (0.2, 0.3, 1.0), ijk),
            ("Volume", volume, (0.5, 0.5, 0.8), np.eye(4)),
            ("Shorts", shorts, (1.0, 1.0, 1.0), np.eye(4)),
        ],
    ):
        f = {k: v for k, v in (tok.split("=", 1) for tok in line.split()[1:])}
        size = (image.shape[1], image.shape[0], 1) if image.ndim == 2 else image.shape[::-1]
        assert (
            f["crc"] == "ok"
            and f["name"] == name
            and f["size"] == ",".join(map(str, size))
            and f["comps"] == "1"
            and f["endian"] == "2"
        )
        assert Path(f["pixels"]).read_bytes() == image.tobytes()
        full = to_ref @ np.diag([*spacing, 1.0])
        centre = full @ np.array([(size[0] - 1) / 2, (size[1] - 1) / 2, (size[2] - 1) / 2, 1.0])
        # the centre as sent (float32), exactly; spacing and directions as the library
        # recomputes them from the scaled directions (float32 roundings)
        assert f["origin"] == float_bits(centre[:3])
        got_spacing = np.frombuffer(bytes.fromhex(f["spacing"]), dtype=">f4")
        np.testing.assert_allclose(got_spacing, spacing, rtol=3e-7)
        normals = np.frombuffer(bytes.fromhex(f["normals"]), dtype=">f4").reshape(3, 3)
        np.testing.assert_allclose(normals, to_ref[:3, :3], atol=3e-7)  # GetNormals: column a the a-th direction
    f = {k: v for k, v in (tok.split("=", 1) for tok in lines[4].split()[1:])}
    assert f["crc"] == "ok" and f["encoding"] == "106" and bytes.fromhex(f["text"]).decode("utf-8") == "déjà vu"
    f = {k: v for k, v in (tok.split("=", 1) for tok in lines[5].split()[1:])}
    assert f["crc"] == "ok" and f["code"] == "13" and f["subcode"] == "-42"
    assert bytes.fromhex(f["error"]) == b"LOST" and bytes.fromhex(f["text"]) == b"not tracking"
