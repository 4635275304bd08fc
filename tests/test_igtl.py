"""OpenIGTLink on loopback: echovox's server and client against each other and against pyigtl
(an independent implementation), queue limits, malformed and oversized messages, several
clients, a client that goes away and comes back."""

from __future__ import annotations

import os
import socket
import struct
import time

import numpy as np
import pytest

import echovox as ev
from echovox.stream.igtl import codec

pyigtl = pytest.importorskip("pyigtl")

FRAME = (np.arange(616 * 820, dtype=np.int64) * 7 % 251).astype(np.uint8).reshape(616, 820)


def rigid(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = q * np.sign(np.linalg.det(q))
    m[:3, 3] = rng.uniform(-200, 200, 3)
    return m


@pytest.fixture
def server():
    s = ev.stream.IgtlServer(port=0)
    yield s
    s.close()


def test_crc64_equals_pyigtls():
    for n in (0, 1, 7, 8, 9, 1000, 505_121):
        data = os.urandom(n)
        assert ev._core.crc64(data) == pyigtl.messages.CRC64(data)
    arr = np.frombuffer(os.urandom(4099), np.uint8)
    assert (
        ev._core.crc64(arr)
        == ev._core.crc64(arr.tobytes())
        == ev._core.crc64(arr[2000:].tobytes(), ev._core.crc64(arr[:2000].tobytes()))
    )


def test_pyigtl_client_receives_what_echovox_sends(server):
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", server.port)
    try:
        assert server.wait_for_clients(1, 5)
        m = rigid(1)
        assert server.send_transform("ProbeToTracker", m, timestamp=1_700_000_000.25) == 1
        ijk = rigid(2)
        server.send_image("Image", FRAME, spacing=(0.2, 0.25, 1.0), image_to_reference=ijk)
        server.send_string("Note", "tracked and calibrated")
        t = client.wait_for_message("ProbeToTracker", timeout=5)
        np.testing.assert_array_equal(t.matrix, m.astype(np.float32).astype(np.float64))
        assert t.timestamp == pytest.approx(1_700_000_000.25, abs=1e-6)
        img = client.wait_for_message("Image", timeout=5)
        # pyigtl reads a (k, j, i) array: our (H, W) frame as (1, H, W), W pixels along i
        assert img.image.shape == (1, 616, 820) and np.array_equal(img.image[0], FRAME)
        want = ijk @ np.diag([0.2, 0.25, 1.0, 1.0])
        np.testing.assert_allclose(img.ijk_to_world_matrix, want, atol=2e-4)
        assert client.wait_for_message("Note", timeout=5).string == "tracked and calibrated"
    finally:
        client.stop()


def test_echovox_receives_what_pyigtl_sends():
    peer = pyigtl.OpenIGTLinkServer(port=_free_port(), local_server=True)
    try:
        c = ev.stream.IgtlClient(port=peer.port)
        deadline = time.time() + 5
        while not peer.is_connected() and time.time() < deadline:
            time.sleep(0.01)
        m = rigid(3)
        peer.send_message(pyigtl.TransformMessage(m, device_name="NeedleToTracker", timestamp=1234.5), wait=True)
        volume = (np.arange(4 * 5 * 6) * 37 % 65535).astype(np.uint16).reshape(4, 5, 6)
        ijk = np.diag([0.5, 0.6, 0.7, 1.0])
        ijk[:3, 3] = [10, -20, 30]
        peer.send_message(pyigtl.ImageMessage(volume, ijk_to_world_matrix=ijk, device_name="Volume"), wait=True)
        peer.send_message(pyigtl.StringMessage("hello", device_name="Text"), wait=True)  # pyigtl 0.3 cannot send UTF-8
        t = c.receive("NeedleToTracker", timeout=5)
        assert t.type == "TRANSFORM" and t.timestamp == pytest.approx(1234.5, abs=1e-6)
        np.testing.assert_array_equal(t.matrix, m.astype(np.float32).astype(np.float64))
        v = c.receive("Volume", timeout=5)
        assert v.image.dtype == np.uint16 and v.image.shape == (4, 5, 6) and np.array_equal(v.image, volume)
        np.testing.assert_allclose(v.matrix, ijk, atol=1e-5)
        assert v.spacing == pytest.approx((0.5, 0.6, 0.7))
        assert c.receive("Text", timeout=5).text == "hello"
        c.close()
    finally:
        peer.stop()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_echovox_to_echovox_every_type_and_dtype(server):
    with ev.stream.IgtlClient(port=server.port) as c:
        assert server.wait_for_clients(1, 5)
        for dtype in (np.uint8, np.int8, np.uint16, np.int16, np.int32, np.uint32, np.float32, np.float64):
            vol = (np.arange(3 * 4 * 5) - 20).astype(dtype).reshape(3, 4, 5)
            server.send_image(f"V{np.dtype(dtype).name}", vol, spacing=(0.3, 0.4, 0.5), image_to_reference=rigid(4))
        rgb = np.arange(1 * 6 * 7 * 3, dtype=np.uint8).reshape(1, 6, 7, 3)
        server.send_image("Color", rgb)
        server.send_status("Status", code=1, text="all well", subcode=-3, error_name="OK")
        server.send_transform("T", rigid(5), timestamp=0.5)
        server.send_string("Text", "déjà vu")
        for dtype in (np.uint8, np.int8, np.uint16, np.int16, np.int32, np.uint32, np.float32, np.float64):
            got = c.receive(f"V{np.dtype(dtype).name}", timeout=5)
            assert got.image.dtype == dtype and np.array_equal(
                got.image, (np.arange(60) - 20).astype(dtype).reshape(3, 4, 5)
            )
            want = rigid(4) @ np.diag([0.3, 0.4, 0.5, 1.0])
            np.testing.assert_allclose(got.matrix, want, atol=1e-4)
        assert np.array_equal(c.receive("Color", timeout=5).image, rgb[0])
        s = c.receive("Status", timeout=5)
        assert (s.code, s.subcode, s.error_name, s.text) == (1, -3, "OK", "all well")
        t = c.receive("T", timeout=5)
        assert t.timestamp == 0.5
        assert c.receive("Text", timeout=5).text == "déjà vu"
        # any device, in arrival order; nothing more: None on time-out
        assert c.receive(timeout=0.05) is None


def test_several_clients_and_a_malformed_one(server, caplog):
    good = [ev.stream.IgtlClient(port=server.port) for _ in range(2)]
    bad = socket.create_connection(("127.0.0.1", server.port))
    try:
        assert server.wait_for_clients(3, 5)
        # a TRANSFORM whose body does not match its CRC
        packed = bytearray(codec.pack_transform("Bad", np.eye(4)))
        packed[-1] ^= 0xFF
        with caplog.at_level("WARNING", logger="echovox.stream.igtl"):
            bad.sendall(packed)
            deadline = time.time() + 5
            while len(server.clients) > 2 and time.time() < deadline:
                time.sleep(0.01)
        assert len(server.clients) == 2
        assert any("CRC mismatch" in reason for _, reason in server.closed_reasons)
        assert any("CRC mismatch" in r.getMessage() for r in caplog.records)
        assert bad.recv(10) == b""  # the server closed that connection
        # the others and the server carry on, both ways
        assert server.send_transform("P", rigid(6)) == 2
        for c in good:
            np.testing.assert_allclose(c.receive("P", timeout=5).matrix, rigid(6), atol=1e-4)
        good[0].send_string("Hello", "from 0")
        assert server.receive("Hello", timeout=5).text == "from 0"
    finally:
        bad.close()
        for c in good:
            c.close()


@pytest.mark.parametrize("garbage", ["header", "oversized", "short image"])
def test_malformed_headers_and_bodies_close_only_that_connection(garbage):
    with ev.stream.IgtlServer(port=0, max_message_bytes=1 << 20) as server:
        keep = ev.stream.IgtlClient(port=server.port)
        bad = socket.create_connection(("127.0.0.1", server.port))
        assert server.wait_for_clients(2, 5)
        if garbage == "header":
            bad.sendall(struct.pack(">H12s20sIIQQ", 9, b"TRANSFORM", b"x", 0, 0, 48, 0) + b"\0" * 48)
            reason = "header version 9"
        elif garbage == "oversized":
            bad.sendall(struct.pack(">H12s20sIIQQ", 1, b"IMAGE", b"huge", 0, 0, 1 << 30, 0))
            reason = "over the limit"
        else:
            body = codec.pack_image("Short", FRAME[:10, :10])[codec.HEADER_SIZE :][:-5]
            bad.sendall(
                struct.pack(">H12s20sIIQQ", 1, b"IMAGE", b"Short", 0, 0, len(body), ev._core.crc64(body)) + body
            )
            reason = "pixels need"
        deadline = time.time() + 5
        while len(server.clients) > 1 and time.time() < deadline:
            time.sleep(0.01)
        assert [r for _, r in server.closed_reasons if reason in r], server.closed_reasons
        assert server.send_string("Still", "here") == 1 and keep.receive("Still", timeout=5).text == "here"
        keep.close()
        bad.close()


def test_queue_depth_drops_the_oldest_and_counts(server):
    with ev.stream.IgtlClient(port=server.port, queue_depth=5) as c:
        assert server.wait_for_clients(1, 5)
        for i in range(12):
            server.send_transform("Probe", np.eye(4), timestamp=100.0 + i)
        server.send_transform("Other", np.eye(4), timestamp=1.0)
        assert server.flush(5)
        deadline = time.time() + 5
        while c.stats()["received"] < 13 and time.time() < deadline:
            time.sleep(0.01)
        st = c.stats()
        assert st["received"] == 13 and st["dropped"] == {"Probe": 7} and st["waiting"] == {"Probe": 5, "Other": 1}
        # the newest five are kept, in order; the other device is not affected
        assert [c.receive("Probe", timeout=1).timestamp for _ in range(5)] == [107.0, 108.0, 109.0, 110.0, 111.0]
        assert c.receive("Other", timeout=1).timestamp == 1.0


def test_client_reconnects_to_a_server_that_comes_back():
    port = _free_port()
    first = ev.stream.IgtlServer(port=port)
    c = ev.stream.IgtlClient(port=port, reconnect=0.05)
    assert first.wait_for_clients(1, 5)
    first.send_string("A", "one")
    assert c.receive("A", timeout=5).text == "one"
    first.close()
    deadline = time.time() + 5
    while c.connected and time.time() < deadline:
        time.sleep(0.01)
    assert not c.connected and c.reason is not None
    second = ev.stream.IgtlServer(port=port)
    try:
        assert c.wait_connected(10) and second.wait_for_clients(1, 5)
        second.send_string("A", "two")
        assert c.receive("A", timeout=5).text == "two" and c.connections_made >= 2
        # and a server keeps serving a client that leaves and comes back
        c.close()
        again = ev.stream.IgtlClient(port=port)
        assert again.wait_connected(10)
        # the server may not have seen the first client leave, nor accepted the new one, when
        # the new one's connect returns: a message sent before it is accepted is (rightly) not
        # its, so send until one arrives
        deadline, got = time.time() + 10, None
        while got is None and time.time() < deadline:
            second.send_string("A", "three")
            got = again.receive("A", timeout=0.2)
        assert got is not None and got.text == "three"
        again.close()
    finally:
        second.close()


def test_bad_arguments_raise_clear_errors(server):
    with pytest.raises(ValueError, match="loopback"):
        ev.stream.IgtlServer(host="0.0.0.0", port=0)
    with pytest.raises(ValueError, match="port"):
        ev.stream.IgtlServer(port=70000)
    with pytest.raises(ConnectionError, match="cannot connect"):
        ev.stream.IgtlClient(port=_free_port(), connect_timeout=0.5)
    with pytest.raises(ValueError, match="queue_depth"):
        ev.stream.IgtlServer(port=0, queue_depth=0)
    with pytest.raises(ValueError, match="4x4"):
        server.send_transform("T", np.eye(3))
    with pytest.raises(ValueError, match="last row"):
        server.send_transform("T", np.ones((4, 4)))
    with pytest.raises(ValueError, match="at most 20"):
        server.send_transform("a_device_name_far_too_long", np.eye(4))
    with pytest.raises(TypeError, match="dtype"):
        server.send_image("I", np.zeros((4, 4), dtype=np.complex64))
    with pytest.raises(ValueError, match="spacing"):
        server.send_image("I", np.zeros((4, 4), np.uint8), spacing=(1, 0, 1))
    with pytest.raises(ValueError, match="shape"):
        server.send_image("I", np.zeros(4, np.uint8))
    with pytest.raises(ValueError, match="timeout"):
        server.receive(timeout=-1)
    with pytest.raises(ValueError, match="timestamp"):
        server.send_string("S", "x", timestamp=-5)
