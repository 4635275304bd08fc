"""OpenIGTLink on loopback, echovox's server and client beside pyigtl's, each pair in this one
process, taking turns:

- TRANSFORM round trip: the client sends a TRANSFORM "Ping", the server's echo thread sends it
  back as "Pong", the client waits for it: median and 99th percentile over the round trips;
- IMAGE throughput: the server sends 820 x 616 uint8 frames (a B-mode frame's size) as fast as
  its send call returns (pyigtl: `send_message(wait=True)`, its outgoing queue otherwise drops
  beyond 100; echovox's queues made deep enough to drop none), the client takes each one;
  frames per second until the last arrives, and how
  many arrived (pyigtl keeps only the newest message per device, so its count is the frames
  its reader saw before the next one replaced them).

    python benches/igtl.py [--round-trips 2000] [--frames 300] [--rounds 3]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import echovox as ev  # noqa: E402
from compare import cpu_features  # noqa: E402

FRAME = (np.arange(616 * 820) % 251).astype(np.uint8).reshape(616, 820)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def echovox_round_trips(n: int) -> list[float]:
    with ev.stream.IgtlServer(port=0) as server, ev.stream.IgtlClient(port=server.port) as client:
        server.wait_for_clients(1, 5)
        stop = threading.Event()

        def echo():
            while not stop.is_set():
                m = server.receive("Ping", timeout=0.1)
                if m is not None:
                    server.send_transform("Pong", m.matrix, timestamp=m.timestamp)

        t = threading.Thread(target=echo, daemon=True)
        t.start()
        m, times = np.eye(4), []
        for i in range(n + 50):
            start = time.perf_counter()
            client.send_transform("Ping", m, timestamp=float(i))
            back = client.receive("Pong", timeout=5)
            times.append(time.perf_counter() - start)
            assert back is not None and back.timestamp == float(i)
        stop.set()
        t.join()
    return times[50:]


def pyigtl_round_trips(n: int) -> list[float]:
    import pyigtl

    port = free_port()
    server = pyigtl.OpenIGTLinkServer(port=port, local_server=True)
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)
    while not server.is_connected():
        time.sleep(0.01)
    stop = threading.Event()

    def echo():
        while not stop.is_set():
            m = server.wait_for_message("Ping", timeout=0.1)
            if m is not None:
                server.send_message(
                    pyigtl.TransformMessage(m.matrix, timestamp=m.timestamp, device_name="Pong"), wait=False
                )

    t = threading.Thread(target=echo, daemon=True)
    t.start()
    times = []
    try:
        for i in range(n + 50):
            start = time.perf_counter()
            client.send_message(pyigtl.TransformMessage(np.eye(4), timestamp=float(i), device_name="Ping"), wait=False)
            while True:
                back = client.wait_for_message("Pong", timeout=5)
                assert back is not None
                if back.timestamp == float(i):
                    break
            times.append(time.perf_counter() - start)
    finally:
        stop.set()
        t.join()
        client.stop()
        server.stop()
    return times[50:]


def echovox_images(n: int) -> tuple[float, int]:
    # queues deep enough that no frame is dropped: the rate is of frames delivered
    with (
        ev.stream.IgtlServer(port=0, send_depth=n + 1) as server,
        ev.stream.IgtlClient(port=server.port, queue_depth=n + 1) as client,
    ):
        server.wait_for_clients(1, 5)
        got = [0]
        done = threading.Event()

        def read():
            while got[0] < n:
                m = client.receive("Image", timeout=10)
                if m is None:
                    break
                got[0] += 1
                if m.timestamp == float(n):
                    break
            done.set()

        t = threading.Thread(target=read, daemon=True)
        t.start()
        start = time.perf_counter()
        for i in range(1, n + 1):
            server.send_image("Image", FRAME, spacing=(0.2, 0.2, 1.0), timestamp=float(i))
        done.wait(60)
        elapsed = time.perf_counter() - start
        t.join()
    return n / elapsed, got[0]


def pyigtl_images(n: int) -> tuple[float, int]:
    import pyigtl

    port = free_port()
    server = pyigtl.OpenIGTLinkServer(port=port, local_server=True)
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)
    while not server.is_connected():
        time.sleep(0.01)
    seen = [0]
    done = threading.Event()

    def read():
        while not done.is_set():
            m = client.wait_for_message("Image", timeout=10)
            if m is None:
                break
            seen[0] += 1
            if m.timestamp == float(n):
                done.set()

    t = threading.Thread(target=read, daemon=True)
    t.start()
    start = time.perf_counter()
    try:
        for i in range(1, n + 1):
            server.send_message(pyigtl.ImageMessage(FRAME, timestamp=float(i), device_name="Image"), wait=True)
        done.wait(60)
        elapsed = time.perf_counter() - start
    finally:
        done.set()
        t.join()
        client.stop()
        server.stop()
    return n / elapsed, seen[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--round-trips", type=int, default=2000)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    import pyigtl

    print(
        f"CPU: {cpu_features()}; pyigtl {getattr(pyigtl, '__version__', '?')}; loopback, one process per pair of "
        f"endpoints"
    )
    trips = {"echovox": [], "pyigtl": []}
    rates = {"echovox": [], "pyigtl": []}
    counts = {"echovox": [], "pyigtl": []}
    for _ in range(args.rounds):
        trips["echovox"] += echovox_round_trips(args.round_trips)
        trips["pyigtl"] += pyigtl_round_trips(max(args.round_trips // 10, 50))
        for name, f in (("echovox", echovox_images), ("pyigtl", pyigtl_images)):
            r, c = f(args.frames)
            rates[name].append(r)
            counts[name].append(c)
    for name, t in trips.items():
        t = np.array(t) * 1e6
        print(
            f"TRANSFORM round trip, {name}: median {np.median(t):.0f} us, p99 {np.percentile(t, 99):.0f} us over "
            f"{len(t)}"
        )
    for name in rates:
        print(
            f"IMAGE 820 x 616 uint8, {name}: {statistics.median(rates[name]):.0f} frames/s (rounds "
            f"{', '.join(f'{r:.0f}' for r in rates[name])}); "
            f"frames the reader received of {args.frames}: {counts[name]}"
        )
    e, p = np.median(np.array(trips["echovox"])), np.median(np.array(trips["pyigtl"]))
    print(
        f"ratios: round trip pyigtl / echovox {p / e:.1f}x; frames/s echovox / pyigtl "
        f"{statistics.median(rates['echovox']) / statistics.median(rates['pyigtl']):.1f}x"
    )


if __name__ == "__main__":
    main()
