"""An OpenIGTLink server (as PLUS Server and 3D Slicer's OpenIGTLinkIF are): listens on
loopback by default, accepts any number of clients, sends each message to all of them and
receives from all of them into one set of per-device queues."""

from __future__ import annotations

import ipaddress
import socket
import threading
from collections import deque

from .connection import Connection, log
from .endpoint import DEFAULTS, Endpoint, _positive_int

__all__ = ["IgtlServer"]


def _check_host(host: str, allow_remote: bool) -> str:
    if not isinstance(host, str) or not host:
        raise ValueError(f"host must be a non-empty str, got {host!r}")
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback and not allow_remote:
        raise ValueError(
            f"host {host!r} is not a loopback address; pass allow_remote=True to listen on another interface"
        )
    return host


def _check_port(port, allow_zero: bool = True) -> int:
    if not isinstance(port, int) or isinstance(port, bool) or not ((0 if allow_zero else 1) <= port <= 65535):
        raise ValueError(f"port must be an int in {0 if allow_zero else 1}..65535, got {port!r}")
    return port


class IgtlServer(Endpoint):
    """An OpenIGTLink server on ``host``:``port`` (18944, Slicer's default; 0 picks a free
    port, read back from ``.port``). Loopback only unless ``allow_remote=True``.

    ``send_*`` go to every connected client; ``receive`` returns what any client sent. Each
    device keeps at most ``queue_depth`` received messages (a slow reader loses the oldest,
    counted in :meth:`stats`), each client at most ``send_depth`` messages waiting to be
    written (a slow client loses the oldest, counted; the others are not held up). A
    malformed message (bad header, CRC mismatch, a body over ``max_message_bytes``, a body
    that does not parse), a stalled one (``message_timeout``, ``idle_timeout``), one over the
    buffer budget or any other fault closes that client's connection only, with the reason
    logged on the ``echovox.stream.igtl`` logger and kept in :attr:`closed_reasons` (the last
    256). At most ``max_clients`` clients: more are refused, with a reason there too. The
    limits and their defaults: :data:`echovox.stream.igtl.endpoint.DEFAULTS`."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 18944,
        allow_remote: bool = False,
        queue_depth: int = DEFAULTS["queue_depth"],
        send_depth: int = DEFAULTS["send_depth"],
        max_message_bytes: int = DEFAULTS["max_message_bytes"],
        check_crc: bool = True,
        max_buffered_bytes: int = DEFAULTS["max_buffered_bytes"],
        max_devices: int = DEFAULTS["max_devices"],
        message_timeout: float = DEFAULTS["message_timeout"],
        idle_timeout: float | None = None,
        max_clients: int = DEFAULTS["max_clients"],
    ):
        super().__init__(
            queue_depth, send_depth, max_message_bytes, max_buffered_bytes, max_devices, message_timeout, idle_timeout
        )
        self.host = _check_host(host, allow_remote)
        self.check_crc = bool(check_crc)
        self.max_clients = _positive_int(max_clients, "max_clients")
        self._clients: list[Connection] = []
        self._lock = threading.Lock()
        self._connected = threading.Condition(self._lock)
        self.closed_reasons: deque[tuple[str, str]] = deque(maxlen=256)
        self._listener = socket.create_server((self.host, _check_port(port)), reuse_port=False)
        self._listener.settimeout(0.2)
        self.port = self._listener.getsockname()[1]
        self._stop = threading.Event()
        self._acceptor = threading.Thread(target=self._accept_loop, name=f"igtl-accept {self.port}", daemon=True)
        self._acceptor.start()

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                sock, addr = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            peer = f"{addr[0]}:{addr[1]}"
            with self._connected:
                full = len(self._clients) >= self.max_clients
                if full:
                    self.closed_reasons.append(
                        (peer, f"refused: {self.max_clients} clients connected already (max_clients)")
                    )
            if full:
                log.warning("OpenIGTLink client %s refused: %d clients connected already", peer, self.max_clients)
                sock.close()
                continue
            try:
                c = Connection(
                    sock,
                    peer,
                    self._inbox,
                    self._limits,
                    self._budget,
                    self.send_depth,
                    on_close=self._forget,
                    check_crc=self.check_crc,
                )
            except Exception as exc:  # no thread to be had, the socket gone already: this client only
                log.warning("OpenIGTLink client %s not served: %s", peer, exc)
                sock.close()
                continue
            with self._connected:
                if c.closed.is_set():  # closed before it was listed (its on_close found nothing to remove)
                    continue
                self._clients.append(c)
                self._connected.notify_all()
            log.info("OpenIGTLink client %s connected to port %d", peer, self.port)

    def _forget(self, c: Connection, reason: str) -> None:
        with self._connected:
            if c in self._clients:
                self._clients.remove(c)
            self.closed_reasons.append((c.peer, reason))
            self._connected.notify_all()

    def _connections(self) -> list:
        with self._lock:
            return list(self._clients)

    @property
    def clients(self) -> list[str]:
        """The connected clients' addresses (host:port)."""
        return [c.peer for c in self._connections()]

    def wait_for_clients(self, n: int = 1, timeout: float | None = 10.0) -> bool:
        """Waits until at least ``n`` clients are connected (True) or ``timeout`` passes."""
        with self._connected:
            return self._connected.wait_for(lambda: len(self._clients) >= n, timeout)

    def close(self) -> None:
        """Stops listening and closes every client's connection."""
        self._stop.set()
        try:
            self._listener.close()
        except OSError:
            pass
        self._acceptor.join(timeout=2.0)  # no connection is made after this
        closing = self._connections()
        for c in closing:
            c.close("server closed")
        for c in closing:
            c.join(timeout=2.0)

    def __repr__(self) -> str:
        return f"IgtlServer({self.host}:{self.port}, {len(self._connections())} clients)"
