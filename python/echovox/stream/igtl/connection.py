"""One OpenIGTLink connection: a reader thread that frames messages (header, size limit, body,
CRC), decodes them into the inbox, and closes the connection on the first malformed one with
the reason logged; a writer thread sending queued messages in order, so that a slow peer
delays nobody but itself (at most ``depth`` messages wait for it, the oldest dropped first,
counted)."""

from __future__ import annotations

import logging
import socket
import threading
from collections import deque

from .codec import HEADER_SIZE, IgtlFormatError, parse_header, unpack_body
from .inbox import Inbox
from ... import _core

__all__ = ["Connection", "DEFAULT_MAX_MESSAGE_BYTES", "log"]

log = logging.getLogger("echovox.stream.igtl")
#: the largest message body accepted by default (a 512 x 512 x 512 float32 volume fits)
DEFAULT_MAX_MESSAGE_BYTES = 1 << 30


def _read_exactly(sock: socket.socket, n: int) -> bytes | None:
    """n bytes, or None when the peer closes first."""
    buf = bytearray(n)
    view, got = memoryview(buf), 0
    while got < n:
        k = sock.recv_into(view[got:], n - got)
        if k == 0:
            return None
        got += k
    return bytes(buf)


class Connection:
    """A connected socket with its reader and writer threads. ``on_close(connection, reason)``
    is called once when it closes (by either side or on a malformed message)."""

    def __init__(self, sock: socket.socket, peer: str, inbox: Inbox, max_message_bytes: int, send_depth: int, on_close=None, check_crc: bool = True):
        self.sock, self.peer, self.inbox = sock, peer, inbox
        self.max_message_bytes, self.check_crc = max_message_bytes, check_crc
        self.on_close = on_close
        self.closed = threading.Event()
        self.reason: str | None = None
        self.sent = self.dropped = 0
        self._outgoing: deque = deque()
        self._writing = False  # a message taken from the queue is being written
        self._send_depth = send_depth
        self._wake = threading.Condition()
        self._close_lock = threading.Lock()
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._reader = threading.Thread(target=self._read_loop, name=f"igtl-read {peer}", daemon=True)
        self._writer = threading.Thread(target=self._write_loop, name=f"igtl-write {peer}", daemon=True)
        self._reader.start()
        self._writer.start()

    def send(self, packed: bytes) -> None:
        """Queues one packed message (drops the oldest waiting one, counted, when ``depth``
        are waiting already). Nothing happens on a closed connection."""
        if self.closed.is_set():
            return
        with self._wake:
            if len(self._outgoing) >= self._send_depth:
                self._outgoing.popleft()
                self.dropped += 1
            self._outgoing.append(packed)
            self._wake.notify()

    def flush(self, timeout: float | None = None) -> bool:
        """Waits until every queued message is written (True) or the connection closes or
        ``timeout`` passes (False)."""
        with self._wake:
            return self._wake.wait_for(lambda: (not self._outgoing and not self._writing) or self.closed.is_set(), timeout) and not self.closed.is_set()

    def _write_loop(self) -> None:
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._outgoing or self.closed.is_set())
                if self.closed.is_set():
                    return
                packed = self._outgoing.popleft()
                self._writing = True
            try:
                self.sock.sendall(packed)
                self.sent += 1
            except OSError as exc:
                self.close(f"send failed: {exc}")
                return
            finally:
                with self._wake:
                    self._writing = False
                    self._wake.notify_all()

    def _read_loop(self) -> None:
        try:
            while not self.closed.is_set():
                header = _read_exactly(self.sock, HEADER_SIZE)
                if header is None:
                    self.close("closed by the peer")
                    return
                version, type_, name, timestamp, size, crc = parse_header(header)
                if size > self.max_message_bytes:
                    raise IgtlFormatError(f"{type_} message {name!r} of {size} bytes is over the limit of {self.max_message_bytes}")
                body = _read_exactly(self.sock, size) if size else b""
                if body is None:
                    self.close(f"closed by the peer in the middle of a {type_} message")
                    return
                if self.check_crc and _core.crc64(body) != crc:
                    raise IgtlFormatError(f"{type_} message {name!r}: CRC mismatch (header {crc:#018x}, body {_core.crc64(body):#018x})")
                self.inbox.put(unpack_body(version, type_, name, timestamp, body))
        except IgtlFormatError as exc:
            log.warning("OpenIGTLink connection %s closed: malformed message: %s", self.peer, exc)
            self.close(f"malformed message: {exc}")
        except OSError as exc:
            self.close(f"receive failed: {exc}")

    def close(self, reason: str = "closed by us") -> None:
        with self._close_lock:
            if self.closed.is_set():
                return
            self.reason = reason
            self.closed.set()
        with self._wake:
            self._wake.notify_all()
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        log.info("OpenIGTLink connection %s closed: %s", self.peer, reason)
        if self.on_close is not None:
            self.on_close(self, reason)
