"""OpenIGTLink against hostile and broken peers, on a real loopback socket: headers declaring huge
bodies never sent, an IMAGE whose whole image is 65535^3, floods of device names, half headers,
too many clients, a fault inside a connection, a client closed while it reconnects. Each closes
(or refuses) that one peer with a reason; memory stays within the configured budget; the server
and every other peer go on."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

import echovox as ev
from echovox.stream.igtl import codec, connection


def rss_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS")


def header(type_: str, name: str, size: int, crc: int = 0, version: int = 1) -> bytes:
    return codec.HEADER.pack(version, type_.encode(), name.encode(), 0, 0, size, crc)


def wait_until(condition, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


def reasons(server) -> list[str]:
    return [r for _, r in server.closed_reasons]


@pytest.fixture
def server():
    s = ev.stream.IgtlServer(port=0, message_timeout=1.0)
    yield s
    s.close()


@pytest.fixture
def listener(server):
    """A well-behaved client that must keep receiving whatever the others do."""
    c = ev.stream.IgtlClient(port=server.port)
    assert server.wait_for_clients(1, 5)
    yield c
    c.close()


def still_serves(server, listener, name: str = "Check") -> None:
    m = np.eye(4)
    m[0, 3] = 7.5
    server.send_transform(name, m)
    got = listener.receive(name, timeout=5)
    assert got is not None and got.matrix[0, 3] == 7.5


def test_headers_declaring_huge_bodies_cost_only_what_arrives(server, listener):
    before = rss_bytes()
    peers = []
    for i in range(3):
        s = socket.create_connection(("127.0.0.1", server.port))
        s.sendall(header("IMAGE", f"Huge{i}", (1 << 30) - 1) + b"\0" * 1000)  # 1 GiB declared, 1000 bytes sent
        peers.append(s)
    assert wait_until(lambda: len(server.clients) == 4)
    time.sleep(0.3)
    grown = rss_bytes() - before
    assert grown < 64 << 20, (
        f"resident memory grew by {grown / 2**20:.0f} MiB"
    )  # three 256 KiB first buffers, not 3 GiB
    assert server.stats()["buffered_bytes"] <= 3 * (256 << 10)
    still_serves(server, listener)
    for s in peers:
        s.close()
    assert wait_until(lambda: len(server.clients) == 1)
    assert wait_until(lambda: server.stats()["buffered_bytes"] == 0)


def test_a_message_over_the_buffer_budget_closes_that_peer(listener):
    with ev.stream.IgtlServer(port=0, max_buffered_bytes=4 << 20) as small:
        good = ev.stream.IgtlClient(port=small.port)
        assert small.wait_for_clients(1, 5)
        s = socket.create_connection(("127.0.0.1", small.port))
        body = b"\0" * (8 << 20)
        try:
            s.sendall(header("STRING", "Big", len(body)) + body)
        except (BrokenPipeError, ConnectionResetError):  # closed by the server as the budget ran out
            pass
        assert wait_until(lambda: any("over the buffer budget" in r for r in reasons(small)))
        small.send_string("Note", "still here")
        assert good.receive("Note", timeout=5).text == "still here"
        assert small.stats()["buffered_bytes"] == 0
        s.close()
        good.close()


def test_an_image_of_65535_cubed_from_one_voxel_closes_that_peer_only(server, listener):
    head = codec.IMAGE_HEADER.pack(1, 1, 3, 2, 1, 65535, 65535, 65535, *([0.0] * 12), 0, 0, 0, 1, 1, 1)
    body = head + b"\x07"
    s = socket.create_connection(("127.0.0.1", server.port))
    s.sendall(header("IMAGE", "Bomb", len(body), ev._core.crc64(body)) + body)
    assert wait_until(lambda: any("over the limit" in r and "Bomb" in r for r in reasons(server)))
    assert wait_until(lambda: len(server.clients) == 1)
    still_serves(server, listener)
    # decoded directly, the same message is refused before anything is allocated
    with pytest.raises(codec.IgtlFormatError, match="over the limit"):
        codec.unpack_body(1, "IMAGE", "Bomb", 0.0, body)
    s.close()


def test_thousands_of_device_names_stay_within_the_caps():
    with ev.stream.IgtlServer(port=0, max_devices=64) as capped:
        flooders = [socket.create_connection(("127.0.0.1", capped.port)) for _ in range(2)]
        assert capped.wait_for_clients(2, 5)
        for k, f in enumerate(flooders):
            f.sendall(b"".join(codec.pack_string(f"D{k}-{i}", "x", 0.0) for i in range(2500)))
        assert wait_until(
            lambda: (
                capped.stats()["received"] + sum(p["refused_devices"] for p in capped.stats()["peers"].values()) == 5000
            ),
            20,
        )
        st = capped.stats()
        assert st["devices"] <= 64 and st["received"] == 32  # each peer its quarter of the names
        assert sorted(p["refused_devices"] for p in st["peers"].values()) == [2484, 2484]
        for f in flooders:
            f.close()
        assert wait_until(lambda: not capped.clients)


def test_a_half_header_is_closed_by_the_message_timeout(server, listener):
    s = socket.create_connection(("127.0.0.1", server.port))
    s.sendall(header("TRANSFORM", "Half", 48)[:30])
    t0 = time.monotonic()
    assert wait_until(lambda: any("no byte in the middle of a message" in r for r in reasons(server)), 5)
    assert 0.9 < time.monotonic() - t0 < 3.0
    still_serves(server, listener)
    s.close()


def test_an_idle_timeout_closes_silent_peers_when_asked():
    with ev.stream.IgtlServer(port=0, idle_timeout=0.5) as strict:
        s = socket.create_connection(("127.0.0.1", strict.port))
        assert wait_until(lambda: any("no message for 0.5 s" in r for r in reasons(strict)), 5)
        s.close()


def test_clients_over_the_cap_are_refused_with_a_reason(listener):
    with ev.stream.IgtlServer(port=0, max_clients=2) as two:
        a, b = ev.stream.IgtlClient(port=two.port), ev.stream.IgtlClient(port=two.port)
        assert two.wait_for_clients(2, 5)
        extra = socket.create_connection(("127.0.0.1", two.port))
        assert wait_until(lambda: any("refused: 2 clients connected already" in r for r in reasons(two)))
        extra.settimeout(5)
        assert extra.recv(1) == b""  # closed at once
        assert len(two.clients) == 2
        two.send_string("Note", "for both")
        assert a.receive("Note", timeout=5) is not None and b.receive("Note", timeout=5) is not None
        for c in (a, b):
            c.close()
        extra.close()


def test_any_fault_in_a_connection_closes_it_with_its_reason(server, listener, monkeypatch):
    real = connection.unpack_body

    def exhausted(version, type_, name, *a, **k):
        if name == "Poison":
            raise MemoryError("Unable to allocate 1.15 TiB")
        return real(version, type_, name, *a, **k)

    monkeypatch.setattr(connection, "unpack_body", exhausted)
    bad = ev.stream.IgtlClient(port=server.port)
    assert server.wait_for_clients(2, 5)
    bad.send_string("Poison", "x")
    assert wait_until(lambda: any("MemoryError" in r for r in reasons(server)))
    assert wait_until(lambda: len(server.clients) == 1)
    assert server.send_string("Note", "one peer") == 1  # the closed one is not counted
    still_serves(server, listener)
    bad.close()


def test_closed_reasons_are_a_bounded_ring(server):
    for _i in range(300):
        s = socket.create_connection(("127.0.0.1", server.port))
        s.sendall(b"\xff" * 58)  # a bad header version
        s.close()
    assert wait_until(lambda: len(server.closed_reasons) == 256)
    time.sleep(0.2)
    assert len(server.closed_reasons) == 256


def test_no_connection_is_made_after_a_reconnecting_client_closes():
    srv = ev.stream.IgtlServer(port=0)
    port = srv.port
    client = ev.stream.IgtlClient(port=port, reconnect=0.05)
    assert srv.wait_for_clients(1, 5)
    srv.close()
    assert wait_until(lambda: not client.connected)
    srv = ev.stream.IgtlServer(port=port)
    try:
        assert srv.wait_for_clients(1, 5)  # it came back
        client.close()
        assert wait_until(lambda: not srv.clients)
        time.sleep(0.5)  # ten reconnect periods
        assert not srv.clients and not client.connected
    finally:
        srv.close()


def test_close_leaves_no_thread_and_no_socket(listener):
    import os

    def fds() -> int:
        return len(os.listdir("/proc/self/fd"))

    threads0, fds0 = threading.active_count(), fds()
    srv = ev.stream.IgtlServer(port=0)
    clients = [ev.stream.IgtlClient(port=srv.port) for _ in range(5)]
    assert srv.wait_for_clients(5, 5)
    for c in clients:
        c.close()
    srv.close()
    assert wait_until(lambda: threading.active_count() == threads0 and fds() == fds0), (
        threading.enumerate(),
        fds(),
        fds0,
    )


def test_the_decoder_raises_only_its_format_error_on_mutated_messages():
    """A seeded campaign of tests/igtl_fuzzing.py (bounded in time): every mutation of a valid
    message of every type and header version decodes or raises IgtlFormatError."""
    from igtl_fuzzing import campaign

    r = campaign(seconds=4.0, seed=7)
    assert r["inputs"] > 5_000 and r["decoded"] > 0 and r["refused"] > 0
    assert not r["findings"], r["findings"][:3]


def test_mutated_messages_through_a_live_socket_close_only_their_peer(server, listener):
    """The fuzzer's inputs sent by peers on loopback: each peer ends with a reason from the
    decoder (or its timeout), none from anything else, and the well-behaved client is served
    throughout."""
    import numpy as np
    from igtl_fuzzing import mutate, seeds

    rng = np.random.default_rng(11)
    pool = seeds()
    for i in range(150):
        s = socket.create_connection(("127.0.0.1", server.port))
        try:
            s.sendall(mutate(pool[i % len(pool)], rng))
        except OSError:  # closed by the server while sending: what a malformed message gets
            pass
        s.close()
        if i % 50 == 49:
            still_serves(server, listener, f"Check{i}")
    assert wait_until(lambda: len(server.clients) == 1, 10)
    expected = (
        "malformed message",
        "closed by the peer",
        "no byte in the middle of a message",
        "receive failed: [Errno",
        "send failed: [Errno",
    )
    unexpected = [r for r in reasons(server) if not r.startswith(expected)]
    assert not unexpected, unexpected[:3]
    still_serves(server, listener)


def test_a_soak_with_hostile_peers_serves_the_good_ones_in_bounded_memory(caplog):
    """tests/igtl_soak.py for a few seconds: three well-behaved clients get every message the
    server wrote to them while three hostile peers attack; memory stays within the budget; no
    thread or socket is left after close()."""
    import logging

    from igtl_soak import soak

    caplog.set_level(logging.ERROR, "echovox.stream.igtl")
    r = soak(6.0)
    assert r["messages_sent"] > 500
    for k in range(3):
        assert r["received"][k] + r["client_dropped"][k] == r["written"][k] > 0, r
    assert sum(r["hostile"].values()) > 30, r["hostile"]
    assert r["buffered_peak_mib"] <= r["budget_mib"]
    assert r["rss_peak_mib"] - r["rss_start_mib"] < r["budget_mib"] + 64, r
    assert r["leaked_threads_fds"] == (0, 0), r


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(max_buffered_bytes=0), "max_buffered_bytes"),
        (dict(max_devices=0), "max_devices"),
        (dict(max_clients=0), "max_clients"),
        (dict(message_timeout=0), "message_timeout"),
        (dict(message_timeout=float("nan")), "message_timeout"),
        (dict(message_timeout=float("inf")), "message_timeout"),
        (dict(idle_timeout=-1), "idle_timeout"),
        (dict(max_devices=2.5), "max_devices"),
    ],
)
def test_bad_limits_are_refused_before_anything_listens(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ev.stream.IgtlServer(port=0, **kwargs)
    if "max_clients" not in kwargs:
        with pytest.raises(ValueError, match=message):
            ev.stream.IgtlClient(port=1, **kwargs)  # refused before it tries to connect
