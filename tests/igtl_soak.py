"""A soak of echovox's OpenIGTLink server on loopback: it streams images and transforms to
well-behaved clients while hostile peers connect and disconnect, declare huge bodies and stop,
send half messages, floods of device names, garbage and fuzzed messages. Every well-behaved
client must get every message the server wrote to it (or its own bounded queue's counted drops),
the process's resident memory must stay within the server's buffer budget plus a margin, and
after close() no thread or socket may be left. The suite runs it for seconds
(tests/test_igtl_hostile.py); a long run:

    python tests/igtl_soak.py --seconds 180

prints the figures recorded in benches/RESULTS.md."""

from __future__ import annotations

import argparse
import os
import socket
import sys
import threading
import time
from collections import Counter

import numpy as np

import echovox as ev
from echovox.stream.igtl import codec

BUDGET = 64 << 20  # the server's max_buffered_bytes in the soak


def rss_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def _hostile(port: int, stop: threading.Event, rng, tally: Counter) -> None:
    from igtl_fuzzing import mutate, seeds

    pool = seeds()
    while not stop.is_set():
        kind = ["connect", "huge", "half", "names", "garbage", "fuzz"][int(rng.integers(0, 6))]
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=2)
        except OSError:
            tally["refused at connect"] += 1
            continue
        try:
            if kind == "huge":  # 1 GiB declared, a little sent, then silence until the timeout
                s.sendall(codec.HEADER.pack(1, b"IMAGE", b"Huge", 0, 0, (1 << 30) - 1, 0) + os.urandom(4096))
                stop.wait(0.3)
            elif kind == "half":
                s.sendall(codec.pack_transform("Half", np.eye(4), 1.0)[: int(rng.integers(1, 100))])
                stop.wait(0.3)
            elif kind == "names":
                s.sendall(
                    b"".join(codec.pack_string(f"N{int(rng.integers(0, 1 << 30))}", "x", 0.0) for _ in range(500))
                )
            elif kind == "garbage":
                s.sendall(os.urandom(int(rng.integers(1, 4096))))
            elif kind == "fuzz":
                s.sendall(b"".join(mutate(pool[int(rng.integers(0, len(pool)))], rng) for _ in range(5)))
            tally[kind] += 1
        except OSError:
            tally[kind + " (closed by the server while sending)"] += 1
        finally:
            s.close()


def soak(seconds: float, good: int = 3, hostile: int = 3, rate: float = 200.0, seed: int = 1) -> dict:
    """Runs the soak for ``seconds``; the figures (see the module's description)."""
    threads0, fds0, rss0 = threading.active_count(), _fds(), rss_bytes()
    server = ev.stream.IgtlServer(port=0, message_timeout=0.5, max_buffered_bytes=BUDGET)
    clients = [ev.stream.IgtlClient(port=server.port, queue_depth=256) for _ in range(good)]
    assert server.wait_for_clients(good, 10)
    names = [f"{c._conn.sock.getsockname()[0]}:{c._conn.sock.getsockname()[1]}" for c in clients]
    got = [0] * good
    stop, done = threading.Event(), threading.Event()

    def read(k: int) -> None:
        while not done.is_set():
            if clients[k].receive(timeout=0.1) is not None:
                got[k] += 1

    readers = [threading.Thread(target=read, args=(k,), daemon=True) for k in range(good)]
    tally: Counter = Counter()
    attackers = [
        threading.Thread(target=_hostile, args=(server.port, stop, np.random.default_rng(seed + k), tally), daemon=True)
        for k in range(hostile)
    ]
    for t in readers + attackers:
        t.start()
    rng = np.random.default_rng(seed)
    frame = (rng.random((240, 320)) * 255).astype(np.uint8)
    pose = np.eye(4)
    peak = rss0
    t0 = time.monotonic()
    sent = 0
    while time.monotonic() - t0 < seconds:
        pose[0, 3] = sent * 0.01
        server.send_transform("ProbeToReference", pose, timestamp=1.0 + sent / rate)
        server.send_image("Image", frame, image_to_reference=pose, timestamp=1.0 + sent / rate)
        sent += 2
        if sent % 20 == 0:
            peak = max(peak, rss_bytes())
        time.sleep(1 / rate)
    stop.set()
    for t in attackers:
        t.join(10)
    server.flush(30)
    stats = server.stats()
    written = [stats["peers"].get(n, {}).get("sent", 0) for n in names]
    server_dropped = [stats["peers"].get(n, {}).get("dropped", 0) for n in names]
    end = time.monotonic() + 30
    while time.monotonic() < end and any(
        got[k] + sum(clients[k].stats()["dropped"].values()) < written[k] for k in range(good)
    ):
        time.sleep(0.05)
    done.set()
    for t in readers:
        t.join(5)
    client_dropped = [sum(c.stats()["dropped"].values()) for c in clients]
    reasons = Counter(
        r.split(":")[0] if not r.startswith("malformed") else "malformed message" for _, r in server.closed_reasons
    )
    for c in clients:
        c.close()
    peak_buffered = server.stats()["buffered_peak_bytes"]
    server.close()
    leaked = None
    end = time.monotonic() + 10
    while time.monotonic() < end:
        leaked = (threading.active_count() - threads0, _fds() - fds0)
        if leaked == (0, 0):
            break
        time.sleep(0.05)
    return {
        "seconds": seconds,
        "messages_sent": sent,
        "written": written,
        "received": list(got),
        "client_dropped": client_dropped,
        "server_dropped": server_dropped,
        "hostile": dict(tally),
        "closed_reasons_last_256": dict(reasons),
        "rss_start_mib": rss0 / 2**20,
        "rss_peak_mib": peak / 2**20,
        "buffered_peak_mib": peak_buffered / 2**20,
        "budget_mib": BUDGET / 2**20,
        "leaked_threads_fds": leaked,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    import logging

    logging.getLogger("echovox.stream.igtl").setLevel(logging.ERROR)  # a line per malformed message otherwise
    r = soak(a.seconds, seed=a.seed)
    for k, v in r.items():
        print(f"{k}: {v:.1f}" if isinstance(v, float) else f"{k}: {v}")
    ok = all(g + d == w for g, d, w in zip(r["received"], r["client_dropped"], r["written"])) and r[
        "leaked_threads_fds"
    ] == (0, 0)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
