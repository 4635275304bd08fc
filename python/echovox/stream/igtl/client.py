"""An OpenIGTLink client (as Slicer connects to PLUS Server), optionally reconnecting when
the server goes away."""

from __future__ import annotations

import socket
import threading
import time

from .connection import Connection, log
from .endpoint import DEFAULTS, Endpoint
from .server import _check_port

__all__ = ["IgtlClient"]


class IgtlClient(Endpoint):
    """A connection to the OpenIGTLink server at ``host``:``port``, made within
    ``connect_timeout`` seconds (ConnectionError otherwise). ``send_*`` go to the server,
    ``receive`` returns what it sent (``queue_depth`` per device, the oldest dropped first,
    counted). With ``reconnect`` (seconds between attempts) a lost connection is made again in
    the background (never after :meth:`close`); otherwise ``connected`` turns False and the
    reason stays in ``reason``. The limits on what the server may make it hold are those of
    :class:`IgtlServer`."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 18944,
        connect_timeout: float = 5.0,
        reconnect: float | None = None,
        queue_depth: int = DEFAULTS["queue_depth"],
        send_depth: int = DEFAULTS["send_depth"],
        max_message_bytes: int = DEFAULTS["max_message_bytes"],
        check_crc: bool = True,
        max_buffered_bytes: int = DEFAULTS["max_buffered_bytes"],
        max_devices: int = DEFAULTS["max_devices"],
        message_timeout: float = DEFAULTS["message_timeout"],
        idle_timeout: float | None = None,
    ):
        super().__init__(
            queue_depth, send_depth, max_message_bytes, max_buffered_bytes, max_devices, message_timeout, idle_timeout
        )
        if not isinstance(host, str) or not host:
            raise ValueError(f"host must be a non-empty str, got {host!r}")
        if not (isinstance(connect_timeout, (int, float)) and connect_timeout > 0):
            raise ValueError(f"connect_timeout must be > 0 seconds, got {connect_timeout!r}")
        if reconnect is not None and not (isinstance(reconnect, (int, float)) and reconnect > 0):
            raise ValueError(f"reconnect must be None or > 0 seconds, got {reconnect!r}")
        self.host, self.port = host, _check_port(port, allow_zero=False)
        self.connect_timeout, self.reconnect, self.check_crc = float(connect_timeout), reconnect, bool(check_crc)
        self._reason: str | None = None
        self.connections_made = 0
        self._conn: Connection | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._watcher = None
        self._connect()
        if reconnect is not None:
            self._watcher = threading.Thread(
                target=self._reconnect_loop, name=f"igtl-reconnect {host}:{port}", daemon=True
            )
            self._watcher.start()

    def _connect(self) -> None:
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
        except OSError as exc:
            raise ConnectionError(
                f"cannot connect to the OpenIGTLink server at {self.host}:{self.port}: {exc}"
            ) from None
        c = Connection(
            sock,
            f"{self.host}:{self.port}",
            self._inbox,
            self._limits,
            self._budget,
            self.send_depth,
            on_close=self._lost,
            check_crc=self.check_crc,
        )
        with self._lock:
            if self._stop.is_set():  # closed while this connection was being made: it is not kept
                stale = c
            else:
                stale, self._conn = None, c
                self.connections_made += 1
        if stale is not None:
            stale.close("client closed")
            stale.join(2.0)

    def _lost(self, c: Connection, reason: str) -> None:
        self._reason = reason

    @property
    def reason(self) -> str | None:
        """Why the last connection ended (None while the first is up)."""
        with self._lock:
            c = self._conn
        if c is not None and c.closed.is_set():  # its reason is set before it reads as closed
            return c.reason
        return self._reason

    def _reconnect_loop(self) -> None:
        while not self._stop.wait(self.reconnect):
            if self.connected:
                continue
            try:
                self._connect()
                log.info("OpenIGTLink client reconnected to %s:%d", self.host, self.port)
            except ConnectionError:
                pass

    @property
    def connected(self) -> bool:
        """Whether the connection is up now."""
        with self._lock:
            return self._conn is not None and not self._conn.closed.is_set()

    def wait_connected(self, timeout: float = 10.0) -> bool:
        """Waits until connected (True) or ``timeout`` passes (reconnecting clients)."""
        end = time.monotonic() + timeout
        while not self.connected:
            if time.monotonic() >= end:
                return False
            time.sleep(0.01)
        return True

    def _connections(self) -> list:
        with self._lock:
            return [self._conn] if self._conn is not None and not self._conn.closed.is_set() else []

    def close(self) -> None:
        """Closes the connection (and stops reconnecting)."""
        with self._lock:
            self._stop.set()
            c = self._conn
        if c is not None:
            c.close("client closed")
            c.join(2.0)
        if self._watcher is not None and self._watcher is not threading.current_thread():
            self._watcher.join(self.connect_timeout + 1.0)

    def __repr__(self) -> str:
        return f"IgtlClient({self.host}:{self.port}, {'connected' if self.connected else 'not connected'})"
